"""`mpil eval il RUN_DIR|POLICY_FILE`: test-split metrics and the figures of Sec. 3.5.2 for a train-il run or
policy file on digits; those on robot demos are evaluated in closed loop (`mpil.il.closed_loop`, Sec.
3.5.3-3.5.4), see `evaluate_runs`.

Metrics (metrics.json), per number of aggregated views m of the config's data.obs_counts:
* rmse_px: RMS Euclidean distance (px) of the mean trajectory to the ground truth; endpoint_px: mean end-point error.
* pairwise_nll: Eq. 3.22 on 45 fixed random pairs; trajectory_nll: the whole trajectory on a 0.1 s grid
  (31 times), both in nats per trajectory (distribution models only).
* sample_asa_ratio: mean squared acceleration of sampled trajectories over that of the data (1 = as smooth
  as the demonstrations; independent per-step samples are far rougher); sample_rmse_px.
* temporal correlation, at lags of CORRELATION_LAGS_S: residual_corr, the correlation of the demo's deviation
  from the predicted mean at t and t + lag (how the data departs from the prediction), sample_corr, the same
  for sampled trajectories (how the model says it departs), and corr_gap, their mean absolute difference
  (0: the samples reproduce the data's temporal correlation).
* with replan_fractions: pos_jump_px and vel_jump_px_s, the mean jump of the executed trajectory at the
  replanning points (0 for a ProDMP, which starts from the executed state).
Figures: samples.png (Fig. 3.6), views.png (Fig. 3.7, several views), replanning.png (Fig. 3.8) and
replanning_xy.png (the executed x and y over time, where jumps at the replanning points show).
"""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Any

import torch
from torch import Tensor

from mpil.data import open_dataset
from mpil.il.closed_loop import describe_source, evaluate_run, format_closed_loop, plot_commands
from mpil.il.config import ILConfig
from mpil.il.data import load_split
from mpil.il.train import LoadedPolicy, check_trained_data, load_policy
from mpil.io import save_figure, write_json_atomic
from mpil.models import TrajectoryModel, losses
from mpil.models.losses import draw_pairs
from mpil.mp import finite_difference_velocity
from mpil.mp import BoundaryState
from mpil.rollout import replan


CORRELATION_LAGS_S = (0.1, 0.3, 0.5, 1.0)


def _lag_products(dev: Tensor, lags: list[int]) -> Tensor:
    """(len(lags), 3) sums of d_t d_(t+l), d_t^2 and d_(t+l)^2 over deviations `dev` (..., T, D)."""
    rows = []
    for lag in lags:
        a, b = dev[..., :-lag, :], dev[..., lag:, :]
        rows.append(torch.stack([(a * b).sum(), a.pow(2).sum(), b.pow(2).sum()]))
    return torch.stack(rows)


def _correlations(products: Tensor) -> list[float]:
    return (products[:, 0] / (products[:, 1] * products[:, 2]).sqrt()).tolist()


def _views_mask(obs: Tensor, m: int) -> Tensor:
    return (torch.arange(obs.shape[1]) < m).expand(obs.shape[0], -1)


def _asa(traj: Tensor, times: Tensor) -> Tensor:
    """Mean squared acceleration (units^2 / s^4) of trajectories (..., T, D), by second differences."""
    dt = float(times[1] - times[0])
    return ((traj[..., 2:, :] - 2 * traj[..., 1:-1, :] + traj[..., :-2, :]) / dt**2).pow(2).mean((-2, -1))


def execute_replanning(model: TrajectoryModel, obs: Tensor, times: Tensor, counts: list[int],
                       fractions: list[float]) -> tuple[Tensor, list[int], Tensor, Tensor]:
    """Write with replanning (Fig. 3.8): prediction i uses the first counts[i] views and starts at
    fractions[i] from the state of the trajectory executed so far (position and velocity).

    Returns the executed mean trajectory (B, T, D), the switch indices, and the position and velocity jumps
    (B, number of replans) of the new plan against the executed one at each switch.
    """
    starts = [round(f * (times.shape[0] - 1)) for f in fractions]

    def plan(i: int, at: BoundaryState | None) -> Tensor:
        pred = model(obs, _views_mask(obs, counts[i]))
        if at is None:
            return model.mean_trajectory(pred, times)
        state = at._replace(init_time=at.init_time.expand(obs.shape[0]))
        return model.mean_trajectory(pred, times[starts[i]:], state)

    done = replan(plan, times, starts)
    return done.executed, done.starts, done.pos_jumps, done.vel_jumps


