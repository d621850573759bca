"""Demos replayed open loop as joint-space ProDMPs: which imitation target fits which tracking controller.

A box-push demo was recorded with the operator's stiff joint PD (`TELEOP_PD`); the episodic execution of RL
(`execute_prodmp`) tracks a desired joint trajectory with whatever PD it is given. Two imitation targets:

* "desired": the demo's own desired joints (mink IK of the operator's command). Reproduces the demo only under
  the PD it was recorded with: a soft PD lags it (~0.1 rad under the reference's box-pushing gains).
* "compensated": the measured joints plus an offset e (D,) per step with kp e + kd de/dt = the applied torque
  (`compensated_target`), so that *any* PD of gains (kp, kd) commands the demo's own torques at the demo's states.

`replay_desired` tracks the demo's desired joints (and velocities) directly with another PD; `replay_demo` fits a
ProDMP to one such target and runs it from the demo's start in a fresh env, the way an
episodic policy would: desired positions and velocities at t = dt..T dt from the measured start state, where
target row k (the command of control step k) sits at time (k + 1) dt.
"""

from __future__ import annotations

import json
from typing import Literal, cast

import gymnasium as gym
import numpy as np
import torch

from mpil.envs.base import TaskEnv
from mpil.envs.control import JointPD
from mpil.mp import ProDMP
from mpil.rollout.sim import Rollout, execute_prodmp

Target = Literal["desired", "compensated"]


def compensated_target(q: np.ndarray, qd: np.ndarray, torque: np.ndarray, pd: JointPD, dt: float
                       ) -> tuple[np.ndarray, np.ndarray]:
    """Desired joints (T, D) rad and velocities (T, D) rad/s under which `pd` applies `torque` at the states.

    Args:
        q, qd: (T, D) measured joint positions (rad) and velocities (rad/s) before each control step.
        torque: (T, D) the torque (Nm) applied at each step (inside the PD's saturation).
        pd: the tracking gains kp (Nm/rad), kd (Nm s/rad).
        dt: the control step (s).
    Returns q + e and qd + de/dt with kp e_k + kd de_k/dt = torque_k at every step: e_0 = 0 (the demo starts at
    rest on its desired joints), de_k/dt from that identity, e_{k+1} = e_k + dt de_k/dt (explicit Euler, stable
    for kp dt / kd < 2: 0.24 at most for the reference's box-pushing gains).
    """
    if not (q.shape == qd.shape == torque.shape and q.ndim == 2 and q.shape[1] == pd.kp.size):
        raise ValueError(f"q, qd and torque must all be (T, {pd.kp.size}), got {q.shape}, {qd.shape}, {torque.shape}")
    e = np.zeros_like(q)
    e_dot = np.zeros_like(q)
    for k in range(len(q)):
        e_dot[k] = (torque[k] - pd.kp * e[k]) / pd.kd
        if k + 1 < len(q):
            e[k + 1] = e[k] + dt * e_dot[k]
    return q + e, qd + e_dot


def imitation_target(steps: dict[str, np.ndarray], target: Target, pd: JointPD, dt: float) -> np.ndarray:
    """The joint trajectory (T, D) rad a ProDMP should reproduce for `pd` to replay the demo `steps` (arrays of
    `mpil.data` episode: desired/joint_pos, or obs/joint_pos, obs/joint_vel and actions for "compensated")."""
    if target == "desired":
        return steps["desired/joint_pos"]
    if target == "compensated":
        torque = steps["actions"] * pd.torque_scale
        return compensated_target(steps["obs/joint_pos"], steps["obs/joint_vel"], torque, pd, dt)[0]
    raise ValueError(f"target must be 'desired' or 'compensated', got {target!r}")


def _reset_to_demo(env: gym.Env, steps: dict[str, np.ndarray], attrs: dict) -> np.ndarray:
    kwargs = json.loads(attrs["env_kwargs"])
    base = cast(TaskEnv, env.unwrapped)
    for key in ("fixed_target", "episode_steps", "reward_type"):
        if key in kwargs and np.any(np.asarray(getattr(base, key)) != np.asarray(kwargs[key])):
            raise ValueError(f"env {key} is {getattr(base, key)!r}, the demo was recorded with {kwargs[key]!r}")
    obs, _ = env.reset(seed=int(attrs["seed"]))
    if not np.allclose(base.q, steps["obs/joint_pos"][0], atol=1e-9):
        raise ValueError("the env's reset state is not the demo's start: another env or seed")
    return obs


def replay_desired(env: gym.Env, steps: dict[str, np.ndarray], attrs: dict, pd: JointPD) -> dict:
    """Track the demo's stored desired joints and velocities with `pd` from its start; the last step's info
    (is_success, box_goal_pos_dist m, box_goal_rot_dist rad)."""
    _reset_to_demo(env, steps, attrs)
    base = cast(TaskEnv, env.unwrapped)
    info: dict = {}
    for q_des, qd_des in zip(steps["desired/joint_pos"], steps["desired/joint_vel"]):
        *_, terminated, truncated, info = env.step(pd.action(q_des, qd_des, base.q, base.qdot))
        if terminated or truncated:
            break
    return info


def replay_demo(env: gym.Env, steps: dict[str, np.ndarray], attrs: dict, mp: ProDMP, pd: JointPD,
                target: Target) -> Rollout:
    """Fit `mp` (7 joints, covering the episode) to the demo's imitation target and run it open loop through
    `pd` from the demo's start (env reset with the demo's seed). `env` must be made with the demo's env kwargs
    (`attrs["env_kwargs"]`, checked)."""
    obs = _reset_to_demo(env, steps, attrs)
    base = cast(TaskEnv, env.unwrapped)
    dt = float(base.dt)
    y = torch.as_tensor(imitation_target(steps, target, pd, dt), dtype=torch.float64)
    times = dt * torch.arange(1, len(y) + 1, dtype=torch.float64)
    q0, qd0 = (torch.as_tensor(a, dtype=torch.float64) for a in (base.q, base.qdot))
    params = mp.fit(times, y, init_time=0.0, init_pos=q0, init_vel=qd0)
    return execute_prodmp(env, mp, params, obs=obs, pd=pd)
