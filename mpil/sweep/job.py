"""One job: the steps of one unit (a cell or a shared step) run in order, its state kept in files.

`run_job` is the function every executor runs (in-process, in a local pool worker, or pickled by submitit into a
local subprocess or a SLURM array task). Each step is the real `mpil` command line, run as a subprocess of the
job (`python -c <boot> PID mpil-args`: it dies with the job however the job ends, `mpil.workers.die_with_parent`)
with one thread per core (OMP_NUM_THREADS etc.), pinned to the job's cores where the executor assigned some, its
output appended to OUT/logs/<unit>.log.

The state of a unit lives in OUT/state/<unit>.json, written atomically (`mpil.io.write_json_atomic`):
  status   running | done | failed | interrupted
  hash     the unit hash it was started with; config_hash the hash of its resolved configs
  steps    {step: {hash, wall_s, cpu_s}} of the steps that finished (a rerun skips those with the same hash)
  failed   {step, returncode, tail} for a failed step: the last lines of its log
A unit is done when its state says done with the current hash: the marker is written after its last step.
While a job works on a unit it holds `mpil.io.lock_dir(OUT/state/<unit>)`, so two jobs never run one unit (the
steps' own run folders are locked by train-il / finetune as well). A killed job leaves status running and a
free lock: the next run starts the unit again from its first unfinished step, and the run folders resume.
"""

from __future__ import annotations

import json
import os
import resource
import shlex
import signal
import socket
import subprocess
import sys
import time
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import IO, Any

from mpil.io import FolderLockedError, lock_dir, write_json_atomic

TAIL_LINES = 15
THREAD_VARS = ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS", "NUMEXPR_NUM_THREADS")
# The step process: dies with its job, then runs the mpil command line (the CLI's own entry point).
_BOOT = ("import sys; from mpil.workers import die_with_parent; die_with_parent(int(sys.argv[1])); "
         "from cli.main import main; sys.argv = ['mpil', *sys.argv[2:]]; raise SystemExit(main(sys.argv[1:]))")


@dataclass(frozen=True)
class Job:
    """Everything a job process needs about one unit (plain values: it is pickled for submitit).

    steps: (name, argv, hash) per step; state, log, lock: the unit's files (`mpil.sweep.plan.Plan`);
    cores: the cores to pin the job to (None: leave the affinity alone, e.g. under SLURM); threads: torch/BLAS
    threads of each step; cwd: the folder the steps run in."""

    name: str
    hash: str
    config_hash: str
    steps: tuple[tuple[str, tuple[str, ...], str], ...]
    state: str
    log: str
    lock: str
    cwd: str
    threads: int = 1
    cores: tuple[int, ...] | None = None

    def with_cores(self, cores: tuple[int, ...] | None) -> Job:
        return Job(**{**self.__dict__, "cores": cores})


@dataclass(frozen=True)
class Outcome:
    """What a job reports: the unit, its status (done, skipped: already done, failed, interrupted, busy:
    another process works on it), the failed step with its log tail, and the wall time of the steps run."""

    name: str
    status: str
    step: str | None = None
    returncode: int | None = None
    tail: tuple[str, ...] = ()
    wall_s: float = 0.0
    owner: str = ""


def read_state(path: Path | str) -> dict[str, Any]:
    """A unit's state ({} when it never started, or when the file is unreadable)."""
    try:
        state = json.loads(Path(path).read_text())
        return state if isinstance(state, dict) else {}
    except (OSError, ValueError):
        return {}


def lock_owner(lock: Path | str) -> str | None:
    """Who works on a unit now ("pid N on HOST"), from its lock file, or None. Reads, never locks: a lock file
    whose process is gone (a killed job) is free. Only processes of this host can be checked."""
    from mpil.io import process_alive

    path = Path(lock).with_name(f".{Path(lock).name}.lock")
    try:
        owner = json.loads(path.read_text())
        pid, host = int(owner["pid"]), str(owner["host"])
    except (OSError, ValueError, KeyError, TypeError):
        return None
    if host == socket.gethostname() and not process_alive(pid):
        return None
    return f"pid {pid} on {host}"


def tail(path: Path | str, lines: int = TAIL_LINES, start: int = 0) -> tuple[str, ...]:
    """The last `lines` non-empty lines of a log after byte `start` (progress-bar carriage returns folded)."""
    try:
        with open(path, "rb") as f:
            f.seek(max(start, os.path.getsize(path) - 16384))
            text = f.read().decode(errors="replace")
    except OSError:
        return ()
    rows = [row.rsplit("\r", 1)[-1].rstrip() for row in text.splitlines()]
    return tuple(row for row in rows if row)[-lines:]


