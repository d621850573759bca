"""`mpil export lerobot`: any dataset of the store in the LeRobot v3.0 format, through lerobot's own classes.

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

Each item becomes one `lerobot_writers.Episode` of whole-episode columns, which a writer of
`mpil.data.lerobot_writers` stores: the table writer (default) or lerobot's own per-frame `save_episode`
(the reference). With `workers` > 1, spawned processes each export a contiguous range of the episodes into a
LeRobot dataset inside the hidden folder, and lerobot's `aggregate_datasets` merges them in episode order.
"""

from __future__ import annotations

import contextlib
import io
import logging
import queue
import shutil
import string
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from mpil.data.lerobot_writers import WRITERS, Episode, Frames
from mpil.data.schema import ArraySpec, DatasetInfo
from mpil.data.store import StoredDataset, open_dataset
from mpil.io import lock_dir, remove_stale_temporaries, temporary_sibling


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
                 arrays: Sequence[str] | None, rename: Mapping[str, str] | None = None) -> None:
        self.info = info
        self.rename = dict(rename or {})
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
        numeric = {s.name for s in self.per_step if s.role != "image"}
        unknown = sorted(set(self.rename) - numeric)
        if unknown:
            raise ValueError(f"--rename: {', '.join(map(repr, unknown))} is not an exported per-step array "
                             f"(exported: {', '.join(sorted(numeric))})")
        self.derive_action = "action" not in {self.name(s) for s in self.per_step if s.role != "image"}
        self.features: dict[str, dict[str, Any]] = {}
        self.cameras: dict[str, tuple[ArraySpec, int | None]] = {}
        for spec in self.per_step:
            if spec.role == "image":
                self._camera(spec, video=use_videos)
            else:
                name = self.name(spec)
                if name in self.features:
                    other = next(s.name for s in self.per_step if s is not spec and self.name(s) == name)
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

    def name(self, spec: ArraySpec) -> str:
        """The LeRobot feature of a per-step numeric array: its --rename entry, else the role mapping."""
        return self.rename.get(spec.name) or _feature_name(spec)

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


def _rgb(images: np.ndarray, per_step: bool) -> np.ndarray:
    """Grey images (H, W), or (L, H, W) per step, as 3-channel ones (lerobot's image writer needs 3)."""
    images = np.asarray(images)
    return np.repeat(images[..., None], 3, -1) if images.ndim == (3 if per_step else 2) else images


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


_BLOCK = 1000  # samples layout: items read per block (one HDF5 slice per array and block)


def _items(ds: StoredDataset, plan: _Plan,
           order: Sequence[int]) -> Iterator[tuple[int, dict[str, np.ndarray], dict[str, Any]]]:
    """(source index, arrays, attributes) of the items `order`, in that order."""
    names = [s.name for s in (*plan.per_step, *plan.constant)]
    if ds.info.layout == "episodes":
        for i in order:
            yield i, *ds.episode(i, names)
        return
    for begin in range(0, len(order), _BLOCK):  # a slice per array and block, not one read per item
        block = np.asarray(order[begin:begin + _BLOCK])
        low, high = int(block.min()), int(block.max()) + 1
        arrays = {k: ds.read(k, slice(low, high)) for k in names}
        for i in block.tolist():
            yield i, {k: v[i - low] for k, v in arrays.items()}, {}


@dataclass(frozen=True)
class _Job:
    """What one writer process exports: the items `order` (source indices, in episode order) of `source` into a
    new LeRobot dataset at `root`, with the export's options."""

    source: str
    root: str
    repo_id: str
    order: tuple[int, ...]
    split_of: Mapping[int, str]
    arrays: tuple[str, ...] | None
    use_videos: bool
    rename: Mapping[str, str]
    writer: str


