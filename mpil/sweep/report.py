"""`mpil sweep report`: the metrics of every finished cell, aggregated over seeds into the spec's tables and
figures; written as OUT/results.json, OUT/results.md and OUT/figures/<name>.png.

results.json holds, apart from `timings`, only what the cells computed, so the same spec gives the same file
under any executor and number of jobs (tested):
  cells     {cell: {group, seed, vars, metrics}}: each metric of each cell (None where its file lacks the key)
  tables    {table: {title, stat, metrics, rows: [{group, label, seeds, metrics: {m: stats}}]}}, where stats
            are per_seed, iqm with its 95 % stratified-bootstrap interval low / high
            (`mpil.metrics.stratified_bootstrap_ci`, rliable's protocol: the runs resampled within the task),
            mean and std over the seeds
  curves    {figure: {y: {group: {x, per_seed, iqm, low, high}}}} at the x values every seed has
  environment  versions of python, torch, numpy, mujoco, lerobot, submitit, mpil; the git commit of the report
            and those the run folders recorded; the machine (CPU, cores, OS, host)
  timings   wall and CPU seconds per cell and step, and of the last `mpil sweep run`
results.md renders the tables (`format_tables`, from results.json alone, so a results page can be checked
against its stored results.json: `stale_tables`) and links the figures.
"""

from __future__ import annotations

import json
import os
import platform
import socket
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import Any

import numpy as np

from mpil.io import save_figure, write_atomic, write_json_atomic
from mpil.metrics import stratified_bootstrap_ci
from mpil.sweep.job import read_state
from mpil.sweep.plan import Plan, Unit, build_plan
from mpil.sweep.spec import Figure, Metric, Table

PACKAGES = ("torch", "numpy", "mujoco", "lerobot", "submitit", "mpil")
CURVE_REPETITIONS = 2000  # as `mpil eval rl`'s curves


def _lookup(tree: Any, key: str) -> Any:
    """The value at dotted `key` (list items by index) of a JSON tree, or None where a part is missing."""
    for part in key.split("."):
        if isinstance(tree, dict):
            tree = tree.get(part)
        elif isinstance(tree, list) and part.lstrip("-").isdigit() and -len(tree) <= int(part) < len(tree):
            tree = tree[int(part)]
        else:
            return None
    return tree


def _read_rows(path: Path) -> list[dict[str, Any]]:
    rows = []
    for n, line in enumerate(path.read_text().splitlines(), 1):
        if line.strip():
            try:
                rows.append(json.loads(line))
            except ValueError:
                raise ValueError(f"{path}: line {n} is not JSON") from None
    return rows


def read_metric(metric: Metric, path: Path) -> float | None:
    """The value of `metric` in the file `path` (see `mpil.sweep.spec.Metric`)."""
    if path.suffix == ".jsonl":
        rows = [r for r in _read_rows(path) if isinstance(r.get(metric.key), int | float)]
        if not rows:
            return None
        if metric.below is not None:
            hit = next((r for r in rows if r[metric.key] <= metric.below), None)
            return None if hit is None else _number(hit.get(metric.x), metric.scale)
        if metric.at == "last":
            return _number(rows[-1][metric.key], metric.scale)
        pick = (min if metric.at in ("min", "argmin") else max)(rows, key=lambda r: r[metric.key])
        return _number(pick.get(metric.x) if metric.at.startswith("arg") else pick[metric.key],
                       1.0 if metric.at.startswith("arg") else metric.scale)
    try:
        tree = json.loads(path.read_text())
    except ValueError:
        raise ValueError(f"{path}: not JSON") from None
    return _number(_lookup(tree, metric.key), metric.scale)


def _number(value: Any, scale: float) -> float | None:
    if isinstance(value, bool) or not isinstance(value, int | float):
        return None
    return float(value) * scale if scale != 1.0 else value


def cell_metrics(plan: Plan, unit: Unit) -> dict[str, float | None]:
    """Every metric of the spec for a finished cell; ValueError naming the cell when a file is missing."""
    values = {}
    for name, metric in plan.spec.metrics.items():
        path = Path(unit.files[metric.file])
        if not path.exists():
            raise ValueError(f"{plan.spec.path}: metrics.{name}: cell {unit.name} has no {path} (which step writes "
                             "it?)")
        values[name] = read_metric(metric, path)
    return values


