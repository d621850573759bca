"""A scripted teleop operator that behaves like the person of Sec. 3.5.3-3.5.4 moving the end-effector.

The person commanded the end-effector with a mouse (x-y for pushing; x-y-z and the gripper for picking);
IK turned the command into joint angles. The operator here:

* moves by superposed minimum-jerk submovements (Flash & Hogan 1985; overlapping submovements as in Flash &
  Henis 1991): every `decision_period` s it looks at the scene and may add a submovement from the end point
  of the ongoing ones to a new goal (pushing: a planned tow into the target, then correction nudges,
  `PushOperator`; picking: approach, descend, grasp, lift),
  x(t) = x_0 + sum_k Delta_k s((t - t_k) / D), s(u) = 10u^3 - 15u^4 + 6u^5, so the command is smooth (C2)
  with bell-shaped speed profiles;
* sees the scene `perception_delay` s late, and reacts to the pick object's jump only after a reaction
  delay ~ U(reaction_delay) s;
* has a small tremor (band-limited noise around `tremor_hz`, std `tremor_std` m) and occasional aiming errors
  (probability `slip_prob` per added submovement, std `slip_std` m), which the next decisions correct.

mink differential IK (`mpil.envs.ik.DiffIK`: frame task on the rod tip or gripper TCP, posture task,
configuration and velocity limits, daqp) turns the command into a joint target each control step; the joint
PD (`TELEOP_PD` for pushing, the stiffer `PICK_PD` for picking) tracks it. `push_demo` and `pick_demo` return one
demo as a dict of per-step numpy arrays.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass
from typing import Any, cast

import gymnasium as gym
import numpy as np

from mpil.envs.base import ArmTaskEnv, PandaTorqueEnv
from mpil.envs.box_pushing import BoxPushingEnv
from mpil.envs.control import JointPD, frame_quat, frame_state
from mpil.envs.geometry import ROD_DOWN_QUAT, quat_yaw, wrap_angle
from mpil.envs.pick import OBJECT_HALF, PickShiftEnv
from mpil.envs.registration import BOX_TARGETS

# Stiffer than the RL gains (BOX_PUSHING_PD): the demos come from a position-controlled arm following IK,
# so the rod must follow the command while it pushes a 2 kg box (~6 N of friction). The damping is as high
# as the 50 Hz loop allows: twice these kd values make the light null-space motion of joints 1 and 3 chatter.
TELEOP_PD = JointPD(kp=np.array([250.0, 250.0, 250.0, 250.0, 150.0, 100.0, 30.0]),
                    kd=np.array([10.0, 10.0, 10.0, 10.0, 3.0, 2.0, 1.0]))
# The pick arm lifts the cube from up to 0.7 m out: there joints 2 and 4 carry 1.5-2.6 and 0.9 kg m^2, and
# TELEOP_PD damps them at ~0.25 of critical. Lifting 12 cm in 0.5 s saturated joint 2's 10 Nm and the TCP
# overshot by ~7 cm, then rang at ~1.6 Hz to the end of the episode; a slower lift alone needs 1.0-1.2 s for
# 1 cm, more than late shifts leave. Twice the stiffness and three (two) times the damping on joints 2 (4)
# (damping ratio ~0.5) halve the PD's lag, so a 0.9-s lift stays within 1 cm; the light joints keep
# TELEOP_PD's gains. The price: the stiffer joints follow the tremor more closely (rougher torques).
PICK_PD = JointPD(kp=np.array([250.0, 500.0, 250.0, 400.0, 150.0, 100.0, 30.0]),
                  kd=np.array([10.0, 30.0, 10.0, 20.0, 3.0, 2.0, 1.0]))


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

    decision_period: float = 0.08
    move_duration: float = 0.25  # s of a correction push
    perception_delay: float = 0.1
    reaction_delay: tuple[float, float] = (0.2, 0.35)
    tremor_std: float = 3e-4
    tremor_hz: float = 9.0
    slip_prob: float = 0.05
    slip_std: float = 0.004
    # pushing (`PushOperator`)
    approach_time: float = 0.25  # s for the rod to cross the box to the chosen corner
    transport_base: float = 0.3  # s of a transport move ...
    transport_rate: float = 3.0  # ... plus this many s per m
    blend: float = 0.6  # the last stretch starts when this fraction of the first move is done
    own_weight: float = 1.0  # weight of the box's own diagonal against the final line in the corner choice
    final_stretch: float = 0.13  # m of straight push along the diagonal into the target, at most
    push_preload: float = 0.006  # m the rod aims beyond the final contact: the PD lag that overcomes friction
    # correction nudges (`correction_goal`); the assumed push model against the measured one: the box card
    rotate_rate: float = 13.0  # rad of yaw per m pushed at a wall's end (assumed above the measured ~8.7)
    contact_count: int = 5  # push points per wall, evenly from one end to the other (odd: one at the middle)
    # m of slide along world x per m pushed at a wall's end, for walls facing across the arm (assumed below
    # the measured ~0.25: the final yaw error gains more than the x error loses)
    slide_across: float = 0.05
    contact_tolerance: float = 0.006  # m: farther from the contact point, the rod first moves there ...
    reposition_base: float = 0.3  # ... in this many s ...
    reposition_rate: float = 3.0  # ... plus this many s per m of the way
    reposition_cost: float = 0.05  # weight of the way to a contact against the error it removes
    pos_scale: float = 0.005  # m of position error that weighs as much as ...
    yaw_scale: float = np.deg2rad(2.0)  # ... this much yaw error
    nudge_max: float = 0.04  # m pushed per nudge at most ...
    nudge_min: float = 0.002  # ... and at least
    lag_along: float = 0.002  # m of spring lag pushing along the world x axis (along the arm) ...
    lag_across: float = 0.006  # ... and along y (across it)
    pos_tolerance: float = 0.002  # m and ...
    yaw_tolerance: float = np.deg2rad(1.0)  # ... rad within which the operator holds still
    # picking
    hover_height: float = 0.06
    lift_height: float = 0.12
    approach_base: float = 0.6  # s of an approach move above the cube ...
    approach_rate: float = 1.5  # ... plus this many s per m; faster ones saturate the 10 Nm PD torque
    descend_radius: float = 0.03  # m (x-y) from above the cube at which the descent starts, blending into it
    descend_duration: float = 0.4  # s of the descent to the grasp
    # s of the lift: the PD's lag under a minimum-jerk lift (which turns into overshoot when the lift stops)
    # falls as 1/duration^2; with PICK_PD, 0.8 s passed the commanded height by up to 1.3 cm, 0.9 s by 0.7 cm
    # (100 demos each of seeds 0 and 1)
    lift_duration: float = 0.9
    close_time: float = 0.3  # s of closing the gripper; the lift starts at the first look after it

    def __post_init__(self) -> None:
        for name in ("decision_period", "move_duration", "reposition_base", "approach_base", "descend_duration",
                     "lift_duration", "close_time"):
            if getattr(self, name) <= 0:
                raise ValueError(f"{name} must be > 0 s, got {getattr(self, name)}")
        for name in ("reposition_rate", "slide_across", "approach_rate"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)}")
        if self.contact_count < 3 or self.contact_count % 2 == 0:
            raise ValueError(f"contact_count must be odd and >= 3 (ends and middle of a wall), "
                             f"got {self.contact_count}")
        if not 0.0 <= self.slip_prob <= 1.0:
            raise ValueError(f"slip_prob must be in [0, 1], got {self.slip_prob}")


ROD_REACH = 0.045 - 0.01 - 0.003  # m: rod axis to box centre when touching a wall from inside, minus a margin


def _rot(yaw: float) -> np.ndarray:
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s], [s, c]])


_NORMALS = np.array([[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0], [0.0, -1.0]])


def correction_goal(box_xy: np.ndarray, box_yaw: float, rod_xy: np.ndarray, target: np.ndarray,
                    cfg: OperatorConfig) -> tuple[np.ndarray, float] | None:
    """A correction nudge near the target: where the operator aims the rod tip (x-y, m) and in how many s,
    or None to hold.

    The operator's rule of thumb, in the box frame: a push by s along a wall normal n at offset o along the
    wall's tangent t = n rotated by +90 deg (o = +-ROD_REACH at the wall's ends) moves the box by
    s (n + (o / ROD_REACH) `slide_across` n_y^2 t), n_y the world-y part of n (the slide is seen on walls
    facing across the arm), and turns it by -(o / ROD_REACH) `rotate_rate` s: a push at the middle
    translates only. Of the pushes at `contact_count` points per wall (from end to end) and holding still, it
    takes the one whose predicted error |e - move| / pos_scale + |psi - turn| / yaw_scale plus
    `reposition_cost` x the way to the contact is smallest, with s chosen to null the error the push addresses
    (at most `nudge_max`). The rod first moves to the contact (5 mm inside the wall, in `reposition_base` +
    `reposition_rate` x distance s) if it is not there, and every push aims `lag` further: the arm's spring
    lag under the PD at which the push overcomes friction (larger across the arm than along it).
    """
    rot = _rot(box_yaw)
    e = rot.T @ (target[:2] - box_xy)
    psi = float(wrap_angle(target[2] - box_yaw))
    if np.linalg.norm(e) < cfg.pos_tolerance and abs(psi) < cfg.yaw_tolerance:
        return None
    rod = rot.T @ (rod_xy - box_xy)

    def cost(move: np.ndarray, turn: float) -> float:
        return float(np.linalg.norm(e - move)) / cfg.pos_scale + abs(psi - turn) / cfg.yaw_scale

    best, choice = cost(np.zeros(2), 0.0), None
    for n in _NORMALS:
        tangent = np.array([-n[1], n[0]])
        slide = cfg.slide_across * (rot @ n)[1] ** 2
        for offset in ROD_REACH * np.linspace(-1.0, 1.0, cfg.contact_count):
            rate = -offset / ROD_REACH * cfg.rotate_rate
            want = float(n @ e) if offset == 0.0 else psi / rate
            travel = min(want, cfg.nudge_max)
            if travel < cfg.nudge_min:
                continue  # below what a push through the friction dead zone can do
            contact = ROD_REACH * n + offset * tangent
            move = travel * (n + offset / ROD_REACH * slide * tangent)
            c = cost(move, rate * travel) + cfg.reposition_cost * float(np.linalg.norm(rod - contact)) / cfg.pos_scale
            if c < best:
                best, choice = c, (n, contact, travel)
    if choice is None:
        return None
    n, contact, travel = choice
    if np.linalg.norm(rod - contact) > cfg.contact_tolerance:
        approach = contact - 0.005 * n
        way = float(np.linalg.norm(rod - approach))
        return box_xy + rot @ approach, cfg.reposition_base + cfg.reposition_rate * way
    n_world = rot @ n
    lag = cfg.lag_along * n_world[0] ** 2 + cfg.lag_across * n_world[1] ** 2
    return box_xy + rot @ contact + (lag + travel) * n_world, cfg.move_duration


class PushOperator:
    """The push operator's decisions: a transport push with the rod in a corner of the box, along a path whose
    last stretch runs into the target along the corner's diagonal, then correction nudges (`correction_goal`) until
    the box rests within the tolerances.

    A rod pushing an inner wall slides along it as soon as its motion has a tangential part, but in a corner
    it sits as in a V-groove, and the box trails behind it like a towed sled: it turns until its diagonal
    through that corner points along the motion. So the operator picks the corner whose diagonal, at the
    target's yaw and (weighted by `own_weight`) at the box's yaw, best points from the box to the target, and
    moves the rod first to a waypoint on the line
    through the target along that diagonal, then along the line to the target plus the corner offset: the box
    arrives with (about) the target's yaw. Both moves are minimum-jerk submovements of
    transport_base + transport_rate * distance s, slow enough that the box never outruns the rod.
    """

    def __init__(self, target: np.ndarray, cfg: OperatorConfig) -> None:
        self.target, self.cfg = np.asarray(target, dtype=float), cfg
        self.transport_end: float | None = None

    def decide(self, t: float, box_xy: np.ndarray, box_yaw: float, rod_xy: np.ndarray,
               command: Submovements) -> None:
        """Add the submovements decided at time t from what the operator sees (box pose, rod tip)."""
        cfg, target = self.cfg, self.target
        if self.transport_end is None:
            self._plan(t, box_xy, box_yaw, command)
        elif t >= self.transport_end:
            nudge = correction_goal(box_xy, box_yaw, rod_xy, target, cfg)
            if nudge is not None:
                command.add(t, *nudge)

    def _plan(self, t: float, box_xy: np.ndarray, box_yaw: float, command: Submovements) -> None:
        cfg, target = self.cfg, self.target
        corners = ROD_REACH * np.array([[1.0, 1.0], [-1.0, 1.0], [-1.0, -1.0], [1.0, -1.0]])
        lines = corners @ _rot(target[2]).T / (ROD_REACH * np.sqrt(2))  # diagonals at the target's yaw
        e = target[:2] - box_xy
        # the final line should point where the target lies, and the box's own diagonal too (the rod tows
        # inside the corner's friction cone from the start): the corner that is best on both counts
        own = corners @ _rot(box_yaw).T / (ROD_REACH * np.sqrt(2))
        k = int(np.argmax(lines @ e + cfg.own_weight * (own @ e)))
        corner, line = corners[k], lines[k]
        final = target[:2] + _rot(target[2]) @ corner + cfg.push_preload * line
        start = box_xy + _rot(box_yaw) @ corner
        along = float(line @ (final - start))
        waypoint = final - line * min(cfg.final_stretch, 0.6 * along)
        command.add(t, box_xy + _rot(box_yaw) @ (0.8 * corner), cfg.approach_time)
        onset = t + 0.7 * cfg.approach_time
        first = cfg.transport_base + cfg.transport_rate * float(np.linalg.norm(waypoint - start))
        command.add(onset, waypoint, first)
        onset += cfg.blend * first
        second = cfg.transport_base + cfg.transport_rate * float(np.linalg.norm(final - waypoint))
        command.add(onset, final, second)
        self.transport_end = onset + second


def _demo_rng(seed: int) -> np.random.Generator:
    """The operator's own generator, independent of the env's draws for the same seed."""
    return np.random.default_rng(np.random.SeedSequence([seed, 0x7E1E0]))


def _episode_arrays(records: list[dict[str, Any]]) -> dict[str, np.ndarray]:
    return {k: np.asarray([r[k] for r in records]) for k in records[0]}


def _tool_state(env: PandaTorqueEnv) -> dict[str, np.ndarray]:
    """Joint state (rad, rad/s) and the IK frame's position (m), orientation (wxyz) and linear velocity (m/s)."""
    ee_pos, ee_vel = frame_state(env)
    return {"q": env.q, "qd": env.qdot, "ee_pos": ee_pos, "ee_quat": frame_quat(env), "ee_vel": ee_vel}


