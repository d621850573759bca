"""`mpil train-il`: train an IL model on digits (Sec. 3.5.2) or robot demo segments (Sec. 3.5.3-3.5.4).

Reads top to bottom: data (`mpil.il.data`), model (`mpil.models.config.build_model`), then one loop over
epochs of shuffled batches, validation, checkpointing. The run folder's books (config, commit, metrics,
TensorBoard, checkpoints, resume checks) are `mpil.runs.RunFolder`; with every best checkpoint the run also
writes RUN/policy.pt, the policy alone (`mpil.policies`: model, observation processor, action space), which
`mpil eval il` evaluates also when copied alone and RL fine-tuning can start from.

A killed run resumes from `last.pt` and continues exactly as if it had not stopped: every epoch draws its
data order, view shuffles, time pairs and dropout masks from generators seeded by (seed, epoch). A run may
be resumed with more epochs; other changes that alter the result (or another dataset) are refused.
"""

from __future__ import annotations

import logging
import math
import os
import time
from collections.abc import Mapping
from dataclasses import replace
from pathlib import Path
from typing import Any, NamedTuple

import torch
import yaml
from torch import Tensor
from tqdm import tqdm

from mpil.data import open_dataset
from mpil.data.store import StoredDataset
from mpil.config import config_to_dict, convert
from mpil.il.config import DataConfig, ILConfig, check_horizon, load_il_config
from mpil.il.data import TrainingSet, load_split, observation_processor
from mpil.il.schedule import learning_rate
from mpil.io import lock_dir
from mpil.models import ParamGaussian, TrajectoryModel, losses
from mpil.mp import BoundaryState
from mpil.models.config import build_model
from mpil.mp import finite_difference_velocity
from mpil.policies import POLICY_FILE, ActionSpace, TrajectoryPolicy, array_columns, gripper_rule, load
from mpil.runs import DivergedError, DivergenceGuard, RunFolder, load_model

log = logging.getLogger(__name__)

# config fields that do not change what a run computes (compared on resume; the dataset by its checksum)
BOOKKEEPING = ("train.progress", "train.threads", "data.path", *(f"closed_loop.{k}" for k in
               ("space", "replan_every", "modes", "rollouts", "seed")))


# -- losses ---------------------------------------------------------------------------------------------------
def boundary(model: TrajectoryModel, traj: Tensor, times: Tensor, fraction: float) -> tuple[BoundaryState | None, int]:
    """The ground-truth state at `fraction` of the motion, where a replanned prediction starts (Table A.3).

    At t = 0 a model that predicts its start point gets no state. Returns (state, its time index).
    """
    k = round(fraction * (times.shape[0] - 1))
    if k == 0 and not model.needs_state:
        return None, 0
    vel = finite_difference_velocity(traj, times)[:, k]
    return BoundaryState(times[k].expand(traj.shape[0]), traj[:, k], vel), k


def batch_loss(model: TrajectoryModel, batch: dict[str, Tensor], times: Tensor, data: DataConfig,
               generator: torch.Generator) -> Tensor:
    """Mean loss of a batch. Digit samples: averaged over the aggregation steps, the first m views for m in
    data.obs_counts (Sec. 3.5.2); episode segments: one prediction from the given boundary state."""
    obs, traj = batch["obs"], batch["trajectories"]
    latents = model.encode(obs)  # each view encoded once: (B, M, L)
    if "state_pos" in batch:
        pred = model.predict(latents, batch["mask"])
        return model.loss(pred, traj, times, state=segment_state(batch), generator=generator).mean()
    views = torch.arange(obs.shape[1], device=obs.device)
    fractions = data.replan_fractions or [0.0] * len(data.obs_counts)
    total = obs.new_zeros((), dtype=torch.float32)
    for m, fraction in zip(data.obs_counts, fractions):
        pred = model.predict(latents, (views < m).expand(obs.shape[0], -1))
        state, k = boundary(model, traj, times, fraction)
        total = total + model.loss(pred, traj, times, state=state, start_index=k, generator=generator).mean()
    return total / len(data.obs_counts)


