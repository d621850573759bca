"""Where the jobs run: a local process pool, or submitit (its local executor here, SLURM job arrays on a cluster).

* local: `--jobs N` spawned worker processes (`mpil.workers.worker_pool`, dying with the sweep; N = 1 runs in
  the sweep process), each job pinned to its own cores (`os.sched_setaffinity`) with one thread per core.
* submitit-local: submitit's LocalExecutor: every job is pickled, run as a subprocess by submitit and its result
  collected through submitit's files, the same path as on SLURM; at most N at a time (`map_array` per wave of N).
* slurm: submitit's SlurmExecutor: one `map_array` call per phase = one SLURM job array with the spec's
  resources and `%N` array parallelism (`slurm_parameters`, `sbatch_script` show the sbatch file it submits).
  No scheduler of our own: SLURM queues, places and limits the tasks.

Every executor runs `mpil.sweep.job.run_job` and reports each `Outcome` through a callback as it arrives.
"""

from __future__ import annotations

import importlib.util
import os
import shutil
import time
from collections.abc import Callable, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, wait
from concurrent.futures.process import BrokenProcessPool
from pathlib import Path
from typing import Any

from mpil.sweep.job import Job, Outcome, run_job, tail
from mpil.sweep.spec import Resources

EXECUTORS = ("local", "submitit-local", "slurm")
Report = Callable[[Job, Outcome], None]
Start = Callable[[Job], None]


def check_executor(name: str) -> None:
    """One-line ValueError when executor `name` is unknown or cannot run here (before anything runs)."""
    if name not in EXECUTORS:
        raise ValueError(f"unknown executor {name!r} (known: {', '.join(EXECUTORS)})")
    if name == "local":
        return
    if importlib.util.find_spec("submitit") is None:
        raise ValueError(f"--executor {name} needs submitit, which is not installed: pip install 'mpil[cluster]'")
    if name == "slurm" and (shutil.which("sbatch") is None or shutil.which("srun") is None):
        raise ValueError("--executor slurm: no SLURM on this machine (sbatch/srun not found); "
                         "--executor submitit-local runs the same submitit jobs here")


def usable_cores() -> list[int]:
    """The cores this process may run on (all of os.cpu_count() where affinity is unknown)."""
    try:
        return sorted(os.sched_getaffinity(0))
    except AttributeError:
        return list(range(os.cpu_count() or 1))


def core_slots(jobs: int, cpus: int) -> list[tuple[int, ...]]:
    """`jobs` sets of `cpus` cores each, taken in turn from the usable cores (wrapping round when there are
    fewer cores than jobs x cpus: jobs then share cores, but each still gets its own set)."""
    cores = usable_cores()
    return [tuple(cores[(slot * cpus + k) % len(cores)] for k in range(cpus)) for slot in range(jobs)]


def run_local(jobs: Sequence[Job], parallel: int, cpus: int, report: Report, start: Start) -> None:
    """Run `jobs` on `parallel` local worker processes, each job pinned to its slot's cores."""
    from mpil.workers import worker_pool

    slots = core_slots(parallel, cpus)
    pending = list(jobs)
    pool = worker_pool(parallel)
    if pool is None:  # one job at a time: in this process (its steps are subprocesses anyway)
        previous = _affinity()
        try:
            for job in pending:
                job = job.with_cores(slots[0])
                start(job)
                report(job, run_job(job))
        finally:
            _set_affinity(previous)
        return
    running: dict[Future, tuple[Job, int]] = {}
    free = list(range(parallel))
    try:
        while pending or running:
            while pending and free:
                slot = free.pop(0)
                job = pending.pop(0).with_cores(slots[slot])
                start(job)
                running[pool.submit(run_job, job)] = (job, slot)
            finished, _ = wait(running, return_when=FIRST_COMPLETED)
            broken = False
            for future in finished:
                job, slot = running.pop(future)
                free.append(slot)
                try:
                    outcome = future.result()
                except Exception as e:  # a worker that died (killed, out of memory): the unit failed
                    broken = broken or isinstance(e, BrokenProcessPool)
                    outcome = Outcome(job.name, "failed", returncode=None,
                                      tail=(*tail(job.log), f"the job's worker process ended: {type(e).__name__}: {e}"))
                report(job, outcome)
            if broken:  # a dead worker breaks the whole pool: the others' jobs failed with it; start a new one
                pool.shutdown(wait=False, cancel_futures=True)
                fresh = worker_pool(parallel)
                assert fresh is not None  # parallel > 1 here: worker_pool gave a pool above
                pool = fresh
    except BaseException:
        # an interrupt: end the workers now (their steps die with them; the run folders resume next time)
        for process in list(getattr(pool, "_processes", {}).values()):
            process.terminate()
        pool.shutdown(wait=False, cancel_futures=True)
        raise
    pool.shutdown()


