"""`mpil eval rl`: learning curves, final IQM with 95 % stratified-bootstrap CIs over seeds, smoothness, and the
policy's parameter correlations, for the runs (one per seed) of one configuration.

* Curves: every logged evaluation (mean policy on the fixed validation starts) against env steps, per run and as
  the IQM over runs with its CI (rliable's protocol, `mpil.metrics.stratified_bootstrap_ci`).
* Final: each run's last policy (checkpoints/last.pt; best.pt with train.keep: best) runs `episodes` mean-policy
  episodes on the test starts (`mpil.envs.seeds.TEST_BLOCK`, on which training never evaluates): success rate,
  return and the task's final metrics (e.g. max_height, box distance), IQM + CI over runs;
  the smoothness of the executed joint trajectories (Table 4.1: maximum jerk, mean squared jerk, dimensionless
  jerk, `mpil.metrics.jerk_metrics`), mean over episodes, then IQM over runs.
* The correlations of the first run's policy covariance: of its parameters, and (Fig. 4.7's quantity) of the
  joint targets it executes over time x DoF, the parameter Gaussian pushed through the ProDMP basis
  (`action_correlation`), with the mean |correlation| between different DoFs (`cross_dof_correlation`).

Each run is built from its checkpoint's config (`load_run`; an edited config.yaml is refused), and the runs
must be distinct seeds of one configuration (`check_seeds`).
"""

from __future__ import annotations

import copy
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
import yaml
from torch import Tensor

from mpil.config import convert
from mpil.envs.seeds import TEST_BLOCK, eval_seeds
from mpil.io import save_figure, write_json_atomic
from mpil.metrics import iqm, jerk_metrics, stratified_bootstrap_ci
from mpil.mp import LinearMP
from mpil.rl.config import RLConfig, upgrade_run_config
from mpil.rl.session import BOOKKEEPING, make_collector, policy_for
from mpil.runs import config_differences, load_checkpoint, read_metrics

CURVES = ("eval_success", "eval_return", "eval_max_height", "eval_box_goal_pos_dist")
SKIP = ("episode_end", "is_success", "num_steps", "simulation_failed")  # bookkeeping entries of the env's info


@dataclass
class LoadedRun:
    """A finetune run folder, read and checked by `load_run`.

    config: the resolved run config (the `RLConfig` fields and init) its checkpoint was trained with, in today's key
    names (`upgrade_run_config`); cfg: its `RLConfig`; checkpoint: checkpoints/last.pt, or best.pt where the run
    keeps its best policy (train.keep: best)."""

    path: Path
    config: dict[str, Any]
    cfg: RLConfig
    checkpoint: dict[str, Any]
    kept: str = "last"  # which checkpoint: "last" or "best"


def _read_yaml(path: Path) -> Any:
    try:
        return yaml.safe_load(path.read_text())
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        line = f" at line {mark.line + 1}" if mark is not None else ""
        raise ValueError(f"{path}: not valid YAML{line} ({getattr(e, 'problem', None) or type(e).__name__})") \
            from None