def output_names(runs: list[Path]) -> list[str]:
    """One distinct output folder name per run: its folder name, joined with as many parent folders as tell
    it apart from the others ("a_run", "b_run" for a/run and b/run). ValueError for a run named twice."""
    full = [Path(r).resolve().parts[1:] for r in runs]  # without the root, which is no name
    for i, parts in enumerate(full):
        if parts in full[:i]:
            raise ValueError(f"{runs[i]}: the run is named twice")
    names = []
    for parts in full:
        depth = 1
        while any(other != parts and other[-depth:] == parts[-depth:] for other in full):
            depth += 1
        names.append("_".join(parts[-depth:]))
    if len(set(names)) < len(names):  # e.g. a/b/run next to a_b/run
        raise ValueError(f"cannot give the runs {', '.join(map(str, runs))} distinct output folder names; "
                         "evaluate them one at a time with --out")
    return names


def _is_robot_run(loaded: LoadedPolicy, split: str, *, rollouts: int | None, num_samples: int | None,
                  replan: list[float] | None) -> bool:
    """Whether `loaded` is a policy on robot demos (closed loop) rather than digits. ValueError when its dataset
    has no `split` or when an option given (not None) has no meaning for its kind."""
    name, path = loaded.name, loaded.cfg.data.path
    with open_dataset(path) as ds:
        splits = list(ds.info.splits)
    if split not in splits:
        raise ValueError(f"{name}: its dataset {path} has no split {split!r} (--split; it has {', '.join(splits)})")
    robot = loaded.policy.processor.kind == "vectors"
    if robot and num_samples is not None:
        raise ValueError(f"{name} is a robot run, evaluated in closed loop: --samples (trajectory samples per digit) "
                         "has no meaning for it (its config's closed_loop.modes picks mean or sample execution)")
    if robot and replan is not None:
        raise ValueError(f"{name} is a robot run, evaluated in closed loop: --replan (fractions of a digit's "
                         "motion) has no meaning for it (it replans every closed_loop.replan_every steps)")
    if not robot and rollouts is not None:
        raise ValueError(f"{name} is a digit run: --rollouts (closed-loop starts) applies to robot runs only")
    return robot


def evaluate_runs(runs: list[Path | str], out: Path | str | None = None, *, rollouts: int | None = None,
                  workers: int | None = None, which: str | None = None, progress: bool = True,
                  split: str | None = None, num_samples: int | None = None, replan: list[float] | None = None,
                  data: Path | str | None = None) -> list[dict[str, Any]]:
    """`mpil eval il RUN_OR_POLICY [...]`: the metrics of each train-il run folder (its checkpoint `which`,
    default best) or policy file (`mpil.il.train.load_policy`, on its dataset, or on `data` if given):
    `evaluate` for digit policies, on `split` with `num_samples` and `replan`; for policies on robot demos the
    closed loop (`mpil.il.closed_loop.evaluate_run`), with `rollouts` starts from `split` in `workers`
    processes (default the usable cores). Written to RUN/eval (FILE_eval beside a policy file), or to
    out/<name> when several are given (`output_names`: the folder or file name, with parent folders where
    names repeat). Several robot policies of one task also get out/commands.png (Fig. 3.10: the executed
    command of the same start, one panel each).

    Options left None take their defaults (split "test"); one given for a kind it means nothing to is refused,
    as is a split the dataset lacks, before anything is evaluated."""
    if not runs:
        raise ValueError("name at least one run folder or policy file")
    paths = [Path(r) for r in runs]
    names = output_names(paths)
    outs = [None if out is None else Path(out) for _ in paths] if len(paths) == 1 else \
        [(Path(out) if out is not None else paths[0].parent / "eval") / name for name in names]
    split = "test" if split is None else split
    loaded = [load_policy(p, which, data) for p in paths]
    robot = [_is_robot_run(x, split, rollouts=rollouts, num_samples=num_samples, replan=replan) for x in loaded]
    digit_kwargs: dict[str, Any] = {k: v for k, v in (("num_samples", num_samples), ("replan", replan))
                                    if v is not None}
    results = []
    for subject, target, closed in zip(loaded, outs, robot):
        if closed:
            results.append(evaluate_run(subject, target, rollouts=rollouts, progress=progress, split=split,
                                        workers=workers or len(os.sched_getaffinity(0))))
        else:
            results.append(evaluate(subject, target, split=split, **digit_kwargs))
    if len(paths) > 1 and all(robot) and len({r["task"] for r in results}) == 1:
        folders = [o for o in outs if o is not None]  # several runs: each has its folder
        plot_commands(dict(zip(names, folders)), folders[0].parent / "commands.png")
    return results


