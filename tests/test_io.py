"""mpil.io: folder locks against real second processes (live and killed), and temporaries of killed writers."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import textwrap
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import pytest

from mpil.io import (
    FolderLockedError, atomic_path, lock_dir, process_alive, remove_stale_temporaries, temporaries, temporary_sibling,
)


@contextmanager
def holder(folder: Path, purpose: str = "build-dataset") -> Iterator[subprocess.Popen]:
    """A second process that holds the lock of `folder` until it is killed."""
    code = textwrap.dedent(f"""
        import sys, time
        from mpil.io import lock_dir
        with lock_dir({str(folder)!r}, {purpose!r}):
            print("locked", flush=True)
            time.sleep(600)
    """)
    proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    try:
        assert proc.stdout.readline().strip() == "locked"
        yield proc
    finally:
        proc.kill()
        proc.wait()


def test_second_writer_gets_a_clear_error(tmp_path: Path) -> None:
    out = tmp_path / "out"
    with holder(out) as proc:
        with pytest.raises(FolderLockedError) as info:
            with lock_dir(out, "build-dataset"):
                pytest.fail("two writers hold one folder")
        message = str(info.value)
        assert message.startswith(f"{out} is in use by build-dataset (pid {proc.pid} on {socket.gethostname()}, since ")
        assert message.endswith("wait for it to finish or choose another folder")
        record = json.loads((tmp_path / ".out.lock").read_text())
        assert record["pid"] == proc.pid and record["purpose"] == "build-dataset"
    with lock_dir(out, "export lerobot") as folder:  # free again once the holder is gone
        assert folder == out.resolve()
        assert json.loads((tmp_path / ".out.lock").read_text())["pid"] == os.getpid()
    assert not (tmp_path / ".out.lock").exists()  # a normal exit removes the lock file
    assert not out.exists()  # locking does not create the folder


def test_lock_of_a_killed_process_is_taken_over(tmp_path: Path) -> None:
    out = tmp_path / "out"
    with holder(out) as proc:
        proc.send_signal(signal.SIGKILL)
        proc.wait()
        assert json.loads((tmp_path / ".out.lock").read_text())["pid"] == proc.pid  # left behind
        with lock_dir(out, "build-dataset"):
            assert json.loads((tmp_path / ".out.lock").read_text())["pid"] == os.getpid()


def test_lock_is_held_against_this_process_too_and_spelled_paths_agree(tmp_path: Path) -> None:
    (tmp_path / "out").mkdir()
    with lock_dir(tmp_path / "out", "train-il"):
        with pytest.raises(FolderLockedError, match=rf"in use by train-il \(pid {os.getpid()} "):
            with lock_dir(f"{tmp_path}/./out/", "train-il"):
                pass


def test_temporaries_of_killed_writers_are_found_and_removed(tmp_path: Path) -> None:
    target = tmp_path / "dataset.h5"
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True)
    dead_pid = int(dead.stdout)
    stale_file = target.with_name(f".dataset.h5.{dead_pid}.0123abcd.tmp")
    stale_file.write_bytes(b"x" * 100)
    stale_dir = target.with_name(f".dataset.h5.{dead_pid}.4567abcd.tmp")
    (stale_dir / "sub").mkdir(parents=True)
    with atomic_path(target) as live:
        live.write_bytes(b"y")
        (tmp_path / ".dataset.h5.x.tmp").write_text("not ours")  # another naming: never touched
        (tmp_path / ".dataset.h5.old.1.0123abcd.tmp").write_text("another file's temporary")
        found = temporaries(target)
        assert [(t.path, t.alive) for t in found] == sorted(
            [(stale_file, False), (stale_dir, False), (live, True)])
        assert sorted(remove_stale_temporaries(target)) == sorted([stale_file, stale_dir])
        assert [t.path for t in temporaries(target)] == [live]
    assert target.read_bytes() == b"y"
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        ".dataset.h5.old.1.0123abcd.tmp", ".dataset.h5.x.tmp", "dataset.h5"]


def test_temporary_names_are_unique_and_alive_is_real() -> None:
    assert temporary_sibling("a/b.h5") != temporary_sibling("a/b.h5")
    assert temporary_sibling("a/b.h5").name.startswith(f".b.h5.{os.getpid()}.")
    assert process_alive(os.getpid())
    zombie = subprocess.Popen([sys.executable, "-c", "pass"])
    while Path(f"/proc/{zombie.pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z":
        time.sleep(0.01)  # until it has exited; it is not reaped before wait()
    assert not process_alive(zombie.pid)
    zombie.wait()
    assert not process_alive(zombie.pid)
