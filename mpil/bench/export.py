"""`mpil bench export`: LeRobot export speed, lerobot's own per-frame writer as the baseline of the same run.

Cases, each a complete `export_lerobot` into a fresh temporary folder (lock, checks, atomic rename included):

* on the first `episodes` items of each set: the baseline ``save_episode`` writer (lerobot's own
  `LeRobotDataset.save_episode` for every episode: the export as it was before the table writer) on one
  process, and the ``tables`` writer on each worker count of `workers`;
* with `full`, the ``tables`` writer over the whole set (the digits capped at `full_digits`) on each worker
  count: the figures of the targets (the 225 box-push demos in <= 60 s, the 20,000 digits in <= 15 min on
  2 cores). Every full export is loaded back with `LeRobotDataset` and its episode and frame counts checked.

Sets: the box-push demos (all arrays; no cameras in the default build) and the digits with the image, the
label and the state (``arrays=("images", "labels")``). The cases run in a new random order in each of `rounds`
rounds (the shared rules of `mpil.bench.timing`: torch threads pinned, the load average recorded, medians);
one export of one item per set runs first, untimed, so that no case pays for importing lerobot. Each case
records wall time and CPU time (this process, all threads, plus its finished child processes: the workers).
A case the export refuses (several workers for the digits' image features) is recorded as refused.
"""

from __future__ import annotations

import json
import random
import resource
import shutil
import statistics
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from mpil.bench.timing import finish_machine_info, machine_info, pinned_threads
from mpil.data.lerobot_export import export_lerobot, load_lerobot
from mpil.data.store import open_dataset
from mpil.io import write_json_atomic

DIGIT_ARRAYS = ("images", "labels")  # the state (the pen trajectory) comes with every export


def _cpu_s() -> float:
    """CPU seconds (user + system) of this process, all threads, and of its finished, waited-for children."""
    own = resource.getrusage(resource.RUSAGE_SELF)
    children = resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + children.ru_utime + children.ru_stime


def _timed_export(source: Path, out: Path, **options: Any) -> tuple[float, float]:
    """Wall and CPU seconds of one export of `source` into the new folder `out` (removed afterwards)."""
    start, start_cpu = time.perf_counter(), _cpu_s()
    export_lerobot(source, out, progress=False, **options)
    wall, cpu = time.perf_counter() - start, _cpu_s() - start_cpu
    return wall, cpu


