"""`mpil bench rl`: episodic-rollout throughput and the cost of the TCE and TOP-ERL updates (a benchmark, not a test).

Rollouts, box pushing (mpil/BoxPushingDense-v0, 100 steps), env steps per second including resets, in the same
run and interleaved over `repeats` rounds (medians reported):
* `raw_env_step`: `env.step` with random torques on one env in this process (resets included), the floor;
* `episodic_1_worker`, `episodic_2_workers`: `VectorCollector` episodes (ProDMP -> PD -> env.step, the per-step
  record, the transfer back) with one and two worker processes.
Targets (issue 15): 2 workers >= 1.7x one worker; the episodic wrapper >= 80 % of raw stepping.

One TCE update of the box-push paper config (configs/rl/box_push_dense_tce.yaml: 152 episodes x 100 steps,
63 parameters, policy 128x2 / critic 256x2, 50 + 50 epochs, float64), on a synthetic batch of that shape, split
into the critic fit, the projection (forward, per policy epoch) and the rest of the policy epochs (pair
likelihood, losses, backward through everything including the projection), against the rollout of the same
iteration: the config's 152 episodes on one worker (one core, as the update's one thread), timed in the same run.
Target (issue 32): the update <= that rollout. Issue 32 left this update as it was (one path timed): its critic
fit is float64 matrix products at the core's rate (docs/notes/2026-12-25-rl-learner-speed.md).

TOP-ERL iterations of its box-push paper config (configs/rl/box_push_dense_top_erl.yaml: 4 episodes, a replay
batch of 512 trajectories x 100 steps, the 2-layer / 8-head / 128 transformer critic, 30 critic and 15 policy
gradient steps, float32) on the config's device (`auto`: CUDA when present) and of the CPU preset
(configs/rl/box_push_fixed_target_top_erl_cpu.yaml: 8 episodes of 150 steps, batches of 32, a 1-layer / 4-head /
64 critic, 8 + 4 steps), split into the rollout (on one worker), the critic updates and the policy updates, each
update for the critic before issue 32 (`BaselineTransformerCritic`) and today's, alternating in the same run.
The updates run on a synthetic full buffer of the task's shapes; a few gradient steps of each are timed and scaled
to the config's counts (every step costs the same up to the drawn segment length, so the median step is the
estimate; both paths draw the same segmentations). Target (issue 32): the CPU preset's iteration >= 3x faster.

The updates and the one-worker rollouts (which step in this process) are timed in wall and thread CPU seconds;
on a loaded machine compare the CPU figures (`mpil.bench.timing`).
"""

from __future__ import annotations

import os
import statistics
import time
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

import gymnasium as gym
import numpy as np
import torch
from torch import Tensor, nn

from mpil.bench.timing import cpu_name
from mpil.io import write_json_atomic

from mpil.rl.transformer_critic import TransformerCritic

if TYPE_CHECKING:
    from mpil.rl.rollout import VectorCollector

BOX = "mpil/BoxPushingDense-v0"
PAPER_CONFIG = Path(__file__).resolve().parents[2] / "configs" / "rl" / "box_push_dense_tce.yaml"
TOP_ERL_CONFIG = PAPER_CONFIG.with_name("box_push_dense_top_erl.yaml")
TOP_ERL_CPU_CONFIG = PAPER_CONFIG.with_name("box_push_fixed_target_top_erl_cpu.yaml")


class BaselineTransformerCritic(TransformerCritic):
    """TOP-ERL's critic as it ran before issue 32 (the baseline the benchmark times the critic against): every block
    is nn.TransformerEncoderLayer's own forward over all tokens, `value` included, and out[at] is read from the full
    output. Same parameters and results as `TransformerCritic` (tests/test_rl_top_erl.py)."""

    def forward(self, states: Tensor, starts: Tensor, actions: Tensor, *, at: Tensor | None = None) -> Tensor:
        lead, length = states.shape[:-1], actions.shape[-2]
        x = self.embed(states, starts, actions)
        mask = nn.Transformer.generate_square_subsequent_mask(length + 1, device=x.device, dtype=x.dtype)
        for block in self.blocks:
            x = block(x, src_mask=mask, is_causal=True)
        out = self.head(self.final_norm(x)).squeeze(-1).reshape(*lead, length + 1)
        return out if at is None else out.gather(-1, at.expand(lead)[..., None]).squeeze(-1)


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
    return episodes * collector.steps / _collect_s(collector, episodes, seed)[0]


def _collect_s(collector: VectorCollector, episodes: int, seed: int) -> tuple[float, float]:
    """Wall and thread CPU seconds of one collect of `episodes` random-parameter episodes (the CPU time is the
    work's with one worker, which steps in this process)."""
    rng = np.random.default_rng(seed)
    params = 0.3 * rng.normal(size=(episodes, collector.mp.num_params))
    start, start_cpu = time.perf_counter(), time.thread_time()
    collector.collect([seed + e for e in range(episodes)], lambda c: params)
    return time.perf_counter() - start, time.thread_time() - start_cpu


