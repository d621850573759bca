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

One TOP-ERL iteration of its box-push paper config (configs/rl/box_push_dense_top_erl.yaml: 4 episodes, a
replay batch of 512 trajectories x 100 steps, the 2-layer / 8-head / 128 transformer critic, 30 critic and
15 policy gradient steps, float32) on the config's device (`auto`: CUDA when present), split into the rollout
(the 4 episodes on the 2-worker collector), the critic updates and the policy updates. The updates run on a
synthetic full buffer; `top_erl_steps` gradient steps of each are timed and scaled to the config's counts
(every step costs the same up to the drawn segment length, so the median step is the estimate).
"""

from __future__ import annotations

import os
import platform
import statistics
import time
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

import gymnasium as gym
import numpy as np
import torch

from mpil.io import write_json_atomic

if TYPE_CHECKING:
    from mpil.rl.rollout import VectorCollector

BOX = "mpil/BoxPushingDense-v0"
PAPER_CONFIG = Path(__file__).resolve().parents[2] / "configs" / "rl" / "box_push_dense_tce.yaml"
TOP_ERL_CONFIG = PAPER_CONFIG.with_name("box_push_dense_top_erl.yaml")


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


def _episodic_steps_per_s(collector: VectorCollector, episodes: int, seed: int) -> float:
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
    from mpil.rl.projections import entropy_bound, project_policy, trust_region_loss
    from mpil.models import make_prodmp
    from mpil.rl.tce import gae_returns, pair_log_prob, segment_advantages, time_points

    cfg = load_rl_config(config, ["train.device=cpu"])
    n, t, d, dt = cfg.env.episodes, 100, cfg.mp.num_dof, 0.02
    mp = make_prodmp(cfg.mp, duration=t * dt)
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
    beta = entropy_bound(cfg.projection, 1, cfg.train.iterations, 80.0, mp.num_params)  # iteration 1 from H_0 = 80
    times = (dt * torch.arange(1, t + 1)).to(dtype)
    init_pos, init_vel = randn(n, d), torch.zeros(n, d, dtype=dtype)
    with torch.no_grad():
        old = policy(contexts)
        params = old.mean + (old.chol @ randn(n, mp.num_params, 1)).squeeze(-1)
        pos = mp.trajectory(params, times, init_pos=init_pos, init_vel=init_vel).pos
    totals: dict[str, list[float]] = {"critic_s": [], "projection_s": [], "policy_s": [], "total_s": []}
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
            proj = project_policy(pred, old, cfg.projection, beta)
            projection += time.perf_counter() - p0
            assert proj.chol is not None  # the projection of a full-covariance policy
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


def time_top_erl_update(config: Path = TOP_ERL_CONFIG, steps: int = 3, seed: int = 0,
                        overrides: tuple[str, ...] = ()) -> dict[str, float | str]:
    """Seconds of the critic and policy updates of one TOP-ERL iteration of `config` (with "key=value"
    `overrides`) on a synthetic full buffer: the median of `steps` gradient steps of each, times the config's
    step counts."""
    from mpil.rl.config import load_rl_config
    from mpil.rl.policy import build_policy
    from mpil.rl.replay import ReplayBuffer
    from mpil.models import make_prodmp
    from mpil.rl.projections import entropy_bound
    from mpil.rl.session import resolve_device
    from mpil.rl.top_erl import Learner, critic_step, policy_step
    from mpil.rl.transformer_critic import TransformerCritic, target_copy

    cfg = load_rl_config(config, overrides)
    tc, t, d, dt, obs = cfg.top_erl, 100, cfg.mp.num_dof, 0.02, 28
    device, dtype = resolve_device(cfg.train.device), getattr(torch, cfg.train.dtype)
    mp = make_prodmp(cfg.mp, duration=t * dt).to(device)
    g = torch.Generator().manual_seed(seed)
    buffer = ReplayBuffer(tc.batch_size, t, context_dim=obs, state_dim=obs + 1, num_dof=d, dtype=dtype, device=device)
    for value in buffer.data.values():
        value.copy_(torch.randn(value.shape, generator=g))
    buffer.size = tc.batch_size
    pc = cfg.policy
    policy = build_policy(obs, mp.num_params, pc.hidden, pc.activation, min_std=pc.min_std, init_std=pc.init_std,
                          contextual_cov=False).to(device, dtype)
    critic = TransformerCritic(obs + 1, 2 * d, n_layer=tc.n_layer, n_head=tc.n_head, n_embd=tc.n_embd,
                               dropout=tc.dropout, layer_norm=tc.layer_norm).to(device, dtype)
    learner = Learner(policy, critic, target_copy(policy), target_copy(critic),
                      torch.optim.Adam(policy.parameters(), lr=cfg.train.lr),
                      torch.optim.Adam(critic.parameters(), lr=cfg.critic.lr))
    beta = entropy_bound(cfg.projection, 1, cfg.train.iterations, 80.0, mp.num_params)  # iteration 1 from H_0 = 80
    sync = torch.cuda.synchronize if device.type == "cuda" else (lambda: None)

    def median_step(fn: Callable[[], object]) -> float:
        times = []
        for _ in range(steps + 1):  # the first is a warm-up
            sync()
            start = time.perf_counter()
            fn()
            sync()
            times.append(time.perf_counter() - start)
        return statistics.median(times[1:])

    critic_s = median_step(lambda: critic_step(cfg, learner, buffer, mp, dt, beta, 1, g))
    critic.requires_grad_(False)
    policy_s = median_step(lambda: policy_step(cfg, learner, buffer, mp, dt, beta, 1, g))
    return {"device": str(device), "critic_step_s": critic_s, "policy_step_s": policy_s,
            "critic_s": critic_s * tc.critic_steps, "policy_s": policy_s * tc.policy_steps}


def run_rl_benchmark(out: Path, episodes: int = 8, repeats: int = 3, seed: int = 0) -> dict:
    """Time rollouts, one TCE update and one TOP-ERL iteration; print a table and write JSON to `out`. Threads
    pinned to 1 per process."""
    from mpil.rl.config import BOX_PUSHING_MP
    from mpil.rl.rollout import VectorCollector

    torch.set_num_threads(1)
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    collectors = {w: VectorCollector(BOX, BOX_PUSHING_MP, capacity=episodes, workers=w) for w in (1, 2)}
    runs: dict[str, list[float]] = {"raw_env_step": [], "episodic_1_worker": [], "episodic_2_workers": []}
    try:
        for c in collectors.values():  # warm-up: the first reset of every env is slow (its first IK solve)
            _episodic_steps_per_s(c, episodes, seed)
        for r in range(repeats):
            runs["raw_env_step"].append(_raw_steps_per_s(episodes, seed + 1000 * r))
            runs["episodic_1_worker"].append(_episodic_steps_per_s(collectors[1], episodes, seed + 1000 * r))
            runs["episodic_2_workers"].append(_episodic_steps_per_s(collectors[2], episodes, seed + 1000 * r))
        # TOP-ERL's rollout: the paper config's 4 episodes of 100 steps per iteration, on 2 workers
        top_erl_rollout = statistics.median(4 * 100 / _episodic_steps_per_s(collectors[2], 4, seed + 1000 * r)
                                            for r in range(repeats))
    finally:
        for c in collectors.values():
            c.close()
    rollouts = {k: statistics.median(v) for k, v in runs.items()}
    update = time_tce_update()
    top_erl: dict[str, Any] = {"rollout_s": top_erl_rollout, **time_top_erl_update()}
    top_erl["total_s"] = top_erl["rollout_s"] + top_erl["critic_s"] + top_erl["policy_s"]
    payload = {
        "benchmark": "rl (episodic rollouts on box pushing; one TCE update and one TOP-ERL iteration of the "
                     "box-push paper configs)",
        "config": {"env": BOX, "episodes": episodes, "repeats": repeats, "seed": seed, "threads_per_process": 1},
        "machine": {"cpu": platform.processor() or platform.machine(), "cores": os.cpu_count(),
                    "load_average_1min": os.getloadavg()[0]},
        "rollout_env_steps_per_s": rollouts, "rollout_runs": runs,
        "two_vs_one_worker": rollouts["episodic_2_workers"] / rollouts["episodic_1_worker"],
        "episodic_vs_raw": rollouts["episodic_1_worker"] / rollouts["raw_env_step"],
        "tce_update_s": update, "top_erl_iteration_s": top_erl,
    }
    write_json_atomic(out, payload)
    lines = [f"{'rollout':>20} {'env steps/s':>12}"]
    lines += [f"{k:>20} {v:>12.0f}" for k, v in rollouts.items()]
    lines += [f"2 workers / 1: {payload['two_vs_one_worker']:.2f}   episodic / raw: {payload['episodic_vs_raw']:.2f}",
              f"{'TCE update (paper)':>20} " + "  ".join(f"{k} {v:.2f}" for k, v in update.items()),
              f"{'TOP-ERL it. (paper)':>20} " + "  ".join(f"{k} {v:.3g}" if isinstance(v, float) else f"{k} {v}"
                                                        for k, v in top_erl.items())]
    print("\n".join(lines))
    return payload
