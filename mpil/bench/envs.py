"""Environment throughput: box-pushing control steps per second without rendering, on one core.

Three timings over the same number of control steps, interleaved over `rounds` rounds of the same run (the
shared rules of `mpil.bench.timing`: pinned threads, the load average recorded, medians and spread):

* `env_step`: `BoxPushingEnv.step` with random actions (torque path, rewards, observation, info), resets
  (with their IK) excluded; the applied torques (gravity compensation included) and the state at every reset
  are recorded;
* `raw_mj_step`: the floor, `mujoco.mj_step(model, data, nstep=10)` per control step replaying exactly those
  torques from those states, so the raw physics moves the same arm through the same contacts (no Python work
  per step besides writing the controls);
* `env_episode`: whole 100-step episodes including `reset` (the IK start configuration), as RL sees them.

With `build_demos` > 0 it also times building that many demos of each teleop set (one worker, no cameras,
rejected attempts included), reported as seconds per kept demo.
"""

from __future__ import annotations

import statistics
import tempfile
import time
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from mpil.bench.timing import finish_machine_info, machine_info, pinned_threads
from mpil.envs.box_pushing import BoxPushingEnv
from mpil.io import write_json_atomic

# everything mj_step reads: time, qpos, qvel, act, warm start, controls, mocap poses, ...
_STATE = mujoco.mjtState.mjSTATE_INTEGRATION


def _steps_per_s(n: int, seconds: float) -> float:
    """Control steps per second (inf for a zero duration)."""
    return n / seconds if seconds > 0 else float("inf")


def _demo_build_times(num_demos: int, seed: int) -> dict[str, float]:
    """Seconds per kept demo of each teleop demo set, built with one worker into a temporary folder."""
    from mpil.builders.robot_demos import build_robot_demos

    times = {}
    with tempfile.TemporaryDirectory() as tmp:
        for builder in ("box_push", "pick"):
            start = time.perf_counter()
            build_robot_demos(builder, Path(tmp) / builder, num_demos=num_demos, seed=seed, progress=False)
            times[f"{builder}_s_per_demo"] = (time.perf_counter() - start) / num_demos
    return times


def _get_state(model: mujoco.MjModel, data: mujoco.MjData) -> np.ndarray:
    """The physics state mj_step needs (`_STATE`), as a flat array."""
    state = np.empty(mujoco.mj_stateSize(model, _STATE))
    mujoco.mj_getState(model, data, state, _STATE)
    return state


def _env_steps(env: BoxPushingEnv, actions: np.ndarray, seed: int) -> tuple[float, np.ndarray, dict[int, np.ndarray]]:
    """Time `env.step` over `actions` (resetting with seed + k after the episode ending at step k).

    Returns the seconds spent in `step`, the applied controls (steps, nu) and the full physics state at every
    (re)start, keyed by the index of the first step from it.
    """
    model, data = env.model, env.data
    state = lambda: _get_state(model, data)  # noqa: E731
    env.reset(seed=seed)
    starts = {0: state()}
    controls = np.empty((len(actions), model.nu))
    elapsed = 0.0
    for k, action in enumerate(actions):
        start = time.perf_counter()
        _, _, terminated, truncated, _ = env.step(action)
        elapsed += time.perf_counter() - start
        controls[k] = data.ctrl
        if terminated or truncated:
            env.reset(seed=seed + k)
            starts[k + 1] = state()
    return elapsed, controls, starts


def _raw_steps(model: mujoco.MjModel, data: mujoco.MjData, controls: np.ndarray,
               starts: dict[int, np.ndarray]) -> float:
    """Seconds of bare `mj_step` (10 substeps) replaying `controls` from the recorded `starts`."""
    start = time.perf_counter()
    for k, ctrl in enumerate(controls):
        if k in starts:
            mujoco.mj_setState(model, data, starts[k], _STATE)
        data.ctrl[:] = ctrl
        mujoco.mj_step(model, data, nstep=10)
    return time.perf_counter() - start


