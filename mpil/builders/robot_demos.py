"""`mpil build-dataset box-push` and `pick`: scripted-teleop robot demos (Sec. 3.5.3-3.5.4) in the episode store.

Each attempt i of a build runs one demo of `mpil.builders.teleop` with its own seed, derived from
(dataset seed, i), so the result does not depend on the number of workers. The demos are success-filtered:
attempts go on until `num_demos` have succeeded, the first `num_demos` successes (in attempt order) are kept,
and the rejection rate is recorded in the metadata (`extra`). Per-step arrays are stored at the control rate
(50 Hz) in robomimic's layout: `obs/<key>` is read before the step's action, `next_obs/<key>` after it (so
`next_obs/<key>[t] == obs/<key>[t + 1]`, and the last row is the state the episode ends in); camera frames
(role "image") come from the envs' offscreen renderer.
"""

from __future__ import annotations

import functools
import json
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from mpil.workers import worker_pool
from mpil.data.schema import ArraySpec, DatasetInfo, Role
from mpil.data.store import dataset_output, write_episodes
from mpil.envs.seeds import demo_seed
from mpil.io import package_version

BUILDER_VERSION = 5  # what each version changed: the dataset cards (datasets/box_push, datasets/pick)
LICENSE = "CC0-1.0 (generated data; the generator and the primitive Panda model are part of mpil, MIT)"
ATTRIBUTION = ("Tasks after Li et al., ProDMP (dissertation Sec. 3.5.3-3.5.4) and the fancy_gym box-pushing "
               "environment; scripted operator, scenes and IK (mink) in mpil")
CAMERA = "front"
CAMERA_SIZE = (160, 120)  # (width, height) px of stored frames: small enough for 225 demos in a few hundred MB
SPLIT_FRACTIONS = (0.8, 0.1, 0.1)

# (store name, demo key, dtype, unit, description, role, names)
Column = tuple[str, str, str, str, str, Role | None, tuple[str, ...] | None]
_XYZ, _QUAT = ("x", "y", "z"), ("w", "x", "y", "z")
_JOINTS = tuple(f"joint{i}" for i in range(1, 8))
_ARM: tuple[Column, ...] = (
    ("time", "time", "float64", "s", "time of the step", "time", None),
    ("obs/joint_pos", "q", "float64", "rad", "arm joint positions", None, _JOINTS),
    ("obs/joint_vel", "qd", "float64", "rad/s", "arm joint velocities", None, _JOINTS),
    ("desired/joint_pos", "desired_q", "float64", "rad", "joint target from mink IK", None, _JOINTS),
    ("desired/joint_vel", "desired_qd", "float64", "rad/s", "joint velocity target from mink IK", None, _JOINTS),
    ("rewards", "reward", "float64", "1", "the env's reward for the step", "reward", None),
    ("success", "is_success", "bool", "1", "the env's success flag after the step (end of episode only)", None,
     None),
    ("dones", "done", "bool", "1", "True at the last step", "done", None),
)
_PUSH: tuple[Column, ...] = (
    ("obs/state", "obs", "float64", "mixed",
     "env observation: q (rad), qdot (rad/s), box position (m) and quaternion, target position (m) and "
     "quaternion", "state", None),
    ("obs/ee_pos", "ee_pos", "float64", "m", "rod tip position", None, _XYZ),
    ("obs/ee_quat", "ee_quat", "float64", "1", "rod tip orientation (wxyz)", None, _QUAT),
    ("obs/ee_vel", "ee_vel", "float64", "m/s", "rod tip linear velocity", None, _XYZ),
    ("obs/box_pos", "box_pos", "float64", "m", "box position", None, _XYZ),
    ("obs/box_quat", "box_quat", "float64", "1", "box orientation (wxyz)", None, _QUAT),
    ("obs/target_pos", "target_pos", "float64", "m", "target position", None, _XYZ),
    ("obs/target_quat", "target_quat", "float64", "1", "target orientation (wxyz)", None, _QUAT),
    ("operator/command", "command", "float64", "m", "operator's x-y rod-tip command for the step", None,
     ("x", "y")),
    ("operator/command_vel", "command_vel", "float64", "m/s", "velocity of the operator's command", None,
     ("x", "y")),
    ("actions", "action", "float64", "1", "normalised joint torques (x 10 Nm) sent to the env", "action", _JOINTS),
    ("info/box_goal_pos_dist", "box_goal_pos_dist", "float64", "m", "box-to-target distance after the step", None,
     None),
    ("info/box_goal_rot_dist", "box_goal_rot_dist", "float64", "rad", "box-to-target rotation after the step",
     None, None),
)
_PICK: tuple[Column, ...] = (
    ("obs/state", "obs", "float64", "mixed",
     "env observation: q (rad), qdot (rad/s), finger positions (m), cube position (m) and quaternion", "state",
     None),
    ("obs/ee_pos", "ee_pos", "float64", "m", "gripper TCP position", None, _XYZ),
    ("obs/ee_quat", "ee_quat", "float64", "1", "gripper TCP orientation (wxyz)", None, _QUAT),
    ("obs/ee_vel", "ee_vel", "float64", "m/s", "gripper TCP linear velocity", None, _XYZ),
    ("obs/object_pos", "object_pos", "float64", "m", "cube position", None, _XYZ),
    ("obs/object_quat", "object_quat", "float64", "1", "cube orientation (wxyz)", None, _QUAT),
    ("operator/command", "command", "float64", "mixed",
     "operator's TCP command x-y-z (m) and gripper (-1 closed, 1 open) for the step", None,
     ("x", "y", "z", "gripper")),
    ("operator/command_vel", "command_vel", "float64", "m/s", "velocity of the operator's x-y-z command", None,
     _XYZ),
    ("actions", "action", "float64", "1", "normalised joint torques (x 10 Nm) and gripper command sent to the env",
     "action", (*_JOINTS, "gripper")),
    ("info/held", "held", "bool", "1", "both finger pads touch the cube after the step", None, None),
    ("info/shifted", "shifted", "bool", "1", "the cube has jumped (after the step)", None, None),
)


