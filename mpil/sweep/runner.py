"""`mpil sweep run` and `mpil sweep status`: the plan checked, its units run by an executor, their states read.

A run goes in phases: the shared steps (each after the shared steps it uses), then every cell whose shared
inputs are done. Units already done with the same hashes are skipped without starting a job; failed and
interrupted ones run again from their first unfinished step. One progress bar counts the cells of the whole
sweep. When every cell is done the run writes the report (`mpil.sweep.report`).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from mpil.io import write_json_atomic
from mpil.sweep.executors import check_executor, run_local, run_submitit
from mpil.sweep.job import Job, Outcome, lock_owner, read_state
from mpil.sweep.plan import Plan, Unit, build_plan


@dataclass
class SweepResult:
    """What a run did: each unit's outcome (skipped: already done; blocked: a shared input failed), the wall
    time, and the report's results.json when every cell is done."""

    plan: Plan
    outcomes: dict[str, Outcome] = field(default_factory=dict)
    wall_s: float = 0.0
    results: Path | None = None

    def count(self, *statuses: str) -> int:
        return sum(o.status in statuses for o in self.outcomes.values())

    @property
    def ok(self) -> bool:
        return all(o.status in ("done", "skipped") for o in self.outcomes.values())


def job_for(plan: Plan, unit: Unit) -> Job:
    """The picklable job of `unit` (see `mpil.sweep.job`)."""
    return Job(unit.name, unit.hash, unit.config_hash, tuple((s.name, s.argv, s.hash) for s in unit.steps),
               str(plan.state_path(unit)), str(plan.log_path(unit)), str(plan.lock_path(unit)), str(plan.cwd),
               threads=plan.resources.cpus)


def is_done(plan: Plan, unit: Unit) -> bool:
    """Whether the unit's done marker carries its current hash."""
    state = read_state(plan.state_path(unit))
    return state.get("status") == "done" and state.get("hash") == unit.hash


def check_outputs(plan: Plan) -> None:
    """Refuse, before anything runs, units whose recorded config differs from the plan's while their output
    folder exists: those run folders (or datasets) would refuse to resume, or mix two configs."""
    changed = []
    for unit in plan.units:
        state = read_state(plan.state_path(unit))
        if state and state.get("config_hash") != unit.config_hash and unit.output.exists():
            changed.append(unit)
    if changed:
        names = ", ".join(u.name for u in changed[:3]) + (f" and {len(changed) - 3} more" if len(changed) > 3 else "")
        raise ValueError(f"{plan.spec.path}: {names} ran with another resolved config or input under {plan.out}, and "
                         f"their folders would not resume; delete them (e.g. {changed[0].output}) or choose another "
                         "--out")


def _write_plan(plan: Plan, executor: str, jobs: int) -> None:
    spec_text = Path(plan.spec.path).read_text()
    write_json_atomic(plan.out / "sweep.json", {
        "spec": plan.spec.path, "spec_text": spec_text, "smoke": plan.smoke, "overrides": list(plan.overrides),
        "executor": executor, "jobs": jobs, "cwd": str(plan.cwd),
        "units": [{"name": u.name, "kind": u.kind, "hash": u.hash, "output": str(u.output),
                   "steps": [{"name": s.name, "argv": list(s.argv)} for s in u.steps]} for u in plan.units]})