def _episode_steps(env: BoxPushingEnv, actions: np.ndarray, seed: int) -> tuple[int, float]:
    """Whole episodes (reset with its IK included) over `actions`: (control steps, seconds)."""
    episodes = len(actions) // env.episode_steps
    start = time.perf_counter()
    for e in range(episodes):
        env.reset(seed=seed + e)
        for k in range(env.episode_steps):
            env.step(actions[k])
    return episodes * env.episode_steps, time.perf_counter() - start


def run_envs_benchmark(out: Path, steps: int = 20_000, seed: int = 0, build_demos: int = 0, rounds: int = 3,
                       threads: int = 1) -> dict:
    """Time box-pushing control steps; print a table and write JSON to `out`.

    Each of `rounds` rounds times the env, its raw baseline and whole episodes in turn. Returns the JSON
    payload: {"results": {"raw_mj_step" | "env_step" | "env_episode": median steps per s}, "rounds": {...:
    per-round steps per s}, "env_vs_raw": median of the per-round ratios, "machine": {..., "load_average_*"},
    "demo_builds": {"box_push_s_per_demo", "pick_s_per_demo"} when build_demos > 0}.
    Run it under `taskset -c 0` (or with one free core) for a one-core figure.
    """
    if steps < 100:
        raise ValueError(f"steps must be >= 100, got {steps}")
    if build_demos < 0:
        raise ValueError(f"build_demos must be >= 0, got {build_demos}")
    if rounds < 1:
        raise ValueError(f"rounds must be >= 1, got {rounds}")
    with pinned_threads(threads):
        info = machine_info()
        env = BoxPushingEnv()
        actions = np.random.default_rng(seed).uniform(-1.0, 1.0, (steps, 7))
        per_round: dict[str, list[float]] = {"raw_mj_step": [], "env_step": [], "env_episode": []}
        for _ in range(rounds):
            stepped_s, controls, starts = _env_steps(env, actions, seed)
            per_round["env_step"].append(_steps_per_s(steps, stepped_s))
            per_round["raw_mj_step"].append(_steps_per_s(steps, _raw_steps(env.model, env.data, controls, starts)))
            per_round["env_episode"].append(_steps_per_s(*_episode_steps(env, actions, seed)))
        demo_builds = _demo_build_times(build_demos, seed) if build_demos else None
        info = finish_machine_info(info)
    results = {name: statistics.median(values) for name, values in per_round.items()}
    payload: dict[str, Any] = {
        "benchmark": "envs (box pushing, no rendering)",
        "config": {"control_steps": steps, "substeps": 10, "episode_steps": env.episode_steps, "seed": seed,
                   "rounds": rounds, "raw_baseline": "mj_step replaying the env's torques from its states"},
        "machine": {**info, "mujoco": mujoco.__version__},
        "results": results,
        "rounds": per_round,
        "env_vs_raw": statistics.median(e / r for e, r in zip(per_round["env_step"], per_round["raw_mj_step"])),
        "target_steps_per_s": 2000,
    }
    if demo_builds:
        payload["demo_builds"] = demo_builds
    write_json_atomic(out, payload)
    raw = results["raw_mj_step"]
    load = "/".join(f"{x:.1f}" for x in info["load_average_before"]) or "n/a"
    lines = [f"{threads} thread(s), load {load}; medians of {rounds} interleaved rounds (min-max)",
             f"{'timing':>12} {'control steps/s':>16} {'vs raw':>7} {'spread':>17}"]
    lines += [f"{name:>12} {value:>16.0f} {value / raw:>7.2f} {min(per_round[name]):>8.0f}-{max(per_round[name]):.0f}"
              for name, value in results.items()]
    lines += [f"{name:>22} {value:>8.3f} s" for name, value in payload.get("demo_builds", {}).items()]
    print("\n".join(lines))
    return payload
