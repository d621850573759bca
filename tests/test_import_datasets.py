"""`mpil import lerobot` and `mpil import robomimic`: datasets written by lerobot's own API and by h5py to
robomimic's schema, compared with the synthetic arrays they were written from; the mpil -> LeRobot -> mpil
round trip; one clear line for each kind of bad input."""

from __future__ import annotations

import importlib.util
import json
from collections.abc import Callable
from pathlib import Path

import h5py
import numpy as np
import pytest
from test_lerobot_export import robot_episodes

from cli.main import main
from mpil.data import open_dataset, write_episodes
from mpil.data.lerobot_export import export_lerobot, load_lerobot
from mpil.data.lerobot_import import CONVERTER, array_name, import_lerobot
from mpil.data.robomimic_import import import_robomimic

FPS = 10
LENGTHS = (5, 7, 4)
TASKS = ("push the cup left", "push the cup right", "push the cup left")


@pytest.fixture(autouse=True)
def _offline_lerobot(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("HF_LEROBOT_HOME", str(tmp_path / "lerobot-home"))
    monkeypatch.setenv("HF_HUB_OFFLINE", "1")  # a broken dataset must fail here, not turn into a Hub download


def motions(camera: tuple[int, int] = (8, 10)) -> list[dict[str, np.ndarray]]:
    """Synthetic episodes: a 3-D state on circles, its velocity as the 2-D action, a reward, the end flag, a
    smooth moving RGB pattern per frame and a per-episode seed."""
    h, w = camera
    yy, xx = np.mgrid[0:h, 0:w]
    episodes = []
    for e, length in enumerate(LENGTHS):
        t = np.arange(length) / FPS
        state = np.stack([np.cos(t + e), np.sin(t + e), 0.1 * t * (e + 1)], -1).astype(np.float32)
        frames = np.stack([np.stack([128 + 100 * np.sin(xx / 6 + k), 128 + 100 * np.cos(yy / 5 - k + e),
                                     np.full(xx.shape, 60.0 * e)], -1) for k in range(length)]).astype(np.uint8)
        episodes.append({"state": state, "action": np.stack([-np.sin(t + e), np.cos(t + e)], -1).astype(np.float32),
                         "reward": (-np.linalg.norm(state[:, :2] - 1, axis=1)).astype(np.float32),
                         "done": np.arange(length) == length - 1, "frames": frames,
                         "seed": np.full(length, 100 + e, np.int64)})
    return episodes


def write_lerobot(root: Path, episodes: list[dict[str, np.ndarray]], camera: str = "image",
                  extra: dict | None = None, task: Callable[[int, int], str] = lambda e, t: TASKS[e]) -> Path:
    """A LeRobot v3.0 dataset written by lerobot's own create / add_frame / save_episode / finalize; `task`
    gives frame t of episode e its task."""
    from lerobot.datasets import LeRobotDataset

    h, w = episodes[0]["frames"].shape[1:3]
    features = {"observation.state": {"dtype": "float32", "shape": (3,), "names": ["x", "y", "z"]},
                "action": {"dtype": "float32", "shape": (2,), "names": ["vx", "vy"]},
                "next.reward": {"dtype": "float32", "shape": (1,), "names": None},
                "next.done": {"dtype": "bool", "shape": (1,), "names": None},
                "observation.images.wrist": {"dtype": camera, "shape": (h, w, 3),
                                             "names": ["height", "width", "channels"]},
                "episode.seed": {"dtype": "int64", "shape": (1,), "names": None}, **(extra or {})}
    ds = LeRobotDataset.create("local/synthetic", fps=FPS, features=features, root=root,
                               use_videos=camera == "video")
    for e, ep in enumerate(episodes):
        for t in range(len(ep["state"])):
            frame = {"observation.state": ep["state"][t], "action": ep["action"][t],
                     "next.reward": ep["reward"][t:t + 1], "next.done": ep["done"][t:t + 1],
                     "observation.images.wrist": ep["frames"][t], "episode.seed": ep["seed"][t:t + 1],
                     "task": task(e, t)}
            frame.update({k: ep[k.removeprefix("episode.")][t:t + 1] for k in (extra or {})})
            ds.add_frame(frame)
        ds.save_episode()
    ds.finalize()
    return root


def test_a_dataset_written_by_lerobot_imports_exactly(tmp_path: Path) -> None:
    episodes = motions()
    root = write_lerobot(tmp_path / "lr", episodes)
    (root / "README.md").write_text("---\nlicense: apache-2.0\ntags:\n- LeRobot\n---\n# a card\n")  # as the Hub's
    path = import_lerobot(root, tmp_path / "store", progress=False)
    with open_dataset(path, verify=True) as ds:  # every checksum written and matching
        info = ds.info
        assert info.license == "apache-2.0"
        assert len(ds) == 3 and info.fps == FPS and info.layout == "episodes" and info.builder == "lerobot"
        assert info.splits == ("train",) and ds.split("train").tolist() == [0, 1, 2]  # lerobot's {"train": "0:3"}
        assert [s.name for s in info.arrays] == ["obs/state", "actions", "rewards", "dones", "obs/wrist_image"]
        roles = {s.name: (s.role, s.after_step) for s in info.arrays}
        assert roles == {"obs/state": ("state", False), "actions": ("action", False), "rewards": ("reward", True),
                         "dones": ("done", True), "obs/wrist_image": ("image", False)}
        assert info.spec("obs/state").names == ("x", "y", "z") and info.spec("obs/wrist_image").camera == "wrist"
        assert info.extra["lerobot"]["features"]["@seed"] == "episode.seed"
        for e, ep in enumerate(episodes):
            steps, attrs = ds.episode(e)
            assert len(steps["obs/state"]) == LENGTHS[e]
            np.testing.assert_array_equal(steps["obs/state"], ep["state"])
            np.testing.assert_array_equal(steps["actions"], ep["action"])
            np.testing.assert_array_equal(steps["rewards"], ep["reward"])
            np.testing.assert_array_equal(steps["dones"], ep["done"])
            np.testing.assert_array_equal(steps["obs/wrist_image"], ep["frames"])  # PNG: lossless
            assert attrs["task"] == TASKS[e] and attrs["seed"] == 100 + e
        assert info.task.format(**ds.episode(1, [])[1]) == TASKS[1]


def test_splits_given_at_import_and_several_tasks_in_an_episode(tmp_path: Path,
                                                               capsys: pytest.CaptureFixture[str]) -> None:
    root = write_lerobot(tmp_path / "lr", motions(), task=lambda e, t: "reach the cup" if e == 1 and t < 3
                         else TASKS[e])
    path = import_lerobot(root, tmp_path / "store", splits={"train": "0:2", "valid": "2:3"}, progress=False)
    with open_dataset(path) as ds:
        assert ds.info.splits == ("train", "valid")
        assert ds.split("train").tolist() == [0, 1] and ds.split("valid").tolist() == [2]
        tasks = ds.info.extra["lerobot"]["tasks"]
        for e in range(3):
            steps, attrs = ds.episode(e, ["task_index"])
            frame_tasks = [tasks[i] for i in steps["task_index"]]
            assert frame_tasks == ["reach the cup" if e == 1 and t < 3 else TASKS[e] for t in range(LENGTHS[e])]
            assert attrs["task"] == frame_tasks[0]
    capsys.readouterr()
    assert main(["import", "lerobot", str(root), "--out", str(tmp_path / "s"), "--splits", "train=0:9",
                 "--quiet"]) == 1
    assert "split 'train' is '0:9' in --splits, not an episode range start:end within 0:3" in capsys.readouterr().err


def test_feature_names_map_to_store_names() -> None:
    expected = {"observation.state": "obs/state", "action": "actions", "next.reward": "rewards",
                "next.done": "dones", "next.success": "success", "observation.images.cam-high": "obs/cam_high_image",
                "observation.environment_state": "obs/environment_state",
                "observation.operator.command": "operator/command", "observation.a.b.c": "a/b_c",
                "next.observation.box_pos": "next_obs/box_pos", "next.truncated": "info/truncated",
                "action.gripper": "action/gripper", "3d.points": "_3d/points", "velocity": "velocity"}
    assert {feature: array_name(feature) for feature in expected} == expected


def test_a_video_camera_decodes_to_the_right_frames(tmp_path: Path) -> None:
    episodes = motions(camera=(32, 48))
    root = write_lerobot(tmp_path / "lr", episodes, camera="video")
    lr = load_lerobot(root)  # lerobot's own reader, frame by frame
    with open_dataset(import_lerobot(root, tmp_path / "store", progress=False)) as ds:
        assert ds.info.spec("obs/wrist_image").shape == (32, 48, 3)
        start = 0
        for e, ep in enumerate(episodes):
            frames = ds.episode(e, ["obs/wrist_image"])[0]["obs/wrist_image"].astype(float)
            for t in range(LENGTHS[e]):
                read = np.round(lr[start + t]["observation.images.wrist"].permute(1, 2, 0).numpy() * 255)
                np.testing.assert_array_equal(frames[t], read)
                error = np.abs(frames[t] - ep["frames"][t]).mean()
                wrong = np.abs(frames[t] - ep["frames"][(t + 1) % LENGTHS[e]]).mean()
                assert error < 6 and wrong > 2 * error  # lossy video, but the right frame
            start += LENGTHS[e]


def test_mpil_to_lerobot_to_mpil_is_exact(tmp_path: Path) -> None:
    """The export's features come back under the store's names (the state array, exported as
    observation.state, as obs/state; cameras as obs/<camera>_image), with the same values, lengths, fps, tasks,
    splits and episode facts; exporting the import gives the same LeRobot features and frames."""
    info, eps = robot_episodes()
    write_episodes(tmp_path / "robot", info, eps, {"train": [0, 2], "test": [1]})
    lr = export_lerobot(tmp_path / "robot", tmp_path / "lr", use_videos=False, progress=False)
    with open_dataset(import_lerobot(lr, tmp_path / "back", progress=False)) as ds:
        assert ds.info.fps == info.fps and len(ds) == 3
        sources = [int(ds.episode(e, [])[1]["source_index"]) for e in range(3)]
        assert sources == [0, 2, 1]  # the export numbers the episodes split by split
        assert ds.split("train").tolist() == [0, 1] and ds.split("test").tolist() == [2]
        rename = {"obs/front": "obs/front_image", "obs/joint_pos": "obs/state"}
        assert sorted(s.name for s in ds.info.arrays) == sorted(rename.get(s.name, s.name) for s in info.arrays)
        for spec in info.arrays:
            back = ds.info.spec(rename.get(spec.name, spec.name))
            assert (back.dtype, back.shape, back.role, back.after_step) == (spec.dtype, spec.shape, spec.role,
                                                                           spec.after_step)
        assert ds.info.spec("obs/state").names == ("a", "b", "c")
        for e, source in enumerate(sources):
            steps, attrs = ds.episode(e)
            original, facts = eps[source]
            assert {k: len(v) for k, v in steps.items()} == {rename.get(k, k): len(v) for k, v in original.items()}
            for name, values in original.items():
                np.testing.assert_array_equal(steps[rename.get(name, name)], values, err_msg=name)
            assert attrs["task"] == "push the box"
            assert {k: attrs[k] for k in facts} == facts
            assert attrs["split"] == ("test" if source == 1 else "train")
        exported = set(json.loads((lr / "meta" / "info.json").read_text())["features"])
        assert set(ds.info.extra["lerobot"]["features"].values()) | {
            "timestamp", "frame_index", "episode_index", "index", "task_index"} == exported
    again = export_lerobot(tmp_path / "back", tmp_path / "lr2", use_videos=False, progress=False)
    first, second = load_lerobot(lr), load_lerobot(again)
    assert set(second.meta.features) == set(first.meta.features) | {"episode.task"}  # the import's task attribute
    assert len(first) == len(second)
    for i in (0, 5, len(first) - 1):
        a, b = first[i], second[i]
        for key in first.meta.features:
            if key.startswith("observation.") or key.startswith("next.") or key == "action":
                np.testing.assert_array_equal(np.asarray(a[key]), np.asarray(b[key]), err_msg=key)
        assert a["task"] == b["task"]


def test_imported_demos_train_as_the_originals(tmp_path: Path) -> None:
    """The IL loader (what `mpil train-il` reads) cuts the same segments from the imported store as from the
    original: the train split's episodes keep their order."""
    from mpil.il.config import DataConfig
    from mpil.il.data import load_split

    info, eps = robot_episodes()
    write_episodes(tmp_path / "robot", info, eps, {"train": [0, 2], "test": [1]})
    export_lerobot(tmp_path / "robot", tmp_path / "lr", use_videos=False, progress=False)
    import_lerobot(tmp_path / "lr", tmp_path / "back", progress=False)
    config = {"target": ["actions"], "horizon_steps": 4, "history_steps": 2}
    original = load_split(DataConfig(path=str(tmp_path / "robot"), observation_keys=["obs/box_pos", "obs/joint_pos"],
                                     **config), "train")
    back = load_split(DataConfig(path=str(tmp_path / "back"), observation_keys=["obs/box_pos", "obs/state"], **config),
                      "train")
    for key in ("obs", "mask", "state_pos", "state_vel", "trajectories"):
        np.testing.assert_array_equal(back.arrays[key].numpy(), original.arrays[key].numpy(), err_msg=key)


def test_lerobot_bad_input_is_one_clear_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    root = write_lerobot(tmp_path / "lr", motions())
    capsys.readouterr()  # lerobot's writer draws progress bars
    assert main(["import", "lerobot", str(root), "--out", str(tmp_path / "s"), "--state", "observation.joints",
                 "--quiet"]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1
    assert ("no LeRobot feature 'observation.joints' (--state); its features: observation.state, action, "
            "next.reward, next.done, observation.images.wrist, episode.seed") in err
    with pytest.raises(ValueError, match=r"no LeRobot feature 'act' \(--action\)"):
        import_lerobot(root, tmp_path / "s", action="act", progress=False)
    assert not (tmp_path / "s").exists()

    old = tmp_path / "old" / "meta"
    old.mkdir(parents=True)
    (old / "info.json").write_text(json.dumps({"codebase_version": "v2.1", "fps": 30, "features": {}}))
    with pytest.raises(ValueError, match=f"a LeRobot v2.1 dataset; mpil imports v3.0; convert it with lerobot's "
                                         f"converter: {CONVERTER} --repo-id=local/old"):
        import_lerobot(tmp_path / "old", tmp_path / "s", progress=False)
    assert importlib.util.find_spec(CONVERTER.split()[-1]) is not None  # the module the message names exists
    with pytest.raises(ValueError, match="not a LeRobot dataset"):
        import_lerobot(tmp_path / "nowhere", tmp_path / "s", progress=False)


def test_lerobot_import_refuses_an_existing_dataset_and_leaves_nothing_on_failure(tmp_path: Path) -> None:
    root = write_lerobot(tmp_path / "lr", motions())
    first = import_lerobot(root, tmp_path / "store", progress=False)
    before = first.read_bytes()
    with pytest.raises(ValueError, match="already holds a dataset .dataset.h5.; pass --force to replace it"):
        import_lerobot(root, tmp_path / "store", progress=False)
    assert first.read_bytes() == before
    assert import_lerobot(root, tmp_path / "store", force=True, progress=False) == first
    # an episode.* fact that changes within episode 1: found after episode 0 was written
    episodes = motions()
    episodes[1]["gripper"] = np.arange(LENGTHS[1], dtype=np.float32)
    for e in (0, 2):
        episodes[e]["gripper"] = np.zeros(LENGTHS[e], np.float32)
    bad = write_lerobot(tmp_path / "bad", episodes,
                        extra={"episode.gripper": {"dtype": "float32", "shape": (1,), "names": None}})
    with pytest.raises(ValueError, match="episode 1: feature 'episode.gripper' changes within the episode"):
        import_lerobot(bad, tmp_path / "new", progress=False)
    assert not (tmp_path / "new").exists() and not list(tmp_path.glob(".new*"))


# -- robomimic ----------------------------------------------------------------------------------------------------
def write_robomimic(path: Path, demos: dict[str, int], masks: dict[str, list[str]], drop: tuple[str, ...] = (),
                    env_kwargs: dict | None = None) -> dict[str, dict[str, np.ndarray]]:
    """A file in robomimic's schema written with h5py; the arrays of every demo by name."""
    rng = np.random.default_rng(3)
    written = {}
    with h5py.File(path, "w") as f:
        data = f.create_group("data")
        data.attrs["env_args"] = json.dumps({"env_name": "Lift", "env_type": 1,
                                             "env_kwargs": {"control_freq": 20} if env_kwargs is None else env_kwargs})
        data.attrs["total"] = sum(demos.values())
        for name, n in demos.items():
            eef = np.cumsum(rng.normal(scale=0.01, size=(n + 1, 3)), axis=0)
            images = rng.integers(0, 256, size=(n + 1, 6, 8, 3), dtype=np.uint8)
            arrays = {"actions": rng.uniform(-1, 1, size=(n, 7)), "rewards": (np.arange(n) == n - 1).astype(float),
                      "dones": (np.arange(n) == n - 1).astype(np.int64), "states": rng.normal(size=(n, 10)),
                      "obs/robot0_eef_pos": eef[:-1], "obs/agentview_image": images[:-1],
                      "next_obs/robot0_eef_pos": eef[1:], "next_obs/agentview_image": images[1:]}
            demo = data.create_group(name)
            demo.attrs["num_samples"] = n
            demo.attrs["model_file"] = f"<mujoco model='{name}'/>"
            for key, value in arrays.items():
                if key not in drop:
                    demo.create_dataset(key, data=value)
            written[name] = arrays
        for key, names in masks.items():
            f.create_dataset(f"mask/{key}", data=np.array([n.encode() for n in names], dtype="S"))
    return written


def test_a_robomimic_file_imports_exactly(tmp_path: Path) -> None:
    demos = {"demo_2": 6, "demo_10": 4, "demo_1": 5}  # numbered, not written, in order
    written = write_robomimic(tmp_path / "lift.hdf5", demos, {"train": ["demo_1", "demo_10"], "valid": ["demo_2"],
                                                              "20_percent": ["demo_1"]})
    with open_dataset(import_robomimic(tmp_path / "lift.hdf5", tmp_path / "store", progress=False),
                      verify=True) as ds:
        info = ds.info
        assert info.fps == 20 and info.task == "Lift" and info.builder == "robomimic"
        assert info.splits == ("train", "valid")
        order = ["demo_1", "demo_2", "demo_10"]
        assert ds.split("train").tolist() == [0, 2] and ds.split("valid").tolist() == [1]
        assert info.extra["robomimic"]["filter_keys"] == {"20_percent": [0]}
        assert info.extra["robomimic"]["env_args"]["env_name"] == "Lift"
        roles = {s.name: s.role for s in info.arrays if s.role}
        assert roles == {"actions": "action", "rewards": "reward", "dones": "done", "states": "state",
                         "obs/agentview_image": "image"}
        assert info.spec("obs/agentview_image").camera == "agentview"
        assert info.spec("next_obs/robot0_eef_pos").after_step and not info.spec("obs/robot0_eef_pos").after_step
        for e, name in enumerate(order):
            steps, attrs = ds.episode(e)
            assert set(steps) == set(written[name])
            for key, values in written[name].items():
                np.testing.assert_array_equal(steps[key], values, err_msg=f"{name}/{key}")
                assert steps[key].dtype == values.dtype
            assert attrs["source_demo"] == name and attrs["model_file"] == f"<mujoco model='{name}'/>"
    # and it goes on to LeRobot like any mpil dataset (states as observation.state, the camera as images; the
    # after-step frames left out: a flat uint8 vector of 144 pixels gets no statistics from lerobot)
    lr = load_lerobot(export_lerobot(tmp_path / "store", tmp_path / "lr", use_videos=False, progress=False,
                                     arrays=["obs/agentview_image", "obs/robot0_eef_pos", "actions"]))
    assert lr.num_episodes == 3 and lr.meta.fps == 20 and "observation.images.agentview" in lr.meta.features


def test_robomimic_bad_input_is_one_clear_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    write_robomimic(tmp_path / "broken.hdf5", {"demo_0": 4, "demo_1": 3}, {}, drop=("rewards", "dones"))
    assert main(["import", "robomimic", str(tmp_path / "broken.hdf5"), "--out", str(tmp_path / "s"), "--quiet"]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "data/demo_0: missing rewards, dones (robomimic's schema" in err

    write_robomimic(tmp_path / "ok.hdf5", {"demo_0": 4, "demo_1": 3}, {"train": ["demo_0"], "all": ["demo_0",
                                                                                                    "demo_1"]})
    with pytest.raises(ValueError, match="filter keys 'train' and 'all' share demo_0; the splits must not overlap"):
        import_robomimic(tmp_path / "ok.hdf5", tmp_path / "s", splits=["train", "all"], progress=False)
    with pytest.raises(ValueError, match=r"--splits test: no such filter key \(mask/ holds all, train\)"):
        import_robomimic(tmp_path / "ok.hdf5", tmp_path / "s", splits=["test"], progress=False)
    with pytest.raises(ValueError, match="--state 'obs/eef' is not an array of demo_0"):
        import_robomimic(tmp_path / "ok.hdf5", tmp_path / "s", state="obs/eef", progress=False)
    write_robomimic(tmp_path / "norate.hdf5", {"demo_0": 4}, {}, env_kwargs={})
    with pytest.raises(ValueError, match="no control rate in env_args .env_kwargs.control_freq.; give it with --fps"):
        import_robomimic(tmp_path / "norate.hdf5", tmp_path / "s", progress=False)
    assert import_robomimic(tmp_path / "norate.hdf5", tmp_path / "s", fps=15, progress=False).exists()
    with pytest.raises(ValueError, match="already holds a dataset"):
        import_robomimic(tmp_path / "norate.hdf5", tmp_path / "s", fps=15, progress=False)
    with h5py.File(tmp_path / "ragged.hdf5", "w") as f:
        f.create_group("data")
    with pytest.raises(ValueError, match="missing attribute env_args of group 'data'"):
        import_robomimic(tmp_path / "ragged.hdf5", tmp_path / "t", progress=False)


def test_import_benchmark_writes_json(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from mpil.bench.imports import run_import_benchmark

    info, eps = robot_episodes()
    write_episodes(tmp_path / "robot", info, eps, {"train": [0, 2], "test": [1]})
    payload = run_import_benchmark(tmp_path / "import.json", box_push=tmp_path / "robot", rounds=2)
    result = json.loads((tmp_path / "import.json").read_text())["result"]
    assert result == payload["result"]
    assert (result["episodes"], result["frames"], result["arrays"], result["exact"]) == (3, 12 + 9 + 15, 10, True)
    assert len(result["wall_s_rounds"]) == 2 and result["cpu_s"] > 0 and result["within_target"]
    assert "LeRobot import" in capsys.readouterr().out
