"""mpil sweep: spec errors before anything runs, the smoke sweep under local (1 and 2 jobs) and submitit-local
giving one results.json, resume after SIGINT and SIGKILL, failed cells, status and report, the sbatch file."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from cli.main import main
from conftest import default_sigint
from mpil.sweep import build_plan
from mpil.sweep.executors import check_executor, sbatch_script, slurm_parameters
from mpil.sweep.job import lock_owner, read_state
from mpil.sweep.report import comparable, format_cell, format_tables, stale_tables
from mpil.sweep.runner import format_status, run_sweep, sweep_status
from mpil.sweep.spec import Resources

ROOT = Path(__file__).resolve().parents[1]
SMOKE = ROOT / "configs" / "experiments" / "smoke.yaml"
SPECS = sorted((ROOT / "configs" / "experiments").glob("*.yaml"))
CELLS = ["one_digit_s0", "one_digit_s1", "one_digit_promp_s0", "one_digit_promp_s1"]


@pytest.fixture(autouse=True)
def _repo_cwd(monkeypatch):
    monkeypatch.chdir(ROOT)  # the specs name configs relative to the repository root


def _results(out: Path) -> dict:
    return json.loads((out / "results.json").read_text())


@pytest.fixture(scope="module")
def local1(tmp_path_factory):
    """The smoke sweep at its smoke size, local executor, one job: the reference the other runs must equal."""
    out = tmp_path_factory.mktemp("sweep") / "local1"
    os.chdir(ROOT)
    clock = time.perf_counter()
    result = run_sweep(SMOKE, out=out, smoke=True, jobs=1, progress=False)
    return out, result, time.perf_counter() - clock


# -- bad input: one line each, before anything runs -----------------------------------------------------------------
GOOD = """\
vars: {per_digit: 12}
shared:
  digits: build-dataset mnist --per-digit {per_digit} --workers 1 --quiet --out {out}
set: ["data.path={shared.digits}"]
cells:
  - grid: {config: [configs/il/one_digit.yaml], seed: [0, 1]}
steps:
  train: train-il --config {config} {set} --out {run}
