"""The two LeRobot v3.0 episode writers of `mpil export lerobot`; both take an episode as whole-episode columns.

* `TableWriter` (the default, "tables"): lerobot's own metadata class (`LeRobotDatasetMetadata`: info.json,
  tasks, the episodes table, the running stats) and lerobot's statistics (`compute_episode_stats`,
  `get_feature_stats` with lerobot's image sampling), but each episode's data rows go to the parquet file as
  one Arrow table built from the arrays (no per-frame Python), images are PNG-encoded in memory once per
  distinct image (the digit of a sample once, not once per frame), and each camera's frames go straight from
  the arrays into the episode's video (PyAV with lerobot's encoder settings), without PNG files, and the
  episode videos of a file are concatenated once (lerobot's writer remuxes the growing file per episode).
* `SaveEpisodeWriter` ("save_episode", the reference and the baseline of `mpil bench export`): lerobot's own
  `LeRobotDataset.save_episode` for every episode, which validates, encodes, embeds and takes statistics
  frame by frame in Python, with every image written to a PNG file first.

Both write the same rows (bit for bit: numbers and embedded PNG images; videos are lossy either way, each
writer encodes its own), the same tasks and episode rows, and the statistics to lerobot's float32 rounding
(`tests/test_lerobot_export.py` compares them).
"""

from __future__ import annotations

import io
import shutil
from collections.abc import Callable
from dataclasses import dataclass
from fractions import Fraction
from pathlib import Path
from typing import Any, Protocol

import numpy as np

IMAGE_PATH = "images/{key}/episode-{episode:06d}/frame-{frame:06d}.png"  # lerobot's DEFAULT_IMAGE_PATH
PNG_COMPRESS_LEVEL = 1  # fast; lerobot's own writer uses 1 for video frames


@dataclass(frozen=True)
class Frames:
    """The images of one camera feature in one episode: `images` (L, H, W, 3) uint8 with one image per frame
    (`per_step`), or one (H, W, 3) uint8 image that every frame of the episode shows."""

    images: np.ndarray
    per_step: bool

    def frame(self, t: int) -> np.ndarray:
        """The (H, W, 3) image of frame `t`."""
        return self.images[t] if self.per_step else self.images


@dataclass
class Episode:
    """One episode as whole columns: `columns` maps every user feature (plus ``frame_index`` and ``timestamp``)
    to a numpy array of `length` rows ((L,) for shape-(1,) features, (L, n) for vectors), a list of
    strings, or `Frames` for a camera; `task` is the task string of all its frames."""

    length: int
    task: str
    columns: dict[str, Any]


def png_bytes(image: np.ndarray) -> bytes:
    """An (H, W, 3) uint8 image as PNG bytes (Pillow, `PNG_COMPRESS_LEVEL`)."""
    from PIL import Image  # Pillow comes with lerobot

    buffer = io.BytesIO()
    Image.fromarray(np.ascontiguousarray(image)).save(buffer, format="PNG", compress_level=PNG_COMPRESS_LEVEL)
    return buffer.getvalue()


def camera_stats(frames: Frames, length: int) -> dict[str, np.ndarray]:
    """lerobot's per-episode statistics of a camera, taken from the arrays: the frames `sample_images` would
    load from the PNG files (`sample_indices`, `auto_downsample_height_width`), reduced over batch, height and
    width by `get_feature_stats` and scaled to [0, 1] as `compute_episode_stats` does.

    An image that every frame shows (the digit) is sampled as often as per-step frames, as identical copies:
    their statistics are those of one copy, with the count of the copies, so one copy is reduced (lerobot
    reduces all of them; the numbers agree to float32 rounding)."""
    from lerobot.datasets.compute_stats import auto_downsample_height_width, get_feature_stats, sample_indices

    picked = sample_indices(length)
    first = auto_downsample_height_width(np.transpose(frames.frame(picked[0]), (2, 0, 1)))
    images = np.empty((len(picked) if frames.per_step else 1, *first.shape), dtype=np.uint8)
    for i, t in enumerate(picked[:len(images)]):
        images[i] = auto_downsample_height_width(np.transpose(frames.frame(t), (2, 0, 1)))
    stats = get_feature_stats(images, axis=(0, 2, 3), keepdims=True)
    stats["count"] = np.array([len(picked)])
    return {k: v if k == "count" else np.squeeze(v / 255.0, axis=0) for k, v in stats.items()}


