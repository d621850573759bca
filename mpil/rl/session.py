"""What every episodic-RL trainer shares around its update: setup, seeds, sampling, projection, evaluation, books.

The algorithm files (`mpil.rl.tce`, `mpil.rl.bbrl`, `mpil.rl.top_erl`) read top to bottom; they call a `Session`
for the parts that are the same in each: build the collector, policy, critic and optimisers from the config (or
an IL run with `init`), resume a run folder, draw an iteration's episodes from the behaviour policy, project a policy
output against it, evaluate the mean policy, and log / checkpoint an iteration.

Exact resume: iteration i draws its reset seeds, parameter noise, time pairs and minibatch orders from
generators seeded by (train.seed, i), so a run killed after iteration i and started again with the same `--out`
continues as if it had not stopped. The evaluation episodes use fixed seeds, the same for every run.

Self-contained checkpoints: each holds the resolved run config (`config`, what `mpil eval rl` builds from) and,
for a run from an IL model, what rebuilds that model (`il_model`, see `init_model`), so evaluating or resuming
it never reads the IL run folder again (it may have been retrained or deleted).
"""

from __future__ import annotations

import logging
import math
import time
import warnings
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import ExitStack, contextmanager
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import Tensor, nn
from tqdm import tqdm

from mpil.config import config_to_dict, convert, read_yaml
from mpil.gaussian import entropy
from mpil.io import lock_dir
from mpil.models import ParamGaussian
from mpil.models.config import ModelConfig, build_model
from mpil.rl.config import RLConfig, upgrade_run_config
from mpil.rl.critic import ValueNet
from mpil.rl.policy import EpisodicPolicy, build_policy, il_mean
from mpil.rl.projections import distance, entropy_projection, entropy_target, project_cov, project_mean
from mpil.rl.rollout import BanditCollector, Collector, EpisodeBatch, VectorCollector
from mpil.runs import DivergedError, DivergenceGuard, RunFolder, load_model

log = logging.getLogger(__name__)

EVAL_SEED = 1_000_000_000  # evaluation episode k resets with seed EVAL_SEED + k, in every run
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