def _affinity() -> set[int] | None:
    try:
        return os.sched_getaffinity(0)
    except AttributeError:
        return None


def _set_affinity(cores: set[int] | None) -> None:
    if cores:
        try:
            os.sched_setaffinity(0, cores)
        except OSError:
            pass


def slurm_parameters(resources: Resources, *, name: str, parallel: int, threads: int | None = None) -> dict[str, Any]:
    """The parameters of submitit's SlurmExecutor for the jobs of one sweep: one array task per unit, at most
    `parallel` at a time, each with the spec's resources (`time` in minutes, `cpus_per_task`, `gpus_per_node`,
    `mem`, `partition`, and the spec's `resources.slurm` as extra `#SBATCH` lines), one thread per CPU."""
    threads = threads or resources.cpus
    params: dict[str, Any] = {"job_name": f"mpil-sweep-{name}", "time": resources.time_min,
                              "cpus_per_task": resources.cpus, "array_parallelism": parallel,
                              "setup": [f"export {v}={threads}" for v in ("OMP_NUM_THREADS", "MKL_NUM_THREADS")]}
    if resources.gpus:
        params["gpus_per_node"] = resources.gpus
    if resources.mem_gb is not None:
        params["mem"] = f"{int(resources.mem_gb * 1024)}MB"
    if resources.partition:
        params["partition"] = resources.partition
    if resources.slurm:
        params["additional_parameters"] = {str(k): v for k, v in resources.slurm.items()}
    return params


def sbatch_script(params: dict[str, Any], folder: Path | str, count: int) -> str:
    """The sbatch file submitit writes for an array of `count` jobs with `params` (`slurm_parameters`); needs no
    cluster (submitit's own generator, as `SlurmExecutor` calls it)."""
    import shlex
    import sys

    from submitit.slurm.slurm import _make_sbatch_string

    command = " ".join([shlex.quote(sys.executable), "-u -m submitit.core._submit", shlex.quote(str(folder))])
    return _make_sbatch_string(command=command, folder=folder, map_count=count, **params)


def run_submitit(jobs: Sequence[Job], executor: str, folder: Path, resources: Resources, *, name: str, parallel: int,
                 report: Report, start: Start, poll_s: float = 0.5) -> None:
    """Run `jobs` through submitit: `submitit-local` in waves of `parallel` local jobs (each pinned to its slot's
    cores), `slurm` as one job array. Waits for every job and reports each outcome as it arrives."""
    import submitit

    if executor == "slurm":
        ex: Any = submitit.SlurmExecutor(folder=folder)
        ex.update_parameters(**slurm_parameters(resources, name=name, parallel=parallel))
        waves = [[job.with_cores(None) for job in jobs]]
    else:
        ex = submitit.LocalExecutor(folder=folder)
        ex.update_parameters(timeout_min=resources.time_min)
        slots = core_slots(parallel, resources.cpus)
        waves = [[job.with_cores(slots[i]) for i, job in enumerate(jobs[k:k + parallel])]
                 for k in range(0, len(jobs), parallel)]
    for wave in waves:
        for job in wave:
            start(job)
        submitted = list(zip(wave, ex.map_array(run_job, wave)))
        try:
            while submitted:
                left = []
                for job, handle in submitted:
                    if not handle.done():
                        left.append((job, handle))
                        continue
                    try:
                        outcome = handle.result()
                    except Exception as e:  # the job process died (timeout, killed): submitit's own log
                        lines = tuple(str(e).strip().splitlines()[-5:])
                        outcome = Outcome(job.name, "failed", tail=(*tail(job.log, 8), *lines))
                    report(job, outcome)
                submitted = left
                if submitted:
                    time.sleep(poll_s)
        except BaseException:
            if executor != "slurm":  # local jobs end with the sweep; SLURM's run on (`mpil sweep status`)
                for _, handle in submitted:
                    handle.cancel(check=False)
            raise
