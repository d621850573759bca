"""Shared timing rules of every `mpil bench`: pinned threads, the load recorded, interleaved repeats, medians.

On a shared, loaded machine single timings inflate and reorder at random. The rules that make a ratio
trustworthy are the same everywhere, so they live here:

* `pinned_threads(n)` fixes torch's intra-op threads for the run (n = 1 by default in the CLIs);
* `machine_info()` records the CPU, the core count, the thread count and the load average, and
  `finish_machine_info` adds the load after the run;
* `interleave(cases, rounds, repeats)` times all cases round-robin, `rounds` times, so that a load change
  hits every case alike; `spread` summarises the samples (wall median, quartiles, extremes, per-round
  medians, and the median thread CPU time, the steadier figure on a loaded machine).
  Pin the process to cores as well where the machine is shared (`taskset -c 0 mpil bench ...`).

Compare cases only within one run, as ratios of their medians (`ratio`).
"""

from __future__ import annotations

import os
import platform
import random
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


def spread(wall: list[list[float]], cpu: list[list[float]]) -> dict:
    """Summary of per-round timing samples in s: wall-clock median, quartiles and extremes (ms), the median of
    each round, and the median thread CPU time (ms; what the case cost the core it ran on, without the time
    it waited for it on a loaded machine)."""
    ms = sorted(1e3 * s for r in wall for s in r)
    q1, _, q3 = statistics.quantiles(ms, n=4, method="inclusive") if len(ms) > 1 else (ms[0], 0, ms[0])
    return {"median_ms": statistics.median(ms), "q1_ms": q1, "q3_ms": q3, "min_ms": ms[0], "max_ms": ms[-1],
            "round_medians_ms": [1e3 * statistics.median(r) for r in wall],
            "cpu_median_ms": 1e3 * statistics.median(s for r in cpu for s in r), "samples": len(ms)}


def interleave(cases: Mapping[str, Callable[[], object]], *, rounds: int = 3, repeats: int = 10,
               budget_s: float | None = None, warmup: int = 1, seed: int = 0) -> dict[str, dict]:
    """Time every case `repeats` times per round, the cases round-robin in a new random order each round
    (so that no case always follows the same one), for `rounds` rounds.

    Each case is called `warmup` times first (lazy initialisation, caches), and once more untimed at the start
    of each round when it has several repeats. With `budget_s`, a case whose last warm-up call took longer than
    budget_s / repeats gets fewer repeats per round (at least one), so that cases taking seconds per call do
    not dominate the run (with warmup >= 2 a one-time cost of the first call, such as a lazy import, does not
    count). Returns {name: spread(...)} with the repeats per round each case got.
    """
    if rounds < 1 or repeats < 1:
        raise ValueError(f"rounds and repeats must be >= 1, got {rounds} and {repeats}")
    plan = {}
    for name, fn in cases.items():
        took = 0.0
        for _ in range(warmup):
            start = time.perf_counter()
            fn()
            took = time.perf_counter() - start
        plan[name] = (fn, repeats if budget_s is None else max(1, min(repeats, int(budget_s / max(took, 1e-9)))))
    wall: dict[str, list[list[float]]] = {name: [] for name in plan}
    cpu: dict[str, list[list[float]]] = {name: [] for name in plan}
    order, rng = list(plan), random.Random(seed)
    for _ in range(rounds):
        rng.shuffle(order)
        for name in order:
            fn, n = plan[name]
            if n > 1:
                fn()
            w, c = [], []
            for _ in range(n):
                start, start_cpu = time.perf_counter(), time.thread_time()
                fn()
                c.append(time.thread_time() - start_cpu)
                w.append(time.perf_counter() - start)
            wall[name].append(w)
            cpu[name].append(c)
    return {name: {**spread(wall[name], cpu[name]), "repeats_per_round": plan[name][1]} for name in plan}


def ratio(timings: Mapping[str, dict], numerator: str, denominator: str, key: str = "median_ms") -> float:
    """Ratio of the median times (`key`: wall "median_ms" or "cpu_median_ms") of two cases of one run."""
    return timings[numerator][key] / timings[denominator][key]
