"""`mpil bench rl`: episodic-rollout throughput and the cost of one TCE update (a benchmark, not a test).

Rollouts, box pushing (mpil/BoxPushingDense-v0, 100 steps), env steps per second including resets, in the same
run and interleaved over `repeats` rounds (medians reported):
* `raw_env_step`: `env.step` with random torques on one env in this process (resets included), the floor;
* `episodic_1_worker`, `episodic_2_workers`: `VectorCollector` episodes (ProDMP -> PD -> env.step, the per-step
  record, the transfer back) with one and two worker processes.
Targets (issue 15): 2 workers >= 1.7x one worker; the episodic wrapper >= 80 % of raw stepping.

One TCE update of the box-push paper config (configs/rl/box_push_dense_tce.yaml: 152 episodes x 100 steps,
63 parameters, policy 128x2 / critic 256x2, 50 + 50 epochs, float64), on a synthetic batch of that shape, split
into the critic fit, the projection (forward, per policy epoch) and the rest of the policy epochs (pair
likelihood, losses, backward through everything including the projection).
"""

from __future__ import annotations

import os
import platform
import statistics
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch

from mpil.io import write_json_atomic

BOX = "mpil/BoxPushingDense-v0"
PAPER_CONFIG = Path(__file__).resolve().parents[2] / "configs" / "rl" / "box_push_dense_tce.yaml"


def _raw_steps_per_s(episodes: int, seed: int) -> float:
    import mpil.envs  # noqa: F401

    env = gym.make(BOX, disable_env_checker=True)
    rng = np.random.default_rng(seed)
    start, steps = time.perf_counter(), 0
    for e in range(episodes):
        env.reset(seed=seed + e)
        done = False
        while not done:
            _, _, terminated, truncated, _ = env.step(rng.uniform(-1, 1, 7))
            steps += 1
            done = terminated or truncated
    env.close()
    return steps / (time.perf_counter() - start)


def _episodic_steps_per_s(collector, episodes: int, seed: int) -> float:
    rng = np.random.default_rng(seed)
    params = 0.3 * rng.normal(size=(episodes, collector.mp.num_params))
    start = time.perf_counter()
    collector.collect([seed + e for e in range(episodes)], lambda c: params)
    return episodes * collector.steps / (time.perf_counter() - start)


def time_tce_update(config: Path = PAPER_CONFIG, repeats: int = 1, seed: int = 0) -> dict[str, float]:
    """Seconds of one TCE update of `config` on a synthetic batch: critic, projection, rest of the policy."""
    from mpil.rl.config import load_rl_config
    from mpil.rl.critic import ValueNet, fit_value
    from mpil.rl.policy import build_policy
    from mpil.rl.projections import trust_region_loss
    from mpil.rl.rollout import make_prodmp
    from mpil.rl.session import Session
    from mpil.rl.tce import gae_returns, pair_log_prob, segment_advantages, time_points

    cfg = load_rl_config(config, ["train.device=cpu"])
    n, t, d, dt = cfg.env.episodes, 100, 7, 0.02
    mp = make_prodmp(cfg.mp, d, t * dt)
    dtype = getattr(torch, cfg.train.dtype)
    g = torch.Generator().manual_seed(seed)
    randn = lambda *shape: torch.randn(*shape, generator=g, dtype=torch.float64).to(dtype)  # noqa: E731
    contexts, states, rewards = randn(n, 28), randn(n, t + 1, 29), randn(n, t)
    pc = cfg.policy
    policy = build_policy(28, mp.num_params, pc.hidden, pc.activation, min_std=pc.min_std, init_std=pc.init_std,
                          contextual_cov=False).to(dtype)
    critic = ValueNet(29, cfg.critic.hidden, cfg.critic.activation).to(dtype)
    opt = torch.optim.Adam(policy.parameters(), lr=cfg.train.lr)
    critic_opt = torch.optim.Adam(critic.parameters(), lr=cfg.critic.lr)
    session = Session.__new__(Session)  # only its projection: no run folder or collector
    session.cfg, session.policy, session.initial_entropy = cfg, policy, 80.0
    times = (dt * torch.arange(1, t + 1)).to(dtype)
    init_pos, init_vel = randn(n, d), torch.zeros(n, d, dtype=dtype)
    with torch.no_grad():
        old = policy(contexts)
        params = old.mean + (old.chol @ randn(n, mp.num_params, 1)).squeeze(-1)
        pos = mp.trajectory(params, times, init_pos=init_pos, init_vel=init_vel).pos
    totals = {"critic_s": [], "projection_s": [], "policy_s": [], "total_s": []}
    for _ in range(repeats):
        start = time.perf_counter()
        points = time_points(t, cfg.train.num_points, g)
        pairs = torch.stack([points[:-1], points[1:]], -1)
        with torch.no_grad():
            old_logp = pair_log_prob(mp, pos, old.mean, old.chol, times, pairs, init_pos=init_pos, init_vel=init_vel)
            values = critic(states)
        adv = segment_advantages(rewards, values, points)
        c0 = time.perf_counter()
        fit_value(critic, critic_opt, states[:, :-1].flatten(0, 1), gae_returns(rewards, values, 0.95).flatten(),
                  epochs=cfg.critic.epochs, minibatches=cfg.critic.minibatches, generator=g)
        c1 = time.perf_counter()
        projection = 0.0
        for _ in range(cfg.train.epochs):
            pred = policy(contexts)
            p0 = time.perf_counter()
            proj = session.project(pred, old, 1)
            projection += time.perf_counter() - p0
            logp = pair_log_prob(mp, pos, proj.mean, proj.chol, times, pairs, init_pos=init_pos, init_vel=init_vel)
            loss = -(torch.exp(logp - old_logp) * adv).mean() + trust_region_loss(
                "kl", pred.mean, pred.chol, proj.mean, proj.chol)
            opt.zero_grad()
            loss.backward()
            opt.step()
        end = time.perf_counter()
        for key, value in (("critic_s", c1 - c0), ("projection_s", projection),
                           ("policy_s", end - c1 - projection), ("total_s", end - start)):
            totals[key].append(value)
    return {k: statistics.median(v) for k, v in totals.items()}


