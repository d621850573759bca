"""`mpil bench il-robot`: the cost of the robot IL pipeline (Sec. 3.5.3-3.5.4) on this machine: one training
epoch of a robot config (default configs/il/box_push.yaml) and closed-loop rollouts per second (mean
execution, IK + PD in MuJoCo, replanning as the config says) for 1 and more worker processes.

The issue's targets for 2 cores: a box-push training seed (the config's epochs) in <= 15 min and 100
closed-loop rollouts in <= 2 min; `seed_estimate_s` and `hundred_rollouts_s` are the numbers to compare.
"""

from __future__ import annotations

import functools
import time
from pathlib import Path
from typing import Any

from mpil.il.closed_loop import dataset_task, evaluate, model_policy, starts, summarize
from mpil.il.config import load_il_config
from mpil.il.train import train
from mpil.io import write_json_atomic
from mpil.runs import read_metrics


def robot_speed(config: Path | str, out: Path | str, *, data: str | None = None, epochs: int = 1,
                rollouts: int = 10, workers: tuple[int, ...] = (1, 2), threads: int = 1) -> dict[str, Any]:
    """Train `config` for `epochs` into out/run, time its epochs, then time `rollouts` closed-loop rollouts of
    it with each worker count; writes out/speed.json and returns it."""
    out = Path(out)
    overrides = [f"train.epochs={epochs}", f"train.threads={threads}", "train.progress=false"]
    cfg = load_il_config(config, overrides + ([f"data.path={data}"] if data else []))
    full = load_il_config(config).train.epochs
    run = train(cfg, out / "run")
    rows = read_metrics(run)
    epoch_s = min(r["epoch_time_s"] for r in rows)
    result: dict[str, Any] = {"config": str(config), "data": cfg.data.path,
                              "epoch_time_s": [r["epoch_time_s"] for r in rows], "config_epochs": full,
                              "seed_estimate_s": epoch_s * full, "rollouts": rollouts,
                              "replan_every": cfg.closed_loop.replan_every, "by_workers": {}}
    task = dataset_task(cfg.data.path)
    start_list = starts(cfg.data.path, rollouts, cfg.closed_loop.seed)
    for w in workers:
        clock = time.perf_counter()
        results = evaluate(functools.partial(model_policy, str(run), "last", "mean"), task, start_list,
                           space=cfg.closed_loop.space, replan_every=cfg.closed_loop.replan_every, workers=w,
                           progress=False)
        wall = time.perf_counter() - clock
        # a failed simulation ends its rollout early: counted, since it makes the rollouts cheaper than real ones
        result["by_workers"][str(w)] = {"wall_s": wall, "rollouts_per_s": rollouts / wall,
                                        "hundred_rollouts_s": 100 * wall / rollouts,
                                        "simulation_failures": summarize(results)["simulation_failures"]}
    write_json_atomic(out / "speed.json", result)
    print(f"{cfg.name}: epoch {epoch_s:.1f} s -> a {full}-epoch seed ~{epoch_s * full / 60:.1f} min; closed loop "
          + ", ".join(f"{w} worker{'s' if w != '1' else ''}: {r['rollouts_per_s']:.2f} rollouts/s "
                      f"(100 in {r['hundred_rollouts_s']:.0f} s; {r['simulation_failures']} failed simulations)"
                      for w, r in result["by_workers"].items()))
    return result
