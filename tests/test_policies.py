"""A policy is one saved unit (issue 28): the observation window is training's, a policy file plans as its run
folder does, evaluates alone as its run folder, and a file of another format or kind is refused in one line."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
import torch

from cli.main import main
from mpil.builders.digits import MnistConfig
from mpil.builders.mnist import build_mnist
from mpil.builders.robot_demos import build_robot_demos
from mpil.data import DATASET_FILE, open_dataset
from mpil.data.store import dataset_file
from mpil.il.config import load_il_config
from mpil.il.data import load_split
from mpil.il.train import load_run, policy_of, train
from mpil.models.config import build_model
from mpil.policies import POLICY_FILE, ObservationProcessor, load
from mpil.runs import save_checkpoint


@pytest.fixture(scope="module")
def pick_set(tmp_path_factory):
    return build_robot_demos("pick", tmp_path_factory.mktemp("pick"), num_demos=2, seed=5, workers=1, progress=False,
                             allow_empty_splits=True)


@pytest.fixture(scope="module")
def push_run(tmp_path_factory):
    """A one-epoch box-push ProDMP run on 8 demos."""
    root = tmp_path_factory.mktemp("push")
    data = build_robot_demos("box_push", root / "data", num_demos=8, seed=3, workers=1, progress=False)
    cfg = load_il_config("configs/il/box_push.yaml", [f"data.path={data}", "train.progress=false", "train.epochs=1",
                                                      "train.batch_size=256", "data.segment_stride=5",
                                                      "closed_loop.rollouts=1"])
    return train(cfg, root / "run")


@pytest.fixture(scope="module")
def digit_run(tmp_path_factory):
    """A one-epoch three-step digit run (three noisy views, replanning) on 60 digits."""
    root = tmp_path_factory.mktemp("digits")
    build_mnist(root / "data", MnistConfig(per_digit=6, seed=3), workers=1, progress=False)
    cfg = load_il_config("configs/il/three_step_digit.yaml", [f"data.path={root / 'data'}", "data.labels=[]",
                                                              "train.epochs=1", "train.batch_size=16",
                                                              "train.progress=false"])
    return train(cfg, root / "run")


def _history(path, split="train"):
    """The per-step observations of the first demo of `split`, as the closed loop's history holds them."""
    with open_dataset(path) as ds:
        steps, _ = ds.episode(int(ds.split(split)[0]), None)
    names = [k for k in steps if k.startswith("obs/")]
    return steps, [{k: steps[k][i].astype(np.float64) for k in names} for i in range(len(steps[names[0]]))]


# -- one observation window -----------------------------------------------------------------------------------
def test_the_window_is_what_training_saw_recomputed_by_hand(pick_set):
    cfg = load_il_config("configs/il/pick_4s.yaml", [f"data.path={pick_set}", "data.segment_stride=50",
                                                  "data.history_steps=2", "data.episode_time=true",
                                                  "data.observation_keys=[obs/ee_pos, 'obs/state[14:16]']"])
    segments = load_split(cfg.data, "train")
    steps, history = _history(pick_set)
    with open_dataset(pick_set) as ds:
        e = int(ds.split("train")[0])
    rows = torch.nonzero(segments.arrays["episode"] == e).flatten().tolist()
    policy = policy_of(cfg, build_model(cfg.model, (7,)).eval(), {"obs_shape": [7], "epoch": 0})
    assert policy.processor.time_features == ["episode_time", "stamp"] and policy.action.gripper == "scripted"
    seen = []
    predict = policy.predict
    policy.predict = lambda obs, mask: seen.append((obs[0].numpy(), mask[0].numpy())) or predict(obs, mask)
    dt = 0.02
    for j, b in zip(rows, (0, 50, 100, 150)):
        # by hand: steps b - 1 and b, each the TCP, the two finger joints, t_b and the stamp (row - b) dt
        hand = np.stack([np.concatenate([steps["obs/ee_pos"][max(r, 0)], steps["obs/state"][max(r, 0), 14:16],
                                         [b * dt, (r - b) * dt]]) for r in (b - 1, b)])
        np.testing.assert_array_equal(segments.arrays["mask"][j].numpy(), [b >= 1, True])
        np.testing.assert_allclose(segments.arrays["obs"][j].numpy(), hand, rtol=1e-6, atol=1e-7)
        # the closed loop's plan sees the same window of what it observed
        policy.plan(history[:b + 1], np.zeros(7), np.zeros(7), np.arange(11) * dt)
        obs, mask = seen[-1]
        np.testing.assert_array_equal(mask, [b >= 1, True])
        np.testing.assert_allclose(obs, hand, rtol=1e-6, atol=1e-7)


