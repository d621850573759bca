"""TOP-ERL: transformer-based off-policy episodic RL (Li et al., ICLR 2025; dissertation Ch. 5, Algorithm 4, App. C).

Episodes are sampled as in TCE (one ProDMP parameter vector w = mu(s) + L eps per episode, executed whole) and
stored whole in a replay buffer. A causal transformer critic (`mpil.rl.transformer_critic`) rates a segment's
action sequence from the state at its start: out[0] = V(s_t), out[k] = Q(s_t, a_t..a_{t+k-1}). Two Polyak
averages follow the networks, phi_tar <- (1 - rho) phi_tar + rho phi: the target critic, which gives the targets,
and the target policy, the reference the trust region bounds the policy against (TCE's and BBRL's reference, pi_old,
is the behaviour policy). An iteration, in the reference's order:
    1. sample      N episodes from the policy; store them
    2. critic      `critic_steps` Adam steps on Eq. 5.7, each on a fresh batch and random segmentation
                   (`draw_segments`): the replayed actions' [V, Q_1..Q_L] against the N-step targets
                   G_k = sum_{j<k} gamma^j r_{t+j} + gamma^k V_tar(s_{t+k}) (Eq. 5.8) and G_0 = Q_tar(s_t, a~), a~
                   the actions of w~ drawn from pi~ and re-conditioned on the replayed state at t (Fig. 5.3)
    3. policy      `policy_steps` Adam steps on -J(theta) + L_TR (Eq. 5.9): the critic's Q of the actions of the
                   reparameterised w~ = mu~ + L~ eps, from the episode's start; pi~ is the policy's output projected
                   into the trust region around the target policy (Eq. 4.5) with its entropy bound (Eq. 2.43)
    4. target      the target policy follows the policy (once per iteration)
    5. books       the learning rates decay; the mean policy is evaluated every env.eval_every iterations
Warm-up: the critic starts at top_erl.critic_start, the policy at top_erl.policy_start (and both wait for
top_erl.batch_size stored episodes).

Time alignment: action a_t is the desired state at (t + 1) dt; a segment starting at step t is conditioned at
init_time t dt on the buffer's `init_pos/init_vel[t]` (the measured start state for t = 0).
"""

from __future__ import annotations

import time
import warnings
from dataclasses import dataclass
from pathlib import Path

import torch
from torch import Tensor
from torch.optim.lr_scheduler import LinearLR

from mpil.mp import ProDMP
from mpil.rl.config import RLConfig, check_top_erl_schedule
from mpil.rl.policy import EpisodicPolicy, sample_params
from mpil.rl.projections import entropy_bound, policy_distances, project_policy, trust_region_loss
from mpil.rl.replay import ReplayBuffer
from mpil.rl.rollout import Collector
from mpil.rl.session import Session, check, iteration_generator, numerics
from mpil.rl.transformer_critic import TransformerCritic, polyak, target_copy

STATS = ("critic_loss", "policy_loss", "trust_region_loss", "mean_distance", "cov_distance", "buffer_episodes",
         "critic_time_s", "policy_time_s")


