"""Meta-World (MT50) tasks on the installed MuJoCo: lazy import, task names, seeded contexts, expert episodes.

metaworld 3.1.2 declares `mujoco==3.3.0` but runs beside mpil's MuJoCo 4.x; the project installs it with
`--no-deps` (README, Makefile), which a pip extra cannot express. Nothing here imports metaworld before it is
used, so the rest of mpil works without it; where it is missing `metaworld_module` says how to install it.

Contexts (the object and goal positions of an episode, metaworld's `rand_vec`) come from metaworld's own
sampler in two seeded ways:

* `seeded_reset(env, seed)`: the env draws a fresh context from its reset space with its generator seeded by
  `seed` (metaworld's `seeded_rand_vec` route) -- one new context per episode, as the dissertation's protocol
  has it (Sec. 4.5.1: "each episode is initialized with a randomly generated context");
* `mt1_tasks(name, seed)`: metaworld's MT1 benchmark, 50 contexts drawn with `seed` (what `metaworld.MT1`
  gives every user), for comparisons with figures measured that way.

Both give the same context for the same seed on any machine and in any process, so results do not depend on
how episodes are spread over workers.

`run_expert` lets a task's scripted expert (`metaworld.policies`) drive a fixed-length episode (the demos and
`mpil bench metaworld`); `MetaWorldEpisodicEnv` is a task in the papers' episodic form for the ProDMP
executors and the RL collectors (`mpil/MetaWorld-<task>-v0`).
"""

from __future__ import annotations

import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from types import ModuleType
from typing import TYPE_CHECKING, Any

import gymnasium as gym
import numpy as np

from mpil.envs.base import MujocoTaskEnv

if TYPE_CHECKING:
    from metaworld.policies.policy import Policy
    from metaworld.sawyer_xyz_env import SawyerXYZEnv
    from metaworld.types import Task

METAWORLD_VERSION = "3.1.2"  # 3.1.1 and older crash on MuJoCo >= 3.17 (integrations.md, Meta-World)
INSTALL = f"pip install --no-deps metaworld=={METAWORLD_VERSION}"
EPISODE_STEPS = 500  # metaworld's max_path_length; T = 500 in Tables B.1 and C.2
# the MT50 tasks in metaworld's order (tests check it against the installed metaworld): the gymnasium ids are
# registered from it when mpil.envs is imported, without importing metaworld
MT50_TASKS = (
    "assembly-v3", "basketball-v3", "bin-picking-v3", "box-close-v3", "button-press-topdown-v3",
    "button-press-topdown-wall-v3", "button-press-v3", "button-press-wall-v3", "coffee-button-v3", "coffee-pull-v3",
    "coffee-push-v3", "dial-turn-v3", "disassemble-v3", "door-close-v3", "door-lock-v3", "door-open-v3",
    "door-unlock-v3", "hand-insert-v3", "drawer-close-v3", "drawer-open-v3", "faucet-open-v3", "faucet-close-v3",
    "hammer-v3", "handle-press-side-v3", "handle-press-v3", "handle-pull-side-v3", "handle-pull-v3", "lever-pull-v3",
    "pick-place-wall-v3", "pick-out-of-hole-v3", "pick-place-v3", "plate-slide-v3", "plate-slide-side-v3",
    "plate-slide-back-v3", "plate-slide-back-side-v3", "peg-insert-side-v3", "peg-unplug-side-v3", "soccer-v3",
    "stick-push-v3", "stick-pull-v3", "push-v3", "push-wall-v3", "push-back-v3", "reach-v3", "reach-wall-v3",
    "shelf-place-v3", "sweep-into-v3", "sweep-v3", "window-open-v3", "window-close-v3",
)
OBS_OBJECT = slice(4, 7)  # observation: hand xyz, gripper opening, object 1 xyz + quat, object 2 xyz + quat, ...
OBS_OBJECT2 = slice(11, 14)
OBS_GOAL = slice(36, 39)  # ... the previous 18 values, goal xyz (39 in all)


def metaworld_module() -> ModuleType:
    """The `metaworld` package; a ValueError with the install command where it is not installed."""
    try:
        import metaworld
    except ModuleNotFoundError as exc:
        if exc.name != "metaworld":
            raise
        raise ValueError(f"Meta-World is not installed: {INSTALL} (it declares mujoco==3.3.0 but runs on mpil's "
                         "MuJoCo; `make venv` installs it)") from None
    return metaworld


def task_names() -> list[str]:
    """The 50 MT50 task names (e.g. "reach-v3"), in metaworld's order."""
    return list(MT50_TASKS)


