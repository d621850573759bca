"""Experiment specs: one YAML file under configs/experiments/ describes one experiment.

A spec names the cells (blocks of cw2-style `grid` / `list` expansions over config files, `seed` values
(-> `train.seed`), `set` overrides and free variables), the `steps` each cell runs (`mpil` command lines with
`{placeholders}`), the `shared` steps several cells use (e.g. a dataset built once), the `resources` a cell
needs, the `metrics` read from each cell's files, and the `tables` and `figures` that aggregate them. Its
`smoke` section shrinks every cell for tests (`--smoke`). An example (configs/experiments/smoke.yaml):

    description: two digit IL configs x two seeds on a tiny digit set built once
    vars: {per_digit: 12, epochs: 2}
    shared:
      digits: build-dataset mnist --per-digit {per_digit} --workers 1 --quiet --out {out}
    set: ["data.path={shared.digits}", "train.epochs={epochs}"]
    cells:
      - grid:
          config: [configs/il/one_digit.yaml, configs/il/one_digit_promp.yaml]
          seed: [0, 1]
    steps:
      train: train-il --config {config} {set} --out {run}
      eval: eval il {run} --quiet
    metrics:
      rmse_px: {file: "{run}/eval/metrics.json", key: by_views.1.rmse_px}
    tables:
      - {name: digits, metrics: [rmse_px]}
    smoke:
      vars: {epochs: 1}

This module reads and checks the file's structure (`load_spec`); `mpil.sweep.plan` expands it into cells. Every
error is one ValueError naming the spec file and the key.
"""

from __future__ import annotations

import dataclasses
import re
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

from mpil.config import convert, read_yaml

# placeholder names every template may use besides the spec's variables (see `mpil.sweep.plan`)
RESERVED = ("run", "out", "sweep", "shared", "set", "name", "seed", "config")
_NAME = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")
Scalar = str | int | float | bool


@dataclass
class Resources:
    """What one cell (or shared step) needs: CPU cores, GPUs, wall-clock limit (minutes), memory (GB), and
    for SLURM the partition and any further sbatch parameters (`slurm`, e.g. {account: abc, qos: short}).
    The local executors use `cpus` (cores pinned per job, torch threads); SLURM gets all of them."""

    cpus: int = 1
    gpus: int = 0
    time_min: int = 60
    mem_gb: float | None = None
    partition: str | None = None
    slurm: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.cpus < 1 or self.gpus < 0 or self.time_min < 1:
            raise ValueError(f"resources: cpus >= 1, gpus >= 0 and time_min >= 1 are needed, got cpus={self.cpus}, "
                             f"gpus={self.gpus}, time_min={self.time_min}")
        if self.mem_gb is not None and self.mem_gb <= 0:
            raise ValueError(f"resources.mem_gb must be > 0, got {self.mem_gb}")


@dataclass
class Metric:
    """One number per cell, read from a file of the cell (`file`, a template such as "{run}/eval/summary.json").

    JSON files: `key` is a dotted path (list items by index), e.g. final.success.per_run.0.
    JSONL files (one row per line, e.g. a run's metrics.jsonl): `key` is a column and `at` picks the row:
    last, or the row of the min / max of `key` (argmin / argmax give that row's `x` instead of the value);
    with `below`, the metric is the `x` of the first row whose `key` is <= `below` (None if none is).
    `scale` multiplies the value (e.g. 100 for percent); `label` heads its table column (default: its name).
    A key a cell's file lacks gives None ("-" in tables), as the likelihoods of a mean-only model."""

    file: str
    key: str
    label: str = ""
    at: Literal["last", "min", "max", "argmin", "argmax"] = "last"
    x: str = "epoch"
    below: float | None = None
    scale: float = 1.0


@dataclass
class Table:
    """Rows: the cell groups (cells equal up to their seed), in spec order, or only `groups`; columns: `metrics`.

    stat: iqm (IQM over seeds [95 % stratified-bootstrap interval]) or mean (mean ± std over seeds);
    per_seed: also the seeds' values in brackets; labels: display names of groups; digits: significant digits."""

    name: str
    metrics: list[str]
    title: str = ""
    groups: list[str] = field(default_factory=list)
    labels: dict = field(default_factory=dict)
    stat: Literal["iqm", "mean"] = "iqm"
    per_seed: bool = True
    digits: int = 3


