"""IL -> RL on Meta-World: the demos' command, the episodic IL policy's segments and --init on the episodic env.

* builder v2's `desired/command` is the mocap target a fresh env reaches under the stored actions (cm) and the
  finger command, and the env's P-controller turns it back into the expert's actions;
* configs/il/metaworld_episodic.yaml cuts one whole-episode segment per demo, its context the RL config's, from
  the env's start state (`obs/q`, data.target_start), not the first command;
* `mpil finetune --init` of a tiny IL run on mpil/MetaWorld-reach-v3-v0: the executed plan of the mean policy is
  the IL model's trajectory from the same start (also when the RL ProDMP scales its parameters differently), and
  one iteration of 2 episodes runs;
* the Meta-World RL configs load with the env's 4 controlled coordinates.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from mpil.builders.metaworld_demos import build_metaworld_demos
from mpil.data import open_dataset
from mpil.envs.control import METAWORLD_P
from mpil.envs.meta_world import EPISODE_STEPS, MetaWorldEpisodicEnv, make_env, seeded_reset
from mpil.il.config import load_il_config
from mpil.il.data import load_split
from mpil.il.train import train
from mpil.rl.config import load_rl_config
from mpil.rl.session import make_collector, policy_for
from mpil.runs import load_model, read_metrics

IL_CONFIG = "configs/il/metaworld_episodic.yaml"
RL_CONFIG = "configs/rl/metaworld_il_tce_cpu.yaml"
RL_CONFIGS = sorted(Path("configs/rl").glob("metaworld_*.yaml"))


@pytest.fixture(scope="module")
def reach_set(tmp_path_factory) -> Path:
    return build_metaworld_demos("reach-v3", tmp_path_factory.mktemp("reach"), num_demos=8, seed=3, progress=False)


def test_the_command_is_the_mocap_target_and_replays_the_expert(reach_set: Path) -> None:
    with open_dataset(reach_set) as ds:
        assert ds.info.builder_version == 2
        steps, attrs = ds.episode(0)
    seed = int(attrs["seed"])
    raw = make_env("reach-v3")  # metaworld's own env under the stored actions: the mocap target after each step
    seeded_reset(raw, seed)
    mocap_cm = []
    for action in steps["actions"]:
        raw.step(action)
        mocap_cm.append(raw.data.mocap_pos[0] * 100)
    np.testing.assert_allclose(steps["desired/command"][:, :3], mocap_cm, atol=1e-9)
    np.testing.assert_array_equal(steps["desired/command"][:, 3], np.clip(steps["actions"][:, 3], -1, 1))
    env = MetaWorldEpisodicEnv("reach-v3")  # tracked by the RL controller it gives the expert's (clipped) actions
    env.reset(seed=seed)
    for t in range(EPISODE_STEPS):
        np.testing.assert_allclose(steps["obs/q"][t], env.q, atol=1e-9)  # what the controller measures
        action = METAWORLD_P.action(steps["desired/command"][t], np.zeros(4), env.q, env.qdot)
        np.testing.assert_allclose(action, np.clip(steps["actions"][t], -1, 1), atol=1e-9)
        obs, *_, info = env.step(action)
    np.testing.assert_allclose(obs, steps["next_obs/state"][-1], atol=1e-9)
    assert info["is_success"]


def test_the_il_config_cuts_one_episode_segment_per_demo_from_the_rl_start(reach_set: Path) -> None:
    cfg = load_il_config(IL_CONFIG, [f"data.path={reach_set}"])
    rl = load_rl_config(RL_CONFIG)
    data = load_split(cfg.data, "train")
    with open_dataset(reach_set) as ds:
        train_demos = ds.split("train")
        episodes = [ds.episode(int(e), ["obs/state", "desired/command"]) for e in train_demos]
    assert len(data) == len(train_demos) and data.times.shape == (EPISODE_STEPS,)
    env = MetaWorldEpisodicEnv("reach-v3")
    for k, (steps, attrs) in enumerate(episodes):
        command = steps["desired/command"]
        obs, _ = env.reset(seed=int(attrs["seed"]))
        # the RL context (reset observation values env.context) and the time stamp 0
        np.testing.assert_allclose(data.arrays["obs"][k, 0].numpy(), np.r_[obs[rl.env.context], 0], rtol=1e-6,
                                   atol=1e-7)
        # the env's q at the reset at rest (the RL ProDMP's start; the first command is up to 1 cm away), then
        # c_0 .. c_498 on local times dt .. 499 dt: local time (i + 1) dt is step i's command, as in the RL rollout
        assert np.abs(command[0, :3] - env.q[:3]).max() > 0.1
        np.testing.assert_allclose(data.arrays["trajectories"][k].numpy(), np.r_[env.q[None], command[:-1]],
                                   rtol=1e-6, atol=1e-4)
        np.testing.assert_allclose(data.arrays["state_pos"][k].numpy(), env.q, rtol=1e-6, atol=1e-4)
        assert not data.arrays["state_vel"][k].any()


def test_a_start_array_of_another_width_is_refused(reach_set: Path) -> None:
    cfg = load_il_config(IL_CONFIG, [f"data.path={reach_set}", 'data.target_start=["obs/q[0:3]"]'])
    with pytest.raises(ValueError, match=r"data.target_start \['obs/q\[0:3\]'\] gives 3 columns, data.target "):
        load_split(cfg.data, "train")
    with pytest.raises(ValueError, match="data.target_start must be empty or name one array per data.target entry"):
        load_il_config(IL_CONFIG, [f"data.path={reach_set}", "data.target_start=[obs/q,obs/q]"])


@pytest.fixture(scope="module")
def il_run(reach_set: Path, tmp_path_factory) -> Path:
    cfg = load_il_config(IL_CONFIG, [f"data.path={reach_set}", "train.epochs=2", "train.progress=false",
                                     "train.threads=1"])
    return train(cfg, tmp_path_factory.mktemp("il") / "run")


@pytest.mark.parametrize("scales", [[], ["mp.weights_scale=0.1", "mp.goal_scale=0.1"]])
def test_the_policy_mean_executes_the_il_models_trajectory(il_run: Path, scales: list[str]) -> None:
    cfg = load_rl_config(RL_CONFIG, ["env.episodes=2", "env.eval_episodes=2", "env.workers=1", *scales])
    collector = make_collector(cfg)
    try:
        policy = policy_for(cfg, collector, il_run)
        with torch.no_grad():
            batch = collector.collect([11, 12], lambda c: policy(torch.as_tensor(c, dtype=torch.float32)).mean
                                      .double().numpy())
    finally:
        collector.close()
    model, _ = load_model(il_run)
    times = torch.arange(1, EPISODE_STEPS + 1, dtype=torch.float64) * collector.dt
    with torch.no_grad():  # the IL model on its own observation (the context, time stamp 0), its own ProDMP
        il_obs = torch.cat([torch.as_tensor(batch.contexts, dtype=torch.float32), torch.zeros(2, 1)], -1)
        params = model(il_obs[:, None]).mean.double()
        expected = model.head.mp.double().trajectory(params, times, init_time=0.0,
                                                     init_pos=torch.as_tensor(batch.init_pos),
                                                     init_vel=torch.as_tensor(batch.init_vel))
    assert not batch.init_vel.any()
    np.testing.assert_allclose(batch.desired_pos, expected.pos.numpy(), rtol=1e-4, atol=1e-3)  # cm, float32 nets
    assert np.abs(batch.desired_pos[:, -1, :3] - batch.init_pos[:, None, :3]).max() > 1.0  # it moves (cm)


def test_finetune_init_runs_an_iteration(il_run: Path, tmp_path: Path) -> None:
    from cli.main import main

    out = tmp_path / "rl"
    main(["finetune", "--config", RL_CONFIG, "--init", str(il_run), "--out", str(out), "--set", "train.iterations=1",
          "--set", "env.episodes=2", "--set", "env.eval_episodes=2", "--set", "env.workers=1",
          "--set", "train.progress=false", "--set", "critic.epochs=1", "--set", "train.epochs=1"])
    rows = read_metrics(out)
    assert [r["iteration"] for r in rows] == [0, 1] and rows[1]["env_steps"] == 2 * EPISODE_STEPS
    assert all(np.isfinite(r["eval_return"]) for r in rows)


@pytest.mark.parametrize("path", RL_CONFIGS, ids=lambda p: p.stem)
def test_the_metaworld_rl_configs_drive_the_episodic_env(path: Path) -> None:
    cfg = load_rl_config(path)
    assert cfg.env.id.startswith("mpil/MetaWorld-") and cfg.env.pd == "metaworld" and cfg.mp.num_dof == 4
    assert cfg.mp.tau <= EPISODE_STEPS * 0.0125  # the ProDMP fits the 6.25-s episode
    assert all(i < 39 for i in cfg.env.context)
