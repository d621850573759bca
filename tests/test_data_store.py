"""The HDF5 store: schema round trips, robomimic layout, atomic writes, checksums, clear errors, readers."""

from __future__ import annotations

import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import h5py
import numpy as np
import pytest
import torch
from torch.utils.data import DataLoader

from mpil.data import (
    SCHEMA_VERSION, ArraySpec, DatasetError, DatasetInfo, EpisodeDataset, SampleDataset, open_dataset,
    to_hf_dataset, write_episodes, write_samples,
)
from mpil.data.store import dataset_output


def sample_info(**changes) -> DatasetInfo:
    fields = dict(
        builder="toy", builder_version=1, layout="samples", seed=3, params={"n": 12, "nested": {"a": [1, 2]}},
        arrays=(ArraySpec("images", "uint8", (4, 5), "intensity", "pictures", role="image"),
                ArraySpec("paths", "float32", (7, 2), "px", "paths", role="state", per_step=True),
                ArraySpec("labels", "int64", (), "1", "classes", role="label"),
                ArraySpec("times", "float32", (7,), "s", "grid", role="time", shared=True)),
        splits=("train", "test"), fps=10.0, task="class {labels}", license="CC0-1.0", attribution="tests",
        created="2026-01-01T00:00:00+00:00", extra={"note": "x"})
    fields.update(changes)
    return DatasetInfo(**fields)


def sample_arrays(n: int = 12, seed: int = 0) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(seed)
    return {"images": rng.integers(0, 256, (n, 4, 5), dtype=np.uint8),
            "paths": rng.normal(size=(n, 7, 2)).astype(np.float32),
            "labels": np.arange(n, dtype=np.int64) % 3,
            "times": np.linspace(0, 0.6, 7, dtype=np.float32)}


SPLITS = {"train": np.arange(12)[::2][::-1], "test": np.arange(12)[1::2]}


@pytest.fixture
def samples_dir(tmp_path: Path) -> Path:
    write_samples(tmp_path / "ds", sample_info(), sample_arrays(), SPLITS)
    return tmp_path / "ds"


def test_samples_round_trip(samples_dir: Path) -> None:
    arrays = sample_arrays()
    with open_dataset(samples_dir, verify=True) as ds:
        assert ds.info == sample_info()
        assert len(ds) == 12
        for name in ("images", "paths", "labels"):
            np.testing.assert_array_equal(ds.read(name), arrays[name])
            assert ds.read(name).dtype == arrays[name].dtype
        np.testing.assert_array_equal(ds.shared("times"), arrays["times"])
        np.testing.assert_array_equal(ds.split("train"), np.arange(0, 12, 2))  # stored sorted
        np.testing.assert_array_equal(ds.split("test"), np.arange(1, 12, 2))
        assert ds.file["data/paths"].attrs["unit"] == "px"
        assert ds.file["data/images"].compression == "gzip"


def episode_info() -> DatasetInfo:
    return sample_info(layout="episodes", arrays=(
        ArraySpec("obs/joint_pos", "float64", (3,), "rad", "joints", role="state"),
        ArraySpec("obs/camera", "uint8", (6, 8, 3), "intensity", "frames", role="image"),
        ArraySpec("actions", "float32", (3,), "rad", "targets", role="action"),
        ArraySpec("rewards", "float32", (), "1", "reward", role="reward")), task="push")


def episodes(count: int = 4) -> list[tuple[dict[str, np.ndarray], dict]]:
    rng = np.random.default_rng(1)
    out = []
    for i in range(count):
        t = 5 + i
        out.append(({"obs/joint_pos": rng.normal(size=(t, 3)),
                     "obs/camera": rng.integers(0, 255, (t, 6, 8, 3), np.uint8),
                     "actions": rng.normal(size=(t, 3)).astype(np.float32),
                     "rewards": rng.normal(size=t).astype(np.float32)},
                    {"seed": 100 + i, "success": bool(i % 2), "operator": f"op{i}"}))
    return out


