"""`mpil bench il`: training speed of the closed-form ProDMP layer vs numerical DMP integration (Sec. 3.5.2).

Trains configs/il/one_digit_prodmp_mse.yaml and configs/il/one_digit_nn_dmp.yaml (same network, same MSE
loss; only the trajectory layer differs) for a few epochs on the same data and reports their epoch times.
The dissertation reports about 10x (105 vs 10 minutes on a GPU).
"""

from __future__ import annotations

import json
import statistics
from pathlib import Path
from typing import Any

from mpil.il.config import load_config
from mpil.il.train import train
from mpil.io import write_json_atomic

CONFIGS = {"prodmp_mse": "configs/il/one_digit_prodmp_mse.yaml", "nn_dmp": "configs/il/one_digit_nn_dmp.yaml"}


def speed(data_path: Path | str, out: Path | str, *, epochs: int = 2, threads: int = 0,
          config_dir: Path | str = ".") -> dict[str, Any]:
    """Epoch times (s) of both pipelines trained for `epochs` into out/<name>; writes out/speed.json."""
    out = Path(out)
    result: dict[str, Any] = {"epochs": epochs, "data": str(data_path)}
    for name, path in CONFIGS.items():
        cfg = load_config(Path(config_dir) / path, [f"data.path={data_path}", f"train.epochs={epochs}",
                                                    f"train.threads={threads}", "train.progress=false"])
        run = train(cfg, out / name)
        rows = [json.loads(line) for line in (run / "metrics.jsonl").read_text().splitlines()]
        times = [r["epoch_time_s"] for r in rows]
        result[name] = {"epoch_time_s": times, "median_epoch_s": statistics.median(times)}
    result["speedup"] = result["nn_dmp"]["median_epoch_s"] / result["prodmp_mse"]["median_epoch_s"]
    write_json_atomic(out / "speed.json", result)
    print(f"{'pipeline':<12} {'median epoch s':>15}\n"
          + "\n".join(f"{name:<12} {result[name]['median_epoch_s']:>15.2f}" for name in CONFIGS)
          + f"\nNN-DMP / ProDMP epoch time: {result['speedup']:.2f}x ({epochs} epochs each)")
    return result
