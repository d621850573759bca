"""The HDF5 episode store: atomic, checksummed writers and a validating reader (layouts in `schema`).

Writers build the whole file under a temporary name in the target folder and rename it onto
``<dir>/dataset.h5`` only once it is complete and its checksums are stored, so a killed build leaves nothing
under the final name. Arrays are chunked and gzip-compressed (with byte shuffling), which keeps files
small and reads fast.

Integrity: every array carries the SHA-256 of its contents (dtype, shape, bytes) in its attribute ``sha256``,
computed from the values written; the root attribute ``sha256`` (the file checksum) is a SHA-256 over those
digests, the ``mpil`` metadata (all of it but the build time ``created``, so two builds of one recipe share
their checksum) and the episode and ``/data`` attributes. Both are independent of compression settings and of
the h5py version. The reader checks the file checksum at open, which reads no array data, and each array's
digest when the array is first read, so a reader pays only for hashing what it uses, and an edited value,
a NaN written into a file, or an edited attribute is refused before it reaches a model or an export.
"""

from __future__ import annotations

import hashlib
import json
import re
from collections.abc import Iterable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from mpil.data.schema import DATASET_FILE, ArraySpec, DatasetError, DatasetInfo
from mpil.io import atomic_path, lock_dir, remove_stale_temporaries, temporaries

_CHUNK_BYTES = 1 << 18  # ~256 KiB chunks: large enough to compress well, small enough for random access
_DIGEST = "sha256"  # attribute of every array (its contents) and of the root (the file checksum)
_DEMO = re.compile(r"demo_(\d+)")


def dataset_file(path: Path | str) -> Path:
    """The HDF5 file of a dataset given as its folder or as the file itself."""
    path = Path(path)
    return path / DATASET_FILE if path.is_dir() or not path.suffix else path


def leftovers(path: Path | str) -> list[Path]:
    """Temporary files that killed writers left beside the dataset file at `path` (folder or file)."""
    return [t.path for t in temporaries(dataset_file(path)) if not t.alive]


def describe_leftovers(paths: Sequence[Path]) -> str:
    """One phrase naming leftover temporaries and their size, for messages and `mpil dataset info`."""
    size = sum(p.stat().st_size for p in paths if p.is_file()) / 2**20
    return (f"{len(paths)} leftover{'s' if len(paths) > 1 else ''} of a killed build "
            f"({', '.join(p.name for p in paths)}; {size:.1f} MiB), removed by the next build into this folder")


@contextmanager
def dataset_output(path: Path | str, purpose: str = "build-dataset") -> Iterator[Path]:
    """Hold the output of a build for the block: lock it (`mpil.io.lock_dir`: a second build into the same
    folder fails at once, naming the owner) and remove the temporaries killed builds left there."""
    with lock_dir(path, purpose):
        remove_stale_temporaries(dataset_file(path))
        yield Path(path)


def _digest(value: np.ndarray) -> str:
    """SHA-256 of an array's dtype, shape and bytes."""
    value = np.asarray(value)
    digest = hashlib.sha256(f"{value.dtype.str}{value.shape}".encode())
    digest.update(value.tobytes())  # C order whatever the memory layout
    return digest.hexdigest()


def _plain(value: Any) -> Any:
    """JSON form of numpy scalars and arrays read back from HDF5 attributes."""
    return value.tolist() if isinstance(value, np.generic | np.ndarray) else str(value)


def _attrs_text(node: h5py.Group) -> str:
    """The attributes of a group as canonical JSON (as read back, so writer and reader agree)."""
    return json.dumps(dict(node.attrs), sort_keys=True, default=_plain)


def _file_checksum(info_json: str, records: Mapping[str, str]) -> str:
    """The file checksum: the metadata without its build time, then `records` (node -> digest or attributes)."""
    meta = json.loads(info_json)
    meta.pop("created", None)  # when a file was built is not what it holds
    digest = hashlib.sha256(json.dumps(meta, sort_keys=True).encode())
    for name in sorted(records):
        digest.update(f"\0{name}\0{records[name]}".encode())
    return digest.hexdigest()


