"""`mpil train-il`: train an IL model on a digit dataset (Sec. 3.5.2), reading top to bottom.

Run folder:
    config.yaml      the resolved config            git.txt         the source commit
    metrics.jsonl    one row per epoch (also .csv)  tb/             TensorBoard scalars
    checkpoints/last.pt (every epoch, resumable)    checkpoints/best.pt (best validation `select_by`)

A killed run resumes from `last.pt` and continues exactly as if it had not stopped: every epoch draws its
data order, view shuffles, time pairs and dropout masks from generators seeded by (seed, epoch).
"""

from __future__ import annotations

import csv
import io
import json
import logging
import math
import subprocess
import time
from pathlib import Path
from typing import Any

import torch
import yaml
from torch import Tensor
from tqdm import tqdm

from mpil.data import open_dataset
from mpil.models import losses
from mpil.il.config import DataConfig, ILConfig, config_to_dict, load_config
from mpil.il.factory import build_model
from mpil.io import write_atomic
from mpil.models import BoundaryState, TrajectoryModel

log = logging.getLogger(__name__)


# -- data -----------------------------------------------------------------------------------------------------
def load_split(data: DataConfig, split: str) -> tuple[dict[str, Tensor], Tensor]:
    """The observations, trajectories and labels of one split, in memory, and the shared times (T,) s."""
    with open_dataset(data.path) as ds:
        index = ds.split(split)
        labels = torch.from_numpy(ds.read("labels", index))
        if data.labels:
            index = index[torch.isin(labels, torch.tensor(data.labels)).numpy()]
        arrays = {key: torch.from_numpy(ds.read(key, index)) for key in (data.observation, "trajectories", "labels")}
        times = torch.from_numpy(ds.shared("times")).float()
    if len(index) == 0:
        raise ValueError(f"split {split!r} of {data.path} has no samples with labels {data.labels}")
    obs = arrays.pop(data.observation)
    arrays["obs"] = obs[:, None] if obs.dim() == 3 else obs  # always (N, M views, H, W)
    if max(data.obs_counts) > arrays["obs"].shape[1]:
        raise ValueError(f"data.obs_counts asks for {max(data.obs_counts)} views but {data.observation!r} has "
                         f"{arrays['obs'].shape[1]}")
    return arrays, times


def boundary(model: TrajectoryModel, traj: Tensor, times: Tensor, fraction: float) -> tuple[BoundaryState | None, int]:
    """The ground-truth state at `fraction` of the motion, where a replanned prediction starts (Table A.3).

    At t = 0 a model that predicts its start point gets no state. Returns (state, its time index).
    """
    k = round(fraction * (times.shape[0] - 1))
    if k == 0 and not model.needs_state:
        return None, 0
    vel = torch.gradient(traj, spacing=(times,), dim=1)[0][:, k]  # second-order differences
    return BoundaryState(times[k].expand(traj.shape[0]), traj[:, k], vel), k


def batch_loss(model: TrajectoryModel, obs: Tensor, traj: Tensor, times: Tensor, data: DataConfig,
               generator: torch.Generator) -> Tensor:
    """Loss averaged over the aggregation steps: the first m views for m in data.obs_counts (Sec. 3.5.2)."""
    latents = model.encode(obs)  # each view encoded once: (B, M, L)
    views = torch.arange(obs.shape[1], device=obs.device)
    fractions = data.replan_fractions or [0.0] * len(data.obs_counts)
    total = obs.new_zeros((), dtype=torch.float32)
    for m, fraction in zip(data.obs_counts, fractions):
        pred = model.predict(latents, (views < m).expand(obs.shape[0], -1))
        state, k = boundary(model, traj, times, fraction)
        total = total + model.loss(pred, traj, times, state=state, start_index=k, generator=generator).mean()
    return total / len(data.obs_counts)


