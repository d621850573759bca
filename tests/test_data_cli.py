"""The data commands as a user runs them (`python -m cli` subprocesses): edited datasets are refused by every
reader, two writers of one output, killed builds (their workers, locks and leftovers), a closed pipe, and a
LeRobot round trip without tracebacks."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import h5py
import numpy as np
import pytest

from mpil.builders.digits import MnistConfig
from mpil.builders.mnist import build_mnist
from mpil.data import ArraySpec, DatasetInfo, write_episodes
from test_io import holder
from test_lerobot_export import robot_episodes

ROOT = Path(__file__).parents[1]


def run_cli(*args: str, timeout: float = 300) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "HF_HUB_OFFLINE": "1", "OMP_NUM_THREADS": "1"}
    return subprocess.run([sys.executable, "-m", "cli", *args], capture_output=True, text=True, timeout=timeout,
                          cwd=ROOT, env=env)


def one_error_line(result: subprocess.CompletedProcess[str], *parts: str) -> None:
    """The command failed with exactly one `mpil: error:` line holding every one of `parts`."""
    assert result.returncode == 1, result.stderr
    assert result.stderr.count("\n") == 1 and result.stderr.startswith("mpil: error: "), result.stderr
    for part in parts:
        assert part in result.stderr, result.stderr


@pytest.fixture(scope="module")
def digits(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("digits") / "data"
    build_mnist(out, MnistConfig(per_digit=6, seed=2), progress=False)
    return out


def edited_copy(source: Path, folder: Path, edit) -> Path:
    folder.mkdir()
    (folder / "dataset.h5").write_bytes((source / "dataset.h5").read_bytes())
    with h5py.File(folder / "dataset.h5", "a") as f:
        edit(f)
    return folder


def push_like(folder: Path) -> Path:
    """A small box_push-shaped episode set: what `mpil dataset quality` reads."""
    info = DatasetInfo(
        builder="box_push", builder_version=4, layout="episodes", seed=0, params={}, splits=("train", "test"),
        arrays=(ArraySpec("operator/command", "float64", (2,), "m", "command"),
                ArraySpec("obs/ee_pos", "float64", (3,), "m", "rod tip", role="state"),
                ArraySpec("next_obs/box_pos", "float64", (3,), "m", "box after the step")),
        fps=50.0, task="push", license="CC0-1.0", attribution="tests", created="2026-01-01T00:00:00+00:00")
    rng = np.random.default_rng(0)
    eps = [({"operator/command": rng.normal(size=(20, 2)), "obs/ee_pos": rng.normal(size=(20, 3)),
             "next_obs/box_pos": rng.normal(size=(20, 3))},
            {"final_x_err": 0.001, "final_y_err": 0.002, "final_yaw_err": 0.01}) for _ in range(3)]
    write_episodes(folder, info, eps, {"train": [0, 1], "test": [2]})
    return folder


def test_every_reader_refuses_an_edited_dataset(digits: Path, tmp_path: Path) -> None:
    """train-il, export, preview and quality on a label changed in place, a NaN written in, edited metadata."""
    def relabel(f):
        f["data/labels"][0] = 9

    def poison(f):
        f["data/trajectories"][3, 10, 0] = np.nan

    def retitle(f):
        f.attrs["mpil"] = str(f.attrs["mpil"]).replace("write the digit", "draw the digit")

    relabelled = edited_copy(digits, tmp_path / "relabelled", relabel)
    result = run_cli("train-il", "--config", "configs/il/one_digit.yaml", "--out", str(tmp_path / "run"),
                     "--set", f"data.path={relabelled}", "--set", "train.epochs=1", "--set", "train.progress=false")
    one_error_line(result, str(relabelled / "dataset.h5"), "array 'data/labels' changed after the file was written")
    assert not (tmp_path / "run" / "checkpoints").exists()

    poisoned = edited_copy(digits, tmp_path / "poisoned", poison)
    result = run_cli("export", "lerobot", str(poisoned), "--out", str(tmp_path / "lr"), "--max-episodes", "1",
                     "--quiet")
    one_error_line(result, "array 'data/trajectories' changed after the file was written")
    assert not [p.name for p in tmp_path.iterdir() if p.name.startswith(".") or p.name == "lr"]

    retitled = edited_copy(digits, tmp_path / "retitled", retitle)
    result = run_cli("dataset", "preview", str(retitled), "--out", str(tmp_path / "grid.png"))
    one_error_line(result, "checksum mismatch: the metadata or attributes changed after the file was written")
    assert not (tmp_path / "grid.png").exists()

    pushes = edited_copy(push_like(tmp_path / "push"), tmp_path / "pushes",
                         lambda f: f["data/demo_1/obs/ee_pos"].__setitem__((4, 1), np.nan))
    assert run_cli("dataset", "quality", str(tmp_path / "push")).returncode == 0
    one_error_line(run_cli("dataset", "quality", str(pushes)), "array 'data/demo_1/obs/ee_pos' changed")

    one_error_line(run_cli("dataset", "info", str(relabelled)), "array 'data/labels' changed")
    summary = json.loads(run_cli("dataset", "info", str(relabelled), "--json", "--no-verify").stdout)
    assert summary["checksum"] == "not checked"


def _children(pid: int) -> list[int]:
    """Processes whose parent is `pid`, from /proc."""
    found = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                fields = (entry / "stat").read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(fields[1]) == pid:
                found.append(int(entry.name))
    return found


def _running(pid: int) -> bool:
    try:
        return (Path("/proc") / str(pid) / "stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGTERM], ids=["kill-9", "term"])
def test_killed_build_leaves_no_workers_and_its_folder_is_reusable(tmp_path: Path, sig: signal.Signals) -> None:
    """Items 4, 6 and 8: a second build into a busy folder is refused; killing the first ends its workers; the
    next build takes its stale lock over and removes what it left, which `dataset info` reports."""
    out = tmp_path / "digits"
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    first = subprocess.Popen([sys.executable, "-m", "cli", "build-dataset", "mnist", "--out", str(out),
                              "--per-digit", "5000", "--workers", "2", "--quiet"], cwd=ROOT, env=env,
                             stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 120
        while len(workers := [p for p in _children(first.pid)
                              if "spawn_main" in Path(f"/proc/{p}/cmdline").read_text()]) < 2:
            assert time.monotonic() < deadline and first.poll() is None, "no workers started"
            time.sleep(0.2)
        time.sleep(3)  # the workers generate 50,000 digits: the build outlasts the test even on an idle machine
        one_error_line(run_cli("build-dataset", "mnist", "--out", str(out), "--per-digit", "6", "--quiet"),
                       f"{out} is in use by build-dataset (pid {first.pid} on ")
        descendants = _children(first.pid)
        first.send_signal(sig)
        first.wait(timeout=30)
    finally:
        first.kill()
        first.wait()
    deadline = time.monotonic() + 5
    while any(map(_running, descendants)) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not [p for p in descendants if _running(p)], "workers outlived the killed build"
    assert len(descendants) >= len(workers) == 2

    out.mkdir()  # what a build killed while writing leaves: a temporary named after its (dead) pid
    leftover = out / f".dataset.h5.{first.pid}.0badc0de.tmp"
    leftover.write_bytes(b"\0" * 2**20)
    one_error_line(run_cli("dataset", "info", str(out)), f"{out / 'dataset.h5'}: no such dataset file; the folder "
                   f"holds 1 leftover of a killed build ({leftover.name}; 1.0 MiB), removed by the next build")
    result = run_cli("build-dataset", "mnist", "--out", str(out), "--per-digit", "6", "--workers", "1", "--quiet")
    assert result.returncode == 0, result.stderr
    assert f"removed {leftover}, left by a killed process (pid {first.pid})" in result.stderr
    assert sorted(p.name for p in out.iterdir()) == ["dataset.h5"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["digits"]  # and no lock file


def test_two_exports_into_one_folder(tmp_path: Path) -> None:
    """Item 7: concurrent exports to one --out: one wins and writes a complete dataset, the other is refused;
    a held lock is named; a killed export's hidden folder is removed by the next export."""
    info, eps = robot_episodes()
    write_episodes(tmp_path / "robot", info, eps, {"train": [0, 2], "test": [1]})
    out = tmp_path / "lr"
    with holder(out, "export lerobot") as proc:
        one_error_line(run_cli("export", "lerobot", str(tmp_path / "robot"), "--out", str(out), "--quiet"),
                       f"{out} is in use by export lerobot (pid {proc.pid} on ")
        dead = proc.pid
    (tmp_path / f".lr.{dead}.0badc0de.tmp" / "meta").mkdir(parents=True)  # a killed export's folder

    env = {**os.environ, "HF_HUB_OFFLINE": "1", "HF_LEROBOT_HOME": str(tmp_path / "home"), "OMP_NUM_THREADS": "1"}
    command = [sys.executable, "-m", "cli", "export", "lerobot", str(tmp_path / "robot"), "--out", str(out),
               "--quiet"]
    runs = [subprocess.Popen(command, cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
            for _ in range(2)]
    results = sorted((run.wait(timeout=300), run.communicate()[1]) for run in runs)
    assert [code for code, _ in results] == [0, 1], results
    loser = results[1][1]
    assert loser.startswith("mpil: error: ") and loser.count("\n") == 1
    assert "is in use by export lerobot" in loser or "exists; LeRobot export needs a new folder" in loser  # if late
    assert json.loads((out / "meta" / "info.json").read_text())["total_episodes"] == 3
    assert not [p.name for p in tmp_path.iterdir() if p.name.startswith(".")]  # no temporaries, no lock


def test_closed_pipe_ends_quietly(digits: Path) -> None:
    """`mpil dataset info DS | head -3`: the reader leaves before the output is written."""
    proc = subprocess.Popen([sys.executable, "-m", "cli", "dataset", "info", str(digits), "--json"], cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    proc.stdout.close()  # as `head` does once it has its lines
    stderr = proc.stderr.read().decode()
    assert proc.wait(timeout=120) == 128 + signal.SIGPIPE
    assert stderr == ""
    shell = subprocess.run(f"{sys.executable} -m cli dataset info {digits} | head -3", shell=True, cwd=ROOT,
                           capture_output=True, text=True, timeout=120)
    assert shell.stderr == "" and len(shell.stdout.splitlines()) == 3


@pytest.mark.needs_ffmpeg
def test_lerobot_round_trip_prints_no_traceback(tmp_path: Path) -> None:
    """Item 20: with the README's system packages (FFmpeg's shared libraries) torchcodec loads, so neither the
    export nor a plain `LeRobotDataset` load in a fresh process prints torchcodec's fallback traceback."""
    info, eps = robot_episodes()
    write_episodes(tmp_path / "robot", info, eps, {"train": [0, 2], "test": [1]})
    result = run_cli("export", "lerobot", str(tmp_path / "robot"), "--out", str(tmp_path / "lr"), "--quiet")
    assert result.returncode == 0, result.stderr
    assert "Traceback" not in result.stderr
    code = textwrap.dedent(f"""
        from lerobot.datasets import LeRobotDataset
        lr = LeRobotDataset("local/robot", root={str(tmp_path / 'lr')!r})
        print(tuple(lr[12]["observation.images.front"].shape))
    """)
    load = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300,
                          env={**os.environ, "HF_HUB_OFFLINE": "1", "HF_LEROBOT_HOME": str(tmp_path / "home")})
    assert load.returncode == 0, load.stderr
    assert "Traceback" not in load.stderr and "Could not load libtorchcodec" not in load.stderr, (
        "torchcodec found no FFmpeg: install the README's system packages (ffmpeg)\n" + load.stderr[-2000:])
    assert load.stdout.strip() == "(3, 32, 48)"
