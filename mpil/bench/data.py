"""`mpil bench data`: build time of the digit dataset per worker count, its size and fit error, export speed.

Each worker count builds the same dataset (same seed and parameters) into a temporary folder; the
1-worker build is the baseline of the run. The content checksums of all builds must agree (the build is
independent of the worker count), which the benchmark checks before it reports. The LeRobot export is
timed on the first `export_episodes` digits, with all arrays and with the image and label only.
"""

from __future__ import annotations

import os
import platform
import tempfile
import time
from pathlib import Path

from mpil.builders.mnist import MnistConfig, build_mnist
from mpil.data.store import open_dataset
from mpil.io import write_json_atomic


def run_data_benchmark(out: Path, *, per_digit: int = 2000, workers: tuple[int, ...] = (1, 2), seed: int = 0,
                       export_episodes: int = 20) -> dict:
    """Build, time and export; print a table and write JSON to `out` (see the module docstring)."""
    from mpil.data.lerobot_export import export_lerobot

    cfg = MnistConfig(per_digit=per_digit, seed=seed)
    load_before = os.getloadavg()  # timings mean little on a busy machine: record how busy it was
    builds = []
    with tempfile.TemporaryDirectory(prefix="mpil-bench-data-") as tmp:
        for w in workers:
            start = time.perf_counter()
            path = build_mnist(Path(tmp) / f"w{w}", cfg, workers=w, progress=False)
            seconds = time.perf_counter() - start
            with open_dataset(path) as ds:
                rmse = ds.read("fit_rmse")
                builds.append({"workers": w, "seconds": seconds, "file_mib": path.stat().st_size / 2**20,
                               "sha256": ds.checksum, "fit_rmse_mean_px": float(rmse.mean()),
                               "fit_rmse_max_px": float(rmse.max())})
        if len({b["sha256"] for b in builds}) != 1:
            raise RuntimeError(f"builds with workers {workers} differ: {[b['sha256'][:12] for b in builds]}")
        exports = []
        episodes = min(export_episodes, cfg.num_samples)
        for label, arrays in (("all arrays", None), ("image + label", ["images", "labels"])):
            start = time.perf_counter()
            export_lerobot(Path(tmp) / f"w{workers[0]}", Path(tmp) / f"lerobot-{len(exports)}",
                           max_episodes=episodes, arrays=arrays, progress=False)
            seconds = time.perf_counter() - start
            exports.append({"arrays": label, "episodes": episodes, "seconds": seconds,
                            "seconds_per_episode": seconds / episodes,
                            "projected_full_hours": seconds / episodes * cfg.num_samples / 3600})
    base = builds[0]["seconds"]
    payload = {
        "benchmark": "data", "samples": cfg.num_samples, "seed": seed,
        "machine": {"cpu": _cpu_name(), "cores": os.cpu_count(), "python": platform.python_version(),
                    "load_average_before": load_before, "load_average_after": os.getloadavg()},
        "builds": [{**b, "speedup_vs_first": base / b["seconds"]} for b in builds],
        "exports": exports,
    }
    write_json_atomic(out, payload)
    print(_table(payload))
    return payload


def _cpu_name() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def _table(payload: dict) -> str:
    load = payload["machine"]["load_average_before"][0]
    lines = [f"mnist build, {payload['samples']} samples ({payload['machine']['cores']} cores, load {load:.1f})",
             f"{'workers':>8} {'seconds':>9} {'speedup':>8} {'MiB':>7} {'fit RMSE mean/max px':>22}"]
    for b in payload["builds"]:
        lines.append(f"{b['workers']:>8} {b['seconds']:>9.1f} {b['speedup_vs_first']:>8.2f} {b['file_mib']:>7.1f} "
                     f"{b['fit_rmse_mean_px']:>11.3f} / {b['fit_rmse_max_px']:.3f}")
    lines.append("LeRobot export")
    for e in payload["exports"]:
        lines.append(f"  {e['arrays']:<14} {e['episodes']} episodes {e['seconds']:.1f} s "
                     f"({e['seconds_per_episode']:.2f} s/episode; all {payload['samples']}: "
                     f"~{e['projected_full_hours']:.1f} h)")
    return "\n".join(lines)