@dataclass
class Figure:
    """Curves of `y` (columns of the JSONL `file` of each cell) against `x`: per seed (thin) and the IQM over
    seeds with its 95 % stratified-bootstrap band, one line per group; one panel per `y`."""

    name: str
    x: str
    y: list[str]
    file: str = "{run}/metrics.jsonl"
    title: str = ""
    groups: list[str] = field(default_factory=list)
    labels: dict = field(default_factory=dict)


@dataclass
class Block:
    """A block of cells: `grid` (cartesian product of its lists) times `list` (its lists zipped, equal lengths),
    each cell also carrying the block's constant `vars`. A variable holds a scalar or a list of scalars (a list
    value fills a whole command-line token: e.g. init: [--init, "{shared.il}"], or [] for none)."""

    grid: dict = field(default_factory=dict)
    list: dict = field(default_factory=dict)
    vars: dict = field(default_factory=dict)


@dataclass
class Smoke:
    """The smoke size (`--smoke`): `vars` replace the spec's and the cells' variables, `set` overrides go on every
    cell after the spec's `set` and before the cell's own, at most `seeds` seeds per block (the first ones) are
    kept, and `resources` replace the spec's."""

    vars: dict = field(default_factory=dict)
    set: list[str] = field(default_factory=list)
    seeds: int | None = None
    resources: Resources | None = None


@dataclass
class Spec:
    """A parsed experiment spec (see the module docstring); `path` is the file it came from."""

    steps: dict
    cells: list[Block]
    description: str = ""
    vars: dict = field(default_factory=dict)
    set: list[str] = field(default_factory=list)
    shared: dict = field(default_factory=dict)
    resources: Resources = field(default_factory=Resources)
    metrics: dict = field(default_factory=dict)
    tables: list[Table] = field(default_factory=list)
    figures: list[Figure] = field(default_factory=list)
    smoke: Smoke = field(default_factory=Smoke)
    path: str = ""

    @property
    def name(self) -> str:
        """The spec's name: its file stem (smoke.yaml -> smoke)."""
        return Path(self.path).stem


def _check_scalar_or_list(value: object, where: str) -> None:
    if isinstance(value, list):
        if not all(isinstance(v, Scalar) for v in value):
            raise ValueError(f"{where} must be a scalar or a list of scalars, got {value!r}")
    elif not isinstance(value, Scalar):
        raise ValueError(f"{where} must be a scalar or a list of scalars, got {value!r}")


def _check_names(mapping: dict, where: str) -> None:
    for key in mapping:
        if not isinstance(key, str) or not _NAME.fullmatch(key):
            raise ValueError(f"{where}: {key!r} is not a valid name (letters, digits, _)")


def _check_vars(mapping: dict, where: str, *, lists: bool) -> None:
    """Variables: names checked; values scalars or lists of scalars, or (lists=True: grid/list) lists of values."""
    _check_names(mapping, where)
    for key, value in mapping.items():
        at = f"{where}.{key}"
        if key in ("run", "out", "sweep", "shared"):
            raise ValueError(f"{at}: {key} is set by the sweep, not by a spec")
        if not lists:
            _check_scalar_or_list(value, at)
            continue
        if not isinstance(value, list) or not value:
            raise ValueError(f"{at} must be a non-empty list of values, got {value!r}")
        for i, item in enumerate(value):
            _check_scalar_or_list(item, f"{at}[{i}]")
        if key == "set" and not all(isinstance(v, list | str) for v in value):
            raise ValueError(f"{at}: each entry is a list of KEY=VALUE overrides, got {value!r}")


def _overrides(value: list, where: str) -> None:
    for i, item in enumerate(value):
        if not isinstance(item, str) or "=" not in item or not item.partition("=")[0].strip():
            raise ValueError(f"{where}[{i}] must be KEY=VALUE, got {item!r}")