def time_tce_update(config: Path = PAPER_CONFIG, repeats: int = 1, seed: int = 0) -> dict[str, float]:
    """Seconds of one TCE update of `config` on a synthetic batch: critic, projection, rest of the policy, total;
    and the thread CPU seconds of the critic and the total (the steadier figures on a loaded machine)."""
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
    totals: dict[str, list[float]] = {k: [] for k in ("critic_s", "projection_s", "policy_s", "total_s",
                                                      "critic_cpu_s", "total_cpu_s")}
    for _ in range(repeats):
        start, start_cpu = time.perf_counter(), time.thread_time()
        points = time_points(t, cfg.train.num_points, g)
        pairs = torch.stack([points[:-1], points[1:]], -1)
        with torch.no_grad():
            old_logp = pair_log_prob(mp, pos, old.mean, old.chol, times, pairs, init_pos=init_pos, init_vel=init_vel)
            values = critic(states)
        adv = segment_advantages(rewards, values, points)
        c0, c0_cpu = time.perf_counter(), time.thread_time()
        fit_value(critic, critic_opt, states[:, :-1].flatten(0, 1), gae_returns(rewards, values, 0.95).flatten(),
                  epochs=cfg.critic.epochs, minibatches=cfg.critic.minibatches, generator=g)
        c1, c1_cpu = time.perf_counter(), time.thread_time()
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
        end, end_cpu = time.perf_counter(), time.thread_time()
        for key, value in (("critic_s", c1 - c0), ("projection_s", projection),
                           ("policy_s", end - c1 - projection), ("total_s", end - start),
                           ("critic_cpu_s", c1_cpu - c0_cpu), ("total_cpu_s", end_cpu - start_cpu)):
            totals[key].append(value)
    return {k: statistics.median(v) for k, v in totals.items()}


def time_top_erl_update(config: Path = TOP_ERL_CONFIG, steps: int = 3, seed: int = 0,
                        overrides: tuple[str, ...] = (), task: tuple[int, int, int] = (100, 28, 29)
                        ) -> dict[str, Any]:
    """Seconds of the critic and policy updates of one TOP-ERL iteration of `config` (with "key=value"
    `overrides`) on a synthetic full buffer of `task` = (steps, context dim, state dim), for the critic before
    issue 32 (`BaselineTransformerCritic`, "baseline") and today's (`TransformerCritic`, "new"): the median of
    `steps` gradient steps of each, times the config's step counts. The two learners start from the same weights
    and draw the same batches and segmentations, and their steps alternate (a load change hits both alike)."""
    from mpil.rl.config import load_rl_config
    from mpil.rl.policy import build_policy
    from mpil.rl.replay import ReplayBuffer
    from mpil.models import make_prodmp
    from mpil.rl.projections import entropy_bound
    from mpil.rl.session import resolve_device
    from mpil.rl.top_erl import Learner, critic_step, policy_step
    from mpil.rl.transformer_critic import target_copy

    cfg = load_rl_config(config, overrides)
    tc, d, dt, (t, context_dim, state_dim) = cfg.top_erl, cfg.mp.num_dof, 0.02, task
    device, dtype = resolve_device(cfg.train.device), getattr(torch, cfg.train.dtype)
    mp = make_prodmp(cfg.mp, duration=t * dt).to(device)
    g = torch.Generator().manual_seed(seed)
    buffer = ReplayBuffer(tc.batch_size, t, context_dim=context_dim, state_dim=state_dim, num_dof=d, dtype=dtype,
                          device=device)
    for value in buffer.data.values():
        value.copy_(torch.randn(value.shape, generator=g))
    buffer.size = tc.batch_size
    pc = cfg.policy
    policy = build_policy(context_dim, mp.num_params, pc.hidden, pc.activation, min_std=pc.min_std,
                          init_std=pc.init_std, contextual_cov=False).to(device, dtype)
    def make_critic(kind: type[TransformerCritic]) -> TransformerCritic:
        return kind(state_dim, 2 * d, max_steps=max(1024, 2 * t), n_layer=tc.n_layer, n_head=tc.n_head,
                    n_embd=tc.n_embd, dropout=tc.dropout, layer_norm=tc.layer_norm).to(device, dtype)

    critic = make_critic(TransformerCritic)
    learners, generators = {}, {}
    for name, kind in (("baseline", BaselineTransformerCritic), ("new", TransformerCritic)):
        c = make_critic(kind)
        c.load_state_dict(critic.state_dict())
        pi = target_copy(policy).requires_grad_(True)
        learners[name] = Learner(pi, c, target_copy(pi), target_copy(c), torch.optim.Adam(pi.parameters(),
                                 lr=cfg.train.lr), torch.optim.Adam(c.parameters(), lr=cfg.critic.lr))
        generators[name] = torch.Generator().manual_seed(seed + 1)
    beta = entropy_bound(cfg.projection, 1, cfg.train.iterations, 80.0, mp.num_params)  # iteration 1 from H_0 = 80
    sync = torch.cuda.synchronize if device.type == "cuda" else (lambda: None)

    def median_steps(step: Callable[..., object]) -> dict[str, tuple[float, float]]:
        """{path: (median wall s, median thread CPU s)} of `steps` steps after a warm-up."""
        times: dict[str, list[tuple[float, float]]] = {name: [] for name in learners}
        for _ in range(steps + 1):  # the first is a warm-up
            for name, learner in learners.items():
                sync()
                start, start_cpu = time.perf_counter(), time.thread_time()
                step(cfg, learner, buffer, mp, dt, beta, 1, generators[name])
                sync()
                times[name].append((time.perf_counter() - start, time.thread_time() - start_cpu))
        return {name: (statistics.median(w for w, _ in v[1:]), statistics.median(c for _, c in v[1:]))
                for name, v in times.items()}

    critic_times = median_steps(critic_step)
    for learner in learners.values():
        learner.critic.requires_grad_(False)
    policy_times = median_steps(policy_step)
    out: dict[str, Any] = {"device": str(device)}
    for name in learners:
        (critic_wall, critic_cpu), (policy_wall, policy_cpu) = critic_times[name], policy_times[name]
        out[name] = {"critic_step_s": critic_wall, "policy_step_s": policy_wall,
                     "critic_s": critic_wall * tc.critic_steps, "policy_s": policy_wall * tc.policy_steps,
                     "update_s": critic_wall * tc.critic_steps + policy_wall * tc.policy_steps,
                     "update_cpu_s": critic_cpu * tc.critic_steps + policy_cpu * tc.policy_steps}
    for key in ("update_s", "update_cpu_s"):
        out[key.replace("_s", "_speedup")] = out["baseline"][key] / out["new"][key]
    return out


