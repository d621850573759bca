"""Episodic rollouts: one ProDMP parameter vector per episode, executed through the env's joint PD tracking.

What the reference code's MP wrapper does: reset, show the policy the context, map its parameter vector w to
desired joint positions and velocities at t = dt..T dt from the measured start state (t_0 = 0, q_0, qdot_0; the
ProDMP's a = Psi^T w of Eq. 4.2 with its initial condition), track them with the PD and step the env; the per-step
record is
what TCE and TOP-ERL learn from. The execution itself is `mpil.rollout.sim.execute_prodmp`; this module only
batches it.

A collector hides where the episodes run (`Collector`: `collect(seeds, act)`). `VectorCollector` runs them on
a gymnasium vector env, one worker process per core (`SyncVectorEnv` for one). Episode k of a call always gets
reset seed seeds[k] and parameters act(contexts)[k], and the policy is asked once for the whole batch, so the
result does not depend on the number of workers. `BanditCollector` is the known-answer task of the tests (no
simulator). A multi-machine collector (e.g. Ray actors running `EpisodicBatchEnv`) would implement the same
interface.
"""

from __future__ import annotations

import math
import os
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, fields
from functools import partial
from typing import Any, Protocol, cast

import gymnasium as gym
import numpy as np
import torch
from torch import Tensor

from mpil.builders.teleop import TELEOP_PD
from mpil.envs.base import TaskEnv
from mpil.envs.control import BOX_PUSHING_PD, HOPPER_JUMP_PD, METAWORLD_P, JointPD
from mpil.models import MPSpec, make_prodmp
from mpil.mp import ProDMP
from mpil.workers import die_with_parent, ignore_interrupts, ignoring_interrupts

PD_GAINS: dict[str, JointPD] = {"box_pushing": BOX_PUSHING_PD, "hopper_jump": HOPPER_JUMP_PD, "teleop": TELEOP_PD,
                                "metaworld": METAWORLD_P}
"""Joint PD gains by name (`env.pd` in the configs): the reference's soft box-pushing gains, the hopper's, the
box-push operator's stiff gains the demos were recorded with (the IL -> RL configs), and Meta-World's P-controller
(the mpil/MetaWorld-<task>-v0 envs)."""

Act = Callable[[np.ndarray], np.ndarray]
"""contexts (N, F) -> ProDMP parameters (N, P)."""


@dataclass
class EpisodeBatch:
    """N episodes of T control steps (numpy float64 unless noted).

    contexts (N, F): what the policy saw; params (N, P): the executed ProDMP parameters; init_pos, init_vel
    (N, D): the start state the ProDMP was conditioned on (t_0 = 0); states (N, T+1, S): s_0..s_T, the env
    observation plus the time t (s); desired_pos, desired_vel (N, T, D): the commanded trajectory at
    t = dt..T dt; rewards (N, T); q (N, T+1, D): measured joint positions; success (N,) bool; final: numeric
    entries of the last step's info, each (N,) (NaN where an episode lacks one).
    """

    contexts: np.ndarray
    params: np.ndarray
    init_pos: np.ndarray
    init_vel: np.ndarray
    states: np.ndarray
    desired_pos: np.ndarray
    desired_vel: np.ndarray
    rewards: np.ndarray
    q: np.ndarray
    success: np.ndarray
    final: dict[str, np.ndarray] = field(default_factory=dict)

    @property
    def returns(self) -> np.ndarray:
        """Episode returns (N,)."""
        return self.rewards.sum(-1)

    def tensors(self, dtype: torch.dtype, device: torch.device | str) -> dict[str, torch.Tensor]:
        """The array fields as tensors of `dtype` on `device` (success as bool)."""
        out = {}
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, np.ndarray):
                out[f.name] = torch.as_tensor(value, device=device, dtype=torch.bool if f.name == "success" else dtype)
        return out


def event_rewards(rewards: Tensor, event_step: Tensor) -> Tensor:
    """The reference's `make_mdp_reward`: each episode's rewards from its event's step on, summed onto that step.

    rewards (N, T); event_step (N,) the 1-based control step of the event (reward index event_step - 1), 0 where
    it did not happen (that episode is unchanged) -> (N, T) with zeros after the event and the same returns.
    E.g. the sparse hopper reward, paid at the last step from the jump's max height, moves to the take-off step,
    where the state (and so V) can predict it.
    """
    num_steps = rewards.shape[-1]
    if event_step.shape != rewards.shape[:1] or bool(((event_step < 0) | (event_step > num_steps)).any()):
        raise ValueError(f"event steps must be ({rewards.shape[0]},) values in [0, {num_steps}], "
                         f"got shape {tuple(event_step.shape)}, range [{event_step.min()}, {event_step.max()}]")
    index = event_step.long() - 1
    happened = index >= 0
    from_event = torch.arange(num_steps, device=rewards.device) >= index[:, None]
    moved = (rewards * from_event).sum(-1)
    out = torch.where(happened[:, None] & from_event, torch.zeros_like(rewards), rewards)
    out[happened, index[happened]] = moved[happened]
    return out


