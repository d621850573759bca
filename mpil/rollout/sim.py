"""Trajectory execution in the simulator, shared by evaluation and RL: ProDMP parameters -> desired trajectory
-> PD tracking (`mpil.envs.control`) -> env steps.

The reference MP wrapper (environments.md Sec. 1.8-1.9): desired positions and velocities at the control
times t_1..t_T (t = 0 excluded) from the initial condition (t_0, y_0, dy_0), tracked by the joint PD.
Replanning every k steps starts the next segment at t = steps_so_far dt from the last *desired* state
(condition_on_desired, the reference setting) or from the measured state.

Spaces of the ProDMP:
* "joint": the env's joints `env.q` (rad): the 7 arm joints, or the hopper's 3 (with `HOPPER_JUMP_PD`); on the
  pick env the gripper then comes from a `gripper` rule (e.g. `PickShiftEnv.scripted_grip`), not the plan;
* "xy": the env's IK frame (rod tip or gripper TCP) in x-y (m), height and orientation held at their start
  values; mink differential IK (`DiffIK.step`) turns each desired point into a joint target and velocity;
* "xyz": the IK frame in x-y-z (m), orientation held, through the same IK; on the pick env the gripper comes
  from a `gripper` rule as in "joint";
* "xyz_gripper": the IK frame in x-y-z (m) plus the gripper command in [-1, 1] (pick env only);
* "joint_gripper": the 7 arm joints (rad) plus the gripper command in [-1, 1] (pick env only).

`execute_plans` runs any source of plans (a network, recorded commands) this way; `execute_prodmp` is it
with ProDMP parameters; `CommandTracker` is its per-step conversion of a command to the env's action, which
the LeRobot envs (`mpil.lerobot.envs`) step with.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, cast

import gymnasium as gym
import numpy as np
import torch

from mpil.envs.base import ArmTaskEnv, TaskEnv
from mpil.envs.control import (ARM_ONLY_SPACES, BOX_PUSHING_PD, SPACE_DOF, JointPD, Space, frame_quat, frame_state,
                               measured_state)
from mpil.mp import ProDMP


@dataclass
class Rollout:
    """Per-step record of one execution (T control steps; arrays are numpy float64).

    observations (T+1, O); actions (T, A) as sent to env.step; rewards (T,); desired_pos/desired_vel (T, D) in
    the ProDMP's space (units of the space, per s); desired_q/desired_qd (T, 7) rad, rad/s; q/qd (T+1, 7)
    measured; plan_steps: the step index at which each segment was planned; infos: env info per step;
    plan_start_pos / plan_start_vel (K, D): each plan's position and velocity at its own initial time.
    """

    observations: np.ndarray
    actions: np.ndarray
    rewards: np.ndarray
    desired_pos: np.ndarray
    desired_vel: np.ndarray
    desired_q: np.ndarray
    desired_qd: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    plan_steps: list[int]
    infos: list[dict[str, Any]] = field(default_factory=list)
    terminated: bool = False
    truncated: bool = False
    plan_start_pos: np.ndarray | None = None
    plan_start_vel: np.ndarray | None = None

    @property
    def episode_return(self) -> float:
        """Sum of the rewards."""
        return float(self.rewards.sum())

    @property
    def success(self) -> bool:
        """The env's success flag at the last step."""
        return bool(self.infos and self.infos[-1].get("is_success", False))


