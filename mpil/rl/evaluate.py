"""`mpil eval rl`: learning curves, final IQM with 95 % stratified-bootstrap CIs over seeds, smoothness, and the
policy's parameter correlations, for the runs (one per seed) of one configuration.

* Curves: every logged evaluation (mean policy on the fixed evaluation seeds) against env steps, per run and as
  the IQM over runs with its CI (rliable's protocol, `mpil.metrics.stratified_bootstrap_ci`).
* Final: each run's last policy (checkpoints/last.pt) runs `episodes` mean-policy episodes on the evaluation
  seeds: success rate, return and the task's final metrics (e.g. max_height, box distance), IQM + CI over runs;
  the smoothness of the executed joint trajectories (Table 4.1: maximum jerk, mean squared jerk, dimensionless
  jerk, `mpil.metrics.jerk_metrics`), mean over episodes, then IQM over runs.
* The parameter correlation matrix of the policy's covariance (Fig. 4.7), of the first run.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import torch
import yaml

from mpil.config import convert
from mpil.io import save_figure, write_json_atomic
from mpil.metrics import iqm, jerk_metrics, stratified_bootstrap_ci
from mpil.rl.config import RLConfig
from mpil.rl.session import EVAL_SEED, make_collector, policy_for
from mpil.runs import load_checkpoint, read_metrics

CURVES = ("eval_success", "eval_return", "eval_max_height", "eval_box_goal_pos_dist")
SKIP = ("episode_end", "is_success", "num_steps", "simulation_failed")  # bookkeeping entries of the env's info


def _run_config(run: Path) -> tuple[RLConfig, dict[str, Any]]:
    if not (run / "config.yaml").exists() or not (run / "checkpoints" / "last.pt").exists():
        raise ValueError(f"{run}: not a finetune run folder (needs config.yaml and checkpoints/last.pt)")
    raw = yaml.safe_load((run / "config.yaml").read_text())
    extra = {k: raw.pop(k) for k in ("algo", "init")}
    return convert(RLConfig, raw, ""), extra


def curves(histories: list[list[dict[str, Any]]], key: str, repetitions: int = 2000) -> dict[str, list]:
    """IQM and 95 % CI over runs of `key` at the evaluations all runs have (x = env steps of the first run)."""
    rows = [[r for r in h if r.get(key) is not None] for h in histories]
    count = min(len(r) for r in rows)
    if count == 0:
        return {}
    values = np.array([[r[key] for r in run[:count]] for run in rows])  # (runs, evaluations)
    stats = [stratified_bootstrap_ci(values[:, j], repetitions=repetitions, seed=j) for j in range(count)]
    return {"env_steps": [r["env_steps"] for r in rows[0][:count]],
            "iteration": [r["iteration"] for r in rows[0][:count]], "per_run": values.tolist(),
            "iqm": [s[0] for s in stats], "low": [s[1] for s in stats], "high": [s[2] for s in stats]}


@torch.no_grad()
def final_episodes(run: Path, episodes: int) -> tuple[dict[str, float], np.ndarray]:
    """Mean-policy episodes of the run's last policy: per-run means of success, return, final metrics and
    smoothness; and the policy's parameter correlation matrix (P, P)."""
    cfg, extra = _run_config(run)
    cfg.env.episodes = cfg.env.eval_episodes = episodes
    collector = make_collector(cfg)
    try:
        policy = policy_for(cfg, collector, extra["init"]).to(getattr(torch, cfg.train.dtype))
        policy.load_state_dict(load_checkpoint(run / "checkpoints" / "last.pt")["model"])
        act = lambda c: policy(torch.as_tensor(c).to(policy.chol_raw)).mean.double().numpy()  # noqa: E731
        batch = collector.collect([EVAL_SEED + k for k in range(episodes)], act)
        chol = policy(torch.as_tensor(batch.contexts).to(policy.chol_raw)).chol
        dt = collector.dt
    finally:
        collector.close()
    cov = chol @ chol.transpose(-1, -2)
    cov = (cov if cov.dim() == 2 else cov.mean(0)).double().numpy()
    std = np.sqrt(np.diag(cov))
    out = {"success": float(batch.success.mean()), "return": float(batch.returns.mean())}
    out.update({k: float(np.nanmean(v)) for k, v in batch.final.items() if np.isfinite(v).any() and k not in SKIP})
    jerks = [jerk_metrics(q, dt) for q in batch.q]
    out.update({k: float(np.mean([j[k] for j in jerks])) for k in jerks[0]})
    return out, cov / np.outer(std, std)


