"""LeRobot v3.0 export, checked by loading it back with the real `LeRobotDataset` offline."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest

from mpil.builders.digits import MnistConfig
from mpil.builders.mnist import build_mnist
from mpil.data import ArraySpec, DatasetInfo, open_dataset, write_episodes
from mpil.data.lerobot_export import export_lerobot

os.environ["HF_HUB_OFFLINE"] = "1"  # a broken export must fail here, not turn into a Hub download


@pytest.fixture(autouse=True)
def _isolated_lerobot_home(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("HF_LEROBOT_HOME", str(tmp_path / "lerobot-home"))
    monkeypatch.setenv("HF_HUB_OFFLINE", "1")


def load(root: Path):
    from lerobot.datasets import LeRobotDataset

    return LeRobotDataset("local/test", root=root, video_backend="pyav")


def test_digits_round_trip_frame_for_frame(tmp_path: Path) -> None:
    src = build_mnist(tmp_path / "mnist", MnistConfig(per_digit=6, seed=5), progress=False)
    out = export_lerobot(src, tmp_path / "lerobot", max_episodes=4, progress=False)
    lr = load(out)
    assert lr.num_episodes == 4 and len(lr) == 4 * 301
    assert lr.meta.fps == 100
    assert lr.meta.features["observation.state"]["names"] == ["x", "y"]
    assert lr.meta.features["observation.images.digit"]["dtype"] == "image"
    with open_dataset(src) as ds:
        split_of = {int(i): name for name in ds.info.splits for i in ds.split(name)}
        # episodes come split by split, so item i of the store is the episode whose source_index is i
        sources = [int(lr[e * 301]["episode.source_index"]) for e in range(4)]
        assert sorted(sources) == [0, 1, 2, 3]
        assert [split_of[i] for i in sources] == sorted((split_of[i] for i in sources), key=ds.info.splits.index)
        for lerobot_episode, episode in enumerate(sources):
            traj = ds.read("trajectories", episode)
            image = ds.read("images", episode)
            noisy = ds.read("noisy_images", episode)
            for t in (0, 1, 150, 299, 300):
                item = lr[lerobot_episode * 301 + t]
                assert int(item["episode_index"]) == lerobot_episode and int(item["frame_index"]) == t
                assert float(item["timestamp"]) == pytest.approx(t / 100, abs=1e-6)
                np.testing.assert_array_equal(item["observation.state"].numpy(), traj[t])
                np.testing.assert_array_equal(item["action"].numpy(), traj[min(t + 1, 300)])
                frame = np.round(item["observation.images.digit"].numpy() * 255)
                np.testing.assert_array_equal(frame, np.stack([image] * 3))
                np.testing.assert_array_equal(np.round(item["observation.images.noisy_2"][0].numpy() * 255), noisy[2])
                assert item["task"] == f"write the digit {episode}"
                assert int(item["episode.labels"]) == episode
                np.testing.assert_array_equal(item["episode.prodmp_params"].numpy(), ds.read("prodmp_params", episode))
                assert item["episode.split"] == split_of[episode]
                assert int(item["episode.source_index"]) == episode
    assert not (tmp_path / "lerobot" / "images").exists()
    assert lr.meta.stats["observation.state"]["mean"].shape == (2,)


def test_selected_arrays_only(tmp_path: Path) -> None:
    src = build_mnist(tmp_path / "mnist", MnistConfig(per_digit=6), progress=False)
    lr = load(export_lerobot(src, tmp_path / "lr", max_episodes=2, arrays=["images"], progress=False))
    names = set(lr.meta.features)
    assert {"observation.state", "action", "observation.images.digit", "episode.labels"} <= names
    assert not any("noisy" in n or "prodmp" in n for n in names)
    assert lr[301]["task"] == f"write the digit {int(lr[301]['episode.source_index'])}"  # labels come along
    with pytest.raises(ValueError, match="--arrays: no array 'imgs'"):
        export_lerobot(src, tmp_path / "lr2", arrays=["imgs"], progress=False)


def robot_episodes() -> tuple[DatasetInfo, list]:
    info = DatasetInfo(
        builder="robot", builder_version=1, layout="episodes", seed=0, params={}, splits=("train", "test"),
        arrays=(ArraySpec("obs/joint_pos", "float32", (3,), "rad", "joints", role="state", names=("a", "b", "c")),
                ArraySpec("obs/box_pos", "float64", (2,), "m", "box"),
                ArraySpec("next_obs/joint_pos", "float32", (3,), "rad", "joints after the step", after_step=True),
                ArraySpec("next_obs/box_pos", "float64", (2,), "m", "box after the step", after_step=True),
                ArraySpec("obs/front", "uint8", (32, 48, 3), "intensity", "camera", role="image", camera="front"),
                ArraySpec("actions", "float32", (3,), "rad", "joint targets", role="action"),
                ArraySpec("rewards", "float32", (), "1", "reward", role="reward", after_step=True),
                ArraySpec("dones", "bool", (), "1", "episode end", role="done", after_step=True),
                ArraySpec("success", "bool", (), "1", "success after the step", after_step=True),
                ArraySpec("info/held", "bool", (), "1", "held after the step", after_step=True)),
        fps=50.0, task="push the box", license="CC0-1.0", attribution="tests", created="2026-01-01T00:00:00+00:00")
    rng = np.random.default_rng(0)
    eps = []
    yy, xx = np.mgrid[0:32, 0:48]
    for i, length in enumerate((12, 9, 15)):
        # smooth moving patterns (video is lossy); each frame differs clearly from the next
        frames = np.stack([np.stack([128 + 100 * np.sin(xx / 6 + t), 128 + 100 * np.cos(yy / 5 - t + i),
                                     np.full(xx.shape, 60.0 * i)], -1) for t in range(length)]).astype(np.uint8)
        dones = np.zeros(length, bool)
        dones[-1] = True
        joints, box = rng.normal(size=(length + 1, 3)).astype(np.float32), rng.normal(size=(length + 1, 2))
        eps.append(({"obs/joint_pos": joints[:-1], "obs/box_pos": box[:-1], "next_obs/joint_pos": joints[1:],
                     "next_obs/box_pos": box[1:], "obs/front": frames,
                     "actions": rng.normal(size=(length, 3)).astype(np.float32),
                     "rewards": rng.normal(size=length).astype(np.float32), "dones": dones,
                     "success": dones & (i != 1), "info/held": rng.random(length) < 0.5},
                    {"seed": 10 + i, "success": bool(i != 1), "shift_m": 0.2 + i}))
    return info, eps


def test_robot_episodes_with_a_video_camera(tmp_path: Path) -> None:
    """Splits {train: [0, 2], test: [1]} are not ranges: the export numbers the episodes 0, 2, 1 and records
    train 0:2, test 2:3 in meta/info.json; post-step arrays come out as LeRobot's next.*."""
    info, eps = robot_episodes()
    write_episodes(tmp_path / "robot", info, eps, {"train": [0, 2], "test": [1]})
    out = export_lerobot(tmp_path / "robot", tmp_path / "lr", progress=False)
    lr = load(out)
    assert lr.num_episodes == 3 and len(lr) == 12 + 9 + 15
    assert lr.meta.info.splits == {"train": "0:2", "test": "2:3"}
    assert json.loads((out / "meta" / "info.json").read_text())["splits"] == {"train": "0:2", "test": "2:3"}
    assert lr.meta.features["observation.images.front"]["dtype"] == "video"
    assert lr.meta.video_keys == ["observation.images.front"]
    assert lr.meta.features["observation.box_pos"]["dtype"] == "float64"
    after = {"next.observation.joint_pos", "next.observation.box_pos", "next.reward", "next.done", "next.success",
             "next.held"}
    assert after <= set(lr.meta.features)
    assert {n for n in lr.meta.features if n.startswith("observation.")} == {
        "observation.state", "observation.box_pos", "observation.images.front"}  # nothing from after the step
    start = 0
    for episode, source in enumerate((0, 2, 1)):
        steps, attrs = eps[source]
        for t in range(len(steps["actions"])):
            item = lr[start + t]
            assert int(item["episode_index"]) == episode and int(item["episode.source_index"]) == source
            np.testing.assert_array_equal(item["observation.state"].numpy(), steps["obs/joint_pos"][t])
            # stored as float64; lerobot's reader hands out float32 tensors
            expected = steps["obs/box_pos"][t].astype(np.float32)
            np.testing.assert_array_equal(item["observation.box_pos"].numpy(), expected)
            np.testing.assert_array_equal(item["next.observation.joint_pos"].numpy(), steps["next_obs/joint_pos"][t])
            np.testing.assert_array_equal(item["next.observation.box_pos"].numpy(),
                                          steps["next_obs/box_pos"][t].astype(np.float32))
            np.testing.assert_array_equal(item["action"].numpy(), steps["actions"][t])
            assert float(item["next.reward"]) == steps["rewards"][t]
            assert bool(item["next.done"]) == steps["dones"][t]
            assert bool(item["next.success"]) == steps["success"][t]
            assert bool(item["next.held"]) == steps["info/held"][t]
            assert bool(item["episode.success"]) == attrs["success"]
            assert int(item["episode.seed"]) == attrs["seed"]
            assert item["episode.split"] == ("test" if source == 1 else "train")
            frame = item["observation.images.front"].permute(1, 2, 0).numpy() * 255
            error = np.abs(frame - steps["obs/front"][t]).mean()
            wrong = np.abs(frame - steps["obs/front"][(t + 1) % len(steps["actions"])]).mean()
            assert error < 6 and wrong > 2 * error  # lossy video, but the right frame
        start += len(steps["actions"])
    # one split through LeRobot's own episode selection: the test range holds store episode 1
    from lerobot.datasets import LeRobotDataset

    begin, end = map(int, lr.meta.info.splits["test"].split(":"))
    test = LeRobotDataset("local/test", root=out, episodes=list(range(begin, end)), video_backend="pyav")
    assert len(test) == 9 and {int(test[t]["episode.source_index"]) for t in range(9)} == {1}
    np.testing.assert_array_equal(test[4]["observation.state"].numpy(), eps[1][0]["obs/joint_pos"][4])


