"""`mpil build-dataset metaworld`: demos of one Meta-World task by metaworld's scripted expert, in the store.

Attempt i of a build resets the task into a fresh context drawn by metaworld's sampler with its own seed
(`demo_seed(seed, i)`, `mpil.envs.meta_world.seeded_reset`) and lets the task's expert (`metaworld.policies`)
drive a full episode of 500 steps (T = 500, Tables B.1 and C.2). An attempt is kept only where metaworld's
success flag holds at the last step, the papers' criterion (Sec. 4.5.1); the first `num_demos` kept ones (in
attempt order, so the set does not depend on the worker count) are stored with the success-filtered writer of
`mpil.builders.robot_demos`, and the dataset's metadata (`extra`) counts the attempts and lists every
rejected one with its seed, whether it succeeded at some earlier step and when.

Per step (80 Hz, metaworld's 5 x 2.5 ms): the 39-D observation before the step (`obs/state`) and after it
(`next_obs/state`), the expert's action (x-y-z hand displacement command, 1 = 1 cm, and the gripper
command), the reward, metaworld's success flag after the step and the done flag; since version 2 also the
command of the episodic env's ProDMP (`desired/command`: the hand's mocap target after the step in cm and the
gripper command, `Episode.commands`), which the P-controller of `mpil/MetaWorld-<task>-v0` turns back into the
expert's actions: the imitation target of the episodic IL policy (configs/il/metaworld_episodic.yaml), and the
env's controlled coordinates before the step (`obs/q`, `Episode.q`), whose first row is the state the RL ProDMP
starts from.
Per episode (attributes): the context, i.e. metaworld's sampled `rand_vec` and the object, second-object and
goal positions at the reset, plus the attempt index, its seed and the steps until the first success.
"""

from __future__ import annotations

import functools
import importlib.metadata
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np

from mpil.builders.robot_demos import Attempt, check_build_args, write_success_filtered
from mpil.data.schema import ArraySpec, DatasetInfo
from mpil.envs.meta_world import EPISODE_STEPS, check_task, expert, make_env, run_expert, seeded_reset
from mpil.envs.seeds import demo_seed
from mpil.io import package_version

BUILDER = "metaworld"
BUILDER_VERSION = 2  # 2: desired/command and obs/q (the RL ProDMP's coordinates)
LICENSE = ("CC0-1.0 (generated data); Meta-World's tasks, Sawyer model and scripted experts: MIT, "
           "Farama Foundation")
ATTRIBUTION = ("Meta-World (Yu et al., CoRL 2019; Farama Foundation's metaworld package): tasks, contexts and "
               "scripted expert policies; recorded by mpil")
_ACTION_NAMES = ("dx", "dy", "dz", "gripper")


def array_specs() -> tuple[ArraySpec, ...]:
    """The per-step arrays of a Meta-World demo."""
    state = "observation: hand xyz (m), gripper opening, object 1 and 2 xyz (m) and quaternions, the same 18 " \
            "values one step earlier, goal xyz (m)"
    return (
        ArraySpec("time", "float64", (), "s", "time of the step", role="time"),
        ArraySpec("obs/state", "float64", (39,), "mixed", state, role="state"),
        ArraySpec("next_obs/state", "float64", (39,), "mixed", f"{state}, after the step", after_step=True),
        ArraySpec("actions", "float64", (4,), "1", "the expert's action as sent: hand displacement command x-y-z (1 = "
                  "1 cm per step; the env clips it to [-1, 1]) and gripper command (-1 open, 1 closed)", role="action",
                  names=_ACTION_NAMES),
        ArraySpec("desired/command", "float64", (4,), "cm, 1", "the episodic env's controlled coordinates "
                  "commanded at the step (`MetaWorldEpisodicEnv.q`): the hand's mocap target x-y-z after it (cm) and "
                  "the gripper command clipped to [-1, 1]; METAWORLD_P tracking it gives the expert's actions",
                  names=("x", "y", "z", "finger")),
        ArraySpec("obs/q", "float64", (4,), "cm, 1", "the episodic env's controlled coordinates before the step "
                  "(`MetaWorldEpisodicEnv.q`): the hand's mocap target x-y-z (cm) and 0 for the finger",
                  names=("x", "y", "z", "finger")),
        ArraySpec("rewards", "float64", (), "1", "metaworld's reward for the step (v2 shaping)", role="reward"),
        ArraySpec("success", "bool", (), "1", "metaworld's success flag after the step", after_step=True),
        ArraySpec("dones", "bool", (), "1", "True at the last step", role="done"),
    )


