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
    # the per-episode statistics of the digit image against numpy in float64
    import pandas as pd

    rows = pd.concat(pd.read_parquet(f) for f in sorted((out / "meta" / "episodes").glob("*/*.parquet")))
    with open_dataset(src) as ds:
        for _, row in rows.iterrows():
            image = ds.read("images", sources[int(row["episode_index"])])
            pixels = image.astype(np.float64).reshape(-1) / 255
            for stat, value in (("mean", pixels.mean()), ("std", pixels.std()), ("min", pixels.min()),
                                ("max", pixels.max())):
                np.testing.assert_allclose(numbers(row[f"stats/observation.images.digit/{stat}"]).reshape(3),
                                           value, rtol=1e-5, atol=1e-7, err_msg=stat)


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


def test_rename_puts_a_chosen_array_in_a_lerobot_feature(tmp_path: Path) -> None:
    info, eps = robot_episodes()
    write_episodes(tmp_path / "robot", info, eps, {"train": [0, 2], "test": [1]})
    rename = {"obs/box_pos": "action", "obs/joint_pos": "observation.environment_state"}
    lr = load(export_lerobot(tmp_path / "robot", tmp_path / "lr", arrays=["obs/box_pos"], rename=rename,
                             use_videos=False, progress=False))
    assert {"action", "observation.environment_state"} <= set(lr.meta.features)
    assert "observation.state" not in lr.meta.features and "observation.box_pos" not in lr.meta.features
    np.testing.assert_array_equal(lr[3]["action"].numpy(), eps[0][0]["obs/box_pos"][3].astype(np.float32))
    np.testing.assert_array_equal(lr[3]["observation.environment_state"].numpy(), eps[0][0]["obs/joint_pos"][3])
    with pytest.raises(ValueError, match="would both be exported as 'action'"):
        export_lerobot(tmp_path / "robot", tmp_path / "lr2", rename={"obs/box_pos": "action"}, progress=False)
    with pytest.raises(ValueError, match="'obs/nothing' is not an exported per-step array"):
        export_lerobot(tmp_path / "robot", tmp_path / "lr3", rename={"obs/nothing": "action"}, progress=False)


def stored(root: Path) -> dict:
    """What a LeRobot dataset folder holds, file boundaries aside: the data rows (Arrow, with the schema and
    its metadata), the episodes table (pandas), the tasks, info.json and stats.json."""
    import pandas as pd
    import pyarrow as pa
    import pyarrow.parquet as pq

    def rows(pattern: str) -> pa.Table:
        return pa.concat_tables([pq.read_table(f) for f in sorted(root.glob(pattern))])

    return {"data": rows("data/*/*.parquet"), "episodes": rows("meta/episodes/*/*.parquet").to_pandas(),
            "tasks": pd.read_parquet(root / "meta" / "tasks.parquet"),
            "info": json.loads((root / "meta" / "info.json").read_text()),
            "stats": json.loads((root / "meta" / "stats.json").read_text())}


def features_metadata(table) -> dict:
    """The `datasets` features in an Arrow schema's metadata, without the writer's random cache fingerprint."""
    metadata = json.loads(table.schema.metadata[b"huggingface"])
    metadata.pop("fingerprint", None)
    return metadata


def assert_close_tree(a, b, rtol: float, path: str = "") -> None:
    """Nested dicts of numbers (stats.json) equal to `rtol`."""
    if isinstance(a, dict):
        assert set(a) == set(b), path
        for k in a:
            assert_close_tree(a[k], b[k], rtol, f"{path}/{k}")
    else:
        np.testing.assert_allclose(np.asarray(a, dtype=float), np.asarray(b, dtype=float), rtol=rtol, atol=1e-9,
                                   err_msg=path)


def numbers(value) -> np.ndarray:
    """A cell of the episodes table (a number, or nested arrays of them as pandas reads lists) as floats."""
    array = np.asarray(value)
    return np.stack([numbers(v) for v in array]) if array.dtype == object else array.astype(float)