def export_lerobot(source: Path | str, out: Path | str, *, repo_id: str | None = None,
                   max_episodes: int | None = None, arrays: Sequence[str] | None = None,
                   use_videos: bool = True, progress: bool = True, rename: Mapping[str, str] | None = None,
                   workers: int = 1, writer: str = "tables") -> Path:
    """Export the dataset at `source` to a new LeRobot v3.0 dataset folder `out`; return `out`.

    Args:
        repo_id: the dataset's name in LeRobot (default ``local/<builder>``).
        max_episodes: export only the items with source index below this (all by default).
        arrays: the store arrays to export (default all; the state array and the arrays the task string
            names are always exported). Fewer features export faster.
        use_videos: per-step camera frames as video (True) or as images in the parquet files (False).
        rename: store array -> LeRobot feature for per-step numeric arrays, over the role mapping, e.g.
            {"operator/command": "action", "obs/state": "observation.environment_state"} for a policy that
            outputs the operator's command and reads the env state (lerobot's Diffusion Policy needs an
            image or observation.environment_state).
        workers: processes; with more than one, each writes a LeRobot dataset of a contiguous range of the
            episodes and lerobot's `aggregate_datasets` merges them. The frames, tasks and episodes do not
            depend on it (the statistics agree to float rounding). Refused for exports with image features
            (lerobot's merge rewrites those frame by frame). On 2 cores it does not pay (docs/results/performance.md).
        writer: "tables" (whole-episode Arrow tables, the default) or "save_episode" (lerobot's own
            per-frame `save_episode` for every episode: the slow reference, one process only);
            `mpil.data.lerobot_writers`.
    """
    import datasets
    # lerobot warns at length at import when torchcodec finds no system FFmpeg; it then decodes with PyAV.
    logging.getLogger("lerobot.utils.import_utils").setLevel(logging.ERROR)

    if writer not in WRITERS:
        raise ValueError(f"writer must be one of {', '.join(WRITERS)}, got {writer!r}")
    if isinstance(workers, bool) or int(workers) != workers or workers < 1:
        raise ValueError(f"workers must be an integer >= 1, got {workers!r}")
    if writer == "save_episode" and workers > 1:
        raise ValueError("writer 'save_episode' (lerobot's own per-frame writer, the reference) runs in one "
                         "process; use workers=1")
    bars_were_enabled = datasets.is_progress_bar_enabled()
    datasets.disable_progress_bars()  # lerobot maps every episode through `datasets`: one bar per episode
    try:
        with lock_dir(out, "export lerobot"):
            remove_stale_temporaries(out)  # the folders of killed exports
            return _export(source, Path(out), repo_id, max_episodes, arrays, use_videos, progress, rename,
                           int(workers), writer)
    finally:
        if bars_were_enabled:
            datasets.enable_progress_bars()


def _export(source: Path | str, out: Path, repo_id: str | None, max_episodes: int | None,
            arrays: Sequence[str] | None, use_videos: bool, progress: bool, rename: Mapping[str, str] | None,
            workers: int, writer: str) -> Path:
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
        plan = _Plan(info, first_attrs, use_videos, arrays, rename)
        ds.verify([s.name for s in (*plan.per_step, *plan.constant)])  # an edited file fails before any work
        images = [name for name, f in plan.features.items() if f["dtype"] == "image"]
        if workers > 1 and images:
            raise ValueError(f"--workers {workers}: lerobot's aggregate_datasets, which merges the workers' "
                             f"parts, rewrites image features ({', '.join(images)}) frame by frame in Python, "
                             f"slower than one process exports them; use --workers 1")
        repo_id = repo_id or f"local/{info.builder}"
        tmp = temporary_sibling(out)  # everything is built in here; its dataset/ is renamed onto `out` at the end
        workers = min(workers, count)
        parts = [part.tolist() for part in np.array_split(np.asarray(order), workers)]
        roots = [tmp / "dataset"] if workers == 1 else [tmp / "shards" / f"{k:03d}" for k in range(workers)]
        jobs = [_Job(str(source), str(root), repo_id, tuple(part), {i: split_of.get(i, "") for i in part},
                     None if arrays is None else tuple(arrays), use_videos, dict(rename or {}), writer)
                for root, part in zip(roots, parts)]
        try:
            bar = tqdm(total=count, desc="lerobot episodes", unit="episode", disable=not progress)
            if workers == 1:
                _write_job(ds, jobs[0], bar.update)  # the verified file: its arrays are not hashed again
            else:
                _run_jobs(jobs, bar.update)
                _aggregate(roots, tmp / "dataset", repo_id, progress)
            bar.close()
            _finish(tmp / "dataset", split_ranges, writer)
            (tmp / "dataset").rename(out)
        finally:
            shutil.rmtree(tmp, ignore_errors=True)
    return out


