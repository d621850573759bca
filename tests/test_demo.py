"""Tests of `mpil demo`: the library function and the command line write two valid PNG figures."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

from matplotlib.image import imread

from mpil.demo import prodmp_demo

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


def test_cli_demo_prints_both_paths(tmp_path: Path) -> None:
    out = tmp_path / "x"  # does not exist yet: the demo creates it
    result = subprocess.run(
        [sys.executable, "-m", "cli", "demo", "--out", str(out)],
        capture_output=True, text=True, timeout=120,
    )
    assert result.returncode == 0, result.stderr
    assert result.stdout.splitlines() == [str(out / name) for name in NAMES]
    for name in NAMES:
        check_png(out / name)