def evaluate_runs(runs: list[Path], out: Path | None = None, *, episodes: int = 20) -> dict[str, Any]:
    """Evaluate the runs (seeds) of one configuration; writes summary.json and figures into `out`
    (default: <first run>/eval). Returns the summary."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    if not runs:
        raise ValueError("eval rl needs at least one run folder")
    out = Path(out) if out is not None else runs[0] / "eval"
    histories = [read_metrics(r) for r in runs]
    summary: dict[str, Any] = {"runs": [str(r) for r in runs], "curves": {}, "final": {}}
    for key in CURVES:
        if any(row.get(key) is not None for row in histories[0]):
            summary["curves"][key] = curves(histories, key)
    finals, correlation = [], None
    for r in runs:
        values, corr = final_episodes(r, episodes)
        finals.append(values)
        correlation = corr if correlation is None else correlation
    for key in finals[0]:
        per_run = np.array([f[key] for f in finals])
        estimate, low, high = stratified_bootstrap_ci(per_run)
        summary["final"][key] = {"iqm": estimate, "low": low, "high": high, "per_run": per_run.tolist()}
    first = histories[0][-1]
    summary.update(episodes=episodes, iterations=first["iteration"], env_steps=first["env_steps"],
                   time_s=[h[-1]["time_s"] for h in histories],
                   initial={k: float(iqm(np.array([h[0][k] for h in histories]))) for k in CURVES
                            if histories[0][0].get(k) is not None})

    shown = list(summary["curves"])
    fig, axes = plt.subplots(1, len(shown), figsize=(4.2 * len(shown), 3.2), squeeze=False)
    for ax, key in zip(axes[0], shown):
        c = summary["curves"][key]
        for row in c["per_run"]:
            ax.plot(c["env_steps"], row, color="0.7", lw=0.8)
        ax.plot(c["env_steps"], c["iqm"], color="C0", label=f"IQM over {len(runs)} runs")
        ax.fill_between(c["env_steps"], c["low"], c["high"], color="C0", alpha=0.25, label="95 % CI")
        ax.set(xlabel="env steps", ylabel=key.removeprefix("eval_"))
    axes[0][0].legend(fontsize=8)
    save_figure(fig, out / "curves.png")
    fig, ax = plt.subplots(figsize=(4.5, 4))
    image = ax.imshow(correlation, vmin=-1, vmax=1, cmap="RdBu_r")
    fig.colorbar(image, ax=ax)
    ax.set(title="parameter correlation", xlabel="parameter", ylabel="parameter")
    save_figure(fig, out / "correlation.png")
    np.save(out / "correlation.npy", correlation)
    write_json_atomic(out / "summary.json", summary)
    summary["out"] = str(out)
    return summary


def format_summary(summary: dict[str, Any]) -> str:
    """The final IQMs with CIs as a table, plus the output folder."""
    lines = [f"{len(summary['runs'])} run(s), {summary['iterations']} iterations, {summary['env_steps']} env steps "
             f"each; final: {summary['episodes']} mean-policy episodes per run"]
    lines += [f"{key:>22}  IQM {v['iqm']:.4g}  95% CI [{v['low']:.4g}, {v['high']:.4g}]"
              for key, v in summary["final"].items()]
    lines.append(summary["out"])
    return "\n".join(lines)


def compare_curves(summaries: dict[str, Path], out: Path) -> Path:
    """One figure of the IQM curves (with 95 % CIs) of several `evaluate_runs` summaries, one line per label,
    one panel per curve they share; written to `out` (PNG)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    if not summaries:
        raise ValueError("rl-compare needs at least one LABEL=SUMMARY_JSON")
    loaded = {}
    for label, path in summaries.items():
        if not Path(path).exists():
            raise ValueError(f"{path}: no such summary (written by mpil eval rl)")
        loaded[label] = json.loads(Path(path).read_text())
    keys = [k for k in CURVES if all(k in s["curves"] for s in loaded.values())
            and any(np.any(s["curves"][k]["per_run"]) for s in loaded.values())]  # e.g. no success for the hopper
    if not keys:
        raise ValueError("the summaries share no curve")
    fig, axes = plt.subplots(1, len(keys), figsize=(4.2 * len(keys), 3.2), squeeze=False)
    for ax, key in zip(axes[0], keys):
        for i, (label, summary) in enumerate(loaded.items()):
            c = summary["curves"][key]
            ax.plot(c["env_steps"], c["iqm"], color=f"C{i}", label=f"{label} ({len(c['per_run'])} runs)")
            ax.fill_between(c["env_steps"], c["low"], c["high"], color=f"C{i}", alpha=0.2)
        ax.set(xlabel="env steps", ylabel=key.removeprefix("eval_"))
        ax.ticklabel_format(axis="x", style="sci", scilimits=(0, 0))
    axes[0][0].legend(fontsize=8)
    fig.tight_layout()
    return save_figure(fig, out)