class TableWriter:
    """Writes episodes into a new LeRobot dataset at `root` as whole Arrow tables (see the module docstring).

    Data and video files rotate at the dataset's ``data_files_size_in_mb`` and ``video_files_size_in_mb`` by
    lerobot's rules.
    """

    def __init__(self, root: Path, repo_id: str, fps: int, features: dict[str, dict], use_videos: bool) -> None:
        from lerobot.datasets.dataset_metadata import LeRobotDatasetMetadata
        from lerobot.datasets.feature_utils import get_hf_features_from_features

        self.meta = LeRobotDatasetMetadata.create(repo_id=repo_id, fps=fps, features=features, root=root,
                                                  use_videos=use_videos)
        self.root = Path(root)
        self.schema = get_hf_features_from_features(self.meta.features).arrow_schema
        self._data_writer: Any = None  # a pyarrow ParquetWriter while a data file is open
        self._data_file = (0, 0)
        self._file_start_frame = 0
        self._videos = {key: _VideoStream(self.root, key, self.meta) for key in self.meta.video_keys}

    def add(self, episode: Episode) -> None:
        """Write `episode` as the next episode (rows, videos, its episodes-table row and statistics)."""
        from lerobot.datasets.compute_stats import compute_episode_stats

        meta, length = self.meta, episode.length
        index = meta.total_episodes
        start = meta.total_frames
        meta.save_episode_tasks([episode.task])
        columns = {"episode_index": np.full(length, index), "index": np.arange(start, start + length),
                   "task_index": np.full(length, meta.get_task_index(episode.task)), **episode.columns}
        numeric = {k: v for k, v in columns.items() if not isinstance(v, Frames)}
        numeric_stats = compute_episode_stats(numeric, meta.features)
        stats = {}
        for key, value in columns.items():  # lerobot's order: the episode buffer's
            if isinstance(value, Frames):
                stats[key] = camera_stats(value, length)
            elif key in numeric_stats:
                stats[key] = numeric_stats[key]
        metadata = self._write_rows(columns, length, index, start)
        for key, stream in self._videos.items():
            metadata.update(stream.add(columns[key], length))
        meta.save_episode(index, length, [episode.task], stats, metadata)

    def _write_rows(self, columns: dict[str, Any], length: int, episode: int, start: int) -> dict[str, Any]:
        import pyarrow as pa
        import pyarrow.parquet as pq
        from lerobot.datasets.io_utils import get_file_size_in_mb
        from lerobot.datasets.utils import update_chunk_file_indices

        table = pa.Table.from_arrays([_arrow_column(columns[f.name], f.type, length, episode) for f in self.schema],
                                     schema=self.schema)
        if self._data_writer is not None:  # lerobot's rotation rule (DatasetWriter._save_episode_data)
            size = get_file_size_in_mb(self._data_path())
            per_frame = size / (start - self._file_start_frame)
            if size + per_frame * length >= self.meta.data_files_size_in_mb:
                self._data_writer.close()
                self._data_writer = None
                self._data_file = update_chunk_file_indices(*self._data_file, self.meta.chunks_size)
                self._file_start_frame = start
        if self._data_writer is None:
            self._data_path().parent.mkdir(parents=True, exist_ok=True)
            self._data_writer = pq.ParquetWriter(self._data_path(), schema=self.schema, compression="snappy",
                                                 use_dictionary=True)
        self._data_writer.write_table(table)  # one row group per episode, as lerobot writes
        return {"data/chunk_index": self._data_file[0], "data/file_index": self._data_file[1],
                "dataset_from_index": start, "dataset_to_index": start + length}

    def _data_path(self) -> Path:
        chunk, file = self._data_file
        return self.root / self.meta.data_path.format(chunk_index=chunk, file_index=file)

    def close(self) -> None:
        """Finish the files: data, videos (and their info in info.json), the episodes table."""
        from lerobot.datasets.io_utils import write_info

        if self._data_writer is not None:
            self._data_writer.close()
            self._data_writer = None
        for stream in self._videos.values():
            stream.close()
        if self._videos and self.meta.total_episodes:
            for key, stream in self._videos.items():
                self.meta.update_video_info(key, video_encoder=stream.encoder)
            write_info(self.meta.info, self.root)
        self.meta.finalize()


