"""A spec expanded into units: the shared steps, then the cells, each with its command lines and hashes.

Everything that can be wrong with a spec is found here, before anything runs, as one ValueError naming the spec
file: an unknown placeholder, a variable no step uses, a missing config file, a cell whose config does not
resolve (`mpil.resolve.resolve_config` with the cell's overrides), two cells of one name, a cycle of shared steps.

Placeholders in command templates (Python `str.format` fields):
  {run}            the cell's run folder, OUT/runs/<cell>          {sweep}  the sweep's folder OUT
  {out}            a shared step's output folder, OUT/shared/<name> {shared.NAME}  that output, in a cell or step
  {config} {seed}  the cell's config file and seed                  {NAME}   any variable of the spec or cell
  {set}            the cell's overrides as `--set KEY=VALUE` tokens, later ones winning: the spec's `set`, the
                   smoke size's `set`, the cell's own `set`, train.seed=<seed>, then the command line's `--set`
                   (so the smoke size shrinks what the cells share and keeps what tells them apart; a cell
                   setting the smoke size must shrink too takes it from a variable, which `smoke.vars` replaces)
A variable whose value is a list fills a whole token (`{init}` with init: [--init, "{shared.il}"], or []).

Cell names come from their variables (readable, stable): the `name` variable if the cell has one, else the
config's file stem and the other scalar variables joined by "_"; then "_s<seed>". The cells of one group (equal
up to the seed) are one row of a table.

Hashes: each step's hash covers its command (with OUT written as $SWEEP), the resolved config of its `--config`
and `--set` tokens, the previous step's hash and the hashes of the shared steps it uses; a unit is done when its
last step finished with the current hash. The config hash (resolved configs + shared inputs) decides whether an
existing run folder can resume.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import re
import string
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from mpil.sweep.spec import Block, Figure, Resources, Spec, Table, load_spec

_FORMATTER = string.Formatter()
_SAFE = re.compile(r"[^A-Za-z0-9._+-]+")


@dataclass(frozen=True)
class Step:
    """One mpil command of a unit: `argv` are the arguments after `mpil`; `hash` chains the previous steps'."""

    name: str
    argv: tuple[str, ...]
    hash: str


@dataclass(frozen=True)
class Unit:
    """A shared step (kind "shared", name "shared.<name>") or a cell, with what runs and where it writes.

    group: the cell's name without its seed (a table row); vars: its variables (JSON values); output: the run
    folder (OUT/runs/<cell>) or the shared output (OUT/shared/<name>); needs: the shared units it uses."""

    name: str
    kind: Literal["shared", "cell"]
    group: str
    seed: int | None
    vars: dict
    steps: tuple[Step, ...]
    output: Path
    needs: tuple[str, ...]
    config_hash: str
    files: dict = field(default_factory=dict)

    @property
    def hash(self) -> str:
        """The hash of the unit's last step: what a finished unit records."""
        return self.steps[-1].hash


@dataclass
class Plan:
    """The units of one spec at one size in one sweep folder `out` (shared units first, in dependency order)."""

    spec: Spec
    out: Path
    smoke: bool
    overrides: tuple[str, ...]
    resources: Resources
    cwd: Path
    units: list[Unit] = field(default_factory=list)

    @property
    def cells(self) -> list[Unit]:
        return [u for u in self.units if u.kind == "cell"]

    @property
    def shared(self) -> list[Unit]:
        return [u for u in self.units if u.kind == "shared"]

    def state_path(self, unit: Unit) -> Path:
        """The unit's state file (`mpil.sweep.job`): OUT/state/<unit>.json."""
        return self.out / "state" / f"{unit.name}.json"

    def log_path(self, unit: Unit) -> Path:
        """The output of all the unit's steps: OUT/logs/<unit>.log."""
        return self.out / "logs" / f"{unit.name}.log"

    def lock_path(self, unit: Unit) -> Path:
        """The folder name `mpil.io.lock_dir` locks while a job works on the unit (OUT/state/.<unit>.lock)."""
        return self.out / "state" / unit.name