def load_run(run: Path, checkpoint: str | None = None) -> LoadedRun:
    """Read a finetune run folder; ValueError naming the folder or file and what is wrong.

    The checkpoint's own config is the truth the env and policy are built from. A config.yaml that differs
    from it (except in `BOOKKEEPING`, or by more train.iterations of a resume not yet checkpointed) is
    refused rather than ignored: an edit there means its author expects an evaluation the checkpoint cannot
    give, so silently evaluating something else is the less safe choice. Checkpoints written before the config
    was stored in them fall back to config.yaml; keys renamed since are read by their new names. checkpoint:
    "last" or "best" instead of the one the run keeps (train.keep)."""
    if checkpoint not in (None, "last", "best"):
        raise ValueError(f"checkpoint must be 'last' or 'best', got {checkpoint!r}")
    run = Path(run)
    last = run / "checkpoints" / "last.pt"
    if not last.exists():
        raise ValueError(f"{run}: not a finetune run folder (needs checkpoints/last.pt)")
    ckpt = load_checkpoint(last)
    if "algo" not in ckpt:
        if "model_config" in ckpt:
            raise ValueError(f"{run}: an imitation-learning run, not a finetune run; use mpil eval il")
        raise ValueError(f"{last}: not a finetune checkpoint (it names no algo)")
    path = run / "config.yaml"
    edited = _read_yaml(path) if path.exists() else None
    if edited is not None and not isinstance(edited, dict):
        raise ValueError(f"{path}: not a run config (a YAML mapping)")
    if edited is not None:
        edited = upgrade_run_config(edited)[0]
    stored = ckpt.get("config")
    if stored is None:
        if edited is None:
            raise ValueError(f"{run}: no config.yaml, and its checkpoint predates stored configs")
        stored, source = edited, path
    else:
        stored, source = upgrade_run_config(stored)[0], last
        diffs = [] if edited is None else config_differences(stored, edited, ignore=BOOKKEEPING,
                                                             may_grow=("train.iterations",))
        if diffs:
            raise ValueError(f"{path} differs from the config its checkpoint was trained with in {', '.join(diffs)}"
                             f"; restore it (the checkpoint's config is what {run} evaluates)")
    if stored.get("algo") != ckpt["algo"]:
        raise ValueError(f"{source}: algo is {stored.get('algo')!r}, the checkpoint is a {ckpt['algo']} run")
    raw = {k: v for k, v in stored.items() if k != "init"}
    try:
        cfg = convert(RLConfig, raw, "")
    except ValueError as e:
        raise ValueError(f"{source}: {e}") from None
    if (checkpoint or cfg.train.keep) == "best":
        ckpt = load_checkpoint(run / "checkpoints" / "best.pt")
    return LoadedRun(run, dict(stored), cfg, ckpt, checkpoint or cfg.train.keep)


def check_seeds(runs: list[LoadedRun]) -> None:
    """ValueError naming the runs unless they are distinct seeds of one configuration: the same config up to
    train.seed and `BOOKKEEPING` (the algorithm and --init run included), different folders and seeds."""
    first = runs[0]
    seen: dict[Path, LoadedRun] = {}
    seeds: dict[int, LoadedRun] = {}
    for r in runs:
        where = r.path.resolve()
        if where in seen:
            raise ValueError(f"eval rl: {seen[where].path} and {r.path} are the same run ({where}); give each "
                             "seed's folder once")
        seen[where] = r
        diffs = config_differences(first.config, r.config, ignore=(*BOOKKEEPING, "train.seed"))
        if diffs:
            raise ValueError(f"eval rl: {first.path} and {r.path} are not seeds of one configuration (they differ "
                             f"in {', '.join(diffs)}); evaluate each configuration separately")
        seed = r.cfg.train.seed
        if seed in seeds:  # a copy of a run would count twice and narrow the CI
            raise ValueError(f"eval rl: {seeds[seed].path} and {r.path} have the same train.seed ({seed}); "
                             "give each seed once")
        seeds[seed] = r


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


ACTION_STRIDE = 4  # control steps between the time points of `action_correlation` (25 of a 100-step episode)


def correlation(cov: np.ndarray) -> np.ndarray:
    """The correlation matrix of a covariance matrix (N, N)."""
    std = np.sqrt(np.diag(cov))
    return cov / np.outer(std, std)


def action_correlation(mp: LinearMP, chol: Tensor, times: Tensor) -> np.ndarray:
    """Correlation (D T, D T) of the joint targets a parameter Gaussian with Cholesky factor `chol` (P, P)
    executes at `times` (T,) s (> the start, where the targets are pinned to the start state), DoF-major: entry
    (d T + t, e T + s) correlates DoF d at times[t] with DoF e at times[s] (Fig. 4.7)."""
    zero = chol.new_zeros(mp.num_dof)  # the start state shifts the targets, not their covariance
    cov = mp.cov(chol, times, init_pos=zero, init_vel=zero)  # (T, D, T, D)
    t, d = cov.shape[:2]
    return correlation(cov.permute(1, 0, 3, 2).reshape(d * t, d * t).double().numpy())


