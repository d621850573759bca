"""The layering of docs/architecture.md, checked by import-linter with the contracts in pyproject.toml."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _lint_imports() -> str:
    found = Path(sys.executable).with_name("lint-imports")
    if found.exists():
        return str(found)
    path = shutil.which("lint-imports")
    if path is None:
        pytest.fail("lint-imports is missing: install the dev extras (pip install -e '.[dev]')")
    return path


def test_imports_run_downwards():
    result = subprocess.run([_lint_imports(), "--config", str(ROOT / "pyproject.toml")], cwd=ROOT,
                            capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-2000:]
    assert "0 broken" in result.stdout


def test_an_upward_import_is_reported(tmp_path):
    """The same contract on a copy of the package with one import added upwards (data -> il) must break."""
    copy = tmp_path / "src"
    shutil.copytree(ROOT / "mpil", copy / "mpil", ignore=shutil.ignore_patterns("__pycache__"))
    with open(copy / "mpil" / "data" / "schema.py", "a") as f:
        f.write("\nimport mpil.il.train  # noqa\n")
    shutil.copy(ROOT / "pyproject.toml", copy / "pyproject.toml")
    result = subprocess.run([_lint_imports(), "--config", str(copy / "pyproject.toml")], cwd=copy,
                            capture_output=True, text=True, timeout=120, env={"PYTHONPATH": str(copy),
                                                                             "PATH": "/usr/bin:/bin"})
    assert result.returncode != 0 and "mpil.data.schema -> mpil.il.train" in result.stdout, result.stdout[-3000:]
