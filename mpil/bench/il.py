"""`mpil bench il`: IL training speed: time to 1 px, and ProDMP vs numerical DMP integration (Sec. 3.5.2).

* Time to target (`time_to_target`): trains configs/il/one_digit.yaml (the deep ProDMP, pairwise NLL) as it
  is and reports the first epoch (and iteration) whose validation RMSE is at most the target (1 px), with the
  wall and CPU time of training up to it, and the test RMSE of the run's best checkpoint.
* Epoch times (`epoch_times`): trains configs/il/one_digit_prodmp_mse.yaml and one_digit_nn_dmp.yaml (same
  network, same MSE loss; only the trajectory layer differs) for a few epochs, in `rounds` interleaved
  rounds (the order alternates), and reports medians and spread of wall and CPU epoch times and the per-round
  ratios. The dissertation reports about 10x (105 vs 10 minutes on a GPU).
* One training step of one_digit.yaml by part (`step_profile`): median CPU ms of the data handling, the
  encoder (the two conv towers) forward and backward, the aggregator and decoders (with the 1,485-output
  Cholesky decoder) and the pairwise NLL forward, their backward, and the optimiser, with the encoder in
  the default memory layout and in channels_last, interleaved.
* The trajectory layer alone (`layer_times`): the two configs' heads map one batch of parameters to the
  trajectory on the data's time grid, forward and backward of the MSE, without the CNN.

Torch threads are pinned (default 1: on a shared 2-core machine two threads spin and run several times
slower) and the load average is recorded, since wall times on a loaded machine are inflated.
"""

from __future__ import annotations

import math
import os
import statistics
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import torch

from mpil.bench.mp import median_ms
from mpil.data.store import open_dataset
from mpil.il.config import ILConfig, load_il_config
from mpil.il.data import load_split
from mpil.il.train import load_run, shuffle_views, train, validate
from mpil.io import write_json_atomic
from mpil.models.config import build_model
from mpil.models.decoders import ParamGaussian
from mpil.models.encoders import ImageEncoder
from mpil.models.heads import MPHead
from mpil.models.nets import LatentGaussian
from mpil.runs import read_metrics

# the repository's configs/ (beside the package), so the benchmark runs from any working directory
CONFIG_DIR = Path(__file__).resolve().parents[2] / "configs" / "il"
CONFIGS = {"prodmp_mse": "one_digit_prodmp_mse.yaml", "nn_dmp": "one_digit_nn_dmp.yaml"}
TARGET_CONFIG = "one_digit.yaml"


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


STEP_PARTS = ("data", "encoder_forward", "decoder_forward", "loss_forward", "decoder_loss_backward",
              "encoder_backward", "optimizer")


def step_profile(cfg: ILConfig, *, repeats: int = 5, seed: int = 0) -> dict[str, dict[str, float]]:
    """Median CPU ms of each part of one training step of `cfg` (a digit config of an `MPModel` with a
    distribution), for the encoder in the default layout and in channels_last; the two models share their
    weights and alternate step by step. The backward pass is split at the latents: first the decoders and
    loss, then the encoder (from the latents' gradients)."""
    train_set = load_split(cfg.data, "train")
    generator = torch.Generator().manual_seed(seed)
    model = build_model(cfg.model, tuple(train_set.arrays["obs"].shape[2:]))
    pick = torch.randperm(len(train_set), generator=generator)[:cfg.data.normalization_samples]
    model.fit_normalization(train_set.times.double(), train_set.arrays["trajectories"][pick].double())
    opt = torch.optim.Adam(model.parameters(), lr=cfg.train.lr)
    samples: dict[str, dict[str, list[float]]] = {layout: {part: [] for part in (*STEP_PARTS, "total")}
                                                  for layout in ("contiguous", "channels_last")}
    order = torch.randperm(len(train_set), generator=generator)
    assert isinstance(model.encoder, ImageEncoder)  # a digit config
    for step in range(2 * repeats + 2):  # the first step of each layout is a warm-up
        layout = ("contiguous", "channels_last")[step % 2]
        model.encoder.set_channels_last(layout == "channels_last")
        clock, times = time.process_time(), []

        def lap() -> None:
            nonlocal clock
            now = time.process_time()
            times.append(now - clock)
            clock = now

        batch = train_set.take(order[:cfg.train.batch_size])
        obs = shuffle_views(batch["obs"], generator)
        lap()
        latents = model.encode(obs)
        lap()
        cut = LatentGaussian(*(t.detach().requires_grad_() for t in latents))
        pred = model.predict(cut, None)
        lap()
        loss = model.loss(pred, batch["trajectories"], train_set.times, generator=generator).mean()
        lap()
        opt.zero_grad(set_to_none=True)
        loss.backward()
        lap()
        torch.autograd.backward(list(latents), [cut.mean.grad, cut.var.grad])
        lap()
        torch.nn.utils.clip_grad_norm_(model.parameters(), cfg.train.grad_clip)
        opt.step()
        lap()
        if step >= 2:
            for part, t in zip((*STEP_PARTS, "total"), (*times, sum(times))):
                samples[layout][part].append(1e3 * t)
    return {layout: {part: statistics.median(v) for part, v in parts.items()} for layout, parts in samples.items()}


