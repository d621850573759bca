"""Common machinery of the Panda torque-controlled environments: action path, seeding, rendering.

Action path of the reference box-pushing env (environments.md Sec. 1.2): the first 7 action entries are
normalised joint torques in [-1, 1]; a = 10 clip(action) Nm, the applied torque is
u = clip(a + qfrc_bias, -q_torque_max, q_torque_max) (gravity/Coriolis compensation read once per control
step), then the MJCF force range (87/12 Nm) binds; u is held for 10 physics steps of 0.002 s (50 Hz control).
"""

from __future__ import annotations

import gymnasium as gym
import mujoco
import numpy as np

from mpil.envs.scene import ARM_JOINTS

TORQUE_SCALE = 10.0  # Nm per unit of normalised action
Q_TORQUE_MAX = np.array([90.0, 90.0, 90.0, 90.0, 12.0, 12.0, 12.0])  # Nm, environments.md Sec. 1.4
FRAME_SKIP = 10  # physics steps per control step
CONTROL_DT = 0.02  # s (50 Hz)


class PandaTorqueEnv(gym.Env):
    """Base class: owns the MjModel/MjData, applies normalised joint torques, renders offscreen.

    Subclasses set `observation_space`, `action_space` (first 7 entries: joint torques) and implement
    `reset`/`step`. `render_mode="rgb_array"` renders camera `camera` at `width` x `height` pixels.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 50}

    def __init__(self, model: mujoco.MjModel, *, render_mode: str | None = None, width: int = 480,
                 height: int = 360, camera: str = "front") -> None:
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        if abs(model.opt.timestep * FRAME_SKIP - CONTROL_DT) > 1e-12:
            raise ValueError(f"model timestep must be {CONTROL_DT / FRAME_SKIP} s, got {model.opt.timestep}")
        self.model = model
        self.data = mujoco.MjData(model)
        self.render_mode = render_mode
        self.width, self.height, self.camera = int(width), int(height), camera
        self._renderer: mujoco.Renderer | None = None
        self.arm_qpos = np.array([model.jnt_qposadr[model.joint(j).id] for j in ARM_JOINTS])
        self.arm_dof = np.array([model.jnt_dofadr[model.joint(j).id] for j in ARM_JOINTS])
        self.dt = CONTROL_DT

    @property
    def q(self) -> np.ndarray:
        """Arm joint positions (7,), rad."""
        return self.data.qpos[self.arm_qpos].copy()

    @property
    def qdot(self) -> np.ndarray:
        """Arm joint velocities (7,), rad/s."""
        return self.data.qvel[self.arm_dof].copy()

    def _simulate(self, torque_action: np.ndarray) -> np.ndarray:
        """Apply normalised torques (7,) with gravity compensation for one control step; returns a (Nm)."""
        a = TORQUE_SCALE * np.clip(torque_action, -1.0, 1.0)
        bias = self.data.qfrc_bias[self.arm_dof]
        self.data.ctrl[:7] = np.clip(a + bias, -Q_TORQUE_MAX, Q_TORQUE_MAX)
        mujoco.mj_step(self.model, self.data, nstep=FRAME_SKIP)
        return a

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
