"""`mpil bench import`: how long `mpil import lerobot` takes for the box-push demos' LeRobot export, and that
the import gives the demos back exactly.

The demo set is exported once, untimed (`export_lerobot`, all arrays; a camera set's frames as PNG images, not
lossy video, so that they come back exactly), unless an existing export is given; then the import runs
`rounds` times, each a complete `import_lerobot` into a fresh temporary folder (checks, checksums, atomic
rename included), on one process with torch pinned to `threads` threads (`mpil.bench.timing`), after an
untimed read of the export's metadata that pays for importing lerobot and pyarrow. Each round records wall
time and the process's CPU time; the target is `TARGET_S` on one core. The first import is compared with the
demo set, array by array and episode by episode (through each episode's ``source_index``), under the
import's names (`lerobot_import` module docstring: the state, action and camera arrays come back under their
roles' names, the role-``time`` array ``time`` as ``obs/time``).
"""

from __future__ import annotations

import statistics
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from mpil.bench.timing import finish_machine_info, machine_info, pinned_threads
from mpil.data.lerobot_export import export_lerobot
from mpil.data.lerobot_import import import_lerobot, read_source
from mpil.data.schema import ArraySpec, DatasetInfo
from mpil.data.store import open_dataset
from mpil.io import write_json_atomic

TARGET_S = 30.0  # the import of the 225 box-push demos' export, on one core


def _source_name(spec: ArraySpec, source: DatasetInfo) -> str:
    """The store array an imported array came from: the same name, else the one of the same role (the export
    names the state, action and camera features by role), else a role-time array (``time`` -> ``obs/time``)."""
    if spec.name in {s.name for s in source.arrays}:
        return spec.name
    same = [s.name for s in source.arrays if spec.role and s.role == spec.role and s.camera == spec.camera]
    return same[0] if len(same) == 1 else spec.name.removeprefix("obs/")


def _compare(store: Path, imported: Path) -> dict[str, Any]:
    """Compare every array of every episode of `imported` with the store it was exported from; RuntimeError
    naming the first difference. Its counts."""
    with open_dataset(store) as source, open_dataset(imported) as back:
        names = {s.name: _source_name(s, source.info) for s in back.info.arrays}
        frames = 0
        for e in range(len(back)):
            steps, attrs = back.episode(e)
            original, _ = source.episode(int(attrs["source_index"]), list(names.values()))
            for name, values in steps.items():
                if not np.array_equal(values, original[names[name]]) or values.dtype != original[names[name]].dtype:
                    raise RuntimeError(f"{imported}: episode {e}, array {name!r} differs from {names[name]!r} of "
                                       f"store episode {attrs['source_index']}")
            frames += len(next(iter(steps.values())))
        return {"episodes": len(back), "frames": frames, "arrays": len(names), "exact": True}


def run_import_benchmark(out: Path | str, *, box_push: Path | str = "datasets/box_push/data",
                         lerobot: Path | str | None = None, rounds: int = 3, threads: int = 1) -> dict:
    """Time the import of the module docstring; print a table, write JSON to `out` and return it.

    Args:
        lerobot: an existing LeRobot export of `box_push` to import (default: export it first, untimed).
    """
    if rounds < 1:
        raise ValueError(f"rounds must be >= 1, got {rounds}")
    walls, cpus = [], []
    with pinned_threads(threads), tempfile.TemporaryDirectory(prefix="mpil-bench-import-") as tmp:
        info = machine_info()
        start = time.perf_counter()
        root = Path(lerobot) if lerobot else export_lerobot(box_push, Path(tmp) / "lerobot", use_videos=False,
                                                            progress=False)
        export_s = None if lerobot else time.perf_counter() - start
        read_source(root)  # imports lerobot and pyarrow, untimed
        check: dict[str, Any] = {}
        for r in range(rounds):
            target = Path(tmp) / f"r{r}"
            start, start_cpu = time.perf_counter(), time.process_time()
            path = import_lerobot(root, target, progress=False)
            walls.append(time.perf_counter() - start)
            cpus.append(time.process_time() - start_cpu)
            if not check:
                check = {**_compare(Path(box_push), path), "mib": path.stat().st_size / 2**20}
            path.unlink()
        info = finish_machine_info(info)
    payload = {"benchmark": "import", "rounds": rounds, "machine": info, "target_s": TARGET_S,
               "sources": {"box_push": str(box_push), "lerobot": str(lerobot) if lerobot else None},
               "export_s": export_s,
               "result": {**check, "wall_s": statistics.median(walls), "cpu_s": statistics.median(cpus),
                          "wall_s_rounds": walls, "cpu_s_rounds": cpus,
                          "within_target": statistics.median(cpus) <= TARGET_S}}
    write_json_atomic(Path(out), payload)
    print(format_table(payload))
    return payload


def format_table(payload: dict) -> str:
    """The result as a short text table."""
    info, r = payload["machine"], payload["result"]
    load = "/".join(f"{x:.1f}" for x in info["load_average_before"]) or "n/a"
    after = "/".join(f"{x:.1f}" for x in info.get("load_average_after", [])) or "n/a"
    return "\n".join([
        f"LeRobot import ({info['cores']} cores, load {load} before, {after} after; medians of {payload['rounds']} "
        f"round(s); one process)",
        f"{'episodes':>8} {'frames':>8} {'arrays':>6} {'wall s':>7} {'CPU s':>7} {'target s':>8} {'exact':>5} "
        f"{'store MiB':>9}",
        f"{r['episodes']:>8} {r['frames']:>8} {r['arrays']:>6} {r['wall_s']:>7.1f} {r['cpu_s']:>7.1f} "
        f"{payload['target_s']:>8.0f} {'yes' if r['exact'] else 'no':>5} {r['mib']:>9.1f}"])
