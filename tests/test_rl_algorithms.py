"""TCE and BBRL: the pair likelihood, advantages, a known-answer bandit, exact resume, bad input."""

from __future__ import annotations

import dataclasses

from pathlib import Path

import numpy as np
import pytest
import torch
from scipy.stats import multivariate_normal

from mpil.config import read_yaml
from mpil.models.config import ModelConfig, build_model
from mpil.models.heads import MPSpec
from mpil.models.models import TrajectoryModel
from mpil.mp import ProDMP
from mpil.policies import POLICY_FILE, ActionSpace, ObservationProcessor, TrajectoryPolicy
from mpil.rl import trainer
from mpil.rl.config import load_rl_config
from mpil.rl.critic import ValueNet
from mpil.rl.rollout import BanditCollector, episode_rewards, event_rewards
from mpil.rl.session import Session
from mpil.rl.tce import PAIR_JITTER, gae_returns, pair_log_prob, segment_advantages, time_points
from mpil.runs import DivergedError, load_checkpoint, read_metrics

ROOT = Path(__file__).resolve().parents[1]
BANDIT = ROOT / "configs" / "rl" / "bandit.yaml"


def bandit_config(*overrides: str):
    return load_rl_config(BANDIT, ["train.progress=false", *overrides])


# -- TCE's pieces against direct computations ---------------------------------------------------------------------
def test_pair_log_prob_matches_the_gaussian_marginal_of_two_time_points() -> None:
    torch.manual_seed(0)
    mp = ProDMP(2, 3, tau=1.0, alpha=10.0, alpha_phase=3.0, duration=1.0, weights_scale=0.3, goal_scale=0.3,
                auto_scale_basis=True)
    n, t, p = 3, 20, mp.num_params
    times = torch.arange(1, t + 1, dtype=torch.float64) / t
    mean = torch.randn(n, p, dtype=torch.float64)
    chol = torch.tril(torch.randn(p, p, dtype=torch.float64), -1) * 0.3 + torch.eye(p, dtype=torch.float64)
    init_pos, init_vel = torch.randn(n, 2, dtype=torch.float64), torch.randn(n, 2, dtype=torch.float64)
    positions = torch.randn(n, t, 2, dtype=torch.float64)
    pairs = torch.tensor([[0, 5], [5, 10], [10, 19]])
    got = pair_log_prob(mp, positions, mean, chol, times, pairs, init_pos=init_pos, init_vel=init_vel)

    # direct: the full trajectory Gaussian (T*D), its marginal at the two times, scipy's density
    zero = torch.zeros(2, dtype=torch.float64)  # the covariance does not depend on the start state
    full_cov = mp.cov(chol, times, init_pos=zero).reshape(t * 2, t * 2).numpy()
    for i in range(n):
        traj_mean = mp.trajectory(mean[i], times, init_pos=init_pos[i], init_vel=init_vel[i]).pos.numpy()
        for k, (a, b) in enumerate(pairs.tolist()):
            idx = [2 * a, 2 * a + 1, 2 * b, 2 * b + 1]
            cov = full_cov[np.ix_(idx, idx)]
            cov = 0.5 * (cov + cov.T) + (1e-12 + PAIR_JITTER * np.diag(cov).mean()) * np.eye(4)
            value = positions[i, [a, b]].numpy().ravel()
            expected = multivariate_normal(traj_mean[[a, b]].ravel(), cov).logpdf(value)
            assert got[i, k].item() == pytest.approx(expected, rel=1e-9, abs=1e-9)


def test_time_points_have_a_fixed_interval_and_cover_the_episode() -> None:
    seen = set()
    for seed in range(40):
        points = time_points(100, 25, torch.Generator().manual_seed(seed))
        assert len(points) == 25 and (points.diff() == 4).all() and 0 <= points[0] < 4 and points[-1] < 100
        seen.add(int(points[0]))
    assert seen == {0, 1, 2, 3}
    with pytest.raises(ValueError, match="num_points"):
        time_points(10, 25, torch.Generator())


