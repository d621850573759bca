"""End-to-end: train-il on a small digit dataset; validation loss falls; a killed run resumes exactly."""

from __future__ import annotations

import json
import math
import shutil
from pathlib import Path

import pytest
import torch

from mpil.builders import digits, mnist
from mpil.il.config import load_il_config
from mpil.il.data import load_split
from mpil.il.schedule import learning_rate
from mpil.il.train import load_run, train
from mpil.runs import DivergedError, read_metrics


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    out = tmp_path_factory.mktemp("digits")
    mnist.build_mnist(out, digits.MnistConfig(per_digit=24, seed=3), workers=1, progress=False)
    return out


def _cfg(dataset, *extra):
    """one_digit.yaml at batch 32 and a constant lr 1e-3 (a test may set a schedule in `extra`)."""
    return load_il_config("configs/il/one_digit.yaml", [f"data.path={dataset}", "train.batch_size=32",
                                                    "train.lr=1e-3", "train.warmup_epochs=0", "train.decay_epochs=0",
                                                    "train.progress=false", *extra])


def test_validation_loss_falls_and_run_folder_is_complete(dataset, tmp_path):
    run = train(_cfg(dataset, "train.epochs=12"), tmp_path / "run")
    rows = read_metrics(run)
    assert [r["epoch"] for r in rows] == list(range(1, 13))
    assert rows[-1]["valid_loss"] < rows[0]["valid_loss"] - 0.5
    assert rows[-1]["valid_rmse"] < rows[0]["valid_rmse"]
    for name in ("config.yaml", "git.txt", "metrics.csv", "checkpoints/best.pt", "checkpoints/last.pt"):
        assert (run / name).exists(), name
    assert any((run / "tb").iterdir())
    cfg, model, ckpt = load_run(run)
    best = min(rows, key=lambda r: r["valid_loss"])
    assert ckpt["epoch"] == best["epoch"] and cfg.train.epochs == 12


def test_resume_after_kill_continues_exactly(dataset, tmp_path):
    # warmup over epoch 1, cosine decay to the end of epoch 3: the kill after epoch 2 falls mid-decay
    promp = ["model.mp.kind=promp", "train.warmup_epochs=1", "train.decay_epochs=3", "train.final_lr_fraction=0.1"]
    full = train(_cfg(dataset, "train.epochs=4", *promp), tmp_path / "full")
    part = train(_cfg(dataset, "train.epochs=2", *promp), tmp_path / "part")
    (part / "config.yaml").write_text((full / "config.yaml").read_text())  # same run, stopped after epoch 2
    resumed = train(_cfg(dataset, "train.epochs=4", *promp), part)
    a, b = read_metrics(full), read_metrics(resumed)
    assert [r["epoch"] for r in b] == [1, 2, 3, 4]
    for ra, rb in zip(a, b):
        assert rb["valid_loss"] == pytest.approx(ra["valid_loss"], rel=1e-5)
        assert rb["lr"] == ra["lr"]
    wa = torch.load(full / "checkpoints/last.pt", weights_only=False)["model"]
    wb = torch.load(resumed / "checkpoints/last.pt", weights_only=False)["model"]
    for key in wa:
        torch.testing.assert_close(wa[key], wb[key], rtol=1e-5, atol=1e-6)
    # the logged rate is that of each epoch's last iteration; the floor after the decay
    steps = math.ceil(len(load_split(_cfg(dataset).data, "train")) / 32)
    assert [r["lr"] for r in a] == pytest.approx(
        [learning_rate((e + 1) * steps - 1, lr=1e-3, warmup_steps=steps, decay_steps=3 * steps,
                       final_fraction=0.1) for e in range(4)])
    assert a[-1]["lr"] == pytest.approx(1e-4) and a[-1]["cpu_time_s"] > a[0]["cpu_time_s"] > 0
    # a finished run can be extended; bookkeeping and an equivalent path spelling do not count as changes
    extended = train(_cfg(dataset, "train.epochs=5", *promp, "train.threads=1", f"data.path={dataset}/"), part)
    assert [r["epoch"] for r in read_metrics(extended)] == [1, 2, 3, 4, 5]
    with pytest.raises(ValueError, match=r"different config: train\.lr \(0\.001 -> 0\.002\)"):
        train(_cfg(dataset, "train.epochs=5", *promp, "train.lr=2e-3"), part)


def test_resume_on_another_dataset_is_refused(dataset, tmp_path):
    other = tmp_path / "other"
    mnist.build_mnist(other, digits.MnistConfig(per_digit=24, seed=4), workers=1, progress=False)
    run = train(_cfg(other, "train.epochs=1", "model.mp.kind=promp"), tmp_path / "run")
    shutil.rmtree(other)
    shutil.copytree(dataset, other)  # same path, other contents
    with pytest.raises(ValueError, match="trained on other data"):
        train(_cfg(other, "train.epochs=2", "model.mp.kind=promp"), run)