def shuffle_views(obs: Tensor, generator: torch.Generator) -> Tensor:
    """A random order of the M views of every sample, so each view is seen first as often as the others."""
    order = torch.rand(obs.shape[:2], generator=generator).argsort(1)
    return obs[torch.arange(obs.shape[0])[:, None], order]


@torch.no_grad()
def validate(model: TrajectoryModel, arrays: dict[str, Tensor], times: Tensor, data: DataConfig,
             batch_size: int, seed: int) -> dict[str, float]:
    """Validation loss (fixed time pairs, same every epoch) and RMSE (px) of the mean for the last step."""
    model.eval()
    generator = torch.Generator().manual_seed(seed)
    fraction = (data.replan_fractions or [0.0])[-1]
    loss_sum, sq_sum, count = 0.0, 0.0, 0
    for start in range(0, arrays["obs"].shape[0], batch_size):
        obs, traj = arrays["obs"][start:start + batch_size], arrays["trajectories"][start:start + batch_size]
        loss_sum += float(batch_loss(model, obs, traj, times, data, generator)) * obs.shape[0]
        views = torch.arange(obs.shape[1]) < data.obs_counts[-1]
        pred = model(obs, views.expand(obs.shape[0], -1))
        state, k = boundary(model, traj, times, fraction)
        sq_sum += float(losses.mean_squared_distance(model.mean_trajectory(pred, times[k:], state), traj[:, k:]).sum())
        count += obs.shape[0]
    return {"loss": loss_sum / count, "rmse": math.sqrt(sq_sum / count)}


# -- bookkeeping ----------------------------------------------------------------------------------------------
def git_commit() -> str:
    try:
        out = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True, timeout=10,
                             cwd=Path(__file__).parent)
        return out.stdout.strip() or "unknown"
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def save(path: Path, payload: dict[str, Any]) -> None:
    buffer = io.BytesIO()
    torch.save(payload, buffer)
    write_atomic(path, lambda f: f.write(buffer.getvalue()))


def write_metrics(run: Path, history: list[dict[str, Any]]) -> None:
    """metrics.jsonl and metrics.csv, rewritten whole from the checkpointed history (consistent on resume)."""
    write_atomic(run / "metrics.jsonl", lambda f: f.write("".join(json.dumps(r) + "\n" for r in history).encode()))
    text = io.StringIO()
    writer = csv.DictWriter(text, fieldnames=list(history[0]))
    writer.writeheader()
    writer.writerows(history)
    write_atomic(run / "metrics.csv", lambda f: f.write(text.getvalue().encode()))


def load_run(run: Path | str, which: str = "best") -> tuple[ILConfig, TrajectoryModel, dict[str, Any]]:
    """Config, model (eval mode, weights of checkpoints/<which>.pt) and checkpoint of a run folder."""
    run = Path(run)
    path = run / "checkpoints" / f"{which}.pt"
    if not path.exists():
        raise ValueError(f"{run}: no checkpoint {path.name} (is it a train-il run folder?)")
    cfg = load_config(run / "config.yaml")
    ckpt = torch.load(path, map_location="cpu", weights_only=False)
    model = build_model(cfg.model)
    model.load_state_dict(ckpt["model"])
    return cfg, model.eval(), ckpt


