"""`mpil bench export` on tiny sets: the baseline and the table writer per worker count, full exports loaded
back, the digits' several-worker case recorded as refused."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from test_lerobot_export import robot_episodes

from mpil.bench.export import run_export_benchmark
from mpil.builders.digits import MnistConfig
from mpil.builders.mnist import build_mnist
from mpil.data import write_episodes


@pytest.mark.slow  # ~25 s: two full exports of a demo set
def test_export_benchmark_writes_json(tmp_path: Path, monkeypatch, capsys) -> None:
    monkeypatch.setenv("HF_HUB_OFFLINE", "1")
    monkeypatch.setenv("HF_LEROBOT_HOME", str(tmp_path / "home"))
    digits = build_mnist(tmp_path / "mnist", MnistConfig(per_digit=6, seed=1), progress=False)
    info, eps = robot_episodes()
    write_episodes(tmp_path / "robot", info, eps, {"train": [0, 2], "test": [1]})
    out = tmp_path / "export.json"
    run_export_benchmark(out, box_push=tmp_path / "robot", digits=digits, episodes=2, workers=(1, 2), full=True,
                         full_digits=4)
    results = json.loads(out.read_text())["results"]
    cases = [(r["set"], r["writer"], r["workers"], r["episodes"]) for r in results]
    assert cases == [("box_push", "save_episode", 1, 2), ("box_push", "tables", 1, 2), ("box_push", "tables", 2, 2),
                     ("box_push", "tables", 1, 3), ("box_push", "tables", 2, 3),
                     ("digits", "save_episode", 1, 2), ("digits", "tables", 1, 2), ("digits", "tables", 2, 2),
                     ("digits", "tables", 1, 4), ("digits", "tables", 2, 4)]
    refused = [r for r in results if "refused" in r]
    assert [(r["set"], r["workers"]) for r in refused] == [("digits", 2), ("digits", 2)]
    timed = [r for r in results if "refused" not in r]
    assert [r["frames"] for r in timed] == [12 + 9] * 3 + [12 + 9 + 15] * 2 + [2 * 301] * 2 + [4 * 301]
    assert all(r["wall_s"] > 0 and r["cpu_s"] > 0 for r in timed)
    assert [r["speedup_wall"] is not None for r in timed] == [True, True, True, False, False, True, True, False]
    assert timed[0]["speedup_wall"] == 1.0
    assert "LeRobot export" in capsys.readouterr().out
