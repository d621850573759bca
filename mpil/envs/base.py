"""Common machinery of the mpil MuJoCo environments: action checks, physics stepping, seeding, rendering.

`MujocoTaskEnv` is the shared base of every mpil env (box pushing, picking, hopper jump): it owns the
MjModel/MjData, rejects malformed actions before they reach MuJoCo, steps the physics `frame_skip` times per
control step and reports a failed simulation (MuJoCo's NaN/Inf/huge-value warnings on qpos, qvel or qacc,
after which MuJoCo resets the state, or a non-finite state) instead of going on silently.

`PandaTorqueEnv` adds the action path of the reference box-pushing env (environments.md Sec. 1.2): the first 7
action entries are normalised joint torques in [-1, 1]; a = 10 clip(action) Nm, the applied torque is
u = clip(a + qfrc_bias, -q_torque_max, q_torque_max) (gravity/Coriolis compensation read once per control
step), then the MJCF force range (87/12 Nm) binds; u is held for 10 physics steps of 0.002 s (50 Hz control).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, Protocol

import gymnasium as gym
import mujoco
import numpy as np

from mpil.envs.scene import ARM_JOINTS

if TYPE_CHECKING:
    from mpil.envs.ik import DiffIK

TORQUE_SCALE = 10.0  # Nm per unit of normalised action
Q_TORQUE_MAX = np.array([90.0, 90.0, 90.0, 90.0, 12.0, 12.0, 12.0])  # Nm, environments.md Sec. 1.4
FRAME_SKIP = 10  # physics steps per control step
CONTROL_DT = 0.02  # s (50 Hz)
# reward of a control step whose simulation failed (environments.md Sec. 1.2, item 4); the episode ends there
SIMULATION_FAILURE_REWARD = -50.0
# MuJoCo's instability warnings; each makes mj_step reset the state to the model's defaults
_UNSTABLE = (mujoco.mjtWarning.mjWARN_BADQPOS, mujoco.mjtWarning.mjWARN_BADQVEL, mujoco.mjtWarning.mjWARN_BADQACC)


class MujocoTaskEnv(gym.Env):
    """Base class of the mpil envs: MjModel/MjData, action checks, physics stepping, offscreen rendering.

    Subclasses set `observation_space` and `action_space` and implement `reset`/`step`, passing the action
    through `check_action` first. `render_mode="rgb_array"` renders camera `camera` at `width` x `height` pixels.

    Args:
        model: the compiled scene. frame_skip: physics steps per control step.
        control_dt: the control period (s) the scene must give, model.opt.timestep * frame_skip.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 50}

    def __init__(self, model: mujoco.MjModel, *, frame_skip: int, control_dt: float, render_mode: str | None = None,
                 width: int = 480, height: int = 360, camera: str | int = -1) -> None:
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        if abs(model.opt.timestep * frame_skip - control_dt) > 1e-12:
            raise ValueError(f"model timestep must be {control_dt / frame_skip} s, got {model.opt.timestep}")
        self.model = model
        self.data = mujoco.MjData(model)
        self.frame_skip = int(frame_skip)
        self.dt = float(control_dt)
        self.render_mode = render_mode
        self.width, self.height, self.camera = int(width), int(height), camera
        self._renderer: mujoco.Renderer | None = None

    def check_action(self, action: np.ndarray) -> np.ndarray:
        """`action` as a float64 array of the action space's shape; ValueError if it has another shape or is not
        finite (MuJoCo would drop a NaN control with a printed warning, and a longer action would be cut)."""
        a = np.asarray(action, dtype=np.float64)
        shape = self.action_space.shape
        if a.shape != shape:
            raise ValueError(f"action must have shape {shape}, got {a.shape}")
        if not np.all(np.isfinite(a)):
            raise ValueError(f"action must be finite, got {a}")
        return a

    def _step_physics(self) -> bool:
        """Run `frame_skip` physics steps with the current controls; False if the simulation failed.

        Failure is one of MuJoCo's instability warnings during these steps (MuJoCo then resets the state) or a
        non-finite qpos/qvel afterwards.
        """
        before = [self.data.warning[w].number for w in _UNSTABLE]
        mujoco.mj_step(self.model, self.data, nstep=self.frame_skip)
        after = [self.data.warning[w].number for w in _UNSTABLE]
        return after == before and bool(np.all(np.isfinite(self.data.qpos)) and np.all(np.isfinite(self.data.qvel)))

    def render(self) -> np.ndarray | None:
        """An RGB frame (height, width, 3) uint8 from the offscreen renderer, or None without render_mode."""
        if self.render_mode is None:
            return None
        if self._renderer is None:
            self._renderer = mujoco.Renderer(self.model, self.height, self.width)
        self._renderer.update_scene(self.data, camera=self.camera)
        return self._renderer.render()

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None


class TaskEnv(Protocol):
    """What the executors read of an unwrapped mpil env (`env.unwrapped`, which gymnasium types as a plain
    `gym.Env`): MuJoCo's model and data, the control period (s), the episode length, the box action space and
    the joint state (`q`, `qdot`)."""

    model: Any  # mujoco.MjModel
    data: Any  # mujoco.MjData
    dt: float
    episode_steps: int
    action_space: gym.spaces.Box

    @property
    def q(self) -> np.ndarray: ...

    @property
    def qdot(self) -> np.ndarray: ...


class ArmTaskEnv(TaskEnv, Protocol):
    """A Panda env (box pushing, picking): also its differential IK, whose `frame` names the IK frame site."""

    ik: DiffIK


class PandaTorqueEnv(MujocoTaskEnv):
    """Panda envs: applies normalised joint torques with gravity compensation at 50 Hz.

    The first 7 entries of `action_space` are the joint torques; `_simulate` returns the scaled torque and
    whether the simulation went well (`MujocoTaskEnv._step_physics`).
    """

    def __init__(self, model: mujoco.MjModel, *, render_mode: str | None = None, width: int = 480,
                 height: int = 360, camera: str = "front") -> None:
        super().__init__(model, frame_skip=FRAME_SKIP, control_dt=CONTROL_DT, render_mode=render_mode,
                         width=width, height=height, camera=camera)
        self.arm_qpos = np.array([model.jnt_qposadr[model.joint(j).id] for j in ARM_JOINTS])
        self.arm_dof = np.array([model.jnt_dofadr[model.joint(j).id] for j in ARM_JOINTS])

    @property
    def q(self) -> np.ndarray:
        """Arm joint positions (7,), rad."""
        return self.data.qpos[self.arm_qpos].copy()

    @property
    def qdot(self) -> np.ndarray:
        """Arm joint velocities (7,), rad/s."""
        return self.data.qvel[self.arm_dof].copy()

    def _simulate(self, torque_action: np.ndarray) -> tuple[np.ndarray, bool]:
        """Apply normalised torques (7,) with gravity compensation for one control step.

        Returns a (7,) Nm, the torque before compensation that the energy terms use, and False if the
        simulation failed.
        """
        a = TORQUE_SCALE * np.clip(torque_action, -1.0, 1.0)
        bias = self.data.qfrc_bias[self.arm_dof]
        self.data.ctrl[:7] = np.clip(a + bias, -Q_TORQUE_MAX, Q_TORQUE_MAX)
        return a, self._step_physics()
