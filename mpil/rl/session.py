"""The books of an episodic-RL run, the same for every algorithm: its folder, resume, episodes, evaluation, logs.

The algorithm files (`mpil.rl.tce`, `mpil.rl.bbrl`, `mpil.rl.top_erl`) hold their whole update and read top to
bottom: sampling, projection, losses, optimiser steps. A `Session` keeps what computes nothing of it: it builds the
collector, the policy and the critic from the config (or an IL run with `init`), locks and resumes the run folder,
runs an iteration's episodes on the iteration's reset seeds with the parameters the algorithm draws, evaluates the
mean policy, and logs and checkpoints an iteration together with the state the algorithm registers
(`Session.start`: its optimisers, learning-rate schedules, replay buffer, target networks). `check` and `numerics`
stop a diverged run in one line.

Exact resume: iteration i draws its reset seeds, parameter noise, time pairs and minibatch orders from
generators seeded by (train.seed, i), so a run killed after iteration i and started again with the same `--out`
continues as if it had not stopped. The evaluation episodes use fixed seeds, the same for every run.

Self-contained checkpoints: each holds the resolved run config (`config`, what `mpil eval rl` builds from) and,
for a run from an IL model, what rebuilds that model (`il_model`, see `init_model`), so evaluating or resuming
it never reads the IL run folder again (it may have been retrained or deleted).
"""

from __future__ import annotations

import copy
import dataclasses
import logging
import math
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import ExitStack, contextmanager
from pathlib import Path
from typing import Any, Generic, TypeVar

import numpy as np
import torch
from torch import Tensor, nn
from tqdm import tqdm

from mpil.config import config_to_dict, convert, read_yaml
from mpil.envs.seeds import VALIDATION_BLOCK, episode_seeds, eval_seeds
from mpil.gaussian import entropy
from mpil.io import lock_dir
from mpil.models import ParamGaussian
from mpil.models.config import ModelConfig, build_model
from mpil.mp import ProDMP
from mpil.policies import ObservationProcessor
from mpil.policies import load as load_policy
from mpil.rl.config import RLConfig, upgrade_run_config
from mpil.rl.policy import EpisodicPolicy, build_policy, il_mean
from mpil.rl.rollout import BanditCollector, Collector, EpisodeBatch, VectorCollector
from mpil.runs import DivergedError, DivergenceGuard, RunFolder

log = logging.getLogger(__name__)

Critic = TypeVar("Critic", bound=nn.Module)

# config fields that do not change what a run computes (the worker count does not: see mpil.rl.rollout)
BOOKKEEPING = ("train.progress", "train.threads", "env.workers", "train.device")
# the setting that most likely made a loss of this name diverge (named in the error)
LIKELY_KEY = {"critic loss": "critic.lr"}
COMMON_STATS = ("iteration", "env_steps", "time_s", "sample_time_s", "update_time_s", "train_return",
                "train_success", "entropy")


def resolve_device(name: str) -> torch.device:
    """"auto" -> CUDA when present, else CPU."""
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if name == "cuda" and not torch.cuda.is_available():
        raise ValueError("train.device is 'cuda' but no CUDA device is present (use 'auto' or 'cpu')")
    return torch.device(name)


def iteration_generator(seed: int, iteration: int) -> torch.Generator:
    """The torch generator of everything random in `iteration` (parameter noise, time pairs, minibatches)."""
    return torch.Generator().manual_seed(int(np.random.SeedSequence([seed, iteration, 1]).generate_state(1)[0]))


def make_collector(cfg: RLConfig) -> Collector:
    """A `VectorCollector` for cfg.env.id, or the `BanditCollector` for id "bandit"."""
    if cfg.env.id == "bandit":
        return BanditCollector(cfg.mp)
    return VectorCollector(cfg.env.id, cfg.mp, cfg.env.pd, cfg.env.context,
                           capacity=max(cfg.env.episodes, cfg.env.eval_episodes), workers=cfg.env.workers)