def check_task(name: str) -> str:
    """`name` if it is an MT50 task, else a ValueError listing the valid ones."""
    if name not in MT50_TASKS:
        raise ValueError(f"task must be a Meta-World MT50 task, got {name!r}; valid: {', '.join(MT50_TASKS)}")
    return name


def make_env(name: str) -> SawyerXYZEnv:
    """A goal-observable env of task `name` (the goal is in the observation, as the experts and MT1 need)."""
    envs = metaworld_module().env_dict.ALL_V3_ENVIRONMENTS_GOAL_OBSERVABLE
    return envs[f"{check_task(name)}-goal-observable"]()


def expert(name: str) -> Policy:
    """metaworld's scripted expert policy of task `name` (`get_action(obs) -> (4,)`)."""
    metaworld_module()
    from metaworld.policies import ENV_POLICY_MAP

    policy: Callable[[], Policy] = ENV_POLICY_MAP[check_task(name)]  # typed as the abstract base; each is concrete
    return policy()


def seeded_reset(env: SawyerXYZEnv, seed: int) -> np.ndarray:
    """Reset `env` into a fresh context drawn by metaworld's sampler seeded with `seed`; the observation."""
    env._freeze_rand_vec = False  # a new context at every reset ...
    env.seeded_rand_vec = True  # ... drawn from env.np_random, not numpy's global generator
    env.seed(seed)
    obs, _ = env.reset()
    return obs


def mt1_tasks(name: str, seed: int) -> list[Task]:
    """metaworld's MT1 contexts of task `name` drawn with `seed` (50 of them; `env.set_task` then reset)."""
    return metaworld_module().MT1(check_task(name), seed=seed).train_tasks


@dataclass(frozen=True)
class Episode:
    """One episode of T steps: observations (T + 1, 39) from the reset on, actions (T, 4), rewards (T,) and
    metaworld's `info["success"]` after each step (T,), the context (`context`), the hand's mocap target
    `mocap` (T + 1, 3) m from the reset on, and the env's action_scale (m per action unit: 0.01), by which
    `MetaWorldEpisodicEnv.q` reads the target in action units (cm)."""

    observations: np.ndarray
    actions: np.ndarray
    rewards: np.ndarray
    success: np.ndarray
    context: dict[str, np.ndarray]
    mocap: np.ndarray
    action_scale: float

    @property
    def q(self) -> np.ndarray:
        """`MetaWorldEpisodicEnv.q` before each step (T, 4): the mocap target (cm) and 0 for the finger."""
        return np.column_stack([self.mocap[:-1] / self.action_scale, np.zeros(len(self.actions))])

    @property
    def commands(self) -> np.ndarray:
        """The command (T, 4) the episodic env's P-controller (`METAWORLD_P`) turns back into this episode's
        actions: per step the mocap target after it (cm; the expert's clipped displacement, 1 cm per unit, added
        to the target before it, then metaworld's workspace clip) and the gripper command clipped to [-1, 1]."""
        return np.column_stack([self.mocap[1:] / self.action_scale, np.clip(self.actions[:, 3], -1.0, 1.0)])

    @property
    def success_last(self) -> bool:
        """Success at the last step: the papers' criterion (Sec. 4.5.1, 5.5)."""
        return bool(self.success[-1])

    @property
    def success_any(self) -> bool:
        """Success at any step: metaworld's original criterion."""
        return bool(self.success.any())

    @property
    def first_success(self) -> int | None:
        """Steps until the first success (the length of an episode that ends on success), None without one."""
        return int(np.argmax(self.success)) + 1 if self.success_any else None


def context(env: SawyerXYZEnv, obs: np.ndarray) -> dict[str, np.ndarray]:
    """The context of the episode `env` was just reset into: metaworld's sampled `rand_vec` (its meaning is
    the task's; mostly object then goal xyz) and, read off the observation, object 1 and 2 and goal positions
    (m; zeros where the task has no second object)."""
    return {"rand_vec": np.asarray(env._last_rand_vec, dtype=np.float64).copy(),
            "object_pos": obs[OBS_OBJECT].copy(), "object2_pos": obs[OBS_OBJECT2].copy(),
            "goal_pos": obs[OBS_GOAL].copy()}