def _next_obs(columns: tuple[Column, ...]) -> tuple[Column, ...]:
    """robomimic's next_obs: every `obs/<key>` column again as `next_obs/<key>`, read after the step (the teleop
    demos record it as `next_<key>`). Camera frames are left out: next_obs frame t is frame t + 1, and the
    frames are most of a camera set's size."""
    return tuple((f"next_obs/{name.removeprefix('obs/')}", f"next_{key}", dtype, unit,
                  f"{description}, after the step", None, names)
                 for name, key, dtype, unit, description, _, names in columns if name.startswith("obs/"))


def _after_step(name: str) -> bool:
    """Whether column `name` holds a value taken after the step's action: next_obs, rewards, dones, the success
    flag and the env's info."""
    return name.startswith(("next_obs/", "info/")) or name in ("rewards", "dones", "success")


@dataclass(frozen=True)
class RobotTask:
    """What a robot demo builder stores: columns of the teleop demo, episode facts, task string."""

    builder: str
    columns: tuple[Column, ...]
    facts: tuple[str, ...]  # per-episode facts (scalars, small vectors) of the demo dict kept as episode attributes
    task: str
    demo: Callable[..., dict]
    coverage: Callable[[list[dict[str, Any]]], dict[str, Any]] | None = None  # attempts' facts -> success by bin


def _tasks() -> dict[str, RobotTask]:
    from mpil.builders.teleop import pick_demo, push_demo

    return {
        "box_push": RobotTask("box_push", _ARM + _PUSH + _next_obs(_ARM + _PUSH),
                              ("final_x_err", "final_y_err", "final_yaw_err", "start_distance", "start_yaw_diff"),
                              "push the box to the target pose", push_demo, push_coverage),
        "pick": RobotTask("pick", _ARM + _PICK + _next_obs(_ARM + _PICK),
                          ("shift", "shift_size", "shift_time", "reaction_delay", "lift_time", "lift_goal"),
                          "pick up the cube, which jumps once", pick_demo),
    }


