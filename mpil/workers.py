"""Worker processes of the dataset builders and the LeRobot export: spawned clean, and dying with their parent
however it ends.

A killed builder or export (kill -9, or SIGTERM, which ends Python without cleanup) cannot shut its pool down,
and its workers (hundreds of MB each) would live on, re-parented to init. Two guards end them: the kernel's
parent-death signal (Linux ``prctl(PR_SET_PDEATHSIG)``), and a watchdog thread in each worker that exits
when its parent pid changes (for other systems, and for a parent that died before the signal was set).
Workers that only serve their parent (the RL rollout workers) also ignore Ctrl-C (`ignoring_interrupts`,
`ignore_interrupts`): the terminal sends SIGINT to the whole process group, and the parent, which handles it,
ends them. Stdlib only, so a worker starts without importing torch.
"""

from __future__ import annotations

import ctypes
import os
import signal
import sys
import threading
import time
from collections.abc import Iterator
from concurrent.futures import ProcessPoolExecutor
from contextlib import contextmanager
from multiprocessing import get_context

_PR_SET_PDEATHSIG = 1  # from <linux/prctl.h>
_WATCH_SECONDS = 0.5


def worker_pool(workers: int) -> ProcessPoolExecutor | None:
    """`workers` (>= 1) spawned processes that die with this one, or None for 1 (the caller works in-process).

    spawn: workers start clean (no torch, no inherited threads or EGL context), whatever the parent imported.
    """
    if workers == 1:
        return None
    return ProcessPoolExecutor(workers, mp_context=get_context("spawn"), initializer=die_with_parent,
                               initargs=(os.getpid(),))


def die_with_parent(parent: int) -> None:
    """Make this process end when process `parent` (the one that started it) ends; a pool initializer."""
    if sys.platform.startswith("linux"):
        libc = ctypes.CDLL(None, use_errno=True)
        if libc.prctl(_PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0) != 0:
            raise OSError(ctypes.get_errno(), "prctl(PR_SET_PDEATHSIG) failed")
    if os.getppid() != parent:  # the parent died before the signal was armed
        os._exit(1)
    threading.Thread(target=_watch, args=(parent,), name="parent-watchdog", daemon=True).start()


def ignore_interrupts() -> None:
    """Ignore SIGINT in this process (a worker: its parent handles Ctrl-C and ends it, no traceback here)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


@contextmanager
def ignoring_interrupts() -> Iterator[None]:
    """Ignore SIGINT in the block, so that processes started in it ignore it from their first instruction (an
    ignored signal stays ignored across fork and exec, and Python then installs no KeyboardInterrupt handler).
    Only the main thread may set handlers: elsewhere the block runs unchanged."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:  # None: a handler not set from Python, which cannot be put back
        signal.signal(signal.SIGINT, signal.SIG_DFL if previous is None else previous)


def _watch(parent: int) -> None:
    while os.getppid() == parent:
        time.sleep(_WATCH_SECONDS)
    os._exit(1)  # no cleanup: the builder that wanted the results is gone
