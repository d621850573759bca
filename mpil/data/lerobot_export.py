"""`mpil export lerobot`: any dataset of the store in the LeRobot v3.0 format, through lerobot's own writer.

Mapping (the roles of the `ArraySpec`s decide it, so it works for every builder):

* every item (a sample or an episode) becomes one episode; per-step arrays give its frames at `info.fps`;
* episodes are numbered split by split (in `info.splits` order, by source index within a split; items in no
  split last), so that each split is one contiguous range of episode indices: LeRobot's ``splits`` in
  meta/info.json holds these ranges ("start:end"), and ``episode.source_index`` maps an episode back;
* the ``state`` array -> ``observation.state``; the ``action`` array -> ``action``, or, for datasets that
  record only positions (the digits), the next position (the last frame repeats its own);
* ``reward`` -> ``next.reward``, ``done`` -> ``next.done``; the other values taken after the step
  (`ArraySpec.after_step`): ``next_obs/<key>`` -> ``next.observation.<key>``, ``success`` or ``info/<key>``
  -> ``next.success``, ``next.<key>`` (LeRobot's ``next.*`` convention; policies read ``observation.*`` as
  inputs and leave ``next.*`` alone); other per-step arrays -> ``observation.<name>``;
* ``image`` arrays -> camera features ``observation.images.<name>`` (``<name>_<k>`` for stacked views):
  per-step frames (robot cameras) as video; a per-item image (the digit) as an image feature repeated
  on every frame (grey images become 3-channel uint8, which lerobot's image writer needs);
* the other per-item arrays and the episode attributes -> constant per-frame features ``episode.<name>``,
  plus ``episode.source_index`` and ``episode.split`` so an episode can be traced back;
* the task string is `info.task` filled with the item's scalars (e.g. "write the digit 7").

The export is written to a hidden folder beside `out`, unique to the process, and renamed onto `out` when
complete, so a killed export leaves nothing under the final name; `out` is locked meanwhile
(`mpil.io.lock_dir`), so a second export to it fails at once, and the next export to it removes the hidden
folders of killed ones. The exported arrays are verified against their digests before anything is written.
"""

from __future__ import annotations

import contextlib
import logging
import shutil
import string
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from mpil.data.schema import ArraySpec, DatasetInfo
from mpil.data.store import StoredDataset, open_dataset
from mpil.io import lock_dir, remove_stale_temporaries, temporary_sibling

IMAGE_PATH = "images/{key}/episode-{episode:06d}/frame-{frame:06d}.png"  # lerobot's DEFAULT_IMAGE_PATH


def _feature_name(spec: ArraySpec, index: int | None = None) -> str:
    base = spec.name.replace("/", ".")
    if spec.role == "image":
        return f"observation.images.{spec.camera or base}" + ("" if index is None else f"_{index}")
    if spec.role in ("state", "action", "reward", "done"):
        return {"state": "observation.state", "action": "action", "reward": "next.reward",
                "done": "next.done"}[spec.role]
    if spec.after_step:
        group, _, leaf = spec.name.rpartition("/")
        return f"next.observation.{leaf}" if group == "next_obs" else f"next.{leaf}"
    return f"observation.{base.removeprefix('obs.')}"


def _numeric(shape: tuple[int, ...], dtype: str, names: tuple[str, ...] | None = None) -> dict[str, Any]:
    size = int(np.prod(shape)) if shape else 1
    return {"dtype": "bool" if dtype == "bool" else dtype, "shape": (size,),
            "names": list(names) if names and len(names) == size else None}