def test_segment_advantages_and_gae_against_loops() -> None:
    g = torch.Generator().manual_seed(1)
    rewards = torch.randn(2, 12, generator=g, dtype=torch.float64)
    values = torch.randn(2, 13, generator=g, dtype=torch.float64)
    points = torch.tensor([1, 4, 7, 10])
    adv = segment_advantages(rewards, values, points)
    for i in range(2):
        for k in range(3):
            a, b = int(points[k]), int(points[k + 1])
            assert adv[i, k].item() == pytest.approx(float(rewards[i, a:b].sum() + values[i, b] - values[i, a]))
    lam = 0.9
    returns = gae_returns(rewards, values, lam)
    for i in range(2):
        v = values[i].tolist()[:12] + [0.0]  # nothing bootstrapped after the last step
        for t in range(12):
            expected = sum(lam ** (j - t) * (rewards[i, j] + v[j + 1] - v[j]) for j in range(t, 12)) + v[t]
            assert returns[i, t].item() == pytest.approx(float(expected), abs=1e-9)


def test_event_rewards_move_what_follows_the_event_onto_its_step() -> None:
    # the reference's own example: event from index 4 on, rewards 1 1 1 1 2 2 2 2 2 -> 1 1 1 1 10 0 0 0 0
    example = [1.0, 1, 1, 1, 2, 2, 2, 2, 2]
    rewards = torch.tensor([example, example, [0.0, 0, 0, 0, 0, 0, 0, 0, 7]])
    got = event_rewards(rewards, torch.tensor([5, 0, 1]))
    assert got[0].tolist() == [1, 1, 1, 1, 10, 0, 0, 0, 0]
    assert got[1].tolist() == rewards[1].tolist()  # no event: unchanged
    assert got[2].tolist() == [7, 0, 0, 0, 0, 0, 0, 0, 0]  # event at the first step
    g = torch.Generator().manual_seed(3)
    rewards = torch.randn(6, 30, generator=g, dtype=torch.float64)
    steps = torch.tensor([0, 1, 7, 15, 29, 30])
    got = event_rewards(rewards, steps)
    for i, e in enumerate(steps.tolist()):  # a direct loop
        expected = rewards[i].clone()
        if e:
            expected[e - 1] = rewards[i, e - 1:].sum()
            expected[e:] = 0.0
        assert torch.allclose(got[i], expected)
    assert torch.allclose(got.sum(-1), rewards.sum(-1))  # the returns do not change
    with pytest.raises(ValueError, match="event steps"):
        event_rewards(rewards, torch.tensor([0, 1, 2, 3, 4, 31]))


def test_reward_event_must_be_in_the_last_step_info() -> None:
    collector = BanditCollector(bandit_config().mp)
    batch = collector.collect([1, 2], lambda c: c * collector.optimum_direction.numpy())
    rewards = torch.as_tensor(batch.rewards)
    assert episode_rewards(batch, rewards, "") is rewards
    with pytest.raises(ValueError, match=r"train.reward_event .take_off_step. is not .*\(it has: rms_error\)"):
        episode_rewards(batch, rewards, "take_off_step")


# -- the known-answer bandit ----------------------------------------------------------------------------------
@pytest.mark.parametrize("algo", ["tce", "bbrl"])
def test_bandit_is_solved_in_thirty_iterations(algo: str, tmp_path: Path) -> None:
    """c ~ U(-1, 1), reward -(y_t - c f_t)^2: the mean policy must track c f to 4 % of its scale (from 29 %)."""
    run = trainer(algo)(bandit_config(f"algo={algo}"), tmp_path / algo)
    rows = read_metrics(run)
    first, last = rows[0], rows[-1]
    assert last["iteration"] == 30
    assert first["eval_rms_error"] > 0.2 and first["eval_success"] < 0.3  # the initial policy is far off
    assert last["eval_rms_error"] < 0.04 and last["eval_success"] >= 0.8
    assert last["env_steps"] == 30 * 64 * 25


def test_bandit_optimum_is_known() -> None:
    collector = BanditCollector(bandit_config().mp)
    batch = collector.collect([1, 2, 3], lambda c: c * collector.optimum_direction.numpy())
    assert np.abs(batch.rewards).max() < 1e-20 and batch.success.all()


