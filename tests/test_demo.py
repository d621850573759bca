"""Tests of `mpil demo`: the ProDMP figures, and the whole pipeline through the command line (slow)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
from matplotlib.image import imread

from mpil.demo import prodmp_demo
from mpil.runs import read_metrics

NAMES = ["basis.png", "replanning.png"]


def check_png(path: Path) -> None:
    assert path.is_file() and path.stat().st_size > 0, path
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", path
    image = imread(path)
    assert image.ndim == 3 and image.shape[0] > 100 and image.shape[1] > 100, image.shape


def test_prodmp_demo_writes_two_pngs(tmp_path: Path) -> None:
    paths = prodmp_demo(tmp_path)
    assert paths == [tmp_path / name for name in NAMES]
    for path in paths:
        check_png(path)
    assert sorted(p.name for p in tmp_path.iterdir()) == NAMES  # no temporary files left behind


@pytest.mark.slow
def test_cli_demo_runs_the_pipeline_and_prints_every_output(tmp_path: Path) -> None:
    """`mpil demo` (about 2 minutes): every stage's output exists where the printed line says."""
    out = tmp_path / "x"  # does not exist yet: the demo creates it
    result = subprocess.run([sys.executable, "-m", "cli", "demo", "--out", str(out), "--quiet"],
                            capture_output=True, text=True, timeout=900, env={**os.environ, "HF_HUB_OFFLINE": "1"})
    assert result.returncode == 0, result.stderr[-3000:]
    lines = result.stdout.splitlines()
    paths = [Path(line.rsplit(": ", 1)[1]) for line in lines]
    assert len(paths) == 11 and all(p.exists() and out in p.parents for p in paths), lines
    for name in NAMES:
        check_png(out / "prodmp" / name)
    check_png(out / "il_digits" / "eval" / "samples.png")
    check_png(out / "box_push" / "quality.png")
    rmse = float(next(line for line in lines if "test RMSE" in line).split("test RMSE ")[1].split(" px")[0])
    assert rmse < 7.0  # learned something: an untrained model is at ~7 px on the digits
    assert "8 episodes, 1200 frames" in result.stdout
    assert "closed loop on 4 starts" in result.stdout
    rows = read_metrics(out / "rl_box_push_tce")
    assert [r["iteration"] for r in rows] == [0, 1, 2]  # the initial policy, then two TCE iterations
