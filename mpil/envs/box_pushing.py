"""Box pushing with a rod on the Franka Panda (environments.md Sec. 1; dissertation Sec. 3.5.3, App. B.1.5).

An open box (a 0.1 m square base of 2 kg and four thin walls) lies on the table; the rod on the hand stands
in it and pushes it from inside towards a target pose. Control: normalised joint torques at 50 Hz with
gravity compensation (`mpil.envs.base`). Observation (28,): q (7, rad), qdot (7, rad/s), box position (3, m)
and quaternion (4, wxyz), target position (3, m) and quaternion (4, wxyz).

Rewards (environments.md Sec. 1.6; a = 10 clip(action) Nm, d = |box - target| m, rot = rotation distance rad):

* every step: joint_penalty + tcp_box + rod_pen - c_e sum(a^2), with
  joint_penalty = -(|sum_{q>q_max}(q - q_max)| + |sum_{q<q_min}(q_min - q)|)
                  - |sum_{|qdot|>qdot_max}(|qdot| - qdot_max)|,
  tcp_box = -2 clip(|box - rod_tip|, 0.05, 100), rod_pen = -angle/pi if angle(rod, down) > pi/4 else 0;
* "dense": also -3.5 d - rot/pi every step, c_e = 5e-4;
* "temporal_sparse": c_e = 0.02; at the last step -350 d - 100 rot/pi - 50 |qdot|;
* "temporal_spatial_sparse": c_e = 0.02; at the last step, only if d < 0.1,
  300 + clip(-1050 d, -100, 0) + clip(-150 rot/pi, -100, 0).

`info["return_<part>"]` holds each part of the reward (`reward_parts`: base, distance, rotation, energy,
final) summed over the episode so far: at the last step, where the return goes.

Success (last step only): d < 0.05 m and rot < 0.5 rad. As in the reference, the episode lasts
`episode_steps` steps and ends with terminated = success, truncated = not success. A control step whose
simulation fails (MuJoCo's instability warning or a non-finite state, `mpil.envs.base`) gets the reference's
reward -50 and ends the episode there (terminated, info["simulation_failed"]).

Draws (environments.md Sec. 1.5): the reference's context draw, position ~ U(BOX_POS_BOUND) then
theta ~ U(0, 2 pi) with quaternion (sin theta/2, 0, 0, cos theta/2), i.e. yaw pi - theta, in the reference's
order (box if `random_init`, then the target until it is far enough), so a seed gives the reference's poses.
The imitation variant (`fixed_target`) keeps its own draw order, which its demo sets were built with.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import mujoco
import numpy as np

from mpil.envs.base import SIMULATION_FAILURE_REWARD, PandaTorqueEnv
from mpil.envs.geometry import ROD_DOWN_QUAT, quat_yaw, rotation_distance, wrap_angle, yaw_quat
from mpil.envs.ik import QDOT_MAX, DiffIK, NEUTRAL_Q
from mpil.envs.scene import Q_MAX, Q_MIN, compile_xml, panda_xml

REWARD_TYPES = ("dense", "temporal_sparse", "temporal_spatial_sparse")
BOX_POS_BOUND = np.array([[0.3, -0.45, -0.01], [0.6, 0.45, -0.01]])  # m, box and target range
FIXED_INIT_BOX = (0.4, 0.3, np.pi)  # (x m, y m, yaw rad): quat (0, 0, 0, 1) of the reference fixed variant
ROD_TIP_START_HEIGHT = 0.055  # m above the box centre: the reference tcp 0.15 m above, rod_tip 0.095 m below tcp
SUCCESS_DISTANCE, SUCCESS_ROTATION = 0.05, 0.5  # m, rad
_Q_MIN, _Q_MAX = np.array(Q_MIN), np.array(Q_MAX)

_WALLS = ((0.05, 0.0, 0.005, 0.05), (-0.05, 0.0, 0.005, 0.05), (0.0, 0.05, 0.05, 0.005), (0.0, -0.05, 0.05, 0.005))


def box_objects_xml() -> str:
    """MJCF of the push box (free body `box`) and the target marker (mocap body `target`)."""
    walls = "".join(f'<geom type="box" pos="{x} {y} 0.0485" size="{sx} {sy} 0.045" mass="0.001" '
                    'rgba="0.8 0.5 0.2 1"/>' for x, y, sx, sy in _WALLS)
    marks = "".join(f'<geom type="box" pos="{x} {y} -0.0095" size="{sx} {sy} 0.0005" class="marker"/>'
                    for x, y, sx, sy in _WALLS)
    return f"""
    <body name="box" pos="0.4 0.3 -0.01">
      <freejoint name="box_joint"/>
      <geom name="box_base" type="box" size="0.05 0.05 0.01" mass="2.0" friction="0.3 0.001 0.0001" priority="1"
            rgba="0.8 0.5 0.2 1"/>
      {walls}
      <geom type="sphere" pos="0.05 0 0.095" size="0.008" contype="0" conaffinity="0" rgba="0.8 0.1 0.1 1"/>
    </body>
    <body name="target" mocap="true" pos="0.5 0 -0.01">
      {marks}
      <geom type="sphere" pos="0.05 0 -0.009" size="0.008" class="marker" rgba="0.8 0.1 0.1 0.6"/>
    </body>"""


def box_pushing_xml() -> str:
    """The box-pushing scene: table, rod Panda, box, target."""
    return panda_xml("rod", objects=box_objects_xml(), name="box_pushing")


class BoxPushingEnv(PandaTorqueEnv):
    """Box pushing, torque control at 50 Hz, `episode_steps` steps (100 = 2 s for RL).

    Args:
        reward_type: one of REWARD_TYPES (see the module docstring).
        random_init: random box start pose in BOX_POS_BOUND with yaw ~ U(0, 2 pi) (the `RandomInit` variants
            the TCE/TOP-ERL experiments use); False starts the box at FIXED_INIT_BOX.
        fixed_target: (x m, y m, yaw rad) of a fixed target (the imitation variant); None draws the target
            like the box, at least `min_target_distance` m away.
        box_yaw_range: (lo, hi) rad: box yaw ~ target yaw + U(lo, hi) instead of U(0, 2 pi).
        episode_steps: control steps per episode.
    `reset(options={"box": (x, y, yaw), "target": (x, y, yaw)})` sets either pose by hand.
    """

    def __init__(self, reward_type: str = "dense", *, random_init: bool = True,
                 fixed_target: tuple[float, float, float] | None = None, min_target_distance: float = 0.3,
                 box_yaw_range: tuple[float, float] | None = None, episode_steps: int = 100,
                 render_mode: str | None = None, width: int = 480, height: int = 360, camera: str = "front") -> None:
        if reward_type not in REWARD_TYPES:
            raise ValueError(f"reward_type must be one of {REWARD_TYPES}, got {reward_type!r}")
        if episode_steps < 1:
            raise ValueError(f"episode_steps must be >= 1, got {episode_steps}")
        if min_target_distance < 0:
            raise ValueError(f"min_target_distance must be >= 0 m, got {min_target_distance}")
        if box_yaw_range is not None and not box_yaw_range[0] <= box_yaw_range[1]:
            raise ValueError(f"box_yaw_range must be (lo, hi) with lo <= hi, got {box_yaw_range}")
        super().__init__(compile_xml(box_pushing_xml()), render_mode=render_mode, width=width, height=height,
                         camera=camera)
        self.reward_type = reward_type
        self.random_init = bool(random_init)
        self.fixed_target = None if fixed_target is None else tuple(float(v) for v in fixed_target)
        self.min_target_distance = float(min_target_distance)
        self.box_yaw_range = box_yaw_range
        self.episode_steps = int(episode_steps)
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (28,), np.float64)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (7,), np.float32)
        self.ik = DiffIK("rod", "rod_tip")
        m = self.model
        self._box_qpos = m.jnt_qposadr[m.joint("box_joint").id]
        self._box_body, self._rod_body = m.body("box").id, m.body("push_rod").id
        self._rod_tip = m.site("rod_tip").id
        self._mocap = m.body_mocapid[m.body("target").id]
        self.steps = 0
        self.energy = 0.0

    # -- state -----------------------------------------------------------------------------------------------
    @property
    def box_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """Box position (3,) m and quaternion (4,) wxyz."""
        return self.data.xpos[self._box_body].copy(), self.data.xquat[self._box_body].copy()

    @property
    def target_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """Target position (3,) m and quaternion (4,) wxyz."""
        return self.data.mocap_pos[self._mocap].copy(), self.data.mocap_quat[self._mocap].copy()

    @property
    def rod_tip(self) -> np.ndarray:
        """Rod tip position (3,) m."""
        return self.data.site_xpos[self._rod_tip].copy()

    def _obs(self) -> np.ndarray:
        d = self.data
        return np.concatenate([self.q, self.qdot, d.xpos[self._box_body], d.xquat[self._box_body],
                               d.mocap_pos[self._mocap], d.mocap_quat[self._mocap]])

    def task_errors(self) -> dict[str, float]:
        """Box-to-target errors: distance (m), rotation distance (rad), |x|, |y| (m) and |yaw| (rad)."""
        (bp, bq), (tp, tq) = self.box_pose, self.target_pose
        return {"box_goal_pos_dist": float(np.linalg.norm(bp - tp)), "box_goal_rot_dist": rotation_distance(bq, tq),
                "box_goal_x_err": float(abs(bp[0] - tp[0])), "box_goal_y_err": float(abs(bp[1] - tp[1])),
                "box_goal_yaw_err": float(abs(wrap_angle(quat_yaw(bq) - quat_yaw(tq))))}

    # -- reset -----------------------------------------------------------------------------------------------
    def _reference_pose(self) -> np.ndarray:
        """The reference's `sample_context` as (x, y, yaw): U(BOX_POS_BOUND) (3 draws, z fixed), theta ~ U(0, 2 pi);
        its quaternion (sin theta/2, 0, 0, cos theta/2) is a yaw of pi - theta."""
        pos = self.np_random.uniform(BOX_POS_BOUND[0], BOX_POS_BOUND[1])
        return np.array([pos[0], pos[1], np.pi - self.np_random.uniform(0.0, 2 * np.pi)])

    def _imitation_pose(self) -> np.ndarray:
        """Box pose of the fixed-target (imitation) variant: (x, y) ~ U(BOX_POS_BOUND), yaw ~ U(0, 2 pi)."""
        lo, hi = BOX_POS_BOUND[0, :2], BOX_POS_BOUND[1, :2]
        return np.array([*self.np_random.uniform(lo, hi), self.np_random.uniform(0.0, 2 * np.pi)])

    def _sample_poses(self) -> tuple[np.ndarray, np.ndarray]:
        """(box, target) as (x, y, yaw); the target draw is repeated until it is far enough from the box."""
        far = lambda a, b: np.linalg.norm(a[:2] - b[:2]) >= self.min_target_distance  # noqa: E731
        if self.fixed_target is not None:
            target = np.array(self.fixed_target)
            box = self._imitation_pose() if self.random_init else np.array(FIXED_INIT_BOX)
            while self.random_init and not far(box, target):
                box = self._imitation_pose()
        else:
            box = self._reference_pose() if self.random_init else np.array(FIXED_INIT_BOX)
            target = self._reference_pose()
            while not far(box, target):
                target = self._reference_pose()
        if self.box_yaw_range is not None and self.random_init:
            box[2] = target[2] + self.np_random.uniform(*self.box_yaw_range)
        return box, target

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict]:
        super().reset(seed=seed)
        box, target = self._sample_poses()
        options = options or {}
        box = np.asarray(options.get("box", box), dtype=float)
        target = np.asarray(options.get("target", target), dtype=float)
        z = BOX_POS_BOUND[0, 2]
        d = self.data
        mujoco.mj_resetData(self.model, d)  # also clears the solver warm start: same seed, same episode
        d.qpos[self._box_qpos:self._box_qpos + 7] = [box[0], box[1], z, *yaw_quat(box[2])]
        d.mocap_pos[self._mocap] = [target[0], target[1], z]
        d.mocap_quat[self._mocap] = yaw_quat(target[2])
        tip = np.array([box[0], box[1], z + ROD_TIP_START_HEIGHT])
        d.qpos[self.arm_qpos] = self.ik.solve(tip, ROD_DOWN_QUAT, NEUTRAL_Q)
        mujoco.mj_forward(self.model, d)
        self.steps, self.energy = 0, 0.0
        self.return_parts: dict[str, float] = {}
        return self._obs(), {**self.task_errors(), "is_success": False, "num_steps": 0}

    # -- rewards ---------------------------------------------------------------------------------------------
    def reward_terms(self, torque: np.ndarray) -> dict[str, float]:
        """Every reward term at the current state for applied torque a (7,) Nm (see the module docstring)."""
        q, qd = self.q, self.qdot
        over, under = q - _Q_MAX, _Q_MIN - q
        speed = np.abs(qd) - QDOT_MAX
        errors = self.task_errors()
        rod_angle = rotation_distance(self.data.xquat[self._rod_body], ROD_DOWN_QUAT)
        return {
            "joint_penalty": float(-(abs(over[over > 0].sum()) + abs(under[under > 0].sum()))
                                   - abs(speed[speed > 0].sum())),
            "tcp_box": float(-2.0 * np.clip(np.linalg.norm(self.box_pose[0] - self.rod_tip), 0.05, 100.0)),
            "rod_penalty": -rod_angle / np.pi if rod_angle > np.pi / 4 else 0.0,
            "distance": errors["box_goal_pos_dist"],
            "rotation": errors["box_goal_rot_dist"],
            "energy": float(np.sum(np.square(torque))),
            "qdot_norm": float(np.linalg.norm(qd)),
        }

    def reward_parts(self, terms: dict[str, float], end: bool) -> dict[str, float]:
        """The reward of `reward_type` from `reward_terms`, by part (end: this is the last step); the reward is
        their sum in this order: base (joint, rod-tip-to-box and rod-angle penalties), then dense: distance,
        rotation, energy; sparse: energy, then at the last step final (the final pose's payment)."""
        d, rot = terms["distance"], terms["rotation"]
        parts = {"base": terms["joint_penalty"] + terms["tcp_box"] + terms["rod_penalty"]}
        if self.reward_type == "dense":
            return {**parts, "distance": -3.5 * d, "rotation": -rot / np.pi, "energy": -5e-4 * terms["energy"]}
        parts["energy"] = -0.02 * terms["energy"]
        if end and self.reward_type == "temporal_sparse":
            parts["final"] = -350.0 * d - 100.0 * rot / np.pi - 50.0 * terms["qdot_norm"]
        elif end and d < 0.1:  # temporal_spatial_sparse
            parts["final"] = 300.0 + np.clip(-1050.0 * d, -100.0, 0.0) + np.clip(-150.0 * rot / np.pi, -100.0, 0.0)
        return parts

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict]:
        torque, ok = self._simulate(self.check_action(action))
        self.steps += 1
        self.energy += float(np.sum(np.square(torque)))
        if not ok:
            info = {**self.task_errors(), "episode_end": True, "is_success": False, "num_steps": self.steps,
                    "episode_energy": self.energy, "simulation_failed": True}
            return self._obs(), SIMULATION_FAILURE_REWARD, True, False, info
        end = self.steps >= self.episode_steps
        terms = self.reward_terms(torque)
        parts = self.reward_parts(terms, end)
        reward = 0.0
        for name, value in parts.items():
            reward += value
            self.return_parts[name] = self.return_parts.get(name, 0.0) + float(value)
        success = bool(end and terms["distance"] < SUCCESS_DISTANCE and terms["rotation"] < SUCCESS_ROTATION)
        info = {**self.task_errors(), "episode_end": end, "is_success": success, "num_steps": self.steps,
                "episode_energy": self.energy, "simulation_failed": False,
                **{f"return_{name}": value for name, value in self.return_parts.items()}}
        return self._obs(), float(reward), end and success, end and not success, info