def test_the_episode_start_set_aggregates_as_the_masked_window(push_run):
    """What an episodic RL policy's mean reads (`ObservationProcessor.episode_start`): at t_b = 0 the window
    holds the first observation, the earlier steps masked."""
    policy = load(push_run)
    _, history = _history(policy.data_path)
    steps = {k: np.stack([h[k] for h in history[:1]]) for k in policy.processor.arrays}
    obs, mask = policy.processor.window(steps, 0, 0.02)
    first = torch.from_numpy(obs[-1, :-1]).float()  # the observation vector without its stamp
    with torch.no_grad():
        windowed = policy.predict(torch.from_numpy(obs).float()[None], torch.from_numpy(mask)[None]).mean
        alone = policy.predict(policy.processor.episode_start(first[None])).mean
    torch.testing.assert_close(alone, windowed, rtol=1e-5, atol=1e-6)


# -- the policy file --------------------------------------------------------------------------------------------
def test_a_policy_file_plans_as_its_run_folder_bit_for_bit(push_run, tmp_path):
    cfg, model, ckpt = load_run(push_run)
    from_run = policy_of(cfg, model, ckpt).in_float64()
    saved = load(push_run).save(tmp_path / "again.pt")  # load(save(p)), from the file train-il wrote
    from_file = load(saved).in_float64()
    assert from_file.processor == from_run.processor and from_file.action == from_run.action
    assert from_file.epoch == ckpt["epoch"] and from_file.task == "box_push"
    _, history = _history(from_run.data_path, "test")
    init_pos, init_vel, times = np.array([0.4, -0.1]), np.array([0.01, 0.02]), np.arange(26) * 0.02
    for mode in ("mean", "sample"):
        plans = [p.plan(history[:40], init_pos, init_vel, times, mode=mode, generator=torch.Generator().manual_seed(3),
                        std_samples=8) for p in (from_run, from_file)]
        for a, b in zip(*plans):
            np.testing.assert_array_equal(a, b)


def test_a_digit_policy_file_predicts_as_its_run_folder_bit_for_bit(digit_run):
    cfg, model, ckpt = load_run(digit_run)
    from_run, from_file = policy_of(cfg, model, ckpt), load(digit_run / POLICY_FILE)
    assert from_file.processor == ObservationProcessor("images", ["noisy_images"], 3)
    assert from_file.action.space == "image" and from_file.action.horizon_steps == 300
    data = load_split(cfg.data, "test")
    obs, times = data.arrays["obs"][:4], data.times
    mask = (torch.arange(3) < 2).expand(4, 3)
    with torch.no_grad():
        a, b = (p.predict(obs, mask) for p in (from_run, from_file))
        torch.testing.assert_close(a.mean, b.mean, rtol=0, atol=0)
        torch.testing.assert_close(a.chol, b.chol, rtol=0, atol=0)
        samples = [p.model.sample(pred, times, 2, generator=torch.Generator().manual_seed(1))
                   for p, pred in ((from_run, a), (from_file, b))]
    torch.testing.assert_close(*samples, rtol=0, atol=0)


def _metrics(folder):
    """The evaluation's files, without what names the evaluated thing or times it."""
    out = {}
    for f in sorted(folder.iterdir()):
        if f.suffix == ".json":
            out[f.name] = {k: v for k, v in json.loads(f.read_text()).items()
                           if k not in ("run", "checkpoint", "policy", "modes")}
            out[f.name]["modes"] = {m: {k: v for k, v in row.items() if k != "wall_s"}
                                    for m, row in json.loads(f.read_text()).get("modes", {}).items()}
        elif f.suffix == ".jsonl":
            out[f.name] = f.read_text()
        elif f.suffix == ".npz":
            out[f.name] = {k: v.tolist() for k, v in np.load(f).items()}
    return out


@pytest.mark.parametrize("which, options", [("push_run", ["--rollouts", "2", "--workers", "1"]),
                                            ("digit_run", ["--samples", "3"])])