class _Plan:
    """Which store array feeds which LeRobot feature, and how an item becomes frames."""

    def __init__(self, info: DatasetInfo, episode_attrs: dict[str, Any], use_videos: bool,
                 arrays: Sequence[str] | None) -> None:
        self.info = info
        self.episodic = info.layout == "episodes"
        per_item = [s for s in info.arrays if not s.shared]
        if arrays is not None:
            known = {s.name for s in per_item}
            unknown = [a for a in arrays if a not in known]
            if unknown:
                raise ValueError(f"--arrays: no array {', '.join(map(repr, unknown))} in dataset "
                                 f"'{info.builder}'; arrays: {', '.join(sorted(known))}")
            task_fields = {f for _, f, _, _ in string.Formatter().parse(info.task) if f}
            needed = set(arrays) | task_fields | {s.name for s in per_item if s.role == "state"}
            per_item = [s for s in per_item if s.name in needed]
        self.per_step = [s for s in per_item if self.episodic or s.per_step]
        self.constant = [s for s in per_item if s not in self.per_step]
        roles = {s.role for s in self.per_step}
        if "state" not in roles:
            raise ValueError(f"dataset '{info.builder}' has no per-step array with role 'state' to export")
        self.derive_action = "action" not in roles
        self.features: dict[str, dict[str, Any]] = {}
        self.cameras: dict[str, tuple[ArraySpec, int | None]] = {}
        for spec in self.per_step:
            if spec.role == "image":
                self._camera(spec, video=use_videos)
            else:
                name = _feature_name(spec)
                if name in self.features:
                    other = next(s.name for s in self.per_step if s is not spec and _feature_name(s) == name)
                    raise ValueError(f"arrays {other!r} and {spec.name!r} would both be exported as {name!r}")
                self.features[name] = _numeric(self.frame_shape(spec), spec.dtype, spec.names)
        if self.derive_action:
            state = next(s for s in self.per_step if s.role == "state")
            self.features["action"] = _numeric(self.frame_shape(state), state.dtype, state.names)
        for spec in self.constant:
            if spec.role == "image":
                self._camera(spec, video=False)
            else:
                name = f"episode.{spec.name.replace('/', '.')}"
                self.features[name] = _numeric(spec.shape, _lerobot_dtype(spec.dtype))
        for key, value in episode_attrs.items():
            if isinstance(value, str | bytes):
                self.features[f"episode.{key}"] = {"dtype": "string", "shape": (1,), "names": None}
            else:
                value = np.asarray(value)
                self.features[f"episode.{key}"] = _numeric(value.shape, _lerobot_dtype(value.dtype.name))
        self.features["episode.source_index"] = {"dtype": "int64", "shape": (1,), "names": None}
        self.features["episode.split"] = {"dtype": "string", "shape": (1,), "names": None}

    def frame_shape(self, spec: ArraySpec) -> tuple[int, ...]:
        """Shape of one frame: a samples-layout per-step array stores (T, ...) per sample."""
        return spec.shape if self.episodic or not spec.per_step else spec.shape[1:]

    def _camera(self, spec: ArraySpec, video: bool) -> None:
        # (H, W) or (H, W, C) per frame or item; (V, H, W) per item means V views
        shape = self.frame_shape(spec)
        views = shape[0] if spec in self.constant and len(shape) == 3 and shape[-1] not in (1, 3) else None
        hw = shape[1:3] if views else shape[:2]
        for k in range(views) if views else (None,):
            self.features[_feature_name(spec, k)] = {
                "dtype": "video" if video else "image", "shape": (*hw, 3), "names": ["height", "width", "channels"]}
            self.cameras[_feature_name(spec, k)] = (spec, k)

    def task(self, scalars: dict[str, Any]) -> str:
        fields = {f for _, f, _, _ in string.Formatter().parse(self.info.task) if f}
        return self.info.task.format(**{f: _scalar(scalars[f]) for f in fields})


def _lerobot_dtype(dtype: str) -> str:
    return {"float16": "float32", "uint8": "int64", "int8": "int64", "int16": "int64", "uint16": "int64",
            "uint32": "int64", "int32": "int64"}.get(dtype, dtype)


def _scalar(value: Any) -> Any:
    value = np.asarray(value)
    return value.item() if value.size == 1 else value.tolist()


def _rgb(image: np.ndarray) -> np.ndarray:
    image = np.asarray(image)
    return np.repeat(image[..., None], 3, -1) if image.ndim == 2 else image


