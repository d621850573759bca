"""Tests of the `mpil` command line, run as a real subprocess (`python -m cli`)."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys

import pytest

GROUPS = ["build-dataset", "dataset", "train-il", "finetune", "export", "eval", "bench", "demo"]


def run_cli(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "cli", *args], capture_output=True, text=True, timeout=600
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


def test_finetune_runs_the_bandit_and_eval_rl_summarises_it(tmp_path) -> None:
    run = tmp_path / "bandit"
    result = run_cli("finetune", "--algo", "bbrl", "--config", "configs/rl/bandit_bbrl.yaml", "--out", str(run),
                     "--set", "train.iterations=2", "--set", "train.progress=false")
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == str(run)
    result = run_cli("eval", "rl", str(run), "--episodes", "8")
    assert result.returncode == 0, result.stderr
    assert "success  IQM" in result.stdout and (run / "eval" / "summary.json").exists()
    assert (run / "eval" / "curves.png").exists() and (run / "eval" / "correlation.png").exists()


def test_finetune_with_a_bad_config_value_prints_one_line(tmp_path) -> None:
    result = run_cli("finetune", "--algo", "tce", "--config", "configs/rl/bandit.yaml", "--out", str(tmp_path),
                     "--set", "train.iterationz=2")
    assert result.returncode == 1
    assert len(result.stderr.splitlines()) == 1
    assert result.stderr.startswith("mpil: error: --set train.iterationz=2: 'iterationz' is not a key of train")


@pytest.mark.parametrize(
    ("args", "hint"),
    [
        (["bench", "mp", "--repeats", "notanint"], "(see 'mpil bench mp --help')"),
        (["bench", "mp", "--out"], "(see 'mpil bench mp --help')"),
        (["bench", "mp", "--bogus"], "(see 'mpil bench mp --help')"),
        (["bench", "frobnicate"], "(see 'mpil bench --help')"),
        (["frobnicate"], "(see 'mpil --help')"),
        (["build-dataset", "mnist", "--per-digit", "0"], "(see 'mpil build-dataset mnist --help')"),
        (["build-dataset", "box-push", "--num-demos", "0"], "(see 'mpil build-dataset box-push --help')"),
        (["build-dataset", "pick", "--workers", "x"], "(see 'mpil build-dataset pick --help')"),
        (["bench", "envs", "--steps", "0"], "(see 'mpil bench envs --help')"),
        (["export", "lerobot", "somewhere"], "(see 'mpil export lerobot --help')"),
        (["dataset", "preview", "x"], "(see 'mpil dataset preview --help')"),
        (["train-il"], "(see 'mpil train-il --help')"),
        (["eval", "il"], "(see 'mpil eval il --help')"),
        (["finetune"], "(see 'mpil finetune --help')"),
        (["finetune", "--algo", "ppo", "--config", "x"], "(see 'mpil finetune --help')"),
        (["eval", "rl"], "(see 'mpil eval rl --help')"),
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


def test_build_info_preview_export(tmp_path) -> None:
    """The dataset commands end to end on a tiny digit set, as a user runs them."""
    data = tmp_path / "digits"
    result = run_cli("build-dataset", "mnist", "--out", str(data), "--per-digit", "6", "--workers", "1", "--quiet")
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == str(data / "dataset.h5")

    result = run_cli("dataset", "info", str(data), "--json")
    assert result.returncode == 0, result.stderr
    summary = json.loads(result.stdout)
    assert summary["items"] == 60 and summary["checksum"] == "ok"
    # per class: round(0.7 * 6), round(0.15 * 6), the rest
    assert summary["splits"] == {"train": 40, "valid": 10, "test": 10}
    text = run_cli("dataset", "info", str(data)).stdout
    assert "trajectories" in text and "[px]" in text

    png = tmp_path / "grid.png"
    result = run_cli("dataset", "preview", str(data), "--out", str(png), "--count", "12")
    assert result.returncode == 0, result.stderr
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"

    result = run_cli("export", "lerobot", str(data), "--out", str(tmp_path / "lr"), "--max-episodes", "2",
                     "--arrays", "images,labels", "--quiet")
    assert result.returncode == 0, result.stderr
    assert json.loads((tmp_path / "lr" / "meta" / "info.json").read_text())["total_episodes"] == 2


@pytest.mark.parametrize("make", ["missing", "foreign"])
def test_bad_dataset_is_one_error_line(tmp_path, make: str) -> None:
    path = tmp_path / "data.h5"
    if make == "foreign":
        path.write_text("not hdf5")
    result = run_cli("dataset", "info", str(path))
    assert result.returncode == 1
    assert result.stderr.count("\n") == 1 and result.stderr.startswith(f"mpil: error: {path}: ")


def test_train_il_reports_a_bad_config_in_one_line(tmp_path) -> None:
    config = tmp_path / "bad.yaml"
    config.write_text("name: x\ntrain:\n  epochs: many\n")
    result = run_cli("train-il", "--config", str(config))
    assert result.returncode == 1
    assert result.stderr.count("\n") == 1 and result.stderr.startswith("mpil: error: ")
    assert "epochs" in result.stderr


def test_build_pick_demos(tmp_path) -> None:
    out = tmp_path / "pick"
    result = run_cli("build-dataset", "pick", "--out", str(out), "--num-demos", "8", "--workers", "1", "--quiet")
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == str(out / "dataset.h5")
    summary = json.loads(run_cli("dataset", "info", str(out), "--json").stdout)
    assert summary["items"] == 8 and summary["checksum"] == "ok"


def test_eval_il_rejects_bad_replanning_fractions() -> None:
    result = run_cli("eval", "il", "runs/none", "--replan", "0.5,0.2")
    assert result.returncode == 2
    assert "expected increasing fractions in [0, 1)" in result.stderr


@pytest.fixture(scope="module")
def digit_run(tmp_path_factory):
    """A tiny digit set and a one-epoch train-il run on it."""
    root = tmp_path_factory.mktemp("il")
    data, run = root / "digits", root / "run"
    assert run_cli("build-dataset", "mnist", "--out", str(data), "--per-digit", "6", "--workers", "1",
                   "--quiet").returncode == 0
    result = run_cli("train-il", "--config", "configs/il/one_digit.yaml", "--out", str(run), "--set",
                     f"data.path={data}", "--set", "train.epochs=1", "--set", "train.batch_size=16",
                     "--set", "train.progress=false")
    assert result.returncode == 0, result.stderr
    return data, run


def _one_error_line(result: subprocess.CompletedProcess[str], *needles: str) -> None:
    assert result.returncode == 1, (result.returncode, result.stderr)
    assert result.stderr.count("\n") == 1 and result.stderr.startswith("mpil: error: "), result.stderr
    for needle in needles:
        assert needle in result.stderr, (needle, result.stderr)


@pytest.mark.parametrize(("override", "needles"), [
    ("train.lr=[1,", ("--set train.lr=[1,", "not valid YAML")),
    ("train.threads=-1", ("train.threads must be >= 0",)),
    ("data.observation=labels", ("data.observation must name an image array", "'labels'")),
])
def test_train_il_bad_overrides_are_one_line(digit_run, tmp_path, override: str, needles: tuple[str, ...]) -> None:
    data, _ = digit_run
    result = run_cli("train-il", "--config", "configs/il/one_digit.yaml", "--out", str(tmp_path / "r"),
                     "--set", f"data.path={data}", "--set", override)
    _one_error_line(result, *needles)


def test_tab_indented_config_is_one_line(tmp_path) -> None:
    config = tmp_path / "tabs.yaml"
    config.write_text("name: x\ntrain:\n\tepochs: 2\n")
    _one_error_line(run_cli("train-il", "--config", str(config)), str(config), "not valid YAML", "line 3")


def test_eval_and_resume_refuse_broken_checkpoints_in_one_line(digit_run, tmp_path) -> None:
    data, run = digit_run
    copy = tmp_path / "run"
    shutil.copytree(run, copy)
    best = copy / "checkpoints" / "best.pt"
    best.write_bytes(best.read_bytes()[:1000])  # truncated
    _one_error_line(run_cli("eval", "il", str(copy)), "best.pt", "not a readable checkpoint")
    last = copy / "checkpoints" / "last.pt"
    last.write_bytes(b"garbage")
    _one_error_line(run_cli("train-il", "--config", "configs/il/one_digit.yaml", "--out", str(copy), "--set",
                            f"data.path={data}", "--set", "train.epochs=1", "--set", "train.batch_size=16"),
                    "last.pt", "not a readable checkpoint")


def test_eval_refuses_a_config_that_does_not_match_the_checkpoint(digit_run, tmp_path) -> None:
    _, run = digit_run
    copy = tmp_path / "run"
    shutil.copytree(run, copy)
    config = copy / "config.yaml"
    config.write_text(config.read_text().replace("num_basis: 25", "num_basis: 20"))
    _one_error_line(run_cli("eval", "il", str(copy)), "config.yaml's model does not match")