def _now() -> str:
    return datetime.now(UTC).isoformat(timespec="seconds")


def step_env(threads: int) -> dict[str, str]:
    """The environment of a step: this one with `threads` BLAS/OpenMP threads (torch follows OMP_NUM_THREADS)
    and matplotlib's file backend."""
    env = dict(os.environ)
    env.update({k: str(threads) for k in THREAD_VARS})
    env["MPLBACKEND"] = "Agg"
    return env


def _run_step(job: Job, argv: tuple[str, ...], log: IO[bytes]) -> tuple[int, float, float]:
    """Run one mpil command line as a subprocess of this job; (returncode, wall s, CPU s)."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    clock = time.perf_counter()
    proc = subprocess.Popen([sys.executable, "-c", _BOOT, str(os.getpid()), *argv], cwd=job.cwd,
                            env=step_env(job.threads), stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL)
    try:
        code = proc.wait()
    except BaseException:  # an interrupt of the job: the step stops with it (Ctrl-C, then a kill after 10 s)
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout=10)
        except (subprocess.TimeoutExpired, KeyboardInterrupt):
            proc.kill()
            proc.wait()
        raise
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return code, time.perf_counter() - clock, cpu


def run_job(job: Job) -> Outcome:
    """Run the unit of `job` to its end (the function the executors run; it never raises for a failed step).

    Skips it when its state says done with the same hash; else runs its steps from the first one not finished
    with the current hash, records each, and writes the done marker after the last one, or the failed record
    (step, return code, log tail) for the first step that fails. Returns `Outcome` busy when another process
    holds the unit's lock."""
    if job.cores:
        try:
            os.sched_setaffinity(0, job.cores)
        except (AttributeError, OSError):  # no affinity on this system, or the cores are not ours
            pass
    try:
        with lock_dir(job.lock, f"mpil sweep {job.name}"):
            return _run_locked(job)
    except FolderLockedError:
        return Outcome(job.name, "busy", owner=lock_owner(job.lock) or "another process")


def _run_locked(job: Job) -> Outcome:
    state_path = Path(job.state)
    state = read_state(state_path)
    if state.get("status") == "done" and state.get("hash") == job.hash:
        return Outcome(job.name, "skipped")
    finished = state.get("steps", {}) if state.get("config_hash") == job.config_hash else {}
    state = {"name": job.name, "status": "running", "hash": job.hash, "config_hash": job.config_hash,
             "steps": {}, "pid": os.getpid(), "host": socket.gethostname(), "started": _now(),
             "cores": list(job.cores) if job.cores else None}
    # keep the records of leading steps that finished with the current hashes (their results stand)
    for name, _, step_hash in job.steps:
        if finished.get(name, {}).get("hash") != step_hash:
            break
        state["steps"][name] = finished[name]
    write_json_atomic(state_path, state)
    Path(job.log).parent.mkdir(parents=True, exist_ok=True)
    wall = 0.0
    with open(job.log, "ab", buffering=0) as log:
        for name, argv, step_hash in job.steps:
            if name in state["steps"]:
                continue
            log.write(f"\n== {job.name}: step {name}, {_now()}, pid {os.getpid()}\n".encode())
            start = log.tell()
            log.write(f"$ mpil {shlex.join(argv)}\n".encode())
            try:
                code, seconds, cpu = _run_step(job, argv, log)
            except BaseException:
                write_json_atomic(state_path, {**state, "status": "interrupted", "interrupted": name})
                raise
            wall += seconds
            if code != 0:
                interrupted = code in (130, -signal.SIGINT, -signal.SIGTERM, 128 + signal.SIGTERM)
                status = "interrupted" if interrupted else "failed"
                lines = tail(job.log, start=start)
                write_json_atomic(state_path, {**state, "status": status, "finished": _now(),
                                               "failed": {"step": name, "returncode": code, "tail": list(lines)}})
                return Outcome(job.name, status, name, code, lines, wall)
            state["steps"][name] = {"hash": step_hash, "wall_s": round(seconds, 3), "cpu_s": round(cpu, 3)}
            write_json_atomic(state_path, state)
    write_json_atomic(state_path, {**state, "status": "done", "finished": _now()})
    return Outcome(job.name, "done", wall_s=wall)
