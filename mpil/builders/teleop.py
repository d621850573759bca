"""A scripted teleop operator that behaves like the person of Sec. 3.5.3-3.5.4 moving the end-effector.

The person commanded the end-effector with a mouse (x-y for pushing; x-y-z and the gripper for picking);
IK turned the command into joint angles. The operator here:

* moves by superposed minimum-jerk submovements (Flash & Hogan 1985; overlapping submovements as in Flash &
  Henis 1991): every `decision_period` s it looks at the scene and adds a submovement from the end point of
  the ongoing ones to its new goal, x(t) = x_0 + sum_k Delta_k s((t - t_k) / D), s(u) = 10u^3 - 15u^4 + 6u^5,
  so the command is smooth (C2) with bell-shaped speed profiles;
* sees the scene `perception_delay` s late, and reacts to the pick object's jump only after a reaction
  delay ~ U(reaction_delay) s;
* has a small tremor (band-limited noise around `tremor_hz`, std `tremor_std` m) and occasional aiming errors
  (probability `slip_prob` per decision, std `slip_std` m), which the next decisions correct.

mink differential IK (`mpil.envs.ik.DiffIK`: frame task on the rod tip or gripper TCP, posture task,
configuration and velocity limits, daqp) turns the command into a joint target each control step; the joint
PD `TELEOP_PD` tracks it. `push_demo` and `pick_demo` return one demo as a dict of per-step numpy arrays.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np

from mpil.envs.box_pushing import BoxPushingEnv
from mpil.envs.execution import JointPD, frame_quat, frame_state
from mpil.envs.geometry import ROD_DOWN_QUAT, quat_yaw, wrap_angle
from mpil.envs.pick import OBJECT_HALF, PickShiftEnv
from mpil.envs.registration import FIXED_TARGET_KWARGS

# Stiffer than the RL gains (BOX_PUSHING_PD): the demos come from a position-controlled arm following IK,
# so the rod must follow the command while it pushes a 2 kg box (~6 N of friction). The damping is as high
# as the 50 Hz loop allows: twice these kd values make the light null-space motion of joints 1 and 3 chatter.
TELEOP_PD = JointPD(kp=np.array([250.0, 250.0, 250.0, 250.0, 150.0, 100.0, 30.0]),
                    kd=np.array([10.0, 10.0, 10.0, 10.0, 3.0, 2.0, 1.0]))


def min_jerk(u: np.ndarray | float) -> tuple[np.ndarray, np.ndarray]:
    """Minimum-jerk profile s(u) = 10u^3 - 15u^4 + 6u^5 and ds/du for u clipped to [0, 1]."""
    u = np.clip(u, 0.0, 1.0)
    return u**3 * (10 - 15 * u + 6 * u**2), 30 * u**2 * (1 - u) ** 2


class Submovements:
    """A command built from superposed minimum-jerk submovements (default duration `duration` s)."""

    def __init__(self, start: np.ndarray, duration: float) -> None:
        self.start = np.asarray(start, dtype=float)
        self.duration = float(duration)
        self.onsets: list[float] = []
        self.durations: list[float] = []
        self.deltas: list[np.ndarray] = []

    @property
    def end_point(self) -> np.ndarray:
        """Where the command comes to rest once every submovement has finished."""
        return self.start + np.sum(self.deltas, axis=0) if self.deltas else self.start.copy()

    def add(self, t: float, goal: np.ndarray, duration: float | None = None) -> None:
        """Start a submovement at time t (s), lasting `duration` s, that carries the end point to `goal`."""
        self.onsets.append(t)
        self.durations.append(self.duration if duration is None else float(duration))
        self.deltas.append(np.asarray(goal, dtype=float) - self.end_point)

    def __call__(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """Command position and velocity (per s) at time t."""
        pos, vel = self.start.copy(), np.zeros_like(self.start)
        for onset, duration, delta in zip(self.onsets, self.durations, self.deltas):
            s, ds = min_jerk((t - onset) / duration)
            pos += s * delta
            vel += ds / duration * delta
        return pos, vel


def tremor(rng: np.random.Generator, steps: int, dims: int, std: float, freq: float, dt: float) -> np.ndarray:
    """Band-limited noise (steps, dims) with standard deviation `std`: white noise through a resonant
    second-order filter at `freq` Hz (pole radius 0.9), the spectrum of physiological hand tremor."""
    if std == 0.0:
        return np.zeros((steps, dims))
    r, w = 0.9, 2 * np.pi * freq * dt
    noise = rng.standard_normal((steps + 50, dims))
    out = np.zeros_like(noise)
    for k in range(2, len(noise)):
        out[k] = 2 * r * np.cos(w) * out[k - 1] - r * r * out[k - 2] + noise[k]
    out = out[50:]
    return std * out / out.std(axis=0)


@dataclass(frozen=True)
class OperatorConfig:
    """Behaviour of the scripted operator (times in s, distances in m, angles in rad)."""

    decision_period: float = 0.1
    move_duration: float = 0.3
    perception_delay: float = 0.1
    reaction_delay: tuple[float, float] = (0.2, 0.35)
    tremor_std: float = 3e-4
    tremor_hz: float = 9.0
    slip_prob: float = 0.05
    slip_std: float = 0.004
    # pushing
    push_preload: float = 0.0  # m the rod aims beyond the wall at least: the lag at which it overcomes friction
    push_gain: float = 1.0  # further aim depth per m of remaining error
    push_depth_max: float = 0.06
    rotate_gain: float = 0.06  # m of contact offset per rad of yaw error
    rotate_offset_max: float = 0.03
    rotate_depth: float = 0.02  # extra aim depth per rad of yaw error
    pos_tolerance: float = 0.002
    yaw_tolerance: float = np.deg2rad(0.8)
    # picking
    hover_height: float = 0.06
    lift_height: float = 0.12
    approach_duration: float = 1.0  # s per transport move; faster ones saturate the 10 Nm PD torque
    vertical_duration: float = 0.5  # s per descend or lift move
    close_time: float = 0.3

    def __post_init__(self) -> None:
        for name in ("decision_period", "move_duration", "approach_duration", "vertical_duration", "close_time"):
            if getattr(self, name) <= 0:
                raise ValueError(f"{name} must be > 0 s, got {getattr(self, name)}")
        if not 0.0 <= self.slip_prob <= 1.0:
            raise ValueError(f"slip_prob must be in [0, 1], got {self.slip_prob}")


ROD_REACH = 0.045 - 0.01 - 0.003  # m: rod axis to box centre when touching a wall from inside, minus a margin


def _rot(yaw: float) -> np.ndarray:
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s], [s, c]])


def push_goal(box_xy: np.ndarray, box_yaw: float, target_xy: np.ndarray, target_yaw: float,
              cfg: OperatorConfig) -> np.ndarray | None:
    """Where the operator aims the rod tip (x-y, m) to push the box towards the target, or None to hold.

    In the box frame, with u the direction of the remaining error e: the rod touches the inner walls where
    the ray from the centre along u meets them (a wall, or the corner for diagonal pushes), offset sideways by
    s = -rotate_gain * yaw error along t = u rotated by +90 deg (a push along u at offset s t has the moment
    s (t x u) = -s about z), and aims depth = clip(push_preload + push_gain |e| + rotate_depth |yaw error|, 0, push_depth_max)
    beyond that point. The rod tip friction (mu = 1) holds any push within 45 deg of a wall normal.
    """
    rot = _rot(box_yaw)
    e = rot.T @ (target_xy - box_xy)
    yaw_err = float(wrap_angle(target_yaw - box_yaw))
    dist = float(np.linalg.norm(e))
    if dist < cfg.pos_tolerance and abs(yaw_err) < cfg.yaw_tolerance:
        return None
    u = e / dist if dist > 1e-9 else np.array([1.0, 0.0])
    t = np.array([-u[1], u[0]])
    offset = float(np.clip(-cfg.rotate_gain * yaw_err, -cfg.rotate_offset_max, cfg.rotate_offset_max))
    contact = np.clip(ROD_REACH * u / np.abs(u).max() + offset * t, -ROD_REACH, ROD_REACH)
    depth = float(np.clip(cfg.push_preload + cfg.push_gain * dist + cfg.rotate_depth * abs(yaw_err), 0.0,
                          cfg.push_depth_max))
    return box_xy + rot @ (contact + depth * u)


def _demo_rng(seed: int) -> np.random.Generator:
    """The operator's own generator, independent of the env's draws for the same seed."""
    return np.random.default_rng(np.random.SeedSequence([seed, 0x7E1E0]))


def _episode_arrays(records: list[dict[str, Any]]) -> dict[str, np.ndarray]:
    return {k: np.asarray([r[k] for r in records]) for k in records[0]}


def _control(env: gym.Env, ik_target: np.ndarray, dt: float, pd: JointPD) -> tuple[np.ndarray, np.ndarray,
                                                                                    np.ndarray]:
    base = env.unwrapped
    q_des, qd_des = base.ik.step(ik_target, ROD_DOWN_QUAT, dt)
    return pd.action(q_des, qd_des, base.q, base.qdot), q_des, qd_des


def push_demo(seed: int, *, duration: float = 3.0, config: OperatorConfig = OperatorConfig(),
              pd: JointPD = TELEOP_PD, render: bool = False, env_kwargs: dict[str, Any] | None = None) -> dict:
    """One box-pushing demo on the fixed-target env (mpil/BoxPushingFixedTarget-v0 settings), seeded.

    Returns per-step arrays (T = duration / 0.02 steps; state entries are taken before the step's action):
    time (T,) s; obs (T, 28) the env observation; q, qd (T, 7) rad, rad/s; ee_pos, ee_vel (T, 3) m, m/s and
    ee_quat (T, 4) wxyz (rod tip); command, command_vel
    (T, 2) m, m/s (the operator's x-y rod-tip command for the step); desired_q, desired_qd (T, 7) (IK);
    action (T, 7) normalised torques; box_pos (T, 3), box_quat (T, 4); target_pos (T, 3), target_quat (T, 4);
    reward (T,); final box errors and success flags; frames (T, H, W, 3) uint8 with `render`;
    and per-episode facts: seed, env_kwargs, final_obs (28,), success, final_x_err/final_y_err (m),
    final_yaw_err (rad).
    """
    kwargs = {**FIXED_TARGET_KWARGS, "episode_steps": int(round(duration / 0.02)), **(env_kwargs or {})}
    env = BoxPushingEnv(**kwargs, render_mode="rgb_array" if render else None)
    obs, _ = env.reset(seed=seed)
    rng = _demo_rng(seed)
    dt, steps = env.dt, env.episode_steps
    tip0 = env.rod_tip
    command = Submovements(tip0[:2], config.move_duration)
    shake = tremor(rng, steps, 2, config.tremor_std, config.tremor_hz, dt)
    delay = int(round(config.perception_delay / dt))
    seen: deque = deque(maxlen=delay + 1)
    every = max(1, int(round(config.decision_period / dt)))
    env.ik.reset(env.q)
    records = []
    for k in range(steps):
        t = k * dt
        box_pos, box_quat = env.box_pose
        seen.append((box_pos[:2].copy(), quat_yaw(box_quat)))
        if k % every == 0:
            target_pos, target_quat = env.target_pose
            goal = push_goal(*seen[0], target_pos[:2], quat_yaw(target_quat), config)
            if goal is not None:
                if rng.random() < config.slip_prob:
                    goal = goal + rng.normal(0.0, config.slip_std, 2)
                command.add(t, goal)
        cmd, cmd_vel = command(t + dt)
        cmd = cmd + shake[k]
        action, q_des, qd_des = _control(env, np.append(cmd, tip0[2]), dt, pd)
        ee_pos, ee_vel = frame_state(env)
        record = {"time": t, "obs": obs, "q": env.q, "qd": env.qdot, "ee_pos": ee_pos, "ee_quat": frame_quat(env),
                  "ee_vel": ee_vel, "command": cmd,
                  "command_vel": cmd_vel, "desired_q": q_des, "desired_qd": qd_des, "action": action,
                  "box_pos": box_pos, "box_quat": box_quat, "target_pos": env.target_pose[0],
                  "target_quat": env.target_pose[1]}
        if render:
            record["frames"] = env.render()
        obs, reward, terminated, truncated, info = env.step(action)
        record.update(reward=reward, is_success=info["is_success"], box_goal_pos_dist=info["box_goal_pos_dist"],
                      box_goal_rot_dist=info["box_goal_rot_dist"])
        records.append(record)
    env.close()
    demo = _episode_arrays(records)
    demo.update(seed=seed, env_kwargs=kwargs, final_obs=obs, success=bool(info["is_success"]),
                final_x_err=info["box_goal_x_err"], final_y_err=info["box_goal_y_err"],
                final_yaw_err=info["box_goal_yaw_err"])
    return demo


def pick_demo(seed: int, *, config: OperatorConfig = OperatorConfig(), pd: JointPD = TELEOP_PD,
              render: bool = False, episode_steps: int = 200, env_kwargs: dict[str, Any] | None = None) -> dict:
    """One pick demo on mpil/PickShift-v0, seeded: approach the cube, re-aim after its jump, grasp, lift.

    Per-step arrays as in `push_demo` with obs (T, 23) and ee_pos/ee_quat/ee_vel of the gripper TCP, command (T, 4) = x-y-z (m) and
    gripper in [-1, 1], action (T, 8), object_pos (T, 3), object_quat (T, 4), held (T,), shifted (T,);
    per-episode facts: seed, shift (2,) m, shift_size m, shift_time s, reaction_delay s, success, final_obs.
    """
    env = PickShiftEnv(episode_steps=episode_steps, render_mode="rgb_array" if render else None,
                       **(env_kwargs or {}))
    obs, _ = env.reset(seed=seed)
    rng = _demo_rng(seed)
    dt, steps = env.dt, env.episode_steps
    tcp0 = env.tcp
    move = Submovements(tcp0, config.approach_duration)
    grip = Submovements(np.array([1.0]), config.close_time)
    shake = tremor(rng, steps, 3, config.tremor_std, config.tremor_hz, dt)
    reaction = float(rng.uniform(*config.reaction_delay))
    every = max(1, int(round(config.decision_period / dt)))
    env.ik.reset(env.q)
    belief = env.object_pos  # the cube position the operator acts on
    phase, phase_start, grasp_xy, noticed = "approach", 0.0, None, False
    records = []
    for k in range(steps):
        t = k * dt
        if env.shifted and not noticed and t >= env.shift_time + reaction:
            belief, noticed = env.object_pos, True  # the operator has noticed the jump
            if phase != "approach":
                phase, phase_start = "approach", t
                grip.add(t, np.array([1.0]))
        if k % every == 0:
            tcp = env.tcp
            above = belief + np.array([0.0, 0.0, config.hover_height])
            if phase == "approach" and np.linalg.norm(tcp[:2] - belief[:2]) < 0.01 and tcp[2] < above[2] + 0.02:
                phase, phase_start = "descend", t
            elif phase == "descend" and np.linalg.norm(tcp - belief) < 0.008:
                phase, phase_start = "close", t
                grip.add(t, np.array([-1.0]))
            elif phase == "close" and t - phase_start >= config.close_time + 0.1:
                phase, phase_start, grasp_xy = "lift", t, belief[:2].copy()
            goal = {"approach": above, "descend": belief, "close": belief,
                    "lift": np.append(grasp_xy, belief[2] + config.lift_height) if grasp_xy is not None else above}
            target = goal[phase]
            if rng.random() < config.slip_prob and phase == "approach":
                target = target + rng.normal(0.0, config.slip_std, 3)
            if np.linalg.norm(target - move.end_point) > 1e-4:
                move.add(t, target, config.approach_duration if phase == "approach" else config.vertical_duration)
        cmd, cmd_vel = move(t + dt)
        cmd = cmd + shake[k]
        g, _ = grip(t + dt)
        action, q_des, qd_des = _control(env, cmd, dt, pd)
        action = np.append(action, np.clip(g[0], -1.0, 1.0))
        ee_pos, ee_vel = frame_state(env)
        record = {"time": t, "obs": obs, "q": env.q, "qd": env.qdot, "ee_pos": ee_pos, "ee_quat": frame_quat(env),
                  "ee_vel": ee_vel, "command": np.append(cmd, g[0]), "command_vel": cmd_vel, "desired_q": q_des, "desired_qd": qd_des,
                  "action": action, "object_pos": env.object_pos, "object_quat": env.data.xquat[env._obj_body].copy()}
        if render:
            record["frames"] = env.render()
        obs, reward, terminated, truncated, info = env.step(action)
        record.update(reward=reward, held=info["held"], shifted=info["shifted"], is_success=info["is_success"])
        records.append(record)
    env.close()
    demo = _episode_arrays(records)
    demo.update(seed=seed, shift=env.shift.copy(), shift_size=float(np.linalg.norm(env.shift)),
                shift_time=env.shift_time, reaction_delay=reaction, success=bool(info["is_success"]), final_obs=obs,
                object_half_size=OBJECT_HALF)
    return demo