@pytest.mark.parametrize("override, message", [("train.grad_clip=-1", "train.grad_clip must be > 0"),
                                               ("train.grad_clip=0", "train.grad_clip must be > 0"),
                                               ("train.lr=10", r"train.lr must be in \(0, 1\]"),
                                               ("train.threads=-1", "train.threads must be >= 0")])
def test_config_ranges_are_checked(dataset, override, message):
    with pytest.raises(ValueError, match=message):
        _cfg(dataset, override)


def test_a_diverging_run_stops_and_keeps_its_last_good_checkpoint(dataset, tmp_path):
    run = tmp_path / "run"
    train(_cfg(dataset, "train.epochs=1", "model.mp.kind=promp"), run)
    with pytest.raises(DivergedError, match=r"epoch 1, batch \d+: the train loss exploded"):
        train(_cfg(dataset, "train.epochs=6", "model.mp.kind=promp", "train.lr=1.0"), tmp_path / "lr1")
    good = (_with_config(run, "1.0") / "checkpoints" / "last.pt").read_bytes()
    # resumed with a huge step from the good checkpoint
    with pytest.raises(DivergedError, match=r"epoch 2: the valid rmse exploded"):
        train(_cfg(dataset, "train.epochs=6", "model.mp.kind=promp", "train.lr=1.0"), run)
    assert (run / "checkpoints" / "last.pt").read_bytes() == good


def _with_config(run, lr):
    """The run folder with its learning rate edited (config and optimiser state), as if started with it."""
    text = (run / "config.yaml").read_text().replace("lr: 0.001", f"lr: {lr}").replace("epochs: 1", "epochs: 6")
    (run / "config.yaml").write_text(text)
    last = run / "checkpoints" / "last.pt"
    state = torch.load(last, weights_only=False)
    state["optimizer"]["param_groups"][0]["lr"] = float(lr)
    torch.save(state, last)
    return run


def test_a_run_that_fails_during_setup_leaves_nothing(tmp_path, dataset):
    with pytest.raises(ValueError, match="labels"):
        train(_cfg(dataset, "data.labels=[11]"), tmp_path / "run")
    assert not (tmp_path / "run").exists() or not any((tmp_path / "run").iterdir())


def test_replanning_and_noisy_configs_train(dataset, tmp_path):
    for name in ("three_step_digit", "three_step_digit_cnmp", "noisy_digit", "one_digit_cnmp", "one_digit_nn_dmp"):
        cfg = load_il_config(f"configs/il/{name}.yaml", [f"data.path={dataset}", "train.epochs=1",
                                                     "train.batch_size=64", "train.progress=false"])
        rows = read_metrics(train(cfg, tmp_path / name))
        assert len(rows) == 1 and all(map(lambda v: v == v, rows[0].values())), name  # finite, no NaN


def test_evaluate_writes_metrics_and_figures_and_prodmp_replans_continuously(dataset, tmp_path):
    from mpil.il.evaluate import evaluate

    cfg = load_il_config("configs/il/three_step_digit.yaml", [f"data.path={dataset}", "train.epochs=1",
                                                          "train.progress=false"])
    run = train(cfg, tmp_path / "run")
    metrics = evaluate(run, num_samples=4)
    for name in ("metrics.json", "samples.png", "views.png", "replanning.png", "replanning_xy.png"):
        assert (run / "eval" / name).exists()
    assert set(metrics["by_views"]) == {"1", "2", "3"}
    replan = metrics["replanning"]
    assert max(replan["pos_jump_px"]) < 1e-3
    # finite-difference velocities of the executed and the new plan agree to < 1 % of the writing speed
    assert max(replan["vel_jump_px_s"]) < 0.01 * replan["data_speed_px_s"]


@pytest.mark.parametrize("name", ["three_step_digit_promp", "three_step_digit_cnmp", "three_step_digit"])
def test_only_prodmp_replans_from_the_executed_state(name):
    """Each replan aggregates one more (random) view, so the new prediction differs from the executed plan.
    A ProMP or CNMP has no initial-condition terms: it switches to the new prediction, and the jump is exactly
    the gap between the two predictions at the switch. A ProDMP starts from the executed state: no jump."""
    from mpil.il.evaluate import execute_replanning
    from mpil.models.config import build_model

    torch.manual_seed(0)
    model = build_model(load_il_config(f"configs/il/{name}.yaml").model).double().eval()
    times = torch.linspace(0.0, 3.0, 301, dtype=torch.float64)
    model.fit_normalization(times, 10 * torch.randn(16, 1, 2).cumsum(0) + 5 * torch.sin(times)[None, :, None])
    obs = torch.rand(8, 3, 40, 40, dtype=torch.float64)
    with torch.no_grad():
        _, starts, pos_jump, _ = execute_replanning(model, obs, times, [1, 2, 3], [0.0, 0.25, 0.5])
        plans = [model.mean_trajectory(model(obs, (torch.arange(3) < m).expand(8, 3)), times) for m in (1, 2, 3)]
    gaps = torch.stack([(plans[i + 1][:, k] - plans[i][:, k]).norm(dim=-1) for i, k in enumerate(starts[1:])], 1)
    assert gaps.min() > 1e-6  # the predictions do change (px)
    if name == "three_step_digit":
        assert pos_jump.max() < 1e-2 * gaps.min()
    else:
        torch.testing.assert_close(pos_jump, gaps, rtol=1e-6, atol=1e-10)