class _VideoStream:
    """The frames of one camera: each episode encoded from the arrays into an mp4 of its own (PyAV, lerobot's
    default RGB encoder settings: codec, GOP, CRF, preset), as lerobot's writer does, so an episode's video
    does not depend on the episodes before it (nor on the worker count); the episodes of one video file are
    concatenated once, when the file is complete, with lerobot's `concatenate_video_files` (lerobot's writer
    remuxes the whole growing file after every episode). Files rotate by lerobot's rule."""

    def __init__(self, root: Path, key: str, meta: Any) -> None:
        from lerobot.configs import rgb_encoder_defaults

        self.root, self.key, self.meta = root, key, meta
        self.encoder = rgb_encoder_defaults()
        self.file = (0, 0)
        self.pending: list[Path] = []  # the episode videos of the current file
        self.pending_mb = 0.0
        self.duration_s = 0.0  # of the current file
        self.work = root / f".videos-{key}"  # lerobot's loader ignores it; removed when the file is written

    def _path(self) -> Path:
        chunk, file = self.file
        return self.root / self.meta.video_path.format(video_key=self.key, chunk_index=chunk, file_index=file)

    def add(self, frames: Frames, length: int) -> dict[str, Any]:
        """Encode the episode's frames; its episodes-table entries (video file, from and to timestamps in s)."""
        from lerobot.datasets.io_utils import get_file_size_in_mb
        from lerobot.datasets.utils import update_chunk_file_indices
        from lerobot.datasets.video_utils import get_video_duration_in_s

        self.work.mkdir(exist_ok=True)
        path = self.work / f"episode-{self.meta.total_episodes:06d}.mp4"
        _encode_video(frames, length, path, self.meta.fps, self.encoder)
        size = get_file_size_in_mb(path)
        if self.pending and self.pending_mb + size >= self.meta.video_files_size_in_mb:
            self._write_file()
            self.file = update_chunk_file_indices(*self.file, self.meta.chunks_size)
        start = self.duration_s
        self.pending.append(path)
        self.pending_mb += size
        self.duration_s += get_video_duration_in_s(path)
        return {f"videos/{self.key}/chunk_index": self.file[0], f"videos/{self.key}/file_index": self.file[1],
                f"videos/{self.key}/from_timestamp": start, f"videos/{self.key}/to_timestamp": self.duration_s}

    def _write_file(self) -> None:
        from lerobot.datasets.video_utils import concatenate_video_files

        target = self._path()
        target.parent.mkdir(parents=True, exist_ok=True)
        if len(self.pending) == 1:
            shutil.move(self.pending[0], target)
        else:
            concatenate_video_files(self.pending, target)
        for path in self.pending:
            path.unlink(missing_ok=True)
        self.pending, self.pending_mb, self.duration_s = [], 0.0, 0.0

    def close(self) -> None:
        """Write the last video file."""
        if self.pending:
            self._write_file()
        shutil.rmtree(self.work, ignore_errors=True)


