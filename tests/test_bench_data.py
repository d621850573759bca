"""`mpil bench data` on a tiny build: JSON with one row per worker count."""

from __future__ import annotations

import json
from pathlib import Path

from mpil.bench.data import run_data_benchmark


def test_data_benchmark_writes_json(tmp_path: Path, capsys) -> None:
    out = tmp_path / "data.json"
    run_data_benchmark(out, per_digit=6, workers=(1, 2))
    payload = json.loads(out.read_text())
    assert [b["workers"] for b in payload["builds"]] == [1, 2]
    assert len({b["sha256"] for b in payload["builds"]}) == 1  # the builds are identical
    assert payload["builds"][0]["speedup_vs_first"] == 1.0
    assert "mnist build, 60 samples" in capsys.readouterr().out