def run_rl_benchmark(out: Path, episodes: int = 8, repeats: int = 3, seed: int = 0) -> dict:
    """Time rollouts and one TCE update; print a table and write JSON to `out`. Threads pinned to 1 per process."""
    from mpil.rl.config import MPConfig
    from mpil.rl.rollout import VectorCollector

    torch.set_num_threads(1)
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    collectors = {w: VectorCollector(BOX, MPConfig(), capacity=episodes, workers=w) for w in (1, 2)}
    runs: dict[str, list[float]] = {"raw_env_step": [], "episodic_1_worker": [], "episodic_2_workers": []}
    try:
        for c in collectors.values():  # warm-up: the first reset of every env is slow (its first IK solve)
            _episodic_steps_per_s(c, episodes, seed)
        for r in range(repeats):
            runs["raw_env_step"].append(_raw_steps_per_s(episodes, seed + 1000 * r))
            runs["episodic_1_worker"].append(_episodic_steps_per_s(collectors[1], episodes, seed + 1000 * r))
            runs["episodic_2_workers"].append(_episodic_steps_per_s(collectors[2], episodes, seed + 1000 * r))
    finally:
        for c in collectors.values():
            c.close()
    rollouts = {k: statistics.median(v) for k, v in runs.items()}
    update = time_tce_update()
    payload = {
        "benchmark": "rl (episodic rollouts on box pushing; one TCE update of the box-push paper config)",
        "config": {"env": BOX, "episodes": episodes, "repeats": repeats, "seed": seed, "threads_per_process": 1},
        "machine": {"cpu": platform.processor() or platform.machine(), "cores": os.cpu_count(),
                    "load_average_1min": os.getloadavg()[0]},
        "rollout_env_steps_per_s": rollouts, "rollout_runs": runs,
        "two_vs_one_worker": rollouts["episodic_2_workers"] / rollouts["episodic_1_worker"],
        "episodic_vs_raw": rollouts["episodic_1_worker"] / rollouts["raw_env_step"],
        "tce_update_s": update,
    }
    write_json_atomic(out, payload)
    lines = [f"{'rollout':>20} {'env steps/s':>12}"]
    lines += [f"{k:>20} {v:>12.0f}" for k, v in rollouts.items()]
    lines += [f"2 workers / 1: {payload['two_vs_one_worker']:.2f}   episodic / raw: {payload['episodic_vs_raw']:.2f}",
              f"{'TCE update (paper)':>20} " + "  ".join(f"{k} {v:.2f}" for k, v in update.items())]
    print("\n".join(lines))
    return payload