def run_expert(env: SawyerXYZEnv, policy: Policy, obs: np.ndarray, steps: int = EPISODE_STEPS) -> Episode:
    """Let `policy` drive `env` (just reset, at observation `obs`) for `steps` steps, whatever success does
    (the episode has a fixed length, as in the papers' protocol)."""
    ctx = context(env, obs)
    observations, mocap = np.empty((steps + 1, len(obs))), np.empty((steps + 1, 3))
    actions = np.empty((steps, 4))
    rewards, success = np.empty(steps), np.empty(steps, bool)
    observations[0], mocap[0] = obs, env.data.mocap_pos[0]
    with warnings.catch_warnings():
        # metaworld's experts warn whenever a P-gain times the error exceeds the action bound the env clips to
        warnings.filterwarnings("ignore", message=r"Constant\(s\) may be too high")
        for t in range(steps):
            actions[t] = policy.get_action(observations[t])
            observations[t + 1], rewards[t], _, _, info = env.step(actions[t])
            mocap[t + 1] = env.data.mocap_pos[0]
            success[t] = bool(info["success"])
    return Episode(observations, actions, rewards, success, ctx, mocap, float(env.action_scale))


class MetaWorldEpisodicEnv(MujocoTaskEnv):
    """A Meta-World task in the papers' episodic form (Sec. 4.5.1, 5.5; Tables B.1, C.2): registered as
    `mpil/MetaWorld-<task>-v0` for the episodic RL collectors.

    Every reset draws a random context (`seeded_reset`: from `seed`, else from the env's generator); an episode
    has 500 steps whatever happens (truncated at the end, never terminated) and `info["is_success"]` is
    metaworld's success flag at the last step, False before it (`info["success"]` is the flag of every step).
    Observation: metaworld's 39 values (goal included). Action (4,): metaworld's own, x-y-z hand displacement
    command (1 = 1 cm per step, clipped to [-1, 1]) and finger command.

    The ProDMP plans the controlled coordinates `q` (4,): the hand's mocap target x-y-z in cm (metaworld's
    action unit, 1 / action_scale, as in the reference's wrapper) and 0 for the finger; `qdot` is zero (the
    reference's current_vel). Tracked with `METAWORLD_P` (Kp 1 per cm, Kd 0, no torque scale), the collectors'
    PD law gives the reference's P-controller: action = [clip(x_des - x), clip(finger_des)].
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 80}

    def __init__(self, task: str, render_mode: str | None = None, width: int = 480, height: int = 480,
                 camera: str | int = -1) -> None:
        self.task = check_task(task)
        self.metaworld_env = make_env(task)
        model = self.metaworld_env.model
        super().__init__(model, frame_skip=self.metaworld_env.frame_skip, control_dt=self.metaworld_env.dt,
                         render_mode=render_mode, width=width, height=height, camera=camera)
        self.data = self.metaworld_env.data  # metaworld steps its own MjData (the base's new one goes unused)
        self.episode_steps = EPISODE_STEPS
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (39,), np.float64)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (4,), np.float64)
        self._mocap = int(model.body_mocapid[model.body("mocap").id])
        self._steps = 0

    @property
    def q(self) -> np.ndarray:
        """The controlled coordinates (4,): the hand's mocap target x-y-z (cm) and 0 for the finger command."""
        return np.append(self.data.mocap_pos[self._mocap] / self.metaworld_env.action_scale, 0.0)

    @property
    def qdot(self) -> np.ndarray:
        """Zeros (4,): the P-controller has no velocity term."""
        return np.zeros(4)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict]:
        super().reset(seed=seed)
        obs = seeded_reset(self.metaworld_env, int(self.np_random.integers(2**32)) if seed is None else seed)
        self._steps = 0
        return obs, context(self.metaworld_env, obs)

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        a = self.check_action(action)
        obs, reward, _, _, info = self.metaworld_env.step(a)
        self._steps += 1
        end = self._steps >= self.episode_steps
        success = bool(info["success"])
        return obs, float(reward), False, end, {**info, "success": success, "is_success": end and success}


def expert_episodes(name: str, seed: int, episodes: int) -> dict[str, Any]:
    """Run the expert of task `name` in the first `episodes` MT1 contexts drawn with `seed`: per episode its
    success at the last and at any step, steps to the first success and return, their counts, the CPU s."""
    start = time.process_time()
    env, policy = make_env(name), expert(name)
    rows = []
    for task in mt1_tasks(name, seed)[:episodes]:
        env.set_task(task)
        obs, _ = env.reset()
        episode = run_expert(env, policy, obs)
        rows.append({"success_last": episode.success_last, "success_any": episode.success_any,
                     "first_success": episode.first_success, "return": float(episode.rewards.sum())})
    env.close()
    return {"episodes": rows, "success_last": sum(r["success_last"] for r in rows),
            "success_any": sum(r["success_any"] for r in rows), "cpu_s": time.process_time() - start}