# -- exact resume -----------------------------------------------------------------------------------------------
@pytest.mark.parametrize("algo", ["tce", "bbrl"])
def test_a_killed_run_resumes_exactly(algo: str, tmp_path: Path, interrupted) -> None:
    cfg = bandit_config(f"algo={algo}", "train.iterations=6", "env.eval_every=2", "env.episodes=16",
                        "env.eval_episodes=8")
    straight = trainer(algo)(cfg, tmp_path / "straight")
    with pytest.raises(KeyboardInterrupt):  # collects: eval 0, it 1, it 2, eval 2, it 3 <- killed there
        trainer(algo)(cfg, tmp_path / "resumed", collector=interrupted(cfg.mp, stop=5))
    assert load_checkpoint(tmp_path / "resumed" / "checkpoints" / "last.pt")["iteration"] == 2
    resumed = trainer(algo)(cfg, tmp_path / "resumed")
    drop = ("time_s", "sample_time_s", "update_time_s")
    strip = lambda rows: [{k: v for k, v in r.items() if k not in drop} for r in rows]  # noqa: E731
    assert strip(read_metrics(resumed)) == strip(read_metrics(straight))
    a = load_checkpoint(straight / "checkpoints" / "last.pt")["model"]
    b = load_checkpoint(resumed / "checkpoints" / "last.pt")["model"]
    assert all(torch.equal(a[k], b[k]) for k in a)


def test_resume_with_another_config_names_the_field(tmp_path: Path) -> None:
    trainer("tce")(bandit_config("train.iterations=1"), tmp_path / "run")
    with pytest.raises(ValueError, match=r"train\.lr"):
        trainer("tce")(bandit_config("train.iterations=1", "train.lr=0.01"), tmp_path / "run")
    with pytest.raises(ValueError, match=r"a different config: algo \('tce' -> 'bbrl'\)"):
        trainer("bbrl")(bandit_config("train.iterations=1", "algo=bbrl"), tmp_path / "run")


def test_a_config_naming_another_algo_is_refused_in_one_line(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match=r"^--algo bbrl differs from the config's algo \(tce\); leave --algo out or "
                                         r"set algo: bbrl$"):
        trainer("bbrl")(bandit_config(), tmp_path / "run")
    assert not (tmp_path / "run").exists()


# -- the learner's device ------------------------------------------------------------------------------------------
CONFIGS = {"tce": BANDIT, "bbrl": BANDIT, "top_erl": ROOT / "configs" / "rl" / "bandit_top_erl.yaml"}
SHORT = ["train.iterations=2", "env.episodes=16", "env.eval_episodes=8", "train.epochs=2", "critic.epochs=2",
         "top_erl.critic_steps=1", "top_erl.policy_steps=1", "top_erl.batch_size=16", "top_erl.critic_start=1",
         "top_erl.policy_start=1"]


class Stop(Exception):
    pass


class DeviceProbe(BanditCollector):
    """The bandit that notes the devices of its own ProDMP's tensors at every collect (`stop`: raise `Stop` then)."""

    def __init__(self, mp, stop: bool = False) -> None:
        super().__init__(mp)
        self.devices: set[str] = set()
        self.stop = stop

    def collect(self, seeds, act):
        self.devices |= {t.device.type for t in self.mp.buffers()}
        if self.stop:
            raise Stop
        return super().collect(seeds, act)


@pytest.mark.parametrize("algo", ["tce", "bbrl", "top_erl"])
def test_a_learner_on_another_device_leaves_the_collectors_prodmp_on_the_cpu(algo, tmp_path, monkeypatch) -> None:
    """With one worker the collector's ProDMP is the live env's: the learner works on its own copy on its device
    (here `meta`, which holds no data: the run stops at its first collect, after the learner's setup)."""
    monkeypatch.setattr("mpil.rl.session.resolve_device", lambda name: torch.device("meta"))
    cfg = load_rl_config(CONFIGS[algo], ["train.progress=false", f"algo={algo}", *SHORT])
    probe = DeviceProbe(cfg.mp, stop=True)
    with pytest.raises(Stop):
        trainer(algo)(cfg, tmp_path / "run", collector=probe)
    assert probe.devices == {"cpu"}


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA device")
@pytest.mark.parametrize("algo", ["tce", "bbrl", "top_erl"])
def test_a_learner_on_cuda_trains_and_leaves_the_collectors_prodmp_on_the_cpu(algo, tmp_path) -> None:
    cfg = load_rl_config(CONFIGS[algo], ["train.progress=false", f"algo={algo}", "train.device=cuda", *SHORT])
    probe = DeviceProbe(cfg.mp)
    rows = read_metrics(trainer(algo)(cfg, tmp_path / "run", collector=probe))
    assert [r["iteration"] for r in rows] == [0, 1, 2] and rows[-1]["policy_loss"] is not None
    assert probe.devices == {"cpu"}