"""
BAD = {
    "unknown key": (GOOD + "seeds: [1, 2]\n", "unknown key(s) seeds in the top level"),
    "unknown nested key": (GOOD + "resources: {cpu: 2}\n", "unknown key(s) cpu in resources"),
    "config does not resolve": (GOOD.replace('set: ["data.path={shared.digits}"]',
                                             'set: ["data.path={shared.digits}", train.nonsense=1]'),
                                "step train: the config does not resolve"),
    "missing config file": (GOOD.replace("one_digit.yaml", "no_such_config.yaml"),
                            "config configs/il/no_such_config.yaml: no such file"),
    "duplicate cell name": (GOOD.replace("cells:\n", "cells:\n  - grid: {config: [configs/il/one_digit.yaml], "
                                                      "seed: [1]}\n"), "same name 'one_digit_s1'"),
    "typo in a grid variable": (GOOD.replace("seed: [0, 1]", "seeds: [0, 1]"), "cells[0].grid.seeds: no step"),
    "unknown placeholder": (GOOD.replace("--out {run}", "--out {rundir}"), "{rundir} is not a variable"),
    "zipped lists of two lengths": (GOOD.replace("grid: {config", "list: {config"), "need one length"),
    "table of an unknown metric": (GOOD + "tables: [{name: t, metrics: [rmse]}]\n", "tables[0].metrics: rmse"),
}


@pytest.mark.parametrize("case", list(BAD))
def test_a_bad_spec_is_one_line_naming_the_file_before_anything_runs(case, tmp_path, capsys):
    text, expected = BAD[case]
    spec = tmp_path / "bad.yaml"
    spec.write_text(text)
    out = tmp_path / "out"
    with pytest.raises(ValueError) as e:
        build_plan(spec, out=out)
    message = str(e.value)
    assert expected in message and message.startswith(str(spec)) and "\n" not in message, message
    assert main(["sweep", "run", str(spec), "--out", str(out), "--quiet"]) == 1  # the CLI: one line, exit 1
    err = capsys.readouterr().err.strip()
    assert err.startswith("mpil: error: ") and "\n" not in err and expected in err, err
    assert not out.exists()  # nothing ran, nothing was written


def test_a_missing_spec_and_an_executor_that_cannot_run_are_one_line(tmp_path, capsys, monkeypatch):
    assert main(["sweep", "run", str(tmp_path / "nope.yaml")]) == 1
    assert "no such spec file" in capsys.readouterr().err
    with pytest.raises(ValueError, match="no SLURM on this machine"):
        check_executor("slurm")
    out = tmp_path / "out"
    assert main(["sweep", "run", str(SMOKE), "--executor", "slurm", "--out", str(out), "--quiet"]) == 1
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "--executor submitit-local runs the same" in err and not out.exists()
    import importlib.util

    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec", lambda name, *a: None if name == "submitit" else real(name, *a))
    with pytest.raises(ValueError, match=r"needs submitit, which is not installed: pip install 'mpil\[cluster\]'"):
        check_executor("submitit-local")


@pytest.mark.parametrize("spec", SPECS, ids=[p.stem for p in SPECS])
def test_every_experiment_spec_plans_at_both_sizes(spec, tmp_path):
    full = build_plan(spec, out=tmp_path / "full")
    smoke = build_plan(spec, out=tmp_path / "smoke", smoke=True)
    assert smoke.cells and {u.name for u in smoke.cells} <= {u.name for u in full.cells}  # smoke keeps the names
    assert {u.group for u in smoke.cells} == {u.group for u in full.cells}  # and every row of the tables
    assert [u.hash for u in smoke.units] != [u.hash for u in full.units]  # the smoke size changes every cell
    assert full.spec.tables  # every spec aggregates something
    names = [u.name for u in full.units]
    assert len(names) == len(set(names))


def test_cells_expand_grid_times_list_with_readable_stable_names(tmp_path):
    spec = tmp_path / "s.yaml"
    spec.write_text("""\
cells:
  - vars: {name: base, algo: tce, config: configs/rl/bandit.yaml, init: []}
    grid: {seed: [0]}
  - list: {algo: [tce, bbrl], config: [configs/rl/bandit.yaml, configs/rl/bandit.yaml], init: [[--init, x], []]}
    grid: {seed: [3, 4]}
steps:
  train: finetune --algo {algo} --config {config} {init} {set} --out {run}
