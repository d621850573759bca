"""Hopper jump: gymnasium's MuJoCo hopper jumping as high as it can and landing at a goal (environments.md Sec. 2).

Model: gymnasium's own `hopper.xml` (the Hopper-v5 asset shipped in the gymnasium wheel: RK4, dt 0.002 s,
three motors of gear 200 with controls in [-1, 1]), with two additions made with MjSpec: site `foot_site`
0.065 m behind and 0.06 m below the centre of the foot capsule, and body `goal_site_body` (site `goal_site`)
moved to the goal at every reset. Control: 4 physics steps per control step, dt = 0.008 s; an episode is
EPISODE_STEPS = 250 steps (2 s). The hopper never terminates (the reference's `terminate_when_unhealthy` is
False); the env truncates at the last step itself, as the registered TimeLimit does.

Reset (reference order of draws, so a seed gives the reference's episode): goal x ~ U(0.3, 1.35) m, then
qpos = init + U(low, high) over all 6 entries with thigh U(-0.5, 0), leg U(-0.2, 0), foot U(0, 0.785) rad and
zero width elsewhere; init has the torso at z = 1.5 m (it drops about 0.25 m); qvel = 0.

Observation (16,): qpos (6: x m, z m, torso angle rad, thigh, leg, foot rad), clip(qvel, -10, 10) (6),
foot_site - goal (3, m), goal x (1, m). Context of the episodic (MP) variant: qpos[3:6] and goal x.

Reward per step, with goal_dist = |foot_site - goal| m and ctrl = 1e-3 sum(a^2) (a: the action, clipped):
* dense, or sparse at the last step:
  -w_d goal_dist + w_z (max_height if sparse else torso z) - w_c (contact_dist, or 5 m before it is set) + healthy;
* otherwise (sparse before the last step) 0; then -ctrl in both variants.
healthy = w_h if z > 0.5 m and every entry of qpos[2:] and qvel lies in (-100, 100), else 0.
max_height is the running maximum of the torso's centre-of-mass height after each step, from 0 at reset (so it
includes the initial drop height of ~1.5 m). contact_dist is goal_dist at the first foot-floor contact after
the foot has touched the floor and then left it (three latched flags, checked until the last one is set).
take_off_step (info) is the control step (1-based) at which the foot first left the floor after touching it
(0 before): the event at which the TCE reference moves the sparse reward (`make_mdp_reward`, key
`has_left_floor`; `train.reward_event` in `mpil.rl`).

| reward_type | w_h | w_c | w_z | w_d |
|---|---|---|---|---|
| "dense" (`mpil/HopperJump-v0`) | 1 | 0 | 3 | 3 |
| "sparse" (`mpil/HopperJumpSparse-v0`, the one TCE and TOP-ERL report; metric: max height) | 2 | 2 | 10 | 3 |

A control step whose simulation fails (`mpil.envs.base`) ends the episode with reward -50 (the box-pushing
reference's value; the hopper reference has none).
"""

from __future__ import annotations

from dataclasses import dataclass
from importlib import resources
from typing import Any

import gymnasium as gym
import mujoco
import numpy as np

from mpil.envs.base import SIMULATION_FAILURE_REWARD, MujocoTaskEnv

FRAME_SKIP = 4  # physics steps of 0.002 s per control step
CONTROL_DT = 0.008  # s
EPISODE_STEPS = 250  # control steps, 2 s
GEAR = 200.0  # Nm per unit of action (the hopper's motors)

# Episodic (ProDMP) use, environments.md Sec. 1.8 (fancy_gym's ProDMP defaults; the hopper adds no settings):
MP_DURATION = 2.0
"""s: the ProDMP covers the whole episode, desired states at t = dt, ..., 2.0 (250 points, t = 0 excluded)."""
MP_TAU = 1.5
"""s: time constant of the ProDMP's exponential phase."""
MP_ALPHA = 10.0
"""spring-damper gain of the ProDMP (alpha), critically damped."""
MP_NUM_BASIS = 5
"""weight basis functions per DoF; with the goal 6 parameters per DoF, 18 for the 3 joints."""
PD_KP = 1.0
"""PD gain, normalised action per rad (GEAR Nm/rad): u = clip(PD_KP (q_des - q) + PD_KD (qd_des - qd), -1, 1)."""
PD_KD = 0.1
"""PD gain, normalised action per rad/s (0.1 GEAR Nm s/rad)."""

