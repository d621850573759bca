"""IL on robot demo episodes: segments cut from the stored episodes, and a short training run that learns."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from mpil.builders.robot_demos import build_robot_demos
from mpil.data import open_dataset
from mpil.il.config import load_il_config
from mpil.il.data import load_split
from mpil.il.train import load_run, train


@pytest.fixture(scope="module")
def push_set(tmp_path_factory):
    out = tmp_path_factory.mktemp("push")
    return build_robot_demos("box_push", out, num_demos=10, seed=3, workers=1, progress=False)


def _cfg(path, *extra):
    return load_il_config("configs/il/box_push.yaml", [f"data.path={path}", "train.progress=false",
                                                      "train.batch_size=256", *extra])


def test_segments_are_cut_from_the_stored_episodes(push_set):
    cfg = _cfg(push_set, "data.segment_stride=7")
    segments = load_split(cfg.data, "train")
    arrays, times = segments.arrays, segments.times
    assert times.shape == (26,) and float(times[-1]) == pytest.approx(0.5)
    with open_dataset(push_set) as ds:
        episodes = ds.split("train")
        steps, _ = ds.episode(int(episodes[0]), None)
    n = len(steps["operator/command"])
    first = arrays["episode"] == int(episodes[0])
    assert int(first.sum()) == len(range(0, n - 1, 7))
    rows = torch.nonzero(first).flatten()
    for j, b in zip(rows.tolist(), range(0, n - 1, 7)):
        np.testing.assert_allclose(arrays["state_pos"][j], steps["operator/command"][b], rtol=1e-6)
        np.testing.assert_allclose(arrays["state_vel"][j], steps["operator/command_vel"][b], rtol=1e-6, atol=1e-7)
        future = steps["operator/command"][b:b + 26]
        future = np.concatenate([future, np.repeat(future[-1:], 26 - len(future), 0)])  # held after the end
        np.testing.assert_allclose(arrays["trajectories"][j], future, rtol=1e-6)
        obs = np.concatenate([steps[k] for k in ("obs/box_pos", "obs/box_quat", "obs/ee_pos", "obs/ee_vel")], -1)
        for m, row in enumerate(range(b - 4, b + 1)):
            assert bool(arrays["mask"][j, m]) == (row >= 0)
            if row >= 0:
                np.testing.assert_allclose(arrays["obs"][j, m, :-1], obs[row], rtol=1e-6)
                assert float(arrays["obs"][j, m, -1]) == pytest.approx((row - b) * 0.02)


def test_a_short_run_on_demo_segments_lowers_the_validation_loss(push_set, tmp_path):
    run = train(_cfg(push_set, "train.epochs=6", "data.segment_stride=2"), tmp_path / "run")
    rows = [json.loads(line) for line in (run / "metrics.jsonl").read_text().splitlines()]
    assert rows[-1]["valid_loss"] < rows[0]["valid_loss"] - 1.0
    assert rows[-1]["valid_rmse"] < rows[0]["valid_rmse"]
    cfg, model, ckpt = load_run(run, "last")
    assert ckpt["obs_shape"] == [3 + 4 + 3 + 3 + 1] and model.needs_state  # box pose, tip pos and vel, stamp


def test_config_keys_missing_from_the_dataset_are_named(push_set):
    with pytest.raises(ValueError, match="'obs/box_vel' is not an array of"):
        load_split(_cfg(push_set, "data.observation_keys=[obs/box_vel]").data, "train")