def cross_dof_correlation(corr: np.ndarray, num_dof: int) -> float:
    """Mean |correlation| between different DoFs (any two times) of a DoF-major `action_correlation`: 0 for a
    policy whose DoFs vary independently (a diagonal or block-diagonal parameter covariance)."""
    t = corr.shape[0] // num_dof
    blocks = np.abs(corr).reshape(num_dof, t, num_dof, t).mean(axis=(1, 3))
    return float(blocks[~np.eye(num_dof, dtype=bool)].mean())


@torch.no_grad()
def final_episodes(run: Path | LoadedRun, episodes: int) -> tuple[dict[str, float], np.ndarray, np.ndarray]:
    """Mean-policy episodes of the run's last policy: per-run means of success, return, final metrics,
    smoothness and `cross_dof_correlation`; the policy's parameter correlation matrix (P, P) and its
    `action_correlation` (D T', D T'), both of the covariance averaged over the episodes' contexts."""
    run = run if isinstance(run, LoadedRun) else load_run(run)
    cfg = copy.deepcopy(run.cfg)
    cfg.env.episodes = cfg.env.eval_episodes = episodes
    collector = make_collector(cfg)
    try:
        # an --init mean is rebuilt from the checkpoint's il_model: the IL run folder is not read again
        policy = policy_for(cfg, collector, run.config.get("init"), il_model=run.checkpoint.get("il_model"))
        policy = policy.to(getattr(torch, cfg.train.dtype))
        try:
            policy.load_state_dict(run.checkpoint["model"])
        except RuntimeError as e:
            raise ValueError(f"{run.path / 'checkpoints' / f'{run.kept}.pt'}: the policy weights do not fit the "
                             f"policy of its config ({str(e).splitlines()[0]})") from None
        act = lambda c: policy(torch.as_tensor(c).to(policy.chol_raw)).mean.double().numpy()  # noqa: E731
        batch = collector.collect(eval_seeds(episodes, TEST_BLOCK), act)
        chol = policy(torch.as_tensor(batch.contexts).to(policy.chol_raw)).chol
        dt, mp, steps = collector.dt, collector.mp, collector.steps
    finally:
        collector.close()
    cov = chol @ chol.transpose(-1, -2)
    cov = (cov if cov.dim() == 2 else cov.mean(0)).double()
    times = dt * torch.arange(ACTION_STRIDE, steps + 1, ACTION_STRIDE, dtype=torch.float64)
    actions = action_correlation(mp, torch.linalg.cholesky(cov), times)
    out = {"success": float(batch.success.mean()), "return": float(batch.returns.mean())}
    out.update({k: float(np.nanmean(v)) for k, v in batch.final.items() if np.isfinite(v).any() and k not in SKIP})
    jerks = [jerk_metrics(q, dt) for q in batch.q]
    out.update({k: float(np.mean([j[k] for j in jerks])) for k in jerks[0]})
    if mp.num_dof > 1:
        out["cross_dof_correlation"] = cross_dof_correlation(actions, mp.num_dof)
    return out, correlation(cov.numpy()), actions