def init_model(init: Path | str | None, stored: Mapping[str, Any] | None = None
               ) -> tuple[nn.Module, dict[str, Any]] | None:
    """The IL model a policy mean starts from, and what rebuilds it without the IL run: {"model_config",
    "obs_shape", "processor"}, which every RL checkpoint keeps as `il_model`.

    With `stored` (a checkpoint's `il_model`) the model is rebuilt from it and the IL run is not read: its
    weights are in the RL checkpoint, and the IL folder may have been retrained or deleted since. Else the
    policy file `init` (or a train-il run folder's policy.pt) is loaded (`mpil.policies.load`); None when there
    is neither."""
    if stored is not None:
        if "processor" not in stored:
            raise ValueError("the checkpoint's il_model predates policy files (no processor); start the run again")
        model_cfg = convert(ModelConfig, stored["model_config"], "model")
        return build_model(model_cfg, tuple(stored["obs_shape"])), dict(stored)
    if init is None:
        return None
    il = load_policy(init)
    return il.model, {"model_config": config_to_dict(il.model_config), "obs_shape": list(il.obs_shape),
                      "processor": dataclasses.asdict(il.processor)}


def policy_for(cfg: RLConfig, collector: Collector, init: Path | str | None = None, *,
               il_model: Mapping[str, Any] | None = None) -> EpisodicPolicy:
    """The policy of `cfg` for the collector's task (float32, CPU): the reference MLP, or around the mean of
    the IL run `init` (ValueError naming what does not fit). il_model: an RL checkpoint's `il_model`, from
    which the IL model is rebuilt instead of reading `init` (`init_model`)."""
    return _build_policy(cfg, collector, init_model(init, il_model), init)


def _build_policy(cfg: RLConfig, collector: Collector, il: tuple[nn.Module, dict[str, Any]] | None,
                  init: Path | str | None) -> EpisodicPolicy:
    mean_net = None
    if il is not None:
        model, description = il
        processor = convert(ObservationProcessor, description["processor"], "il_model.processor")
        mean_net = il_mean(model.train(), obs_dim=collector.context_dim, spec=cfg.mp, prodmp=collector.mp,
                           source=str(init), processor=processor)
    pc = cfg.policy
    return build_policy(collector.context_dim, collector.mp.num_params, pc.hidden, pc.activation,
                        min_std=pc.min_std, init_std=pc.init_std, contextual_cov=pc.contextual_cov,
                        mean_net=mean_net)


def check(cfg: RLConfig, name: str, value: float, iteration: int) -> float:
    """The divergence guard on a loss: a non-finite `value` stops the run in one line naming the iteration and the
    setting that most likely caused it (`LIKELY_KEY`, else the policy's train.lr); the last good checkpoint (the
    previous iteration's) is kept. Returns `value`."""
    try:
        DivergenceGuard(factor=math.inf).check(name, value, f"iteration {iteration}")  # RL losses wander: finite only
    except DivergedError as e:
        raise DivergedError(f"{e}; likely cause: {_setting(cfg, LIKELY_KEY.get(name, 'train.lr'))}") from None
    return value


@contextmanager
def numerics(cfg: RLConfig, iteration: int, what: str, key: str = "train.lr") -> Iterator[None]:
    """Turn a numerical failure of `what` inside the block (a RuntimeError: a Cholesky factorisation, the KL
    projection's root search, a non-finite policy output) into a one-line DivergedError naming `key`, its likely
    cause; the last good checkpoint is kept. Out of memory is no numerical failure: it passes."""
    try:
        yield
    except torch.OutOfMemoryError:
        raise
    except RuntimeError as e:
        raise DivergedError(f"iteration {iteration}: {what} failed ({str(e).splitlines()[0]}); stopped, the last "
                            f"good checkpoint is kept (likely cause: {_setting(cfg, key)})") from e