@functools.lru_cache(maxsize=1)
def _env_and_expert(task: str) -> tuple[Any, Any]:
    """One env and expert per process and task (building the env takes longer than an episode); each attempt
    resets it into its own seeded context."""
    return make_env(task), expert(task)


def attempt(task: str, seed: int, index: int) -> Attempt:
    """Run attempt `index`: its facts (seed, success at the last and at any step, steps to the first success)
    and the stored episode when it succeeded at the last step."""
    env, policy = _env_and_expert(task)
    s = demo_seed(seed, index)
    episode = run_expert(env, policy, seeded_reset(env, s))
    facts = {"index": index, "seed": s, "success": episode.success_last, "success_any": episode.success_any,
             "first_success": episode.first_success}
    if not episode.success_last:
        return facts, None
    steps = len(episode.actions)
    arrays = {"time": np.arange(steps) * env.dt, "obs/state": episode.observations[:-1],
              "next_obs/state": episode.observations[1:], "actions": episode.actions,
              "desired/command": episode.commands, "obs/q": episode.q, "rewards": episode.rewards,
              "success": episode.success, "dones": np.arange(steps) == steps - 1}
    attrs = {"attempt": index, "seed": s, "first_success": episode.first_success, **episode.context}
    return facts, {"steps": arrays, "attrs": attrs}


def build_metaworld_demos(task: str, out_dir: Path | str, *, num_demos: int, seed: int = 0, workers: int = 1,
                          progress: bool = True, max_attempts: int | None = None,
                          allow_empty_splits: bool = False) -> Path:
    """Build `num_demos` expert demos of Meta-World task `task` (e.g. "reach-v3") into `out_dir/dataset.h5`.

    At most `max_attempts` (default 4 num_demos) episodes are tried before a ValueError describing the
    expert's failures. Fewer than `robot_demos.MIN_DEMOS` demos leave a split empty and are refused unless
    `allow_empty_splits`. The result is identical for any `workers`.
    """
    check_task(task)
    max_attempts = check_build_args(num_demos, seed, workers, max_attempts, allow_empty_splits)
    env, _ = _env_and_expert(task)
    extra: dict[str, Any] = {
        "mpil_version": package_version(), "metaworld_version": importlib.metadata.version("metaworld"),
        "mujoco_version": importlib.metadata.version("mujoco"),
        "seed_rule": "demo seed = SeedSequence([seed, attempt]).generate_state(1)[0]; the context is drawn by "
                     "metaworld's sampler seeded with it (env.seed(demo seed), seeded_rand_vec)",
        "kept_if": "metaworld's info['success'] at the last of the 500 steps (Sec. 4.5.1)"}
    info = DatasetInfo(builder=BUILDER, builder_version=BUILDER_VERSION, layout="episodes", seed=seed,
                       params=dict(task=task, num_demos=num_demos, seed=seed, max_attempts=max_attempts,
                                   steps=EPISODE_STEPS),
                       arrays=array_specs(), splits=("train", "valid", "test"), fps=1.0 / env.dt,
                       task=f"Meta-World {task}", license=LICENSE, attribution=ATTRIBUTION,
                       created=datetime.now(UTC).isoformat(timespec="seconds"), extra=extra)
    return write_success_filtered(out_dir, info, functools.partial(attempt, task, seed), num_demos=num_demos,
                                  max_attempts=max_attempts, workers=workers, progress=progress,
                                  what=f"metaworld {task} demos", failure_facts=("success_any", "first_success"),
                                  describe_failures=describe_failures)


def describe_failures(rejected: list[dict[str, Any]], seeds: int = 5) -> str:
    """The expert's failures in one phrase: how many, the first `seeds` seeds, how many succeeded earlier."""
    shown = ", ".join(str(r["seed"]) for r in rejected[:seeds]) + (", ..." if len(rejected) > seeds else "")
    steps = [r["first_success"] for r in rejected if r["success_any"]]
    earlier = f", first after {min(steps)}-{max(steps)} steps" if steps else ""
    return (f"the expert failed at the last step in {len(rejected)} (seeds {shown}), "
            f"{len(steps)} of which succeeded at an earlier step{earlier}")


def describe_attempts(extra: dict[str, Any]) -> str:
    """One line on a build's attempts from its metadata: kept, and the expert's failures."""
    rejected = extra["rejected_attempts"]
    line = f"kept {extra['attempts'] - extra['rejected']} of {extra['attempts']} attempts"
    if not rejected:
        return f"{line}; the expert succeeded at the last step in all"
    return f"{line}; {describe_failures(rejected)}; every rejected attempt is in the metadata (rejected_attempts)"