def assert_same_export(a: dict, b: dict, *, same_files: bool, stats_rtol: float) -> None:
    """Two exports hold the same rows, tasks and episodes; per-episode and dataset statistics agree to
    `stats_rtol` (lerobot's statistics are float32: aggregated in another grouping, by episode, at once or by
    shard, they round differently; for an image on every frame lerobot's writer sums 100 copies in float32,
    off by up to 7e-5 in the std, where the table writer's is checked against float64).

    With `same_files` the rows also sit in the same files with the same parquet schema (lerobot's writer's);
    else `b` may have been merged by lerobot's `aggregate_datasets`, which rewrites the rows of a set without
    images through pandas (variable-length lists): they are compared as `LeRobotDataset` reads them, cast to
    the features."""
    if same_files:
        assert features_metadata(a["data"]) == features_metadata(b["data"])
    assert a["data"].equals(b["data"] if same_files else b["data"].cast(a["data"].schema))
    assert a["tasks"].equals(b["tasks"])
    ea, eb = a["episodes"], b["episodes"]
    assert list(ea.columns) == list(eb.columns)
    for column in ea.columns:
        if not same_files and column.startswith(("data/", "meta/episodes/", "videos/")):
            continue
        for x, y in zip(ea[column], eb[column], strict=True):
            if column.startswith("stats/") or column.endswith("_timestamp"):
                np.testing.assert_allclose(numbers(x), numbers(y), rtol=stats_rtol, atol=1e-9, err_msg=column)
            else:
                np.testing.assert_array_equal(np.asarray(x), np.asarray(y), err_msg=column)
    assert_close_tree(a["stats"], b["stats"], stats_rtol)
    assert a["info"] == b["info"]


def assert_same_items(root_a: Path, root_b: Path) -> None:
    """Every item loaded by `LeRobotDataset` (video frames decoded) is the same in both exports."""
    import torch

    a, b = load(root_a), load(root_b)
    assert len(a) == len(b) and a.num_episodes == b.num_episodes
    for t in range(len(a)):
        x, y = a[t], b[t]
        assert set(x) == set(y)
        for key in x:
            if isinstance(x[key], torch.Tensor):
                assert torch.equal(x[key], y[key]), (t, key)
            else:
                assert x[key] == y[key], (t, key)


def test_table_writer_writes_what_lerobots_own_save_episode_writes(tmp_path: Path) -> None:
    """The fast writer against lerobot's own per-frame writer on the same items: the same rows bit for bit
    (numbers, the digit's PNG images, per-step PNG frames), tasks, episodes and per-episode statistics; the
    dataset statistics to float rounding (lerobot aggregates them episode by episode)."""
    digits = build_mnist(tmp_path / "mnist", MnistConfig(per_digit=6, seed=3), progress=False)
    info, eps = robot_episodes()
    write_episodes(tmp_path / "robot", info, eps, {"train": [0, 2], "test": [1]})
    for name, source, options in (("digits", digits, {"max_episodes": 5}), ("robot", tmp_path / "robot", {}),
                                  ("robot-images", tmp_path / "robot", {"use_videos": False})):
        fast = export_lerobot(source, tmp_path / f"{name}-tables", progress=False, **options)
        reference = export_lerobot(source, tmp_path / f"{name}-save_episode", writer="save_episode",
                                   progress=False, **options)
        assert_same_export(stored(fast), stored(reference), same_files=True, stats_rtol=2e-4)
        if name != "robot":  # lossy video: each writer encodes the frames itself (compared with the source above)
            assert_same_items(fast, reference)
    with pytest.raises(ValueError, match="writer must be one of tables, save_episode"):
        export_lerobot(digits, tmp_path / "x", writer="frames", progress=False)
    with pytest.raises(ValueError, match="writer 'save_episode' .* runs in one process"):
        export_lerobot(digits, tmp_path / "x", writer="save_episode", workers=2, progress=False)


def test_two_workers_export_what_one_writes(tmp_path: Path) -> None:
    """Two worker processes, each writing a contiguous range of the episodes, merged by lerobot's
    `aggregate_datasets`: the same rows, tasks, episodes and decoded frames (video included) as one process,
    the statistics to float rounding. Image features are refused (lerobot's merge rewrites them frame by
    frame, slower than one process exports them)."""
    info, eps = robot_episodes()
    write_episodes(tmp_path / "robot", info, eps, {"train": [0, 2], "test": [1]})
    one = export_lerobot(tmp_path / "robot", tmp_path / "one", progress=False)
    two = export_lerobot(tmp_path / "robot", tmp_path / "two", workers=2, progress=False)
    assert_same_export(stored(one), stored(two), same_files=False, stats_rtol=1e-6)
    assert_same_items(one, two)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["one", "robot", "two"]  # no parts or temporaries left
    with pytest.raises(ValueError, match=r"--workers 2: .* image features \(observation.images.front\)"):
        export_lerobot(tmp_path / "robot", tmp_path / "x", workers=2, use_videos=False, progress=False)
    with pytest.raises(ValueError, match="workers must be an integer >= 1"):
        export_lerobot(tmp_path / "robot", tmp_path / "x", workers=0, progress=False)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["one", "robot", "two"]