def _encode_video(frames: Frames, length: int, path: Path, fps: int, encoder: Any) -> None:
    """The episode's frames as an mp4 at `path`: constant frame rate `fps`, pts = the frame index."""
    import av

    with av.open(str(path), "w") as container:
        stream = container.add_stream(encoder.vcodec, fps, options=encoder.get_codec_options(None, as_strings=True))
        stream.pix_fmt = encoder.pix_fmt
        stream.height, stream.width = frames.frame(0).shape[:2]
        stream.time_base = Fraction(1, fps)
        for t in range(length):
            frame = av.VideoFrame.from_ndarray(np.ascontiguousarray(frames.frame(t)), format="rgb24")
            frame.pts, frame.time_base = t, Fraction(1, fps)
            container.mux(stream.encode(frame))
        container.mux(stream.encode())  # flush the encoder


def _arrow_column(value: Any, arrow_type: Any, length: int, episode: int) -> Any:
    """One feature's column of an episode as an Arrow array of `arrow_type` (the dataset schema's)."""
    import pyarrow as pa

    if isinstance(value, Frames):  # datasets' Image storage: PNG bytes and the file name lerobot's writer keeps
        if value.per_step:
            data = [png_bytes(value.images[t]) for t in range(length)]
            names = [f"frame-{t:06d}.png" for t in range(length)]
        else:
            data, names = [png_bytes(value.images)] * length, ["frame-000000.png"] * length
        return pa.StructArray.from_arrays([pa.array(data, pa.binary()), pa.array(names, pa.string())],
                                          fields=list(arrow_type))
    if pa.types.is_string(arrow_type):
        return pa.array(value, arrow_type)
    if pa.types.is_fixed_size_list(arrow_type):
        flat = np.ascontiguousarray(value).reshape(-1)
        return pa.FixedSizeListArray.from_arrays(pa.array(flat).cast(arrow_type.value_type), type=arrow_type)
    return pa.array(np.ascontiguousarray(value).reshape(length)).cast(arrow_type)


class SaveEpisodeWriter:
    """Writes episodes through lerobot's own `LeRobotDataset.save_episode` (the reference; see the module
    docstring): every image becomes a PNG file that lerobot embeds or encodes."""

    def __init__(self, root: Path, repo_id: str, fps: int, features: dict[str, dict], use_videos: bool) -> None:
        from lerobot.datasets import LeRobotDataset

        self.lr = LeRobotDataset.create(repo_id, fps=fps, features=features, root=root, use_videos=use_videos)
        self.meta = self.lr.meta
        self.root = Path(root)

    def add(self, episode: Episode) -> None:
        """Write `episode` as the next episode."""
        index = self.meta.total_episodes
        buffer: dict[str, Any] = {"size": episode.length, "task": [episode.task] * episode.length,
                                  "episode_index": index, "index": [], "task_index": []}
        for key, value in episode.columns.items():
            if isinstance(value, Frames):
                frames = range(episode.length) if value.per_step else (0,)
                paths = [_write_png(self.root, key, index, t, value.frame(t)) for t in frames]
                buffer[key] = paths if value.per_step else paths * episode.length
            else:
                buffer[key] = value
        self.lr.save_episode(episode_data=buffer)
        shutil.rmtree(self.root / "images", ignore_errors=True)

    def close(self) -> None:
        """Finish the files (lerobot's `finalize`)."""
        self.lr.finalize()
        shutil.rmtree(self.root / "images", ignore_errors=True)


def _write_png(root: Path, key: str, episode: int, frame: int, image: np.ndarray) -> str:
    path = root / IMAGE_PATH.format(key=key, episode=episode, frame=frame)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(png_bytes(image))
    return str(path)


class EpisodeWriter(Protocol):
    """What `export_lerobot` needs of a writer: episodes added in order, then one `close`."""

    def add(self, episode: Episode) -> None: ...

    def close(self) -> None: ...


WRITERS: dict[str, Callable[[Path, str, int, dict[str, dict], bool], EpisodeWriter]] = {
    "tables": TableWriter, "save_episode": SaveEpisodeWriter}
"""`export_lerobot(writer=...)`: the episode writer by name."""
