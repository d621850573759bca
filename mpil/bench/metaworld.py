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
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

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



def _cpu(fn: Callable[[], Any]) -> tuple[Any, float]:
    """`fn()` and the CPU seconds of this process it took."""
    start = time.process_time()
    result = fn()
    return result, time.process_time() - start


def run_metaworld_env_benchmark(out: Path, *, task: str = "pick-place-v3", episodes: int = 10,
                                seed: int = 0) -> dict[str, Any]:
    """Env steps per CPU second of the episodic Meta-World env against the raw metaworld env, with the same
    actions; print a table and write JSON to `out`. Returns the JSON payload.

    Per episode k (reset seed `seed` + k), interleaved so that a load change hits all three alike:
    `episodic`: `execute_prodmp` of a random ProDMP (8 basis functions per DoF, tau 5 s; the policy's
    whole episode: trajectory, P-controller, `mpil/MetaWorld-<task>-v0` through gym.make); `wrapper_step`: that
    env's `step` replaying the actions it sent; `raw_step`: metaworld's own env `step` replaying them from the
    same context (the floor). The raw replay must reproduce the episodic run's observations exactly (same
    actions, same physics), else a RuntimeError. Resets are not timed. One torch thread.
    """
    import gymnasium as gym
    import mujoco
    import torch

    from mpil.bench.timing import pinned_threads
    from mpil.envs.control import METAWORLD_P
    from mpil.envs.meta_world import make_env, seeded_reset
    from mpil.mp import ProDMP
    from mpil.rollout.sim import execute_prodmp

    if episodes < 1:
        raise ValueError(f"episodes must be >= 1, got {episodes}")
    check_task(task)
    cpu: dict[str, float] = {"episodic": 0.0, "wrapper_step": 0.0, "raw_step": 0.0}
    with pinned_threads(1):
        info = machine_info()
        env = gym.make(f"mpil/MetaWorld-{task}-v0", disable_env_checker=True)
        raw = make_env(task)
        mp = ProDMP(num_dof=4, num_basis=8, duration=EPISODE_STEPS * raw.dt, tau=5.0)
        rng = np.random.default_rng(seed)
        for k in range(episodes):
            obs, _ = env.reset(seed=seed + k)
            start = env.unwrapped.q  # type: ignore[attr-defined]
            # weights and goal scattered 5 cm around the start, finger commands in [-1, 1]
            params = np.repeat(start, 9) + rng.normal(0.0, 5.0, 36)
            params[27:] = rng.uniform(-1.0, 1.0, 9)
            rollout, cpu_s = _cpu(lambda: execute_prodmp(env, mp, torch.as_tensor(params), obs=obs, pd=METAWORLD_P))
            cpu["episodic"] += cpu_s
            env.reset(seed=seed + k)
            _, cpu_s = _cpu(lambda: [env.step(a) for a in rollout.actions])
            cpu["wrapper_step"] += cpu_s
            seeded_reset(raw, seed + k)
            replay, cpu_s = _cpu(lambda: [raw.step(a)[0] for a in rollout.actions])
            cpu["raw_step"] += cpu_s
            if not np.array_equal(np.asarray(replay), rollout.observations[1:]):
                raise RuntimeError(f"episode {k}: the raw env's replay differs from the episodic run")
        info = finish_machine_info(info)
    steps = episodes * EPISODE_STEPS
    rates = {name: steps / s for name, s in cpu.items()}
    payload: dict[str, Any] = {
        "benchmark": "metaworld episodic env vs raw metaworld env, same actions (steps per CPU second)",
        "config": {"task": task, "episodes": episodes, "steps": steps, "seed": seed,
                   "prodmp": {"num_basis": 8, "tau": 5.0}, "controller": "METAWORLD_P (Kp 1 per cm)"},
        "machine": {**info, "mujoco": mujoco.__version__, "metaworld": importlib.metadata.version("metaworld")},
        "cpu_s": cpu, "steps_per_cpu_s": rates,
        "vs_raw": {name: rates[name] / rates["raw_step"] for name in ("episodic", "wrapper_step")},
        "target_vs_raw": 0.8,
    }
    write_json_atomic(out, payload)
    load = "/".join(f"{x:.1f}" for x in info["load_average_before"]) or "n/a"
    lines = [f"{task}, {episodes} episodes x {EPISODE_STEPS} steps, load {load}; CPU time of this process",
             "| timing | steps per CPU s | vs raw |", "|---|---|---|"]
    lines += [f"| {name} | {rate:.0f} | {rate / rates['raw_step']:.2f} |" for name, rate in rates.items()]
    print("\n".join(lines))
    return payload