def test_episodes_round_trip_in_robomimic_layout(tmp_path: Path) -> None:
    eps = episodes()
    write_episodes(tmp_path / "ep", episode_info(), iter(eps), {"train": [0, 1, 3], "test": [2]})
    with h5py.File(tmp_path / "ep" / "dataset.h5") as f:  # the layout robomimic users read
        assert f["data/demo_2/obs/joint_pos"].shape == (7, 3)
        assert f["data/demo_0/actions"].shape == (5, 3)
        assert f["data"].attrs["total"] == 5 + 6 + 7 + 8
        assert f["data/demo_3"].attrs["num_samples"] == 8
        assert list(f["mask/train"][()]) == [b"demo_0", b"demo_1", b"demo_3"]
    with open_dataset(tmp_path / "ep", verify=True) as ds:
        assert len(ds) == 4
        np.testing.assert_array_equal(ds.split("train"), [0, 1, 3])
        for i, (steps, attrs) in enumerate(eps):
            got, got_attrs = ds.episode(i)
            for key, value in steps.items():
                np.testing.assert_array_equal(got[key], value)
            assert {k: (v.item() if hasattr(v, "item") else v) for k, v in got_attrs.items()} == attrs
        some, some_attrs = ds.episode(1, ["actions"])
        assert list(some) == ["actions"] and some_attrs.keys() == ds.episode(1)[1].keys()
        np.testing.assert_array_equal(some["actions"], eps[1][0]["actions"])
        with pytest.raises(KeyError, match="no array 'nope'"):
            ds.episode(1, ["nope"])
    loader = EpisodeDataset(tmp_path / "ep", split="test", keys=["obs/joint_pos"])
    np.testing.assert_array_equal(loader[0]["obs/joint_pos"].numpy(), eps[2][0]["obs/joint_pos"])


@pytest.mark.parametrize(("change", "message"), [
    (lambda a: a.update(images=a["images"][:, :3]), "array 'images' has shape (12, 3, 5), schema says (12, 4, 5)"),
    (lambda a: a.update(labels=a["labels"].astype(np.int32)), "array 'labels' has dtype int32, schema says int64"),
    (lambda a: a.pop("labels"), "do not match the schema"),
])
def test_writer_rejects_arrays_that_disagree_with_the_schema(tmp_path: Path, change, message: str) -> None:
    arrays = sample_arrays()
    change(arrays)
    with pytest.raises(ValueError, match=message.replace("(", r"\(").replace(")", r"\)")):
        write_samples(tmp_path / "bad", sample_info(), arrays, SPLITS)
    assert not (tmp_path / "bad").exists() or not any((tmp_path / "bad").iterdir())


def test_writer_rejects_overlapping_splits(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="distinct item indices"):
        write_samples(tmp_path / "bad", sample_info(), sample_arrays(), {"train": [0, 1], "test": [1]})


def test_failed_write_leaves_nothing_and_keeps_the_old_file(samples_dir: Path) -> None:
    before = (samples_dir / "dataset.h5").read_bytes()

    def broken():
        yield from episodes(2)
        raise RuntimeError("simulator crashed")

    with pytest.raises(RuntimeError, match="simulator crashed"):
        write_episodes(samples_dir, episode_info(), broken(), {"train": [0], "test": [1]})
    assert sorted(p.name for p in samples_dir.iterdir()) == ["dataset.h5"]
    assert (samples_dir / "dataset.h5").read_bytes() == before


def test_killed_write_leaves_no_dataset_under_the_final_name(tmp_path: Path) -> None:
    """A process killed (SIGKILL, no cleanup possible) in the middle of writing episodes."""
    script = textwrap.dedent(f"""
        import os, signal, sys
        sys.path.insert(0, {str(Path(__file__).parent)!r})
        from test_data_store import episode_info, episodes
        from mpil.data import write_episodes

        def stream():
            for i, ep in enumerate(episodes(4)):
                if i == 3:
                    os.kill(os.getpid(), signal.SIGKILL)
                yield ep

        write_episodes({str(tmp_path / 'killed')!r}, episode_info(), stream(), {{"train": [0], "test": [1]}})
    """)
    result = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120)
    assert result.returncode == -9, result.stderr
    assert not (tmp_path / "killed" / "dataset.h5").exists()
    leftovers = list((tmp_path / "killed").iterdir())
    assert len(leftovers) == 1 and leftovers[0].name.startswith(".dataset.h5.") and leftovers[0].suffix == ".tmp"
    size = leftovers[0].stat().st_size / 2**20
    with pytest.raises(DatasetError, match=rf"killed/dataset.h5: no such dataset file; the folder holds 1 leftover "
                                           rf"of a killed build \({leftovers[0].name}; {size:.1f} MiB\), removed by "
                                           rf"the next build into this folder$"):
        open_dataset(tmp_path / "killed")


