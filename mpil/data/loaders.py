"""Readers of the store for training: torch Datasets and the Hugging Face `datasets` view.

`SampleDataset` and `EpisodeDataset` read lazily: each process opens the HDF5 file on its first item
(h5py handles must not cross a fork), so they work with multi-worker DataLoaders. Items are dicts of
tensors keyed by array name; uint8 images stay uint8 (convert on the device). Every reader checks the
arrays it hands out against their stored digests once, at construction (`StoredDataset.verify`), and
refuses a file whose contents or metadata changed after it was written.
"""

from __future__ import annotations

import os
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch.utils.data import Dataset

from mpil.data.schema import DatasetInfo
from mpil.data.store import StoredDataset, open_dataset


class _LazyFile:
    """Opens the dataset once per process; remembers the split and the arrays to read, checked once here."""

    def __init__(self, path: Path | str, split: str | None, keys: Sequence[str] | None) -> None:
        with open_dataset(path) as ds:
            self.path = ds.path
            self.info: DatasetInfo = ds.info
            self.indices = ds.split(split) if split is not None else np.arange(len(ds))
            per_item = [s.name for s in ds.info.arrays if not s.shared]
            self.keys = tuple(per_item if keys is None else keys)
            for key in self.keys:
                if key not in per_item:
                    raise ValueError(f"{self.path}: no per-item array {key!r}; arrays: {', '.join(per_item)}")
            ds.verify(self.keys)
            self.shared = {s.name: torch.from_numpy(ds.shared(s.name)) for s in ds.info.arrays if s.shared}
        self._file: StoredDataset | None = None
        self._pid = -1

    @property
    def file(self) -> StoredDataset:
        if self._file is None or self._pid != os.getpid():
            self._file = StoredDataset(self.path, verify=False)  # verified in __init__; items are read row by row
            self._pid = os.getpid()
        return self._file

    def __getstate__(self) -> dict[str, Any]:  # DataLoader workers get a copy without the open handle
        return {**self.__dict__, "_file": None, "_pid": -1}


class SampleDataset(Dataset[dict[str, torch.Tensor]]):
    """Samples of a ``samples`` dataset, e.g. the digits: ``ds[i]["images"]`` is (40, 40) uint8.

    Args:
        path: the dataset folder or its `dataset.h5`.
        split: ``train``, ``valid``, ``test`` (the dataset's split names) or None for all samples.
        keys: the per-sample arrays to return (default all). Shared arrays such as ``times`` are in
            `shared`, not in the items.
        in_memory: read the split's arrays once at construction (fast random access for small datasets).
    """

    def __init__(self, path: Path | str, split: str | None = None, keys: Sequence[str] | None = None,
                 *, in_memory: bool = False) -> None:
        self._src = _LazyFile(path, split, keys)
        if self._src.info.layout != "samples":
            raise ValueError(f"{self._src.path}: layout is {self._src.info.layout!r}; use EpisodeDataset")
        self._cache: dict[str, np.ndarray] | None = None
        if in_memory:
            self._cache = {k: self._src.file.read(k, self._src.indices) for k in self._src.keys}

    @property
    def info(self) -> DatasetInfo:
        return self._src.info

    @property
    def shared(self) -> dict[str, torch.Tensor]:
        """Dataset-level arrays (e.g. ``times``, (T,) s)."""
        return self._src.shared

    def __len__(self) -> int:
        return len(self._src.indices)

    def __getitem__(self, i: int) -> dict[str, torch.Tensor]:
        if not -len(self) <= i < len(self):
            raise IndexError(f"sample {i} out of range for {len(self)} samples")
        if self._cache is not None:
            return {k: torch.from_numpy(np.asarray(v[i])) for k, v in self._cache.items()}
        row = int(self._src.indices[i])
        return {k: torch.from_numpy(np.asarray(self._src.file.read(k, row))) for k in self._src.keys}


class EpisodeDataset(Dataset[dict[str, torch.Tensor]]):
    """Whole episodes of an ``episodes`` dataset: ``ds[i]["obs/joint_pos"]`` is (T_i, 7).

    Episodes differ in length, so batch them with a collate function that pads or crops.
    """

    def __init__(self, path: Path | str, split: str | None = None, keys: Sequence[str] | None = None) -> None:
        self._src = _LazyFile(path, split, keys)
        if self._src.info.layout != "episodes":
            raise ValueError(f"{self._src.path}: layout is {self._src.info.layout!r}; use SampleDataset")

    @property
    def info(self) -> DatasetInfo:
        return self._src.info

    def __len__(self) -> int:
        return len(self._src.indices)

    def __getitem__(self, i: int) -> dict[str, torch.Tensor]:
        steps, _ = self._src.file.episode(int(self._src.indices[i]), self._src.keys)
        return {k: torch.from_numpy(steps[k]) for k in self._src.keys}


def to_hf_dataset(path: Path | str, split: str | None = None, cache_dir: str | None = None) -> Any:
    """The dataset as a Hugging Face `datasets.Dataset`, one row per sample or episode.

    Arrays keep their dtype and shape (`datasets.Array2D`/`Array3D`, or `Sequence` for vectors; the step
    axis of episodes is variable). Rows are written once to the Arrow cache (`cache_dir`, default the
    Hugging Face cache) and memory-mapped from then on.
    """
    import datasets

    with open_dataset(path) as ds:
        info, file, checksum = ds.info, ds.path, ds.checksum
        indices = (ds.split(split) if split is not None else np.arange(len(ds))).tolist()
        ds.verify([s.name for s in info.arrays if not s.shared])  # also when the rows come from the Arrow cache
    episodic = info.layout == "episodes"
    features = {}
    for spec in (s for s in info.arrays if not s.shared):
        shape = ((None,) if episodic else ()) + spec.shape
        features[spec.name] = _hf_feature(shape, spec.dtype)
    return datasets.Dataset.from_generator(
        _hf_rows, features=datasets.Features(features), cache_dir=cache_dir,
        gen_kwargs={"path": str(file), "indices": indices, "fingerprint": checksum},
    )


def _hf_feature(shape: tuple[int | None, ...], dtype: str) -> Any:
    import datasets

    if len(shape) == 0:
        return datasets.Value(dtype)
    if len(shape) == 1:
        return datasets.List(datasets.Value(dtype), length=shape[0] if shape[0] is not None else -1)
    kinds = {2: datasets.Array2D, 3: datasets.Array3D, 4: datasets.Array4D, 5: datasets.Array5D}
    if len(shape) not in kinds:
        raise ValueError(f"arrays of {len(shape)} dimensions have no Hugging Face feature type")
    return kinds[len(shape)](shape=shape, dtype=dtype)


def _hf_rows(path: str, indices: list[int], fingerprint: str) -> Iterator[dict[str, Any]]:
    # `fingerprint` only makes the Arrow cache key change when the file's contents change.
    with open_dataset(path, verify=False) as ds:  # to_hf_dataset has just verified it
        names = [s.name for s in ds.info.arrays if not s.shared]
        for i in indices:
            if ds.info.layout == "episodes":
                yield ds.episode(i, names)[0]
            else:
                yield {k: ds.read(k, i) for k in names}
