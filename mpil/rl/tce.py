"""TCE: temporally-correlated episodic RL (Li et al., ICLR 2024; dissertation Ch. 4, App. B; episodic-rl.md Sec. 5).

One ProDMP parameter vector per episode is sampled from N(mu(s_0), L L^T) and executed whole, as in BBRL; the
update, however, uses the per-step information: the episode is cut into K = num_points - 1 segments between
time points a_0 < a_1 < ... (a fixed interval with a random phase, redrawn every iteration), each segment gets
its own advantage from a learned V, and its likelihood is the joint Gaussian of the sampled trajectory's
positions at its two boundary times (the pair likelihood, Eq. 4.4 / Sec. 5.2).

An iteration, in the reference's order (Sec. 5.5):
    1. collect     N episodes from the behaviour policy; keep (mu_old, L_old)
    2. advantages  A_k = sum_{t=a_k}^{a_{k+1}-1} r_t + V(s_{a_{k+1}}) - V(s_{a_k})  (gamma = 1, V before its
                   update), normalised over the batch; with train.reward_event the rewards after an event are
                   first moved onto its step (`event_rewards`)
    3. critic      V regressed onto GAE(lambda) returns, no bootstrap at the horizon
    4. policy      `epochs` full-batch steps on -mean[exp(log pi~ - log pi_old) A] + L_TR, pi~ the projection
                   of the network's output around the behaviour policy (no ratio clipping)
    5. evaluate    the mean policy every env.eval_every iterations
"""

from __future__ import annotations

import copy
import time
from pathlib import Path

import torch
from torch import Tensor

from mpil.gaussian import gaussian_log_prob
from mpil.mp import ProDMP
from mpil.mp.linear import take_times
from mpil.rl.config import RLConfig
from mpil.rl.critic import fit_value
from mpil.rl.projections import trust_region_loss
from mpil.rl.rollout import Collector, episode_rewards
from mpil.rl.session import Session, iteration_generator

PAIR_JITTER = 1e-4
"""Regulariser of a pair covariance: 1e-4 x its mean diagonal, per element (the reference uses 1e-4 x the
largest diagonal of the whole batch, which couples the likelihoods of a batch; Sec. 8.3)."""

STATS = ("policy_loss", "critic_loss", "trust_region_loss", "mean_distance", "cov_distance")


def time_points(num_steps: int, num_points: int, generator: torch.Generator) -> Tensor:
    """`num_points` action indices at a fixed interval T // num_points from a random first index in
    [0, interval + T % num_points): (num_points,) longs, all < T (Sec. 5.2)."""
    interval = num_steps // num_points
    if interval < 1:
        raise ValueError(f"train.num_points ({num_points}) must not exceed the episode's steps ({num_steps})")
    first = int(torch.randint(0, interval + num_steps % num_points, (1,), generator=generator))
    return first + interval * torch.arange(num_points)


def pair_log_prob(mp: ProDMP, positions: Tensor, mean: Tensor, chol: Tensor, times: Tensor, pairs: Tensor, *,
                  init_pos: Tensor, init_vel: Tensor) -> Tensor:
    """log N([y(t_a); y(t_b)] | pair marginal of the ProDMP under N(mean, chol chol^T)), per episode and pair.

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
    """A_k = sum of r over [a_k, a_{k+1}) + V(s_{a_{k+1}}) - V(s_{a_k}) (gamma = 1): rewards (N, T), values
    (N, T+1), points (K+1,) -> (N, K)."""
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
    s = Session.open(cfg, "tce", out, init=init, critic_inputs="states", stats=STATS, collector=collector)
    tc, pc = cfg.train, cfg.projection
    mp = copy.deepcopy(s.collector.mp).to(s.device)  # its basis tables next to the batch (CUDA when present)
    times = s.collector.dt * torch.arange(1, s.collector.steps + 1, dtype=s.dtype, device=s.device)  # action times
    try:
        for it in s.iterations():
            gen = iteration_generator(tc.seed, it)
            # 1. collect
            batch, old = s.sample(it, gen)
            t0 = time.perf_counter()
            b = batch.tensors(s.dtype, s.device)
            points = time_points(s.collector.steps, tc.num_points, gen).to(s.device)
            pairs = torch.stack([points[:-1], points[1:]], -1)
            init = {"init_pos": b["init_pos"], "init_vel": b["init_vel"]}
            with torch.no_grad(), s.numerics(it, "the pair likelihood"):  # a Cholesky of the pair covariances
                old_logp = pair_log_prob(mp, b["desired_pos"], old.mean, old.chol, times, pairs, **init)

            # 2. segment advantages from V before its update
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
            critic_loss = fit_value(s.critic, s.critic_opt, b["states"][:, :-1].flatten(0, 1), returns.flatten(),
                                    epochs=cfg.critic.epochs, minibatches=cfg.critic.minibatches, generator=gen)
            s.check("critic loss", critic_loss, it)

            # 4. policy under the trust-region projection
            for _ in range(tc.epochs):
                pred = s.policy(b["contexts"])
                proj = s.project(pred, old, it)
                with s.numerics(it, "the pair likelihood"):
                    logp = pair_log_prob(mp, b["desired_pos"], proj.mean, proj.chol, times, pairs, **init)
                surrogate = -(torch.exp(logp - old_logp) * adv).mean()
                tr_loss = trust_region_loss(pc.kind, pred.mean, pred.chol, proj.mean, proj.chol,
                                            coeff=pc.trust_region_coeff)
                s.policy_step(surrogate + tr_loss, it)

            # 5. evaluate, log, checkpoint
            with torch.no_grad():
                distances = s.trust_region_distances(s.policy(b["contexts"]), old)
            stats = {"policy_loss": surrogate.item(), "critic_loss": critic_loss, "trust_region_loss": tr_loss.item(),
                     **distances}
            s.end_iteration(it, batch, stats, time.perf_counter() - t0)
    finally:
        s.close()
    return s.run.path

