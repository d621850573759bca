"""Picking an object that jumps once to a new position (dissertation Sec. 3.5.4, Table 3.3).

The Panda with its two-finger gripper picks a 4 cm cube (0.1 kg) from the table. At a random moment of the
motion, `shift_time` ~ U(SHIFT_TIME_RANGE) s, the cube jumps to a new position `shift` m away: the size is
drawn from N(0.228, 0.056) m (the 22.8 +- 5.6 shift distances of Table 3.3, read as cm) clipped to
SHIFT_SIZE_RANGE, the direction uniformly among those that keep the cube in OBJECT_RANGE. Episodes last
`episode_steps` control steps (200 = 4 s). Success (last step): the cube is held (both finger pads touch it)
and lifted at least LIFT_HEIGHT above its resting height.

Action (8,) in [-1, 1]: normalised joint torques (7, the box-pushing path of `mpil.envs.base`) and the
gripper command g: each finger's position servo targets FINGER_MAX (g + 1) / 2 m (-1 closed, 1 open).
Observation (23,): q (7, rad), qdot (7, rad/s), finger positions (2, m), cube position (3, m), quaternion
(4, wxyz). `scripted_grip` is the gripper of policies that plan the arm only (the dissertation's 7-DoF
joint-space ProDMP): closed while the cube is between the open fingers or held. The shaped reward (ours; the
reference has no Panda picking task) is -clip(|tcp - cube|, 0.01, inf) + 2 held min(lift / LIFT_HEIGHT, 1)
- 5e-4 sum(a^2) per step; a step whose simulation fails ends the episode with reward -50, as in box pushing.
Besides MuJoCo's instability warnings, a cube faster than OBJECT_SPEED_LIMIT counts as a failed simulation: a
contact blow-up under a wild command can fling it metres away without any warning.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import mujoco
import numpy as np

from mpil.envs.base import SIMULATION_FAILURE_REWARD, PandaTorqueEnv
from mpil.envs.geometry import ROD_DOWN_QUAT
from mpil.envs.ik import NEUTRAL_Q, DiffIK
from mpil.envs.scene import FINGER_JOINTS, FINGER_MAX, TABLE_TOP_Z, compile_xml, panda_xml

OBJECT_HALF = 0.02  # m, half side of the cube
OBJECT_RANGE = np.array([[0.35, -0.35], [0.7, 0.35]])  # m, x-y range of the cube before and after the shift
SHIFT_MEAN, SHIFT_STD = 0.228, 0.056  # m (Table 3.3)
SHIFT_SIZE_RANGE = (0.1, 0.35)  # m; every point of OBJECT_RANGE has room for 0.35 m in some direction
SHIFT_TIME_RANGE = (0.4, 1.4)  # s, while the hand is still on its way to the cube
LIFT_HEIGHT = 0.05  # m
TCP_START = np.array([0.45, 0.0, 0.3])  # m, the gripper starts above the table, pointing down, open
# `scripted_grip` closes while the TCP is this close to the cube centre: within 1 cm in x-y (the cube's half side
# minus a pad's half width, so both 2-cm pads land on the cube's faces; wider, a closing pad strikes its edge and
# knocks it away) and within 1 cm in height (the pads reach 9 mm below the TCP: at 1 cm above the centre they
# still hold the cube's upper half)
GRASP_XY, GRASP_Z = 0.01, 0.01  # m
# m/s: the arm moves the cube at well under 2 m/s (the TCP's top speed); a faster cube is a contact blow-up (seen:
# sampled commands that flung it 13-16 m within an episode without a MuJoCo warning)
OBJECT_SPEED_LIMIT = 5.0
_OBJECT_Z = TABLE_TOP_Z + OBJECT_HALF


def pick_xml() -> str:
    """The pick scene: table, gripper Panda, free cube `object`."""
    cube = (f'<body name="object" pos="0.5 0 {_OBJECT_Z}"><freejoint name="object_joint"/>'
            f'<geom name="object" type="box" size="{OBJECT_HALF} {OBJECT_HALF} {OBJECT_HALF}" mass="0.1" '
            'friction="1.0 0.005 0.0001" rgba="0.2 0.4 0.9 1"/></body>')
    return panda_xml("gripper", objects=cube, name="pick_shift")


class PickShiftEnv(PandaTorqueEnv):
    """Pick a cube that jumps once; see the module docstring.

    `reset(options={"object": (x, y), "shift": (dx, dy), "shift_time": t})` sets any of the draws by hand.
    """

    def __init__(self, *, episode_steps: int = 200, render_mode: str | None = None, width: int = 480,
                 height: int = 360, camera: str = "front") -> None:
        if episode_steps < 1:
            raise ValueError(f"episode_steps must be >= 1, got {episode_steps}")
        super().__init__(compile_xml(pick_xml()), render_mode=render_mode, width=width, height=height, camera=camera)
        self.episode_steps = int(episode_steps)
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (23,), np.float64)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (8,), np.float32)
        self.ik = DiffIK("gripper", "tcp")
        m = self.model
        self._obj_qpos = m.jnt_qposadr[m.joint("object_joint").id]
        self._obj_dof = m.jnt_dofadr[m.joint("object_joint").id]
        self._obj_body, self._obj_geom = m.body("object").id, m.geom("object").id
        self._pads = (m.geom("finger1_pad").id, m.geom("finger2_pad").id)
        self._finger_qpos = np.array([m.jnt_qposadr[m.joint(j).id] for j in FINGER_JOINTS])
        self._tcp = m.site("tcp").id
        self.steps = 0
        self.shift: np.ndarray = np.zeros(2)
        self.shift_time = 0.0
        self.shifted = False

    @property
    def object_pos(self) -> np.ndarray:
        """Cube position (3,) m."""
        return self.data.xpos[self._obj_body].copy()

    @property
    def object_quat(self) -> np.ndarray:
        """Cube orientation (4,) wxyz."""
        return self.data.xquat[self._obj_body].copy()

    @property
    def tcp(self) -> np.ndarray:
        """Gripper TCP position (3,) m."""
        return self.data.site_xpos[self._tcp].copy()

    def held(self) -> bool:
        """Both finger pads touch the cube."""
        touching = set()
        for c in self.data.contact[: self.data.ncon]:
            pair = {c.geom1, c.geom2}
            if self._obj_geom in pair:
                touching |= pair & set(self._pads)
        return len(touching) == 2

    def scripted_grip(self) -> float:
        """The scripted gripper command in [-1, 1]: closed (-1) while the cube is held or the TCP is within
        GRASP_XY (x-y) and GRASP_Z (height) of its centre, open (1) otherwise; stateless, so it reopens when
        the cube jumps away from an empty grasp."""
        offset = self.tcp - self.object_pos
        near = np.linalg.norm(offset[:2]) <= GRASP_XY and abs(offset[2]) <= GRASP_Z
        return -1.0 if near or self.held() else 1.0

    def _obs(self) -> np.ndarray:
        d = self.data
        return np.concatenate([self.q, self.qdot, d.qpos[self._finger_qpos], d.xpos[self._obj_body],
                               d.xquat[self._obj_body]])

    def _sample_shift(self, start: np.ndarray) -> np.ndarray:
        """A shift (2,) m of size ~ N(SHIFT_MEAN, SHIFT_STD) clipped, keeping the cube in OBJECT_RANGE."""
        size = float(np.clip(self.np_random.normal(SHIFT_MEAN, SHIFT_STD), *SHIFT_SIZE_RANGE))
        for _ in range(100):
            phi = self.np_random.uniform(0.0, 2 * np.pi)
            shift = size * np.array([np.cos(phi), np.sin(phi)])
            if np.all(start + shift >= OBJECT_RANGE[0]) and np.all(start + shift <= OBJECT_RANGE[1]):
                return shift
        # rare: aim at the farthest corner, which is always at least SHIFT_SIZE_RANGE[1] away
        corners = np.array([[x, y] for x in OBJECT_RANGE[:, 0] for y in OBJECT_RANGE[:, 1]])
        far = corners[np.argmax(np.linalg.norm(corners - start, axis=1))] - start
        return size * far / np.linalg.norm(far)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict]:
        super().reset(seed=seed)
        options = options or {}
        start = self.np_random.uniform(OBJECT_RANGE[0], OBJECT_RANGE[1])
        shift = self._sample_shift(start)
        shift_time = self.np_random.uniform(*SHIFT_TIME_RANGE)
        start = np.asarray(options.get("object", start), dtype=float)
        self.shift = np.asarray(options.get("shift", shift), dtype=float)
        self.shift_time = float(options.get("shift_time", shift_time))
        self.shifted = False
        d = self.data
        mujoco.mj_resetData(self.model, d)  # also clears the solver warm start: same seed, same episode
        d.qpos[self._obj_qpos:self._obj_qpos + 7] = [start[0], start[1], _OBJECT_Z, 1.0, 0.0, 0.0, 0.0]
        d.qpos[self._finger_qpos] = FINGER_MAX
        d.qpos[self.arm_qpos] = self.ik.solve(TCP_START, ROD_DOWN_QUAT, NEUTRAL_Q)
        d.ctrl[7:9] = FINGER_MAX
        mujoco.mj_forward(self.model, d)
        self.steps = 0
        return self._obs(), self._info(False)

    def _info(self, end: bool) -> dict[str, Any]:
        lift = self.object_pos[2] - _OBJECT_Z
        held = self.held()
        return {"tcp_object_dist": float(np.linalg.norm(self.tcp - self.object_pos)), "lift": float(lift),
                "held": held, "shifted": self.shifted, "episode_end": end, "num_steps": self.steps,
                "is_success": bool(end and held and lift >= LIFT_HEIGHT)}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict]:
        action = self.check_action(action)
        self.data.ctrl[7:9] = FINGER_MAX * (np.clip(action[7], -1.0, 1.0) + 1.0) / 2
        torque, ok = self._simulate(action[:7])
        self.steps += 1
        ok = ok and float(np.linalg.norm(self.data.qvel[self._obj_dof:self._obj_dof + 3])) <= OBJECT_SPEED_LIMIT
        if not ok:  # as box pushing: the failed step ends the episode with the reference's -50
            return self._obs(), SIMULATION_FAILURE_REWARD, True, False, {**self._info(True), "is_success": False,
                                                                          "simulation_failed": True}
        if not self.shifted and self.data.time >= self.shift_time:
            self.shifted = True
            self.data.qpos[self._obj_qpos:self._obj_qpos + 2] += self.shift
            self.data.qvel[self._obj_dof:self._obj_dof + 6] = 0.0
            mujoco.mj_forward(self.model, self.data)
        end = self.steps >= self.episode_steps
        info = self._info(end)
        held_lift = float(info["held"]) * min(max(info["lift"], 0.0) / LIFT_HEIGHT, 1.0)
        reward = -max(info["tcp_object_dist"], 0.01) + 2.0 * held_lift - 5e-4 * float(np.sum(np.square(torque)))
        info["simulation_failed"] = False
        return self._obs(), reward, end and info["is_success"], end and not info["is_success"], info