def _split_order(ds: StoredDataset, count: int) -> tuple[list[int], dict[str, str]]:
    """Items 0..count-1 in export order, split by split, and each split's LeRobot episode range "start:end"."""
    order: list[int] = []
    ranges: dict[str, str] = {}
    for name in ds.info.splits:
        members = sorted(int(i) for i in ds.split(name) if i < count)
        ranges[name] = f"{len(order)}:{len(order) + len(members)}"
        order += members
    placed = set(order)
    return order + [i for i in range(count) if i not in placed], ranges


def _items(ds: StoredDataset, plan: _Plan,
           order: Sequence[int]) -> Iterator[tuple[int, dict[str, np.ndarray], dict[str, Any]]]:
    names = [s.name for s in (*plan.per_step, *plan.constant)]
    for i in order:
        if ds.info.layout == "episodes":
            yield i, *ds.episode(i, names)
        else:
            yield i, {k: ds.read(k, i) for k in names}, {}


def export_lerobot(source: Path | str, out: Path | str, *, repo_id: str | None = None,
                   max_episodes: int | None = None, arrays: Sequence[str] | None = None,
                   use_videos: bool = True, progress: bool = True) -> Path:
    """Export the dataset at `source` to a new LeRobot v3.0 dataset folder `out`; return `out`.

    Args:
        repo_id: the dataset's name in LeRobot (default ``local/<builder>``).
        max_episodes: export only the items with source index below this (all by default).
        arrays: the store arrays to export (default all; the state array and the arrays the task string
            names are always exported). lerobot's
            writer spends time per frame and feature, so leaving out what a user does not need pays.
        use_videos: per-step camera frames as video (True) or as images in the parquet files (False).
    """
    import datasets
    # lerobot warns at length at import when torchcodec finds no system FFmpeg; it then decodes with PyAV.
    logging.getLogger("lerobot.utils.import_utils").setLevel(logging.ERROR)
    from lerobot.datasets import LeRobotDataset

    bars_were_enabled = datasets.is_progress_bar_enabled()
    datasets.disable_progress_bars()  # lerobot maps every episode through `datasets`: one bar per episode
    try:
        with lock_dir(out, "export lerobot"):
            remove_stale_temporaries(out)  # the folders of killed exports
            return _export(source, Path(out), repo_id, max_episodes, arrays, use_videos, progress, LeRobotDataset)
    finally:
        if bars_were_enabled:
            datasets.enable_progress_bars()


def _export(source: Path | str, out: Path, repo_id: str | None, max_episodes: int | None,
            arrays: Sequence[str] | None, use_videos: bool, progress: bool, LeRobotDataset) -> Path:
    from lerobot.datasets.io_utils import write_info

    if out.exists():
        raise ValueError(f"--out {out} exists; LeRobot export needs a new folder")
    with open_dataset(source) as ds:
        info = ds.info
        if float(info.fps) != int(info.fps) or info.fps <= 0:
            raise ValueError(f"{ds.path}: LeRobot needs an integer fps, dataset has {info.fps}")
        split_of = {int(i): name for name in info.splits for i in ds.split(name)}
        count = len(ds) if max_episodes is None else min(len(ds), max_episodes)
        if count == 0:
            raise ValueError(f"{ds.path}: nothing to export (0 items)")
        order, split_ranges = _split_order(ds, count)
        first_attrs = ds.episode(0, names=())[1] if info.layout == "episodes" else {}
        plan = _Plan(info, first_attrs, use_videos, arrays)
        ds.verify([s.name for s in (*plan.per_step, *plan.constant)])  # an edited file fails before any work
        tmp = temporary_sibling(out)
        lr = None
        try:
            lr = LeRobotDataset.create(repo_id or f"local/{info.builder}", fps=int(info.fps),
                                       features=plan.features, root=tmp, use_videos=use_videos)
            bar = tqdm(total=count, desc="lerobot episodes", unit="episode", disable=not progress)
            for i, item, attrs in _items(ds, plan, order):
                lr.save_episode(episode_data=_episode_buffer(plan, lr, tmp, i, item, attrs, split_of.get(i, "")))
                shutil.rmtree(tmp / "images", ignore_errors=True)
                bar.update()
            bar.close()
            lr.finalize()
            # lerobot's writer records {"train": "0:N"} after every episode; the real ranges replace it
            lr.meta.info.splits = split_ranges
            write_info(lr.meta.info, tmp)
            shutil.rmtree(tmp / "images", ignore_errors=True)
            tmp.rename(out)
        except BaseException:
            if lr is not None:  # close lerobot's writers first, or they write into the folder again later
                with contextlib.suppress(Exception):
                    lr.finalize()
            shutil.rmtree(tmp, ignore_errors=True)
            raise
    return out