def test_eval_il_of_the_policy_file_alone_gives_the_run_folders_metrics(which, options, request, tmp_path, capsys):
    run = request.getfixturevalue(which)
    alone = tmp_path / "alone"
    alone.mkdir()
    shutil.copy(run / POLICY_FILE, alone / POLICY_FILE)
    assert main(["eval", "il", str(run), "--quiet", "--out", str(tmp_path / "from_run"), *options]) == 0
    assert main(["eval", "il", str(alone / POLICY_FILE), "--quiet", *options]) == 0
    assert f"{alone / POLICY_FILE} (policy file, epoch 1)" in capsys.readouterr().out
    from_run, from_file = _metrics(tmp_path / "from_run"), _metrics(alone / "policy_eval")
    assert from_file == from_run and any(name.endswith(".npz") for name in from_file) == (which == "push_run")


def test_eval_il_of_a_policy_file_takes_its_dataset_from_data(push_run, tmp_path, capsys):
    policy = load(push_run)
    moved = tmp_path / "moved"
    moved.mkdir()
    shutil.copy(dataset_file(policy.data_path), moved / DATASET_FILE)
    argv = ["eval", "il", str(push_run / POLICY_FILE), "--quiet", "--rollouts", "1", "--workers", "1"]
    assert main([*argv, "--data", str(moved), "--out", str(tmp_path / "moved_eval")]) == 0
    assert main([*argv, "--out", str(tmp_path / "eval")]) == 0
    assert _metrics(tmp_path / "moved_eval") == _metrics(tmp_path / "eval")
    other = build_robot_demos("box_push", tmp_path / "other", num_demos=8, seed=4, workers=1, progress=False)
    err = _error_line(capsys, [*argv, "--data", str(other)])
    assert "not the dataset" in err and str(other) in err
    err = _error_line(capsys, [*argv, "--checkpoint", "last"])
    assert "--checkpoint" in err and "policy file" in err


def _error_line(capsys, argv: list[str]) -> str:
    """The one error line `mpil ARGV` prints (exit status 1)."""
    assert main(argv) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("mpil: error: "), err
    return err


@pytest.mark.parametrize("damage, needle", [
    ("checkpoint", "not an mpil policy file (no format tag 'mpil.policy'"),
    ("older", "policy file format version 0, this mpil reads version 1"),
    ("kind", "a policy of kind 'lerobot'"),
    ("field", "the policy file lacks weights, data.fingerprint"),
    ("truncated", "not a readable policy file"),
    ("absent", "no such policy file"),
])
def test_a_file_of_another_format_or_kind_is_refused_in_one_line(push_run, tmp_path, capsys, damage, needle):
    path = tmp_path / "policy.pt"
    payload = torch.load(push_run / POLICY_FILE, weights_only=True)
    if damage == "checkpoint":  # a train-il checkpoint is no policy file
        shutil.copy(push_run / "checkpoints" / "best.pt", path)
    elif damage == "truncated":
        path.write_bytes((push_run / POLICY_FILE).read_bytes()[:5000])
    elif damage != "absent":
        if damage == "older":
            payload["version"] = 0
        elif damage == "kind":
            payload["kind"] = "lerobot"
        else:
            del payload["weights"], payload["data"]["fingerprint"]
        save_checkpoint(path, payload)
    with pytest.raises(ValueError, match=str(path)) as info:
        load(path)
    assert needle in str(info.value) and "\n" not in str(info.value)
    assert needle in _error_line(capsys, ["eval", "il", str(path), "--quiet"])


def test_a_run_folder_without_a_policy_file_is_named(push_run, tmp_path):
    run = tmp_path / "old"
    shutil.copytree(push_run, run)
    (run / POLICY_FILE).unlink()  # a run trained before policy files
    with pytest.raises(ValueError, match=f"{run}: no policy.pt"):
        load(run)
    assert load_run(run)[2]["epoch"] == 1  # its run folder still evaluates (from config.yaml and a checkpoint)


def test_processor_settings_are_checked():
    with pytest.raises(ValueError, match="processor.time_features must be one of"):
        ObservationProcessor("vectors", ["obs/ee_pos"], 2, ["episode_time"])
    with pytest.raises(ValueError, match="image observations have one array and no time features"):
        ObservationProcessor("images", ["images"], 1, ["stamp"])