def format_any(metrics: dict[str, Any]) -> str:
    """The text table of a digit (`format_metrics`) or closed-loop (`format_closed_loop`) evaluation."""
    return format_closed_loop(metrics) if "modes" in metrics else format_metrics(metrics)


@torch.no_grad()
def evaluate(run: LoadedPolicy | Path | str, out: Path | str | None = None, *, split: str = "test",
             num_samples: int = 20, seed: int = 0, which: str | None = None,
             replan: list[float] | None = None) -> dict[str, Any]:
    """Metrics and figures of a digit policy on `split`: a train-il run folder (its checkpoint `which`, default
    best), a policy file, or one loaded (`mpil.il.train.load_policy`); written to `out` (default RUN/eval, or
    FILE_eval beside a policy file). Returns the metrics. Refused unless the dataset is the one the policy was
    trained on (`check_trained_data`).

    `replan` (fractions of the motion, e.g. [0, 0.25, 0.5]) also executes every model with replanning from
    the executed state, with the largest view count at each step, so models trained without replanning can
    be compared on position and velocity jumps; by default the config's own replanning setting is used.
    """
    loaded = run if isinstance(run, LoadedPolicy) else load_policy(run, which)
    cfg, policy, model = loaded.cfg, loaded.policy, loaded.policy.model
    out = loaded.out if out is None else Path(out)
    check_trained_data(loaded)
    data_set = load_split(cfg.data, split)
    obs, traj, times = data_set.arrays["obs"], data_set.arrays["trajectories"], data_set.times
    g = torch.Generator().manual_seed(seed)
    pairs = draw_pairs(times.shape[0], 10, generator=g)
    coarse = torch.arange(0, times.shape[0], 10)
    metrics: dict[str, Any] = {**loaded.about, "split": split, "samples": int(obs.shape[0]), "by_views": {}}
    asa_data = _asa(traj, times).mean()
    dt = float(times[1] - times[0])
    lags = [round(lag / dt) for lag in CORRELATION_LAGS_S]
    for m in sorted(set(cfg.data.obs_counts)):
        row: dict[str, Any] = {}
        sums: dict[str, float] = {}
        residual_products, sample_products = torch.zeros(len(lags), 3), torch.zeros(len(lags), 3)
        for start in range(0, obs.shape[0], 256):
            o, y = obs[start:start + 256], traj[start:start + 256]
            pred = policy.predict(o, _views_mask(o, m))
            mean = model.mean_trajectory(pred, times)
            parts = {"sq": losses.mean_squared_distance(mean, y), "endpoint_px": (mean[:, -1] - y[:, -1]).norm(dim=-1)}
            if model.has_distribution:
                parts["pairwise_nll"] = model.nll(pred, y, times, pairs=pairs)
                parts["trajectory_nll"] = model.nll(pred, y[:, coarse], times[coarse])
                samples = model.sample(pred, times, num_samples, generator=g)
                parts["sample_asa"] = _asa(samples, times).mean(-1)
                parts["sample_sq"] = losses.mean_squared_distance(samples, y[:, None]).mean(-1)
                residual_products += _lag_products(y - mean, lags)
                sample_products += _lag_products(samples - mean[:, None], lags)
            for key, value in parts.items():
                sums[key] = sums.get(key, 0.0) + float(value.sum())
        n = obs.shape[0]
        row["rmse_px"] = math.sqrt(sums.pop("sq") / n)
        if "sample_sq" in sums:
            row["sample_rmse_px"] = math.sqrt(sums.pop("sample_sq") / n)
            row["sample_asa_ratio"] = sums.pop("sample_asa") / n / float(asa_data)
            residual, sample = _correlations(residual_products), _correlations(sample_products)
            row["correlation_lags_s"] = list(CORRELATION_LAGS_S)
            row["residual_corr"], row["sample_corr"] = residual, sample
            row["corr_gap"] = sum(abs(a - b) for a, b in zip(residual, sample)) / len(lags)
        row.update({k: v / n for k, v in sums.items()})
        metrics["by_views"][str(m)] = row
    fractions = replan if replan is not None else cfg.data.replan_fractions
    if fractions:
        counts = cfg.data.obs_counts if len(cfg.data.obs_counts) == len(fractions) and replan is None \
            else [max(cfg.data.obs_counts)] * len(fractions)
        executed, _, pos_j, vel_j = execute_replanning(model, obs, times, counts, list(fractions))
        rmse = float(losses.mean_squared_distance(executed, traj).mean().sqrt())
        metrics["replanning"] = {"fractions": list(fractions), "rmse_px": rmse,
                                 "pos_jump_px": pos_j.mean(0).tolist(), "vel_jump_px_s": vel_j.mean(0).tolist(),
                                 "data_speed_px_s": float(finite_difference_velocity(traj, times)
                                                          .norm(dim=-1).mean())}
    write_json_atomic(out / "metrics.json", metrics)
    _figures(model, cfg, obs, traj, times, out, seed)
    return metrics


