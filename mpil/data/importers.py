"""What `mpil import lerobot` and `mpil import robomimic` share: the metadata of an imported dataset and its
atomic, checksummed write into the episode store (the layout the robot-demo builders write, `schema`).

Foreign datasets record no units, seeds or builder parameters: an imported array's unit is `UNIT` (pixel
values: ``intensity``), its description names the source feature or key, and the metadata's ``params`` and
``extra`` say where the data came from.
"""

from __future__ import annotations

import contextlib
import re
from collections.abc import Iterable, Mapping, Sequence
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np

from mpil.data.schema import ArraySpec, DatasetInfo
from mpil.data.store import dataset_file, dataset_output, write_episodes
from mpil.io import package_version

UNIT = "unspecified"  # what an imported array's unit is when the source does not say (LeRobot, robomimic never do)
IMPORT_VERSION = 1  # builder_version of imported datasets: bumped when the mapping of a source changes


def identifier(text: str) -> str:
    """`text` as a name part the store accepts (`ArraySpec`): characters other than ASCII letters, digits and
    ``_`` become ``_``, and a leading digit gets a ``_`` before it."""
    text = re.sub(r"\W", "_", text, flags=re.ASCII)
    return f"_{text}" if not text or text[0].isdigit() else text


def imported_info(builder: str, *, params: dict[str, Any], arrays: Sequence[ArraySpec], splits: Sequence[str],
                  fps: float, task: str, license: str, attribution: str, extra: dict[str, Any]) -> DatasetInfo:
    """The metadata of a dataset imported by `builder` (``lerobot``, ``robomimic``): episodes layout, seed 0
    (nothing was drawn), built now."""
    return DatasetInfo(builder=builder, builder_version=IMPORT_VERSION, layout="episodes", seed=0, params=params,
                       arrays=tuple(arrays), splits=tuple(splits), fps=float(fps), task=task, license=license,
                       attribution=attribution, created=datetime.now(UTC).isoformat(timespec="seconds"),
                       extra={"mpil_version": package_version(), **extra})


def write_imported(out: Path | str, info: DatasetInfo,
                   episodes: Iterable[tuple[Mapping[str, np.ndarray], Mapping[str, Any]]],
                   splits: Mapping[str, Sequence[int]], *, force: bool = False) -> Path:
    """Write an imported dataset to ``<out>/dataset.h5`` with `write_episodes` (atomic, checksummed); return
    the file.

    An existing dataset at `out` is refused unless `force` (an import replaces data that may not be rebuilt
    from a recipe, unlike `mpil build-dataset`'s output). `out` is locked meanwhile (`dataset_output`); a
    failure leaves no dataset file, and no `out` folder where there was none.
    """
    out = Path(out)
    created = not out.exists()
    try:
        with dataset_output(out, f"import {info.builder}"):
            if dataset_file(out).exists() and not force:
                raise ValueError(f"--out {out} already holds a dataset ({dataset_file(out).name}); "
                                 "pass --force to replace it")
            return write_episodes(out, info, episodes, splits)
    except BaseException:
        if created:
            with contextlib.suppress(OSError):  # only if empty: never remove what someone else put there
                out.rmdir()
        raise