def segment_state(batch: dict[str, Tensor]) -> BoundaryState:
    """The boundary state of episode segments: local time 0, the target's position and velocity."""
    pos = batch["state_pos"]
    return BoundaryState(pos.new_zeros(pos.shape[0]), pos, batch["state_vel"])


def shuffle_views(obs: Tensor, generator: torch.Generator) -> Tensor:
    """A random order of the M views of every sample, so each view is seen first as often as the others."""
    order = torch.rand(obs.shape[:2], generator=generator).argsort(1)
    return obs[torch.arange(obs.shape[0])[:, None], order]


@torch.no_grad()
def validate(model: TrajectoryModel, data_set: TrainingSet, data: DataConfig, batch_size: int,
             seed: int) -> dict[str, float]:
    """Validation loss (fixed time pairs, same every epoch) and RMSE (units of the trajectory) of the mean
    prediction: for digits that of the last aggregation step, for segments over the predicted horizon.

    Also "input_spread" and "output_spread": the largest difference of any sample's observations and of its
    predicted mean (parameters, or the network's output) from the first sample's. A network whose weights
    collapsed to zero gives every sample the same output (0.0) whatever it observes."""
    model.eval()
    generator = torch.Generator().manual_seed(seed)
    times = data_set.times
    fraction = (data.replan_fractions or [0.0])[-1]
    loss_sum, sq_sum, count = 0.0, 0.0, 0
    first_obs = first_out = None
    spread = {"input_spread": 0.0, "output_spread": 0.0}
    for start in range(0, len(data_set), batch_size):
        batch = data_set.take(slice(start, start + batch_size))
        obs, traj = batch["obs"], batch["trajectories"]
        loss_sum += float(batch_loss(model, batch, times, data, generator)) * obs.shape[0]
        if data_set.is_segments:
            pred = model(obs, batch["mask"])
            mean = model.mean_trajectory(pred, times, segment_state(batch))
        else:
            views = torch.arange(obs.shape[1]) < data.obs_counts[-1]
            pred = model(obs, views.expand(obs.shape[0], -1))
            state, k = boundary(model, traj, times, fraction)
            mean, traj = model.mean_trajectory(pred, times[k:], state), traj[:, k:]
        out = pred.mean if isinstance(pred, ParamGaussian) else pred
        if first_obs is None or first_out is None:  # the first batch (both are set together)
            first_obs, first_out = obs[0].float(), out[0]
        spread["input_spread"] = max(spread["input_spread"], float((obs.float() - first_obs).abs().max()))
        spread["output_spread"] = max(spread["output_spread"], float((out - first_out).abs().max()))
        sq_sum += float(losses.mean_squared_distance(mean, traj).sum())
        count += obs.shape[0]
    return {"loss": loss_sum / count, "rmse": math.sqrt(sq_sum / count), **spread}


def load_run_config(run: Path) -> ILConfig:
    """The config of a train-il run folder (ValueError naming the folder for another one, e.g. an RL run)."""
    path = run / "config.yaml"
    if not path.exists():
        raise ValueError(f"{run}: no config.yaml (is it a train-il run folder?)")
    try:
        raw = yaml.safe_load(path.read_text())
    except yaml.YAMLError:
        raw = None  # load_il_config names the syntax error
    if isinstance(raw, dict) and "algo" in raw:  # the books of `mpil finetune` (`mpil.rl.session`)
        raise ValueError(f"{run} is an RL run (mpil finetune --algo {raw['algo']}), not a train-il run; evaluate it "
                         f"with 'mpil eval rl {run}'")
    return load_il_config(path)