def evaluate_runs(runs: list[Path], out: Path | None = None, *, episodes: int = 20,
                  checkpoint: str | None = None) -> dict[str, Any]:
    """Evaluate the runs (seeds) of one configuration, each its kept policy (train.keep) or `checkpoint` ("last",
    "best"); writes summary.json and figures into `out` (default: <first run>/eval). Returns the summary."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    if not runs:
        raise ValueError("eval rl needs at least one run folder")
    loaded = [load_run(Path(r), checkpoint) for r in runs]
    check_seeds(loaded)
    out = Path(out) if out is not None else Path(runs[0]) / "eval"
    histories = [read_metrics(r) for r in runs]
    for r, h in zip(runs, histories):
        if not h:
            raise ValueError(f"{Path(r) / 'metrics.jsonl'}: no rows")
    summary: dict[str, Any] = {"runs": [str(r) for r in runs], "curves": {}, "final": {}}
    for key in CURVES:
        if any(row.get(key) is not None for row in histories[0]):
            summary["curves"][key] = curves(histories, key)
    results = [final_episodes(run, episodes) for run in loaded]
    finals, (_, params_corr, actions_corr) = [r[0] for r in results], results[0]  # the first run's correlations
    for key in finals[0]:
        per_run = np.array([f[key] for f in finals])
        estimate, low, high = stratified_bootstrap_ci(per_run)
        summary["final"][key] = {"iqm": estimate, "low": low, "high": high, "per_run": per_run.tolist()}
    first = histories[0][-1]
    summary["checkpoints"] = [{"keep": r.kept, "iteration": r.checkpoint["iteration"]} for r in loaded]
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
    fig, axes = plt.subplots(1, 2, figsize=(9.5, 4))
    for ax, matrix, title, label in ((axes[0], params_corr, "parameter correlation", "parameter"),
                                     (axes[1], actions_corr, "action correlation (DoF x time)", "DoF, time")):
        image = ax.imshow(matrix, vmin=-1, vmax=1, cmap="RdBu_r")
        ax.set(title=title, xlabel=label, ylabel=label)
    steps = actions_corr.shape[0] // loaded[0].cfg.mp.num_dof
    ticks = np.arange(loaded[0].cfg.mp.num_dof) * steps + steps / 2 - 0.5
    axes[1].set(xticks=ticks, yticks=ticks, xticklabels=range(1, len(ticks) + 1),
                yticklabels=range(1, len(ticks) + 1))
    fig.colorbar(image, ax=axes, shrink=0.9)
    save_figure(fig, out / "correlation.png")
    np.save(out / "correlation.npy", params_corr)
    np.save(out / "action_correlation.npy", actions_corr)
    write_json_atomic(out / "summary.json", summary)
    summary["out"] = str(out)
    return summary


def format_summary(summary: dict[str, Any]) -> str:
    """The final IQMs with CIs as a table, plus the output folder."""
    kept = ", ".join(f"{c['keep']} (iteration {c['iteration']})" for c in summary["checkpoints"])
    lines = [f"{len(summary['runs'])} run(s), {summary['iterations']} iterations, {summary['env_steps']} env steps "
             f"each; final: {summary['episodes']} mean-policy episodes per run of the policy kept: {kept}"]
    lines += [f"{key:>22}  IQM {v['iqm']:.4g}  95% CI [{v['low']:.4g}, {v['high']:.4g}]"
              for key, v in summary["final"].items()]
    lines.append(summary["out"])
    return "\n".join(lines)


def compare_curves(summaries: dict[str, Path], out: Path, references: dict[str, Path] | None = None) -> Path:
    """One figure of the IQM curves (with 95 % CIs) of several `evaluate_runs` summaries, one line per label,
    one panel per curve they share; each of `references` (label -> summary, e.g. the IL policy alone, a run of 0
    iterations) a dashed horizontal line at its last curve value; written to `out` (PNG)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    if not summaries:
        raise ValueError("rl-compare needs at least one LABEL=SUMMARY_JSON")
    def read(path: Path) -> dict[str, Any]:
        if not Path(path).exists():
            raise ValueError(f"{path}: no such summary (written by mpil eval rl)")
        return json.loads(Path(path).read_text())

    loaded = {label: read(path) for label, path in summaries.items()}
    lines = {label: read(path) for label, path in (references or {}).items()}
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
        for j, (label, summary) in enumerate(lines.items()):
            if key in summary["curves"]:
                ax.axhline(summary["curves"][key]["iqm"][-1], color=f"0.{2 + 2 * j}", ls="--", label=label)
        ax.set(xlabel="env steps", ylabel=key.removeprefix("eval_"))
        ax.ticklabel_format(axis="x", style="sci", scilimits=(0, 0))
    axes[0][0].legend(fontsize=8)
    fig.tight_layout()
    return save_figure(fig, out)
