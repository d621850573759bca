"""mpil's imitation tasks as LeRobot environments, for `lerobot-eval` (and any LeRobot tool that builds envs).

    lerobot-eval --env.discover_packages_path=mpil.lerobot --env.type=mpil_box_push --policy.path=CHECKPOINT

`--env.type` `mpil_box_push` (the fixed-target box pushing of the demos, 150 steps) or `mpil_pick` (picking the
cube that jumps once, 200 steps), at 50 Hz. Both speak the features of mpil's LeRobot export with
`mpil.il.lerobot_policy.EXPORT_RENAME` (docs/guides/lerobot.md), so a policy trained on the export runs as
trained: the observation keys are the raw keys lerobot's `preprocess_observation` turns into those features
(`agent_pos` -> observation.state, the IK frame's position (3,) m; `environment_state` ->
observation.environment_state, the env observation obs/state; `ee_vel` -> observation.ee_vel, the frame's
velocity (3,) m/s) and the action is the operator's command: the rod tip's x-y (2,) m for box pushing, the
gripper TCP's x-y-z (m) and gripper in [-1, 1] (4,) for picking.

Each action is executed as mpil's closed loop (`mpil.il.closed_loop.rollout`) executes a LeRobot policy's
commands: its velocity is the backward difference to the previous command (the measured frame state before
the first step), and `mpil.rollout.sim.CommandTracker` turns it into joint torques through the task's IK and
the operator's joint PD (`TASK_PD`), the frame held at its start height (box pushing) and pointing down.
`info["is_success"]` is the env's success at the last step, which lerobot-eval counts; the other entries of
`info` are the env's own (e.g. the final box errors "box_goal_x_err", m).

Starts: `reset(seed=s)` is the episode mpil's harness runs for a start of env seed s (a fresh env of the task's
demo settings, reset with seed s). With `--env.starts=DEMO_SET`, `reset(seed=k)` is instead the harness's k-th
start of that demo set (`closed_loop.starts(DEMO_SET, ..., seed=--env.starts_seed)`: its test split's demo
seeds, then fresh seeds) with the demo set's env settings, so `lerobot-eval --seed=0 --eval.n_episodes=N`
(lerobot seeds episode i with --seed + i) runs the N starts `mpil eval lerobot --rollouts N --seed
STARTS_SEED` runs. lerobot-eval draws a diffusion policy's noise from torch's global generator, the harness
from one generator per rollout: the two routes then give the same episodes where the noise agrees
(tests/test_lerobot_envs.py aligns it) and equal success rates in distribution otherwise.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.envs.registration import register, registry
from lerobot.configs import FeatureType, PolicyFeature
from lerobot.envs.configs import EnvConfig

from mpil.builders.robot_demos import task_description
from mpil.envs.control import SPACE_DOF, Space, measured_state
from mpil.envs.geometry import ROD_DOWN_QUAT
from mpil.envs.registration import ENV_IDS
from mpil.il.closed_loop import TASK_PD, Start, dataset_task, make_env, observe, starts
from mpil.il.lerobot_policy import FEATURES
from mpil.rollout.sim import CommandTracker

GYM_NAMESPACE = "mpil_lerobot"  # gymnasium ids mpil_lerobot/<task>, registered when this module is imported
# LeRobot feature -> the raw observation key that lerobot's `preprocess_observation` maps to it (keys it does not
# know, like ee_vel, pass through as observation.<key>)
RAW_KEYS = {"observation.state": "agent_pos", "observation.environment_state": "environment_state",
            "observation.ee_vel": "ee_vel"}


@dataclass(frozen=True)
class LeRobotTask:
    """One mpil task in LeRobot: its closed-loop task name, gymnasium task (`--env.task`), command space and the
    size of its env observation obs/state."""

    name: str
    gym_task: str
    space: Space
    state_dim: int

    @property
    def shapes(self) -> dict[str, tuple[int, ...]]:
        """The shape of each raw observation (RAW_KEYS' values)."""
        return {"agent_pos": (3,), "environment_state": (self.state_dim,), "ee_vel": (3,)}


TASKS = {"mpil_box_push": LeRobotTask("box_push", "BoxPushingFixedTarget-v0", "xy", 28),
         "mpil_pick": LeRobotTask("pick", "PickShift-v0", "xyz_gripper", 23)}
_BY_NAME = {t.name: t for t in TASKS.values()}


def observation(env: gym.Env) -> dict[str, np.ndarray]:
    """The LeRobot raw observation of an mpil env's current state: RAW_KEYS' keys, float64 arrays."""
    arrays = observe(env)
    return {raw: np.asarray(arrays[FEATURES[feature]], dtype=np.float64) for feature, raw in RAW_KEYS.items()}


class LeRobotTaskEnv(gym.Env):
    """An mpil task (`LeRobotTask.name`) with LeRobot observations and command actions; see the module doc.

    Args:
        task: "box_push" or "pick".
        starts: a demo set of the task: `reset(seed=k)` runs the harness's k-th start of it (None: `reset(seed=s)`
            runs env seed s with the task's demo settings).
        starts_seed: the seed of the demo set's fresh starts (`mpil eval lerobot --seed`).
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 50}

    def __init__(self, task: str, starts: str | None = None, starts_seed: int = 0,
                 render_mode: str | None = "rgb_array") -> None:
        if task not in _BY_NAME:
            raise ValueError(f"task must be one of {sorted(_BY_NAME)}, got {task!r}")
        if starts is not None and dataset_task(starts) != task:
            raise ValueError(f"--env.starts {starts}: a {dataset_task(starts)} demo set, not one of {task}")
        self.spec_task, self.starts_path, self.starts_seed = _BY_NAME[task], starts, int(starts_seed)
        self.render_mode = render_mode
        self._starts: list[Start] = self._start_list(1) if starts is not None else []
        self.env_kwargs = (self._starts[0].env_kwargs if self._starts
                           else dict(ENV_IDS[f"mpil/{self.spec_task.gym_task}"][1]))
        self._env = make_env(task, {**self.env_kwargs, "render_mode": render_mode})
        self._max_episode_steps = self._env.episode_steps  # lerobot's rollout reads it through env.call
        self.task = self.spec_task.gym_task
        self.task_description = task_description(task)
        self.observation_space = gym.spaces.Dict(
            {key: gym.spaces.Box(-np.inf, np.inf, shape, np.float64) for key, shape in self.spec_task.shapes.items()})
        self.action_space = gym.spaces.Box(-np.inf, np.inf, (SPACE_DOF[self.spec_task.space],), np.float32)
        self.start: Start | None = None
        self._index = -1
        self._tracker: CommandTracker | None = None
        self._command: np.ndarray = np.zeros(SPACE_DOF[self.spec_task.space])

    def _start_list(self, count: int) -> list[Start]:
        assert self.starts_path is not None
        return starts(self.starts_path, count, self.starts_seed)

    def _start(self, seed: int | None) -> Start:
        """The start of `reset(seed)`; seed None (gymnasium's autoreset) takes the next one."""
        if self.starts_path is None:
            if seed is None:
                seed = int(self.np_random.integers(2**32))
            return Start(int(seed), self.env_kwargs, "fresh")
        index = self._index + 1 if seed is None else int(seed)
        if index < 0:
            raise ValueError(f"seed must be >= 0 with --env.starts (it numbers the starts), got {seed}")
        if index >= len(self._starts):  # the list for more starts begins with the shorter one
            self._starts = self._start_list(max(index + 1, 2 * len(self._starts)))
        self._index = index
        return self._starts[index]

    def reset(self, *, seed: int | None = None,
              options: dict[str, Any] | None = None) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        super().reset(seed=seed)
        self.start = self._start(seed)
        self._env.close()
        # a fresh env per episode, as the harness runs each rollout
        self._env = make_env(self.spec_task.name, {**self.start.env_kwargs, "render_mode": self.render_mode})
        _, info = self._env.reset(seed=self.start.seed)
        self._tracker = CommandTracker(self._env, self.spec_task.space, TASK_PD[self.spec_task.name], ROD_DOWN_QUAT)
        self._command = measured_state(self._env, self.spec_task.space)[0]
        return observation(self._env), {**info, "seed": self.start.seed, "source": self.start.source}

    def step(self, action: np.ndarray) -> tuple[dict[str, np.ndarray], float, bool, bool, dict[str, Any]]:
        if self._tracker is None:
            raise RuntimeError("call reset() before step()")
        command = np.asarray(action, dtype=np.float64)
        if command.shape != self._command.shape:
            raise ValueError(f"action must have shape {self._command.shape} (the {self.spec_task.space!r} command), "
                             f"got {command.shape}")
        velocity = (command - self._command) / self._env.dt  # the harness's `step_velocity`
        torques, _, _ = self._tracker.action(command, velocity)
        self._command = command
        _, reward, terminated, truncated, info = self._env.step(torques)
        return observation(self._env), float(reward), bool(terminated), bool(truncated), info

    def render(self) -> np.ndarray | None:
        return self._env.render()

    def close(self) -> None:
        self._env.close()


@dataclass
class MpilEnvConfig(EnvConfig):
    """The LeRobot env config of an mpil task (`TASKS[type]`): features of the export, the starts.

    Fields beside lerobot's: `starts` (a demo set: episode seeds number its harness starts, see the module doc)
    and `starts_seed` (the seed of its fresh starts)."""

    fps: int = 50
    starts: str | None = None
    starts_seed: int = 0
    features: dict[str, PolicyFeature] = field(default_factory=dict)
    features_map: dict[str, str] = field(default_factory=dict)

    def __post_init__(self) -> None:
        spec = TASKS[self.type]
        if self.task != spec.gym_task:
            raise ValueError(f"--env.task: {self.type} has the task {spec.gym_task!r}, got {self.task!r}")
        types = {"agent_pos": FeatureType.STATE, "environment_state": FeatureType.ENV, "ee_vel": FeatureType.STATE}
        self.features = {"action": PolicyFeature(type=FeatureType.ACTION, shape=(SPACE_DOF[spec.space],)),
                         **{raw: PolicyFeature(type=types[raw], shape=shape) for raw, shape in spec.shapes.items()}}
        self.features_map = {"action": "action", **{raw: feature for feature, raw in RAW_KEYS.items()}}

    @property
    def package_name(self) -> str:
        """The module that registers the gymnasium ids (lerobot imports it if the id is missing)."""
        return __name__

    @property
    def gym_id(self) -> str:
        return f"{GYM_NAMESPACE}/{self.task}"

    @property
    def gym_kwargs(self) -> dict[str, Any]:
        return {"starts": self.starts, "starts_seed": self.starts_seed}


@EnvConfig.register_subclass("mpil_box_push")
@dataclass
class MpilBoxPushConfig(MpilEnvConfig):
    """`--env.type=mpil_box_push`: box pushing to the fixed target, the task of the box-push demos."""

    task: str | None = TASKS["mpil_box_push"].gym_task


@EnvConfig.register_subclass("mpil_pick")
@dataclass
class MpilPickConfig(MpilEnvConfig):
    """`--env.type=mpil_pick`: picking the cube that jumps once, the task of the pick demos."""

    task: str | None = TASKS["mpil_pick"].gym_task


def register_envs() -> None:
    """Register the gymnasium id of every task once (idempotent)."""
    for spec in TASKS.values():
        env_id = f"{GYM_NAMESPACE}/{spec.gym_task}"
        if env_id not in registry:
            register(id=env_id, entry_point=f"{__name__}:LeRobotTaskEnv", kwargs={"task": spec.name})


register_envs()
