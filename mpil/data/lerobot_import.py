"""`mpil import lerobot`: a LeRobot v3.0 dataset folder into the episode store (`importers.write_imported`).

lerobot's own readers load the metadata (`load_info`, `load_tasks`) and decode videos
(`decode_video_frames`, PyAV, which needs no system FFmpeg); the frames are read from the data parquet files
with pyarrow, one file at a time, whole columns at once (lerobot's `LeRobotDataset` hands out one frame per
call, which takes minutes for a few hundred episodes). Every LeRobot episode becomes one store episode, in
episode order; the mapping of features is the inverse of `mpil export lerobot`'s, so an export of the
robot demos imports back under the array names it came from, except where the export names a feature by the
array's role alone: the state array comes back as ``obs/state`` (the demos' own name), the action as
``actions``, a camera as ``obs/<camera>_image`` and a role-``time`` array such as the demos' ``time``
(exported as ``observation.time``) as ``obs/time``:

* ``observation.images.<cam>`` (image or video) -> ``obs/<cam>_image``, uint8 (H, W, C), camera ``<cam>``;
* ``observation.<key>`` -> ``obs/<key>``; ``observation.<group>.<key>`` -> ``<group>/<key>``;
* ``next.observation.<key>`` -> ``next_obs/<key>``; ``next.reward``, ``next.done``, ``next.success`` ->
  ``rewards``, ``dones``, ``success``; other ``next.<key>`` -> ``info/<key>`` (all taken after the step);
* ``action`` -> ``actions``; any other name ``<group>.<key>`` -> ``<group>/<key>`` (characters other than
  letters, digits and ``_`` become ``_``);
* ``episode.<key>`` (mpil's per-episode facts, constant within an episode) -> the episode attribute ``<key>``;
* the `state` and `action` features (default ``observation.state``, ``action``) get the roles ``state`` and
  ``action``, ``next.reward`` / ``next.done`` ``reward`` / ``done``;
* shape-[1] features become per-step scalars; ``timestamp``, ``frame_index``, ``episode_index`` and ``index``
  are checked (timestamp = frame_index / fps within lerobot's 1e-4 s), not stored; each episode's task string
  is its attribute ``task`` (the metadata's task is ``"{task}"``), and where an episode has several tasks a
  per-step ``task_index`` array indexes ``extra["lerobot"]["tasks"]``;
* ``meta/info.json``'s ``splits`` ("start:end" episode ranges), or the ranges given instead, become the store's
  splits;
* per-step string features other than ``episode.*`` (and lerobot's language columns) are left out, listed in
  ``extra["lerobot"]["skipped"]``.
"""

from __future__ import annotations

import io
import json
import logging
import re
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from mpil.data.importers import UNIT, identifier, imported_info, write_imported
from mpil.data.schema import ArraySpec, Role

log = logging.getLogger(__name__)

CONVERTER = "python -m lerobot.scripts.convert_dataset_v21_to_v30"  # lerobot 0.6.1's v2.1 -> v3.0 converter
TOLERANCE_S = 1e-4  # lerobot's default `tolerance_s`: how far a timestamp may be off frame_index / fps
_DEFAULT_FEATURES = ("timestamp", "frame_index", "episode_index", "index", "task_index")
_SPECIAL = {"action": "actions", "next.reward": "rewards", "next.done": "dones", "next.success": "success"}
_ROLES: dict[str, Role] = {"next.reward": "reward", "next.done": "done"}


def array_name(feature: str) -> str:
    """The store array a LeRobot feature is imported as (module docstring)."""
    if feature in _SPECIAL:
        return _SPECIAL[feature]
    if feature.startswith("observation.images."):
        return f"obs/{identifier(feature.removeprefix('observation.images.'))}_image"
    for prefix, group in (("next.observation.", "next_obs"), ("next.", "info"), ("observation.", "obs")):
        if feature.startswith(prefix):
            rest = feature.removeprefix(prefix)
            if group == "obs" and "." in rest:
                group, rest = rest.split(".", 1)
            return f"{identifier(group)}/{identifier(rest)}"
    group, _, rest = feature.partition(".")
    return f"{identifier(group)}/{identifier(rest)}" if rest else identifier(group)


