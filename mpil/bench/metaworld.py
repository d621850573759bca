"""`mpil bench metaworld`: do metaworld's scripted experts still solve the MT50 tasks on the installed MuJoCo?

metaworld pins mujoco 3.3.0 because later MuJoCo versions compute collisions differently (integrations.md);
mpil runs it on MuJoCo 4.x. This conformance check lets each task's expert (`metaworld.policies`) drive
`episodes` fixed-length episodes of 500 steps in metaworld's MT1 contexts drawn with `seed`
(`metaworld.MT1(task, seed).train_tasks[:episodes]`, the way metaworld users sample them), and records per
episode metaworld's success flag at the last step (the papers' criterion, Sec. 4.5.1 and 5.5) and at any
step (metaworld's), the steps until the first success (the length of an episode that ends on success) and
the return.

The result is compared with a stored reference run (`REFERENCE`, made on MuJoCo 4.0.1 with the defaults):
a task whose success counts differ from the reference's over the same episodes is flagged, so a MuJoCo or
metaworld upgrade that changes a task shows in the table. Tasks run in `workers` processes, one task per
job with its own env; the results do not depend on the worker count (timings do).
"""

from __future__ import annotations

import importlib.metadata
import json
import statistics
import time
from pathlib import Path
from typing import Any

from tqdm import tqdm

from mpil.bench.timing import finish_machine_info, machine_info
from mpil.envs.meta_world import EPISODE_STEPS, check_task, expert_episodes, task_names
from mpil.io import write_json_atomic
from mpil.workers import worker_pool

REFERENCE = Path(__file__).parent / "reference" / "metaworld_experts.json"
MT1_CONTEXTS = 50  # metaworld's MT1 draws 50 contexts per task


def _mean_steps(rows: list[dict[str, Any]]) -> float | None:
    """Mean steps to the first success over the episodes with one."""
    steps = [r["first_success"] for r in rows if r["first_success"] is not None]
    return statistics.mean(steps) if steps else None


def compare(results: dict[str, dict[str, Any]], reference: dict[str, Any], seed: int,
            episodes: int) -> dict[str, Any]:
    """Per task of `results`, the reference's success counts over the same (first `episodes`) episodes and
    whether they differ; the mean ratio of steps to success. {"comparable": False, "why": ...} where the
    reference used another seed or fewer episodes."""
    ref_config = reference["config"]
    if ref_config["seed"] != seed or ref_config["episodes"] < episodes:
        return {"comparable": False, "why": f"reference has seed {ref_config['seed']} and {ref_config['episodes']} "
                                            f"episodes per task, this run seed {seed} and {episodes}"}
    tasks: dict[str, Any] = {}
    for name, result in results.items():
        ref = reference["results"].get(name)
        if ref is None:
            tasks[name] = {"missing": True, "changed": True}
            continue
        rows = ref["episodes"][:episodes]
        last, any_ = sum(r["success_last"] for r in rows), sum(r["success_any"] for r in rows)
        ours, theirs = _mean_steps(result["episodes"]), _mean_steps(rows)
        tasks[name] = {"success_last": last, "success_any": any_,
                       "changed": (last, any_) != (result["success_last"], result["success_any"]),
                       "steps_ratio": ours / theirs if ours and theirs else None}
    ratios = [t["steps_ratio"] for t in tasks.values() if t.get("steps_ratio")]
    return {"comparable": True, "mujoco": reference["machine"]["mujoco"],
            "metaworld": reference["machine"]["metaworld"], "tasks": tasks,
            "changed": sorted(n for n, t in tasks.items() if t["changed"]),
            "mean_steps_ratio": statistics.mean(ratios) if ratios else None}


