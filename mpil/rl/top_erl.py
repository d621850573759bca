"""TOP-ERL: transformer-based off-policy episodic RL (Li et al., ICLR 2025; dissertation Ch. 5, App. C;
episodic-rl.md Sec. 6).

Episodes are sampled as in TCE (one ProDMP parameter vector per episode, executed whole) and stored whole in a
replay buffer. A causal transformer critic (`mpil.rl.transformer_critic`) rates a segment's action sequence
from the state at its start: out[0] = V(s_t), out[k] = Q(s_t, a_t..a_{t+k-1}). An iteration, in the
reference's order:
    1. collect     N episodes from the current policy; store them
    2. critic      `critic_steps` gradient steps, each on a fresh batch and a fresh random segmentation
                   (`draw_segments`): MSE of the replayed actions' [V, Q_1..Q_L] against the N-step targets
                   G_k = sum_{j<k} gamma^j r_{t+j} + gamma^k V'(s_{t+k}) (Eq. 5.6), G_0 = Q'(s_t, a~) on an
                   action sequence a~ of the current (projected) policy re-conditioned on the replayed
                   state at t (Fig. C.1); ' is the Polyak target network
    3. policy      `policy_steps` steps on -sum_k Q(s_t, a^_{t:t+k}) + L_TR (Eq. 5.9), a^ reparameterised from
                   the projection of the policy around the Polyak "old" policy, from the episode's start
    4. old policy  Polyak step towards the policy (once per iteration, rate top_erl.target_policy_rate)
    5. evaluate    the mean policy every env.eval_every iterations
Warm-up: the critic starts at top_erl.critic_start, the policy at top_erl.policy_start (and both wait for
top_erl.batch_size stored episodes).

Time alignment (Sec. 8.2): action a_t is the desired state at (t + 1) dt; a segment starting at step t is
conditioned at init_time t dt on the buffer's `cond_pos/cond_vel[t]` (the measured start state for t = 0).
"""

from __future__ import annotations

import time
from pathlib import Path

import torch
from torch import Tensor

from mpil.models import ParamGaussian
from mpil.mp import ProDMP
from mpil.rl.config import RLConfig, check_top_erl_schedule
from mpil.rl.projections import trust_region_loss
from mpil.rl.replay import ReplayBuffer
from mpil.rl.rollout import Collector
from mpil.rl.session import Session, iteration_generator
from mpil.rl.transformer_critic import TransformerCritic, polyak, target_copy

STATS = ("critic_loss", "policy_loss", "trust_region_loss", "mean_distance", "cov_distance", "buffer_episodes",
         "critic_time_s", "policy_time_s")