def _setting(cfg: RLConfig, key: str) -> str:
    section, name = key.split(".")
    return f"{key} = {getattr(getattr(cfg, section), name)}"


def _state_dict(obj: Any) -> Any:
    return [o.state_dict() for o in obj] if isinstance(obj, list) else obj.state_dict()


def _load_state_dict(obj: Any, state: Any) -> None:
    for o, sd in zip(obj, state) if isinstance(obj, list) else [(obj, state)]:
        o.load_state_dict(sd)


class Session(Generic[Critic]):
    """The books of one run: see the module doc. Built by `Session.open`, started by `Session.start`.

    Attributes: cfg; run (the `RunFolder`); collector; policy and critic on (device, dtype); mp: the collector's
    ProDMP copied onto the device (the collector keeps its own: with one worker it is the live env's);
    initial_entropy: H_0, the mean entropy of the behaviour policy at the run's first iteration (nats), where the
    entropy schedule starts."""

    def __init__(self, cfg: RLConfig, run: RunFolder, collector: Collector, policy: EpisodicPolicy, critic: Critic,
                 stats: Sequence[str], device: torch.device, dtype: torch.dtype) -> None:
        self.cfg, self.run, self.collector = cfg, run, collector
        self.policy, self.critic, self.device, self.dtype = policy, critic, device, dtype
        self.mp: ProDMP = copy.deepcopy(collector.mp).to(device)
        self.stats = tuple(stats)
        self.iteration = 0
        self.env_steps = 0
        self.initial_entropy: float | None = None
        self.elapsed = 0.0
        self.sample_time = 0.0
        self.bar: tqdm | None = None
        self.held = ExitStack()  # the folder lock and the collector, released by close
        self.il_model: dict[str, Any] | None = None  # what rebuilds an --init IL mean (`init_model`)
        self.resumed: dict[str, Any] | None = None  # the checkpoint a resumed run continues from, until `start`
        self.state: dict[str, Any] = {}  # the algorithm's, registered by `start`

    # -- setup ------------------------------------------------------------------------------------------------
    @classmethod
    def open(cls, cfg: RLConfig, algo: str, out: Path | str, *, critic: Callable[[Collector], Critic],
             init: Path | str | None = None, stats: Sequence[str] = (),
             collector: Collector | None = None) -> Session[Critic]:
        """Lock the run folder `out` (`mpil.io.lock_dir`, until `close`: a second run into it is refused with one line),
        check it holds nothing or a compatible run, and build the collector, the policy and `critic(collector)` (in
        that order after seeding torch with train.seed: the initial weights). A resumed run is restored by `start`.

        algo: the calling algorithm; a config naming another is refused in one line. collector: use this one instead
        of the config's (the tests' tasks)."""
        if cfg.algo != algo:
            raise ValueError(f"--algo {algo} differs from the config's algo ({cfg.algo}); leave --algo out or set "
                             f"algo: {algo}")
        held = ExitStack()
        held.enter_context(lock_dir(out, f"finetune --algo {algo}"))
        try:
            _refuse_renamed_keys(Path(out))
            run = RunFolder(out, {**config_to_dict(cfg), "init": None if init is None else str(init)},
                            ignore=BOOKKEEPING)
            state = run.resume_state()
            if cfg.train.threads:
                torch.set_num_threads(cfg.train.threads)
            device, dtype = resolve_device(cfg.train.device), getattr(torch, cfg.train.dtype)
            collector = collector or make_collector(cfg)
            held.callback(collector.close)
            torch.manual_seed(cfg.train.seed)  # the networks' initial weights
            # a resumed run rebuilds the IL model from its own checkpoint: the IL folder may have changed since
            il = init_model(init, None if state is None else state.get("il_model"))
            policy = _build_policy(cfg, collector, il, init)
            session = cls(cfg, run, collector, policy.to(device, dtype), critic(collector).to(device, dtype), stats,
                          device, dtype)
            session.il_model = None if il is None else il[1]
            session.resumed = state
        except BaseException:
            held.close()
            raise
        session.held = held
        return session

    def start(self, **state: Any) -> None:
        """Register the algorithm's state under these names (objects with state_dict / load_state_dict, or lists of
        them: its optimisers, learning-rate schedules, replay buffer, target networks), saved in every checkpoint;
        in a resumed run restore it, the policy, the critic and the books from the last checkpoint; then start the
        books (config.yaml, git.txt, TensorBoard)."""
        self.state = state
        if self.resumed is not None:
            self._restore(self.resumed)
            self.resumed = None
        self.run.start()

    def _restore(self, state: dict[str, Any]) -> None:
        try:
            self.policy.load_state_dict(state["model"])
        except RuntimeError as e:  # a checkpoint from before `il_model` whose --init run was retrained since
            raise ValueError(f"{self.run.last}: the policy weights do not fit the policy of the config "
                             f"({str(e).splitlines()[0]})") from None
        self.critic.load_state_dict(state["critic"])
        for name, obj in self.state.items():
            _load_state_dict(obj, state[name])
        self.iteration, self.env_steps = state["iteration"], state["env_steps"]
        self.initial_entropy, self.elapsed = state["initial_entropy"], state["elapsed"]
        for row in self.run.history:
            for name in self.stats:
                if row.get(name) is not None:
                    check(self.cfg, name.replace("_", " "), row[name], row["iteration"])
        log.info("resuming %s after iteration %d", self.run.path, self.iteration)

    def tensor(self, array: np.ndarray) -> Tensor:
        return torch.as_tensor(array, dtype=self.dtype, device=self.device)

    # -- an iteration's books ---------------------------------------------------------------------------------
    def iterations(self) -> range:
        """The iterations still to run (1-based); evaluates the initial policy first in a fresh run."""
        if self.iteration == 0:
            self._log_row({"iteration": 0}, evaluate=True)
            self._save(best=True)
        if self.cfg.train.progress:
            self.bar = tqdm(total=self.cfg.train.iterations, initial=self.iteration, unit="it",
                            desc=f"{self.cfg.algo} {self.cfg.name}")
        return range(self.iteration + 1, self.cfg.train.iterations + 1)

    def collect(self, iteration: int, draw: Callable[[ParamGaussian], Tensor]) -> tuple[EpisodeBatch, ParamGaussian]:
        """Run the iteration's env.episodes training episodes on their reset seeds (`episode_seeds`), each with the
        ProDMP parameters draw(pi) picks from the policy's Gaussian pi on the episodes' contexts (N, P).

        Returns the batch and pi, detached: the behaviour policy. Counts the env steps and the sampling time, and
        records H_0 at the run's first iteration."""
        n = self.cfg.env.episodes
        behaviour: list[ParamGaussian] = []

        @torch.no_grad()
        def act(contexts: np.ndarray) -> np.ndarray:
            pred = self.policy(self.tensor(contexts))
            behaviour.append(ParamGaussian(pred.mean.detach(), pred.chol.detach()))
            return draw(pred).double().cpu().numpy()

        start = time.perf_counter()
        batch = self.collector.collect(episode_seeds(self.cfg.train.seed, iteration, n), act)
        self.sample_time = time.perf_counter() - start
        self.env_steps += n * self.collector.steps
        if self.initial_entropy is None:
            assert behaviour[0].chol is not None  # a policy's Gaussian has a factor
            self.initial_entropy = float(entropy(behaviour[0].chol).mean())
        return batch, behaviour[0]

    @torch.no_grad()
    def evaluate(self) -> dict[str, float]:
        """Mean-policy episodes on the fixed validation starts (`eval_seeds` block VALIDATION_BLOCK, never the
        final test starts of `mpil eval rl`): mean return, success rate, final-info means."""
        n = self.cfg.env.eval_episodes
        act = lambda c: self.policy(self.tensor(c)).mean.double().cpu().numpy()  # noqa: E731
        batch = self.collector.collect(eval_seeds(n, VALIDATION_BLOCK), act)
        out = {"eval_return": float(batch.returns.mean()), "eval_success": float(batch.success.mean())}
        out.update({f"eval_{k}": float(np.nanmean(v)) for k, v in sorted(batch.final.items())
                    if np.isfinite(v).any()})
        return out

    def end_iteration(self, iteration: int, batch: EpisodeBatch, stats: dict[str, float], update_time: float) -> None:
        """Log the iteration (evaluating when due) and checkpoint it."""
        self.iteration = iteration
        due = iteration % self.cfg.env.eval_every == 0 or iteration == self.cfg.train.iterations
        self.elapsed += self.sample_time + update_time
        row = {"iteration": iteration, "sample_time_s": self.sample_time, "update_time_s": update_time,
               "train_return": float(batch.returns.mean()), "train_success": float(batch.success.mean()),
               "entropy": float(entropy(self.policy(self.tensor(batch.contexts)).chol.detach()).mean()), **stats}
        self._log_row(row, evaluate=due)
        self._save(best=due and self._best_so_far())
        if self.bar is not None:
            last = next((r["eval_success"] for r in reversed(self.run.history) if r.get("eval_success") is not None),
                        float("nan"))
            self.bar.set_postfix(success=f"{last:.2f}", ret=f"{row['train_return']:.1f}")
            self.bar.update(1)

    def _log_row(self, row: dict[str, Any], evaluate: bool) -> None:
        full: dict[str, Any] = {k: None for k in (*COMMON_STATS, *self.stats)}
        if self.run.history:
            full.update({k: None for k in self.run.history[0]})
        full.update(row)
        full.update(env_steps=self.env_steps, time_s=self.elapsed)
        if evaluate:
            full.update(self.evaluate())
        self.run.log(full, self.iteration)

    def _best_so_far(self) -> bool:
        """Whether the last evaluation is the run's best (success, then return; a tie goes to the later one):
        its policy becomes checkpoints/best.pt, which `mpil eval rl` evaluates with train.keep: best."""
        rows = [r for r in self.run.history if r.get("eval_success") is not None]
        key = lambda r: (r["eval_success"], r["eval_return"])  # noqa: E731
        return bool(rows) and key(rows[-1]) >= max(map(key, rows))

    def _save(self, best: bool) -> None:
        self.run.save({"model": self.policy.state_dict(), "critic": self.critic.state_dict(),
                       **{name: _state_dict(obj) for name, obj in self.state.items()}, "iteration": self.iteration,
                       "env_steps": self.env_steps, "initial_entropy": self.initial_entropy,
                       "elapsed": self.elapsed, "algo": self.cfg.algo, "config": self.run.config,
                       "il_model": self.il_model,
                       "context_dim": self.collector.context_dim, "num_params": self.policy.num_params},
                      best=best)

    def close(self) -> None:
        """Close the progress bar, the run's books and the collector, and release the folder's lock."""
        if self.bar is not None:
            self.bar.close()
        self.run.close()
        self.held.close()


def _refuse_renamed_keys(out: Path) -> None:
    """ValueError in one line when `out` holds a run of an earlier release, whose config.yaml names keys renamed
    since (`upgrade_run_config`): it evaluates, but it does not resume."""
    recorded = out / "config.yaml"
    if not (out / "checkpoints" / "last.pt").exists() or not recorded.exists():
        return
    tree = read_yaml(recorded)
    renamed = upgrade_run_config(tree)[1] if isinstance(tree, dict) else []
    if renamed:
        raise ValueError(f"{out} holds a run of an earlier release (its config.yaml names {', '.join(renamed)}, "
                         "renamed since); mpil eval rl evaluates it, but it does not resume: choose another --out")