def _iteration(update: dict[str, Any], rollout: tuple[float, float]) -> dict[str, Any]:
    """A TOP-ERL iteration's seconds from `time_top_erl_update` and the rollout's (wall s, CPU s of this process):
    totals and the speed-ups."""
    out = {"rollout_s": rollout[0], "rollout_cpu_s": rollout[1], **update}
    for name in ("baseline", "new"):
        out[name]["total_s"] = rollout[0] + update[name]["update_s"]
        out[name]["total_cpu_s"] = rollout[1] + update[name]["update_cpu_s"]
    for key in ("total_s", "total_cpu_s"):
        out[key.replace("total", "iteration").replace("_s", "_speedup")] = out["baseline"][key] / out["new"][key]
    return out


def _preset_collector(config: Path, capacity: int) -> VectorCollector:
    """A one-worker collector of `config`'s task (its env, controller, context and ProDMP)."""
    from mpil.rl.config import load_rl_config
    from mpil.rl.rollout import VectorCollector

    cfg = load_rl_config(config, [])
    return VectorCollector(cfg.env.id, cfg.mp, cfg.env.pd, cfg.env.context, capacity=capacity, workers=1)


def run_rl_benchmark(out: Path, episodes: int = 8, repeats: int = 3, seed: int = 0) -> dict:
    """Time rollouts, one TCE update against its iteration's rollout, and TOP-ERL iterations of the paper config
    and of the CPU preset (baseline and new critic); print a table and write JSON to `out`. Threads pinned to 1
    per process."""
    from mpil.rl.config import BOX_PUSHING_MP, load_rl_config
    from mpil.rl.rollout import VectorCollector

    torch.set_num_threads(1)
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    tce_episodes, preset_episodes = load_rl_config(PAPER_CONFIG, []).env.episodes, \
        load_rl_config(TOP_ERL_CPU_CONFIG, []).env.episodes
    collectors = {w: VectorCollector(BOX, BOX_PUSHING_MP, capacity=episodes, workers=w) for w in (1, 2)}
    tce_collector = _preset_collector(PAPER_CONFIG, tce_episodes)
    preset_collector = _preset_collector(TOP_ERL_CPU_CONFIG, preset_episodes)
    runs: dict[str, list[float]] = {"raw_env_step": [], "episodic_1_worker": [], "episodic_2_workers": []}
    iteration_rollouts: dict[str, list[tuple[float, float]]] = {"tce": [], "top_erl": [], "top_erl_cpu": []}
    try:
        for c in collectors.values():  # warm-up: the first reset of every env is slow (its first IK solve)
            _episodic_steps_per_s(c, episodes, seed)
        for c, n in ((tce_collector, 1), (preset_collector, 1)):
            _episodic_steps_per_s(c, n, seed)
        for r in range(repeats):
            runs["raw_env_step"].append(_raw_steps_per_s(episodes, seed + 1000 * r))
            runs["episodic_1_worker"].append(_episodic_steps_per_s(collectors[1], episodes, seed + 1000 * r))
            runs["episodic_2_workers"].append(_episodic_steps_per_s(collectors[2], episodes, seed + 1000 * r))
            # the iterations' rollouts on one worker (one core, as the learners' one thread): TCE's 152 episodes,
            # TOP-ERL's paper config's 4 episodes of 100 steps and the CPU preset's 8 of 150
            for key, c, n in (("tce", tce_collector, tce_episodes), ("top_erl", collectors[1], 4),
                              ("top_erl_cpu", preset_collector, preset_episodes)):
                iteration_rollouts[key].append(_collect_s(c, n, seed + 1000 * r))
        preset_task = (preset_collector.steps, preset_collector.context_dim, preset_collector.state_dim)
    finally:
        for c in (*collectors.values(), tce_collector, preset_collector):
            c.close()
    rollouts = {k: statistics.median(v) for k, v in runs.items()}
    rollout_s = {k: (statistics.median(w for w, _ in v), statistics.median(c for _, c in v))
                 for k, v in iteration_rollouts.items()}
    update = time_tce_update()
    tce = {"update_s": update, "rollout_s": rollout_s["tce"][0], "rollout_cpu_s": rollout_s["tce"][1],
           "rollout_env_steps": tce_episodes * 100, "update_vs_rollout": update["total_s"] / rollout_s["tce"][0],
           "update_vs_rollout_cpu": update["total_cpu_s"] / rollout_s["tce"][1]}
    top_erl = _iteration(time_top_erl_update(), rollout_s["top_erl"])
    preset = _iteration(time_top_erl_update(TOP_ERL_CPU_CONFIG, steps=2 * repeats + 1, task=preset_task),
                        rollout_s["top_erl_cpu"])
    payload = {
        "benchmark": "rl (episodic rollouts on box pushing; one TCE update of the box-push paper config against its "
                     "iteration's rollout; TOP-ERL iterations of the box-push paper config and of the CPU preset, "
                     "baseline and new critic)",
        "config": {"env": BOX, "episodes": episodes, "repeats": repeats, "seed": seed, "threads_per_process": 1,
                   "top_erl_cpu_preset": TOP_ERL_CPU_CONFIG.name},
        "machine": {"cpu": cpu_name(), "cores": os.cpu_count(),
                    "load_average_1min": os.getloadavg()[0]},
        "rollout_env_steps_per_s": rollouts, "rollout_runs": runs, "iteration_rollout_runs_s": iteration_rollouts,
        "two_vs_one_worker": rollouts["episodic_2_workers"] / rollouts["episodic_1_worker"],
        "episodic_vs_raw": rollouts["episodic_1_worker"] / rollouts["raw_env_step"],
        "tce": tce, "top_erl_iteration_s": top_erl, "top_erl_cpu_preset_iteration_s": preset,
    }
    write_json_atomic(out, payload)
    lines = [f"{'rollout':>20} {'env steps/s':>12}"]
    lines += [f"{k:>20} {v:>12.0f}" for k, v in rollouts.items()]
    lines += [f"2 workers / 1: {payload['two_vs_one_worker']:.2f}   episodic / raw: {payload['episodic_vs_raw']:.2f}",
              f"{'TCE update (paper)':>20} " + "  ".join(f"{k} {v:.2f}" for k, v in update.items())
              + f"  | rollout ({tce['rollout_env_steps']} steps, 1 worker) {tce['rollout_s']:.2f} (CPU "
              f"{tce['rollout_cpu_s']:.2f})  update / rollout {tce['update_vs_rollout']:.2f} (CPU "
              f"{tce['update_vs_rollout_cpu']:.2f})"]
    for label, it in (("TOP-ERL it. (paper)", top_erl), ("TOP-ERL it. (CPU)", preset)):
        for name in ("baseline", "new"):
            lines.append(f"{label if name == 'baseline' else '':>20} {name:>8}: rollout {it['rollout_s']:.3g} "
                         f"(CPU {it['rollout_cpu_s']:.3g})  " + "  ".join(f"{k} {v:.3g}" for k, v in it[name].items()))
        lines.append(f"{'':>20} speed-up: iteration {it['iteration_speedup']:.2f}x (CPU "
                     f"{it['iteration_cpu_speedup']:.2f}x)  update {it['update_speedup']:.2f}x (CPU "
                     f"{it['update_cpu_speedup']:.2f}x)  ({it['device']})")
    print("\n".join(lines))
    return payload