@dataclass(frozen=True)
class _Column:
    """How one LeRobot feature is read: `kind` "numeric", "image", "video" (per-step arrays, `spec`) or
    "attribute" (an ``episode.*`` fact, stored as the episode attribute `attr`)."""

    feature: str
    kind: str
    spec: ArraySpec | None = None
    attr: str = ""

    @property
    def target(self) -> str:
        """What the feature becomes: an array name, or ``@<attribute>``."""
        return self.spec.name if self.spec is not None else f"@{self.attr}"


@dataclass
class _Source:
    """A LeRobot dataset's metadata as read: lerobot's `DatasetInfo`, the task strings by task_index, and the
    episodes table (one dict per episode, in episode order)."""

    root: Path
    info: Any
    tasks: dict[int, str]
    episodes: list[dict[str, Any]]


def read_source(root: Path | str) -> _Source:
    """Read and check the metadata of the LeRobot dataset at `root`; ValueError (one line) for a folder that
    is not one, a v2.x dataset (naming lerobot's converter) or an inconsistent episodes table."""
    import pyarrow as pa
    import pyarrow.parquet as pq
    from lerobot.datasets.io_utils import load_info, load_tasks

    root = Path(root)
    path = root / "meta" / "info.json"
    if not path.is_file():
        raise ValueError(f"{root}: not a LeRobot dataset (no meta/info.json)")
    try:
        version = str(json.loads(path.read_text()).get("codebase_version", ""))
    except (json.JSONDecodeError, AttributeError) as exc:
        raise ValueError(f"{path}: not valid JSON ({exc})") from None
    if not version.startswith("v3."):
        hint = (f"; convert it with lerobot's converter: {CONVERTER} --repo-id=local/{root.name} --root={root} "
                "--push-to-hub=false" if version.startswith("v2.") else "")
        raise ValueError(f"{root}: a LeRobot {version or 'unversioned'} dataset; mpil imports v3.0{hint}")
    info = load_info(root)
    tasks: dict[int, str] = {}
    if info.total_tasks:
        frame = load_tasks(root)
        tasks = {int(i): str(task) for task, i in zip(frame.index, frame["task_index"])}
    files = sorted((root / "meta" / "episodes").glob("*/*.parquet"))
    if not files:
        raise ValueError(f"{root}: no episodes table (meta/episodes/*/*.parquet)")
    columns = [c for c in pq.read_schema(files[0]).names if not c.startswith("stats/")]
    table = pa.concat_tables([pq.read_table(f, columns=columns) for f in files]).sort_by("episode_index")
    episodes = table.to_pylist()
    if [e["episode_index"] for e in episodes] != list(range(info.total_episodes)):
        raise ValueError(f"{root}: the episodes table holds {len(episodes)} episodes, not 0..{info.total_episodes - 1} "
                         "as meta/info.json's total_episodes says")
    return _Source(root, info, tasks, episodes)


def _numeric_spec(feature: str, ft: dict[str, Any], role: Role | None) -> ArraySpec:
    shape = tuple(int(s) for s in ft["shape"])
    shape = () if shape == (1,) else shape  # LeRobot stores shape-[1] features as scalar columns
    names = ft.get("names")
    if isinstance(names, dict) and len(names) == 1:  # older datasets: {"motors": [...]}
        names = next(iter(names.values()))
    names = tuple(map(str, names)) if isinstance(names, list) and len(shape) == 1 and len(names) == shape[0] else None
    return ArraySpec(array_name(feature), ft["dtype"], shape, UNIT, f"LeRobot feature '{feature}'", role=role,
                     names=names, after_step=feature.startswith("next."))


def _camera_spec(feature: str, ft: dict[str, Any]) -> ArraySpec:
    shape = tuple(int(s) for s in ft["shape"])
    names = ft.get("names") or []
    if len(shape) != 3:
        raise ValueError(f"feature {feature!r}: a camera of shape {list(shape)}, not [height, width, channels]")
    channels_last = len(names) == 3 and str(names[2]).startswith("channel")
    hwc = shape if channels_last or shape[0] not in (1, 3, 4) else (shape[1], shape[2], shape[0])  # older: CHW
    camera = feature.removeprefix("observation.images.")
    return ArraySpec(array_name(feature), "uint8", hwc, "intensity",
                     f"LeRobot {ft['dtype']} feature '{feature}' (RGB frames)", role="image", camera=camera)