def episode_seeds(seed: int, iteration: int, count: int) -> list[int]:
    """Reset seeds of the `count` training episodes of `iteration` (distinct across iterations)."""
    base = int(np.random.SeedSequence([seed, iteration]).generate_state(1, np.uint32)[0]) % (2**31)
    return [base + k for k in range(count)]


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
    "obs_shape", "obs_time_stamp"}, which every RL checkpoint keeps as `il_model`.

    With `stored` (a checkpoint's `il_model`) the model is rebuilt from it and the IL run is not read: its
    weights are in the RL checkpoint, and the IL folder may have been retrained or deleted since. Else the
    IL run `init` is loaded (its weights, from its best checkpoint); None when there is neither."""
    if stored is not None:
        model_cfg = convert(ModelConfig, stored["model_config"], "model")
        return build_model(model_cfg, tuple(stored["obs_shape"])), dict(stored)
    if init is None:
        return None
    model, ckpt = load_model(init)
    return model, {"model_config": ckpt["model_config"], "obs_shape": list(ckpt["obs_shape"]),
                   "obs_time_stamp": bool(ckpt.get("obs_time_stamp", False))}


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
        settings = {k: getattr(cfg.mp, k) for k in ("num_basis", "tau", "alpha", "alpha_phase", "basis_width",
                                                    "relative_goal")}
        scale = collector.mp.param_scale.repeat(collector.num_dof)
        mean_net = il_mean(model.train(), obs_dim=collector.context_dim, num_dof=collector.num_dof,
                           mp_settings=settings, param_scale=scale, source=str(init),
                           time_stamp=bool(description["obs_time_stamp"]))
    pc = cfg.policy
    return build_policy(collector.context_dim, collector.mp.num_params, pc.hidden, pc.activation,
                        min_std=pc.min_std, init_std=pc.init_std, contextual_cov=pc.contextual_cov,
                        mean_net=mean_net)


class Session:
    """One run of an episodic-RL algorithm: see the module doc. Built by `Session.open`."""

    def __init__(self, cfg: RLConfig, algo: str, run: RunFolder, collector: Collector, policy: EpisodicPolicy,
                 critic: nn.Module, stats: Sequence[str], device: torch.device, dtype: torch.dtype) -> None:
        self.cfg, self.algo, self.run, self.collector = cfg, algo, run, collector
        self.policy, self.critic, self.device, self.dtype = policy, critic, device, dtype
        self.stats = tuple(stats)
        tc = cfg.train
        self.opt = torch.optim.Adam(policy.parameters(), lr=tc.lr, weight_decay=tc.weight_decay)
        self.critic_opt = torch.optim.Adam(critic.parameters(), lr=cfg.critic.lr, weight_decay=cfg.critic.weight_decay)
        decay = lambda: torch.optim.lr_scheduler.LinearLR  # noqa: E731
        self.schedulers = [decay()(o, 1.0, tc.final_lr_fraction, tc.decay_iterations)
                           for o in (self.opt, self.critic_opt)]
        self.guard = DivergenceGuard(factor=math.inf)  # RL losses wander by orders of magnitude: non-finite only
        self.iteration = 0
        self.env_steps = 0
        self.initial_entropy: float | None = None
        self.elapsed = 0.0
        self.bar: tqdm | None = None
        self.held = ExitStack()  # the folder lock and the collector, released by close
        self.extras: dict[str, Any] = {}
        self.il_model: dict[str, Any] | None = None  # what rebuilds an --init IL mean (`init_model`)

    # -- setup ------------------------------------------------------------------------------------------------
    @classmethod
    def open(cls, cfg: RLConfig, algo: str, out: Path | str, *, init: Path | str | None = None,
             critic_inputs: str = "states", stats: Sequence[str] = (), collector: Collector | None = None,
             critic: Callable[[Collector], nn.Module] | None = None,
             extras: Callable[[Session], dict[str, Any]] | None = None) -> Session:
        """Build everything for `cfg` and resume `out` if it holds a compatible run. The folder is locked
        (`mpil.io.lock_dir`) until `close`: a second run into it is refused with one line.

        critic_inputs: "states" (V of every step state, TCE) or "contexts" (V of the context, BBRL).
        collector: use this one instead of the config's (the tests' tasks).
        critic: builds the critic for the collector's task instead of the `ValueNet` of critic_inputs.
        extras: builds the algorithm's further state (objects with state_dict / load_state_dict: a replay
            buffer, target networks), saved in every checkpoint and restored on resume; in `Session.extras`.
        algo: the calling algorithm; a config naming another is refused in one line.
        """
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
            if critic is None:
                features = collector.state_dim if critic_inputs == "states" else collector.context_dim
                value_net = ValueNet(features, cfg.critic.hidden, cfg.critic.activation)
            else:
                value_net = critic(collector)
            session = cls(cfg, algo, run, collector, policy.to(device, dtype), value_net.to(device, dtype),
                          stats, device, dtype)
            session.il_model = None if il is None else il[1]
            if extras is not None:
                session.extras = extras(session)
            if state is not None:
                session._restore(state)
            run.start()
        except BaseException:
            held.close()
            raise
        session.held = held
        return session

    def _restore(self, state: dict[str, Any]) -> None:
        try:
            self.policy.load_state_dict(state["model"])
        except RuntimeError as e:  # a checkpoint from before `il_model` whose --init run was retrained since
            raise ValueError(f"{self.run.last}: the policy weights do not fit the policy of the config "
                             f"({str(e).splitlines()[0]})") from None
        self.critic.load_state_dict(state["critic"])
        self.opt.load_state_dict(state["optimizer"])
        self.critic_opt.load_state_dict(state["critic_optimizer"])
        for scheduler, sd in zip(self.schedulers, state["schedulers"]):
            scheduler.load_state_dict(sd)
        self.iteration, self.env_steps = state["iteration"], state["env_steps"]
        self.initial_entropy, self.elapsed = state["initial_entropy"], state["elapsed"]
        for name, obj in self.extras.items():
            obj.load_state_dict(state["extras"][name])
        for row in self.run.history:
            for name in self.stats:
                if row.get(name) is not None:
                    self.guard.check(name.replace("_", " "), row[name], f"iteration {row['iteration']}")
        log.info("resuming %s after iteration %d", self.run.path, self.iteration)

    def tensor(self, array: np.ndarray) -> Tensor:
        return torch.as_tensor(array, dtype=self.dtype, device=self.device)

    # -- the loop's shared steps ------------------------------------------------------------------------------
    def iterations(self) -> range:
        """The iterations still to run (1-based); evaluates the initial policy first in a fresh run."""
        if self.iteration == 0:
            self._log_row({"iteration": 0}, evaluate=True)
            self._save()
        if self.cfg.train.progress:
            self.bar = tqdm(total=self.cfg.train.iterations, initial=self.iteration, unit="it",
                            desc=f"{self.algo} {self.cfg.name}")
        return range(self.iteration + 1, self.cfg.train.iterations + 1)

    def sample(self, iteration: int, generator: torch.Generator) -> tuple[EpisodeBatch, ParamGaussian]:
        """Run the iteration's training episodes with parameters drawn from the current (behaviour) policy.

        Returns the batch and the behaviour policy's Gaussian (mean (N, P), chol) on the batch's contexts."""
        n = self.cfg.env.episodes
        behaviour: list[ParamGaussian] = []
        eps = torch.randn(n, self.policy.num_params, generator=generator, dtype=torch.float64)

        @torch.no_grad()
        def act(contexts: np.ndarray) -> np.ndarray:
            pred = self.policy(self.tensor(contexts))
            behaviour.append(ParamGaussian(pred.mean.detach(), pred.chol.detach()))
            noise = (pred.chol @ eps.to(pred.chol)[..., None]).squeeze(-1)
            return (pred.mean + noise).double().cpu().numpy()

        start = time.perf_counter()
        batch = self.collector.collect(episode_seeds(self.cfg.train.seed, iteration, n), act)
        self.sample_time = time.perf_counter() - start
        self.env_steps += n * self.collector.steps
        if self.initial_entropy is None:  # H_0 of the entropy schedule: the policy at the first update
            self.initial_entropy = float(entropy(behaviour[0].chol).mean())
        return batch, behaviour[0]

    def project(self, pred: ParamGaussian, old: ParamGaussian, iteration: int) -> ParamGaussian:
        """The trust-region projection of `pred` around `old`, then the entropy bound of the schedule. A
        non-finite `pred` or a failed projection stops the run (`numerics`)."""
        pc = self.cfg.projection
        if not bool(torch.isfinite(pred.mean).all() & torch.isfinite(pred.chol).all()):
            raise self._diverged(iteration, "the policy's output is not finite", "train.lr")
        with self.numerics(iteration, "the trust-region projection"):
            old_chol_b = old.chol.expand(*old.mean.shape, old.mean.shape[-1])
            mean = project_mean(pc.kind, pred.mean, old.mean, old_chol_b, pc.mean_bound)
            chol = project_cov(pc.kind, pred.chol, old.chol, pc.cov_bound)  # once for a shared factor
            if pc.entropy != "none":
                final = self.policy.num_params * pc.entropy_target
                beta = entropy_target(iteration, self.cfg.train.iterations, self.initial_entropy, final,
                                      schedule="linear" if pc.entropy == "linear" else "exp",
                                      temperature=pc.entropy_temperature if pc.entropy == "exp" else None)
                chol = entropy_projection(chol, beta)
        return ParamGaussian(mean, chol)

    def trust_region_distances(self, pred: ParamGaussian, old: ParamGaussian) -> dict[str, float]:
        """Batch means of the mean and covariance distance (kind's units) between `pred` and `old`."""
        d_mean, d_cov = distance(self.cfg.projection.kind, pred.mean, pred.chol, old.mean, old.chol)
        return {"mean_distance": float(d_mean.mean()), "cov_distance": float(d_cov.mean())}

    def check(self, name: str, value: float, iteration: int) -> float:
        """The divergence guard on a loss: a non-finite value stops the run naming the iteration and the setting
        that most likely caused it (`LIKELY_KEY`, else the policy's train.lr)."""
        try:
            self.guard.check(name, value, f"iteration {iteration}")
        except DivergedError as e:
            raise DivergedError(f"{e}; likely cause: {self._setting(LIKELY_KEY.get(name, 'train.lr'))}") from None
        return value

    @contextmanager
    def numerics(self, iteration: int, what: str, key: str = "train.lr") -> Iterator[None]:
        """Turn a numerical failure of `what` inside the block (a RuntimeError: a Cholesky factorisation, the KL
        projection's root search) into a one-line DivergedError naming `key`, its likely cause; the last good
        checkpoint (the previous iteration's) is kept. Out of memory is no numerical failure: it passes."""
        try:
            yield
        except torch.OutOfMemoryError:
            raise
        except RuntimeError as e:
            raise self._diverged(iteration, f"{what} failed ({str(e).splitlines()[0]})", key) from e

    def _diverged(self, iteration: int, what: str, key: str) -> DivergedError:
        return DivergedError(f"iteration {iteration}: {what}; stopped, the last good checkpoint is kept (likely "
                             f"cause: {self._setting(key)})")

    def _setting(self, key: str) -> str:
        section, name = key.split(".")
        return f"{key} = {getattr(getattr(self.cfg, section), name)}"

    def policy_step(self, loss: Tensor, iteration: int) -> None:
        """One Adam step of the policy on `loss`, after the divergence guard."""
        self.check("policy loss", loss.item(), iteration)
        self.opt.zero_grad(set_to_none=True)
        loss.backward()
        self.opt.step()

    @torch.no_grad()
    def evaluate(self) -> dict[str, float]:
        """Mean-policy episodes on the fixed evaluation seeds: mean return, success rate, final-info means."""
        n = self.cfg.env.eval_episodes
        act = lambda c: self.policy(self.tensor(c)).mean.double().cpu().numpy()  # noqa: E731
        batch = self.collector.collect([EVAL_SEED + k for k in range(n)], act)
        out = {"eval_return": float(batch.returns.mean()), "eval_success": float(batch.success.mean())}
        out.update({f"eval_{k}": float(np.nanmean(v)) for k, v in sorted(batch.final.items())
                    if np.isfinite(v).any()})
        return out

    def end_iteration(self, iteration: int, batch: EpisodeBatch, stats: dict[str, float], update_time: float) -> None:
        """Log the iteration (evaluating when due), step the lr schedules and checkpoint."""
        with warnings.catch_warnings():  # TOP-ERL's warm-up iterations step no optimizer, by design
            warnings.filterwarnings("ignore", message="Detected call of `lr_scheduler.step", category=UserWarning)
            for scheduler in self.schedulers:
                scheduler.step()
        self.iteration = iteration
        due = iteration % self.cfg.env.eval_every == 0 or iteration == self.cfg.train.iterations
        self.elapsed += self.sample_time + update_time
        row = {"iteration": iteration, "sample_time_s": self.sample_time, "update_time_s": update_time,
               "train_return": float(batch.returns.mean()), "train_success": float(batch.success.mean()),
               "entropy": float(entropy(self.policy(self.tensor(batch.contexts)).chol.detach()).mean()), **stats}
        self._log_row(row, evaluate=due)
        self._save()
        if self.bar is not None:
            last = next((r["eval_success"] for r in reversed(self.run.history) if r.get("eval_success") is not None),
                        float("nan"))
            self.bar.set_postfix(success=f"{last:.2f}", ret=f"{row['train_return']:.1f}")
            self.bar.update(1)

    def _log_row(self, row: dict[str, Any], evaluate: bool) -> None:
        full = {k: None for k in (*COMMON_STATS, *self.stats)}
        if self.run.history:
            full.update({k: None for k in self.run.history[0]})
        full.update(row)
        full.update(env_steps=self.env_steps, time_s=self.elapsed)
        if evaluate:
            full.update(self.evaluate())
        self.run.log(full, self.iteration)

    def _save(self) -> None:
        self.run.save({"model": self.policy.state_dict(), "critic": self.critic.state_dict(),
                       "optimizer": self.opt.state_dict(), "critic_optimizer": self.critic_opt.state_dict(),
                       "schedulers": [s.state_dict() for s in self.schedulers], "iteration": self.iteration,
                       "env_steps": self.env_steps, "initial_entropy": self.initial_entropy,
                       "elapsed": self.elapsed, "algo": self.algo, "config": self.run.config,
                       "il_model": self.il_model,
                       "context_dim": self.collector.context_dim, "num_params": self.policy.num_params,
                       "extras": {name: obj.state_dict() for name, obj in self.extras.items()}},
                      best=False)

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
