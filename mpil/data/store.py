"""The HDF5 episode store: atomic, checksummed writers and a validating reader (layouts in `schema`).

Writers build the whole file under a temporary name in the target folder and rename it onto
``<dir>/dataset.h5`` only once it is complete and its SHA-256 is stored, so a killed build leaves nothing
under the final name. Arrays are chunked and gzip-compressed (with byte shuffling), which keeps files
small and reads fast; the checksum covers array contents, not HDF5 bytes, so it is independent of
compression settings and of the h5py version.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Iterable, Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from mpil.data.schema import DATASET_FILE, ArraySpec, DatasetError, DatasetInfo
from mpil.io import atomic_path

_CHUNK_BYTES = 1 << 18  # ~256 KiB chunks: large enough to compress well, small enough for random access


def dataset_file(path: Path | str) -> Path:
    """The HDF5 file of a dataset given as its folder or as the file itself."""
    path = Path(path)
    return path / DATASET_FILE if path.is_dir() or not path.suffix else path


def _chunks(shape: tuple[int, ...], dtype: np.dtype) -> tuple[int, ...] | None:
    if not shape or shape[0] == 0:
        return None
    item = max(1, int(np.prod(shape[1:], dtype=np.int64)) * dtype.itemsize)
    return (max(1, min(shape[0], _CHUNK_BYTES // item)), *shape[1:])


def _create(group: h5py.Group, name: str, value: np.ndarray, spec: ArraySpec | None = None) -> None:
    value = np.ascontiguousarray(value)
    ds = group.create_dataset(name, data=value, chunks=_chunks(value.shape, value.dtype),
                              compression="gzip" if value.size else None,
                              compression_opts=4 if value.size else None, shuffle=bool(value.size))
    if spec is not None:
        ds.attrs["unit"] = spec.unit
        ds.attrs["description"] = spec.description


def _check_array(spec: ArraySpec, value: np.ndarray, lead: tuple[int, ...], where: str) -> np.ndarray:
    value = np.asarray(value)
    expected = (*lead, *spec.shape)
    if value.shape != expected:
        raise ValueError(f"{where}: array {spec.name!r} has shape {value.shape}, schema says {expected}")
    if value.dtype != np.dtype(spec.dtype):
        raise ValueError(f"{where}: array {spec.name!r} has dtype {value.dtype}, schema says {spec.dtype}")
    return value


def _walk(f: h5py.File, layout: str) -> Iterator[tuple[str, np.ndarray | str]]:
    """Every array (and episode attribute set) of `f` in a canonical order: what the checksum covers."""
    def arrays(group: h5py.Group, prefix: str) -> Iterator[tuple[str, np.ndarray]]:
        for name in sorted(group):
            item = group[name]
            if isinstance(item, h5py.Group):
                yield from arrays(item, f"{prefix}{name}/")
            else:
                yield f"{prefix}{name}", item[()]

    for top in ("shared", "mask"):
        if top in f:
            yield from arrays(f[top], f"{top}/")
    if "data" not in f:
        return
    data = f["data"]
    if layout == "episodes":
        for demo in sorted(data, key=lambda k: int(k.split("_")[-1])):
            yield f"data/{demo}@attrs", json.dumps(dict(data[demo].attrs), sort_keys=True, default=_plain)
            yield from arrays(data[demo], f"data/{demo}/")
    else:
        yield from arrays(data, "data/")


def _plain(value: Any) -> Any:
    """JSON form of numpy scalars and arrays read back from HDF5 attributes."""
    return value.tolist() if isinstance(value, np.generic | np.ndarray) else str(value)


def _checksum(f: h5py.File, layout: str) -> str:
    digest = hashlib.sha256()
    for name, value in _walk(f, layout):
        digest.update(name.encode())
        if isinstance(value, str):
            digest.update(value.encode())
        else:
            value = np.ascontiguousarray(value)
            digest.update(f"{value.dtype.str}{value.shape}".encode())
            digest.update(value.tobytes() if value.dtype.kind != "O" else repr(value.tolist()).encode())
    return digest.hexdigest()


def _finish(f: h5py.File, info: DatasetInfo) -> None:
    f.attrs["mpil"] = info.to_json()
    f.attrs["sha256"] = _checksum(f, info.layout)


def write_samples(directory: Path | str, info: DatasetInfo, arrays: Mapping[str, np.ndarray],
                  splits: Mapping[str, np.ndarray]) -> Path:
    """Write a ``samples`` dataset to ``<directory>/dataset.h5`` atomically; return the file path.

    Args:
        info: the metadata; `info.arrays` must describe exactly the arrays given.
        arrays: name -> array, (N, *spec.shape) per sample, or spec.shape for shared arrays.
        splits: split name -> sample indices (any order; stored sorted, must cover distinct samples).
    """
    if info.layout != "samples":
        raise ValueError(f"write_samples needs layout 'samples', info says {info.layout!r}")
    names = {s.name for s in info.arrays}
    if set(arrays) != names:
        raise ValueError(f"arrays {sorted(arrays)} do not match the schema's {sorted(names)}")
    per_item = [s for s in info.arrays if not s.shared]
    n = len(arrays[per_item[0].name]) if per_item else 0
    checked = {s.name: _check_array(s, arrays[s.name], () if s.shared else (n,), "write_samples")
               for s in info.arrays}
    index = _check_splits(info, {k: np.sort(np.asarray(v, dtype=np.int64)) for k, v in splits.items()}, n)

    path = dataset_file(directory)
    with atomic_path(path) as tmp, h5py.File(tmp, "w", track_order=True) as f:
        for spec in info.arrays:
            _create(f.require_group("shared" if spec.shared else "data"), spec.name, checked[spec.name], spec)
        for name, idx in index.items():
            _create(f.require_group("mask"), name, idx)
        _finish(f, info)
    return path


def _check_splits(info: DatasetInfo, splits: Mapping[str, np.ndarray], n: int) -> Mapping[str, np.ndarray]:
    if tuple(splits) != info.splits:
        raise ValueError(f"splits {list(splits)} do not match the schema's {list(info.splits)}")
    seen = np.concatenate([np.asarray(v) for v in splits.values()]) if splits else np.zeros(0, np.int64)
    if seen.size and (seen.min() < 0 or seen.max() >= n or len(np.unique(seen)) != len(seen)):
        raise ValueError(f"splits must hold distinct item indices in [0, {n})")
    return splits


def write_episodes(directory: Path | str, info: DatasetInfo,
                   episodes: Iterable[tuple[Mapping[str, np.ndarray], Mapping[str, Any]]],
                   splits: Mapping[str, Sequence[int]]) -> Path:
    """Write an ``episodes`` dataset (robomimic layout) to ``<directory>/dataset.h5`` atomically.

    Args:
        episodes: (per-step arrays, per-episode attributes) for each episode, streamed one at a time; the
            arrays match `info.arrays` with a leading step axis; attributes are scalars, strings or
            small arrays (seed, success flags, ...).
        splits: split name -> episode indices.
    """
    if info.layout != "episodes":
        raise ValueError(f"write_episodes needs layout 'episodes', info says {info.layout!r}")
    path = dataset_file(directory)
    total = 0
    with atomic_path(path) as tmp, h5py.File(tmp, "w", track_order=True) as f:
        data = f.create_group("data")
        count = 0
        names = {s.name for s in info.arrays}
        for i, (steps, attrs) in enumerate(episodes):
            where = f"write_episodes, episode {i}"
            if set(steps) != names:
                raise ValueError(f"{where}: arrays {sorted(steps)} do not match the schema's {sorted(names)}")
            length = len(next(iter(steps.values())))
            demo = data.create_group(f"demo_{i}")
            for spec in info.arrays:
                group, _, leaf = spec.name.rpartition("/")
                _create(demo.require_group(group) if group else demo, leaf,
                        _check_array(spec, steps[spec.name], (length,), where), spec)
            demo.attrs["num_samples"] = length
            for key, value in attrs.items():
                demo.attrs[key] = value
            total += length
            count = i + 1
        data.attrs["total"] = total
        for name, idx in _check_splits(info, {k: np.asarray(v, np.int64) for k, v in splits.items()},
                                       count).items():
            _create(f.require_group("mask"), name, np.array([f"demo_{i}".encode() for i in idx], dtype="S"))
        _finish(f, info)
    return path


class StoredDataset:
    """A dataset file opened for reading, checked against its own schema.

    Use as a context manager or call `close()`. `len()` is the number of samples or episodes.
    """

    def __init__(self, path: Path | str) -> None:
        self.path = dataset_file(path)
        if not self.path.exists():
            raise DatasetError(f"{self.path}: no such dataset file")
        if not h5py.is_hdf5(self.path):
            raise DatasetError(f"{self.path}: not an HDF5 file (foreign or truncated)")
        try:
            self.file = h5py.File(self.path, "r")
        except OSError as exc:
            raise DatasetError(f"{self.path}: cannot read the HDF5 file (truncated or corrupt?): {exc}") from None
        try:
            if "mpil" not in self.file.attrs:
                raise DatasetError(f"{self.path}: not an mpil dataset (no 'mpil' metadata attribute)")
            self.info = DatasetInfo.from_json(str(self.file.attrs["mpil"]), str(self.path))
            self._validate()
        except BaseException:
            self.file.close()
            raise

    def _fail(self, message: str) -> DatasetError:
        return DatasetError(f"{self.path}: {message}")

    def _node(self, name: str) -> h5py.Dataset:
        try:
            node = self.file[name]
        except (KeyError, OSError) as exc:
            raise self._fail(f"array '{name}' is missing or unreadable ({exc})") from None
        if not isinstance(node, h5py.Dataset):
            raise self._fail(f"'{name}' is not an array")
        return node

    def _check_node(self, spec: ArraySpec, name: str, lead: tuple[int, ...]) -> None:
        node = self._node(name)
        expected = (*lead, *spec.shape)
        if node.shape != expected or node.dtype != np.dtype(spec.dtype):
            raise self._fail(f"array '{name}' is {node.dtype}{list(node.shape)}, "
                             f"the schema says {spec.dtype}{list(expected)}")

    def _validate(self) -> None:
        info = self.info
        if info.layout == "samples":
            per_item = [s for s in info.arrays if not s.shared]
            self._length = self._node(f"data/{per_item[0].name}").shape[0] if per_item else 0
            for spec in info.arrays:
                self._check_node(spec, f"{'shared' if spec.shared else 'data'}/{spec.name}",
                                 () if spec.shared else (self._length,))
        elif info.layout == "episodes":
            if "data" not in self.file:
                raise self._fail("group 'data' is missing")
            self._length = len(self.file["data"])
            for i in range(self._length):
                demo = f"data/demo_{i}"
                if demo not in self.file:
                    raise self._fail(f"episode group '{demo}' is missing")
                steps = int(self.file[demo].attrs.get("num_samples", -1))
                for spec in info.arrays:
                    self._check_node(spec, f"{demo}/{spec.name}", (steps,))
        else:
            raise self._fail(f"unknown layout {info.layout!r}")
        for split in info.splits:
            self._node(f"mask/{split}")

    def __len__(self) -> int:
        return self._length

    def __enter__(self) -> StoredDataset:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        self.file.close()

    def split(self, name: str) -> np.ndarray:
        """Indices (int64, sorted for samples) of the samples or episodes of split `name`."""
        if name not in self.info.splits:
            raise ValueError(f"unknown split {name!r}; {self.path.name} has {', '.join(self.info.splits)}")
        raw = self.file[f"mask/{name}"][()]
        if self.info.layout == "episodes":
            return np.array([int(bytes(k).decode().split("_")[-1]) for k in raw], dtype=np.int64)
        return raw.astype(np.int64)

    def shared(self, name: str) -> np.ndarray:
        """A dataset-level array (e.g. ``times``)."""
        spec = self.info.spec(name)
        if not spec.shared:
            raise ValueError(f"array {name!r} is stored per item, not shared")
        return self.file[f"shared/{name}"][()]

    def read(self, name: str, index: Any = slice(None)) -> np.ndarray:
        """Rows `index` (an int, a slice, or sorted indices) of the per-sample array `name` (samples)."""
        if self.info.layout != "samples":
            raise ValueError("read() is for the samples layout; use episode(i) for episodes")
        self.info.spec(name)
        return self.file[f"data/{name}"][index]

    def episode(self, i: int, names: Sequence[str] | None = None) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        """The per-step arrays (all, or only `names`) and the attributes of episode `i` (episodes layout).

        Reading only the arrays one needs skips the rest on disk (camera frames are most of a robot set)."""
        if self.info.layout != "episodes":
            raise ValueError("episode() is for the episodes layout; use read(name, i) for samples")
        if not 0 <= i < self._length:
            raise IndexError(f"episode {i} out of range [0, {self._length})")
        names = [s.name for s in self.info.arrays] if names is None else [self.info.spec(n).name for n in names]
        demo = self.file[f"data/demo_{i}"]
        return ({name: demo[name][()] for name in names},
                {k: v for k, v in demo.attrs.items() if k != "num_samples"})

    def verify(self) -> None:
        """Recompute the content checksum; raise DatasetError if it differs from the stored one."""
        stored = self.file.attrs.get("sha256")
        if stored is None:
            raise self._fail("no checksum stored (file not written by mpil, or not finished)")
        if _checksum(self.file, self.info.layout) != stored:
            raise self._fail("checksum mismatch: the contents changed after the file was written")

    @property
    def checksum(self) -> str:
        return str(self.file.attrs.get("sha256", ""))


def open_dataset(path: Path | str, *, verify: bool = False) -> StoredDataset:
    """Open the dataset at `path` (its folder or its `dataset.h5`), validating schema and shapes.

    Raises DatasetError naming the file for a missing, truncated or foreign file, an unknown schema version,
    or arrays whose shape or dtype disagrees with the schema; with `verify`, also on a checksum mismatch.
    """
    ds = StoredDataset(path)
    if verify:
        try:
            ds.verify()
        except BaseException:
            ds.close()
            raise
    return ds