def _spread(values: Sequence[float]) -> dict[str, float]:
    return {"median": statistics.median(values), "min": min(values), "max": max(values)}


def epoch_times(cfgs: dict[str, ILConfig], out: Path, *, rounds: int) -> dict[str, Any]:
    """Wall and CPU epoch times of each config, trained from scratch once per round in temporary run folders
    under `out`; the order alternates between rounds, so a change in load hits both pipelines alike."""
    samples: dict[str, dict[str, list[float]]] = {name: {"wall": [], "cpu": []} for name in cfgs}
    ratios: dict[str, list[float]] = {"wall": [], "cpu": []}
    first, second = list(cfgs)
    for r in range(rounds):
        medians = {}
        for name in (first, second) if r % 2 == 0 else (second, first):
            with tempfile.TemporaryDirectory(dir=out, prefix=f".{name}-") as tmp:
                rows = read_metrics(train(cfgs[name], Path(tmp) / name))
            samples[name]["wall"] += [row["epoch_time_s"] for row in rows]
            samples[name]["cpu"] += [row["epoch_cpu_s"] for row in rows]
            medians[name] = {k: statistics.median(row[f"epoch_{c}_s"] for row in rows)
                             for k, c in (("wall", "time"), ("cpu", "cpu"))}
        for k in ratios:
            ratios[k].append(medians[second][k] / medians[first][k])
    result: dict[str, Any] = {name: {"epoch_time_s": v["wall"], "epoch_cpu_s": v["cpu"],
                                     "wall_s": _spread(v["wall"]), "cpu_s": _spread(v["cpu"])}
                              for name, v in samples.items()}
    result["ratio"] = {"of": f"{second} / {first}", "per_round_wall": ratios["wall"],
                       "per_round_cpu": ratios["cpu"], "wall": _spread(ratios["wall"]), "cpu": _spread(ratios["cpu"])}
    return result


def time_to_target(cfg: ILConfig, out: Path, *, target_px: float) -> dict[str, Any]:
    """Train `cfg` into out/<cfg.name> (resuming it if there) and report when the validation RMSE first
    reached `target_px`: epoch, iteration, training wall and CPU time up to then (CPU including validation),
    the load average; and the test RMSE of the best checkpoint."""
    run = train(cfg, out / cfg.name)
    rows = read_metrics(run)
    hit = next((row for row in rows if row["valid_rmse"] <= target_px), None)
    steps = math.ceil(len(load_split(cfg.data, "train")) / cfg.train.batch_size)
    run_cfg, model, ckpt = load_run(run)
    test = validate(model, load_split(run_cfg.data, "test"), run_cfg.data, run_cfg.train.batch_size, run_cfg.train.seed)
    result: dict[str, Any] = {"run": str(run), "target_px": target_px, "epochs": len(rows),
                              "iterations_per_epoch": steps, "final_valid_rmse": rows[-1]["valid_rmse"],
                              "train_time_s": rows[-1]["train_time_s"], "cpu_time_s": rows[-1]["cpu_time_s"],
                              "best_epoch": ckpt["epoch"], "best_test_rmse": test["rmse"],
                              "load_avg": _spread([row["load_avg"] for row in rows]), "reached": hit is not None}
    if hit is not None:
        result.update(epoch=hit["epoch"], iteration=hit["epoch"] * steps, valid_rmse=hit["valid_rmse"],
                      wall_s=hit["train_time_s"], cpu_s=hit["cpu_time_s"])
    return result