""")
    a = build_plan(spec, out=tmp_path / "a")
    assert [u.name for u in a.cells] == ["base_s0", "tce_bandit_s3", "tce_bandit_s4", "bbrl_bandit_s3",
                                         "bbrl_bandit_s4"]
    argv = a.cells[1].steps[0].argv
    assert argv[:6] == ("finetune", "--algo", "tce", "--config", "configs/rl/bandit.yaml", "--init")
    assert argv[argv.index("--out") + 1] == str(tmp_path / "a" / "runs" / "tce_bandit_s3")
    assert "train.seed=3" in argv and "--init" not in a.cells[3].steps[0].argv  # [] drops the token
    b = build_plan(spec, out=tmp_path / "b")  # another folder: the same hashes (the folder is written $SWEEP)
    assert [u.hash for u in a.units] == [u.hash for u in b.units]
    c = build_plan(spec, out=tmp_path / "a", overrides=["train.iterations=3"])
    assert all(x.config_hash != y.config_hash for x, y in zip(a.cells, c.cells))


# -- the smoke sweep -----------------------------------------------------------------------------------------------
def test_the_smoke_sweep_runs_and_reports(local1):
    out, result, seconds = local1
    assert result.ok and result.count("done") == 5, result.outcomes  # the shared set and 4 cells
    results = _results(out)
    assert sorted(results["cells"]) == sorted(CELLS)
    rows = results["tables"]["digits"]["rows"]
    assert [r["group"] for r in rows] == ["one_digit", "one_digit_promp"] and all(r["seeds"] == [0, 1] for r in rows)
    stats = rows[0]["metrics"]["rmse_px"]
    assert stats["low"] <= stats["iqm"] <= stats["high"] and len(stats["per_seed"]) == 2 and stats["std"] >= 0
    env = results["environment"]
    assert {"torch", "mujoco", "lerobot"} <= set(env["versions"]) and env["git_commit"] and env["machine"]["cores"]
    assert (out / "figures" / "validation.png").stat().st_size > 0
    md = (out / "results.md").read_text()
    assert format_tables(results) in md and "ProDMP (one_digit)" in md
    for cell in CELLS:  # each cell's run folder, with its eval, named from the cell
        assert (out / "runs" / cell / "eval" / "metrics.json").exists()
        assert read_state(out / "state" / f"{cell}.json")["status"] == "done"
    print(f"smoke sweep, local, 1 job: {seconds:.1f} s wall")


def test_a_finished_sweep_is_skipped_and_reports_the_same(local1, tmp_path):
    out, _, _ = local1
    before = _results(out)
    clock = time.perf_counter()
    again = run_sweep(SMOKE, out=out, smoke=True, jobs=2, progress=False)
    assert again.ok and again.count("skipped") == 5 and time.perf_counter() - clock < 60
    assert comparable(_results(out)) == comparable(before)


def test_status_lists_every_cell_with_its_folder(local1, tmp_path, capsys):
    out, _, _ = local1
    plan, rows = sweep_status(SMOKE, out=out, smoke=True)
    assert [r.status for r in rows] == ["done"] * 5
    assert main(["sweep", "status", str(SMOKE), "--smoke", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "4 cells: 4 done, 0 running, 0 failed, 0 pending" in text
    lines = {line.split()[0]: line.split()[1] for line in text.splitlines()[1:]}
    assert lines == {"shared.digits": "done", **{c: "done" for c in CELLS}}
    assert str(out / "runs" / "one_digit_s0") in text
    _, fresh = sweep_status(SMOKE, out=tmp_path / "fresh", smoke=True)
    assert {r.status for r in fresh} == {"pending"}
    # another size or override is another plan: the finished cells read as changed
    _, changed = sweep_status(SMOKE, out=out, smoke=False)
    assert {r.status for r in changed if r.unit.kind == "cell"} == {"changed"}


def test_a_results_page_is_checked_against_its_results_json(local1):
    results = _results(local1[0])
    page = "# Digits\n\nSome text.\n\n" + format_tables(results) + "\n"
    assert stale_tables(page, results) == []
    row = results["tables"]["digits"]["rows"][0]["metrics"]["rmse_px"]
    edited = page.replace(format_cell(row, "mean", True, 3), format_cell({**row, "mean": row["mean"] + 0.01},
                                                                         "mean", True, 3))
    assert edited != page and stale_tables(edited, results) == ["digits"]  # a hand edit (or a stale table) fails


def test_report_command_rewrites_the_same_results(local1, capsys):
    out, _, _ = local1
    before = _results(out)
    assert main(["sweep", "report", str(SMOKE), "--smoke", "--out", str(out)]) == 0
    assert capsys.readouterr().out.split() == [str(out / "results.json"), str(out / "results.md")]
    after = _results(out)
    assert comparable(after) == comparable(before) and after["timings"]["units"]["one_digit_s0"]["train"]["cpu_s"] > 0


@pytest.mark.slow  # ~1 min: submitit's local executor starts a process per job
def test_submitit_local_gives_the_same_results(local1, tmp_path):
    pytest.importorskip("submitit")
    out = tmp_path / "submitit"
    result = run_sweep(SMOKE, out=out, smoke=True, jobs=2, executor="submitit-local", progress=False)
    assert result.ok, result.outcomes
    assert comparable(_results(out)) == comparable(_results(local1[0]))
    assert list((out / "submitit").glob("*_result.pkl"))  # the results came back through submitit's files


def _start(out: Path) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "cli", "sweep", "run", str(SMOKE), "--smoke", "--out", str(out),
                             "--jobs", "2", "--quiet"], cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            preexec_fn=default_sigint)


def _wait_for_done(out: Path, count: int, proc: subprocess.Popen, timeout: float = 240) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        done = [c for c in CELLS if read_state(out / "state" / f"{c}.json").get("status") == "done"]
        if len(done) >= count:
            return
        assert proc.poll() is None, proc.stdout.read().decode()[-2000:]
        time.sleep(0.2)
    raise AssertionError(f"fewer than {count} cells done after {timeout} s")


def test_sigint_and_sigkill_leave_finished_cells_and_the_next_run_completes(local1, tmp_path):
    """Two jobs: interrupted (SIGINT) after the first finished cell, killed (SIGKILL) after the next; the third
    run finishes the rest, skips the finished cells, and gives the one-job run's results."""
    out = tmp_path / "killed"
    proc = _start(out)
    _wait_for_done(out, 1, proc)
    proc.send_signal(signal.SIGINT)
    assert proc.wait(timeout=60) == 130
    first = {c for c in CELLS if read_state(out / "state" / f"{c}.json").get("status") == "done"}
    proc = _start(out)
    seen_running = set()
    deadline = time.monotonic() + 240
    # until status has shown a running cell and the run has finished a new one (a resumed cell with one step
    # left can finish between two looks under load, so one finished cell alone is not enough)
    while not seen_running or len({c for c in CELLS
                                   if read_state(out / "state" / f"{c}.json").get("status") == "done"}) <= len(first):
        assert time.monotonic() < deadline and proc.poll() is None, (
            f"the second run finished no cell, or status never showed one running (seen: {seen_running})")
        _, rows = sweep_status(SMOKE, out=out, smoke=True)  # what status shows while the sweep runs
        seen_running |= {r.unit.name for r in rows if r.status == "running" and "pid" in r.detail}
        time.sleep(0.1)
    proc.kill()
    proc.wait()
    deadline = time.monotonic() + 10  # the jobs and their steps die with the sweep: the locks free up
    while time.monotonic() < deadline and any(lock_owner(out / "state" / c) for c in CELLS):
        time.sleep(0.2)
    assert not any(lock_owner(out / "state" / c) for c in CELLS)
    finished = {c for c in CELLS if read_state(out / "state" / f"{c}.json").get("status") == "done"}
    assert first < finished
    _, rows = sweep_status(SMOKE, out=out, smoke=True)
    assert {r.unit.name for r in rows if r.status == "done"} >= finished
    result = run_sweep(SMOKE, out=out, smoke=True, jobs=2, progress=False)
    assert result.ok, result.outcomes
    assert {n for n, o in result.outcomes.items() if o.status == "skipped"} >= finished
    assert comparable(_results(out)) == comparable(_results(local1[0]))


