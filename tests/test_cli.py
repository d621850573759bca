"""Tests of the `mpil` command line, run as a real subprocess (`python -m cli`)."""

from __future__ import annotations

import subprocess
import sys
import types

import pytest

from cli.main import main

GROUPS = ["build-dataset", "dataset", "train-il", "finetune", "export", "eval", "bench", "demo"]


def run_cli(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "cli", *args], capture_output=True, text=True, timeout=60
    )


def test_help_lists_all_groups() -> None:
    result = run_cli("--help")
    assert result.returncode == 0, result.stderr
    for group in GROUPS:
        assert f"    {group} " in result.stdout, group


def test_version() -> None:
    result = run_cli("--version")
    assert result.returncode == 0
    assert result.stdout.strip() == "mpil 0.1.0"


@pytest.mark.parametrize(
    ("args", "prefix"),
    [
        (["train-il"], "mpil train-il: not built yet (planned: "),
        (["train-il", "--config", "x"], "mpil train-il: not built yet (planned: "),
        (["export"], "mpil export: not built yet (planned: "),
        (["bench", "data"], "mpil bench data: not built yet (planned: "),
    ],
)
def test_not_built_group_prints_one_line(args: list[str], prefix: str) -> None:
    result = run_cli(*args)
    assert result.returncode == 2
    assert result.stdout == ""
    assert len(result.stderr.splitlines()) == 1
    assert result.stderr.startswith(prefix)


@pytest.mark.parametrize(
    ("args", "hint"),
    [
        (["bench", "mp", "--repeats", "notanint"], "(see 'mpil bench mp --help')"),
        (["bench", "mp", "--out"], "(see 'mpil bench mp --help')"),
        (["bench", "mp", "--bogus"], "(see 'mpil bench mp --help')"),
        (["bench", "frobnicate"], "(see 'mpil bench --help')"),
        (["frobnicate"], "(see 'mpil --help')"),
        ([], "(see 'mpil --help')"),
    ],
)
def test_bad_argument_prints_one_error_line(args: list[str], hint: str) -> None:
    result = run_cli(*args)
    assert result.returncode == 2
    assert "Traceback" not in result.stderr
    assert len(result.stderr.splitlines()) == 1
    assert result.stderr.startswith("mpil: error: ")
    assert result.stderr.rstrip().endswith(hint)


def test_help_does_not_import_torch() -> None:
    code = (
        "import sys\n"
        "from cli.main import main\n"
        "try:\n"
        "    main(['--help'])\n"
        "except SystemExit:\n"
        "    pass\n"
        "assert 'torch' not in sys.modules, 'mpil --help imported torch'\n"
    )
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert result.returncode == 0, result.stderr


def fake_bench_raising(monkeypatch: pytest.MonkeyPatch, error: BaseException) -> None:
    """Replace `mpil.bench.mp` by a fake whose `run_mp_benchmark` raises `error`."""

    def run_mp_benchmark(*args: object, **kwargs: object) -> None:
        raise error

    fake = types.ModuleType("mpil.bench.mp")
    fake.run_mp_benchmark = run_mp_benchmark  # type: ignore[attr-defined]
    monkeypatch.setitem(sys.modules, "mpil.bench", types.ModuleType("mpil.bench"))
    monkeypatch.setitem(sys.modules, "mpil.bench.mp", fake)


@pytest.mark.parametrize(
    ("error", "code", "stderr"),
    [
        (ValueError("bad value"), 1, "mpil: error: bad value\n"),
        (FileNotFoundError("no such file: x"), 1, "mpil: error: no such file: x\n"),
        (KeyboardInterrupt(), 130, "mpil: interrupted\n"),
    ],
)
def test_library_errors_are_one_line(
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
    error: BaseException,
    code: int,
    stderr: str,
) -> None:
    """A library error is reported in one line (the library is faked, never run)."""
    fake_bench_raising(monkeypatch, error)
    assert main(["bench", "mp", "--out", "unused.json"]) == code
    assert capsys.readouterr().err == stderr


def test_mpil_error_is_one_line(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """`mpil.errors.MpilError` (faked; the real one need not exist yet) is reported too."""

    class MpilError(Exception):
        pass

    errors = types.ModuleType("mpil.errors")
    errors.MpilError = MpilError  # type: ignore[attr-defined]
    monkeypatch.setitem(sys.modules, "mpil.errors", errors)
    fake_bench_raising(monkeypatch, MpilError("dataset card missing"))
    assert main(["bench", "mp"]) == 1
    assert capsys.readouterr().err == "mpil: error: dataset card missing\n"
