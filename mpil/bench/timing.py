"""Shared timing rules of every `mpil bench`: pinned threads, the load recorded, interleaved repeats, medians.

On a shared, loaded machine single timings inflate and reorder at random. The rules that make a ratio
trustworthy are the same everywhere, so they live here:

* `pinned_threads(n)` fixes torch's intra-op threads for the run (n = 1 by default in the CLIs);
* `machine_info()` records the CPU, the core count, the thread count and the load average, and
  `finish_machine_info` adds the load after the run;
* `interleave(cases, rounds, repeats)` times all cases round-robin, `rounds` times, so that a load change
  hits every case alike; `spread` summarises the samples (median, quartiles, extremes, per-round medians).

Compare cases only within one run, as ratios of their medians (`ratio`).
"""

from __future__ import annotations

import os
import platform
import statistics
import time
from collections.abc import Callable, Iterator, Mapping
from contextlib import contextmanager
from pathlib import Path

import torch


def cpu_name() -> str:
    """The CPU model from /proc/cpuinfo, else what `platform` knows."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def load_average() -> list[float]:
    """The 1, 5 and 15 minute load averages (runnable processes), or [] where the OS has none."""
    try:
        return [round(x, 2) for x in os.getloadavg()]
    except OSError:
        return []


def check_threads(threads: int) -> int:
    """`threads` as an int >= 1, else a ValueError."""
    if isinstance(threads, bool) or int(threads) != threads or threads < 1:
        raise ValueError(f"threads must be an integer >= 1, got {threads!r}")
    return int(threads)


@contextmanager
def pinned_threads(threads: int) -> Iterator[int]:
    """Run the block with `threads` torch intra-op threads and restore the previous count afterwards."""
    previous = torch.get_num_threads()
    torch.set_num_threads(check_threads(threads))
    try:
        yield threads
    finally:
        torch.set_num_threads(previous)


def machine_info() -> dict:
    """CPU, cores, the torch thread count now, versions and the load average before the run."""
    return {"cpu": cpu_name(), "cores": os.cpu_count(), "threads": torch.get_num_threads(),
            "python": platform.python_version(), "torch": torch.__version__,
            "load_average_before": load_average()}


def finish_machine_info(info: dict) -> dict:
    """`info` with the load average after the run added."""
    return {**info, "load_average_after": load_average()}


def median_ms(fn: Callable[[], object], repeats: int) -> float:
    """Median wall time of `repeats` calls of `fn` in ms, after one warm-up call (one case alone; prefer
    `interleave` to compare cases)."""
    return interleave({"fn": fn}, rounds=1, repeats=repeats)["fn"]["median_ms"]


def spread(samples: list[float], rounds: list[list[float]] | None = None) -> dict:
    """Median, quartiles, extremes (ms) and count of timing samples in s; with the per-round medians."""
    ms = sorted(1e3 * s for s in samples)
    q1, _, q3 = statistics.quantiles(ms, n=4, method="inclusive") if len(ms) > 1 else (ms[0], 0, ms[0])
    out = {"median_ms": statistics.median(ms), "q1_ms": q1, "q3_ms": q3, "min_ms": ms[0], "max_ms": ms[-1],
           "samples": len(ms)}
    if rounds is not None:
        out["round_medians_ms"] = [1e3 * statistics.median(r) for r in rounds]
    return out


def interleave(cases: Mapping[str, Callable[[], object]], *, rounds: int = 3, repeats: int = 10,
               warmup: int = 1) -> dict[str, dict]:
    """Time every case `repeats` times per round, the cases round-robin, for `rounds` rounds.

    Each case is called `warmup` times first (lazy initialisation, caches). A case may map to a number of
    repeats of its own by being given as (fn, repeats), for cases that take seconds per call.
    Returns {name: spread(...)} over all rounds.
    """
    if rounds < 1 or repeats < 1:
        raise ValueError(f"rounds and repeats must be >= 1, got {rounds} and {repeats}")
    plan = {name: case if isinstance(case, tuple) else (case, repeats) for name, case in cases.items()}
    for fn, _ in plan.values():
        for _ in range(warmup):
            fn()
    per_round: dict[str, list[list[float]]] = {name: [] for name in plan}
    for _ in range(rounds):
        for name, (fn, n) in plan.items():
            samples = []
            for _ in range(n):
                start = time.perf_counter()
                fn()
                samples.append(time.perf_counter() - start)
            per_round[name].append(samples)
    return {name: spread([s for r in rs for s in r], rs) for name, rs in per_round.items()}


def ratio(timings: Mapping[str, dict], numerator: str, denominator: str) -> float:
    """Ratio of the median times of two cases of one `interleave` run."""
    return timings[numerator]["median_ms"] / timings[denominator]["median_ms"]