def _write_job(ds: StoredDataset, job: _Job, done: Callable[[int], object]) -> None:
    """Export the job's items of the open dataset `ds` into the job's new LeRobot dataset, calling `done(1)`
    after each episode."""
    first_attrs = ds.episode(0, names=())[1] if ds.info.layout == "episodes" else {}
    plan = _Plan(ds.info, first_attrs, job.use_videos, job.arrays, job.rename)
    videos = any(f["dtype"] == "video" for f in plan.features.values())  # info.json's video_path, or None
    writer = WRITERS[job.writer](Path(job.root), job.repo_id, int(ds.info.fps), plan.features, videos)
    try:
        for i, item, attrs in _items(ds, plan, job.order):
            writer.add(_episode(plan, i, item, attrs, job.split_of[i]))
            done(1)
    except BaseException:  # close lerobot's writers first, or they write into the folder again later
        with contextlib.suppress(Exception):
            writer.close()
        raise
    writer.close()


def _run_jobs(jobs: Sequence[_Job], done: Callable[[int], object]) -> None:
    """Run each job in a worker process of its own; `done(n)` as the workers report finished episodes."""
    from multiprocessing import get_context

    from mpil.workers import worker_pool

    with get_context("spawn").Manager() as manager:
        pool = worker_pool(len(jobs))
        assert pool is not None, "two or more jobs"
        with pool:
            reports = manager.Queue()
            futures = [pool.submit(_worker_job, job, reports) for job in jobs]
            while not all(f.done() for f in futures):
                with contextlib.suppress(queue.Empty):
                    done(reports.get(timeout=0.2))
            while not reports.empty():
                done(reports.get())
            for future in futures:
                future.result()  # a worker's error, raised here


def _worker_job(job: _Job, reports: queue.Queue[int]) -> None:
    """A worker's job: `_write_job`, reporting finished episodes to the queue `reports` about twice a second."""
    logging.getLogger("lerobot.utils.import_utils").setLevel(logging.ERROR)
    import datasets

    datasets.disable_progress_bars()
    pending, last = 0, time.monotonic()

    def done(n: int) -> None:
        nonlocal pending, last
        pending += n
        if time.monotonic() - last > 0.5:
            reports.put(pending)
            pending, last = 0, time.monotonic()

    with open_dataset(job.source) as ds:
        _write_job(ds, job, done)
    reports.put(pending)


def _aggregate(roots: Sequence[Path], out: Path, repo_id: str, progress: bool) -> None:
    """Merge the shard datasets `roots` (in episode order) into a new dataset `out` with lerobot's own
    `aggregate_datasets`."""
    from lerobot.datasets.aggregate import aggregate_datasets

    # aggregate_datasets draws a tqdm bar of its own; --quiet means none
    with contextlib.nullcontext() if progress else contextlib.redirect_stderr(io.StringIO()):
        aggregate_datasets([repo_id] * len(roots), repo_id, roots=list(roots), aggr_root=out)


def _finish(root: Path, split_ranges: dict[str, str], writer: str) -> None:
    """The dataset-level metadata that lerobot's writers get wrong for an export: the splits (lerobot records
    {"train": "0:N"}) and, for the table writer, the statistics, aggregated once from the per-episode
    statistics in episode order (lerobot's `aggregate_stats`), so they do not depend on the worker count
    (lerobot's shard merge would also keep each shard's own "index" range)."""
    from lerobot.datasets.compute_stats import aggregate_stats
    from lerobot.datasets.io_utils import load_info, write_info, write_stats

    info = load_info(root)
    info.splits = split_ranges
    write_info(info, root)
    if writer == "tables":
        write_stats(aggregate_stats(_episode_stats(root)), root)