def seed_stats(values: list[float]) -> dict[str, Any]:
    """IQM with its 95 % stratified-bootstrap interval, mean and std (ddof 1) of per-seed values."""
    x = np.asarray(values, dtype=float)
    iqm, low, high = stratified_bootstrap_ci(x)
    return {"per_seed": [float(v) for v in values], "iqm": iqm, "low": low, "high": high, "mean": float(x.mean()),
            "std": float(x.std(ddof=1)) if len(x) > 1 else None}


def _groups(plan: Plan, wanted: list[str]) -> list[tuple[str, list[Unit]]]:
    order: dict[str, list[Unit]] = {}
    for unit in plan.cells:
        order.setdefault(unit.group, []).append(unit)
    if wanted:
        unknown = [g for g in wanted if g not in order]
        if unknown:
            raise ValueError(f"{plan.spec.path}: groups {', '.join(unknown)} are not cell groups of the spec (known: "
                             f"{', '.join(order)})")
        return [(g, order[g]) for g in wanted]
    return list(order.items())


def _table(plan: Plan, table: Table, cells: dict[str, dict]) -> dict[str, Any]:
    rows = []
    for group, units in _groups(plan, table.groups):
        done = [u for u in units if u.name in cells]
        row: dict[str, Any] = {"group": group, "label": str(table.labels.get(group, group)),
                               "seeds": [u.seed for u in done], "cells": [u.name for u in done], "metrics": {}}
        for metric in table.metrics:
            values = [cells[u.name]["metrics"][metric] for u in done]
            values = [v for v in values if v is not None]
            row["metrics"][metric] = seed_stats(values) if values else None
        rows.append(row)
    columns = {m: plan.spec.metrics[m].label or m for m in table.metrics}
    return {"title": table.title, "stat": table.stat, "per_seed": table.per_seed, "digits": table.digits,
            "columns": columns, "rows": rows}