def episode_rewards(batch: EpisodeBatch, rewards: Tensor, key: str) -> Tensor:
    """The rewards TCE and TOP-ERL learn from: as paid, or with `key` (train.reward_event) moved by `event_rewards`."""
    if not key:
        return rewards
    if key not in batch.final or not np.isfinite(batch.final[key]).all():
        raise ValueError(f"train.reward_event {key!r} is not a numeric entry of every episode's last-step info "
                         f"(it has: {', '.join(sorted(batch.final)) or 'nothing'})")
    return event_rewards(rewards, torch.as_tensor(batch.final[key], device=rewards.device))


class Collector(Protocol):
    """Runs episodes for a policy: the interface the algorithms see."""

    mp: ProDMP
    dt: float
    steps: int
    context_dim: int
    state_dim: int
    num_dof: int

    def collect(self, seeds: Sequence[int], act: Act) -> EpisodeBatch: ...  # pragma: no cover

    def close(self) -> None: ...  # pragma: no cover


def _numeric(info: dict[str, Any]) -> dict[str, float]:
    return {k: float(v) for k, v in info.items()
            if isinstance(v, (bool, int, float, np.number)) and not isinstance(v, np.ndarray)}


class _BatchTaskEnv(TaskEnv, Protocol):
    """What `EpisodicBatchEnv` reads of an unwrapped mpil env: a `TaskEnv` with a box observation space."""

    observation_space: gym.spaces.Box


class EpisodicBatchEnv(gym.Env):
    """Up to `per_env` whole episodes of a registered env per `step`: the unit a vector-env worker runs.

    `reset(options={"seeds": all_seeds})` resets this worker's share, episodes index*per_env .. of the call
    (fewer in the last worker), and returns their contexts (per_env, F) (zero rows past the share).
    `step(params (per_env, P))` executes them with `execute_prodmp` and returns the per-step record in `info`
    (padded to per_env rows); it never reports an end, so the vector env never auto-resets.
    """

    observation_space: gym.spaces.Box
    action_space: gym.spaces.Box

    def __init__(self, env_id: str, mp: MPSpec, pd: str, context: Sequence[int], index: int, per_env: int) -> None:
        import mpil.envs  # noqa: F401  (registers the ids in this worker)

        torch.set_num_threads(1)
        if pd not in PD_GAINS:
            raise ValueError(f"env.pd must be one of {sorted(PD_GAINS)}, got {pd!r}")
        # one env per episode of the share: each keeps its reset state until the batch is executed
        self.envs = [gym.make(env_id, disable_env_checker=True) for _ in range(per_env)]
        self.env = self.envs[0]
        base = cast(_BatchTaskEnv, self.env.unwrapped)
        self.pd = PD_GAINS[pd]
        spec = self.env.spec
        if spec is None or spec.max_episode_steps is None:
            raise ValueError(f"{env_id} is registered without max_episode_steps (the episode's length)")
        self.steps = int(spec.max_episode_steps)
        self.dt = float(base.dt)
        self.num_dof = int(base.action_space.shape[0])
        if mp.num_dof != self.num_dof:
            raise ValueError(f"mp.num_dof is {mp.num_dof}, but {env_id} has {self.num_dof} actuated joints; set "
                             f"mp.num_dof: {self.num_dof}")
        self.mp = make_prodmp(mp, duration=self.steps * self.dt)
        obs_dim = int(base.observation_space.shape[0])
        self.context = np.arange(obs_dim) if not context else np.asarray(context)
        if self.context.max() >= obs_dim:
            raise ValueError(f"env.context indices must be < {obs_dim} (the observation size), got {list(context)}")
        self.index, self.per_env = int(index), int(per_env)
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (per_env, len(self.context)), np.float64)
        self.action_space = gym.spaces.Box(-np.inf, np.inf, (per_env, self.mp.num_params), np.float64)
        self._share: list[np.ndarray] | None = None  # the reset observations of this worker's episodes

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict]:
        seeds = list((options or {}).get("seeds", []))
        start = self.index * self.per_env
        self._share = []
        contexts = np.zeros(self.observation_space.shape)
        for env, s in zip(self.envs, seeds[start:start + self.per_env]):
            obs, _ = env.reset(seed=int(s))
            contexts[len(self._share)] = obs[self.context]
            self._share.append(obs)
        return contexts, {}

    def step(self, params: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict]:
        from mpil.rollout.sim import execute_prodmp

        if self._share is None:
            raise ValueError("step needs a reset with seeds first (one batch of episodes per reset)")
        t, d = self.steps, self.num_dof
        obs_dim = cast(_BatchTaskEnv, self.env.unwrapped).observation_space.shape[0]
        k = self.per_env
        rec: dict[str, Any] = {"states": np.zeros((k, t + 1, obs_dim + 1)), "desired_pos": np.zeros((k, t, d)),
               "desired_vel": np.zeros((k, t, d)), "rewards": np.zeros((k, t)), "q": np.zeros((k, t + 1, d)),
               "init_pos": np.zeros((k, d)), "init_vel": np.zeros((k, d)), "success": np.zeros(k, dtype=bool)}
        finals: list[dict[str, float]] = []
        for j, (env, obs) in enumerate(zip(self.envs, self._share)):
            base = cast(_BatchTaskEnv, env.unwrapped)
            rec["init_pos"][j], rec["init_vel"][j] = base.q, base.qdot
            r = execute_prodmp(env, self.mp, torch.as_tensor(params[j], dtype=torch.float64), obs=obs,
                               pd=self.pd)
            n = r.rewards.shape[0]  # < T only if the env ended early (a failed simulation): pad with the last
            pad = lambda a, size: np.concatenate([a, np.repeat(a[-1:], size - a.shape[0], 0)])  # noqa: E731
            times = self.dt * np.arange(t + 1)[:, None]
            rec["states"][j] = np.concatenate([pad(r.observations, t + 1), times], -1)
            rec["desired_pos"][j], rec["desired_vel"][j] = pad(r.desired_pos, t), pad(r.desired_vel, t)
            rec["rewards"][j, :n] = r.rewards
            rec["q"][j] = pad(r.q, t + 1)
            rec["success"][j] = r.success
            finals.append(_numeric(r.infos[-1]))
        keys = sorted(set().union(*finals))
        rec["final"] = {key: np.array([f.get(key, np.nan) for f in finals]
                                      + [np.nan] * (k - len(finals))) for key in keys}
        self._share = None
        return np.zeros(self.observation_space.shape), 0.0, False, False, rec

    def close(self) -> None:
        for env in self.envs:
            env.close()