def run_sweep(spec_path: Path | str, *, executor: str = "local", jobs: int = 1, out: Path | str | None = None,
              smoke: bool = False, overrides: list[str] | tuple[str, ...] = (), progress: bool = True,
              on_event: Callable[[str], None] | None = None) -> SweepResult:
    """Run (or continue) the sweep of the spec `spec_path` with `jobs` parallel jobs on `executor`.

    Everything that can be checked is checked first (the spec, every cell's config, the executor, run folders
    of a changed config): one ValueError, nothing run. `on_event` receives one line per failed unit as it
    fails (the CLI prints them with `tqdm.write`, above the progress bar). Returns the `SweepResult`; the report
    is written when every cell is done."""
    from tqdm import tqdm

    if jobs < 1:
        raise ValueError(f"--jobs must be >= 1, got {jobs}")
    plan = build_plan(spec_path, out=out, smoke=smoke, overrides=overrides)
    check_executor(executor)
    check_outputs(plan)
    plan.out.mkdir(parents=True, exist_ok=True)
    _write_plan(plan, executor, jobs)
    result = SweepResult(plan)
    clock = time.perf_counter()
    bar = tqdm(total=len(plan.cells), desc=f"sweep {plan.spec.name}", unit="cell", disable=not progress,
               dynamic_ncols=True)
    running: set[str] = set()

    def start(job: Job) -> None:
        running.add(job.name)
        bar.set_postfix_str(f"running {', '.join(sorted(running))}"[:100], refresh=True)

    def report(job: Job, outcome: Outcome) -> None:
        running.discard(job.name)
        result.outcomes[job.name] = outcome
        if not job.name.startswith("shared."):
            bar.update(1)
        if outcome.status in ("failed", "busy", "interrupted") and on_event is not None:
            on_event(describe(outcome).splitlines()[0] + " (its log tail at the end)")
        failed = result.count("failed")
        bar.set_postfix_str((f"{failed} failed; " if failed else "") + f"running {', '.join(sorted(running))}"[:100],
                            refresh=True)

    def run(units: list[Unit]) -> None:
        todo = []
        for unit in units:
            if is_done(plan, unit):
                report(job_for(plan, unit), Outcome(unit.name, "skipped"))
            else:
                todo.append(job_for(plan, unit))
        if not todo:
            return
        if executor == "local":
            run_local(todo, jobs, plan.resources.cpus, report, start)
        else:
            run_submitit(todo, executor, plan.out / "submitit", plan.resources, name=plan.spec.name, parallel=jobs,
                         report=report, start=start)

    try:
        waiting = plan.shared
        while waiting:  # shared steps in waves: each after the ones it uses
            ok = {n for n, o in result.outcomes.items() if o.status in ("done", "skipped")}
            ready = [u for u in waiting if set(u.needs) <= ok]
            blocked = [u for u in waiting if set(u.needs) & (set(result.outcomes) - ok)]
            for unit in blocked:
                result.outcomes[unit.name] = Outcome(unit.name, "blocked", tail=(f"needs {', '.join(unit.needs)}",))
            if not ready:
                break
            run(ready)
            waiting = [u for u in waiting if u.name not in result.outcomes]
        ok = {n for n, o in result.outcomes.items() if o.status in ("done", "skipped")}
        cells = [u for u in plan.cells if set(u.needs) <= ok]
        for unit in plan.cells:
            if unit not in cells:
                result.outcomes[unit.name] = Outcome(unit.name, "blocked",
                                                     tail=(f"needs {', '.join(sorted(set(unit.needs) - ok))}",))
                bar.update(1)
        run(cells)
    finally:
        bar.close()
        result.wall_s = time.perf_counter() - clock
        write_json_atomic(plan.out / "state" / "_last_run.json",
                          {"executor": executor, "jobs": jobs, "wall_s": round(result.wall_s, 2),
                           "outcomes": {n: o.status for n, o in result.outcomes.items()}})
    if all(is_done(plan, u) for u in plan.cells):
        from mpil.sweep.report import write_report

        result.results = write_report(plan)
    return result


def describe(outcome: Outcome) -> str:
    """One line (plus the log tail) for a unit that did not finish."""
    if outcome.status == "busy":
        return f"{outcome.name}: running elsewhere ({outcome.owner}); rerun when it has finished"
    if outcome.status == "blocked":
        return f"{outcome.name}: not run, {' '.join(outcome.tail)} (failed)"
    head = f"{outcome.name}: {outcome.status}"
    if outcome.step:
        head += f" in step {outcome.step}" + (f" (exit {outcome.returncode})" if outcome.returncode is not None else "")
    return "\n".join([head, *(f"    | {line}" for line in outcome.tail)])


def format_result(result: SweepResult) -> str:
    """The end of a run in words: counts, each unit that did not finish with its log tail, where things are."""
    plan = result.plan
    cells = [result.outcomes[u.name] for u in plan.cells if u.name in result.outcomes]
    ran = sum(o.status == "done" for o in cells)
    skipped = sum(o.status == "skipped" for o in cells)
    lines = [f"sweep {plan.spec.name}{' (smoke size)' if plan.smoke else ''}: {ran + skipped}/{len(plan.cells)} cells "
             f"done ({ran} run now, {skipped} already done) in {result.wall_s:.1f} s; {plan.out}"]
    for outcome in result.outcomes.values():
        if outcome.status not in ("done", "skipped"):
            lines.append(describe(outcome))
    if result.results is not None:
        lines.append(f"report: {result.results} and {result.results.with_suffix('.md')}")
    elif not result.ok:
        lines.append(f"rerun the same command to retry and continue (logs: {plan.out / 'logs'})")
    return "\n".join(lines)