def run_export_benchmark(out: Path | str, *, box_push: Path | str = "datasets/box_push/data",
                         digits: Path | str = "datasets/mnist/data", episodes: int = 20,
                         workers: Sequence[int] = (1, 2), full: bool = False, full_digits: int | None = None,
                         rounds: int = 1, threads: int = 1, seed: int = 0) -> dict:
    """Time the cases of the module docstring; print a table, write JSON to `out` and return it."""
    if episodes < 1 or rounds < 1 or not workers or min(workers) < 1:
        raise ValueError(f"episodes, rounds and workers must be >= 1, got {episodes}, {rounds}, {list(workers)}")
    sets: dict[str, tuple[Path, dict[str, Any]]] = {"box_push": (Path(box_push), {}),
                                                    "digits": (Path(digits), {"arrays": DIGIT_ARRAYS})}
    cases = []
    for name, (source, options) in sets.items():
        with open_dataset(source) as ds:
            size = len(ds)
        cases.append((name, "save_episode", 1, min(episodes, size), options))
        cases += [(name, "tables", w, min(episodes, size), options) for w in workers]
        if full:
            whole = size if name == "box_push" or full_digits is None else min(full_digits, size)
            cases += [(name, "tables", w, whole, options) for w in workers]
    samples: dict[int, dict[str, list[float]]] = {i: {"wall_s": [], "cpu_s": []} for i in range(len(cases))}
    checks: dict[int, dict] = {}
    refused: dict[int, str] = {}
    rng = random.Random(seed)
    with pinned_threads(threads), tempfile.TemporaryDirectory(prefix="mpil-bench-export-") as tmp:
        info = machine_info()
        for name, (source, options) in sets.items():  # imports and first-use costs, untimed
            export_lerobot(source, Path(tmp) / f"warm-{name}", max_episodes=1, progress=False, **options)
        for r in range(rounds):
            order = list(range(len(cases)))
            rng.shuffle(order)
            for i in order:
                name, writer, w, count, options = cases[i]
                if i in refused:
                    continue
                target = Path(tmp) / f"r{r}-case{i}"
                try:
                    wall, cpu = _timed_export(sets[name][0], target, max_episodes=count, writer=writer, workers=w,
                                              **options)
                except ValueError as exc:  # e.g. several workers for image features
                    refused[i] = str(exc)
                    continue
                samples[i]["wall_s"].append(wall)
                samples[i]["cpu_s"].append(cpu)
                if i not in checks:  # the export must load, with every episode and frame
                    checks[i] = _check(target, count)
                shutil.rmtree(target)
        info = finish_machine_info(info)
    results: list[dict[str, Any]] = []
    for i, (name, writer, w, count, _) in enumerate(cases):
        if i in refused:
            results.append({"set": name, "writer": writer, "workers": w, "episodes": count, "refused": refused[i]})
            continue
        wall, cpu = statistics.median(samples[i]["wall_s"]), statistics.median(samples[i]["cpu_s"])
        results.append({"set": name, "writer": writer, "workers": w, "episodes": count,
                        "frames": checks[i]["frames"], "wall_s": wall, "cpu_s": cpu,
                        "wall_s_rounds": samples[i]["wall_s"], "cpu_s_rounds": samples[i]["cpu_s"],
                        "episodes_per_s": count / wall, "loaded": checks[i]})
    timed = [r for r in results if "refused" not in r]
    for row in timed:  # speed-ups against the baseline of the same set and size
        base = next((b for b in timed if b["set"] == row["set"] and b["writer"] == "save_episode"
                     and b["episodes"] == row["episodes"]), None)
        row["speedup_wall"] = base["wall_s"] / row["wall_s"] if base else None
        row["speedup_cpu"] = base["cpu_s"] / row["cpu_s"] if base else None
    payload = {"benchmark": "export", "rounds": rounds, "machine": info, "digit_arrays": list(DIGIT_ARRAYS),
               "sources": {k: str(v[0]) for k, v in sets.items()}, "results": results}
    write_json_atomic(Path(out), payload)
    print(format_table(payload))
    return payload


def _check(root: Path, episodes: int) -> dict:
    """Load an export with `LeRobotDataset` and check its episode count; its episode and frame counts."""
    lr = load_lerobot(root)
    if lr.num_episodes != episodes:
        raise RuntimeError(f"{root}: {lr.num_episodes} episodes loaded, {episodes} exported")
    info = json.loads((root / "meta" / "info.json").read_text())
    if len(lr) != info["total_frames"]:
        raise RuntimeError(f"{root}: {len(lr)} frames loaded, info.json says {info['total_frames']}")
    return {"episodes": lr.num_episodes, "frames": len(lr), "mib": _size_mib(root)}


def _size_mib(root: Path) -> float:
    return sum(f.stat().st_size for f in root.rglob("*") if f.is_file()) / 2**20


def format_table(payload: dict) -> str:
    """The results as a text table, one line per case."""
    info = payload["machine"]
    load = "/".join(f"{x:.1f}" for x in info["load_average_before"]) or "n/a"
    after = "/".join(f"{x:.1f}" for x in info.get("load_average_after", [])) or "n/a"
    lines = [f"LeRobot export ({info['cores']} cores, load {load} before, {after} after; medians of "
             f"{payload['rounds']} round(s); CPU = this process and its workers)",
             f"{'set':<9} {'writer':<13} {'workers':>7} {'episodes':>8} {'frames':>9} {'wall s':>8} {'CPU s':>8} "
             f"{'episodes/s':>10} {'x wall':>7} {'x CPU':>7}"]
    for r in payload["results"]:
        if "refused" in r:
            lines.append(f"{r['set']:<9} {r['writer']:<13} {r['workers']:>7} {r['episodes']:>8}  refused: "
                         f"{r['refused'].split(':')[0]} (image features)")
            continue
        speed = (f"{r['speedup_wall']:>7.1f} {r['speedup_cpu']:>7.1f}" if r["speedup_wall"] is not None
                 else f"{'':>7} {'':>7}")
        lines.append(f"{r['set']:<9} {r['writer']:<13} {r['workers']:>7} {r['episodes']:>8} {r['frames']:>9} "
                     f"{r['wall_s']:>8.1f} {r['cpu_s']:>8.1f} {r['episodes_per_s']:>10.1f} {speed}")
    return "\n".join(lines)