# -- segmentation and targets --------------------------------------------------------------------------------------
def segment_lengths(steps: int, max_segments: int) -> list[int]:
    """The candidate segment lengths: the distinct T // n for n = 1..max_segments, longest first (Sec. 6.3)."""
    return sorted({steps // n for n in range(1, min(max_segments, steps) + 1)}, reverse=True)


def draw_segments(steps: int, max_segments: int, generator: torch.Generator, *, pad: bool) -> tuple[Tensor, int]:
    """One random segmentation shared by the batch: (segment start steps (S,), length L).

    A length is drawn uniformly over the distinct candidates, n = T // length, L = T // n; the first segment
    starts at a uniform phase in [0, L) (0 when n = 1) and the segments follow back to back. With `pad` one more
    segment runs past T (if it starts before T): its actions beyond T are masked (Sec. 6.3, pad_additional).
    """
    lengths = segment_lengths(steps, max_segments)
    length = steps // (steps // lengths[int(torch.randint(len(lengths), (1,), generator=generator))])
    start = 0 if length == steps else int(torch.randint(length, (1,), generator=generator))
    count = (steps - start) // length
    if pad and start + count * length < steps:
        count += 1
    return start + length * torch.arange(count), length


def valid_tokens(starts: Tensor, length: int, steps: int) -> Tensor:
    """(S, L+1) bool: token k of a segment is real if its last action t + k - 1 lies before T (token 0 always)."""
    return starts[:, None] + torch.arange(length + 1, device=starts.device) <= steps


def nstep_targets(rewards: Tensor, dones: Tensor, values: Tensor, v_target: Tensor, starts: Tensor, length: int,
                  gamma: float) -> Tensor:
    """Targets of the critic's L+1 outputs for segments starting at `starts` (Eq. 5.6, vectorised):

        G_0 = v_target,   G_k = sum_{j<k} gamma^j r_{t+j} + gamma^k V'(s_{t+k}),  k = 1..L,

    with rewards and V' zero past T and cut after a done (V'(s_T) = 0: no bootstrap at the horizon).

    Args: rewards, dones, values (B, T): r_t, done_t, V'(s_t); v_target (B, S); starts (S,). Returns (B, S, L+1).
    """
    b, t = rewards.shape
    pad = lambda x: torch.cat([x, x.new_zeros(b, length + 1)], -1)  # noqa: E731
    idx = starts[:, None] + torch.arange(length + 1, device=starts.device)  # (S, L+1): t + k
    r, d, v = pad(rewards)[:, idx], pad(dones)[:, idx], pad(values)[:, idx]  # (B, S, L+1)
    # alive_k = prod_{j<k} (1 - done_{t+j}): what survives to step t + k
    alive = torch.cat([torch.ones_like(d[..., :1]), torch.cumprod(1.0 - d[..., :-1], -1)], -1)
    discount = gamma ** torch.arange(length + 1, device=rewards.device, dtype=rewards.dtype)
    summed = torch.cat([torch.zeros_like(r[..., :1]), torch.cumsum((discount * alive * r)[..., :-1], -1)], -1)
    targets = summed + discount * alive * v
    return torch.cat([v_target[..., None], targets[..., 1:]], -1)


def sample_params(dist: ParamGaussian, eps: Tensor) -> Tensor:
    """Reparameterised samples mean + L eps: dist over (B, P), eps (B, S, P) -> (B, S, P)."""
    chol = dist.chol if dist.chol.dim() == 2 else dist.chol[:, None]
    return dist.mean[:, None] + (chol @ eps[..., None]).squeeze(-1)


def segment_actions(mp: ProDMP, params: Tensor, starts: Tensor, length: int, dt: float, *, cond_pos: Tensor,
                    cond_vel: Tensor, episode_pos: Tensor | None = None) -> Tensor:
    """The desired (pos, vel) (B, S, L+1, 2D) of `params` (B, S, P) at steps t..t+L of each segment, the ProDMP
    conditioned at init_time t dt on (cond_pos, cond_vel) (B, S, D): point 0 is that state itself, points 1..L
    the segment's actions (times past the ProDMP's duration are clamped; such actions are masked).

    With a relative goal, g_eff = s_g g + y_b moves with the start y_b: the goal parameter is shifted by
    -(y_b - y_0) / s_g (s_g the goal's fixed scale) so the re-conditioned primitive keeps the episode's goal
    (`episode_pos` (B, D) = y_0; exact, unlike the reference's unscaled shift, Sec. 8.4).
    """
    if mp.relative_goal:
        if episode_pos is None:
            raise ValueError("a relative-goal ProDMP needs episode_pos to re-condition a segment")
        shift = (cond_pos - episode_pos[:, None]) / mp.param_scale[-1].to(params)
        goal = torch.zeros(mp.num_basis + 1, dtype=params.dtype, device=params.device)
        goal[-1] = 1.0
        params = params - (shift[..., None] * goal).flatten(-2)
    steps = starts[:, None] + torch.arange(length + 1, device=starts.device)
    times = (dt * steps.to(params.dtype)).clamp_max(mp.duration)
    traj = mp.trajectory(params, times, init_time=dt * starts.to(params.dtype), init_pos=cond_pos,
                         init_vel=cond_vel)
    return torch.cat([traj.pos, traj.vel], -1)


def gather_segments(x: Tensor, starts: Tensor, length: int) -> Tensor:
    """x (B, T, ...) at steps t..t+L-1 of each segment -> (B, S, L, ...), zero past T."""
    idx = starts[:, None] + torch.arange(length, device=starts.device)
    out = x[:, idx.clamp_max(x.shape[1] - 1)]
    return out * (idx < x.shape[1]).to(x).reshape(1, *idx.shape, *([1] * (x.dim() - 2)))


# -- the two updates (used by `train` and `mpil bench rl`) ----------------------------------------------------------
def critic_step(s: Session, target: TransformerCritic, old_policy: torch.nn.Module, buffer: ReplayBuffer, mp: ProDMP,
                dt: float, iteration: int, generator: torch.Generator) -> float:
    """One critic gradient step on a fresh batch and segmentation (Sec. 6.4); returns the loss."""
    tc = s.cfg.top_erl
    b = buffer.sample(tc.batch_size, generator)
    n, steps = b["rewards"].shape
    starts, length = draw_segments(steps, tc.max_segments, generator, pad=True)
    starts = starts.to(s.device)
    valid = valid_tokens(starts, length, steps).to(s.dtype)
    seg_states, seg_starts = b["states"][:, starts], starts.expand(n, -1)
    with torch.no_grad():
        # V target: the target critic on a new action sequence of the projected current policy, conditioned on
        # the replayed state at the segment start (Fig. C.1), read at its last real action
        proj = s.project(s.policy(b["contexts"]), old_policy(b["contexts"]), iteration)
        eps = torch.randn(n, len(starts), mp.num_params, generator=generator, dtype=torch.float64).to(s.device, s.dtype)
        new = segment_actions(mp, sample_params(proj, eps), starts, length, dt, cond_pos=b["cond_pos"][:, starts],
                              cond_vel=b["cond_vel"][:, starts], episode_pos=b["cond_pos"][:, 0])[..., 1:, :]
        q_new = target(seg_states, seg_starts, new * valid[:, 1:, None])
        last = (steps - starts).clamp_max(length)
        v_target = q_new[:, torch.arange(len(starts), device=s.device), last]
        values = target.value(b["states"], torch.arange(steps, device=s.device).expand(n, -1))
        targets = nstep_targets(tc.reward_scale * b["rewards"], b["dones"], values, v_target, starts, length,
                                tc.gamma)
    pred = s.critic(seg_states, seg_starts, gather_segments(b["actions"], starts, length))
    loss = ((pred - targets) * valid).pow(2).mean()  # padded tokens are zero in both and still counted
    s.check("critic loss", loss.item(), iteration)
    s.critic_opt.zero_grad(set_to_none=True)
    loss.backward()
    s.critic_opt.step()
    if tc.target_update == "step":
        polyak(target, s.critic, tc.target_rate)
    return loss.item()


def policy_step(s: Session, old_policy: torch.nn.Module, buffer: ReplayBuffer, mp: ProDMP, dt: float,
                iteration: int, generator: torch.Generator) -> tuple[float, float]:
    """One policy gradient step through the frozen critic (Sec. 6.5); returns (Q loss, trust-region loss)."""
    tc, pc = s.cfg.top_erl, s.cfg.projection
    b = buffer.sample(tc.batch_size, generator)
    n, steps = b["rewards"].shape
    starts, length = draw_segments(steps, tc.max_segments, generator, pad=False)
    starts = starts.to(s.device)
    pred = s.policy(b["contexts"])
    with torch.no_grad():
        old = old_policy(b["contexts"])
    proj = s.project(pred, old, iteration)
    eps = torch.randn(n, len(starts), mp.num_params, generator=generator, dtype=torch.float64).to(s.device, s.dtype)
    # from the episode's own start state (the reference: "worked better" than the segment's)
    params = sample_params(proj, eps)
    offsets = torch.arange(1, length + 1, device=s.device)
    times = dt * (starts[:, None] + offsets).to(s.dtype)
    traj = mp.trajectory(params, times, init_pos=b["cond_pos"][:, None, 0], init_vel=b["cond_vel"][:, None, 0])
    q = s.critic(b["states"][:, starts], starts.expand(n, -1), torch.cat([traj.pos, traj.vel], -1))[..., 1:]
    q_loss = -(q.sum(-1).mean() if tc.policy_loss == "sum" else q.mean())
    tr_loss = trust_region_loss(pc.kind, pred.mean, pred.chol, proj.mean, proj.chol, coeff=pc.trust_region_coeff)
    s.policy_step(q_loss + tr_loss, iteration)
    return q_loss.item(), tr_loss.item()


def build_critic(cfg: RLConfig, collector: Collector) -> TransformerCritic:
    """The transformer critic of cfg.top_erl for the collector's task."""
    tc = cfg.top_erl
    return TransformerCritic(collector.state_dim, 2 * collector.num_dof, max_steps=max(1024, 2 * collector.steps),
                             n_layer=tc.n_layer, n_head=tc.n_head, n_embd=tc.n_embd, dropout=tc.dropout,
                             layer_norm=tc.layer_norm)


def train(cfg: RLConfig, out: Path | str, *, init: Path | str | None = None,
          collector: Collector | None = None) -> Path:
    """Train TOP-ERL on `cfg` into the run folder `out` (resuming it), optionally from an IL run `init`.
    A schedule without one policy update is refused first (`check_top_erl_schedule`), before the folder."""
    check_top_erl_schedule(cfg)
    tc = cfg.top_erl

    def extras(s: Session) -> dict:
        c = s.collector
        return {"buffer": ReplayBuffer(tc.buffer_size, c.steps, context_dim=c.context_dim, state_dim=c.state_dim,
                                       num_dof=c.num_dof, dtype=s.dtype, device=s.device),
                "target_critic": target_copy(s.critic), "old_policy": target_copy(s.policy)}

    s = Session.open(cfg, "top_erl", out, init=init, stats=STATS, collector=collector,
                     critic=lambda c: build_critic(cfg, c), extras=extras)
    buffer, target, old_policy = s.extras["buffer"], s.extras["target_critic"], s.extras["old_policy"]
    mp, dt = s.collector.mp.to(s.device), s.collector.dt
    try:
        for it in s.iterations():
            gen = iteration_generator(cfg.train.seed, it)
            # 1. collect and store
            batch, _ = s.sample(it, gen)
            buffer.add(batch, cfg.train.reward_event)
            t0 = time.perf_counter()
            stats: dict[str, float | None] = {"buffer_episodes": len(buffer)}
            ready = len(buffer) >= tc.batch_size

            # 2. critic: fresh batch and segmentation every step, Polyak target
            if ready and it >= tc.critic_start:
                s.critic.train()
                losses = [critic_step(s, target, old_policy, buffer, mp, dt, it, gen) for _ in range(tc.critic_steps)]
                if tc.target_update == "iteration":
                    polyak(target, s.critic, tc.target_rate)
                stats["critic_loss"] = sum(losses) / len(losses)
            t1 = time.perf_counter()

            # 3. policy through the frozen critic, 4. the old policy follows by Polyak averaging
            if ready and it >= tc.policy_start:
                s.critic.eval().requires_grad_(False)
                results = [policy_step(s, old_policy, buffer, mp, dt, it, gen) for _ in range(tc.policy_steps)]
                s.critic.requires_grad_(True)
                polyak(old_policy, s.policy, tc.target_policy_rate)
                stats["policy_loss"] = sum(r[0] for r in results) / len(results)
                stats["trust_region_loss"] = sum(r[1] for r in results) / len(results)
            t2 = time.perf_counter()

            # 5. evaluate, log, checkpoint
            with torch.no_grad():
                contexts = s.tensor(batch.contexts)
                stats.update(s.trust_region_distances(s.policy(contexts), old_policy(contexts)))
            stats.update(critic_time_s=t1 - t0, policy_time_s=t2 - t1)
            s.end_iteration(it, batch, stats, time.perf_counter() - t0)
    finally:
        s.close()
    return s.run.path
