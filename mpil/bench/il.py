"""`mpil bench il`: training speed of the closed-form ProDMP layer vs numerical DMP integration (Sec. 3.5.2).

Trains configs/il/one_digit_prodmp_mse.yaml and configs/il/one_digit_nn_dmp.yaml (same network, same MSE
loss; only the trajectory layer differs) for a few epochs on the same data and reports their epoch times.
The dissertation reports about 10x (105 vs 10 minutes on a GPU). To show where the time goes, it also times
the trajectory layer alone (`layer_times`): the two configs' heads map one batch of parameters to the
trajectory on the data's time grid, forward and backward of the MSE, without the CNN.
"""

from __future__ import annotations

import json
import statistics
import tempfile
from pathlib import Path
from typing import Any

import torch

from mpil.bench.mp import median_ms
from mpil.data.store import open_dataset
from mpil.il.config import load_il_config
from mpil.il.train import train
from mpil.io import write_json_atomic
from mpil.models.decoders import ParamGaussian
from mpil.models.heads import MPHead

# the repository's configs/ (beside the package), so the benchmark runs from any working directory
CONFIG_DIR = Path(__file__).resolve().parents[2] / "configs" / "il"
CONFIGS = {"prodmp_mse": "one_digit_prodmp_mse.yaml", "nn_dmp": "one_digit_nn_dmp.yaml"}


def layer_times(cfgs: dict[str, Any], times: torch.Tensor, *, batch: int, repeats: int = 10,
                seed: int = 0) -> dict[str, float]:
    """Median ms of one training step of each config's trajectory layer alone: normalised parameters
    (batch, P) -> mean trajectory on `times` (T,) s -> MSE to a random target -> backward."""
    generator = torch.Generator().manual_seed(seed)
    result = {}
    for name, cfg in cfgs.items():
        head = MPHead(cfg.model.mp)
        raw = torch.randn(batch, head.num_params, generator=generator, requires_grad=True)
        target = torch.randn(batch, times.shape[0], head.num_dof, generator=generator)

        def step() -> None:
            raw.grad = None
            traj = head.trajectory(head.denormalize(ParamGaussian(raw, None)), times)
            (traj - target).pow(2).mean().backward()

        result[name] = median_ms(step, repeats)
    return result


def speed(data_path: Path | str, out: Path | str, *, epochs: int = 2, threads: int = 0,
          config_dir: Path | str = CONFIG_DIR) -> dict[str, Any]:
    """Epoch times (s) of both pipelines, each trained for `epochs` from scratch (in a temporary run folder,
    so a second benchmark into the same `out` measures again); writes out/speed.json."""
    out, config_dir = Path(out), Path(config_dir)
    if not config_dir.is_dir():
        raise ValueError(f"bench il needs the IL configs of the repository, not found at {config_dir}")
    result: dict[str, Any] = {"epochs": epochs, "data": str(data_path)}
    cfgs = {name: load_il_config(config_dir / path, [f"data.path={data_path}", f"train.epochs={epochs}",
                                                     f"train.threads={threads}", "train.progress=false"])
            for name, path in CONFIGS.items()}
    out.mkdir(parents=True, exist_ok=True)
    for name, cfg in cfgs.items():
        with tempfile.TemporaryDirectory(dir=out, prefix=f".{name}-") as tmp:
            run = train(cfg, Path(tmp) / name)
            rows = [json.loads(line) for line in (run / "metrics.jsonl").read_text().splitlines()]
        times = [r["epoch_time_s"] for r in rows]
        result[name] = {"epoch_time_s": times, "median_epoch_s": statistics.median(times)}
    result["speedup"] = result["nn_dmp"]["median_epoch_s"] / result["prodmp_mse"]["median_epoch_s"]
    batch = cfgs["prodmp_mse"].train.batch_size
    with open_dataset(data_path, verify=False) as data:
        grid = torch.as_tensor(data.shared("times"), dtype=torch.float32)
    layer = layer_times(cfgs, grid, batch=batch)
    result["layer_ms"] = {"batch": batch, "time_steps": int(grid.shape[0]), **layer,
                          "speedup": layer["nn_dmp"] / layer["prodmp_mse"]}
    write_json_atomic(out / "speed.json", result)
    print(f"{'pipeline':<12} {'median epoch s':>15} {'layer ms':>9}\n"
          + "\n".join(f"{name:<12} {result[name]['median_epoch_s']:>15.2f} {layer[name]:>9.1f}" for name in CONFIGS)
          + f"\nNN-DMP / ProDMP epoch time: {result['speedup']:.2f}x ({epochs} epochs each); trajectory layer "
          f"alone (batch {batch}, {grid.shape[0]} steps, forward + backward): {result['layer_ms']['speedup']:.1f}x")
    return result
