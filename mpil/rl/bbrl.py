"""BBRL: black-box (episodic) RL with a full-covariance ProDMP policy (Otto et al., CoRL 2022; episodic-rl.md
Sec. 4, as re-implemented in the TCE reference code).

The whole episode is one datum: context s_0 -> parameters w ~ N(mu(s_0), L L^T) -> the executed episode ->
its return R. An iteration:
    1. collect     N episodes from the behaviour policy; keep (mu_old, L_old)
    2. advantages  A = R - V(s_0), normalised over the batch (V before its update)
    3. critic      V(s_0) regressed onto R (MSE)
    4. policy      `epochs` full-batch steps on -mean[exp(log pi~(w) - log pi_old(w)) A] + L_TR, pi~ the
                   projection around the behaviour policy; with projection.set_variance the learned factor is
                   then overwritten by its projection (and L_TR has no covariance term)
    5. evaluate    the mean policy every env.eval_every iterations
"""

from __future__ import annotations

import time
from pathlib import Path

import torch

from mpil.gaussian import gaussian_log_prob
from mpil.rl.config import RLConfig
from mpil.rl.critic import fit_value
from mpil.rl.projections import trust_region_loss
from mpil.rl.rollout import Collector
from mpil.rl.session import Session, iteration_generator

STATS = ("policy_loss", "critic_loss", "trust_region_loss", "mean_distance", "cov_distance")


def train(cfg: RLConfig, out: Path | str, *, init: Path | str | None = None,
          collector: Collector | None = None) -> Path:
    """Train BBRL on `cfg` into the run folder `out` (resuming it), optionally from an IL run `init`."""
    s = Session.open(cfg, "bbrl", out, init=init, critic_inputs="contexts", stats=STATS, collector=collector)
    tc, pc = cfg.train, cfg.projection
    try:
        for it in s.iterations():
            gen = iteration_generator(tc.seed, it)
            # 1. collect
            batch, old = s.sample(it, gen)
            t0 = time.perf_counter()
            b = batch.tensors(s.dtype, s.device)
            contexts, params = b["contexts"], b["params"]
            returns = b["rewards"].sum(-1)
            with torch.no_grad():
                old_logp = gaussian_log_prob(params, old.mean, old.chol)

            # 2. advantages from V(s_0) before its update
            s.critic.norm.update(contexts)
            with torch.no_grad():
                adv = returns - s.critic(contexts)
            if tc.normalize_advantages:
                adv = (adv - adv.mean()) / (adv.std() + 1e-8)

            # 3. critic on the returns
            critic_loss = fit_value(s.critic, s.critic_opt, contexts, returns, epochs=cfg.critic.epochs,
                                    minibatches=cfg.critic.minibatches, generator=gen)
            s.check("critic loss", critic_loss, it)

            # 4. policy under the trust-region projection
            for _ in range(tc.epochs):
                pred = s.policy(contexts)
                proj = s.project(pred, old, it)
                surrogate = -(torch.exp(gaussian_log_prob(params, proj.mean, proj.chol) - old_logp) * adv).mean()
                tr_loss = trust_region_loss(pc.kind, pred.mean, pred.chol, proj.mean, proj.chol,
                                            coeff=pc.trust_region_coeff, mean_only=pc.set_variance)
                s.policy_step(surrogate + tr_loss, it)
            with torch.no_grad():
                if pc.set_variance:
                    s.policy.set_chol(s.project(s.policy(contexts), old, it).chol)
                distances = s.trust_region_distances(s.policy(contexts), old)

            # 5. evaluate, log, checkpoint
            stats = {"policy_loss": surrogate.item(), "critic_loss": critic_loss, "trust_region_loss": tr_loss.item(),
                     **distances}
            s.end_iteration(it, batch, stats, time.perf_counter() - t0)
    finally:
        s.close()
    return s.run.path