def parse_spec(tree: object, path: str) -> Spec:
    """The `Spec` of a YAML tree; one ValueError prefixed with `path` for any error."""
    try:
        if not isinstance(tree, dict):
            raise ValueError("a spec must be a YAML mapping")
        if "path" in tree:
            raise ValueError(f"unknown key(s) path in the top level; known: {', '.join(sorted(spec_fields()))}")
        spec = convert(Spec, tree, "")
        spec.path = path
        _check_spec(spec)
        return spec
    except ValueError as e:
        raise ValueError(f"{path}: {e}") from None


def _check_spec(spec: Spec) -> None:
    """The checks `convert` cannot make: names, mappings of templates and of metrics, references between keys."""
    if not spec.steps:
        raise ValueError("steps: at least one step is needed")
    for section in ("steps", "shared"):
        mapping = getattr(spec, section)
        _check_names(mapping, section)
        for key, command in mapping.items():
            if not isinstance(command, str) or not command.strip():
                raise ValueError(f"{section}.{key} must be an mpil command line (a string), got {command!r}")
    if set(spec.steps) & set(spec.shared):
        raise ValueError(f"steps and shared share the name(s) {', '.join(sorted(set(spec.steps) & set(spec.shared)))}")
    _check_vars(spec.vars, "vars", lists=False)
    _overrides(spec.set, "set")
    if not spec.cells:
        raise ValueError("cells: at least one block (a grid, a list or vars) is needed")
    for i, block in enumerate(spec.cells):
        where = f"cells[{i}]"
        _check_vars(block.grid, f"{where}.grid", lists=True)
        _check_vars(block.list, f"{where}.list", lists=True)
        _check_vars(block.vars, f"{where}.vars", lists=False)
        both = (set(block.grid) & set(block.list)) | ((set(block.grid) | set(block.list)) & set(block.vars))
        if both:
            raise ValueError(f"{where}: {', '.join(sorted(both))} given twice (grid, list, vars)")
        lengths = {key: len(v) for key, v in block.list.items()}
        if len(set(lengths.values())) > 1:
            raise ValueError(f"{where}.list: the lists are zipped and need one length, got "
                             + ", ".join(f"{k}: {n}" for k, n in lengths.items()))
        if "set" in block.vars:
            value = block.vars["set"]
            _overrides(value if isinstance(value, list) else [value], f"{where}.vars.set")
        for key in ("grid", "list"):
            for j, entry in enumerate(getattr(block, key).get("set", [])):
                _overrides(entry if isinstance(entry, list) else [entry], f"{where}.{key}.set[{j}]")
    metrics = {}
    _check_names(spec.metrics, "metrics")
    for key, value in spec.metrics.items():
        metrics[key] = convert(Metric, value, f"metrics.{key}")
    spec.metrics = metrics
    names: set[str] = set()
    aggregates: tuple[tuple[str, Sequence[Table | Figure]], ...] = (("tables", spec.tables), ("figures", spec.figures))
    for kind, items in aggregates:
        for i, item in enumerate(items):
            if item.name in names or not _NAME.fullmatch(item.name):
                raise ValueError(f"{kind}[{i}].name {item.name!r}: names must be unique and valid (letters, digits, _)")
            names.add(item.name)
    for i, table in enumerate(spec.tables):
        unknown = [m for m in table.metrics if m not in spec.metrics]
        if unknown:
            raise ValueError(f"tables[{i}].metrics: {', '.join(unknown)} not in metrics (known: "
                             f"{', '.join(spec.metrics) or 'none'})")
        if table.digits < 1:
            raise ValueError(f"tables[{i}].digits must be >= 1, got {table.digits}")
    for i, figure in enumerate(spec.figures):
        if not figure.y:
            raise ValueError(f"figures[{i}].y: at least one column is needed")
    _check_vars(spec.smoke.vars, "smoke.vars", lists=False)
    _overrides(spec.smoke.set, "smoke.set")
    if spec.smoke.seeds is not None and spec.smoke.seeds < 1:
        raise ValueError(f"smoke.seeds must be >= 1, got {spec.smoke.seeds}")


def load_spec(path: Path | str) -> Spec:
    """Read and check the spec file `path` (one ValueError naming the file and the key for any error)."""
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"{path}: no such spec file")
    return parse_spec(read_yaml(path), str(path))


def spec_fields() -> list[str]:
    """The top-level keys a spec may have (for help texts)."""
    return [f.name for f in dataclasses.fields(Spec) if f.name != "path"]