def default_out(spec_path: Path | str, smoke: bool) -> Path:
    """runs/sweeps/<spec stem>, or runs/sweeps/<spec stem>_smoke for the smoke size."""
    stem = Path(spec_path).stem
    return Path("runs") / "sweeps" / (f"{stem}_smoke" if smoke else stem)


def _digest(payload: Any, out: Path) -> str:
    """A short hash of `payload` with the sweep folder written as $SWEEP (a moved sweep keeps its hashes)."""
    text = json.dumps(payload, sort_keys=True, default=str).replace(str(out), "$SWEEP")
    return hashlib.sha256(text.encode()).hexdigest()[:16]


class _Shared:
    """`{shared.NAME}` in a template: the output folder of shared step NAME; records which ones were used."""

    def __init__(self, outputs: dict[str, str], where: str) -> None:
        self._outputs, self._where = outputs, where
        self.used: set[str] = set()

    def __getattr__(self, name: str) -> str:
        if name.startswith("_"):
            raise AttributeError(name)
        if name not in self._outputs:
            known = ", ".join(self._outputs) or "none"
            raise ValueError(f"{self._where}: {{shared.{name}}} names no shared step (known: {known})")
        self.used.add(name)
        return self._outputs[name]


class _Formatter:
    """Formats the templates of one unit against its values; ValueError naming `where` for a bad placeholder."""

    def __init__(self, values: dict[str, Any], shared: _Shared) -> None:
        self.values = {**values, "shared": shared}
        self.shared = shared

    def _roots(self, text: str, where: str) -> list[str]:
        try:
            fields = [f for _, f, _, _ in _FORMATTER.parse(text) if f is not None]
        except ValueError as e:
            raise ValueError(f"{where}: {text!r} is not a valid template ({e})") from None
        roots = []
        for f in fields:
            root = re.match(r"[A-Za-z_0-9]*", f)[0]  # type: ignore[index]
            if root not in self.values:
                known = ", ".join(sorted(k for k in self.values if k != "shared")) + ", shared.NAME"
                raise ValueError(f"{where}: {{{f}}} is not a variable here (known: {known})")
            roots.append(root)
        return roots

    def text(self, text: str, where: str, depth: int = 0) -> str:
        """`text` with its placeholders filled (scalar variables only; values may hold placeholders themselves)."""
        for root in self._roots(text, where):
            if isinstance(self.values[root], list):
                raise ValueError(f"{where}: {{{root}}} is a list and can only fill a whole token")
        try:
            result = text.format_map(self.values)
        except (AttributeError, IndexError, KeyError, TypeError, ValueError) as e:
            if isinstance(e, ValueError) and str(e).startswith(where):
                raise
            raise ValueError(f"{where}: cannot fill {text!r} ({type(e).__name__}: {e})") from None
        if result != text and "{" in result and depth < 3:
            return self.text(result, where, depth + 1)
        return result

    def tokens(self, token: str, where: str) -> list[str]:
        """One template token -> its tokens: a `{list variable}` alone splices its items, else one token."""
        match = re.fullmatch(r"\{([A-Za-z_][A-Za-z_0-9]*)\}", token)
        if match and isinstance(self.values.get(match[1]), list):
            return [self.text(str(item), where) for item in self.values[match[1]]]
        return [self.text(token, where)]

    def command(self, template: str, where: str) -> tuple[str, ...]:
        import shlex

        try:
            parts = shlex.split(template)
        except ValueError as e:
            raise ValueError(f"{where}: cannot split {template!r} into arguments ({e})") from None
        return tuple(t for part in parts for t in self.tokens(part, where))


def _config_args(argv: tuple[str, ...]) -> tuple[str | None, list[str]]:
    """The `--config` value and the `--set` values of an mpil command line."""
    config, sets = None, []
    it = iter(enumerate(argv))
    for i, arg in it:
        for flag in ("--config", "--set"):
            value = None
            if arg == flag and i + 1 < len(argv):
                value = argv[i + 1]
                next(it, None)
            elif arg.startswith(flag + "="):
                value = arg[len(flag) + 1:]
            if value is not None:
                if flag == "--config":
                    config = value
                else:
                    sets.append(value)
    return config, sets