def _task(builder: str) -> RobotTask:
    tasks = _tasks()
    if builder not in tasks:
        raise ValueError(f"builder must be one of {sorted(tasks)}, got {builder!r}")
    return tasks[builder]


def task_description(builder: str) -> str:
    """The task string of a robot demo builder's datasets (e.g. "push the box to the target pose")."""
    return _task(builder).task


# bins of the operator's coverage (`push_coverage`): start-to-target distance (m) and relative yaw (rad)
COVERAGE_DISTANCE_EDGES = (0.15, 0.3, 0.45, 0.6, 0.75, 1.2)
COVERAGE_YAW_EDGES = tuple(float(v) for v in np.deg2rad([0.0, 45.0, 90.0, 135.0, 180.0]))


def push_coverage(facts: list[dict[str, Any]]) -> dict[str, Any]:
    """Where the push operator succeeds: attempts and kept demos per (start distance, relative yaw) bin
    (COVERAGE_DISTANCE_EDGES x COVERAGE_YAW_EDGES; rows distance, columns yaw), from every attempt's facts."""
    distance = np.array([f["start_distance"] for f in facts])
    yaw = np.array([f["start_yaw_diff"] for f in facts])
    ok = np.array([f["success"] for f in facts], bool)
    row = np.clip(np.digitize(distance, COVERAGE_DISTANCE_EDGES) - 1, 0, len(COVERAGE_DISTANCE_EDGES) - 2)
    col = np.clip(np.digitize(yaw, COVERAGE_YAW_EDGES) - 1, 0, len(COVERAGE_YAW_EDGES) - 2)
    shape = (len(COVERAGE_DISTANCE_EDGES) - 1, len(COVERAGE_YAW_EDGES) - 1)
    attempts, kept = np.zeros(shape, int), np.zeros(shape, int)
    np.add.at(attempts, (row, col), 1)
    np.add.at(kept, (row, col), ok.astype(int))
    return {"distance_edges_m": list(COVERAGE_DISTANCE_EDGES), "yaw_edges_rad": list(COVERAGE_YAW_EDGES),
            "attempts": attempts.tolist(), "kept": kept.tolist()}


def format_coverage(cov: dict[str, Any]) -> str:
    """A coverage (`push_coverage`, in a build's metadata under "coverage") as a table: kept / attempted per bin."""
    yaw = np.rad2deg(cov["yaw_edges_rad"])
    dist = cov["distance_edges_m"]
    kept, attempts = int(np.sum(cov["kept"])), int(np.sum(cov["attempts"]))
    heads = [f"yaw {lo:.0f}-{hi:.0f} deg" for lo, hi in zip(yaw[:-1], yaw[1:])]
    lines = [f"operator coverage: kept / attempted ({kept} / {attempts} = {100 * kept / attempts:.0f} % overall)",
             f"{'distance (m)':<14}" + "".join(f"{h:>16}" for h in heads)]
    for i, (lo, hi) in enumerate(zip(dist[:-1], dist[1:])):
        if not any(cov["attempts"][i]):
            continue  # a distance the task never draws (random targets: >= 0.3 m)
        cells = [f"{k}/{a}" + (f" {100 * k / a:3.0f}%" if a else "     ") for k, a in
                 zip(cov["kept"][i], cov["attempts"][i])]
        lines.append(f"{f'{lo:.2f}-{hi:.2f}':<14}" + "".join(f"{c:>16}" for c in cells))
    return "\n".join(lines)


def attempt(builder: str, seed: int, index: int, cameras: bool,
            demo_kwargs: dict[str, Any] | None = None) -> tuple[dict[str, Any], dict[str, Any] | None]:
    """Run attempt `index` (the task's demo function with `demo_kwargs`): its facts (success, seed, the task's
    facts), and the stored episode when it succeeded."""
    task = _task(builder)
    width, height = CAMERA_SIZE
    s = demo_seed(seed, index)
    demo = task.demo(s, render=cameras, env_kwargs=dict(width=width, height=height, camera=CAMERA),
                     **(demo_kwargs or {}))
    facts = {"index": index, "seed": s, "success": bool(demo["success"]),
             **{k: np.asarray(demo[k], dtype=float).tolist() for k in task.facts}}
    if not demo["success"]:
        return facts, None
    demo["done"] = np.arange(len(demo["time"])) == len(demo["time"]) - 1
    steps = {name: np.asarray(demo[key]).astype(dtype) for name, key, dtype, *_ in task.columns}
    if cameras:
        steps[f"obs/{CAMERA}_image"] = demo["frames"].astype(np.uint8)
    attrs = {"attempt": index, "seed": s, "env_kwargs": json.dumps(demo.get("env_kwargs", {}), default=float),
             **{k: v for k, v in facts.items() if k not in ("index", "seed", "success")}}
    return facts, {"steps": steps, "attrs": attrs}


