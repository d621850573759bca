"""TCE: temporally-correlated episodic RL (Li et al., ICLR 2024; dissertation Ch. 4, Algorithm 3, App. B).

One ProDMP parameter vector per episode, w = mu(s) + L eps with eps ~ N(0, I), is sampled from the policy
pi(w|s) = N(mu(s), L L^T) on the episode's context s and executed whole, as in BBRL; the update, however, uses the
per-step information: the episode is cut into K = num_points - 1 segments between time points t_0 < t_1 < ... (a
fixed interval with a random phase, redrawn every iteration), each segment gets its own advantage from a learned V,
and its likelihood is the joint Gaussian of the executed trajectory's positions at its two boundary times
(Eq. 4.4 / 4.7, the pair likelihood). An iteration, in the reference's order:
    1. sample      N episodes from the behaviour policy pi_old; the pair log-likelihoods under it
    2. advantages  A_k = sum_{t=t_k}^{t_{k+1}-1} r_t + V(s_{t_{k+1}}) - V(s_{t_k})  (Eq. 4.8 with gamma = 1, V
                   before its update), normalised over the batch; with train.reward_event the rewards after an
                   event are first moved onto its step (`mpil.rl.rollout.event_rewards`)
    3. critic      V regressed onto GAE(lambda) returns, no bootstrap at the horizon
    4. policy      `epochs` Adam steps on -J(theta) + L_TR, J(theta) = mean_k[exp(log p~_k - log p_old,k) A_k]
                   (Eq. 4.9, no ratio clipping) with p~ the pair likelihood under pi~, the network's output projected
                   into the trust region around pi_old (Eq. 4.5) and its entropy bound (Eq. 2.43)
    5. books       the learning rates decay; the mean policy is evaluated every env.eval_every iterations
"""

from __future__ import annotations

import time
from pathlib import Path

import torch
from torch import Tensor
from torch.optim.lr_scheduler import LinearLR

from mpil.gaussian import gaussian_log_prob
from mpil.mp import ProDMP
from mpil.mp.linear import take_times
from mpil.rl.config import RLConfig
from mpil.rl.critic import ValueNet, fit_value
from mpil.rl.policy import sample_params
from mpil.rl.projections import entropy_bound, policy_distances, project_policy, trust_region_loss
from mpil.rl.rollout import Collector, episode_rewards
from mpil.rl.session import Session, check, iteration_generator, numerics

PAIR_JITTER = 1e-4
"""Regulariser of a pair covariance: 1e-4 x its mean diagonal, per element (the sigma_a^2 I of Eq. 4.3; the
reference uses 1e-4 x the largest diagonal of the whole batch, which couples the likelihoods of a batch)."""

STATS = ("policy_loss", "critic_loss", "trust_region_loss", "mean_distance", "cov_distance")


def time_points(num_steps: int, num_points: int, generator: torch.Generator) -> Tensor:
    """`num_points` action indices t_k at a fixed interval T // num_points from a random first index in
    [0, interval + T % num_points): (num_points,) longs, all < T; consecutive pairs bound the segments."""
    interval = num_steps // num_points
    if interval < 1:
        raise ValueError(f"train.num_points ({num_points}) must not exceed the episode's steps ({num_steps})")
    first = int(torch.randint(0, interval + num_steps % num_points, (1,), generator=generator))
    return first + interval * torch.arange(num_points)


def pair_log_prob(mp: ProDMP, positions: Tensor, mean: Tensor, chol: Tensor, times: Tensor, pairs: Tensor, *,
                  init_pos: Tensor, init_vel: Tensor) -> Tensor:
    """log N([y(t_k); y(t'_k)] | pair marginal of the ProDMP under N(mean, chol chol^T)), per episode and pair: the
    segment likelihood of Eq. 4.7, the ProDMP's Eq. 4.3 at the two boundary times.

    Args:
        positions: (N, T, D) the executed desired trajectory (its action times `times` (T,), s).
        mean: (N, P); chol: (P, P) shared or (N, P, P).
        pairs: (K, 2) action indices; init_pos, init_vel: (N, D), the episode's start state at t = 0.
    Returns (N, K). With a shared factor and a common start time the K pair covariances are computed once.
    """
    m, cov = mp.pair_marginals(mean, chol, times, pairs, init_time=0.0, init_pos=init_pos, init_vel=init_vel,
                               jitter=PAIR_JITTER, min_var=1e-12)
    value = take_times(positions, pairs.flatten(), event_dims=1).reshape(positions.shape[0], pairs.shape[0], -1)
    return gaussian_log_prob(value, m, torch.linalg.cholesky(cov))


def segment_advantages(rewards: Tensor, values: Tensor, points: Tensor) -> Tensor:
    """Eq. 4.8 with gamma = 1: A_k = sum of r over [t_k, t_{k+1}) + V(s_{t_{k+1}}) - V(s_{t_k}). rewards (N, T),
    values (N, T+1), points (K+1,) -> (N, K)."""
    cumulative = torch.cat([rewards.new_zeros(rewards.shape[0], 1), rewards.cumsum(-1)], -1)
    start, end = points[:-1], points[1:]
    return cumulative[:, end] - cumulative[:, start] + values[:, end] - values[:, start]