class _Resolver:
    """Resolved configs of the commands' `--config` / `--set` (cached); errors name the spec, unit and step."""

    def __init__(self, spec_path: str, cwd: Path) -> None:
        self.spec_path, self.cwd = spec_path, cwd
        self.cache: dict[tuple, dict] = {}

    def __call__(self, argv: tuple[str, ...], where: str) -> dict | None:
        from mpil.resolve import resolve_config

        config, sets = _config_args(argv)
        if config is None:
            return None
        key = (config, tuple(sets))
        if key not in self.cache:
            path = Path(config) if Path(config).is_absolute() else self.cwd / config
            if not path.is_file():
                raise ValueError(f"{self.spec_path}: {where}: config {config}: no such file")
            try:
                kind, tree = resolve_config(path, sets)
            except ValueError as e:
                raise ValueError(f"{self.spec_path}: {where}: the config does not resolve: {e}") from None
            self.cache[key] = {"kind": kind, "config": tree}
        return self.cache[key]


def _expand_block(block: Block) -> list[dict[str, Any]]:
    """The variable sets of a block: vars, then each zipped `list` entry, then each `grid` combination."""
    lists = [dict(zip(block.list, values)) for values in zip(*block.list.values())] or [{}]
    grids = [dict(zip(block.grid, values)) for values in itertools.product(*block.grid.values())] or [{}]
    return [{**block.vars, **entry, **combo} for entry in lists for combo in grids]


def _as_overrides(value: Any) -> list[str]:
    if value is None:
        return []
    return [str(v) for v in value] if isinstance(value, list) else [str(value)]


def _safe(text: str) -> str:
    return _SAFE.sub("-", text).strip("-") or "cell"


def _cell_name(values: dict[str, Any], order: list[str], fmt: _Formatter, where: str) -> tuple[str, str]:
    """(name, group) of a cell from its variables (see the module docstring)."""
    if "name" in values:
        group = _safe(fmt.text(str(values["name"]), where))
    else:
        parts = []
        for key in order:
            value = values[key]
            if key in ("seed", "set", "name") or isinstance(value, list):
                continue
            parts.append(Path(str(value)).stem if key == "config" else str(value))
        group = _safe("_".join(parts)) if parts else "cell"
    seed = values.get("seed")
    return (f"{group}_s{seed}" if seed is not None else group), group


def _used_roots(spec: Spec) -> set[str]:
    """Every variable name any template of the spec refers to (for the unused-variable check)."""
    texts = [*spec.steps.values(), *spec.shared.values(), *spec.set, *spec.smoke.set,
             *(m.file for m in spec.metrics.values()), *(str(v) for v in spec.vars.values())]
    for block in spec.cells:
        for mapping in (block.vars, *({k: v} for k, vs in block.list.items() for v in vs),
                        *({k: v} for k, vs in block.grid.items() for v in vs)):
            for value in mapping.values():
                texts += [str(v) for v in value] if isinstance(value, list) else [str(value)]
    roots = set()
    for text in texts:
        try:
            roots |= {re.match(r"[A-Za-z_0-9]*", f)[0] for _, f, _, _ in _FORMATTER.parse(text)  # type: ignore[index]
                      if f is not None}
        except ValueError:
            continue  # reported with its place when it is formatted
    return roots