def _plan(source: _Source, state: str, action: str) -> tuple[list[_Column], list[str]]:
    """The columns to read and the features left out; ValueError naming a missing `state` / `action` feature
    and the features there are."""
    features: dict[str, dict[str, Any]] = source.info.features
    user = [f for f in features if f not in _DEFAULT_FEATURES]
    missing = [f"{name!r} ({flag})" for name, flag in ((state, "--state"), (action, "--action"))
               if name not in features]
    if missing:
        raise ValueError(f"{source.root}: no LeRobot feature {' or '.join(missing)}; its features: "
                         f"{', '.join(user)}")
    columns, skipped = [], []
    for feature in user:
        ft = features[feature]
        dtype = ft.get("dtype")
        if feature.startswith("episode."):
            columns.append(_Column(feature, "attribute", attr=identifier(feature.removeprefix("episode."))))
        elif dtype in ("image", "video"):
            columns.append(_Column(feature, dtype, _camera_spec(feature, ft)))
        elif dtype == "string" or dtype not in np.sctypeDict:  # per-step text, language annotations
            skipped.append(feature)
        else:
            role = "state" if feature == state else "action" if feature == action else _ROLES.get(feature)
            columns.append(_Column(feature, "numeric", _numeric_spec(feature, ft, role)))
    seen: dict[str, str] = {}
    for column in columns:
        key = column.target
        if key in seen:
            raise ValueError(f"{source.root}: features {seen[key]!r} and {column.feature!r} would both be "
                             f"imported as {key!r}")
        seen[key] = column.feature
    return columns, skipped


def _splits(source: _Source, ranges: Mapping[str, str] | None) -> dict[str, list[int]]:
    """The splits as episode indices: `ranges` (split -> "start:end"), else meta/info.json's."""
    where = "--splits" if ranges is not None else "meta/info.json"
    total, splits = source.info.total_episodes, {}
    for name, text in (source.info.splits or {} if ranges is None else ranges).items():
        match = re.fullmatch(r"(\d+):(\d+)", str(text))
        if match is None or not int(match[1]) <= int(match[2]) <= total:
            raise ValueError(f"{source.root}: split {name!r} is {text!r} in {where}, not an episode range "
                             f"start:end within 0:{total}")
        splits[name] = list(range(int(match[1]), int(match[2])))
    owner: dict[int, str] = {}
    for name, members in splits.items():
        for e in members:
            if e in owner:
                raise ValueError(f"{source.root}: splits {owner[e]!r} and {name!r} in {where} share episode {e}")
            owner[e] = name
    return splits


def _license(root: Path) -> str:
    """The licence of the dataset card's front matter (README.md, as the Hub writes it), else a note."""
    card = root / "README.md"
    text = card.read_text(errors="replace") if card.is_file() else ""
    match = re.search(r"\A---\n(?:.*\n)*?license:\s*(\S.*)\n(?:.*\n)*?---", text)
    return match[1].strip() if match else "not recorded by the source (no license in its README.md card)"


def _to_numpy(column: Any, dtype: str, shape: tuple[int, ...], feature: str) -> np.ndarray:
    """A numeric parquet column as a numpy array (rows, *shape) of `dtype`."""
    import pyarrow as pa

    array = column.combine_chunks()
    if array.null_count:
        raise ValueError(f"feature {feature!r} has {array.null_count} missing values")
    if pa.types.is_fixed_size_list(array.type) and not pa.types.is_nested(array.type.value_type):
        values = array.flatten().to_numpy(zero_copy_only=False)  # flatten() honours the array's offset
    elif pa.types.is_nested(array.type):  # 2-D to 5-D features: rare, read through Python
        values = np.asarray(array.to_pylist())
    else:
        values = array.to_numpy(zero_copy_only=False)
    return values.astype(dtype, copy=False).reshape(len(array), *shape)