def _worker_env(parent: int, *args: Any) -> EpisodicBatchEnv:
    """`EpisodicBatchEnv(*args)` in a vector-env worker: it dies with `parent` and leaves Ctrl-C to it (the
    parent ends the workers; their KeyboardInterrupt tracebacks would bury its one line). AsyncVectorEnv also
    calls it in `parent` itself, for the spaces: there it only builds the env."""
    if os.getpid() != parent:
        ignore_interrupts()
        die_with_parent(parent)
    return EpisodicBatchEnv(*args)


def default_workers(episodes: int) -> int:
    """One worker per usable core, at most one per episode."""
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    return max(1, min(cores, episodes))


class VectorCollector:
    """`Collector` on a gymnasium vector env of `workers` `EpisodicBatchEnv`s (AsyncVectorEnv, or SyncVectorEnv
    for one worker); a call runs at most `capacity` episodes. The worker processes ignore Ctrl-C and die with
    this one; an interrupted collect ends them at once."""

    def __init__(self, env_id: str, mp: MPSpec, pd: str = "box_pushing", context: Sequence[int] = (), *,
                 capacity: int, workers: int = 0) -> None:
        if capacity < 1 or workers < 0:
            raise ValueError(f"capacity must be >= 1 and workers >= 0, got {capacity}, {workers}")
        self.workers = workers or default_workers(capacity)
        self.per_env = math.ceil(capacity / self.workers)
        self.capacity = self.per_env * self.workers
        shares = [(env_id, mp, pd, list(context), i, self.per_env) for i in range(self.workers)]
        probe = EpisodicBatchEnv(*shares[0])  # the task's sizes, and a bad id or config fails here, not in a worker
        self.mp, self.dt, self.steps, self.num_dof = probe.mp, probe.dt, probe.steps, probe.num_dof
        self.context_dim = probe.observation_space.shape[1]
        self.state_dim = cast(_BatchTaskEnv, probe.env.unwrapped).observation_space.shape[0] + 1
        if self.workers == 1:
            self.envs: gym.vector.VectorEnv = gym.vector.SyncVectorEnv([lambda: probe])
        else:
            probe.close()
            fns = [partial(_worker_env, os.getpid(), *share) for share in shares]
            with ignoring_interrupts():  # the workers ignore Ctrl-C from their start (inherited), not only later
                self.envs = gym.vector.AsyncVectorEnv(fns, context="spawn")

    def collect(self, seeds: Sequence[int], act: Act) -> EpisodeBatch:
        n = len(seeds)
        if not 1 <= n <= self.capacity:
            raise ValueError(f"a collect runs 1 to {self.capacity} episodes, got {n}")
        try:
            return self._collect(seeds, act)
        except KeyboardInterrupt:
            self._terminate()
            raise

    def _collect(self, seeds: Sequence[int], act: Act) -> EpisodeBatch:
        n = len(seeds)
        obs, _ = self.envs.reset(options={"seeds": [int(s) for s in seeds]})
        contexts = obs.reshape(-1, obs.shape[-1])[:n]
        params = np.asarray(act(contexts), dtype=np.float64)
        if params.shape != (n, self.mp.num_params):
            raise ValueError(f"act must return parameters ({n}, {self.mp.num_params}), got {params.shape}")
        padded = np.zeros((self.capacity, params.shape[1]))
        padded[:n] = params
        _, _, _, _, info = self.envs.step(padded.reshape(self.workers, self.per_env, -1))
        flat = lambda a: a.reshape(-1, *a.shape[2:])[:n]  # noqa: E731  (workers x per_env -> episodes)
        return EpisodeBatch(contexts, params, **{k: flat(info[k]) for k in
                                                 ("init_pos", "init_vel", "states", "desired_pos", "desired_vel",
                                                  "rewards", "q", "success")},
                            final={k: flat(v) for k, v in info["final"].items() if not k.startswith("_")})

    def _terminate(self) -> None:
        """End the workers now, amid their episodes (a plain close would wait for the batch to finish)."""
        if isinstance(self.envs, gym.vector.AsyncVectorEnv):
            with warnings.catch_warnings():  # gymnasium warns of the pending step it is told to drop
                warnings.simplefilter("ignore")
                self.envs.close(terminate=True)

    def close(self) -> None:
        self.envs.close()