ParamSource = torch.Tensor | np.ndarray | Callable[[np.ndarray, float], torch.Tensor | np.ndarray]
# plan(step, obs, init_pos, init_vel, times) -> desired positions and velocities (n + 1, D) at times (n + 1,) s, of
# which times[0] = step dt is the plan's init_time (where init_pos, init_vel hold) and times[1:] the control steps
Plan = Callable[[int, np.ndarray, np.ndarray, np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]


class CommandTracker:
    """One command of `space` per control step -> the env's action, as `execute_plans` executes plans: the
    joint spaces track the commanded joints, the task spaces the IK's joint target for the commanded point
    (space "xy" at the IK frame's height at construction), all with the joint PD `pd`.

    Build it right after the env's reset: it takes the frame's start height and orientation (or holds
    `orientation`, wxyz) and resets the IK to the current joints.
    """

    def __init__(self, env: gym.Env, space: Space, pd: JointPD, orientation: np.ndarray | None = None) -> None:
        if space not in SPACE_DOF:
            raise ValueError(f"space must be one of {tuple(SPACE_DOF)}, got {space!r}")
        self.base, self.space, self.pd = cast(ArmTaskEnv, env.unwrapped), space, pd
        if space not in ("joint", "joint_gripper"):  # task spaces hold the IK frame's start height and orientation
            self.pos0, _ = frame_state(env)
            self.quat0 = frame_quat(env) if orientation is None else np.asarray(orientation, dtype=float)
            self.base.ik.reset(self.base.q)

    def action(self, pos: np.ndarray, vel: np.ndarray,
               gripper: float | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The env action for the command position `pos` and velocity `vel` (D,) (units of the space, per s),
        with the gripper command `gripper` in [-1, 1] appended for plans of the arm only; and the joint target
        q_des (7,) rad, qd_des (7,) rad/s it tracks. Advances the IK by one control step in the task spaces."""
        base = self.base
        if self.space in ("joint", "joint_gripper"):
            q_des, qd_des = pos[:7], vel[:7]
        else:
            target = np.concatenate([pos[:2], [self.pos0[2]]]) if self.space == "xy" else pos[:3]
            q_des, qd_des = base.ik.step(target, self.quat0, base.dt)
        action = self.pd.action(q_des, qd_des, base.q, base.qdot)
        if self.space in ("xyz_gripper", "joint_gripper"):
            action = np.append(action, np.clip(pos[-1], -1.0, 1.0))
        elif gripper is not None:
            action = np.append(action, np.clip(gripper, -1.0, 1.0))
        return action, q_des, qd_des


def execute_prodmp(env: gym.Env, mp: ProDMP, params: ParamSource, *, obs: np.ndarray, space: Space = "joint",
                   pd: JointPD = BOX_PUSHING_PD, replan_every: int | None = None,
                   condition_on_desired: bool = True, num_steps: int | None = None) -> Rollout:
    """Run ProDMP trajectories in a freshly reset `env` (whose last observation is `obs`) until it ends.

    Args:
        mp: ProDMP with mp.num_dof == SPACE_DOF[space] (env.q.size for "joint") and mp.duration covering the
            executed time (s).
        params: a parameter vector (P,) (DoF-major [w_1..w_M, g] per DoF), or a policy
            `params(obs, t) -> (P,)` asked at every (re)planning time t (s) with the latest observation.
        replan_every: plan a new segment every this many control steps (None: one plan for the episode).
        condition_on_desired: start a replanned segment from the last desired state (else the measured one).
        num_steps: control steps to run at most (default: until the env terminates or truncates).
    """
    base = cast(TaskEnv, env.unwrapped)
    if space in SPACE_DOF:  # an unknown space is named by execute_plans
        dof = base.q.size if space == "joint" else SPACE_DOF[space]
        if mp.num_dof != dof:
            raise ValueError(f"mp.num_dof must be {dof} for space {space!r}, got {mp.num_dof}")
    limit = base.episode_steps if num_steps is None else int(num_steps)
    if mp.duration < limit * base.dt - 1e-9:
        raise ValueError(f"mp.duration ({mp.duration} s) must cover {limit} steps of {base.dt} s")
    policy = params if callable(params) else (lambda _obs, _t: params)

    def plan(step: int, last_obs: np.ndarray, init_pos: np.ndarray, init_vel: np.ndarray,
             times: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        p = torch.as_tensor(np.asarray(policy(last_obs, float(times[0]))), dtype=torch.float64)
        traj = mp.trajectory(p, torch.as_tensor(times), init_time=float(times[0]),
                             init_pos=torch.as_tensor(init_pos, dtype=torch.float64),
                             init_vel=torch.as_tensor(init_vel, dtype=torch.float64))
        return traj.pos.numpy(), traj.vel.numpy()

    return execute_plans(env, plan, obs=obs, space=space, pd=pd, replan_every=replan_every,
                         condition_on_desired=condition_on_desired, num_steps=num_steps)


def execute_plans(env: gym.Env, plan: Plan, *, obs: np.ndarray, space: Space = "joint",
                  pd: JointPD = BOX_PUSHING_PD, replan_every: int | None = None, condition_on_desired: bool = True,
                  num_steps: int | None = None, orientation: np.ndarray | None = None,
                  observe: Callable[[gym.Env], None] | None = None,
                  gripper: Callable[[gym.Env], float] | None = None) -> Rollout:
    """Run the plans of `plan` (any trajectory source: a ProDMP, a network, recorded commands) in a freshly
    reset `env` (whose last observation is `obs`) until it ends; see `Plan` for what it is asked.

    Args:
        replan_every, condition_on_desired, num_steps: as for `execute_prodmp`. The first plan starts from
            the measured state (velocity as measured).
        orientation: wxyz orientation the IK holds the frame at in the task spaces (default: its start one).
        observe: called with the env before every control step (before the step's plan), e.g. to record
            the observations a policy reads.
        gripper: the gripper command in [-1, 1] of each step, called with the env before the step: needed in
            space "joint" on an env with a gripper action (8 entries), whose plans command the arm only.
    Returns the `Rollout`, with each plan's initial point in plan_start_pos / plan_start_vel (K, D), so the
    jumps at the replanning instants are plan_start_pos[k] - desired_pos[plan_steps[k] - 1] (k >= 1).
    """
    base = cast(ArmTaskEnv, env.unwrapped)  # its `ik` is read in the task spaces only
    if space not in SPACE_DOF:
        raise ValueError(f"space must be one of {tuple(SPACE_DOF)}, got {space!r}")
    has_gripper = base.action_space.shape[0] == 8
    if space in ("xyz_gripper", "joint_gripper") and not has_gripper:
        raise ValueError(f"space {space!r} needs an env with a gripper action (8 entries)")
    if gripper is not None and space not in ARM_ONLY_SPACES:
        raise ValueError(f"gripper= is for plans of the arm only (space 'joint' or 'xyz'); space {space!r} plans "
                         "the gripper")
    if space in ARM_ONLY_SPACES and has_gripper and gripper is None:
        raise ValueError(f"space {space!r} on an env with a gripper action needs gripper= (the gripper rule)")
    if gripper is not None and not has_gripper:
        raise ValueError("gripper= needs an env with a gripper action (8 entries)")
    if replan_every is not None and replan_every < 1:
        raise ValueError(f"replan_every must be >= 1 or None, got {replan_every}")
    dt = base.dt
    limit = base.episode_steps if num_steps is None else int(num_steps)
    segment = limit if replan_every is None else replan_every

    tracker = CommandTracker(env, space, pd, orientation)
    record: dict[str, list] = {k: [] for k in ("actions", "rewards", "dpos", "dvel", "dq", "dqd", "infos")}
    observations, qs, qds, plan_steps, starts = [obs], [base.q], [base.qdot], [], []
    desired = None
    terminated = truncated = False
    step = 0
    dof = base.q.size if space == "joint" else SPACE_DOF[space]
    while step < limit and not (terminated or truncated):
        if observe is not None:
            observe(env)
        # plan a segment from the initial condition at t = step dt
        init_pos, init_vel = desired if (desired is not None and condition_on_desired) else measured_state(env, space)
        n = min(segment, limit - step)
        plan_pos, plan_vel = plan(step, observations[-1], init_pos, init_vel, np.arange(step, step + n + 1) * dt)
        if np.shape(plan_pos) != (n + 1, dof) or np.shape(plan_vel) != (n + 1, dof):
            raise ValueError(f"a plan must give positions and velocities of shape ({n + 1}, {dof}), got "
                             f"{np.shape(plan_pos)} and {np.shape(plan_vel)}")
        plan_steps.append(step)
        starts.append((plan_pos[0], plan_vel[0]))
        for k in range(1, n + 1):
            y, v = plan_pos[k], plan_vel[k]
            if k > 1 and observe is not None:
                observe(env)
            action, q_des, qd_des = tracker.action(y, v, None if gripper is None else gripper(env))
            o, r, terminated, truncated, info = env.step(action)
            for key, val in zip(record, (action, r, y, v, q_des, qd_des, info)):
                record[key].append(val)
            observations.append(o)
            qs.append(base.q)
            qds.append(base.qdot)
            step += 1
            desired = (y, v)
            if terminated or truncated:
                break
    stack = lambda key: np.asarray(record[key], dtype=float)  # noqa: E731
    return Rollout(np.asarray(observations), stack("actions"), stack("rewards"), stack("dpos"), stack("dvel"),
                   stack("dq"), stack("dqd"), np.asarray(qs), np.asarray(qds), plan_steps, record["infos"],
                   terminated, truncated, np.asarray([p for p, _ in starts]), np.asarray([v for _, v in starts]))