def _check_used(spec: Spec) -> None:
    """A variable no template uses is most likely a typo (e.g. `seeds:` for `seed:`): one line naming it."""
    used = _used_roots(spec)
    uses_set = "set" in used
    places = [("vars", spec.vars)] + [(f"cells[{i}].{kind}", getattr(b, kind)) for i, b in enumerate(spec.cells)
                                      for kind in ("vars", "list", "grid")]
    for where, mapping in places:
        for key in mapping:
            if key in ("seed", "set") and not uses_set:
                raise ValueError(f"{spec.path}: {where}.{key}: no step uses {{set}}, so the cells' {key} would be "
                                 "ignored; add {set} to the step that trains")
            if key in ("seed", "set", "name"):
                continue
            if key not in used:
                raise ValueError(f"{spec.path}: {where}.{key}: no step, shared step or other variable uses {{{key}}}"
                                 f" (a typo? the names with a meaning of their own: seed, set, name, config)")
    known = set(spec.vars) | {k for b in spec.cells for k in (*b.vars, *b.list, *b.grid)}
    for key in spec.smoke.vars:
        if key not in known:
            raise ValueError(f"{spec.path}: smoke.vars.{key}: not a variable of the spec (known: "
                             f"{', '.join(sorted(known)) or 'none'})")


def _order_shared(spec: Spec, deps: dict[str, set[str]]) -> list[str]:
    """The shared steps in an order where each comes after the ones it uses; ValueError for a cycle."""
    done: list[str] = []
    left = dict(deps)
    while left:
        ready = [n for n, d in left.items() if d <= set(done)]
        if not ready:
            raise ValueError(f"{spec.path}: shared: {', '.join(sorted(left))} use each other in a cycle")
        for name in ready:
            done.append(name)
            del left[name]
    return done