class BanditCollector:
    """A one-step episodic task with a known optimum (no simulator), for the algorithms' known-answer tests.

    Context c ~ U(-1, 1) from the episode's seed. The "execution" is the 1-DoF ProDMP from rest at 0 over T
    steps of dt; the reward of step t is -(y_t - c f_t)^2 with f the trajectory of fixed parameters theta_f.
    With a zero start state the trajectory is linear in the parameters, so the optimum is params = c theta_f
    (return 0); `success` is an RMS error below `tolerance`. States are (c, y_t).
    """

    def __init__(self, mp: MPSpec, steps: int = 25, dt: float = 0.04, tolerance: float = 0.05) -> None:
        self.steps, self.dt, self.tolerance = int(steps), float(dt), float(tolerance)
        if mp.num_dof != 1:
            raise ValueError(f"mp.num_dof is {mp.num_dof}, but the bandit task has 1 DoF; set mp.num_dof: 1")
        self.mp = make_prodmp(mp, duration=self.steps * self.dt)
        self.context_dim, self.state_dim, self.num_dof = 1, 2, 1
        k = self.mp.num_basis + 1
        self.optimum_direction = torch.linspace(1.0, -1.0, k, dtype=torch.float64)  # theta_f
        self.times = self.dt * torch.arange(1, self.steps + 1, dtype=torch.float64)
        self._zero = torch.zeros(1, 1, dtype=torch.float64)
        self.target = self._trajectory(self.optimum_direction[None])[0]  # f (T,)

    def _trajectory(self, params: torch.Tensor) -> torch.Tensor:
        return self.mp.trajectory(params, self.times, init_pos=self._zero, init_vel=self._zero).pos[..., 0]

    def collect(self, seeds: Sequence[int], act: Act) -> EpisodeBatch:
        c = np.array([np.random.default_rng(int(s)).uniform(-1.0, 1.0) for s in seeds])[:, None]
        params = np.asarray(act(c), dtype=np.float64)
        traj = self.mp.trajectory(torch.as_tensor(params), self.times, init_pos=self._zero.expand(len(c), 1),
                                  init_vel=self._zero.expand(len(c), 1))
        pos, vel = traj.pos.numpy(), traj.vel.numpy()
        error = pos[..., 0] - c * self.target.numpy()
        y = np.concatenate([np.zeros((len(c), 1)), pos[..., 0]], 1)
        states = np.stack([np.repeat(c, self.steps + 1, 1), y], -1)
        rms = np.sqrt((error**2).mean(-1))
        zeros = np.zeros((len(c), 1))
        return EpisodeBatch(c, params, zeros, zeros, states, pos, vel, -(error**2), y[..., None],
                            rms < self.tolerance, final={"rms_error": rms})

    def close(self) -> None:
        pass