def _episode_stats(root: Path) -> list[dict[str, dict[str, np.ndarray]]]:
    """The per-episode statistics of the dataset at `root` (its episodes table's stats/<feature>/<stat>
    columns), in episode order."""
    import pyarrow.parquet as pq

    import pyarrow as pa

    files = sorted((root / "meta" / "episodes").glob("*/*.parquet"))
    table = pa.concat_tables([pq.read_table(f) for f in files]).sort_by("episode_index")
    columns: dict[str, dict[str, np.ndarray]] = {}
    for name in table.column_names:
        if name.startswith("stats/"):
            feature, _, stat = name[len("stats/"):].rpartition("/")
            columns.setdefault(feature, {})[stat] = np.array(table.column(name).to_pylist())
    return [{feature: {stat: values[e] for stat, values in stats.items()} for feature, stats in columns.items()}
            for e in range(table.num_rows)]


def _episode(plan: _Plan, index: int, arrays: dict[str, np.ndarray], attrs: dict[str, Any],
             split: str) -> Episode:
    """Item `index` of the store (its `arrays` and `attrs`) as the whole-episode columns of one episode."""
    state_spec = next(s for s in plan.per_step if s.role == "state")
    length = len(arrays[state_spec.name])
    columns: dict[str, Any] = {"frame_index": np.arange(length), "timestamp": np.arange(length) / plan.info.fps}
    scalars = {**{s.name: arrays[s.name] for s in plan.constant}, **attrs}

    def constant(value: Any, dtype: str) -> np.ndarray:
        row = np.asarray(value).reshape(-1).astype(dtype)
        return np.broadcast_to(row, (length, len(row)))

    for spec in plan.per_step:
        if spec.role != "image":
            columns[plan.name(spec)] = arrays[spec.name].reshape(length, -1)
    if plan.derive_action:
        state = arrays[state_spec.name].reshape(length, -1)
        columns["action"] = np.concatenate([state[1:], state[-1:]])
    for name, (spec, view) in plan.cameras.items():
        images = arrays[spec.name] if view is None else arrays[spec.name][view]
        per_step = spec in plan.per_step
        columns[name] = Frames(_rgb(images, per_step), per_step)
    for spec in plan.constant:
        if spec.role != "image":
            key = f"episode.{spec.name.replace('/', '.')}"
            columns[key] = constant(arrays[spec.name], plan.features[key]["dtype"])
    for key, value in attrs.items():
        feature = plan.features.get(f"episode.{key}")
        if feature is None:
            raise ValueError(f"episode {index} has attribute {key!r} that episode 0 lacks")
        if feature["dtype"] == "string":
            text = value.decode() if isinstance(value, bytes) else str(value)
            columns[f"episode.{key}"] = [text] * length
        else:
            columns[f"episode.{key}"] = constant(value, feature["dtype"])
    columns["episode.source_index"] = np.full((length, 1), index, np.int64)
    columns["episode.split"] = [split] * length
    for key, feature in plan.features.items():  # lerobot stores shape-(1,) features as scalars
        if feature["dtype"] not in ("image", "video", "string") and tuple(feature["shape"]) == (1,):
            columns[key] = np.ascontiguousarray(columns[key]).reshape(length)
        elif feature["dtype"] not in ("image", "video", "string"):
            columns[key] = np.ascontiguousarray(columns[key])  # lerobot np.stack()s every column
    return Episode(length, plan.task(scalars), columns)


def load_lerobot(root: Path | str, repo_id: str | None = None) -> Any:
    """Open an export with lerobot's own `LeRobotDataset` (offline, PyAV video decoding); ValueError if the
    folder holds no LeRobot dataset."""
    from lerobot.datasets import LeRobotDataset

    root = Path(root)
    if not (root / "meta" / "info.json").exists():
        raise ValueError(f"{root}: not a LeRobot dataset (no meta/info.json)")
    return LeRobotDataset(repo_id or "local/export", root=root, video_backend="pyav")
