"""The dataset schema: what every mpil dataset file declares about itself.

A dataset is a folder holding one HDF5 file, `dataset.h5`. Its root attribute `mpil` is a JSON document
(`DatasetInfo`): builder name and version, seed, every builder parameter, creation time, licence and
attribution, schema version, the split names, and one `ArraySpec` per stored array (name, dtype, shape,
unit, meaning). Two layouts exist (see docs/reference/data-schema.md):

* ``samples``: fixed-size samples stacked along the first axis, ``/data/<name>`` with shape (N, ...);
  dataset-level arrays (shared by all samples, such as the time grid) under ``/shared/<name>``;
  splits as sorted int64 sample indices under ``/mask/<split>``.
* ``episodes``: robomimic's layout, ``/data/demo_<i>/<name>`` with per-step arrays of shape (T_i, ...)
  (``obs/<key>``, ``actions``, ``rewards``, ``dones``, ...), per-episode facts as attributes of the demo
  group, ``/data`` attribute ``total`` (frames in all), splits as demo names (bytes) under ``/mask/<split>``.
"""

from __future__ import annotations

import json
import re
from dataclasses import asdict, dataclass, field
from typing import Any, Literal

import numpy as np

SCHEMA_VERSION = 2  # 2: a digest per array; the file checksum covers the metadata and attributes
DATASET_FILE = "dataset.h5"
Layout = Literal["samples", "episodes"]
Role = Literal["state", "action", "image", "reward", "done", "time", "label"]
_NAME = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*(/[A-Za-z_][A-Za-z0-9_]*)?$")


class DatasetError(ValueError):
    """A dataset file is missing, unreadable, foreign, of an unknown schema version, or inconsistent."""


@dataclass(frozen=True)
class ArraySpec:
    """One stored array.

    Attributes:
        name: path below the item group, e.g. ``images`` or ``obs/joint_pos`` (at most one ``/``).
        dtype: numpy dtype name, e.g. ``uint8``, ``float32``.
        shape: shape of one item (one sample, or one step of an episode), e.g. (40, 40); the leading
            item/step axis is implied. For ``shared`` arrays it is the whole shape.
        unit: physical unit (``px``, ``s``, ``rad``, ``m``, ``1`` for dimensionless, ``intensity`` for
            0-255 pixel values).
        description: what the array holds, in one sentence.
        role: how exporters treat it (``state`` -> observation.state, ``image`` -> a camera, ...), or None.
        per_step: in a samples layout, True when axis 1 of the stored array is the time axis (length of
            the shared ``times``), e.g. trajectories (N, T, 2); ignored for episodes (always per step).
        shared: a dataset-level array stored once under ``/shared`` (e.g. the time grid).
        names: optional labels of the last axis (e.g. ``["x", "y"]``), used by exporters and plots.
        camera: for ``image`` arrays, the camera name exporters use (``observation.images.<camera>``).
        after_step: the value is taken after the step's action (robomimic's ``next_obs/<key>``, the env's
            success flag and info), not with the state the step starts from; exporters put it under ``next.*``.
    """

    name: str
    dtype: str
    shape: tuple[int, ...]
    unit: str
    description: str
    role: Role | None = None
    per_step: bool = False
    shared: bool = False
    names: tuple[str, ...] | None = None
    camera: str | None = None
    after_step: bool = False

    def __post_init__(self) -> None:
        if not _NAME.match(self.name):
            raise ValueError(f"array name {self.name!r} must be an identifier, optionally 'group/identifier'")
        np.dtype(self.dtype)  # raises TypeError on unknown dtypes
        object.__setattr__(self, "shape", tuple(int(s) for s in self.shape))
        if self.names is not None:
            object.__setattr__(self, "names", tuple(self.names))


@dataclass(frozen=True)
class DatasetInfo:
    """Dataset-level metadata, stored as JSON in the root attribute ``mpil`` of `dataset.h5`.

    Attributes:
        builder / builder_version: what made the file (e.g. ``mnist`` / ``1``).
        layout: ``samples`` or ``episodes`` (module docstring).
        seed: the builder's seed. params: every builder parameter (JSON-serialisable).
        arrays: one `ArraySpec` per stored array. splits: split names, in order.
        fps: sampling rate of per-step arrays (Hz). task: a format string naming the task of an item,
            filled from the item's arrays and attributes, e.g. ``"write the digit {label}"``.
        license / attribution: terms of use and credits. created: ISO 8601 UTC time of the build.
        extra: anything else the builder records (e.g. the ProDMP fit settings).
        schema_version: version of this schema.
    """

    builder: str
    builder_version: int
    layout: Layout
    seed: int
    params: dict[str, Any]
    arrays: tuple[ArraySpec, ...]
    splits: tuple[str, ...]
    fps: float
    task: str
    license: str
    attribution: str
    created: str
    extra: dict[str, Any] = field(default_factory=dict)
    schema_version: int = SCHEMA_VERSION

    def spec(self, name: str) -> ArraySpec:
        """The spec of array `name` (KeyError naming the known arrays otherwise)."""
        for spec in self.arrays:
            if spec.name == name:
                return spec
        raise KeyError(f"no array {name!r}; arrays: {', '.join(s.name for s in self.arrays)}")

    def to_json(self) -> str:
        return json.dumps(asdict(self), sort_keys=True)

    @classmethod
    def from_json(cls, text: str, source: str) -> DatasetInfo:
        """Parse the ``mpil`` attribute; `source` (the file) names the culprit in errors."""
        try:
            raw = json.loads(text)
        except json.JSONDecodeError as exc:
            raise DatasetError(f"{source}: the 'mpil' metadata is not valid JSON ({exc})") from None
        version = raw.get("schema_version") if isinstance(raw, dict) else None
        if version != SCHEMA_VERSION:
            older = isinstance(version, int) and version < SCHEMA_VERSION
            raise DatasetError(f"{source}: unknown schema version {version!r} (this mpil reads {SCHEMA_VERSION})"
                               + ("; written by an older mpil: rebuild it" if older else ""))
        try:
            arrays = tuple(ArraySpec(**{**a, "shape": tuple(a["shape"])}) for a in raw.pop("arrays"))
            return cls(**{**raw, "arrays": arrays, "splits": tuple(raw["splits"])})
        except (KeyError, TypeError, ValueError) as exc:
            raise DatasetError(f"{source}: malformed 'mpil' metadata ({exc})") from None