def array_specs(task: RobotTask, cameras: bool) -> tuple[ArraySpec, ...]:
    """The stored arrays of `task` (per step), with the camera when `cameras`."""
    shapes = _column_shapes(task)
    specs = [ArraySpec(name, dtype, shapes[name], unit, desc, role=role, names=names, after_step=_after_step(name))
             for name, _, dtype, unit, desc, role, names in task.columns]
    if cameras:
        width, height = CAMERA_SIZE
        specs.append(ArraySpec(f"obs/{CAMERA}_image", "uint8", (height, width, 3), "intensity",
                               f"RGB frame of camera '{CAMERA}' before the step", role="image", camera=CAMERA))
    return tuple(specs)


def _column_shapes(task: RobotTask) -> dict[str, tuple[int, ...]]:
    """Per-step shapes of the columns, read off a short demo (the teleop functions define them)."""
    kwargs = {"duration": 0.04} if task.builder == "box_push" else {"episode_steps": 2}
    demo = task.demo(0, **kwargs)
    demo["done"] = np.zeros(len(demo["time"]), bool)
    return {name: np.asarray(demo[key]).shape[1:] for name, key, *_ in task.columns}


def split_sizes(num_demos: int) -> tuple[int, int, int]:
    """Train, valid and test sizes of `num_demos` demos in the SPLIT_FRACTIONS (rounded; test takes the rest)."""
    n_train, n_valid = round(SPLIT_FRACTIONS[0] * num_demos), round(SPLIT_FRACTIONS[1] * num_demos)
    return n_train, n_valid, num_demos - n_train - n_valid


# the smallest set with a demo in every split (8): `mpil train-il` needs train and valid demos, `mpil eval il` test
MIN_DEMOS = next(n for n in range(1, 1000) if min(split_sizes(n)) > 0)


def splits(num_demos: int, seed: int) -> dict[str, list[int]]:
    """Train/valid/test episode indices in the SPLIT_FRACTIONS, drawn with the dataset seed."""
    order = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(1,))).permutation(num_demos)
    n_train, n_valid, _ = split_sizes(num_demos)
    parts = np.split(order, [n_train, n_train + n_valid])
    return {name: sorted(int(i) for i in part) for name, part in zip(("train", "valid", "test"), parts)}


def check_splits(num_demos: int) -> None:
    """Refuse a set with an empty split before any demo runs: train-il (or eval il) would refuse it only later."""
    empty = [name for name, size in zip(("train", "valid", "test"), split_sizes(num_demos)) if size == 0]
    if empty:
        raise ValueError(f"num_demos (--num-demos) must be >= {MIN_DEMOS} to give every split a demo (fractions "
                         f"{'/'.join(f'{f:g}' for f in SPLIT_FRACTIONS)}; `mpil train-il` needs train and valid "
                         f"demos), got {num_demos}, which leaves the {' and '.join(empty)} split"
                         f"{'s' if len(empty) > 1 else ''} empty")


def check_build_args(num_demos: int, seed: int, workers: int, max_attempts: int | None,
                     allow_empty_splits: bool) -> int:
    """ValueError naming the argument unless a demo build's arguments are valid; returns max_attempts (default
    4 num_demos). Fewer than MIN_DEMOS demos leave a split empty: refused unless `allow_empty_splits`."""
    if num_demos < 1:
        raise ValueError(f"num_demos must be >= 1, got {num_demos}")
    if seed < 0:
        raise ValueError(f"seed must be >= 0, got {seed}")
    if workers < 1:
        raise ValueError(f"workers must be >= 1, got {workers}")
    attempts = 4 * num_demos if max_attempts is None else int(max_attempts)
    if attempts < num_demos:
        raise ValueError(f"max_attempts must be >= num_demos ({num_demos}), got {attempts}")
    if not allow_empty_splits:
        check_splits(num_demos)
    return attempts