def run_metaworld_benchmark(out: Path, *, tasks: list[str] | None = None, episodes: int = 3, seed: int = 42,
                            workers: int = 1, reference: Path | None = REFERENCE,
                            progress: bool = True) -> dict[str, Any]:
    """Run the experts on `tasks` (default: all 50), compare with `reference` (None: no comparison), print a
    table and write JSON to `out`; returns the JSON payload.

    Payload: {"config", "machine" (with the mujoco and metaworld versions), "results": {task: {"episodes":
    [{"success_last", "success_any", "first_success", "return"}], "success_last", "success_any", "cpu_s"}},
    "totals": {"episodes", "success_last_rate", "success_any_rate"}, "wall_s", "comparison"}.
    """
    if not 1 <= episodes <= MT1_CONTEXTS:
        raise ValueError(f"episodes must be in [1, {MT1_CONTEXTS}] (MT1 draws {MT1_CONTEXTS} contexts), "
                         f"got {episodes}")
    if workers < 1:
        raise ValueError(f"workers must be >= 1, got {workers}")
    names = [check_task(n) for n in tasks] if tasks else task_names()
    ref = json.loads(Path(reference).read_text()) if reference is not None else None
    info = machine_info()
    start = time.perf_counter()
    pool = worker_pool(min(workers, len(names)))
    try:
        args = (names, [seed] * len(names), [episodes] * len(names))
        jobs = pool.map(expert_episodes, *args) if pool else map(expert_episodes, *args)
        results = dict(zip(names, tqdm(jobs, total=len(names), desc="metaworld experts", unit="task",
                                       disable=not progress)))
    finally:
        if pool:
            pool.shutdown(cancel_futures=True)
    wall = time.perf_counter() - start
    total = episodes * len(names)
    payload: dict[str, Any] = {
        "benchmark": "metaworld experts (conformance of the MT50 tasks on the installed MuJoCo)",
        "config": {"tasks": names, "episodes": episodes, "seed": seed, "steps": EPISODE_STEPS, "workers": workers,
                   "contexts": "metaworld.MT1(task, seed).train_tasks[:episodes]"},
        "machine": {**finish_machine_info(info), **{p: importlib.metadata.version(p)
                                                   for p in ("mujoco", "metaworld", "gymnasium", "numpy")}},
        "results": results,
        "totals": {"episodes": total,
                   "success_last_rate": sum(r["success_last"] for r in results.values()) / total,
                   "success_any_rate": sum(r["success_any"] for r in results.values()) / total},
        "wall_s": wall,
        "comparison": compare(results, ref, seed, episodes) if ref is not None else None,
    }
    write_json_atomic(out, payload)
    print(format_table(payload))
    return payload


def format_table(payload: dict[str, Any]) -> str:
    """The per-task table of a `run_metaworld_benchmark` payload, changed tasks flagged."""
    config, cmp = payload["config"], payload["comparison"] or {}
    n, machine = config["episodes"], payload["machine"]
    ref_tasks = cmp.get("tasks", {}) if cmp.get("comparable") else {}
    head = f"reference (mujoco {cmp['mujoco']})" if ref_tasks else "reference"
    lines = [f"metaworld {machine['metaworld']} on mujoco {machine['mujoco']}: {n} episode(s) per task, seed "
             f"{config['seed']}, {config['steps']} steps; {payload['wall_s']:.0f} s with {config['workers']} worker(s)",
             f"| task | last | any | steps to success | {head} last / any | steps vs ref |",
             "|---|---|---|---|---|---|"]
    for name, result in payload["results"].items():
        steps = _mean_steps(result["episodes"])
        ref = ref_tasks.get(name)
        if ref is None:
            ref_text, ratio = "n/a", ""
        elif ref.get("missing"):
            ref_text, ratio = "not in reference **CHANGED**", ""
        else:
            ref_text = f"{ref['success_last']}/{n} / {ref['success_any']}/{n}" + (" **CHANGED**" if ref["changed"]
                                                                                 else "")
            ratio = f"{ref['steps_ratio']:.3f}" if ref["steps_ratio"] else ""
        lines.append(f"| {name} | {result['success_last']}/{n} | {result['success_any']}/{n} | "
                     f"{'' if steps is None else f'{steps:.0f}'} | {ref_text} | {ratio} |")
    totals = payload["totals"]
    lines.append(f"success at the last step {100 * totals['success_last_rate']:.1f} %, at any step "
                 f"{100 * totals['success_any_rate']:.1f} % of {totals['episodes']} episodes")
    if cmp.get("comparable"):
        ratio = cmp["mean_steps_ratio"]
        lines.append(f"changed against the reference: {', '.join(cmp['changed']) or 'none'}; mean steps to success "
                     f"{'n/a' if ratio is None else f'{ratio:.3f}'} x the reference's")
    elif cmp:
        lines.append(f"no comparison: {cmp['why']}")
    return "\n".join(lines)

