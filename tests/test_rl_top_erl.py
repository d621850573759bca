"""TOP-ERL: N-step targets, segmentation, re-conditioned action sequences, the causal critic, the replay buffer,
a known-answer bandit and exact resume."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from mpil.mp import ProDMP
from mpil.rl import trainer
from mpil.rl.config import load_rl_config
from mpil.rl.replay import ReplayBuffer
from mpil.rl.rollout import BanditCollector
from mpil.rl.top_erl import (
    draw_segments,
    gather_segments,
    nstep_targets,
    segment_actions,
    segment_lengths,
    valid_tokens,
)
from mpil.rl.transformer_critic import TransformerCritic, polyak, target_copy
from mpil.runs import load_checkpoint, read_metrics

ROOT = Path(__file__).resolve().parents[1]
BANDIT = ROOT / "configs" / "rl" / "bandit_top_erl.yaml"


def bandit_config(*overrides: str):
    return load_rl_config(BANDIT, ["train.progress=false", *overrides])


# -- segmentation and N-step targets --------------------------------------------------------------------------------
def test_segment_lengths_are_the_distinct_quotients() -> None:
    assert segment_lengths(100, 25) == [100, 50, 33, 25, 20, 16, 14, 12, 11, 10, 9, 8, 7, 6, 5, 4]


def test_segmentations_tile_the_episode_from_a_random_phase() -> None:
    seen_lengths, seen_phase_zero = set(), False
    for seed in range(200):
        g = torch.Generator().manual_seed(seed)
        starts, length = draw_segments(100, 25, g, pad=True)
        seen_lengths.add(length)
        assert length in segment_lengths(100, 25) and 0 <= int(starts[0]) < length
        assert (starts.diff() == length).all() and int(starts[-1]) < 100 <= int(starts[-1]) + length
        unpadded, length2 = draw_segments(100, 25, torch.Generator().manual_seed(seed), pad=False)
        assert length2 == length and int(unpadded[-1]) + length <= 100 and len(starts) - len(unpadded) in (0, 1)
        seen_phase_zero |= int(starts[0]) == 0 and length < 100
    assert seen_lengths == set(segment_lengths(100, 25)) and seen_phase_zero


def test_nstep_targets_match_a_direct_loop_over_one_trajectory() -> None:
    g = torch.Generator().manual_seed(3)
    b, t, length, gamma = 2, 11, 4, 0.9
    rewards = torch.randn(b, t, generator=g, dtype=torch.float64)
    values = torch.randn(b, t, generator=g, dtype=torch.float64)
    dones = torch.zeros(b, t, dtype=torch.float64)
    dones[:, -1] = 1.0
    dones[1, 5] = 1.0  # an early end in the second episode: nothing after step 5 counts
    starts = torch.tensor([1, 5, 9])  # the last segment runs past T (padded)
    v_target = torch.randn(b, 3, generator=g, dtype=torch.float64)
    got = nstep_targets(rewards, dones, values, v_target, starts, length, gamma)
    assert got.shape == (b, 3, length + 1)
    for i in range(b):
        for s, start in enumerate(starts.tolist()):
            assert got[i, s, 0].item() == v_target[i, s].item()
            for k in range(1, length + 1):
                expected, ended = 0.0, False
                for j in range(k):
                    if start + j >= t or ended:
                        ended = True
                        break
                    expected += gamma**j * rewards[i, start + j].item()
                    ended = dones[i, start + j].item() == 1.0
                if not ended and start + k < t:
                    expected += gamma**k * values[i, start + k].item()
                assert got[i, s, k].item() == pytest.approx(expected, abs=1e-12), (i, start, k)
    valid = valid_tokens(starts, length, t)
    assert valid[2].tolist() == [True, True, True, False, False]  # steps 9, 10 exist, 11 and 12 do not


def test_gather_segments_zero_past_the_end() -> None:
    x = torch.arange(1.0, 11.0).reshape(1, 10)
    out = gather_segments(x, torch.tensor([2, 8]), 3)
    assert out.tolist() == [[[3.0, 4.0, 5.0], [9.0, 10.0, 0.0]]]


# -- re-conditioned action sequences ---------------------------------------------------------------------------------
def prodmp(relative_goal: bool) -> ProDMP:
    return ProDMP(2, 4, tau=1.0, alpha=10.0, alpha_phase=3.0, duration=1.0, weights_scale=0.3, goal_scale=0.3,
                  auto_scale_basis=True, relative_goal=relative_goal)


@pytest.mark.parametrize("relative_goal", [False, True])
def test_reconditioned_sequences_start_at_the_stored_state_and_keep_the_primitive(relative_goal: bool) -> None:
    """Conditioned on a state of the episode's own trajectory, a ProDMP continues that trajectory (its
    initial-condition property, Fig. C.1); conditioned on any stored state, it starts exactly there."""
    torch.manual_seed(0)
    mp, dt, t = prodmp(relative_goal), 0.05, 20
    n = 3
    params = torch.randn(n, mp.num_params, dtype=torch.float64)
    init_pos, init_vel = torch.randn(n, 2, dtype=torch.float64), torch.randn(n, 2, dtype=torch.float64)
    times = dt * torch.arange(1, t + 1, dtype=torch.float64)
    traj = mp.trajectory(params, times, init_pos=init_pos, init_vel=init_vel)
    # the buffer's segment initial conditions: row 0 the start state, row k the desired state at k dt
    seg_pos = torch.cat([init_pos[:, None], traj.pos[:, :-1]], 1)
    seg_vel = torch.cat([init_vel[:, None], traj.vel[:, :-1]], 1)
    starts, length = torch.tensor([0, 6, 12, 18]), 6
    same = params[:, None].expand(n, 4, -1)
    seq = segment_actions(mp, same, starts, length, dt, init_pos=seg_pos[:, starts], init_vel=seg_vel[:, starts],
                          episode_pos=init_pos)
    assert seq.shape == (n, 4, length + 1, 4)
    for s, start in enumerate(starts.tolist()):
        assert torch.allclose(seq[:, s, 0, :2], seg_pos[:, start], atol=1e-10, rtol=0)
        assert torch.allclose(seq[:, s, 0, 2:], seg_vel[:, start], atol=1e-9, rtol=0)
        stop = min(start + length, t)
        assert torch.allclose(seq[:, s, 1:stop - start + 1, :2], traj.pos[:, start:stop], atol=1e-8)
        assert torch.allclose(seq[:, s, 1:stop - start + 1, 2:], traj.vel[:, start:stop], atol=1e-7)
    # new parameters from perturbed stored states start at those states, not at the old trajectory
    other = torch.randn(n, 4, mp.num_params, dtype=torch.float64)
    pos, vel = seg_pos[:, starts] + 0.1, seg_vel[:, starts] - 0.2
    seq = segment_actions(mp, other, starts, length, dt, init_pos=pos, init_vel=vel, episode_pos=init_pos)
    assert torch.allclose(seq[..., 0, :2], pos, atol=1e-10, rtol=0)
    assert torch.allclose(seq[..., 0, 2:], vel, atol=1e-9, rtol=0)


def test_the_buffer_stores_the_segment_initial_conditions_and_actions() -> None:
    collector = BanditCollector(bandit_config().mp)
    batch = collector.collect([1, 2, 3], lambda c: np.tile([[0.3, -0.2, 0.5, 0.1, 0.4]], (len(c), 1)))
    buffer = ReplayBuffer(2, collector.steps, context_dim=1, state_dim=2, num_dof=1, dtype=torch.float64)
    buffer.add(batch)  # 3 episodes into 2 slots: the last two are kept
    assert len(buffer) == 2
    d = buffer.data
    assert torch.equal(d["init_pos"][:, 0], torch.as_tensor(batch.init_pos[1:]))
    assert torch.equal(d["init_pos"][:, 1:], torch.as_tensor(batch.desired_pos[1:, :-1]))
    assert torch.equal(d["actions"][:, :, 1], torch.as_tensor(batch.desired_vel[1:, :, 0]))
    assert torch.equal(d["states"], torch.as_tensor(batch.states[1:, :-1]))
    assert d["dones"][:, -1].eq(1).all() and d["dones"][:, :-1].eq(0).all()
    restored = ReplayBuffer(2, collector.steps, context_dim=1, state_dim=2, num_dof=1, dtype=torch.float64)
    restored.load_state_dict(buffer.state_dict())
    assert all(torch.equal(restored.data[k], d[k]) for k in d) and restored.next == buffer.next


def test_the_buffer_stores_the_rewards_moved_onto_the_event_step() -> None:
    collector = BanditCollector(bandit_config().mp)
    batch = collector.collect([1, 2], lambda c: np.tile([[0.3, -0.2, 0.5, 0.1, 0.4]], (len(c), 1)))
    batch.final["take_off_step"] = np.array([3.0, 0.0])  # 1-based; the second episode had no event
    buffer = ReplayBuffer(2, collector.steps, context_dim=1, state_dim=2, num_dof=1, dtype=torch.float64)
    buffer.add(batch, "take_off_step")
    paid, stored = torch.as_tensor(batch.rewards), buffer.data["rewards"]
    assert stored[0, 2] == pytest.approx(float(paid[0, 2:].sum())) and stored[0, 3:].eq(0).all()
    assert torch.equal(stored[0, :2], paid[0, :2]) and torch.equal(stored[1], paid[1])
    with pytest.raises(ValueError, match="train.reward_event 'height'"):
        buffer.add(batch, "height")


# -- the critic ---------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("layer_norm", [True, False])
def test_changing_a_later_action_leaves_earlier_outputs_unchanged(layer_norm: bool) -> None:
    torch.manual_seed(0)
    critic = TransformerCritic(5, 4, max_steps=64, n_layer=2, n_head=8, n_embd=32, layer_norm=layer_norm).double()
    states, starts = torch.randn(3, 5, dtype=torch.float64), torch.tensor([0, 7, 30])
    actions = torch.randn(3, 6, 4, dtype=torch.float64)
    out = critic(states, starts, actions)
    assert out.shape == (3, 7)
    for j in range(6):  # action j enters Q_{j+1}..Q_6 only
        changed = actions.clone()
        changed[:, j] += 1.0
        new = critic(states, starts, changed)
        assert torch.equal(new[:, :j + 1], out[:, :j + 1])
        assert (new[:, j + 1:] - out[:, j + 1:]).abs().min() > 0
    assert torch.allclose(critic.value(states, starts), out[:, 0], atol=1e-12, rtol=0)  # one token alone


@pytest.mark.parametrize(("layer_norm", "n_layer"), [(True, 1), (True, 2), (False, 2)])
def test_the_critic_computes_what_nn_transformer_encoder_layer_did(layer_norm: bool, n_layer: int) -> None:
    """The written-out blocks, the one-token value and the one-query output at `at` against the critic before
    issue 32 (`BaselineTransformerCritic`: nn.TransformerEncoderLayer's forward, the full output indexed), with the
    same weights: outputs and input gradients to float64 rounding."""
    from mpil.bench.rl import BaselineTransformerCritic

    torch.manual_seed(0)
    new = TransformerCritic(5, 4, max_steps=64, n_layer=n_layer, n_head=4, n_embd=32, layer_norm=layer_norm).double()
    old = BaselineTransformerCritic(5, 4, max_steps=64, n_layer=n_layer, n_head=4, n_embd=32,
                                    layer_norm=layer_norm).double()
    old.load_state_dict(new.state_dict())
    states, starts = torch.randn(3, 2, 5, dtype=torch.float64), torch.tensor([[0, 7], [3, 30], [5, 9]])
    actions = torch.randn(3, 2, 6, 4, dtype=torch.float64, requires_grad=True)
    tight = {"rtol": 1e-12, "atol": 1e-12}
    for training in (True, False):  # the baseline stays in train mode: with dropout 0 both modes compute the same,
        new.train(training)  # and without LayerNorms its eval mode fails (the fast-path check reads norm1.eps)
        out, ref = new(states, starts, actions), old(states, starts, actions)
        torch.testing.assert_close(out, ref, **tight)
        grad, = torch.autograd.grad(out.square().sum(), actions)
        torch.testing.assert_close(grad, torch.autograd.grad(ref.square().sum(), actions)[0], **tight)
        at = torch.tensor([6, 2])
        torch.testing.assert_close(new(states, starts, actions, at=at), old(states, starts, actions, at=at), **tight)
        torch.testing.assert_close(new.value(states, starts), old.value(states, starts), **tight)


def test_top_erl_updates_match_the_baseline_critic() -> None:
    """Three critic and three policy steps with today's critic and with the baseline from the same weights and
    seeds (`mpil bench rl` times both): the same losses and parameters to float64 rounding. (In float32 the key
    bias, whose gradient is zero up to rounding, is moved by Adam's normalised rounding noise; nothing it feeds
    changes, as softmax ignores a shift shared by all keys.)"""
    from mpil.bench.rl import BaselineTransformerCritic
    from mpil.models import make_prodmp
    from mpil.rl.policy import build_policy
    from mpil.rl.top_erl import Learner, critic_step, policy_step

    cfg = load_rl_config(ROOT / "configs" / "rl" / "box_push_fixed_target_top_erl_cpu.yaml",
                         ["top_erl.batch_size=4", "train.dtype=float64"])
    t, dt = 150, 0.02
    mp = make_prodmp(cfg.mp, duration=t * dt)
    buffer = ReplayBuffer(4, t, context_dim=7, state_dim=29, num_dof=7, dtype=torch.float64)
    g = torch.Generator().manual_seed(0)
    for value in buffer.data.values():
        value.copy_(torch.randn(value.shape, generator=g, dtype=torch.float64))
    buffer.size = 4
    torch.manual_seed(0)
    pc = cfg.policy
    policy = build_policy(7, mp.num_params, pc.hidden, pc.activation, min_std=pc.min_std, init_std=pc.init_std,
                          contextual_cov=False).double()
    results = {}
    for kind in (TransformerCritic, BaselineTransformerCritic):
        torch.manual_seed(1)
        critic = kind(29, 14, n_layer=1, n_head=4, n_embd=64).double()
        pi = target_copy(policy).requires_grad_(True)
        learner = Learner(pi, critic, target_copy(pi), target_copy(critic),
                          torch.optim.Adam(pi.parameters(), lr=1e-3), torch.optim.Adam(critic.parameters(), lr=1e-3))
        gen = torch.Generator().manual_seed(2)
        losses = [critic_step(cfg, learner, buffer, mp, dt, 0.1, 1, gen) for _ in range(3)]
        critic.requires_grad_(False)
        losses += [x for _ in range(3) for x in policy_step(cfg, learner, buffer, mp, dt, 0.1, 1, gen)]
        results[kind] = losses, {**critic.state_dict(), **pi.state_dict()}
    (new_losses, new_state), (old_losses, old_state) = results.values()
    torch.testing.assert_close(torch.tensor(new_losses), torch.tensor(old_losses), rtol=1e-10, atol=1e-12)
    for key in new_state:
        torch.testing.assert_close(new_state[key], old_state[key], rtol=1e-9, atol=1e-11, msg=key)


def test_polyak_moves_the_target_by_the_rate() -> None:
    net = torch.nn.Linear(3, 2)
    target = target_copy(net)
    before = target.weight.clone()
    with torch.no_grad():
        net.weight.add_(1.0)
    polyak(target, net, 0.25)
    assert torch.allclose(target.weight, before + 0.25) and not target.weight.requires_grad


# -- the loop --------------------------------------------------------------------------------------------------------
def test_bandit_is_solved_in_a_fixed_budget(tmp_path: Path) -> None:
    """c ~ U(-1, 1), reward -(y_t - c f_t)^2: the mean policy must track c f (from an RMS error of 29 %)."""
    run = trainer("top_erl")(bandit_config(), tmp_path / "run")
    rows = read_metrics(run)
    first, last = rows[0], rows[-1]
    assert first["eval_rms_error"] > 0.2 and first["eval_success"] < 0.3
    assert last["eval_rms_error"] < 0.05 and last["eval_success"] >= 0.5
    cfg = bandit_config()
    assert last["env_steps"] == cfg.train.iterations * cfg.env.episodes * 25


def test_a_killed_run_resumes_exactly_with_its_replay_buffer(tmp_path: Path, interrupted) -> None:
    cfg = bandit_config("train.iterations=5", "env.eval_every=2", "env.eval_episodes=8", "top_erl.critic_steps=2",
                        "top_erl.policy_steps=2", "top_erl.batch_size=16")
    straight = trainer("top_erl")(cfg, tmp_path / "straight")
    with pytest.raises(KeyboardInterrupt):  # collects: eval 0, it 1, it 2, eval 2, it 3 <- killed there
        trainer("top_erl")(cfg, tmp_path / "resumed", collector=interrupted(cfg.mp, stop=5))
    state = load_checkpoint(tmp_path / "resumed" / "checkpoints" / "last.pt")
    assert state["iteration"] == 2 and state["buffer"]["size"] == 2 * cfg.env.episodes
    resumed = trainer("top_erl")(cfg, tmp_path / "resumed")
    drop = ("time_s", "sample_time_s", "update_time_s", "critic_time_s", "policy_time_s")
    strip = lambda rows: [{k: v for k, v in r.items() if k not in drop} for r in rows]  # noqa: E731
    assert strip(read_metrics(resumed)) == strip(read_metrics(straight))
    a = load_checkpoint(straight / "checkpoints" / "last.pt")
    b = load_checkpoint(resumed / "checkpoints" / "last.pt")
    for key in ("model", "critic"):
        assert all(torch.equal(a[key][k], b[key][k]) for k in a[key])
    for name in ("buffer", "target_critic", "target_policy"):
        assert all(torch.equal(a[name][k], b[name][k]) if torch.is_tensor(a[name][k]) else a[name][k] == b[name][k]
                   for k in a[name])


@pytest.mark.parametrize(("override", "match"), [
    ("top_erl.n_embd=31", r"top_erl.n_embd \(31\) must be a multiple of top_erl.n_head"),
    ("top_erl.batch_size=0", "top_erl.batch_size must be >= 1"),
    ("top_erl.target_update=never", "top_erl.target_update must be one of"),
    ("top_erl.gamma=1.5", r"top_erl.gamma must be in \[0, 1\]"),
])
def test_bad_top_erl_values_name_the_key(override: str, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        bandit_config(override)


def test_the_benchmark_times_both_updates_of_an_iteration() -> None:
    from mpil.bench.rl import time_top_erl_update

    small = ("top_erl.batch_size=2", "top_erl.n_layer=1", "top_erl.n_embd=16", "train.device=cpu")
    got = time_top_erl_update(steps=1, overrides=small)
    assert got["device"] == "cpu" and got["update_speedup"] > 0
    for path in ("baseline", "new"):
        assert got[path]["critic_s"] == pytest.approx(30 * got[path]["critic_step_s"])
        assert got[path]["policy_s"] == pytest.approx(15 * got[path]["policy_step_s"]) and got[path]["policy_s"] > 0
        assert got[path]["update_s"] == pytest.approx(got[path]["critic_s"] + got[path]["policy_s"])
        assert got[path]["update_cpu_s"] > 0