# -- bad input ----------------------------------------------------------------------------------------------------
@pytest.mark.parametrize(("override", "match"), [
    ("train.iterationz=3", "iterationz.* is not a key of train"),
    ("train.iterations=three", "train.iterations must be of type int"),
    ("projection.kind=l2", "projection.kind must be one of"),
    ("env.episodes=0", "env.episodes must be >= 1"),
    ("policy.init_std=1e-5", "policy.init_std must be >"),
])
def test_bad_config_values_name_the_key(override: str, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        bandit_config(override)


@pytest.mark.parametrize(("old", "new"), [("train.lr_final_factor", "train.final_lr_fraction"),
                                          ("train.lr_decay_iterations", "train.decay_iterations"),
                                          ("top_erl.old_policy_rate", "top_erl.target_policy_rate")])
def test_a_renamed_key_is_refused_with_its_new_name(old: str, new: str, tmp_path: Path) -> None:
    with pytest.raises(ValueError, match=rf"^--set {old}=1: {old} is now called {new}$"):
        bandit_config(f"{old}=1")
    section, key = old.split(".")
    (tmp_path / "old.yaml").write_text(f"base: {BANDIT}\n{section}:\n  {key}: 1\n")
    with pytest.raises(ValueError, match=rf"old.yaml: {old} is now called {new}$"):
        load_rl_config(tmp_path / "old.yaml")


class NaNRewards(BanditCollector):
    """The bandit whose rewards turn NaN from its `start`-th collect on (a simulator gone wrong)."""

    def __init__(self, mp, start: int) -> None:
        super().__init__(mp)
        self.calls, self.start = 0, start

    def collect(self, seeds, act):
        self.calls += 1
        batch = super().collect(seeds, act)
        if self.calls >= self.start:
            batch.rewards[:] = np.nan
        return batch


@pytest.mark.parametrize("algo", ["tce", "bbrl"])
def test_nan_loss_stops_naming_the_iteration_and_keeps_the_last_good_checkpoint(algo: str, tmp_path: Path) -> None:
    cfg = bandit_config(f"algo={algo}", "train.iterations=5", "env.eval_every=10")
    with pytest.raises(DivergedError, match=r"^iteration 3: the critic loss is nan; stopped, the last good") as e:
        trainer(algo)(cfg, tmp_path / "run", collector=NaNRewards(cfg.mp, start=4))  # eval 0, it 1, 2, 3
    assert len(str(e.value).splitlines()) == 1
    assert load_checkpoint(tmp_path / "run" / "checkpoints" / "last.pt")["iteration"] == 2


def open_session(out: Path, init: Path | None = None, *overrides: str) -> Session:
    cfg = bandit_config(*overrides)
    return Session.open(cfg, "tce", out, init=init,
                        critic=lambda c: ValueNet(c.state_dim, cfg.critic.hidden, cfg.critic.activation))


def il_checkpoint(run: Path, obs_dim: int, spec: MPSpec) -> TrajectoryModel:
    """An IL policy file (RUN/policy.pt, as train-il writes it) whose observations are `obs_dim` context values
    and a segment's time stamp; returns its model."""
    cfg = ModelConfig(encoder="vector", mp=spec, latent_dim=8, encoder_hidden=[8], mean_hidden=[8],
                      chol_hidden=[8], dropout=0.0)
    model = build_model(cfg, (obs_dim + 1,))
    processor = ObservationProcessor("vectors", ["context"], time_features=["stamp"])
    TrajectoryPolicy(model, cfg, (obs_dim + 1,), processor, ActionSpace("joint", dt=0.02, horizon_steps=50),
                     task=None, data_path="", data_fingerprint=None, epoch=1, config={}).save(run / POLICY_FILE)
    return model.eval()


def bandit_spec(**changes) -> MPSpec:
    """The bandit's `mp` (one `MPSpec` for IL and RL), with `changes`."""
    return dataclasses.replace(bandit_config().mp, **changes)


@pytest.mark.parametrize(("obs_dim", "changes", "match"), [
    (3, {}, r"observation size is 3, the task needs 1"),
    (1, {"num_basis": 7}, r"mp.num_basis is 7, the task needs 4"),
    (1, {"num_dof": 2}, r"mp.num_dof is 2, the task needs 1"),
    (1, {"tau": 2.0}, r"mp.tau is 2.0, the task needs 1.0"),
])
def test_init_from_an_il_model_of_another_shape_names_the_mismatch(obs_dim, changes, match, tmp_path) -> None:
    il_checkpoint(tmp_path / "il", obs_dim, bandit_spec(**changes))
    with pytest.raises(ValueError, match=r"--init .*il: the IL model's " + match):
        open_session(tmp_path / "rl", init=tmp_path / "il")
    assert not (tmp_path / "rl" / "config.yaml").exists()


def test_init_from_a_fitting_il_model_starts_from_its_mean(tmp_path: Path) -> None:
    model = il_checkpoint(tmp_path / "il", 1, bandit_spec())
    s = open_session(tmp_path / "rl", init=tmp_path / "il")
    try:
        obs = torch.tensor([[0.3], [-0.7]], dtype=torch.float64)
        got = s.policy(obs).mean
        at_start = torch.cat([obs, torch.zeros(2, 1, dtype=obs.dtype)], -1)  # the stamp of init_time 0, by hand
        expected = model(at_start.float()[:, None]).mean.double() / s.collector.mp.param_scale.repeat(1)
        assert torch.allclose(got, expected, rtol=1e-5, atol=1e-6)
    finally:
        s.close()


def test_an_il_model_with_other_parameter_scales_starts_the_policy_on_its_own_trajectory(tmp_path: Path) -> None:
    """The IL and RL ProDMPs may scale their parameters differently (here the IL head auto-scales its basis and
    the RL task does not): the policy mean is the IL mean in the RL parametrisation, so both ProDMPs draw the
    same trajectory from the episode's start."""
    model = il_checkpoint(tmp_path / "il", 1, bandit_spec(weights_scale=0.4, goal_scale=2.5, auto_scale_basis=True))
    s = open_session(tmp_path / "rl", tmp_path / "il", "mp.weights_scale=1.0", "mp.goal_scale=1.0")
    try:
        obs = torch.tensor([[0.3], [-0.7]], dtype=torch.float64)
        times = torch.linspace(0.0, 1.0, 51, dtype=torch.float64)
        rest = {"init_pos": torch.zeros(2, 1, dtype=torch.float64), "init_vel": torch.zeros(2, 1, dtype=torch.float64)}
        rl_traj = s.collector.mp.trajectory(s.policy(obs).mean, times, **rest).pos
        il_params = model(torch.cat([obs, torch.zeros(2, 1, dtype=obs.dtype)], -1).float()[:, None]).mean.double()
        il_traj = model.head.mp.double().trajectory(il_params, times, **rest).pos
        assert not torch.allclose(s.collector.mp.param_scale, model.head.mp.param_scale)
        assert torch.allclose(rl_traj, il_traj, rtol=1e-5, atol=1e-6)
    finally:
        s.close()


def test_a_second_run_into_a_busy_folder_is_refused(tmp_path: Path) -> None:
    s = open_session(tmp_path / "run")
    try:
        with pytest.raises(OSError, match="run"):
            open_session(tmp_path / "run")
    finally:
        s.close()
    open_session(tmp_path / "run").close()  # released by close


@pytest.mark.parametrize("path", sorted((ROOT / "configs" / "rl").glob("*.yaml")), ids=lambda p: p.stem)
def test_every_shipped_rl_config_loads(path: Path) -> None:
    cfg = load_rl_config(path)  # unknown keys and bad values raise, naming the key
    assert cfg.name == path.stem
    assert "algo" in read_yaml(path), "each file names its algorithm, not only through its base"
    assert cfg.algo == next((a for a in ("top_erl", "bbrl") if a in path.stem), "tce")
    if path.stem.endswith("_cpu"):
        assert cfg.train.device == "cpu"