def speed(data_path: Path | str, out: Path | str, *, epochs: int = 2, rounds: int = 3, threads: int = 1,
          target_px: float = 1.0, target_overrides: Sequence[str] = (),
          config_dir: Path | str = CONFIG_DIR) -> dict[str, Any]:
    """The three benchmarks of the module doc; writes out/speed.json.

    epochs: epochs per pipeline and round of the epoch-time comparison; target_px: 0 skips the time-to-target
    training (the full one_digit.yaml run, minutes of CPU), which `target_overrides` ("key=value") may change.
    """
    out, config_dir = Path(out), Path(config_dir)
    if not config_dir.is_dir():
        raise ValueError(f"bench il needs the IL configs of the repository, not found at {config_dir}")
    if rounds < 1 or epochs < 1 or threads < 1 or target_px < 0:
        raise ValueError(f"bench il: rounds, epochs and threads must be >= 1 and target_px >= 0, got {rounds}, "
                         f"{epochs}, {threads}, {target_px}")
    torch.set_num_threads(threads)
    common = [f"data.path={data_path}", f"train.threads={threads}", "train.progress=false"]
    result: dict[str, Any] = {"data": str(data_path), "threads": threads, "load_avg_start": os.getloadavg(),
                              "epochs": epochs, "rounds": rounds}
    cfgs = {name: load_il_config(config_dir / path, [*common, f"train.epochs={epochs}"])
            for name, path in CONFIGS.items()}
    out.mkdir(parents=True, exist_ok=True)
    result["epoch_times"] = epoch_times(cfgs, out, rounds=rounds)
    batch = cfgs["prodmp_mse"].train.batch_size
    with open_dataset(data_path, verify=False) as data:
        grid = torch.as_tensor(data.shared("times"), dtype=torch.float32)
    layer = layer_times(cfgs, grid, batch=batch)
    result["layer_ms"] = {"batch": batch, "time_steps": int(grid.shape[0]), **layer,
                          "speedup": layer["nn_dmp"] / layer["prodmp_mse"]}
    target_cfg = load_il_config(config_dir / TARGET_CONFIG, [*common, *target_overrides])
    result["step_cpu_ms"] = {"batch": target_cfg.train.batch_size, **step_profile(target_cfg)}
    if target_px:
        result["time_to_target"] = time_to_target(target_cfg, out, target_px=target_px)
    result["load_avg_end"] = os.getloadavg()
    write_json_atomic(out / "speed.json", result)
    print(format_speed(result))
    return result


def format_speed(result: dict[str, Any]) -> str:
    """The benchmark as a few lines of text."""
    times, ratio, layer = result["epoch_times"], result["epoch_times"]["ratio"], result["layer_ms"]
    lines = [f"threads {result['threads']}, load average {result['load_avg_start'][0]:.1f} at the start",
             f"{'pipeline':<12} {'epoch wall s (min-max)':>24} {'epoch CPU s (min-max)':>23} {'layer ms':>9}"]
    for name in CONFIGS:
        w, c = times[name]["wall_s"], times[name]["cpu_s"]
        lines.append(f"{name:<12} {w['median']:>8.2f} ({w['min']:.2f}-{w['max']:.2f}) {c['median']:>10.2f} "
                     f"({c['min']:.2f}-{c['max']:.2f}) {layer[name]:>9.1f}")
    lines.append(f"{ratio['of']}: wall {ratio['wall']['median']:.2f}x ({ratio['wall']['min']:.2f}-"
                 f"{ratio['wall']['max']:.2f}), CPU {ratio['cpu']['median']:.2f}x ({ratio['cpu']['min']:.2f}-"
                 f"{ratio['cpu']['max']:.2f}) over {result['rounds']} rounds of {result['epochs']} epochs; layer "
                 f"alone (batch {layer['batch']}, {layer['time_steps']} steps, fwd + bwd): {layer['speedup']:.1f}x")
    step = result["step_cpu_ms"]
    lines.append(f"one training step of {TARGET_CONFIG} (batch {step['batch']}), median CPU ms: "
                 + "; ".join(f"{part} {step['contiguous'][part]:.0f} -> {step['channels_last'][part]:.0f}"
                             for part in (*STEP_PARTS, "total")) + " (default layout -> channels_last)")
    hit = result.get("time_to_target")
    if hit is not None and hit["reached"]:
        lines.append(f"{TARGET_CONFIG}: valid RMSE <= {hit['target_px']} px at epoch {hit['epoch']} (iteration "
                     f"{hit['iteration']}) after {hit['wall_s']:.0f} s wall, {hit['cpu_s']:.0f} s CPU; best "
                     f"checkpoint (epoch {hit['best_epoch']}) test RMSE {hit['best_test_rmse']:.3f} px")
    elif hit is not None:
        lines.append(f"{TARGET_CONFIG}: valid RMSE {hit['final_valid_rmse']:.3f} px after {hit['epochs']} epochs, "
                     f"target {hit['target_px']} px not reached")
    return "\n".join(lines)