GOAL_RANGE = (0.3, 1.35)  # m, goal x
INIT_HEIGHT = 1.5  # m, torso height at reset
# qpos noise at reset (rad for the joints), entries 3, 4, 5 = thigh, leg, foot
INIT_NOISE_LOW = np.array([0.0, 0.0, 0.0, -0.5, -0.2, 0.0])
INIT_NOISE_HIGH = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.785])
HEALTHY_Z = 0.5  # m
HEALTHY_STATE = 100.0  # |qpos[2:]|, |qvel| bound
CTRL_COST = 1e-3
NO_CONTACT_DIST = 5.0  # m, contact distance used before the landing contact
FOOT_SITE_OFFSET = np.array([-0.065, 0.0, -0.06])  # m, from the foot capsule's centre, in the foot frame
ACTUATED_JOINTS = ("thigh_joint", "leg_joint", "foot_joint")


@dataclass(frozen=True)
class JumpWeights:
    """Reward weights: healthy (w_h), contact distance (w_c, per m), height (w_z, per m), goal distance (w_d)."""

    healthy: float
    contact: float
    height: float
    distance: float


REWARD_WEIGHTS = {"dense": JumpWeights(1.0, 0.0, 3.0, 3.0), "sparse": JumpWeights(2.0, 2.0, 10.0, 3.0)}


def hopper_model() -> mujoco.MjModel:
    """Gymnasium's hopper with the reference's foot site and goal body."""
    path = resources.files("gymnasium.envs.mujoco") / "assets" / "hopper.xml"
    spec = mujoco.MjSpec.from_file(str(path))
    foot = spec.body("foot")
    centre = np.array(spec.geom("foot_geom").pos)
    foot.add_site(name="foot_site", pos=centre + FOOT_SITE_OFFSET, size=[0.02, 0.02, 0.02], rgba=[1, 0, 0, 1])
    goal = spec.worldbody.add_body(name="goal_site_body")
    goal.add_site(name="goal_site", size=[0.02, 0.02, 0.02], rgba=[0, 1, 0, 1])
    return spec.compile()