def _curves(plan: Plan, figure: Figure, cells: dict[str, dict]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for y in figure.y:
        out[y] = {}
        for group, units in _groups(plan, figure.groups):
            runs = []
            for unit in units:
                if unit.name not in cells:
                    continue
                path = Path(unit.files[figure.file])
                if not path.exists():
                    raise ValueError(f"{plan.spec.path}: figures.{figure.name}: cell {unit.name} has no {path}")
                rows = [r for r in _read_rows(path) if isinstance(r.get(y), int | float)
                        and isinstance(r.get(figure.x), int | float)]
                runs.append(rows)
            count = min((len(r) for r in runs), default=0)
            if count == 0:
                continue
            values = np.array([[r[y] for r in run[:count]] for run in runs], dtype=float)
            stats = [stratified_bootstrap_ci(values[:, j], repetitions=CURVE_REPETITIONS, seed=j) for j in range(count)]
            out[y][group] = {"label": str(figure.labels.get(group, group)), "x": [r[figure.x] for r in runs[0][:count]],
                             "per_seed": values.tolist(), "iqm": [s[0] for s in stats], "low": [s[1] for s in stats],
                             "high": [s[2] for s in stats]}
    return out


def environment(plan: Plan) -> dict[str, Any]:
    """Versions, git commits and the machine, for results.json."""
    from mpil.runs import git_commit

    versions: dict[str, str | None] = {"python": platform.python_version()}
    for name in PACKAGES:
        try:
            versions[name] = version(name)
        except PackageNotFoundError:
            versions[name] = None
    commits = set()
    for unit in plan.cells:
        try:
            commits.add((unit.output / "git.txt").read_text().strip())
        except OSError:
            pass
    cpu = platform.processor() or platform.machine()
    try:
        cpu = next(line.split(":", 1)[1].strip() for line in Path("/proc/cpuinfo").read_text().splitlines()
                   if line.startswith("model name"))
    except (OSError, StopIteration):
        pass
    return {"versions": versions, "git_commit": git_commit(), "run_commits": sorted(commits),
            "machine": {"cpu": cpu, "cores": os.cpu_count(), "os": platform.platform(), "host": socket.gethostname()}}


def timings(plan: Plan) -> dict[str, Any]:
    """Wall and CPU seconds of each cell's steps (from the state files) and the last run's wall time."""
    cells = {}
    for unit in plan.units:
        steps = read_state(plan.state_path(unit)).get("steps", {})
        cells[unit.name] = {name: {"wall_s": s.get("wall_s"), "cpu_s": s.get("cpu_s")} for name, s in steps.items()}
    try:
        last = json.loads((plan.out / "state" / "_last_run.json").read_text())
    except (OSError, ValueError):
        last = None
    return {"units": cells, "last_run": last}


def collect(plan: Plan, *, partial: bool = False) -> dict[str, Any]:
    """The results of the sweep as a JSON tree (see the module docstring). Cells not done are left out with
    `partial`; otherwise they are a ValueError naming them."""
    from mpil.sweep.runner import is_done

    missing = [u.name for u in plan.cells if not is_done(plan, u)]
    if missing and not partial:
        shown = ", ".join(missing[:4]) + (f" and {len(missing) - 4} more" if len(missing) > 4 else "")
        raise ValueError(f"{plan.spec.path}: {len(missing)} cell(s) not done under {plan.out} ({shown}); run "
                         "`mpil sweep run` first, or `mpil sweep report --partial`")
    cells = {u.name: {"group": u.group, "seed": u.seed, "vars": u.vars, "metrics": cell_metrics(plan, u)}
             for u in plan.cells if u.name not in missing}
    return {"spec": _relative(plan.spec.path, plan.cwd), "name": plan.spec.name, "description": plan.spec.description,
            "size": "smoke" if plan.smoke else "full", "overrides": list(plan.overrides), "missing": missing,
            "cells": cells, "tables": {t.name: _table(plan, t, cells) for t in plan.spec.tables},
            "curves": {f.name: _curves(plan, f, cells) for f in plan.spec.figures},
            "environment": environment(plan), "timings": timings(plan)}


def _relative(path: str, cwd: Path) -> str:
    """`path` relative to `cwd` where it lies below it (so results.json does not depend on how it was named)."""
    try:
        return str(Path(path).resolve().relative_to(cwd))
    except ValueError:
        return str(path)


def _fmt(value: float | None, digits: int) -> str:
    if value is None:
        return "-"
    if float(value).is_integer() and abs(value) < 1e9:  # counts (env steps, epochs): all digits, grouped
        return f"{int(value):,}"
    text = f"{value:.{digits}g}"
    return text.replace("e+0", "e").replace("e+", "e").replace("e-0", "e-")


def format_cell(stats: dict[str, Any] | None, stat: str, per_seed: bool, digits: int) -> str:
    """One table cell: IQM [low, high] or mean ± std, then the seeds' values in brackets."""
    if stats is None:
        return "-"
    values = stats["per_seed"]
    if len(values) == 1:
        return _fmt(values[0], digits)
    if stat == "iqm":
        text = f"{_fmt(stats['iqm'], digits)} [{_fmt(stats['low'], digits)}, {_fmt(stats['high'], digits)}]"
    else:
        text = f"{_fmt(stats['mean'], digits)} ± {_fmt(stats['std'], digits)}"
    if per_seed:
        text += " (" + " / ".join(_fmt(v, digits) for v in values) + ")"
    return text


def format_table(table: dict[str, Any]) -> str:
    """A results.json table as a markdown table (the rows of a results page)."""
    columns = table["columns"]
    head = "| | seeds | " + " | ".join(columns.values()) + " |"
    lines = [head, "|---" * (len(columns) + 2) + "|"]
    for row in table["rows"]:
        seeds = ", ".join(str(s) for s in row["seeds"]) if row["seeds"] else "-"
        cells = [format_cell(row["metrics"][m], table["stat"], table["per_seed"], table["digits"]) for m in columns]
        lines.append(f"| {row['label']} | {seeds} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def format_tables(results: dict[str, Any]) -> str:
    """Every table of a results.json, each under its title, as markdown."""
    parts = []
    for name, table in results["tables"].items():
        stat = ("IQM over seeds [95 % stratified-bootstrap interval]" if table["stat"] == "iqm"
                else "mean ± std over seeds")
        parts.append(f"### {table['title'] or name}\n\n*{stat}{', then each seed' if table['per_seed'] else ''}*"
                     f"\n\n{format_table(table)}")
    return "\n\n".join(parts)


def stale_tables(page: str, results: dict[str, Any]) -> list[str]:
    """The tables of a results.json whose generated markdown (`format_table`) a results page does not hold
    verbatim: a hand edit, or a table older than its results.json. [] when the page shows them all."""
    return [name for name, table in results["tables"].items() if format_table(table) not in page]


def format_markdown(results: dict[str, Any], figures: list[str]) -> str:
    """results.md: what ran, the tables, the figures, the environment."""
    env = results["environment"]
    versions = ", ".join(f"{k} {v}" for k, v in env["versions"].items() if v)
    lines = [f"# Results: {results['name']}{' (smoke size)' if results['size'] == 'smoke' else ''}", "",
             results["description"].strip(), "",
             f"Generated by `mpil sweep report {results['spec']}{' --smoke' if results['size'] == 'smoke' else ''}` "
             f"from {len(results['cells'])} cells; every number below is in results.json.", ""]
    if results["missing"]:
        lines += [f"**Partial**: {len(results['missing'])} cells not done ({', '.join(results['missing'])}).", ""]
    lines += [format_tables(results), ""]
    for name in figures:
        lines += [f"![{name}](figures/{name}.png)", ""]
    machine = env["machine"]
    lines += [f"Environment: {versions}; commit {env['git_commit']}; {machine['cpu']}, {machine['cores']} cores, "
              f"{machine['os']}.", ""]
    return "\n".join(lines)


def _plot(name: str, figure: Figure, curves: dict[str, Any], path: Path) -> Path | None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    shown = [y for y in figure.y if curves.get(y)]
    if not shown:
        return None
    fig, axes = plt.subplots(1, len(shown), figsize=(4.4 * len(shown), 3.3), squeeze=False)
    for ax, y in zip(axes[0], shown):
        for i, c in enumerate(curves[y].values()):
            for row in c["per_seed"]:
                ax.plot(c["x"], row, color=f"C{i}", lw=0.6, alpha=0.35)
            ax.plot(c["x"], c["iqm"], color=f"C{i}", label=f"{c['label']} ({len(c['per_seed'])} seeds)")
            ax.fill_between(c["x"], c["low"], c["high"], color=f"C{i}", alpha=0.2)
        ax.set(xlabel=figure.x, ylabel=y, title=figure.title if len(shown) == 1 else y)
    axes[0][0].legend(fontsize=7)
    fig.tight_layout()
    return save_figure(fig, path)


def write_report(plan: Plan, *, partial: bool = False) -> Path:
    """Write results.json, results.md and the figures of the sweep; returns the path of results.json."""
    results = collect(plan, partial=partial)
    figures = []
    for figure in plan.spec.figures:
        if _plot(figure.name, figure, results["curves"][figure.name], plan.out / "figures" / f"{figure.name}.png"):
            figures.append(figure.name)
    path = write_json_atomic(plan.out / "results.json", results)
    text = format_markdown(results, figures)
    write_atomic(plan.out / "results.md", lambda f: f.write(text.encode()))
    return path


def report_sweep(spec_path: Path | str, *, out: Path | str | None = None, smoke: bool = False,
                 overrides: list[str] | tuple[str, ...] = (), partial: bool = False) -> Path:
    """`mpil sweep report`: the report of the sweep of `spec_path` (see `write_report`)."""
    return write_report(build_plan(spec_path, out=out, smoke=smoke, overrides=overrides), partial=partial)


def comparable(results: dict[str, Any]) -> dict[str, Any]:
    """results.json without what may differ between runs of one spec (timings, the environment)."""
    return {k: v for k, v in results.items() if k not in ("timings", "environment")}
