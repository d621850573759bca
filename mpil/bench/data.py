"""`mpil bench data`: build time of the digit dataset per worker count, its size and fit error.

Each worker count builds the same dataset (same seed and parameters) into a temporary folder, the worker
counts in turn for `rounds` rounds (the shared rules of `mpil.bench.timing`: pinned torch threads, the load
average recorded, medians and spread); the first worker count is the baseline of the run. The content
checksums of all builds must agree (the build is independent of the worker count), which the benchmark checks
before it reports. The LeRobot export has a benchmark of its own, `mpil bench export` (`mpil.bench.export`).
"""

from __future__ import annotations

import statistics
import tempfile
import time
from pathlib import Path
from typing import Any

from mpil.bench.timing import finish_machine_info, machine_info, pinned_threads
from mpil.builders.mnist import MnistConfig, build_mnist
from mpil.data.store import open_dataset
from mpil.io import write_json_atomic


def run_data_benchmark(out: Path, *, per_digit: int = 2000, workers: tuple[int, ...] = (1, 2), seed: int = 0,
                       rounds: int = 1, threads: int = 1) -> dict:
    """Build and time; print a table and write JSON to `out` (see the module docstring)."""
    if rounds < 1:
        raise ValueError(f"rounds must be >= 1, got {rounds}")
    cfg = MnistConfig(per_digit=per_digit, seed=seed)
    seconds: dict[int, list[float]] = {w: [] for w in workers}
    builds: dict[tuple[int, int], dict[str, Any]] = {}  # (workers, round) -> the build's facts
    with pinned_threads(threads), tempfile.TemporaryDirectory(prefix="mpil-bench-data-") as tmp:
        info = machine_info()  # timings mean little on a busy machine: record how busy it was
        for r in range(rounds):
            for w in workers:
                start = time.perf_counter()
                path = build_mnist(Path(tmp) / f"r{r}-w{w}", cfg, workers=w, progress=False)
                seconds[w].append(time.perf_counter() - start)
                with open_dataset(path) as ds:
                    rmse = ds.read("fit_rmse")
                    builds[w, r] = {"workers": w, "file_mib": path.stat().st_size / 2**20, "sha256": ds.checksum,
                                    "fit_rmse_mean_px": float(rmse.mean()), "fit_rmse_max_px": float(rmse.max())}
        info = finish_machine_info(info)
    if len({b["sha256"] for b in builds.values()}) != 1:
        raise RuntimeError(f"builds with workers {workers} differ: {[b['sha256'][:12] for b in builds.values()]}")
    median = {w: statistics.median(s) for w, s in seconds.items()}
    base = median[workers[0]]
    payload = {
        "benchmark": "data", "samples": cfg.num_samples, "seed": seed, "rounds": rounds,
        "machine": info,
        "builds": [{**builds[w, 0], "seconds": median[w], "seconds_rounds": seconds[w],
                    "speedup_vs_first": base / median[w]} for w in workers],
    }
    write_json_atomic(out, payload)
    print(_table(payload))
    return payload


def _table(payload: dict) -> str:
    info = payload["machine"]
    load = "/".join(f"{x:.1f}" for x in info["load_average_before"]) or "n/a"
    lines = [f"mnist build, {payload['samples']} samples ({info['cores']} cores, {info['threads']} torch thread(s), "
             f"load {load}; medians of {payload['rounds']} round(s))",
             f"{'workers':>8} {'seconds':>9} {'speedup':>8} {'MiB':>7} {'fit RMSE mean/max px':>22}"]
    for b in payload["builds"]:
        lines.append(f"{b['workers']:>8} {b['seconds']:>9.1f} {b['speedup_vs_first']:>8.2f} {b['file_mib']:>7.1f} "
                     f"{b['fit_rmse_mean_px']:>11.3f} / {b['fit_rmse_max_px']:.3f}")
    return "\n".join(lines)