def load_run(run: Path | str, which: str = "best") -> tuple[ILConfig, TrajectoryModel, dict[str, Any]]:
    """Config, model (eval mode, weights of checkpoints/<which>.pt) and checkpoint of a train-il run folder."""
    run = Path(run)
    cfg = load_run_config(run)
    model, ckpt = load_model(run, which)
    if config_to_dict(cfg.model) != ckpt["model_config"]:
        raise ValueError(f"{run}: config.yaml's model does not match checkpoints/{which}.pt")
    return cfg, model, ckpt


def policy_of(cfg: ILConfig, model: TrajectoryModel, ckpt: Mapping[str, Any]) -> TrajectoryPolicy:
    """The policy of `model` trained with `cfg`: the observation processor of cfg.data, the action space of
    cfg.closed_loop (robot demos; the dataset at cfg.data.path gives the control step, for digits also the time
    grid), and from the checkpoint `ckpt` its "obs_shape", "epoch", "task" and data "fingerprints"."""
    with open_dataset(cfg.data.path) as ds:
        layout, fps, builder = ds.info.layout, ds.info.fps, ds.info.builder
        times = None if layout == "episodes" else ds.shared("times")
    task, loop = ckpt.get("task", builder), cfg.closed_loop
    action = ActionSpace(loop.space, 1.0 / fps, cfg.data.horizon_steps, loop.replan_every,
                         gripper_rule(task, loop.space)) if times is None else \
        ActionSpace("image", 1.0 / fps, len(times) - 1)
    return TrajectoryPolicy(model, cfg.model, tuple(ckpt["obs_shape"]), observation_processor(cfg.data, layout),
                            action, task=task, data_path=str(Path(cfg.data.path).resolve()),
                            data_fingerprint=ckpt.get("fingerprints", {}).get("data"), epoch=ckpt["epoch"],
                            config=config_to_dict(cfg))


class LoadedPolicy(NamedTuple):
    """What `mpil eval il` evaluates: the policy, the config whose data and closed_loop sections say how (a run
    folder's config.yaml, or a policy file's training config with data.path its recorded dataset), how the
    metrics name it ({"run", "checkpoint", "epoch"} or {"policy", "epoch"}) and where its output goes by default."""

    cfg: ILConfig
    policy: TrajectoryPolicy
    about: dict[str, Any]
    out: Path

    @property
    def name(self) -> str:
        """The run folder or policy file, as messages name it."""
        return self.about.get("run", self.about.get("policy", ""))


def load_policy(path: Path | str, which: str | None = None, data: Path | str | None = None) -> LoadedPolicy:
    """The policy of a train-il run folder (its checkpoints/<which>.pt, default best, and config.yaml) or of a
    policy file (`mpil.policies.load`; `which` must be None), with its dataset at `data` if given."""
    path = Path(path)
    if path.is_dir():
        cfg, model, ckpt = load_run(path, which or "best")
        if data is not None:
            cfg = replace(cfg, data=replace(cfg.data, path=str(data)))
        about = {"run": str(path), "checkpoint": which or "best", "epoch": ckpt["epoch"]}
        return LoadedPolicy(cfg, policy_of(cfg, model, ckpt), about, path / "eval")
    if which is not None:
        raise ValueError(f"{path} is a policy file: --checkpoint picks the checkpoint of a run folder")
    policy = load(path)
    try:
        cfg = convert(ILConfig, policy.config, "")
    except ValueError as e:
        raise ValueError(f"{path}: its training config: {e}") from None
    cfg = replace(cfg, data=replace(cfg.data, path=str(policy.data_path if data is None else data)))
    return LoadedPolicy(cfg, policy, {"policy": str(path), "epoch": policy.epoch}, path.parent / f"{path.stem}_eval")


def check_trained_data(loaded: LoadedPolicy) -> None:
    """ValueError unless the dataset at loaded.cfg.data.path is the one its policy was trained on (the file
    checksum `train` recorded as its data fingerprint); a policy without a fingerprint passes."""
    trained, where = loaded.policy.data_fingerprint, loaded.cfg.data.path
    if trained is None:
        return
    with open_dataset(where) as ds:
        now = ds.checksum
    if now != trained:  # a rebuild with another seed or recipe: the metrics would silently be of other data
        raise ValueError(f"{where} is not the dataset {loaded.name} was trained on (fingerprint {trained[:12]}..., "
                         f"now {now[:12]}...); rebuild it as it was or retrain")