def _chunks(shape: tuple[int, ...], dtype: np.dtype) -> tuple[int, ...] | None:
    if not shape or shape[0] == 0:
        return None
    item = max(1, int(np.prod(shape[1:], dtype=np.int64)) * dtype.itemsize)
    return (max(1, min(shape[0], _CHUNK_BYTES // item)), *shape[1:])


def _create(group: h5py.Group, name: str, value: np.ndarray, records: dict[str, str],
            spec: ArraySpec | None = None) -> None:
    """Store one array with its digest, and record the digest for the file checksum."""
    value = np.asarray(value)
    ds = group.create_dataset(name, data=value, chunks=_chunks(value.shape, value.dtype),
                              compression="gzip" if value.size else None,
                              compression_opts=4 if value.size else None, shuffle=bool(value.size))
    if spec is not None:
        ds.attrs["unit"] = spec.unit
        ds.attrs["description"] = spec.description
    ds.attrs[_DIGEST] = records[ds.name.lstrip("/")] = _digest(value)


def _check_array(spec: ArraySpec, value: np.ndarray, lead: tuple[int, ...], where: str) -> np.ndarray:
    value = np.asarray(value)
    expected = (*lead, *spec.shape)
    if value.shape != expected:
        raise ValueError(f"{where}: array {spec.name!r} has shape {value.shape}, schema says {expected}")
    if value.dtype != np.dtype(spec.dtype):
        raise ValueError(f"{where}: array {spec.name!r} has dtype {value.dtype}, schema says {spec.dtype}")
    if value.dtype.kind in "fc":
        bad = ~np.isfinite(value)
        if bad.any():  # a NaN in a dataset poisons every loss and statistic computed from it, silently
            raise ValueError(f"{where}: array {spec.name!r} holds {int(bad.sum())} NaN or infinite values "
                             f"(the first at index {tuple(int(i) for i in np.argwhere(bad)[0])}); not stored")
    return value


def _finish(f: h5py.File, info: DatasetInfo, records: dict[str, str]) -> None:
    f.attrs["mpil"] = info.to_json()
    f.attrs[_DIGEST] = _file_checksum(info.to_json(), records)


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
    records: dict[str, str] = {}
    with atomic_path(path) as tmp, h5py.File(tmp, "w", track_order=True) as f:
        for spec in info.arrays:
            _create(f.require_group("shared" if spec.shared else "data"), spec.name, checked[spec.name], records,
                    spec)
        for name, idx in index.items():
            _create(f.require_group("mask"), name, idx, records)
        _finish(f, info, records)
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
    records: dict[str, str] = {}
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
                        _check_array(spec, steps[spec.name], (length,), where), records, spec)
            demo.attrs["num_samples"] = length
            for key, value in attrs.items():
                demo.attrs[key] = value
            records[f"data/demo_{i}@attrs"] = _attrs_text(demo)
            total += length
            count = i + 1
        data.attrs["total"] = total
        records["data@attrs"] = _attrs_text(data)
        for name, idx in _check_splits(info, {k: np.asarray(v, np.int64) for k, v in splits.items()},
                                       count).items():
            _create(f.require_group("mask"), name, np.array([f"demo_{i}".encode() for i in idx], dtype="S"), records)
        _finish(f, info, records)
    return path


class StoredDataset:
    """A dataset file opened for reading, checked against its own schema and checksums (see `open_dataset`).

    Use as a context manager or call `close()`. `len()` is the number of samples or episodes.
    """

    def __init__(self, path: Path | str, *, verify: bool | None = None) -> None:
        self.path = dataset_file(path)
        if not self.path.exists():
            left = leftovers(self.path)
            note = f"; the folder holds {describe_leftovers(left)}" if left else ""
            raise DatasetError(f"{self.path}: no such dataset file{note}")
        if not h5py.is_hdf5(self.path):
            raise DatasetError(f"{self.path}: not an HDF5 file (foreign or truncated)")
        try:
            self.file = h5py.File(self.path, "r")
        except OSError as exc:
            raise DatasetError(f"{self.path}: cannot read the HDF5 file (truncated or corrupt?): {exc}") from None
        self._checks = verify is not False
        self._records: dict[str, str] = {}  # what the file checksum covers: array -> digest, group -> attributes
        self._verified: set[str] = set()  # arrays whose digest matched in this handle
        try:
            if "mpil" not in self.file.attrs:
                raise DatasetError(f"{self.path}: not an mpil dataset (no 'mpil' metadata attribute)")
            self.info = DatasetInfo.from_json(str(self.file.attrs["mpil"]), str(self.path))
            self._validate()
            if self._checks:
                self._check_file_checksum()
            # the masks' digests are checked after their contents: a wrong index is the clearer message
            self._splits = {name: self._split_indices(name) for name in self.info.splits}
            self._check_disjoint()
            self._verify_nodes([f"mask/{name}" for name in self.info.splits])
            if verify:
                self.verify()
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

    def _record_digest(self, name: str, node: h5py.Dataset) -> None:
        if self._checks:
            digest = node.attrs.get(_DIGEST)
            if digest is None:
                raise self._fail(f"array '{name}' has no checksum (not written by mpil, or not finished)")
            self._records[name] = str(digest)

    def _check_node(self, spec: ArraySpec, name: str, lead: tuple[int, ...]) -> None:
        node = self._node(name)
        expected = (*lead, *spec.shape)
        if node.shape != expected or node.dtype != np.dtype(spec.dtype):
            raise self._fail(f"array '{name}' is {node.dtype}{list(node.shape)}, "
                             f"the schema says {spec.dtype}{list(expected)}")
        self._record_digest(name, node)

    def _group_attrs(self, name: str) -> h5py.AttributeManager:
        group = self.file[name]
        if self._checks:
            self._records[f"{name}@attrs"] = _attrs_text(group)
        return group.attrs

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
            self._group_attrs("data")
            self._length = len(self.file["data"])
            for i in range(self._length):
                demo = f"data/demo_{i}"
                if demo not in self.file:
                    raise self._fail(f"episode group '{demo}' is missing")
                steps = int(self._group_attrs(demo).get("num_samples", -1))
                for spec in info.arrays:
                    self._check_node(spec, f"{demo}/{spec.name}", (steps,))
        else:
            raise self._fail(f"unknown layout {info.layout!r}")
        for split in info.splits:
            self._record_digest(f"mask/{split}", self._node(f"mask/{split}"))

    def _check_file_checksum(self) -> None:
        stored = self.file.attrs.get(_DIGEST)
        if stored is None:
            raise self._fail("no checksum stored (file not written by mpil, or not finished)")
        if _file_checksum(str(self.file.attrs["mpil"]), self._records) != stored:
            raise self._fail("checksum mismatch: the metadata or attributes changed after the file was written")

    def _read(self, name: str, index: Any = ()) -> np.ndarray:
        """Rows `index` of the array `name`; on its first read the whole array is read and its digest checked."""
        node = self.file[name]
        if not self._checks or name in self._verified:
            return node[index]
        whole = node[()]
        if _digest(whole) != self._records[name]:
            raise self._fail(f"array '{name}' changed after the file was written (its checksum does not match)")
        self._verified.add(name)
        return whole[index]

    def _split_indices(self, name: str) -> np.ndarray:
        """The validated indices of split `name`: integers (samples) or demo names (episodes) of stored items."""
        raw = self.file[f"mask/{name}"][()]
        if self.info.layout == "episodes":
            if raw.dtype.kind != "S":
                raise self._fail(f"split {name!r} holds {raw.dtype} values, not episode names demo_<i>")
            matches = [_DEMO.fullmatch(bytes(k).decode(errors="replace")) for k in raw]
            bad = next((bytes(k) for k, m in zip(raw, matches) if m is None), None)
            if bad is not None:
                raise self._fail(f"split {name!r} holds {bad!r}, not an episode name demo_<i>")
            index = np.array([int(m[1]) for m in matches if m is not None], dtype=np.int64)  # none is None
        elif raw.dtype.kind in "iu":
            index = np.sort(raw.astype(np.int64))
        else:
            raise self._fail(f"split {name!r} holds {raw.dtype} values, not item indices")
        outside = index[(index < 0) | (index >= self._length)]
        if outside.size:
            item = f"demo_{outside[0]}" if self.info.layout == "episodes" else f"index {outside[0]}"
            raise self._fail(f"split {name!r} holds {item}, outside the {self._length} stored items")
        if len(np.unique(index)) != len(index):
            raise self._fail(f"split {name!r} holds an item twice")
        return index

    def _check_disjoint(self) -> None:
        seen: dict[int, str] = {}
        for name, index in self._splits.items():
            for i in index.tolist():
                if i in seen:
                    raise self._fail(f"splits {seen[i]!r} and {name!r} share item {i}")
                seen[i] = name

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
        return self._splits[name].copy()

    def shared(self, name: str) -> np.ndarray:
        """A dataset-level array (e.g. ``times``)."""
        spec = self.info.spec(name)
        if not spec.shared:
            raise ValueError(f"array {name!r} is stored per item, not shared")
        return self._read(f"shared/{name}")

    def read(self, name: str, index: Any = slice(None)) -> np.ndarray:
        """Rows `index` (an int, a slice, or sorted indices) of the per-sample array `name` (samples)."""
        if self.info.layout != "samples":
            raise ValueError("read() is for the samples layout; use episode(i) for episodes")
        self.info.spec(name)
        return self._read(f"data/{name}", index)

    def episode(self, i: int, names: Sequence[str] | None = None) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        """The per-step arrays (all, or only `names`) and the attributes of episode `i` (episodes layout).

        Reading only the arrays one needs skips the rest on disk (camera frames are most of a robot set)."""
        if self.info.layout != "episodes":
            raise ValueError("episode() is for the episodes layout; use read(name, i) for samples")
        if not 0 <= i < self._length:
            raise IndexError(f"episode {i} out of range [0, {self._length})")
        names = [s.name for s in self.info.arrays] if names is None else [self.info.spec(n).name for n in names]
        demo = f"data/demo_{i}"
        return ({name: self._read(f"{demo}/{name}") for name in names},
                {k: v for k, v in self.file[demo].attrs.items() if k != "num_samples"})

    def _array_nodes(self, names: Iterable[str] | None) -> list[str]:
        """The HDF5 arrays that hold the schema arrays `names` (all by default), in every episode."""
        specs = self.info.arrays if names is None else [self.info.spec(n) for n in names]
        if self.info.layout == "episodes":
            return [f"data/demo_{i}/{s.name}" for i in range(self._length) for s in specs]
        return [f"{'shared' if s.shared else 'data'}/{s.name}" for s in specs]

    def verify(self, names: Iterable[str] | None = None) -> None:
        """Check the file checksum and the digests of the arrays `names` (all by default) now; raise
        DatasetError naming the first array (or the metadata) that changed after the file was written."""
        if not self._checks:
            raise ValueError(f"{self.path} was opened with verify=False")
        self._check_file_checksum()
        self._verify_nodes(self._array_nodes(names))

    def _verify_nodes(self, nodes: Iterable[str]) -> None:
        if self._checks:
            for node in nodes:
                self._read(node, slice(0, 0))  # checks the whole array, returns nothing

    @property
    def checksum(self) -> str:
        """The file checksum (root attribute ``sha256``): the same for two builds of one recipe."""
        return str(self.file.attrs.get(_DIGEST, ""))


def open_dataset(path: Path | str, *, verify: bool | None = None) -> StoredDataset:
    """Open the dataset at `path` (its folder or its `dataset.h5`), validating schema, shapes and split masks.

    Raises DatasetError naming the file for a missing (mentioning what a killed build left), truncated or
    foreign file, an unknown schema version, arrays whose shape or dtype disagrees with the schema, and split
    masks that name items outside the file or share items. Integrity (see the module docstring):

    * ``verify=None`` (default): the file checksum (metadata and attributes) now, and each array's digest
      when the array is first read, so every value a caller gets has been checked;
    * ``verify=True``: every array now as well (what `mpil dataset info` does);
    * ``verify=False``: no checksums at all (to look at a damaged file).
    """
    return StoredDataset(path, verify=verify)