def _episode_buffer(plan: _Plan, lr, root: Path, index: int, arrays: dict[str, np.ndarray],
                    attrs: dict[str, Any], split: str) -> dict[str, Any]:
    """The frames of one item in the form `LeRobotDataset.save_episode(episode_data=...)` takes."""
    state_spec = next(s for s in plan.per_step if s.role == "state")
    length = len(arrays[state_spec.name])
    episode = lr.meta.total_episodes
    buf: dict[str, Any] = {"size": length, "episode_index": episode, "index": [], "task_index": [],
                           "frame_index": np.arange(length), "timestamp": np.arange(length) / plan.info.fps}
    scalars = {**{s.name: arrays[s.name] for s in plan.constant}, **attrs}
    buf["task"] = [plan.task(scalars)] * length

    def constant(value: Any, dtype: str) -> np.ndarray:
        row = np.asarray(value).reshape(-1).astype(dtype)
        return np.broadcast_to(row, (length, len(row)))

    for spec in plan.per_step:
        if spec.role != "image":
            buf[_feature_name(spec)] = arrays[spec.name].reshape(length, -1)
    if plan.derive_action:
        state = arrays[state_spec.name].reshape(length, -1)
        buf["action"] = np.concatenate([state[1:], state[-1:]])
    for name, (spec, view) in plan.cameras.items():
        frames = arrays[spec.name] if view is None else arrays[spec.name][view]
        paths = []
        if spec in plan.per_step:  # one image per frame
            for t in range(length):
                paths.append(_write_png(root, name, episode, t, _rgb(frames[t])))
        else:  # one image for the whole episode, referenced by every frame
            paths = [_write_png(root, name, episode, 0, _rgb(frames))] * length
        buf[name] = paths
    for spec in plan.constant:
        if spec.role != "image":
            key = f"episode.{spec.name.replace('/', '.')}"
            buf[key] = constant(arrays[spec.name], plan.features[key]["dtype"])
    for key, value in attrs.items():
        feature = plan.features.get(f"episode.{key}")
        if feature is None:
            raise ValueError(f"episode {index} has attribute {key!r} that episode 0 lacks")
        if feature["dtype"] == "string":
            text = value.decode() if isinstance(value, bytes) else str(value)
            buf[f"episode.{key}"] = [text] * length
        else:
            buf[f"episode.{key}"] = constant(value, feature["dtype"])
    buf["episode.source_index"] = np.full((length, 1), index, np.int64)
    buf["episode.split"] = [split] * length
    for key, feature in plan.features.items():  # lerobot stores shape-(1,) features as scalars
        if feature["dtype"] not in ("image", "video", "string") and tuple(feature["shape"]) == (1,):
            buf[key] = np.asarray(buf[key]).reshape(length)
        elif feature["dtype"] == "string":
            buf[key] = list(buf[key])
    return buf


def _write_png(root: Path, key: str, episode: int, frame: int, image: np.ndarray) -> str:
    from PIL import Image  # Pillow comes with lerobot; imported here so the module loads without it

    path = root / IMAGE_PATH.format(key=key, episode=episode, frame=frame)
    path.parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(np.ascontiguousarray(image)).save(path, compress_level=1)
    return str(path)


def load_lerobot(root: Path | str, repo_id: str | None = None):
    """Open an export with lerobot's own `LeRobotDataset` (offline, PyAV video decoding); ValueError if the
    folder holds no LeRobot dataset."""
    from lerobot.datasets import LeRobotDataset

    root = Path(root)
    if not (root / "meta" / "info.json").exists():
        raise ValueError(f"{root}: not a LeRobot dataset (no meta/info.json)")
    return LeRobotDataset(repo_id or "local/export", root=root, video_backend="pyav")