def test_temporal_correlation_of_an_ar1_process_is_rho_to_the_lag():
    from mpil.il.evaluate import _correlations, _lag_products

    g = torch.Generator().manual_seed(0)
    rho, steps = 0.97, 400
    noise = torch.randn(2000, steps, 2, generator=g, dtype=torch.float64)
    dev = torch.empty_like(noise)
    dev[:, 0] = noise[:, 0]
    for t in range(1, steps):  # stationary AR(1): corr(d_t, d_(t+l)) = rho^l
        dev[:, t] = rho * dev[:, t - 1] + (1 - rho**2) ** 0.5 * noise[:, t]
    lags = [1, 10, 30]
    measured = _correlations(_lag_products(dev, lags))
    assert measured == pytest.approx([rho**lag for lag in lags], abs=0.01)


def test_bench_il_times_epochs_interleaved_the_layer_alone_and_the_time_to_target(dataset, tmp_path, monkeypatch):
    from mpil.bench.il import speed

    steps = math.ceil(len(load_split(_cfg(dataset).data, "train")) / 64)
    monkeypatch.chdir(tmp_path)  # the configs are found from any working directory
    fast = ["train.epochs=2", "train.batch_size=64", "model.mp.kind=promp"]
    first = speed(dataset, tmp_path, epochs=1, rounds=1, target_px=0)
    result = speed(dataset, tmp_path, epochs=1, rounds=2, target_px=1e3, target_overrides=fast)
    times = result["epoch_times"]
    assert times["prodmp_mse"]["epoch_time_s"][0] != first["epoch_times"]["prodmp_mse"]["epoch_time_s"][0]
    assert "time_to_target" not in first and result["threads"] == 1 and len(result["load_avg_start"]) == 3
    for name in ("prodmp_mse", "nn_dmp"):  # one epoch per round, both rounds
        assert len(times[name]["epoch_time_s"]) == len(times[name]["epoch_cpu_s"]) == 2
        assert times[name]["cpu_s"]["min"] <= times[name]["cpu_s"]["median"] <= times[name]["cpu_s"]["max"]
    ratio = times["ratio"]
    assert ratio["of"] == "nn_dmp / prodmp_mse" and len(ratio["per_round_cpu"]) == 2 and ratio["cpu"]["median"] > 0
    assert json.loads((tmp_path / "speed.json").read_text()) == json.loads(json.dumps(result))
    layer = result["layer_ms"]
    assert layer["batch"] == 128 and layer["time_steps"] == 301 and layer["prodmp_mse"] > 0 < layer["nn_dmp"]
    step = result["step_cpu_ms"]
    assert step["batch"] == 64
    for layout in ("contiguous", "channels_last"):
        parts = step[layout]
        assert all(parts[k] >= 0 for k in parts) and parts["encoder_forward"] > 0 < parts["encoder_backward"]
        assert parts["total"] >= max(v for k, v in parts.items() if k != "total")
    hit = result["time_to_target"]  # any model is within 1000 px after its first epoch
    assert hit["reached"] and hit["epoch"] == 1 and hit["iteration"] == steps and hit["epochs"] == 2
    assert 0 < hit["cpu_s"] < hit["cpu_time_s"] and 0 < hit["best_test_rmse"] < 1e3
    with pytest.raises(ValueError, match="rounds"):
        speed(dataset, tmp_path, rounds=0)


def test_a_second_run_into_a_locked_folder_is_refused(dataset, tmp_path):
    from mpil.io import FolderLockedError, lock_dir

    with lock_dir(tmp_path / "run", "train-il"):  # as a first train-il holds it
        with pytest.raises(FolderLockedError, match=r"run is in use by train-il \(pid \d+"):
            train(_cfg(dataset, "train.epochs=1"), tmp_path / "run")
    assert not (tmp_path / "run").exists()


IL_CONFIGS = sorted((Path(__file__).resolve().parents[1] / "configs" / "il").glob("*.yaml"))


@pytest.mark.parametrize("path", IL_CONFIGS, ids=lambda p: p.stem)
def test_every_shipped_il_config_loads(path: Path) -> None:
    load_il_config(path)  # unknown keys and bad values raise, naming the key