def test_a_failed_cell_is_reported_with_its_log_tail_and_rerun(tmp_path, capsys):
    spec = tmp_path / "fails.yaml"
    spec.write_text("""\
cells:
  - grid: {config: [configs/rl/bandit.yaml]}
steps:
  show: config show {config}
  info: dataset info {sweep}/no_such_dataset --no-verify
""")
    out = tmp_path / "out"
    result = run_sweep(spec, out=out, progress=False)
    outcome = result.outcomes["bandit"]
    assert not result.ok and outcome.status == "failed" and outcome.step == "info" and outcome.returncode == 1
    assert any("mpil: error:" in line for line in outcome.tail) and not (out / "results.json").exists()
    state = read_state(out / "state" / "bandit.json")
    assert state["status"] == "failed" and list(state["steps"]) == ["show"]  # the step before it stands
    plan, rows = sweep_status(spec, out=out)
    assert rows[0].status == "failed" and "step info (exit 1)" in rows[0].detail
    assert "log: " in format_status(plan, rows)
    assert main(["sweep", "run", str(spec), "--out", str(out), "--quiet"]) == 1  # the next run tries it again
    text = capsys.readouterr().out
    assert "bandit: failed in step info (exit 1)" in text and "| mpil: error:" in text
    log = (out / "logs" / "bandit.log").read_text()
    assert log.count("step info") == 2 and log.count("step show") == 1  # the finished step is not rerun
    spec.write_text(spec.read_text().replace("dataset info {sweep}/no_such_dataset --no-verify",
                                             "config show {config} --set train.iterations=3"))
    fixed = run_sweep(spec, out=out, progress=False)  # the spec fixed: only the changed step runs
    assert fixed.ok and fixed.outcomes["bandit"].status == "done"
    log = (out / "logs" / "bandit.log").read_text()
    assert log.count("step info") == 3 and log.count("step show") == 1 and "iterations: 3" in log