def build_robot_demos(builder: str, out_dir: Path | str, *, num_demos: int, seed: int = 0, workers: int = 1,
                      progress: bool = True, cameras: bool = False, max_attempts: int | None = None,
                      allow_empty_splits: bool = False, demo_kwargs: dict[str, Any] | None = None) -> Path:
    """Build `num_demos` successful demos of `builder` ("box_push" or "pick") into `out_dir/dataset.h5`, each
    from the task's demo function with `demo_kwargs` (box_push: {"target": "random"} for the RL benchmark).

    Attempts run in `workers` spawned processes, in batches; at most `max_attempts` (default 4 num_demos)
    are tried before a ValueError. The result is identical for any `workers`. `out_dir` is locked for the
    build and what killed builds left in it is removed (`mpil.data.store.dataset_output`). Fewer than
    MIN_DEMOS demos leave a split empty and are refused unless `allow_empty_splits` (a set for replay or
    export, never for training).
    """
    task = _task(builder)
    max_attempts = check_build_args(num_demos, seed, workers, max_attempts, allow_empty_splits)
    extra: dict[str, Any] = {"mpil_version": package_version(), "camera_size": list(CAMERA_SIZE) if cameras else None,
                             "seed_rule": "demo seed = SeedSequence([seed, attempt]).generate_state(1)[0]"}
    info = DatasetInfo(builder=builder, builder_version=BUILDER_VERSION, layout="episodes", seed=seed,
                       params=dict(num_demos=num_demos, seed=seed, cameras=cameras, max_attempts=max_attempts,
                                   **(demo_kwargs or {})),
                       arrays=array_specs(task, cameras), splits=("train", "valid", "test"), fps=50.0,
                       task=task.task, license=LICENSE, attribution=ATTRIBUTION,
                       created=datetime.now(UTC).isoformat(timespec="seconds"), extra=extra)
    return write_success_filtered(out_dir, info, functools.partial(attempt, builder, seed, cameras=cameras,
                                                                   demo_kwargs=demo_kwargs),
                                  num_demos=num_demos, max_attempts=max_attempts, workers=workers,
                                  progress=progress, what=f"{builder} demos", coverage=task.coverage)


Attempt = tuple[dict[str, Any], dict[str, Any] | None]


def write_success_filtered(out_dir: Path | str, info: DatasetInfo, attempt: Callable[[int], Attempt], *,
                           num_demos: int, max_attempts: int, workers: int, progress: bool, what: str,
                           failure_facts: tuple[str, ...] = (),
                           describe_failures: Callable[[list[dict[str, Any]]], str] | None = None,
                           coverage: Callable[[list[dict[str, Any]]], dict[str, Any]] | None = None) -> Path:
    """Run attempts 0, 1, ... of `attempt` (index -> (facts with "seed" and "success", the stored episode or
    None)) in `workers` spawned processes, in batches, until `num_demos` succeeded, and write the first
    `num_demos` successes (in attempt order, so the set does not depend on `workers`) into `out_dir/dataset.h5`
    with `splits(num_demos, info.seed)`. The attempt counts and the rejected seeds go into `info.extra`, with
    the `failure_facts` of each rejected attempt, and what `coverage` (facts of every attempt -> dict) says of
    them under "coverage". Needing more than `max_attempts` attempts is a ValueError,
    which says what `describe_failures` (rejected facts -> text) says of the rejected ones.
    `out_dir` is locked for the build and what killed builds left in it is removed
    (`mpil.data.store.dataset_output`)."""
    facts: list[dict[str, Any]] = []

    def episodes() -> Iterator[tuple[dict[str, np.ndarray], dict[str, Any]]]:
        kept = 0
        bar = tqdm(total=num_demos, desc=what, unit="demo", disable=not progress)
        pool = worker_pool(workers)
        try:
            while kept < num_demos:
                start = len(facts)
                if start >= max_attempts:
                    rejected = [f for f in facts if not f["success"]]
                    raise ValueError(f"{what}: only {kept} of {num_demos} demos succeeded in {start} attempts "
                                     f"(max_attempts)"
                                     + (f"; {describe_failures(rejected)}" if describe_failures else ""))
                batch = range(start, min(start + max(2 * workers, num_demos - kept), max_attempts))
                results = pool.map(attempt, batch) if pool else map(attempt, batch)
                for fact, episode in results:
                    if kept == num_demos:
                        break  # later attempts of the batch are not part of the dataset
                    facts.append(fact)
                    if episode is not None:
                        kept += 1
                        bar.update(1)
                        yield episode["steps"], episode["attrs"]
            # write_episodes stores `info` only after the last episode, so the summary still gets in
            info.extra.update(_attempt_summary(facts, failure_facts))
            if coverage:
                info.extra["coverage"] = coverage(facts)
        finally:
            if pool:
                pool.shutdown(cancel_futures=True)
            bar.close()

    with dataset_output(out_dir):
        return write_episodes(out_dir, info, episodes(), splits(num_demos, info.seed))