class _DataFiles:
    """The rows of one episode, from the data parquet file that holds it; a file is read once, as whole
    columns, while its episodes are imported (the episodes of a file are consecutive)."""

    def __init__(self, source: _Source, columns: Sequence[_Column]) -> None:
        self.source = source
        self.columns = [c for c in columns if c.kind != "video"]
        self.path: Path | None = None
        self.data: dict[str, Any] = {}
        self.first = 0  # the global index of the file's first row

    def _load(self, path: Path) -> None:
        import pyarrow.parquet as pq

        features = self.source.info.features
        table = pq.read_table(path, columns=[*_DEFAULT_FEATURES, *(c.feature for c in self.columns)])
        data: dict[str, Any] = {name: table.column(name).to_numpy() for name in _DEFAULT_FEATURES}
        for c in self.columns:
            column = table.column(c.feature)
            if c.kind == "image":
                data[c.feature] = column.combine_chunks().field("bytes").to_pylist()
            elif features[c.feature]["dtype"] == "string":
                data[c.feature] = column.to_pylist()
            else:
                shape = tuple(features[c.feature]["shape"])
                data[c.feature] = _to_numpy(column, features[c.feature]["dtype"], () if shape == (1,) else shape,
                                            c.feature)
        index = data["index"]
        if len(index) and not np.array_equal(index, np.arange(index[0], index[0] + len(index))):
            raise ValueError(f"{path}: the 'index' column is not consecutive")
        self.path, self.data, self.first = path, data, int(index[0]) if len(index) else 0

    def rows(self, episode: dict[str, Any]) -> dict[str, Any]:
        """The data rows of `episode` (a row of the episodes table), feature -> rows."""
        info = self.source.info
        path = self.source.root / info.data_path.format(chunk_index=episode["data/chunk_index"],
                                                        file_index=episode["data/file_index"])
        if path != self.path:
            if not path.is_file():
                raise ValueError(f"{path}: missing (episode {episode['episode_index']}'s data file)")
            self._load(path)
        low, high = episode["dataset_from_index"] - self.first, episode["dataset_to_index"] - self.first
        if not 0 <= low < high <= len(self.data["index"]):
            raise ValueError(f"{path}: holds no rows {episode['dataset_from_index']}..{episode['dataset_to_index']} "
                             f"of episode {episode['episode_index']}")
        return {name: values[low:high] for name, values in self.data.items()}


def _image(data: bytes | None, spec: ArraySpec, where: str) -> np.ndarray:
    from PIL import Image

    if data is None:
        raise ValueError(f"{where}: an image without embedded bytes (an unfinished LeRobot dataset?)")
    image = Image.open(io.BytesIO(data))
    pixels = np.asarray(image.convert("RGB") if spec.shape[2] == 3 and image.mode != "RGB" else image)
    if pixels.shape != spec.shape or pixels.dtype != np.uint8:
        raise ValueError(f"{where}: a {pixels.dtype} image of shape {list(pixels.shape)}, the feature says uint8 "
                         f"{list(spec.shape)}")
    return pixels


def _video(source: _Source, episode: dict[str, Any], feature: str, timestamps: np.ndarray,
           spec: ArraySpec) -> np.ndarray:
    """The episode's frames of a video feature, (L, H, W, C) uint8, decoded by lerobot (PyAV)."""
    from lerobot.datasets.video_utils import decode_video_frames

    key = f"videos/{feature}"
    path = source.root / source.info.video_path.format(video_key=feature, chunk_index=episode[f"{key}/chunk_index"],
                                                       file_index=episode[f"{key}/file_index"])
    if not path.is_file():
        raise ValueError(f"{path}: missing (episode {episode['episode_index']}'s {feature!r} video)")
    query = (episode[f"{key}/from_timestamp"] + timestamps.astype(np.float64)).tolist()
    frames = decode_video_frames(path, query, TOLERANCE_S, backend="pyav", return_uint8=True)
    frames = frames.numpy().transpose(0, 2, 3, 1)
    if frames.shape[1:] != spec.shape:
        raise ValueError(f"{path}: frames of shape {list(frames.shape[1:])}, feature {feature!r} says "
                         f"{list(spec.shape)}")
    return np.ascontiguousarray(frames)