def test_two_arrays_for_one_feature_are_refused(tmp_path: Path) -> None:
    info, eps = robot_episodes()
    clash = ArraySpec("info/success", "bool", (), "1", "a second success flag", after_step=True)
    info = DatasetInfo(**{**info.__dict__, "arrays": (*info.arrays, clash)})
    eps = [({**steps, "info/success": steps["success"]}, attrs) for steps, attrs in eps]
    write_episodes(tmp_path / "robot", info, eps, {"train": [0, 2], "test": [1]})
    with pytest.raises(ValueError, match="arrays 'success' and 'info/success' would both be exported as "
                                         "'next.success'"):
        export_lerobot(tmp_path / "robot", tmp_path / "lr", progress=False)


def test_export_refuses_an_existing_folder_and_leaves_no_partial_output(tmp_path: Path) -> None:
    info, eps = robot_episodes()
    write_episodes(tmp_path / "robot", info, eps, {"train": [0, 2], "test": [1]})
    (tmp_path / "taken").mkdir()
    with pytest.raises(ValueError, match="exists; LeRobot export needs a new folder"):
        export_lerobot(tmp_path / "robot", tmp_path / "taken", progress=False)
    with pytest.raises(ValueError, match="LeRobot needs an integer fps"):
        bad = DatasetInfo(**{**info.__dict__, "fps": 12.5})
        write_episodes(tmp_path / "bad", bad, eps, {"train": [0, 2], "test": [1]})
        export_lerobot(tmp_path / "bad", tmp_path / "out", progress=False)
    eps[2][1]["operator"] = "late attribute"  # fails on the last episode, after two were written
    write_episodes(tmp_path / "uneven", info, eps, {"train": [0, 2], "test": [1]})
    with pytest.raises(ValueError, match="episode 2 has attribute 'operator' that episode 0 lacks"):
        export_lerobot(tmp_path / "uneven", tmp_path / "out", progress=False)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad", "robot", "taken", "uneven"]