def format_metrics(metrics: dict[str, Any]) -> str:
    """A plain-text table of `evaluate`'s metrics: one row per view count, then the replanning jumps."""
    cols = [("rmse_px", "RMSE px", ".2f"), ("endpoint_px", "end px", ".2f"), ("pairwise_nll", "pair NLL", ".2f"),
            ("trajectory_nll", "traj NLL", ".1f"), ("sample_asa_ratio", "ASA ratio", ".3g"),
            ("corr_gap", "corr gap", ".3f")]
    lines = [f"{describe_source(metrics)}, {metrics['split']} split, {metrics['samples']} samples",
             f"{'views':>5} " + " ".join(f"{title:>10}" for _, title, _ in cols)]
    for m, row in metrics["by_views"].items():
        lines.append(f"{m:>5} " + " ".join(f"{row[key]:>10{fmt}}" if key in row else f"{'-':>10}"
                                           for key, _, fmt in cols))
    if "replanning" in metrics:
        r = metrics["replanning"]
        jumps = ", ".join(f"{f:.0%}: {p:.2g} px, {v:.2g} px/s" for f, p, v in
                          zip(r["fractions"][1:], r["pos_jump_px"], r["vel_jump_px_s"]))
        lines.append(f"replanning: executed RMSE {r['rmse_px']:.2f} px; jumps (position, velocity) at {jumps}; "
                     f"mean pen speed {r['data_speed_px_s']:.1f} px/s")
    return "\n".join(lines)


