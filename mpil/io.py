"""Small file helpers shared across the toolkit: atomic writes, what killed writers leave behind, folder locks."""

from __future__ import annotations

import fcntl
import json
import logging
import os
import re
import secrets
import shutil
import socket
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from datetime import UTC, datetime
from pathlib import Path
from typing import IO, Any, NamedTuple

log = logging.getLogger(__name__)

# `.<name>.<pid>.<8 hex>.tmp`: the writer's pid tells a live writer's temporary from a killed one's
_TEMPORARY = re.compile(r"\.(?P<pid>\d+)\.[0-9a-f]{8}\.tmp")


def temporary_sibling(path: Path | str) -> Path:
    """A fresh hidden name beside `path` to build it under: ``.<name>.<pid>.<random>.tmp``.

    Unique per process and call, so concurrent writers never share one; `temporaries` finds them again.
    """
    path = Path(path)
    return path.with_name(f".{path.name}.{os.getpid()}.{secrets.token_hex(4)}.tmp")


@contextmanager
def atomic_path(path: Path) -> Iterator[Path]:
    """Yield a temporary path next to `path`; rename it onto `path` when the block succeeds.

    A failure or kill inside the block leaves nothing under the final name (the temporary file is removed
    on failure; a killed process leaves only a hidden `.<name>.*.tmp` file, see `temporaries`). The file
    gets the usual umask permissions.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = temporary_sibling(path)
    try:
        yield tmp
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def write_atomic(path: Path, write: Callable[[IO[bytes]], object]) -> Path:
    """Call `write` on a temporary file next to `path`, then rename it onto `path` (see `atomic_path`)."""
    with atomic_path(path) as tmp, open(tmp, "xb") as f:
        write(f)
    return Path(path)


def write_json_atomic(path: Path, payload: Any) -> Path:
    """Write `payload` as indented JSON to `path` atomically (see `write_atomic`)."""
    return write_atomic(path, lambda f: f.write((json.dumps(payload, indent=2) + "\n").encode()))


def save_figure(fig: Any, path: Path | str, dpi: int = 110) -> Path:
    """Write a matplotlib figure to `path` as PNG atomically (tight bounding box), then close it."""
    import matplotlib.pyplot as plt

    try:
        return write_atomic(Path(path), lambda f: fig.savefig(f, format="png", dpi=dpi, bbox_inches="tight"))
    finally:
        plt.close(fig)


def package_version() -> str:
    """The installed mpil version ("unknown" when run from a source tree that was never installed)."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("mpil")
    except PackageNotFoundError:
        return "unknown"


def process_alive(pid: int) -> bool:
    """Whether process `pid` runs on this host (a zombie, dead but not yet reaped, counts as dead)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # someone else's process
        return True
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (OSError, IndexError):  # no /proc (macOS): os.kill's answer stands
        return True
    return state != "Z"


def is_temporary(name: str) -> bool:
    """Whether a file or folder name is one `temporary_sibling` makes (``.<name>.<pid>.<8 hex>.tmp``)."""
    return name.startswith(".") and _TEMPORARY.search(name) is not None and name.endswith(".tmp")


class Temporary(NamedTuple):
    """A temporary file or folder beside a final path (`temporary_sibling`) and whether its writer still runs."""

    path: Path
    pid: int
    alive: bool


def temporaries(path: Path | str) -> list[Temporary]:
    """The temporaries of `path` made by `temporary_sibling` (files or folders), sorted by name."""
    path = Path(path)
    prefix = f".{path.name}"
    try:
        names = sorted(p.name for p in path.parent.iterdir() if p.name.startswith(prefix))
    except FileNotFoundError:
        return []
    found = []
    for name in names:
        match = _TEMPORARY.fullmatch(name[len(prefix):])
        if match:
            pid = int(match["pid"])
            found.append(Temporary(path.parent / name, pid, process_alive(pid)))
    return found


def remove_stale_temporaries(path: Path | str) -> list[Path]:
    """Delete the temporaries of `path` whose writer process has died (a killed build or export); return them.

    Temporaries of live writers are kept. Each removal is logged as a warning, so the user learns of it.
    """
    removed = []
    for tmp in temporaries(path):
        if tmp.alive:
            continue
        if tmp.path.is_dir() and not tmp.path.is_symlink():
            shutil.rmtree(tmp.path, ignore_errors=True)
        else:
            tmp.path.unlink(missing_ok=True)
        log.warning("removed %s, left by a killed process (pid %d)", tmp.path, tmp.pid)
        removed.append(tmp.path)
    return removed


class FolderLockedError(OSError):
    """Another process holds the lock of a folder (see `lock_dir`)."""


@contextmanager
def lock_dir(path: Path | str, purpose: str) -> Iterator[Path]:
    """Hold the lock of the folder `path` for the block, so that two writers never work in one folder.

    The lock is the file ``.<name>.lock`` beside the folder (the folder need not exist yet: an output made by
    renaming a finished temporary onto it is locked the same way). It records the owner's pid, host, start
    time and `purpose` (e.g. ``"build-dataset"``) as JSON. While it is held, a second `lock_dir` of the same
    folder, from any process (or from this one), raises FolderLockedError naming the folder and the owner.

    It is an ``flock``: the kernel releases it when the owner dies, however it dies, so the lock file of a
    killed process is taken over by the next writer at once and atomically (no two can win). A normal exit
    removes the file. Yields the folder as an absolute path.
    """
    folder = Path(path).resolve()
    if not folder.name:
        raise ValueError(f"cannot lock {path!r}: not a folder name")
    folder.parent.mkdir(parents=True, exist_ok=True)
    lock = folder.with_name(f".{folder.name}.lock")
    fd = _acquire(lock, folder)
    try:
        owner = {"pid": os.getpid(), "host": socket.gethostname(),
                 "started": datetime.now(UTC).isoformat(timespec="seconds"), "purpose": purpose}
        os.ftruncate(fd, 0)  # the file may still hold a dead owner's record
        os.pwrite(fd, json.dumps(owner).encode(), 0)
        yield folder
    finally:
        # unlink before unlocking: a process waiting on this file then sees it is gone and locks the new one
        lock.unlink(missing_ok=True)
        os.close(fd)


def _acquire(lock: Path, folder: Path) -> int:
    """Open and flock `lock` (non-blocking); the descriptor, or FolderLockedError naming the owner."""
    while True:
        fd = os.open(lock, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(fd)
            raise FolderLockedError(f"{folder} is in use by {_owner(lock)} (lock file {lock}); wait for it to "
                                    "finish or choose another folder") from None
        except BaseException:
            os.close(fd)
            raise
        try:
            if os.path.samestat(os.fstat(fd), os.stat(lock)):
                return fd
        except FileNotFoundError:
            pass
        os.close(fd)  # its owner removed the file between our open and flock: lock the current one


def _owner(lock: Path) -> str:
    """The lock's owner in words, e.g. ``build-dataset (pid 12, host a, since 2026-01-01T00:00:00+00:00)``."""
    for _ in range(50):  # the owner writes its record right after locking: give it a moment
        try:
            owner = json.loads(lock.read_text())
            return f"{owner['purpose']} (pid {owner['pid']} on {owner['host']}, since {owner['started']})"
        except (OSError, ValueError, KeyError, TypeError):
            time.sleep(0.01)
    return "another process (its lock file holds no owner record)"