def _attempt_summary(facts: list[dict[str, Any]], failure_facts: tuple[str, ...] = ()) -> dict[str, Any]:
    """What the metadata records about the attempts: counts, rejection rate, the rejected seeds, and with
    `failure_facts` those facts of each rejected attempt."""
    rejected = [f for f in facts if not f["success"]]
    summary = {"attempts": len(facts), "rejected": len(rejected), "rejection_rate": len(rejected) / len(facts),
               "rejected_seeds": [f["seed"] for f in rejected]}
    if failure_facts:
        summary["rejected_attempts"] = [{k: f[k] for k in ("index", "seed", *failure_facts)} for f in rejected]
    return summary


def build_box_push(out_dir: Path | str, num_demos: int = 225, seed: int = 0, workers: int = 1,
                   progress: bool = True, cameras: bool = False, allow_empty_splits: bool = False,
                   target: str = "fixed", max_attempts: int | None = None) -> Path:
    """The box-pushing demo set of Sec. 3.5.3 (default 225 demos of 3 s to the fixed target), or with
    target="random" demos of the RL benchmark's task (random box and target, 2 s); see `build_robot_demos`."""
    return build_robot_demos("box_push", out_dir, num_demos=num_demos, seed=seed, workers=workers,
                             progress=progress, cameras=cameras, allow_empty_splits=allow_empty_splits,
                             max_attempts=max_attempts, demo_kwargs={"target": target})


def build_pick(out_dir: Path | str, num_demos: int = 100, seed: int = 0, workers: int = 1,
               progress: bool = True, cameras: bool = False, allow_empty_splits: bool = False) -> Path:
    """The picking-with-a-shift demo set of Sec. 3.5.4 (default 100 demos of 4 s); see `build_robot_demos`."""
    return build_robot_demos("pick", out_dir, num_demos=num_demos, seed=seed, workers=workers,
                             progress=progress, cameras=cameras, allow_empty_splits=allow_empty_splits)


def frame_strip(builder: str, seed: int, path: Path | str, count: int = 6, size: tuple[int, int] = (320, 240)) -> Path:
    """Render one demo of `builder` with env seed `seed` and save `count` evenly spaced frames side by side
    as a PNG (each `size` = (width, height) px); the dataset cards show one of each task."""
    import cv2

    if count < 2:
        raise ValueError(f"count must be >= 2, got {count}")
    demo = _task(builder).demo(seed, render=True, env_kwargs=dict(width=size[0], height=size[1], camera=CAMERA))
    frames = demo["frames"][np.linspace(0, len(demo["frames"]) - 1, count).round().astype(int)]
    path = Path(path)
    cv2.imwrite(str(path), cv2.cvtColor(np.concatenate(list(frames), axis=1), cv2.COLOR_RGB2BGR))
    return path