# -- segmentation and targets --------------------------------------------------------------------------------------
def segment_lengths(steps: int, max_segments: int) -> list[int]:
    """The candidate segment lengths: the distinct T // n for n = 1..max_segments, longest first."""
    return sorted({steps // n for n in range(1, min(max_segments, steps) + 1)}, reverse=True)


def draw_segments(steps: int, max_segments: int, generator: torch.Generator, *, pad: bool) -> tuple[Tensor, int]:
    """One random segmentation shared by the batch: (segment start steps (S,), length L).

    A length is drawn uniformly over the distinct candidates, n = T // length, L = T // n; the first segment
    starts at a uniform phase in [0, L) (0 when n = 1) and the segments follow back to back. With `pad` one more
    segment runs past T (if it starts before T): its actions beyond T are masked (the reference's pad_additional).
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
    """Targets of the critic's L+1 outputs for segments starting at `starts` (Eq. 5.8, vectorised):

        G_0 = v_target,   G_k = sum_{j<k} gamma^j r_{t+j} + gamma^k V_tar(s_{t+k}),  k = 1..L,

    with rewards and V_tar zero past T and cut after a done (V_tar(s_T) = 0: no bootstrap at the horizon); v_target is
    the V target of Eq. 5.7, Q_tar of a new action sequence.

    Args: rewards, dones, values (B, T): r_t, done_t, V_tar(s_t); v_target (B, S); starts (S,). Returns (B, S, L+1).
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


def segment_actions(mp: ProDMP, params: Tensor, starts: Tensor, length: int, dt: float, *, init_pos: Tensor,
                    init_vel: Tensor, episode_pos: Tensor | None = None) -> Tensor:
    """The desired (pos, vel) (B, S, L+1, 2D) of `params` (B, S, P) at steps t..t+L of each segment, the ProDMP
    conditioned at init_time t dt on (init_pos, init_vel) (B, S, D): point 0 is that state itself, points 1..L
    the segment's actions (times past the ProDMP's duration are clamped; such actions are masked). Re-conditioning
    the ProDMP's initial condition (Eq. 5.4) at the replayed state makes the new sequence start where the replayed
    one was (Fig. 5.3, App. C.1.2).

    With a relative goal, g_eff = s_g g + init_pos moves with the segment's start: the goal parameter is
    shifted by -(init_pos - episode_pos) / s_g (s_g the goal's fixed scale; `episode_pos` (B, D) the episode's
    start position) so the re-conditioned primitive keeps the episode's goal (exact, unlike the reference's
    unscaled shift).
    """
    if mp.relative_goal:
        if episode_pos is None:
            raise ValueError("a relative-goal ProDMP needs episode_pos to re-condition a segment")
        shift = (init_pos - episode_pos[:, None]) / mp.param_scale[-1].to(params)
        goal = torch.zeros(mp.num_basis + 1, dtype=params.dtype, device=params.device)
        goal[-1] = 1.0
        params = params - (shift[..., None] * goal).flatten(-2)
    steps = starts[:, None] + torch.arange(length + 1, device=starts.device)
    times = (dt * steps.to(params.dtype)).clamp_max(mp.duration)
    traj = mp.trajectory(params, times, init_time=dt * starts.to(params.dtype), init_pos=init_pos,
                         init_vel=init_vel)
    return torch.cat([traj.pos, traj.vel], -1)


def gather_segments(x: Tensor, starts: Tensor, length: int) -> Tensor:
    """x (B, T, ...) at steps t..t+L-1 of each segment -> (B, S, L, ...), zero past T."""
    idx = starts[:, None] + torch.arange(length, device=starts.device)
    out = x[:, idx.clamp_max(x.shape[1] - 1)]
    return out * (idx < x.shape[1]).to(x).reshape(1, *idx.shape, *([1] * (x.dim() - 2)))


# -- the two updates (used by `train` and `mpil bench rl`) ----------------------------------------------------------
@dataclass
class Learner:
    """What TOP-ERL's two gradient steps change: the policy pi_theta and the critic, their Polyak targets (frozen
    copies) and their Adam optimisers."""

    policy: EpisodicPolicy
    critic: TransformerCritic
    target_policy: EpisodicPolicy
    target_critic: TransformerCritic
    opt: torch.optim.Optimizer
    critic_opt: torch.optim.Optimizer


def critic_step(cfg: RLConfig, learner: Learner, buffer: ReplayBuffer, mp: ProDMP, dt: float, beta: float | None,
                iteration: int, generator: torch.Generator) -> float:
    """One Adam step of the critic on Eq. 5.7 for a fresh replay batch and random segmentation; returns the loss.

    The targets come from the target critic (`nstep_targets`, Eq. 5.8); the V target G_0 is its Q of the actions of
    w~ = mu~ + L~ eps, pi~ the policy projected around the target policy (entropy bound `beta`), re-conditioned on
    the replayed state at the segment start (`segment_actions`) and read at the segment's last real action. With
    top_erl.target_update "step" the target critic then follows at rate top_erl.target_rate. mp: the ProDMP on the
    buffer's device; dt: the control step (s)."""
    tc = cfg.top_erl
    b = buffer.sample(tc.batch_size, generator)
    (n, steps), device, dtype = b["rewards"].shape, b["rewards"].device, b["rewards"].dtype
    starts, length = draw_segments(steps, tc.max_segments, generator, pad=True)
    starts = starts.to(device)
    valid = valid_tokens(starts, length, steps).to(dtype)
    seg_states, seg_starts = b["states"][:, starts], starts.expand(n, -1)
    with torch.no_grad():
        with numerics(cfg, iteration, "the trust-region projection"):
            proj = project_policy(learner.policy(b["contexts"]), learner.target_policy(b["contexts"]), cfg.projection,
                                  beta)
        eps = torch.randn(n, len(starts), mp.num_params, generator=generator, dtype=torch.float64).to(device, dtype)
        new = segment_actions(mp, sample_params(proj, eps), starts, length, dt, init_pos=b["init_pos"][:, starts],
                              init_vel=b["init_vel"][:, starts], episode_pos=b["init_pos"][:, 0])[..., 1:, :]
        last = (steps - starts).clamp_max(length)
        v_target = learner.target_critic(seg_states, seg_starts, new * valid[:, 1:, None], at=last)
        values = learner.target_critic.value(b["states"], torch.arange(steps, device=device).expand(n, -1))
        targets = nstep_targets(tc.reward_scale * b["rewards"], b["dones"], values, v_target, starts, length,
                                tc.gamma)
    pred = learner.critic(seg_states, seg_starts, gather_segments(b["actions"], starts, length))
    loss = ((pred - targets) * valid).pow(2).mean()  # padded tokens are zero in both and still counted
    check(cfg, "critic loss", loss.item(), iteration)
    learner.critic_opt.zero_grad(set_to_none=True)
    loss.backward()
    learner.critic_opt.step()
    if tc.target_update == "step":
        polyak(learner.target_critic, learner.critic, tc.target_rate)
    return loss.item()


def policy_step(cfg: RLConfig, learner: Learner, buffer: ReplayBuffer, mp: ProDMP, dt: float, beta: float | None,
                iteration: int, generator: torch.Generator) -> tuple[float, float]:
    """One Adam step of the policy on -J(theta) + L_TR through the frozen critic; returns (-J(theta), L_TR).

    J(theta) (Eq. 5.9): the critic's Q of the action prefixes of the reparameterised w~ = mu~ + L~ eps (the gradient
    flows through pi~, the policy's output projected around the target policy with entropy bound `beta`) on the
    segments of a fresh replay batch and random segmentation, the ProDMP conditioned on the episode's start state
    (the reference: "worked better" than the segment's); top_erl.policy_loss "sum" over a segment's L prefixes (the
    code) or "mean" (Eq. 5.9), averaged over trajectories and segments."""
    tc, pc = cfg.top_erl, cfg.projection
    b = buffer.sample(tc.batch_size, generator)
    (n, steps), device, dtype = b["rewards"].shape, b["rewards"].device, b["rewards"].dtype
    starts, length = draw_segments(steps, tc.max_segments, generator, pad=False)
    starts = starts.to(device)
    pred = learner.policy(b["contexts"])
    with torch.no_grad():
        target = learner.target_policy(b["contexts"])
    with numerics(cfg, iteration, "the trust-region projection"):
        proj = project_policy(pred, target, pc, beta)
    eps = torch.randn(n, len(starts), mp.num_params, generator=generator, dtype=torch.float64).to(device, dtype)
    params = sample_params(proj, eps)
    times = dt * (starts[:, None] + torch.arange(1, length + 1, device=device)).to(dtype)
    traj = mp.trajectory(params, times, init_pos=b["init_pos"][:, None, 0], init_vel=b["init_vel"][:, None, 0])
    q = learner.critic(b["states"][:, starts], starts.expand(n, -1), torch.cat([traj.pos, traj.vel], -1))[..., 1:]
    q_loss = -(q.sum(-1).mean() if tc.policy_loss == "sum" else q.mean())
    assert proj.chol is not None  # a policy's Gaussian has a factor
    tr_loss = trust_region_loss(pc.kind, pred.mean, pred.chol, proj.mean, proj.chol, coeff=pc.trust_region_coeff)
    loss = q_loss + tr_loss
    check(cfg, "policy loss", loss.item(), iteration)
    learner.opt.zero_grad(set_to_none=True)
    loss.backward()
    learner.opt.step()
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
    tc, pc = cfg.top_erl, cfg.projection
    s = Session.open(cfg, "top_erl", out, init=init, stats=STATS, collector=collector,
                     critic=lambda c: build_critic(cfg, c))
    try:
        # Adam for the policy and the critic, both learning rates falling linearly to final_lr_fraction over
        # decay_iterations; the Polyak targets start as copies; the replay buffer
        learner = Learner(s.policy, s.critic, target_copy(s.policy), target_copy(s.critic),
                          torch.optim.Adam(s.policy.parameters(), lr=cfg.train.lr, weight_decay=cfg.train.weight_decay),
                          torch.optim.Adam(s.critic.parameters(), lr=cfg.critic.lr,
                                           weight_decay=cfg.critic.weight_decay))
        lr_decay = [LinearLR(o, 1.0, cfg.train.final_lr_fraction, cfg.train.decay_iterations)
                    for o in (learner.opt, learner.critic_opt)]
        c = s.collector
        buffer = ReplayBuffer(tc.buffer_size, c.steps, context_dim=c.context_dim, state_dim=c.state_dim,
                              num_dof=c.num_dof, dtype=s.dtype, device=s.device)
        s.start(optimizer=learner.opt, critic_optimizer=learner.critic_opt, schedulers=lr_decay, buffer=buffer,
                target_critic=learner.target_critic, target_policy=learner.target_policy)
        for it in s.iterations():
            gen = iteration_generator(cfg.train.seed, it)
            # 1. sample w = mu(s) + L eps from the policy; store the episodes
            eps = torch.randn(cfg.env.episodes, s.policy.num_params, generator=gen, dtype=torch.float64)
            batch, _ = s.collect(it, lambda pi: sample_params(pi, eps.to(pi.mean)))
            buffer.add(batch, cfg.train.reward_event)
            t0 = time.perf_counter()
            stats: dict[str, float] = {"buffer_episodes": len(buffer)}
            ready = len(buffer) >= tc.batch_size
            assert s.initial_entropy is not None  # H_0, recorded by the run's first collect
            beta = entropy_bound(pc, it, cfg.train.iterations, s.initial_entropy, s.policy.num_params)

            # 2. critic: Adam steps on Eq. 5.7, a fresh batch and segmentation each; the target critic follows
            if ready and it >= tc.critic_start:
                s.critic.train()
                losses = [critic_step(cfg, learner, buffer, s.mp, c.dt, beta, it, gen) for _ in range(tc.critic_steps)]
                if tc.target_update == "iteration":
                    polyak(learner.target_critic, s.critic, tc.target_rate)
                stats["critic_loss"] = sum(losses) / len(losses)
            t1 = time.perf_counter()

            # 3. policy: Adam steps on -J(theta) (Eq. 5.9) + L_TR through the frozen critic; 4. the target policy
            if ready and it >= tc.policy_start:
                s.critic.eval().requires_grad_(False)
                results = [policy_step(cfg, learner, buffer, s.mp, c.dt, beta, it, gen) for _ in range(tc.policy_steps)]
                s.critic.requires_grad_(True)
                polyak(learner.target_policy, s.policy, tc.target_policy_rate)
                stats["policy_loss"] = sum(r[0] for r in results) / len(results)
                stats["trust_region_loss"] = sum(r[1] for r in results) / len(results)
            t2 = time.perf_counter()

            # 5. decay the learning rates (a warm-up iteration steps no optimiser, which torch warns of); evaluate,
            # log, checkpoint
            with warnings.catch_warnings():
                warnings.filterwarnings("ignore", message="Detected call of `lr_scheduler.step", category=UserWarning)
                for scheduler in lr_decay:
                    scheduler.step()
            with torch.no_grad():
                contexts = s.tensor(batch.contexts)
                stats.update(policy_distances(pc.kind, s.policy(contexts), learner.target_policy(contexts)))
            stats.update(critic_time_s=t1 - t0, policy_time_s=t2 - t1)
            s.end_iteration(it, batch, stats, time.perf_counter() - t0)
    finally:
        s.close()
    return s.run.path