class HopperJumpEnv(MujocoTaskEnv):
    """Hopper jump (see the module docstring), 250 control steps of 0.008 s.

    Args:
        reward_type: "dense" or "sparse" (REWARD_WEIGHTS).
    `reset(options={"goal": x, "qpos": (6,)})` sets the goal x (m) or the initial joint state by hand.
    Episodic use: `q`/`qdot` are the actuated joints (qpos[3:6], qvel[3:6]), tracked with PD_KP/PD_KD by a
    ProDMP of MP_NUM_BASIS, MP_TAU, MP_ALPHA over MP_DURATION.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 125}

    def __init__(self, reward_type: str = "dense", *, render_mode: str | None = None, width: int = 480,
                 height: int = 360, camera: str = "track") -> None:
        if reward_type not in REWARD_WEIGHTS:
            raise ValueError(f"reward_type must be one of {tuple(REWARD_WEIGHTS)}, got {reward_type!r}")
        model = hopper_model()
        super().__init__(model, frame_skip=FRAME_SKIP, control_dt=CONTROL_DT, render_mode=render_mode, width=width,
                         height=height, camera=camera)
        self.reward_type = reward_type
        self.sparse = reward_type == "sparse"
        self.weights = REWARD_WEIGHTS[reward_type]
        self.episode_steps = EPISODE_STEPS
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (16,), np.float64)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (3,), np.float32)
        self.joint_qpos = np.array([model.jnt_qposadr[model.joint(j).id] for j in ACTUATED_JOINTS])
        self.joint_dof = np.array([model.jnt_dofadr[model.joint(j).id] for j in ACTUATED_JOINTS])
        self._torso = model.body("torso").id
        self._goal_body = model.body("goal_site_body").id
        self._foot_site = model.site("foot_site").id
        self._floor, self._foot_geom = model.geom("floor").id, model.geom("foot_geom").id
        self.init_qpos = model.qpos0.copy()
        self.init_qpos[1] = INIT_HEIGHT
        self.goal: np.ndarray = np.zeros(3)
        self._reset_episode_state()

    def _reset_episode_state(self) -> None:
        self.steps = 0
        self.max_height = 0.0
        self.init_floor_contact = self.has_left_floor = self.contact_with_floor = False
        self.contact_dist: float | None = None
        self.take_off_step = 0  # control step (1-based) at which has_left_floor latched; 0: not yet

    # -- state -----------------------------------------------------------------------------------------------
    @property
    def q(self) -> np.ndarray:
        """Actuated joint positions (3,): thigh, leg, foot, rad."""
        return self.data.qpos[self.joint_qpos].copy()

    @property
    def qdot(self) -> np.ndarray:
        """Actuated joint velocities (3,), rad/s."""
        return self.data.qvel[self.joint_dof].copy()

    @property
    def torso_height(self) -> float:
        """Height of the torso's centre of mass, m."""
        return float(self.data.xipos[self._torso, 2])

    @property
    def foot_pos(self) -> np.ndarray:
        """Position of `foot_site` (3,), m."""
        return self.data.site_xpos[self._foot_site].copy()

    def goal_distance(self) -> float:
        """|foot_site - goal|, m."""
        return float(np.linalg.norm(self.foot_pos - self.goal))

    def is_healthy(self) -> bool:
        """Torso z above HEALTHY_Z and qpos[2:], qvel inside (-HEALTHY_STATE, HEALTHY_STATE)."""
        state = np.concatenate([self.data.qpos[2:], self.data.qvel])
        return bool(self.data.qpos[1] > HEALTHY_Z and np.all(np.abs(state) < HEALTHY_STATE))

    def foot_floor_contact(self) -> bool:
        """Whether the foot capsule touches the floor."""
        pair = {self._floor, self._foot_geom}
        return any({int(c.geom1), int(c.geom2)} == pair for c in self.data.contact[:self.data.ncon])

    def _obs(self) -> np.ndarray:
        return np.concatenate([self.data.qpos, np.clip(self.data.qvel, -10.0, 10.0), self.foot_pos - self.goal,
                               self.goal[:1]])

    # -- reset -----------------------------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict]:
        super().reset(seed=seed)
        goal_x = self.np_random.uniform(*GOAL_RANGE)
        qpos = self.init_qpos + self.np_random.uniform(INIT_NOISE_LOW, INIT_NOISE_HIGH)
        options = options or {}
        goal_x = float(options.get("goal", goal_x))
        qpos = np.asarray(options.get("qpos", qpos), dtype=float)
        if qpos.shape != (self.model.nq,):
            raise ValueError(f"options['qpos'] must have shape ({self.model.nq},), got {qpos.shape}")
        mujoco.mj_resetData(self.model, self.data)
        self.goal = np.array([goal_x, 0.0, 0.0])
        self.model.body_pos[self._goal_body] = self.goal
        self.data.qpos[:] = qpos
        mujoco.mj_forward(self.model, self.data)
        self._reset_episode_state()
        return self._obs(), self._info(self.goal_distance())

    # -- rewards ---------------------------------------------------------------------------------------------
    def _update_contact_flags(self, goal_dist: float) -> None:
        """The reference's three latched flags; contact_dist = goal_dist at the landing contact."""
        if self.contact_with_floor:
            return
        contact = self.foot_floor_contact()
        if not self.init_floor_contact:
            self.init_floor_contact = contact
        if self.init_floor_contact and not self.has_left_floor:
            self.has_left_floor = not contact
            if self.has_left_floor:
                self.take_off_step = self.steps
        if self.has_left_floor:
            self.contact_with_floor = contact
        if self.contact_with_floor:
            self.contact_dist = goal_dist

    def reward(self, action: np.ndarray, goal_dist: float, healthy: bool, end: bool) -> float:
        """The step reward at the current state for action a (3,), see the module docstring."""
        w = self.weights
        r = 0.0
        if not self.sparse or end:
            height = self.max_height if self.sparse else self.torso_height
            contact = NO_CONTACT_DIST if self.contact_dist is None else self.contact_dist
            r = -w.distance * goal_dist + w.height * height - w.contact * contact + w.healthy * float(healthy)
        return float(r - CTRL_COST * np.sum(np.square(action)))

    def _info(self, goal_dist: float) -> dict[str, Any]:
        return {"height": self.torso_height, "x_pos": self.foot_pos, "max_height": self.max_height,
                "goal": self.goal[:1].copy(), "goal_dist": goal_dist, "healthy": self.is_healthy(),
                "contact_dist": self.contact_dist or 0.0, "has_left_floor": self.has_left_floor,
                "take_off_step": self.take_off_step, "num_steps": self.steps}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict]:
        a = np.clip(self.check_action(action), -1.0, 1.0)
        self.data.ctrl[:] = a
        ok = self._step_physics()
        self.steps += 1
        end = self.steps >= self.episode_steps
        if not ok:
            return self._obs(), SIMULATION_FAILURE_REWARD, True, False, {**self._info(self.goal_distance()),
                                                                          "simulation_failed": True}
        self.max_height = max(self.max_height, self.torso_height)
        goal_dist = self.goal_distance()
        self._update_contact_flags(goal_dist)
        healthy = self.is_healthy()
        reward = self.reward(a, goal_dist, healthy, end)
        info = {**self._info(goal_dist), "healthy_reward": self.weights.healthy * float(healthy),
                "simulation_failed": False}
        return self._obs(), reward, False, end, info
