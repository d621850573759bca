"""BBRL: black-box (episodic) RL with a full-covariance ProDMP policy (Otto et al., CoRL 2022), as the TCE
reference code re-implements it (the BBRL-Cov baseline of the dissertation's Ch. 4, Table B.4).

The whole episode is one datum: context s -> parameters w = mu(s) + L eps, eps ~ N(0, I), from pi(w|s) =
N(mu(s), L L^T) -> the executed episode -> its return R. An iteration:
    1. sample      N episodes from the behaviour policy pi_old; log pi_old(w) of their parameters
    2. advantages  A = R - V(s), normalised over the batch (V before its update; Eq. 4.1)
    3. critic      V(s) regressed onto R (MSE)
    4. policy      `epochs` Adam steps on -J(theta) + L_TR, J(theta) = mean[exp(log pi~(w) - log pi_old(w)) A]
                   (Eq. 5.5 with the advantage), pi~ the network's output projected into the trust region around
                   pi_old (Eq. 4.5) and its entropy bound (Eq. 2.43); with projection.set_variance the learned factor
                   is then overwritten by its projection (and L_TR has no covariance term)
    5. books       the learning rates decay; the mean policy is evaluated every env.eval_every iterations
"""

from __future__ import annotations

import time
from pathlib import Path

import torch
from torch.optim.lr_scheduler import LinearLR

from mpil.gaussian import gaussian_log_prob
from mpil.rl.config import RLConfig
from mpil.rl.critic import ValueNet, fit_value
from mpil.rl.policy import sample_params
from mpil.rl.projections import entropy_bound, policy_distances, project_policy, trust_region_loss
from mpil.rl.rollout import Collector
from mpil.rl.session import Session, check, iteration_generator, numerics

STATS = ("policy_loss", "critic_loss", "trust_region_loss", "mean_distance", "cov_distance")


def train(cfg: RLConfig, out: Path | str, *, init: Path | str | None = None,
          collector: Collector | None = None) -> Path:
    """Train BBRL on `cfg` into the run folder `out` (resuming it), optionally from an IL run `init`."""
    s = Session.open(cfg, "bbrl", out, init=init, stats=STATS, collector=collector,
                     critic=lambda c: ValueNet(c.context_dim, cfg.critic.hidden, cfg.critic.activation))
    tc, pc = cfg.train, cfg.projection
    try:
        # Adam for the policy and V; both learning rates fall linearly to final_lr_fraction over decay_iterations
        opt = torch.optim.Adam(s.policy.parameters(), lr=tc.lr, weight_decay=tc.weight_decay)
        critic_opt = torch.optim.Adam(s.critic.parameters(), lr=cfg.critic.lr, weight_decay=cfg.critic.weight_decay)
        lr_decay = [LinearLR(o, 1.0, tc.final_lr_fraction, tc.decay_iterations) for o in (opt, critic_opt)]
        s.start(optimizer=opt, critic_optimizer=critic_opt, schedulers=lr_decay)
        for it in s.iterations():
            gen = iteration_generator(tc.seed, it)
            # 1. sample w = mu(s) + L eps from the behaviour policy pi_old
            eps = torch.randn(cfg.env.episodes, s.policy.num_params, generator=gen, dtype=torch.float64)
            batch, old = s.collect(it, lambda pi: sample_params(pi, eps.to(pi.mean)))
            t0 = time.perf_counter()
            b = batch.tensors(s.dtype, s.device)
            contexts, params = b["contexts"], b["params"]
            returns = b["rewards"].sum(-1)
            assert old.chol is not None  # a policy's Gaussian has a factor
            with torch.no_grad():
                old_logp = gaussian_log_prob(params, old.mean, old.chol)

            # 2. advantages from V(s) before its update
            s.critic.norm.update(contexts)
            with torch.no_grad():
                adv = returns - s.critic(contexts)
            if tc.normalize_advantages:
                adv = (adv - adv.mean()) / (adv.std() + 1e-8)

            # 3. critic on the returns
            critic_loss = fit_value(s.critic, critic_opt, contexts, returns, epochs=cfg.critic.epochs,
                                    minibatches=cfg.critic.minibatches, generator=gen)
            check(cfg, "critic loss", critic_loss, it)

            # 4. policy: Adam steps on -J(theta) + L_TR, pi~ the projection around pi_old (Eq. 4.5)
            assert s.initial_entropy is not None  # H_0, recorded by the run's first collect
            beta = entropy_bound(pc, it, tc.iterations, s.initial_entropy, s.policy.num_params)
            for _ in range(tc.epochs):
                pred = s.policy(contexts)
                with numerics(cfg, it, "the trust-region projection"):
                    proj = project_policy(pred, old, pc, beta)
                assert proj.chol is not None  # a policy's Gaussian has a factor
                surrogate = -(torch.exp(gaussian_log_prob(params, proj.mean, proj.chol) - old_logp) * adv).mean()
                tr_loss = trust_region_loss(pc.kind, pred.mean, pred.chol, proj.mean, proj.chol,
                                            coeff=pc.trust_region_coeff, mean_only=pc.set_variance)
                loss = surrogate + tr_loss
                check(cfg, "policy loss", loss.item(), it)
                opt.zero_grad(set_to_none=True)
                loss.backward()
                opt.step()
            with torch.no_grad():
                if pc.set_variance:
                    with numerics(cfg, it, "the trust-region projection"):
                        projected = project_policy(s.policy(contexts), old, pc, beta).chol
                        assert projected is not None  # a policy's Gaussian has a factor
                        s.policy.set_chol(projected)
                distances = policy_distances(pc.kind, s.policy(contexts), old)

            # 5. decay the learning rates; evaluate, log, checkpoint
            for scheduler in lr_decay:
                scheduler.step()
            stats = {"policy_loss": surrogate.item(), "critic_loss": critic_loss, "trust_region_loss": tr_loss.item(),
                     **distances}
            s.end_iteration(it, batch, stats, time.perf_counter() - t0)
    finally:
        s.close()
    return s.run.path