def test_a_changed_config_over_existing_run_folders_is_refused_before_anything_runs(local1):
    out = local1[0]
    with pytest.raises(ValueError, match=r"ran with another resolved config .* delete them") as e:
        run_sweep(SMOKE, out=out, smoke=True, overrides=["train.lr=0.002"], progress=False)
    assert "\n" not in str(e.value)
    assert {read_state(out / "state" / f"{c}.json")["status"] for c in CELLS} == {"done"}


# -- SLURM: the sbatch file submitit would submit ----------------------------------------------------------------------
def test_slurm_parameters_make_the_expected_sbatch_file(tmp_path, monkeypatch):
    submitit = pytest.importorskip("submitit")
    resources = Resources(cpus=2, gpus=1, time_min=90, mem_gb=8, partition="gpu", slurm={"account": "abc"})
    params = slurm_parameters(resources, name="smoke", parallel=3)
    text = sbatch_script(params, tmp_path, count=4)
    for line in ("#SBATCH --array=0-3%3", "#SBATCH --cpus-per-task=2", "#SBATCH --gpus-per-node=1",
                 "#SBATCH --time=90", "#SBATCH --mem=8192MB", "#SBATCH --partition=gpu", "#SBATCH --account=abc",
                 "#SBATCH --job-name=mpil-sweep-smoke", "export OMP_NUM_THREADS=2", "-m submitit.core._submit"):
        assert line in text, line
    # submitit's SlurmExecutor takes exactly these parameters (with srun pretended: there is no cluster here)
    monkeypatch.setattr(submitit.SlurmExecutor, "affinity", classmethod(lambda cls: 2))
    executor = submitit.SlurmExecutor(folder=tmp_path / "ex")
    executor.update_parameters(**params)
    assert "#SBATCH --cpus-per-task=2" in executor._make_submission_file_text("true", "uid")
    assert main(["sweep", "show", str(SMOKE), "--smoke", "--executor", "slurm", "--jobs", "2",
                 "--out", str(tmp_path / "s")]) == 0


# -- the specs of the docs' tables at their smoke size (minutes each: opt in) ------------------------------------------
@pytest.mark.slow
@pytest.mark.parametrize("spec", [p for p in SPECS if p.stem != "smoke"], ids=[p.stem for p in SPECS
                                                                               if p.stem != "smoke"])
def test_each_results_spec_runs_at_its_smoke_size(spec, tmp_path):
    result = run_sweep(spec, out=tmp_path / "out", smoke=True, jobs=2, progress=False)
    assert result.ok, "\n".join(f"{n}: {o.status} {o.step} {o.tail}" for n, o in result.outcomes.items())
    results = _results(tmp_path / "out")
    for table in results["tables"].values():
        assert table["rows"] and all(row["seeds"] for row in table["rows"])