@dataclass
class UnitStatus:
    """A unit's state for `mpil sweep status`: done, running, failed, interrupted (resumes), changed (done with
    another spec or config: runs again) or pending; its output folder, log and a detail line."""

    unit: Unit
    status: str
    detail: str = ""
    log: Path | None = None


def sweep_status(spec_path: Path | str, *, out: Path | str | None = None, smoke: bool = False,
                 overrides: list[str] | tuple[str, ...] = ()) -> tuple[Plan, list[UnitStatus]]:
    """The state of every unit of the sweep, from its files (reads only; takes no lock)."""
    plan = build_plan(spec_path, out=out, smoke=smoke, overrides=overrides)
    rows = []
    for unit in plan.units:
        state = read_state(plan.state_path(unit))
        owner = lock_owner(plan.lock_path(unit))
        log = plan.log_path(unit) if plan.log_path(unit).exists() else None
        if owner is not None:
            step = next((s.name for s in unit.steps if s.name not in state.get("steps", {})), "")
            rows.append(UnitStatus(unit, "running", f"{owner}, step {step}", log))
        elif not state:
            rows.append(UnitStatus(unit, "pending"))
        elif state.get("hash") != unit.hash and state.get("status") == "done":
            rows.append(UnitStatus(unit, "changed", "done with another spec or config; runs again", log))
        elif state.get("status") == "done":
            rows.append(UnitStatus(unit, "done", "", log))
        elif state.get("status") == "failed":
            failed = state.get("failed", {})
            last = (failed.get("tail") or [""])[-1]
            rows.append(UnitStatus(unit, "failed", f"step {failed.get('step')} (exit {failed.get('returncode')}): "
                                                   f"{last}", log))
        else:  # running with a dead owner (a killed sweep), or interrupted
            done = ", ".join(state.get("steps", {})) or "none"
            rows.append(UnitStatus(unit, "interrupted", f"steps finished: {done}; the next run continues", log))
    return plan, rows


def format_status(plan: Plan, rows: list[UnitStatus]) -> str:
    """A table of `sweep_status`: a count line, then one line per unit with its folder (and log)."""
    cells = [r for r in rows if r.unit.kind == "cell"]
    counts = {s: sum(r.status == s for r in cells) for s in ("done", "running", "failed", "interrupted", "changed",
                                                             "pending")}
    head = (f"sweep {plan.spec.name}{' (smoke size)' if plan.smoke else ''} in {plan.out}: {len(cells)} cells: "
            + ", ".join(f"{n} {s}" for s, n in counts.items() if n or s in ("done", "running", "failed", "pending")))
    width = max(len(r.unit.name) for r in rows)
    lines = [head]
    for r in rows:
        line = f"{r.unit.name:<{width}}  {r.status:<11}  {r.unit.output}"
        if r.detail:
            line += f"  ({r.detail})"
        if r.log is not None and r.status not in ("done",):
            line += f"  log: {r.log}"
        lines.append(line)
    return "\n".join(lines)


def format_plan(plan: Plan, *, executor: str = "local", jobs: int = 1) -> str:
    """`mpil sweep show`: every unit with its commands (a dry run), and for `slurm` the sbatch file of the cells'
    job array."""
    import shlex

    lines = [f"sweep {plan.spec.name}{' (smoke size)' if plan.smoke else ''}: {len(plan.shared)} shared step(s), "
             f"{len(plan.cells)} cells, into {plan.out}; resources per job: {plan.resources.cpus} CPU(s), "
             f"{plan.resources.gpus} GPU(s), {plan.resources.time_min} min"]
    for unit in plan.units:
        done = " (done)" if is_done(plan, unit) else ""
        lines.append(f"{unit.name}{done}")
        lines += [f"  {s.name}: mpil {shlex.join(s.argv)}" for s in unit.steps]
    if executor == "slurm":
        from mpil.sweep.executors import sbatch_script, slurm_parameters

        params = slurm_parameters(plan.resources, name=plan.spec.name, parallel=jobs)
        lines += ["", f"# the sbatch file of the cells' job array ({len(plan.cells)} tasks, {jobs} at a time):",
                  sbatch_script(params, plan.out / "submitit", len(plan.cells))]
    return "\n".join(lines)