def build_plan(spec_path: Path | str, *, out: Path | str | None = None, smoke: bool = False,
               overrides: list[str] | tuple[str, ...] = (), cwd: Path | str | None = None) -> Plan:
    """Load the spec `spec_path` and expand it into the units of a sweep in `out` (default: `default_out`).

    `overrides` (KEY=VALUE) go on every cell's config after the spec's own; `smoke` selects the smoke size.
    Config paths in commands are relative to `cwd` (default: the current folder), where the steps run."""
    spec = load_spec(spec_path)
    cwd = Path(cwd or Path.cwd()).resolve()
    out = Path(out) if out is not None else default_out(spec_path, smoke)
    out = (out if out.is_absolute() else cwd / out).resolve()
    for item in overrides:
        if "=" not in item or not item.partition("=")[0].strip():
            raise ValueError(f"--set expects KEY=VALUE, got {item!r}")
    _check_used(spec)
    resources = spec.smoke.resources if smoke and spec.smoke.resources is not None else spec.resources
    plan = Plan(spec, out, smoke, tuple(overrides), resources, cwd)
    smoke_vars = dict(spec.smoke.vars) if smoke else {}
    resolver = _Resolver(spec.path, cwd)
    base = {"sweep": str(out), **spec.vars, **smoke_vars}
    outputs = {name: str(out / "shared" / name) for name in spec.shared}

    # shared steps: their dependencies first, then their commands and hashes
    commands: dict[str, tuple[str, ...]] = {}
    deps: dict[str, set[str]] = {}
    for name, template in spec.shared.items():
        where = f"shared.{name}"
        ns = _Shared(outputs, f"{spec.path}: {where}")
        fmt = _Formatter({**base, "out": outputs[name]}, ns)
        commands[name] = fmt.command(template, f"{spec.path}: {where}")
        deps[name] = set(ns.used) - {name}
        if name in ns.used:
            raise ValueError(f"{spec.path}: {where} uses its own output {{shared.{name}}}; use {{out}}")
    hashes: dict[str, str] = {}
    for name in _order_shared(spec, deps):
        argv = commands[name]
        resolved = resolver(argv, f"shared.{name}")
        inputs = {d: hashes[d] for d in sorted(deps[name])}
        step_hash = _digest({"argv": argv, "config": resolved, "shared": inputs}, out)
        hashes[name] = step_hash
        plan.units.append(Unit(f"shared.{name}", "shared", name, None, {}, (Step(name, argv, step_hash),),
                               out / "shared" / name, tuple(f"shared.{d}" for d in sorted(deps[name])),
                               _digest({"config": resolved, "shared": inputs}, out)))

    # cells
    seen: dict[str, str] = {}
    for b, block in enumerate(spec.cells):
        order = [*block.vars, *block.list, *block.grid]
        combos = _expand_block(block)
        if smoke and spec.smoke.seeds is not None and "seed" in block.grid:
            keep = set(block.grid["seed"][:spec.smoke.seeds])
            combos = [c for c in combos if c.get("seed") in keep]
        for c, combo in enumerate(combos):
            where = f"cells[{b}] cell {c}"
            values = {**spec.vars, **combo, **{k: v for k, v in smoke_vars.items() if k in combo or k in spec.vars}}
            seed = values.get("seed")
            if seed is not None and (isinstance(seed, bool) or not isinstance(seed, int)):
                raise ValueError(f"{spec.path}: {where}: seed must be an integer, got {seed!r}")
            if "config" in values and not isinstance(values["config"], str):
                raise ValueError(f"{spec.path}: {where}: config must be a file name, got {values['config']!r}")
            ns = _Shared(outputs, f"{spec.path}: {where}")
            # the name from the spec's own values, so that the smoke size keeps the cells' names
            named = {**spec.vars, **combo}
            name, group = _cell_name(named, order, _Formatter({"sweep": str(out), **named}, ns),
                                     f"{spec.path}: {where}")
            fmt = _Formatter({**base, **values}, ns)
            where = f"cell {name}"
            if name in seen:
                raise ValueError(f"{spec.path}: {seen[name]} and {where.replace('cell ', 'another cell ')} have the "
                                 f"same name {name!r}; give the cells a distinguishing variable or a `name`")
            seen[name] = f"cell {name}"
            run = out / "runs" / name
            sets = [*spec.set, *(spec.smoke.set if smoke else []), *_as_overrides(values.get("set")),
                    *([f"train.seed={seed}"] if seed is not None else []), *overrides]
            sets = [fmt.text(s, f"{spec.path}: {where}: set") for s in sets]
            fmt.values.update(run=str(run), out=str(run), set=[t for s in sets for t in ("--set", s)],
                              seed=seed if seed is not None else "", config=values.get("config", ""))
            steps, previous, configs = [], "", []
            for step_name, template in spec.steps.items():
                argv = fmt.command(template, f"{spec.path}: {where}: steps.{step_name}")
                resolved = resolver(argv, f"{where}, step {step_name}")
                configs.append(resolved)
                inputs = {d: hashes[d] for d in sorted(ns.used)}
                previous = _digest({"argv": argv, "config": resolved, "previous": previous, "shared": inputs}, out)
                steps.append(Step(step_name, argv, previous))
            files = {}  # the metrics' and figures' files of this cell
            for what, template in [*((f"metrics.{k}", m.file) for k, m in spec.metrics.items()),
                                   *((f"figures.{f.name}", f.file) for f in spec.figures)]:
                path = Path(fmt.text(template, f"{spec.path}: {what}.file"))
                files[template] = str(path if path.is_absolute() else run / path)
            plain = {k: v for k, v in values.items() if k != "set" and (k in combo)}
            inputs = {d: hashes[d] for d in sorted(ns.used)}
            plan.units.append(Unit(name, "cell", group, seed, plain, tuple(steps), run,
                                   tuple(f"shared.{d}" for d in inputs),
                                   _digest({"configs": configs, "shared": inputs}, out), files))
    _check_groups(plan)
    return plan


def _check_groups(plan: Plan) -> None:
    """The groups and labels that tables and figures name must be groups of the cells (a typo shows before
    anything runs, not in the report hours later)."""
    groups = {u.group for u in plan.cells}
    aggregates: tuple[tuple[str, Sequence[Table | Figure]], ...] = (("tables", plan.spec.tables),
                                                                    ("figures", plan.spec.figures))
    for kind, items in aggregates:
        for i, item in enumerate(items):
            for key, names in (("groups", item.groups), ("labels", list(item.labels))):
                unknown = [g for g in names if g not in groups]
                if unknown:
                    raise ValueError(f"{plan.spec.path}: {kind}[{i}].{key}: {', '.join(map(str, unknown))} not a group "
                                     f"of the cells (groups: {', '.join(sorted(groups))})")