def gae_returns(rewards: Tensor, values: Tensor, lam: float) -> Tensor:
    """GAE(lambda) returns with gamma = 1 and nothing bootstrapped after the last step: rewards (N, T), values
    (N, T+1) (the last column is ignored) -> (N, T)."""
    v = torch.cat([values[:, :-1], values.new_zeros(values.shape[0], 1)], -1)
    delta = rewards + v[:, 1:] - v[:, :-1]
    adv = torch.zeros_like(rewards)
    running = rewards.new_zeros(rewards.shape[0])
    for t in range(rewards.shape[1] - 1, -1, -1):
        running = delta[:, t] + lam * running
        adv[:, t] = running
    return adv + v[:, :-1]


def train(cfg: RLConfig, out: Path | str, *, init: Path | str | None = None,
          collector: Collector | None = None) -> Path:
    """Train TCE on `cfg` into the run folder `out` (resuming it), optionally from an IL run `init`."""
    s = Session.open(cfg, "tce", out, init=init, stats=STATS, collector=collector,
                     critic=lambda c: ValueNet(c.state_dim, cfg.critic.hidden, cfg.critic.activation))
    tc, pc = cfg.train, cfg.projection
    try:
        # Adam for the policy and V; both learning rates fall linearly to final_lr_fraction over decay_iterations
        opt = torch.optim.Adam(s.policy.parameters(), lr=tc.lr, weight_decay=tc.weight_decay)
        critic_opt = torch.optim.Adam(s.critic.parameters(), lr=cfg.critic.lr, weight_decay=cfg.critic.weight_decay)
        lr_decay = [LinearLR(o, 1.0, tc.final_lr_fraction, tc.decay_iterations) for o in (opt, critic_opt)]
        s.start(optimizer=opt, critic_optimizer=critic_opt, schedulers=lr_decay)
        times = s.collector.dt * torch.arange(1, s.collector.steps + 1, dtype=s.dtype, device=s.device)  # actions' (s)
        for it in s.iterations():
            gen = iteration_generator(tc.seed, it)
            # 1. sample w = mu(s) + L eps from the behaviour policy pi_old; segment likelihoods under it
            eps = torch.randn(cfg.env.episodes, s.policy.num_params, generator=gen, dtype=torch.float64)
            batch, old = s.collect(it, lambda pi: sample_params(pi, eps.to(pi.mean)))
            t0 = time.perf_counter()
            b = batch.tensors(s.dtype, s.device)
            points = time_points(s.collector.steps, tc.num_points, gen).to(s.device)
            pairs = torch.stack([points[:-1], points[1:]], -1)
            start_state = {"init_pos": b["init_pos"], "init_vel": b["init_vel"]}
            assert old.chol is not None  # a policy's Gaussian has a factor
            with torch.no_grad(), numerics(cfg, it, "the pair likelihood"):  # a Cholesky of the pair covariances
                old_logp = pair_log_prob(s.mp, b["desired_pos"], old.mean, old.chol, times, pairs, **start_state)

            # 2. segment advantages (Eq. 4.8) from V before its update
            rewards = episode_rewards(batch, b["rewards"], tc.reward_event)
            s.critic.norm.update(b["states"])
            with torch.no_grad():
                values = s.critic(b["states"])
            values[:, -1] = 0.0  # no bootstrap at the horizon: the last state is terminal
            adv = segment_advantages(rewards, values, points)
            if tc.normalize_advantages:
                adv = (adv - adv.mean()) / (adv.std() + 1e-8)

            # 3. critic on GAE(lambda) returns
            returns = gae_returns(rewards, values, tc.gae_lambda)
            critic_loss = fit_value(s.critic, critic_opt, b["states"][:, :-1].flatten(0, 1), returns.flatten(),
                                    epochs=cfg.critic.epochs, minibatches=cfg.critic.minibatches, generator=gen)
            check(cfg, "critic loss", critic_loss, it)

            # 4. policy: Adam steps on -J(theta) (Eq. 4.9) + L_TR, pi~ the projection around pi_old (Eq. 4.5);
            # none before train.policy_start (a critic warm-up: an --init policy is not moved by a random critic)
            assert s.initial_entropy is not None  # H_0, recorded by the run's first collect
            beta = entropy_bound(pc, it, tc.iterations, s.initial_entropy, s.policy.num_params)
            surrogate = tr_loss = torch.zeros(())
            for _ in range(tc.epochs if it >= tc.policy_start else 0):
                pred = s.policy(b["contexts"])
                with numerics(cfg, it, "the trust-region projection"):
                    proj = project_policy(pred, old, pc, beta)
                assert proj.chol is not None  # a policy's Gaussian has a factor
                with numerics(cfg, it, "the pair likelihood"):
                    logp = pair_log_prob(s.mp, b["desired_pos"], proj.mean, proj.chol, times, pairs, **start_state)
                surrogate = -(torch.exp(logp - old_logp) * adv).mean()
                tr_loss = trust_region_loss(pc.kind, pred.mean, pred.chol, proj.mean, proj.chol,
                                            coeff=pc.trust_region_coeff)
                loss = surrogate + tr_loss
                check(cfg, "policy loss", loss.item(), it)
                opt.zero_grad(set_to_none=True)
                loss.backward()
                opt.step()

            # 5. decay the learning rates; evaluate, log, checkpoint
            for scheduler in lr_decay:
                scheduler.step()
            with torch.no_grad():
                distances = policy_distances(pc.kind, s.policy(b["contexts"]), old)
            stats = {"policy_loss": surrogate.item(), "critic_loss": critic_loss, "trust_region_loss": tr_loss.item(),
                     **distances}
            s.end_iteration(it, batch, stats, time.perf_counter() - t0)
    finally:
        s.close()
    return s.run.path