def test_leftovers_are_reported_and_removed_by_the_next_build(samples_dir: Path, caplog) -> None:
    from mpil.data.inspect import format_summary, summarize

    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True)
    leftover = samples_dir / f".dataset.h5.{int(dead.stdout)}.0badc0de.tmp"
    leftover.write_bytes(b"\0" * 3 * 2**19)
    summary = summarize(samples_dir)
    assert summary["leftovers"] == [str(leftover)]
    assert (f"  leftovers 1 leftover of a killed build ({leftover.name}; 1.5 MiB), removed by the next build into "
            "this folder") in format_summary(summary).splitlines()
    with dataset_output(samples_dir):
        write_samples(samples_dir, sample_info(), sample_arrays(), SPLITS)
    assert sorted(p.name for p in samples_dir.iterdir()) == ["dataset.h5"]
    assert f"removed {leftover}, left by a killed process" in caplog.text
    assert summarize(samples_dir)["leftovers"] == []


def test_missing_file(tmp_path: Path) -> None:
    with pytest.raises(DatasetError, match=f"{tmp_path}/nothing/dataset.h5: no such dataset file"):
        open_dataset(tmp_path / "nothing")


def test_truncated_file(samples_dir: Path, tmp_path: Path) -> None:
    data = (samples_dir / "dataset.h5").read_bytes()
    (tmp_path / "cut.h5").write_bytes(data[: len(data) // 2])
    with pytest.raises(DatasetError, match=r"cut\.h5: (cannot read|not an HDF5|array)"):
        with open_dataset(tmp_path / "cut.h5", verify=True):
            pass


def test_foreign_files(tmp_path: Path) -> None:
    (tmp_path / "notes.h5").write_text("hello")
    with pytest.raises(DatasetError, match=r"notes\.h5: not an HDF5 file"):
        open_dataset(tmp_path / "notes.h5")
    with h5py.File(tmp_path / "other.h5", "w") as f:
        f["x"] = np.zeros(3)
    with pytest.raises(DatasetError, match=r"other\.h5: not an mpil dataset"):
        open_dataset(tmp_path / "other.h5")


@pytest.mark.parametrize(("version", "message"), [
    (99, r"unknown schema version 99 \(this mpil reads 2\)$"),
    (1, r"unknown schema version 1 \(this mpil reads 2\); written by an older mpil: rebuild it"),
])
def test_unknown_schema_version(samples_dir: Path, version: int, message: str) -> None:
    path = samples_dir / "dataset.h5"
    with h5py.File(path, "a") as f:
        f.attrs["mpil"] = str(f.attrs["mpil"]).replace(f'"schema_version": {SCHEMA_VERSION}',
                                                       f'"schema_version": {version}')
    with pytest.raises(DatasetError, match=message):
        open_dataset(path)


def test_array_of_the_wrong_shape(samples_dir: Path) -> None:
    path = samples_dir / "dataset.h5"
    with h5py.File(path, "a") as f:
        del f["data/paths"]
        f["data/paths"] = np.zeros((12, 6, 2), np.float32)
    message = r"array 'data/paths' is float32\[12, 6, 2\], the schema says float32\[12, 7, 2\]"
    with pytest.raises(DatasetError, match=message):
        open_dataset(path)


def _set_label(f: h5py.File) -> None:
    f["data/labels"][3] = 2


def _set_nan(f: h5py.File) -> None:
    f["data/paths"][5, 2, 1] = np.nan


def _edit_metadata(f: h5py.File) -> None:
    f.attrs["mpil"] = str(f.attrs["mpil"]).replace('"task": "class {labels}"', '"task": "kind {labels}"')


def _edit_digest(f: h5py.File) -> None:  # contents and their digest changed together
    f["data/labels"][3] = 2
    f["data/labels"].attrs["sha256"] = "0" * 64


CHANGED = "changed after the file was written"


@pytest.mark.parametrize(("edit", "message", "at_open"), [
    (_set_label, f"array 'data/labels' {CHANGED}", False),
    (_set_nan, f"array 'data/paths' {CHANGED}", False),
    (_edit_metadata, f"checksum mismatch: the metadata or attributes {CHANGED}", True),
    (_edit_digest, f"checksum mismatch: the metadata or attributes {CHANGED}", True),
])
def test_edited_files_are_refused(samples_dir: Path, edit, message: str, at_open: bool) -> None:
    """One label changed in place, a NaN written in, the metadata edited: no reader gets the values."""
    path = samples_dir / "dataset.h5"
    with open_dataset(path) as ds:
        checksum = ds.checksum
    with h5py.File(path, "a") as f:
        edit(f)
    with pytest.raises(DatasetError, match=message):
        open_dataset(path, verify=True)
    if at_open:
        with pytest.raises(DatasetError, match=message):
            open_dataset(path)
    else:  # the file checksum covers the digests, not the bytes: an array is checked when it is read
        with open_dataset(path) as ds:
            assert ds.checksum == checksum
            ds.read("images", 0)  # untouched arrays read fine
            with pytest.raises(DatasetError, match=message):
                ds.read(message.split("'")[1].split("/")[1], 7)  # whichever row is asked for
        for reader in (lambda: SampleDataset(path), lambda: to_hf_dataset(path, cache_dir=str(path.parent / "hf"))):
            with pytest.raises(DatasetError, match=message):
                reader()
    with open_dataset(path, verify=False) as ds:  # still inspectable
        assert len(ds) == 12


def test_edited_episode_attribute_and_frames_are_refused(tmp_path: Path) -> None:
    write_episodes(tmp_path / "ep", episode_info(), episodes(), {"train": [0, 1, 3], "test": [2]})
    path = tmp_path / "ep" / "dataset.h5"
    with h5py.File(path, "a") as f:
        f["data/demo_2/obs/camera"][1, 0, 0, 0] += 1
    with open_dataset(path) as ds:
        ds.episode(1)
        with pytest.raises(DatasetError, match=f"array 'data/demo_2/obs/camera' {CHANGED}"):
            ds.episode(2, ["obs/camera"])
    with pytest.raises(DatasetError, match=f"array 'data/demo_2/obs/camera' {CHANGED}"):
        EpisodeDataset(path, keys=["obs/camera"])
    EpisodeDataset(path, keys=["obs/joint_pos"])  # a reader of other arrays does not pay for the frames
    with h5py.File(path, "a") as f:
        f["data/demo_0"].attrs["seed"] = 7
    with pytest.raises(DatasetError, match="checksum mismatch: the metadata or attributes"):
        open_dataset(path)


def test_checksum_ignores_the_build_time_only(samples_dir: Path, tmp_path: Path) -> None:
    write_samples(tmp_path / "later", sample_info(created="2027-05-05T00:00:00+00:00"), sample_arrays(), SPLITS)
    write_samples(tmp_path / "other", sample_info(fps=20.0), sample_arrays(), SPLITS)
    with open_dataset(samples_dir) as a, open_dataset(tmp_path / "later") as b, open_dataset(tmp_path / "other") as c:
        assert a.checksum == b.checksum != c.checksum


@pytest.mark.parametrize("value", [np.nan, np.inf])
def test_writers_refuse_non_finite_values(tmp_path: Path, value: float) -> None:
    arrays = sample_arrays()
    arrays["paths"][3, 2, 1] = value
    with pytest.raises(ValueError, match=r"array 'paths' holds 1 NaN or infinite values \(the first at index "
                                         r"\(3, 2, 1\)\); not stored"):
        write_samples(tmp_path / "bad", sample_info(), arrays, SPLITS)
    eps = episodes(3)
    eps[1][0]["rewards"][2] = value
    with pytest.raises(ValueError, match=r"episode 1: array 'rewards' holds 1 NaN or infinite values"):
        write_episodes(tmp_path / "bad", episode_info(), eps, {"train": [0, 1], "test": [2]})
    assert not (tmp_path / "bad" / "dataset.h5").exists()


@pytest.mark.parametrize(("layout", "edit", "message"), [
    ("samples", lambda m: m["test"].__setitem__(0, 12), "split 'test' holds index 12, outside the 12 stored items"),
    ("samples", lambda m: m["test"].__setitem__(0, -1), "split 'test' holds index -1, outside the 12 stored items"),
    ("samples", lambda m: m["test"].__setitem__(0, 0), "splits 'train' and 'test' share item 0"),
    ("samples", lambda m: m["test"].__setitem__(1, 1), "split 'test' holds an item twice"),
    ("episodes", lambda m: m["test"].__setitem__(0, b"demo_9"), "split 'test' holds demo_9, outside the 4 stored"),
    ("episodes", lambda m: m["train"].__setitem__(0, b"demo_x"), "split 'train' holds b'demo_x', not an episode"),
])
def test_split_masks_are_validated_at_open(tmp_path: Path, layout: str, edit, message: str) -> None:
    if layout == "samples":
        write_samples(tmp_path / "ds", sample_info(), sample_arrays(), SPLITS)
    else:
        write_episodes(tmp_path / "ds", episode_info(), episodes(), {"train": [0, 1, 3], "test": [2]})
    with h5py.File(tmp_path / "ds" / "dataset.h5", "a") as f:
        edit(f["mask"])
    for verify in (None, False):  # a structural check, made even when checksums are not
        with pytest.raises(DatasetError, match=message):
            open_dataset(tmp_path / "ds", verify=verify)


def test_sample_dataset_with_worker_processes(samples_dir: Path) -> None:
    arrays = sample_arrays()
    ds = SampleDataset(samples_dir, split="test", keys=["paths", "labels"])
    assert len(ds) == 6
    np.testing.assert_array_equal(ds.shared["times"].numpy(), arrays["times"])
    batches = list(DataLoader(ds, batch_size=4, num_workers=2, multiprocessing_context="spawn"))
    paths = torch.cat([b["paths"] for b in batches]).numpy()
    np.testing.assert_array_equal(paths, arrays["paths"][1::2])
    memory = SampleDataset(samples_dir, split="test", keys=["paths"], in_memory=True)
    np.testing.assert_array_equal(memory[5]["paths"].numpy(), arrays["paths"][11])
    with pytest.raises(ValueError, match="no per-item array 'nope'"):
        SampleDataset(samples_dir, keys=["nope"])
    with pytest.raises(ValueError, match="unknown split 'val'"):
        SampleDataset(samples_dir, split="val")


def test_hugging_face_view(samples_dir: Path, tmp_path: Path) -> None:
    arrays = sample_arrays()
    hf = to_hf_dataset(samples_dir, split="train", cache_dir=str(tmp_path / "hf")).with_format("numpy")
    assert len(hf) == 6
    np.testing.assert_array_equal(hf["images"], arrays["images"][::2])
    np.testing.assert_array_equal(hf["paths"], arrays["paths"][::2])
    np.testing.assert_array_equal(hf["labels"], arrays["labels"][::2])
    assert hf.features["images"].dtype == "uint8"


def test_hugging_face_view_of_episodes(tmp_path: Path) -> None:
    eps = episodes(3)
    write_episodes(tmp_path / "ep", episode_info(), eps, {"train": [0, 1], "test": [2]})
    hf = to_hf_dataset(tmp_path / "ep", cache_dir=str(tmp_path / "hf"))
    assert str(hf.features["obs/joint_pos"]) == "Array2D(shape=(None, 3), dtype='float64')"
    for i, (steps, _) in enumerate(eps):  # plain rows: datasets' numpy formatter returns float32 here
        np.testing.assert_array_equal(np.asarray(hf[i]["obs/joint_pos"]), steps["obs/joint_pos"])
        np.testing.assert_array_equal(np.asarray(hf[i]["obs/camera"], np.uint8), steps["obs/camera"])


def test_copied_dataset_opens_anywhere(samples_dir: Path, tmp_path: Path) -> None:
    shutil.copytree(samples_dir, tmp_path / "copy")
    with open_dataset(tmp_path / "copy" / "dataset.h5", verify=True) as ds:
        assert ds.info.builder == "toy"


def test_preview_and_summary_of_episodes(tmp_path: Path) -> None:
    from mpil.data.inspect import format_summary, preview, summarize

    write_episodes(tmp_path / "ep", episode_info(), episodes(), {"train": [0, 1, 3], "test": [2]})
    summary = summarize(tmp_path / "ep")
    assert summary["items"] == 4 and summary["frames"] == 26 and summary["checksum"] == "ok"
    assert "obs/joint_pos" in format_summary(summary)
    png = preview(tmp_path / "ep", tmp_path / "ep.png", count=3)
    assert png.read_bytes()[:4] == b"\x89PNG"