def _episodes(source: _Source, columns: Sequence[_Column], per_step_tasks: bool,
              progress: bool) -> Iterator[tuple[dict[str, np.ndarray], dict[str, Any]]]:
    """(per-step arrays, attributes) of every episode, in episode order, checked against the metadata."""
    files, fps = _DataFiles(source, columns), source.info.fps
    for episode in tqdm(source.episodes, desc="lerobot import", unit="episode", disable=not progress):
        e = episode["episode_index"]
        where = f"{source.root}: episode {e}"
        rows = files.rows(episode)
        length = len(rows["index"])
        if length != episode["length"] or not np.array_equal(rows["episode_index"], np.full(length, e)):
            raise ValueError(f"{where}: {length} rows in the data files, the episodes table says {episode['length']}")
        if not np.array_equal(rows["frame_index"], np.arange(length)):
            raise ValueError(f"{where}: frame_index does not run 0..{length - 1}")
        off = np.abs(rows["timestamp"].astype(np.float64) - rows["frame_index"] / fps)
        if off.max() > TOLERANCE_S:
            raise ValueError(f"{where}: timestamp is {off.max():.3g} s off frame_index / fps ({fps} Hz) at frame "
                             f"{int(off.argmax())}; mpil needs frames on the fps grid")
        unknown = sorted(set(rows["task_index"].tolist()) - set(source.tasks))
        if unknown:
            raise ValueError(f"{where}: task_index {unknown[0]} is not in meta/tasks.parquet")
        steps: dict[str, np.ndarray] = {}
        attrs: dict[str, Any] = {"task": source.tasks[int(rows["task_index"][0])]}
        if per_step_tasks:
            steps["task_index"] = rows["task_index"].astype(np.int64)
        elif len(set(rows["task_index"].tolist())) > 1:
            raise ValueError(f"{where}: its frames have several tasks, the episodes table lists one")
        for c in columns:
            if c.spec is None:  # an episode.* fact
                values = rows[c.feature]
                first = values[0]
                if any(v != first for v in values) if isinstance(values, list) else not (values == first).all():
                    raise ValueError(f"{where}: feature {c.feature!r} changes within the episode; mpil reads "
                                     "episode.* features as per-episode facts")
                attrs[c.attr] = first
            elif c.kind == "image":
                steps[c.spec.name] = np.stack([_image(b, c.spec, f"{where}, {c.feature!r} frame {t}")
                                               for t, b in enumerate(rows[c.feature])])
            elif c.kind == "video":
                steps[c.spec.name] = _video(source, episode, c.feature, rows["timestamp"], c.spec)
            else:
                steps[c.spec.name] = rows[c.feature]
        yield steps, attrs


def import_lerobot(source: Path | str, out: Path | str, *, state: str = "observation.state", action: str = "action",
                   splits: Mapping[str, str] | None = None, force: bool = False, progress: bool = True) -> Path:
    """Import the LeRobot v3.0 dataset folder `source` into a new episode store at `out`; return its file.

    Args:
        state / action: the LeRobot features that get the roles ``state`` and ``action`` (refused, naming the
            features there are, when the dataset lacks one).
        splits: split -> episode range "start:end", instead of meta/info.json's splits (lerobot's writer
            records only {"train": "0:N"}; `mpil train-il` needs a train and a valid split).
        force: replace a dataset already at `out` (refused otherwise).
    """
    # lerobot warns at length at import when torchcodec finds no system FFmpeg; videos decode with PyAV anyway
    logging.getLogger("lerobot.utils.import_utils").setLevel(logging.ERROR)
    src = read_source(source)
    columns, skipped = _plan(src, state, action)
    if skipped:
        log.warning("%s: left out the per-step text features %s", src.root, ", ".join(skipped))
    per_step_tasks = any(len(e.get("tasks") or ()) > 1 for e in src.episodes)
    arrays = [c.spec for c in columns if c.spec is not None]
    if per_step_tasks:
        arrays.append(ArraySpec("task_index", "int64", (), "1", "the frame's task, an index into "
                                "extra['lerobot']['tasks']"))
    chosen = _splits(src, splits)
    extra = {"lerobot": {"codebase_version": src.info.codebase_version, "robot_type": src.info.robot_type,
                         "features": {c.target: c.feature for c in columns}, "skipped": skipped,
                         "tasks": [src.tasks[i] for i in sorted(src.tasks)]}}
    info = imported_info("lerobot", params={"source": str(source), "state": state, "action": action,
                                            "splits": None if splits is None else dict(splits)},
                         arrays=arrays, splits=list(chosen), fps=src.info.fps, task="{task}",
                         license=_license(src.root),
                         attribution=f"imported by `mpil import lerobot` from the LeRobot dataset at {src.root}",
                         extra=extra)
    return write_imported(out, info, _episodes(src, columns, per_step_tasks, progress), chosen, force=force)