# -- training -------------------------------------------------------------------------------------------------
def train(cfg: ILConfig, out: Path | str) -> Path:
    """Train `cfg` into the run folder `out` (resuming it if it holds a checkpoint of the same config)."""
    from torch.utils.tensorboard import SummaryWriter

    run = Path(out)
    resolved = yaml.safe_dump(config_to_dict(cfg), sort_keys=False)
    last = run / "checkpoints" / "last.pt"
    if last.exists() and (run / "config.yaml").read_text() != resolved:
        raise ValueError(f"{run} holds a run of a different config; choose another --out or delete it")
    write_atomic(run / "config.yaml", lambda f: f.write(resolved.encode()))
    write_atomic(run / "git.txt", lambda f: f.write((git_commit() + "\n").encode()))
    if cfg.train.threads:
        torch.set_num_threads(cfg.train.threads)
    seed = cfg.train.seed
    torch.manual_seed(seed)

    train_set, times = load_split(cfg.data, "train")
    valid_set, _ = load_split(cfg.data, "valid")
    n_train = train_set["obs"].shape[0]
    model = build_model(cfg.model, image_size=train_set["obs"].shape[-1])
    opt = torch.optim.Adam(model.parameters(), lr=cfg.train.lr, weight_decay=cfg.train.weight_decay)

    start_epoch, history, best = 0, [], {"epoch": -1, "value": math.inf}
    if last.exists():
        ckpt = torch.load(last, map_location="cpu", weights_only=False)
        model.load_state_dict(ckpt["model"])
        opt.load_state_dict(ckpt["optimizer"])
        start_epoch, history, best = ckpt["epoch"], ckpt["history"], ckpt["best"]
        log.info("resuming %s after epoch %d", run, start_epoch)
    else:  # fixed output normalisation from a seeded subset of the training demos
        pick = torch.randperm(n_train, generator=torch.Generator().manual_seed(seed))[:cfg.data.normalization_samples]
        model.fit_normalization(times.double(), train_set["trajectories"][pick].double())

    writer = SummaryWriter(str(run / "tb"), purge_step=start_epoch)
    clock = time.perf_counter()
    for epoch in range(start_epoch, cfg.train.epochs):
        torch.manual_seed(seed + 1 + epoch)  # dropout masks
        generator = torch.Generator().manual_seed(seed + 1 + epoch)  # order, views, time pairs
        model.train()
        order = torch.randperm(n_train, generator=generator)
        bar = tqdm(range(0, n_train, cfg.train.batch_size), desc=f"epoch {epoch + 1}/{cfg.train.epochs}",
                   unit="batch", disable=not cfg.train.progress, leave=False)
        t0, loss_sum = time.perf_counter(), 0.0
        for start in bar:
            idx = order[start:start + cfg.train.batch_size]
            obs = shuffle_views(train_set["obs"][idx], generator)
            loss = batch_loss(model, obs, train_set["trajectories"][idx], times, cfg.data, generator)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            grad_norm = torch.nn.utils.clip_grad_norm_(model.parameters(), cfg.train.grad_clip)
            opt.step()
            loss_sum += loss.item() * idx.shape[0]
            bar.set_postfix(loss=f"{loss.item():.3f}", grad=f"{float(grad_norm):.1f}")
        epoch_time = time.perf_counter() - t0
        valid = validate(model, valid_set, times, cfg.data, cfg.train.batch_size, seed)

        row = {"epoch": epoch + 1, "train_loss": loss_sum / n_train, "valid_loss": valid["loss"],
               "valid_rmse_px": valid["rmse"], "epoch_time_s": epoch_time,
               "train_time_s": (history[-1]["train_time_s"] if history else 0.0) + epoch_time}
        history.append(row)
        for key, value in row.items():
            if key != "epoch":
                writer.add_scalar(key, value, epoch + 1)
        value = valid[cfg.train.select_by]
        if value < best["value"]:
            best = {"epoch": epoch + 1, "value": value}
        payload = {"model": model.state_dict(), "optimizer": opt.state_dict(), "epoch": epoch + 1,
                   "history": history, "best": best}
        if best["epoch"] == epoch + 1:
            save(run / "checkpoints" / "best.pt", payload)
        save(last, payload)
        write_metrics(run, history)
        if cfg.train.progress:
            tqdm.write(f"epoch {epoch + 1}: train {row['train_loss']:.4f}  valid {valid['loss']:.4f}  "
                       f"rmse {valid['rmse']:.3f} px  ({epoch_time:.1f} s)")
    writer.close()
    log.info("trained %s in %.1f s", run, time.perf_counter() - clock)
    return run
