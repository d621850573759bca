"""`--policy.type=prodmp`: mpil's deep ProDMP inside LeRobot, on datasets written by lerobot's own API.

The LeRobot route (lerobot's loader with the policy's delta indices, then `ProDMPPolicy.segments`) must give
exactly mpil's training segments (`mpil.il.data`, on the same episodes imported into the store); the closed loop
must plan each chunk from the state its previous plan reached; `lerobot-train` must train it and save a folder
that `from_pretrained` loads."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

import mpil.lerobot  # noqa: F401  (registers the policy with lerobot)
from mpil.data.lerobot_import import import_lerobot
from mpil.il.config import DataConfig
from mpil.il.data import load_split
from mpil.lerobot.configuration_prodmp import BoxPushModel, BoxPushMP, ProDMPConfig
from mpil.lerobot.modeling_prodmp import ProDMPPolicy

ROOT = Path(__file__).resolve().parents[1]
FPS, LENGTHS, M, H = 50, (30, 41, 26), 3, 12


@pytest.fixture(autouse=True)
def _offline_lerobot(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("HF_LEROBOT_HOME", str(tmp_path / "lerobot-home"))
    monkeypatch.setenv("HF_HUB_OFFLINE", "1")


def write_pushes(root: Path) -> Path:
    """Synthetic pushes written by lerobot's create / add_frame / save_episode / finalize: a 2-D command
    moving smoothly from the tool's start to a goal (the action), the tool position (observation.state, 3-D)
    lagging behind it, and a 4-D environment state (the goal, a box)."""
    from lerobot.datasets import LeRobotDataset

    features = {"observation.state": {"dtype": "float32", "shape": (3,), "names": ["x", "y", "z"]},
                "observation.environment_state": {"dtype": "float32", "shape": (4,), "names": None},
                "action": {"dtype": "float32", "shape": (2,), "names": ["x", "y"]}}
    ds = LeRobotDataset.create("local/pushes", fps=FPS, features=features, root=root, use_videos=False)
    rng = np.random.default_rng(0)
    for length in LENGTHS:
        start, goal = rng.uniform(-0.2, 0.2, 2), rng.uniform(0.3, 0.6, 2)
        s = np.linspace(0.0, 1.0, length)[:, None]
        command = start + (goal - start) * (3 * s**2 - 2 * s**3)
        tool = np.concatenate([np.concatenate([command[:1], command[:-1]]), np.full((length, 1), 0.05)], 1)
        env = np.concatenate([np.tile(goal, (length, 1)), command[::-1]], 1)
        for t in range(length):
            ds.add_frame({"observation.state": tool[t].astype(np.float32),
                          "observation.environment_state": env[t].astype(np.float32),
                          "action": command[t].astype(np.float32), "task": "push"})
        ds.save_episode()
    ds.finalize()
    return root


def policy_for(dataset, **changes) -> ProDMPPolicy:
    from lerobot.utils.feature_utils import dataset_to_policy_features

    features = dataset_to_policy_features(dataset.meta.features)
    model = BoxPushModel(latent_dim=16, encoder_hidden=[16], mean_hidden=[16], chol_hidden=[16],
                         mp=BoxPushMP(num_basis=5))
    cfg = ProDMPConfig(n_obs_steps=M, horizon_steps=H, n_action_steps=4, fps=FPS, device="cpu", model=model,
                       input_features={k: f for k, f in features.items() if k.startswith("observation")},
                       output_features={"action": features["action"]}, **changes)
    return ProDMPPolicy(cfg)


def loader(root: Path, cfg: ProDMPConfig):
    from lerobot.datasets import LeRobotDataset

    deltas = {k: [i / FPS for i in cfg.observation_delta_indices] for k in cfg.input_features}
    deltas["action"] = [i / FPS for i in cfg.action_delta_indices]
    return LeRobotDataset("local/pushes", root=root, delta_timestamps=deltas)


def test_lerobot_batches_are_mpil_segments(tmp_path: Path) -> None:
    """Every frame b <= n - 2 of every episode, through lerobot's loader and `segments`, against mpil's own
    segment builder on the same episodes imported into the store (observation set, mask, target, boundary)."""
    from lerobot.datasets import LeRobotDataset

    root = write_pushes(tmp_path / "lerobot")
    policy = policy_for(LeRobotDataset("local/pushes", root=root))
    ds = loader(root, policy.config)
    batch = torch.utils.data.default_collate([ds[i] for i in range(len(ds))])
    obs, mask, target, state = policy.segments(batch)

    import_lerobot(root, tmp_path / "store", splits={"train": "0:3"}, progress=False)
    mpil = load_split(DataConfig(path=str(tmp_path / "store"), normalization_samples=10, history_steps=M,
                                 observation_keys=["obs/environment_state", "obs/state"],
                                 target=["actions"], horizon_steps=H), "train").arrays
    # lerobot's frames of each episode minus its last one: mpil's replanning steps 0 .. n - 2
    keep = torch.cat([torch.arange(sum(LENGTHS[:e]), sum(LENGTHS[:e + 1]) - 1) for e in range(len(LENGTHS))])
    assert len(keep) == len(mpil["obs"])
    torch.testing.assert_close(obs[keep], mpil["obs"], rtol=0, atol=1e-6)
    assert torch.equal(mask[keep], mpil["mask"])
    torch.testing.assert_close(target[keep], mpil["trajectories"], rtol=0, atol=1e-6)
    torch.testing.assert_close(state.init_pos[keep], mpil["state_pos"], rtol=0, atol=1e-6)
    torch.testing.assert_close(state.init_vel[keep], mpil["state_vel"], rtol=0, atol=1e-4)  # m/s, float32 sums
    assert not mask[:, 0].all() and mask[:, -1].all()  # the first frames' windows reach before the start


def test_each_chunk_is_planned_from_where_the_last_plan_ended(tmp_path: Path) -> None:
    from lerobot.datasets import LeRobotDataset

    root = write_pushes(tmp_path / "lerobot")
    policy = policy_for(LeRobotDataset("local/pushes", root=root))
    ds = loader(root, policy.config)
    policy.forward(torch.utils.data.default_collate([ds[i] for i in range(0, len(ds), 3)]))  # fits the statistics
    policy.eval()
    frames = [{"observation.state": torch.tensor([[0.1 * k, -0.05, 0.05], [0.0, 0.02 * k, 0.05]]),
               "observation.environment_state": torch.tensor([[0.4, 0.5, 0.0, 0.1], [0.3, 0.35, 0.2, 0.0]])}
              for k in range(8)]
    actions = torch.stack([policy.select_action(f) for f in frames], 1).double().numpy()  # (2 envs, 8, 2)

    planner, dt, n = policy.unit.in_float64(), 1 / FPS, policy.config.n_action_steps
    for env in range(2):
        rows = [{k: f[k][env].double().numpy() for k in f} for f in frames]
        start = rows[0]["observation.state"][:2]
        first = planner.plan(rows[:1], start, np.zeros(2), np.arange(n + 1) * dt)
        second = planner.plan(rows[n - M + 1:n + 1], first.pos[-1], first.vel[-1], np.arange(n + 1) * dt)
        np.testing.assert_allclose(actions[env], np.concatenate([first.pos[1:], second.pos[1:]]), atol=1e-6)
        # a ProDMP starts exactly at its boundary state: no jump at the replanning step
        assert np.allclose(second.pos[0], first.pos[-1]) and np.allclose(second.vel[0], first.vel[-1])
    policy.reset()
    assert np.allclose(policy.select_action(frames[0]).double().numpy(), actions[:, 0], atol=1e-6)


def test_a_dataset_without_state_or_action_names_what_it_has() -> None:
    from lerobot.configs import FeatureType, PolicyFeature

    image = {"observation.images.top": PolicyFeature(FeatureType.VISUAL, (3, 8, 8))}
    action = {"action": PolicyFeature(FeatureType.ACTION, (2,))}
    with pytest.raises(ValueError, match=r"reads state or environment-state features; the dataset has "
                                         r"\['observation.images.top'\]"):
        ProDMPConfig(device="cpu", input_features=image, output_features=action).validate_features()
    state = {"observation.state": PolicyFeature(FeatureType.STATE, (1,))}
    with pytest.raises(ValueError, match=r"start_state_feature 'observation.state' must be an input with at least "
                                         r"2 values"):
        ProDMPConfig(device="cpu", input_features=state, output_features=action).validate_features()
    with pytest.raises(ValueError, match=r"predicts 'action'; the dataset's outputs are \[\]"):
        ProDMPConfig(device="cpu", input_features=state, output_features={}).validate_features()
    with pytest.raises(ValueError, match=r"policy.n_action_steps must lie in \[1, horizon_steps = 25\]"):
        ProDMPConfig(device="cpu", n_action_steps=30)


def test_lerobot_train_trains_it_and_from_pretrained_loads_it(tmp_path: Path) -> None:
    root = write_pushes(tmp_path / "lerobot")
    out = tmp_path / "run"
    env = {**os.environ, "HF_HUB_OFFLINE": "1", "OMP_NUM_THREADS": "1", "PYTHONPATH": str(ROOT)}
    cmd = [sys.executable, "-m", "lerobot.scripts.lerobot_train", "--dataset.repo_id=local/pushes",
           f"--dataset.root={root}", "--policy.discover_packages_path=mpil.lerobot", "--policy.type=prodmp",
           "--policy.device=cpu", "--policy.push_to_hub=false", f"--policy.horizon_steps={H}",
           "--policy.n_action_steps=4", f"--policy.n_obs_steps={M}", "--policy.model.mp.num_basis=5",
           "--policy.model.latent_dim=16", f"--output_dir={out}", "--steps=3", "--batch_size=16", "--num_workers=0",
           "--seed=7", "--wandb.enable=false", "--env_eval_freq=0", "--save_freq=3", "--log_freq=1"]
    done = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-3000:]
    saved = out / "checkpoints" / "last" / "pretrained_model"
    policy = ProDMPPolicy.from_pretrained(str(saved))
    assert bool(policy.normalization_fitted) and policy.config.model.mp.num_basis == 5
    assert policy.config.model.mp.num_dof == 2 and policy.config.vector_features == [
        "observation.environment_state", "observation.state"]
    assert torch.isfinite(policy.model.head.scale).all() and not torch.equal(policy.model.head.scale,
                                                                             torch.ones_like(policy.model.head.scale))


@pytest.mark.slow
@pytest.mark.needs_egl  # lerobot-eval renders the episodes' videos
def test_lerobot_eval_runs_the_prodmp_policy_on_mpils_task(tmp_path: Path) -> None:
    """The whole route on box pushing: 8 demos -> export -> lerobot-train (3 steps) -> lerobot-eval (2 episodes
    on the demos' starts), with the chunks replanned by the ProDMP."""
    import json

    from cli.main import main

    data, export = tmp_path / "data", tmp_path / "lerobot"
    assert main(["build-dataset", "box-push", "--num-demos", "8", "--workers", "1", "--quiet", "--out", str(data)]) == 0
    assert main(["export", "lerobot", str(data), "--out", str(export), "--no-video", "--quiet",
                 "--arrays", "operator/command,obs/ee_pos,obs/ee_vel", "--rename",
                 "operator/command=action,obs/state=observation.environment_state,obs/ee_pos=observation.state"]) == 0
    env = {**os.environ, "HF_HUB_OFFLINE": "1", "OMP_NUM_THREADS": "1", "PYTHONPATH": str(ROOT)}
    train = [sys.executable, "-m", "lerobot.scripts.lerobot_train", "--dataset.repo_id=local/box_push",
             f"--dataset.root={export}", "--policy.discover_packages_path=mpil.lerobot", "--policy.type=prodmp",
             "--policy.device=cpu", "--policy.push_to_hub=false", "--policy.model.latent_dim=16",
             f"--output_dir={tmp_path / 'run'}", "--steps=3", "--batch_size=16", "--num_workers=0", "--seed=7",
             "--wandb.enable=false", "--env_eval_freq=0", "--save_freq=3"]
    done = subprocess.run(train, env=env, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-3000:]
    evaluate = [sys.executable, "-m", "lerobot.scripts.lerobot_eval", "--env.discover_packages_path=mpil.lerobot",
                "--env.type=mpil_box_push", f"--env.starts={data}",
                f"--policy.path={tmp_path / 'run' / 'checkpoints' / 'last' / 'pretrained_model'}",
                "--policy.device=cpu", "--eval.n_episodes=2", "--eval.batch_size=2", "--seed=0",
                f"--output_dir={tmp_path / 'eval'}"]
    done = subprocess.run(evaluate, env=env, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-3000:]
    overall = json.loads((tmp_path / "eval" / "eval_info.json").read_text())["overall"]
    assert overall["n_episodes"] == 2 and 0.0 <= overall["pc_success"] <= 100.0