def _figures(model: TrajectoryModel, cfg: ILConfig, obs: Tensor, traj: Tensor, times: Tensor, out: Path,
             seed: int) -> None:
    """samples.png (Fig. 3.6), views.png (Fig. 3.7), replanning.png (Fig. 3.8) and replanning_xy.png."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    g = torch.Generator().manual_seed(seed)
    pick = torch.randperm(obs.shape[0], generator=g)[:10]
    o, y = obs[pick], traj[pick]
    size = obs.shape[-1]

    def panel(ax, image, lines, title=None):
        ax.imshow(image.float().numpy(), cmap="gray", extent=(-0.5, size - 0.5, size - 0.5, -0.5))
        for line, style in lines:
            ax.plot(line[:, 0].numpy(), line[:, 1].numpy(), **style)
        ax.set_xlim(-0.5, size - 0.5)  # the image's frame, also where samples leave it
        ax.set_ylim(size - 0.5, -0.5)
        ax.set_xticks([])
        ax.set_yticks([])
        if title:
            ax.set_title(title, fontsize=8)

    m_all = max(cfg.data.obs_counts)
    pred = model(o, _views_mask(o, m_all))
    mean = model.mean_trajectory(pred, times)
    samples = model.sample(pred, times, 20, generator=g) if model.has_distribution else mean[:, None]
    fig, axes = plt.subplots(2, (len(pick) + 1) // 2, figsize=(2.6 * ((len(pick) + 1) // 2), 5.6), squeeze=False)
    for i, ax in enumerate(axes.flat[:len(pick)]):
        lines = [(s, {"color": "tab:orange", "lw": 0.6, "alpha": 0.7}) for s in samples[i]]
        lines += [(y[i], {"color": "tab:green", "lw": 1.0, "ls": "--"}), (mean[i], {"color": "tab:blue", "lw": 1.2})]
        panel(ax, o[i, 0], lines)
    for ax in axes.flat[len(pick):]:
        ax.axis("off")
    fig.suptitle(f"{cfg.name}: 20 samples (orange), mean (blue), demonstration (green, dashed)", fontsize=10)
    save_figure(fig, out / "samples.png")

    if m_all > 1:
        counts = sorted(set(cfg.data.obs_counts))
        fig, axes = plt.subplots(len(counts), 6, figsize=(9.6, 1.7 * len(counts)), squeeze=False)
        for r, m in enumerate(counts):
            pred = model(o[:6], _views_mask(o[:6], m))
            smp = model.sample(pred, times, 8, generator=g) if model.has_distribution else \
                model.mean_trajectory(pred, times)[:, None]
            for c in range(6):
                panel(axes[r, c], o[c, :m].float().amax(0), [(s, {"color": "tab:orange", "lw": 0.6}) for s in smp[c]],
                      f"{m} view{'s' if m > 1 else ''}" if c == 0 else None)
        save_figure(fig, out / "views.png")

    if cfg.data.replan_fractions:
        executed, starts, _, _ = execute_replanning(model, o[:6], times, cfg.data.obs_counts, cfg.data.replan_fractions)
        colors = ["tab:blue", "tab:green", "tab:red"]
        fig, axes = plt.subplots(1, 6, figsize=(9.6, 1.9))
        ends = [*starts[1:], times.shape[0]]
        for c, ax in enumerate(axes):
            segs = [(executed[c, a:b + 1], {"color": colors[i % 3], "lw": 1.4}) for i, (a, b) in
                    enumerate(zip(starts, ends))]
            panel(ax, o[c, :max(cfg.data.obs_counts)].float().amax(0), segs)
        fig.suptitle("three-step writing: replanned at " + ", ".join(f"{f:.0%}" for f in cfg.data.replan_fractions),
                     fontsize=8)
        save_figure(fig, out / "replanning.png")
        # the pen's x and y over time (as Fig. 3.10): a jump at a replanning point is a step in the curve
        fig, axes = plt.subplots(2, 3, figsize=(9.6, 3.6), sharex=True)
        t = times.numpy()
        for c in range(3):
            for row, label in enumerate(("x px", "y px")):
                ax = axes[row, c]
                ax.plot(t, y[c, :, row], color="0.6", ls="--", lw=1.0)
                for i, (a, b) in enumerate(zip(starts, ends)):
                    ax.plot(t[a:b], executed[c, a:b, row], color=colors[i % 3], lw=1.4)
                for k in starts[1:]:
                    ax.axvline(t[k], color="0.8", lw=0.8)
                ax.tick_params(labelsize=6)
                if c == 0:
                    ax.set_ylabel(label, fontsize=7)
            axes[1, c].set_xlabel("time s", fontsize=7)
        fig.suptitle("executed pen position (segments by plan) and demonstration (dashed)", fontsize=8)
        save_figure(fig, out / "replanning_xy.png")