def _push_observation(env: BoxPushingEnv, obs: np.ndarray) -> dict[str, np.ndarray]:
    """What a push demo observes of the current state: the env observation, the arm, the box and the target."""
    (box_pos, box_quat), (target_pos, target_quat) = env.box_pose, env.target_pose
    return {"obs": obs, **_tool_state(env), "box_pos": box_pos, "box_quat": box_quat, "target_pos": target_pos,
            "target_quat": target_quat}


def _pick_observation(env: PickShiftEnv, obs: np.ndarray) -> dict[str, np.ndarray]:
    """What a pick demo observes of the current state: the env observation, the arm and the cube."""
    return {"obs": obs, **_tool_state(env), "object_pos": env.object_pos,
            "object_quat": env.data.xquat[env._obj_body].copy()}


def _after_step(observation: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """The observation read after env.step, under `next_<key>` (robomimic's next_obs)."""
    return {f"next_{key}": value for key, value in observation.items()}


def _control(env: gym.Env, ik_target: np.ndarray, dt: float, pd: JointPD) -> tuple[np.ndarray, np.ndarray,
                                                                                    np.ndarray]:
    base = cast(ArmTaskEnv, env.unwrapped)
    q_des, qd_des = base.ik.step(ik_target, ROD_DOWN_QUAT, dt)
    return pd.action(q_des, qd_des, base.q, base.qdot), q_des, qd_des


def push_demo(seed: int, *, target: str = "fixed", duration: float | None = None,
              config: OperatorConfig = OperatorConfig(), pd: JointPD = TELEOP_PD, render: bool = False,
              env_kwargs: dict[str, Any] | None = None) -> dict:
    """One box-pushing demo, seeded, on the env settings `BOX_TARGETS[target]`: "fixed", the imitation task
    (mpil/BoxPushingFixedTarget-v0, 3 s), or "random", the RL benchmark (mpil/BoxPushingDense-v0: random box and
    target poses, 2 s). `duration` (s) overrides the task's episode length.

    Returns per-step arrays (T = duration / 0.02 steps; state entries are taken before the step's action):
    time (T,) s; obs (T, 28) the env observation; q, qd (T, 7) rad, rad/s; ee_pos, ee_vel (T, 3) m, m/s and
    ee_quat (T, 4) wxyz (rod tip); command, command_vel
    (T, 2) m, m/s (the operator's x-y rod-tip command for the step); desired_q, desired_qd (T, 7) (IK);
    action (T, 7) normalised torques; box_pos (T, 3), box_quat (T, 4); target_pos (T, 3), target_quat (T, 4);
    the same state entries read after the step as next_obs, next_q, ..., next_target_quat (next_x[t] is
    x[t + 1], and next_x[-1] the state the episode ends in);
    reward (T,); box distances and success flags after the step; frames (T, H, W, 3) uint8 with `render`;
    and per-episode facts: seed, env_kwargs, final_obs (28,), success, final_x_err/final_y_err (m),
    final_yaw_err (rad), start_distance (m) and start_yaw_diff (rad, in [0, pi]) from the box's start pose to
    the target.
    """
    if target not in BOX_TARGETS:
        raise ValueError(f"target must be one of {sorted(BOX_TARGETS)}, got {target!r}")
    kwargs = dict(BOX_TARGETS[target])
    if duration is not None:
        kwargs["episode_steps"] = int(round(duration / 0.02))
    kwargs.update(env_kwargs or {})
    env = BoxPushingEnv(**kwargs, render_mode="rgb_array" if render else None)
    obs, _ = env.reset(seed=seed)
    rng = _demo_rng(seed)
    dt, steps = env.dt, env.episode_steps
    tip0 = env.rod_tip
    command = Submovements(tip0[:2], config.move_duration)
    shake = tremor(rng, steps, 2, config.tremor_std, config.tremor_hz, dt)
    delay = int(round(config.perception_delay / dt))
    seen: deque[tuple[np.ndarray, float, np.ndarray]] = deque(maxlen=delay + 1)  # box x-y, yaw, rod x-y
    every = max(1, int(round(config.decision_period / dt)))
    env.ik.reset(env.q)
    target_pos, target_quat = env.target_pose
    goal = np.array([*target_pos[:2], quat_yaw(target_quat)])
    box_pos, box_quat = env.box_pose
    start_distance = float(np.linalg.norm(goal[:2] - box_pos[:2]))
    start_yaw_diff = float(abs(wrap_angle(goal[2] - quat_yaw(box_quat))))
    operator = PushOperator(goal, config)
    records: list[dict[str, Any]] = []
    for k in range(steps):
        t = k * dt
        box_pos, box_quat = env.box_pose
        seen.append((box_pos[:2].copy(), quat_yaw(box_quat), env.rod_tip[:2]))
        if k % every == 0:
            count = len(command.deltas)
            operator.decide(t, *seen[0], command)
            if len(command.deltas) > count and rng.random() < config.slip_prob:
                command.deltas[-1] = command.deltas[-1] + rng.normal(0.0, config.slip_std, 2)
        cmd, cmd_vel = command(t + dt)
        cmd = cmd + shake[k]
        action, q_des, qd_des = _control(env, np.append(cmd, tip0[2]), dt, pd)
        record: dict[str, Any] = {"time": t, **_push_observation(env, obs), "command": cmd, "command_vel": cmd_vel,
                                  "desired_q": q_des, "desired_qd": qd_des, "action": action}
        if render:
            record["frames"] = env.render()
        obs, reward, terminated, truncated, info = env.step(action)
        record.update(reward=reward, is_success=info["is_success"], box_goal_pos_dist=info["box_goal_pos_dist"],
                      box_goal_rot_dist=info["box_goal_rot_dist"], **_after_step(_push_observation(env, obs)))
        records.append(record)
    env.close()
    demo: dict[str, Any] = _episode_arrays(records)
    demo.update(seed=seed, env_kwargs=kwargs, final_obs=obs, success=bool(info["is_success"]),
                final_x_err=info["box_goal_x_err"], final_y_err=info["box_goal_y_err"],
                final_yaw_err=info["box_goal_yaw_err"], start_distance=start_distance,
                start_yaw_diff=start_yaw_diff)
    return demo


def pick_demo(seed: int, *, config: OperatorConfig = OperatorConfig(), pd: JointPD = PICK_PD,
              render: bool = False, episode_steps: int = 200, env_kwargs: dict[str, Any] | None = None) -> dict:
    """One pick demo on mpil/PickShift-v0, seeded: approach the cube, re-aim after its jump, grasp, lift.

    Per-step arrays as in `push_demo` with obs (T, 23) and ee_pos/ee_quat/ee_vel of the gripper TCP,
    command (T, 4) = x-y-z (m) and gripper in [-1, 1], action (T, 8), object_pos (T, 3), object_quat (T, 4),
    their post-step next_* entries, held (T,), shifted (T,);
    per-episode facts: seed, shift (2,) m, shift_size m, shift_time s, reaction_delay s, success, final_obs,
    lift_time (s, the look at which the lift starts; NaN without a lift) and lift_goal (3,) m, where it goes.
    """
    env = PickShiftEnv(episode_steps=episode_steps, render_mode="rgb_array" if render else None,
                       **(env_kwargs or {}))
    obs, _ = env.reset(seed=seed)
    rng = _demo_rng(seed)
    dt, steps = env.dt, env.episode_steps
    tcp0 = env.tcp
    move = Submovements(tcp0, config.approach_base)
    grip = Submovements(np.array([1.0]), config.close_time)
    shake = tremor(rng, steps, 3, config.tremor_std, config.tremor_hz, dt)
    reaction = float(rng.uniform(*config.reaction_delay))
    every = max(1, int(round(config.decision_period / dt)))
    env.ik.reset(env.q)
    belief = env.object_pos  # the cube position the operator acts on
    phase, phase_start, noticed = "approach", 0.0, False
    lift_time, lift_goal = float("nan"), np.full(3, np.nan)  # when the lift starts (s) and where it goes (m)
    records: list[dict[str, Any]] = []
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
            near = np.linalg.norm(tcp[:2] - belief[:2]) < config.descend_radius
            if phase == "approach" and near and tcp[2] < above[2] + 0.02:
                phase, phase_start = "descend", t
            elif phase == "descend" and np.linalg.norm(tcp - belief) < 0.008:
                phase, phase_start = "close", t
                grip.add(t, np.array([-1.0]))
            elif phase == "close" and t - phase_start >= config.close_time:
                phase, phase_start = "lift", t
                lift_time, lift_goal = t, belief + np.array([0.0, 0.0, config.lift_height])
            target = {"approach": above, "descend": belief, "close": belief, "lift": lift_goal}[phase]
            if rng.random() < config.slip_prob and phase == "approach":
                target = target + rng.normal(0.0, config.slip_std, 3)
            way = float(np.linalg.norm(target - move.end_point))
            if way > 1e-4:
                duration = {"approach": config.approach_base + config.approach_rate * way,
                            "lift": config.lift_duration}.get(phase, config.descend_duration)
                move.add(t, target, duration)
        cmd, cmd_vel = move(t + dt)
        cmd = cmd + shake[k]
        g, _ = grip(t + dt)
        action, q_des, qd_des = _control(env, cmd, dt, pd)
        action = np.append(action, np.clip(g[0], -1.0, 1.0))
        record: dict[str, Any] = {"time": t, **_pick_observation(env, obs), "command": np.append(cmd, g[0]),
                                  "command_vel": cmd_vel, "desired_q": q_des, "desired_qd": qd_des, "action": action}
        if render:
            record["frames"] = env.render()
        obs, reward, terminated, truncated, info = env.step(action)
        record.update(reward=reward, held=info["held"], shifted=info["shifted"], is_success=info["is_success"],
                      **_after_step(_pick_observation(env, obs)))
        records.append(record)
    env.close()
    demo: dict[str, Any] = _episode_arrays(records)
    demo.update(seed=seed, shift=env.shift.copy(), shift_size=float(np.linalg.norm(env.shift)),
                shift_time=env.shift_time, reaction_delay=reaction, success=bool(info["is_success"]), final_obs=obs,
                object_half_size=OBJECT_HALF, lift_time=lift_time, lift_goal=lift_goal)
    return demo