def longest_episode(ds: StoredDataset, data: DataConfig) -> int | None:
    """Control steps of the longest episode of `ds` (None when its first target array is not stored, which
    `load_split` reports)."""
    name = array_columns(data.target[0])[0]
    if name not in {spec.name for spec in ds.info.arrays}:
        return None
    return max(len(ds.episode(i, [name])[0][name]) for i in range(len(ds)))


# -- training -------------------------------------------------------------------------------------------------
def train(cfg: ILConfig, out: Path | str) -> Path:
    """Train `cfg` into the run folder `out` (resuming it if it holds a checkpoint of a compatible run).

    The folder is locked for the run (`mpil.io.lock_dir`): a second run into it is refused with one line."""
    with lock_dir(out, "train-il"):
        return _train(cfg, Path(out))


def _train(cfg: ILConfig, out: Path) -> Path:
    with open_dataset(cfg.data.path) as ds:  # the file checksum now; each array load_split reads, at its read
        fingerprint, task = ds.checksum, ds.info.builder
        steps = longest_episode(ds, cfg.data) if ds.info.layout == "episodes" else None
        if steps is not None and ds.info.fps:  # before the segments are cut: a long horizon makes them large
            check_horizon(cfg, steps, ds.info.fps, cfg.data.path)
    run = RunFolder(out, config_to_dict(cfg), ignore=BOOKKEEPING, may_grow=("train.epochs",),
                    fingerprints={"data": fingerprint})
    state = run.resume_state()
    if cfg.train.threads:
        torch.set_num_threads(cfg.train.threads)
    seed = cfg.train.seed
    torch.manual_seed(seed)

    train_set = load_split(cfg.data, "train")
    valid_set = load_split(cfg.data, "valid")
    n_train, times = len(train_set), train_set.times
    obs_shape = tuple(train_set.arrays["obs"].shape[2:])
    model = build_model(cfg.model, obs_shape)
    opt = torch.optim.Adam(model.parameters(), lr=cfg.train.lr, weight_decay=cfg.train.weight_decay)

    start_epoch, best = 0, {"epoch": -1, "value": math.inf}
    if state is not None:
        model.load_state_dict(state["model"])
        opt.load_state_dict(state["optimizer"])
        start_epoch, best = state["epoch"], state["best"]
        log.info("resuming %s after epoch %d", run.path, start_epoch)
    else:  # fixed output normalisation from a seeded subset of the training demos
        pick = torch.randperm(n_train, generator=torch.Generator().manual_seed(seed))[:cfg.data.normalization_samples]
        model.fit_normalization(times.double(), train_set.arrays["trajectories"][pick].double(),
                                train_set.arrays["obs"][pick])
    policy = policy_of(cfg, model, {"obs_shape": obs_shape, "task": task, "epoch": start_epoch,
                                    "fingerprints": run.fingerprints})
    run.start()  # only now: a run that fails during setup leaves nothing behind

    guard = DivergenceGuard()
    for row in run.history:
        for name in ("train_loss", "valid_rmse"):
            guard.check(name.replace("_", " "), row[name], f"epoch {row['epoch']}")
    steps_per_epoch = math.ceil(n_train / cfg.train.batch_size)
    schedule: dict[str, Any] = {"lr": cfg.train.lr, "warmup_steps": round(cfg.train.warmup_epochs * steps_per_epoch),
                                "decay_steps": cfg.train.decay_epochs * steps_per_epoch,
                                "final_fraction": cfg.train.final_lr_fraction}
    clock = time.perf_counter()
    try:
        for epoch in range(start_epoch, cfg.train.epochs):
            torch.manual_seed(seed + 1 + epoch)  # dropout masks
            generator = torch.Generator().manual_seed(seed + 1 + epoch)  # order, views, time pairs
            model.train()
            order = torch.randperm(n_train, generator=generator)
            bar = tqdm(range(0, n_train, cfg.train.batch_size), desc=f"epoch {epoch + 1}/{cfg.train.epochs}",
                       unit="batch", disable=not cfg.train.progress, leave=False)
            t0, cpu0, loss_sum = time.perf_counter(), time.process_time(), 0.0
            for i, start in enumerate(bar):
                for group in opt.param_groups:
                    group["lr"] = learning_rate(epoch * steps_per_epoch + i, **schedule)
                batch = train_set.take(order[start:start + cfg.train.batch_size])
                if not train_set.is_segments:
                    batch["obs"] = shuffle_views(batch["obs"], generator)
                try:
                    loss = batch_loss(model, batch, times, cfg.data, generator)
                except torch.linalg.LinAlgError as e:  # a covariance that is no longer positive definite
                    raise DivergedError(f"epoch {epoch + 1}: the predicted covariance broke down ({e}); stopped, "
                                        "the last good checkpoint is kept (lower the learning rate)") from None
                where = f"epoch {epoch + 1}, batch {start // cfg.train.batch_size + 1}"
                guard.check("train loss", loss.item(), where)
                opt.zero_grad(set_to_none=True)
                loss.backward()
                grad_norm = torch.nn.utils.clip_grad_norm_(model.parameters(), cfg.train.grad_clip)
                opt.step()
                loss_sum += loss.item() * batch["obs"].shape[0]
                bar.set_postfix(loss=f"{loss.item():.3f}", grad=f"{float(grad_norm):.1f}")
            epoch_time, epoch_cpu = time.perf_counter() - t0, time.process_time() - cpu0
            valid = validate(model, valid_set, cfg.data, cfg.train.batch_size, seed)
            total_cpu = time.process_time() - cpu0  # training and validation
            guard.check("valid loss", valid["loss"], f"epoch {epoch + 1}")
            guard.check("valid rmse", valid["rmse"], f"epoch {epoch + 1}")
            if valid["output_spread"] == 0.0 and valid["input_spread"] > 0.0:
                raise DivergedError(f"epoch {epoch + 1}: the network gives every validation sample the same output "
                                    "whatever it observes (its weights collapsed); stopped, the last good checkpoint "
                                    "is kept (lower train.weight_decay or the learning rate)")

            row = {"epoch": epoch + 1, "train_loss": loss_sum / n_train, "valid_loss": valid["loss"],
                   "valid_rmse": valid["rmse"], "lr": opt.param_groups[0]["lr"], "epoch_time_s": epoch_time,
                   "epoch_cpu_s": epoch_cpu, "load_avg": os.getloadavg()[0],
                   "train_time_s": (run.history[-1]["train_time_s"] if run.history else 0.0) + epoch_time,
                   "cpu_time_s": (run.history[-1].get("cpu_time_s", 0.0) if run.history else 0.0) + total_cpu}
            run.log(row, epoch + 1)
            value = valid[cfg.train.select_by]
            if value < best["value"]:
                best = {"epoch": epoch + 1, "value": value}
                policy.epoch = epoch + 1  # before the checkpoints: a resume from the last one writes it again
                policy.save(run.path / POLICY_FILE)
            run.save({"model": model.state_dict(), "optimizer": opt.state_dict(), "epoch": epoch + 1, "best": best,
                      "model_config": config_to_dict(cfg.model), "obs_shape": list(obs_shape), "task": task},
                     best=best["epoch"] == epoch + 1)
            if cfg.train.progress:
                tqdm.write(f"epoch {epoch + 1}: train {row['train_loss']:.4f}  valid {valid['loss']:.4f}  "
                           f"rmse {valid['rmse']:.3f}  ({epoch_time:.1f} s)")
    finally:
        run.close()
    log.info("trained %s in %.1f s", run.path, time.perf_counter() - clock)
    return run.path
