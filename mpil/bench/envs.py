"""Environment throughput: box-pushing control steps per second without rendering, on one core.

Three timings over the same number of control steps, in the same run:

* `raw_mj_step`: the floor, `mujoco.mj_step(model, data, nstep=10)` per control step on the box-pushing model
  with constant gravity-compensating torques (no Python work per step);
* `env_step`: `BoxPushingEnv.step` with random actions (torque path, rewards, observation, info), resets
  (with their IK) excluded;
* `env_episode`: whole 100-step episodes including `reset` (the IK start configuration), as RL sees them.

With `build_demos` > 0 it also times building that many demos of each teleop set (one worker, no cameras,
rejected attempts included), reported as seconds per kept demo.
"""

from __future__ import annotations

import platform
import tempfile
import time
from pathlib import Path

import mujoco
import numpy as np

from mpil.envs.box_pushing import BoxPushingEnv
from mpil.io import write_json_atomic


def _steps_per_s(n: int, seconds: float) -> float:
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


def run_envs_benchmark(out: Path, steps: int = 20_000, seed: int = 0, build_demos: int = 0) -> dict:
    """Time box-pushing control steps on one thread; print a table and write JSON to `out`.

    Returns the JSON payload: {"results": {"raw_mj_step" | "env_step" | "env_episode": steps per s}, ...,
    "demo_builds": {"box_push_s_per_demo", "pick_s_per_demo"} when build_demos > 0}.
    Run it under `taskset -c 0` (or with one free core) for a one-core figure.
    """
    if steps < 100:
        raise ValueError(f"steps must be >= 100, got {steps}")
    if build_demos < 0:
        raise ValueError(f"build_demos must be >= 0, got {build_demos}")
    env = BoxPushingEnv()
    rng = np.random.default_rng(seed)
    actions = rng.uniform(-1.0, 1.0, (steps, 7))

    env.reset(seed=seed)
    model, data = env.model, env.data
    data.ctrl[:7] = data.qfrc_bias[env.arm_dof]
    start = time.perf_counter()
    for _ in range(steps):
        mujoco.mj_step(model, data, nstep=10)
    raw = _steps_per_s(steps, time.perf_counter() - start)

    env.reset(seed=seed)
    elapsed = 0.0
    for k in range(steps):
        start = time.perf_counter()
        _, _, terminated, truncated, _ = env.step(actions[k])
        elapsed += time.perf_counter() - start
        if terminated or truncated:
            env.reset(seed=seed + k)
    stepped = _steps_per_s(steps, elapsed)

    episodes = steps // env.episode_steps
    start = time.perf_counter()
    for e in range(episodes):
        env.reset(seed=seed + e)
        for k in range(env.episode_steps):
            env.step(actions[k])
    episode = _steps_per_s(episodes * env.episode_steps, time.perf_counter() - start)

    results = {"raw_mj_step": raw, "env_step": stepped, "env_episode": episode}
    payload = {
        "benchmark": "envs (box pushing, no rendering)",
        "config": {"control_steps": steps, "substeps": 10, "episode_steps": env.episode_steps, "seed": seed},
        "machine": {"cpu": platform.processor() or platform.machine(), "mujoco": mujoco.__version__},
        "results": results,
        "env_vs_raw": stepped / raw,
        "target_steps_per_s": 2000,
    }
    if build_demos:
        payload["demo_builds"] = _demo_build_times(build_demos, seed)
    write_json_atomic(out, payload)
    lines = [f"{'timing':>12} {'control steps/s':>16} {'vs raw':>7}"]
    lines += [f"{name:>12} {value:>16.0f} {value / raw:>7.2f}" for name, value in results.items()]
    lines += [f"{name:>22} {value:>8.3f} s" for name, value in payload.get("demo_builds", {}).items()]
    print("\n".join(lines))
    return payload
