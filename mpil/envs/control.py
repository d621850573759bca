"""Joint PD tracking and the state of the IK frame: numpy only, so the teleop builder runs without torch.

The reference MP wrapper's tracking law (environments.md Sec. 1.8-1.9): at each control step the joint PD
u = clip((Kp (q_des - q) + Kd (qdot_des - qdot)) / 10, -1, 1) becomes the normalised torque action (the env
adds gravity compensation).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal, cast

import gymnasium as gym
import mujoco
import numpy as np

from mpil.envs.base import TORQUE_SCALE, ArmTaskEnv, TaskEnv
from mpil.envs.hopper_jump import GEAR, PD_KD, PD_KP
from mpil.envs.scene import FINGER_MAX

Space = Literal["joint", "xy", "xyz", "xyz_gripper", "joint_gripper"]
SPACE_DOF = {"joint": 7, "xy": 2, "xyz": 3, "xyz_gripper": 4, "joint_gripper": 8}
ARM_ONLY_SPACES = ("joint", "xyz")  # plans of the arm alone: on an env with a gripper, a rule commands it


@dataclass(frozen=True)
class JointPD:
    """Joint PD gains: kp (D,) Nm/rad and kd (D,) Nm s/rad, applied through the env's torque per unit action
    `torque_scale` (Nm; 10 for the Panda envs, the motor gear 200 for the hopper)."""

    kp: np.ndarray
    kd: np.ndarray
    torque_scale: float = TORQUE_SCALE

    def action(self, q_des: np.ndarray, qd_des: np.ndarray, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """Normalised torque action (D,) in [-1, 1]: the PD torque saturates at +-torque_scale Nm per joint."""
        return np.clip((self.kp * (q_des - q) + self.kd * (qd_des - qd)) / self.torque_scale, -1.0, 1.0)


# box-pushing gains of the reference ProDMP config, p = 0.01 [120 120 120 120 50 30 10], d = 0.01 [10 10 10 10 6
# 5 3], times the env's torque scale 10 (environments.md Sec. 1.8)
BOX_PUSHING_PD = JointPD(kp=np.array([12.0, 12.0, 12.0, 12.0, 5.0, 3.0, 1.0]),
                         kd=np.array([1.0, 1.0, 1.0, 1.0, 0.6, 0.5, 0.3]))
# Meta-World's P-controller (environments.md Sec. 1.8: [(xyz_des - xyz) 100, gripper_des], x in m): on the cm
# coordinates of `MetaWorldEpisodicEnv.q` Kp 1, no damping, no torque scale; its finger coordinate reads 0, so
# the finger command passes through
METAWORLD_P = JointPD(kp=np.ones(4), kd=np.zeros(4), torque_scale=1.0)
# hopper gains p 1.0, d 0.1 in normalised action on the 3 joints (environments.md Sec. 1.8), in Nm via the gear
HOPPER_JUMP_PD = JointPD(kp=np.full(3, PD_KP * GEAR), kd=np.full(3, PD_KD * GEAR), torque_scale=GEAR)


def frame_state(env: gym.Env) -> tuple[np.ndarray, np.ndarray]:
    """Position (3,) m and linear velocity (3,) m/s (world frame) of the env's IK frame site."""
    base = cast(ArmTaskEnv, env.unwrapped)
    site = base.model.site(base.ik.frame).id
    vel = np.zeros(6)
    mujoco.mj_objectVelocity(base.model, base.data, mujoco.mjtObj.mjOBJ_SITE, site, vel, 0)
    return base.data.site_xpos[site].copy(), vel[3:].copy()


def frame_quat(env: gym.Env) -> np.ndarray:
    """Orientation (4,) wxyz (world frame) of the env's IK frame site."""
    base = cast(ArmTaskEnv, env.unwrapped)
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, base.data.site_xmat[base.model.site(base.ik.frame).id])
    return quat


def measured_state(env: gym.Env, space: Space) -> tuple[np.ndarray, np.ndarray]:
    """The current state of the env in the ProDMP's space: position (D,), velocity (D,)."""
    base = cast(TaskEnv, env.unwrapped)
    if space == "joint":
        return base.q, base.qdot
    grip = 2.0 * float(base.data.ctrl[7]) / FINGER_MAX - 1.0 if space.endswith("gripper") else 0.0
    if space == "joint_gripper":  # the commanded opening, in [-1, 1]
        return np.append(base.q, grip), np.append(base.qdot, 0.0)
    pos, vel = frame_state(env)
    if space == "xy":
        return pos[:2], vel[:2]
    if space == "xyz":
        return pos, vel
    return np.append(pos, grip), np.append(vel, 0.0)
