"""`mpil demo`: the whole pipeline that exists, end to end on small defaults (a few minutes on 2 cores).

Steps, each printing where its output went (all under one folder):
1. `prodmp/`: what the ProDMP layer does: `basis.png` (the position basis Phi(t), dPhi/dt and the normalised
   RBFs) and `replanning.png` (a 2-DoF trajectory replanned at 1 s and 2 s from the current state, its path,
   and samples from a Gaussian over the parameters).
2. `mnist/`: a small synthetic-MNIST digit set with its pen trajectories, and a preview.
3. `il_digits/`: deep ProDMP imitation (one image -> trajectory distribution) trained briefly, then
   evaluated on the test split with its figures.
4. `box_push/`: a few box-pushing teleop demos (scripted operator, mink IK) and their quality plot.
5. `box_push_lerobot/`: the demos exported to the LeRobot v3.0 format and loaded back with lerobot's own
   `LeRobotDataset`.
6. `il_box_push/`: deep ProDMP imitation on the demos' segments, run in closed loop in MuJoCo (replanning every
   0.5 s from the executed command).
7. `rl_box_push_tce/`: two TCE iterations of episodic RL on box pushing.
Each stage of the toolkit adds its step here.

Figures are drawn with `matplotlib.figure.Figure` (no pyplot, no global backend state) and written atomically.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import torch
from matplotlib.axes import Axes
from matplotlib.figure import Figure

from mpil.io import save_figure
from mpil.mp import ProDMP, Trajectory
from mpil.mp import BoundaryState
from mpil.rollout import replan

DTYPE = torch.float64
# A 3 s movement with the usual ProDMP settings (alpha = 25, beta = alpha / 4: critically damped).
HYPERPARAMS: dict[str, Any] = dict(num_basis=8, tau=3.0, alpha=25.0, alpha_phase=2.0, duration=3.0, basis_width=2.0)
REPLAN_TIMES = (1.0, 2.0)
CONFIG_DIR = Path(__file__).resolve().parents[1] / "configs"  # the repository's configs/, beside the package
STEP = 0.01  # s; both replanning times lie on the grid


def run_demo(out_dir: Path | str, *, seed: int = 0, progress: bool = True,
             say: Callable[[str], None] = print) -> dict[str, Path]:
    """Run the pipeline of the module doc into `out_dir`; `say` gets one line per output. Returns the outputs.

    Small defaults: 2,000 digits, 60 epochs of the deep ProDMP model, 8 box-pushing demos, 5 epochs of robot
    imitation with 4 closed-loop starts, 2 TCE iterations of 8 episodes.
    """
    from mpil.builders.mnist import MnistConfig, build_mnist
    from mpil.builders.quality import demo_quality, plot_quality
    from mpil.builders.robot_demos import build_robot_demos
    from mpil.data.inspect import preview
    from mpil.data.lerobot_export import export_lerobot, load_lerobot
    from mpil.il.closed_loop import evaluate_run
    from mpil.il.config import load_il_config
    from mpil.il.evaluate import evaluate
    from mpil.il.train import train
    from mpil.rl import trainer
    from mpil.rl.config import load_rl_config

    out = Path(out_dir)
    done: dict[str, Path] = {}

    def note(key: str, path: Path, what: str) -> None:
        done[key] = Path(path)
        say(f"{what}: {path}")

    for path in prodmp_demo(out / "prodmp"):
        note(path.stem, path, f"ProDMP figure {path.name}")
    digits = build_mnist(out / "mnist", MnistConfig(per_digit=200, seed=seed), workers=1, progress=progress)
    note("mnist", digits, "digit dataset (2,000 digits)")
    note("mnist_preview", preview(digits, out / "mnist" / "preview.png", count=24, seed=seed), "digit preview")
    cfg = load_il_config(None, [f"data.path={digits.parent}", "train.epochs=60", "train.batch_size=128",
                                f"train.seed={seed}", f"train.progress={progress}"])
    run = train(cfg, out / "il_digits")
    metrics = evaluate(run, num_samples=8)
    note("il_run", run, f"deep ProDMP run (60 epochs; test RMSE {metrics['by_views']['1']['rmse_px']:.2f} px)")
    note("il_eval", run / "eval", "its metrics.json and figures (samples.png)")
    demos = build_robot_demos("box_push", out / "box_push", num_demos=8, seed=seed, workers=1, progress=progress)
    note("box_push", demos, "box-pushing demos (8)")
    note("box_push_quality", plot_quality(demo_quality(demos), out / "box_push" / "quality.png"),
         "their quality plot (final errors vs Table 3.2)")
    exported = export_lerobot(demos, out / "box_push_lerobot", progress=progress)
    loaded = load_lerobot(exported)
    note("lerobot", exported, f"LeRobot v3.0 export, loaded back: {loaded.num_episodes} episodes, "
                              f"{loaded.num_frames} frames")

    # robot imitation: ProDMP from the demos' segments, run in closed loop with replanning every 0.5 s
    robot_cfg = load_il_config(CONFIG_DIR / "il" / "box_push.yaml",
                               [f"data.path={demos.parent}", "train.epochs=5", "data.segment_stride=5",
                                "train.batch_size=128", f"train.seed={seed}", f"train.progress={progress}"])
    robot_run = train(robot_cfg, out / "il_box_push")
    closed = evaluate_run(robot_run, rollouts=4, modes=["mean"], progress=progress)
    note("il_box_push", robot_run, f"box-push ProDMP run (5 epochs on 8 demos), closed loop on 4 starts: "
                                   f"{100 * closed['modes']['mean']['success_rate']:.0f} % success")

    # RL: two TCE iterations from scratch on the box-pushing task (the CPU preset, 8 episodes each)
    rl_cfg = load_rl_config(CONFIG_DIR / "rl" / "box_push_fixed_target_tce_cpu.yaml",
                            ["train.iterations=2", "env.episodes=8", "env.eval_episodes=4", "env.eval_every=1",
                             f"train.seed={seed}", f"train.progress={progress}"])
    rl_run = trainer("tce")(rl_cfg, out / "rl_box_push_tce")
    note("rl_box_push", rl_run, "TCE run (2 iterations); its metrics.jsonl")
    return done


def prodmp_demo(out_dir: Path) -> list[Path]:
    """Write `basis.png` and `replanning.png` into `out_dir` (created if needed); return their paths."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    return [
        save_figure(_basis_figure(), out_dir / "basis.png", dpi=100),
        save_figure(_replanning_figure(), out_dir / "replanning.png", dpi=100),
    ]


def _times() -> torch.Tensor:
    num = round(HYPERPARAMS["duration"] / STEP) + 1
    return torch.linspace(0.0, HYPERPARAMS["duration"], num, dtype=DTYPE)


def _basis_figure() -> Figure:
    """Phi_w and Phi_g, their time derivatives, and the normalised RBFs over time (1 DoF)."""
    mp = ProDMP(num_dof=1, **HYPERPARAMS)
    times = _times()
    tb = mp.basis(times)  # values (3, T, B+1): Phi, dPhi/dt, d2Phi/dt2; goal column last
    rbf = mp.rbf(mp.phase(times))  # (T, B)
    t = times.numpy()
    colours = [f"C{i}" for i in range(mp.num_basis)]

    fig = Figure(figsize=(9.0, 9.0), layout="constrained")
    axes = fig.subplots(3, 1, sharex=True)
    panels = [
        (tb.values[0], r"$\Phi_{w}(t)$", r"$\Phi_{g}(t)$", "Position basis"),
        (tb.values[1], r"$\dot\Phi_{w}(t)$ (1/s)", r"$\dot\Phi_{g}(t)$ (1/s)", "Velocity basis"),
    ]
    for ax, (values, label_w, label_g, title) in zip(axes, panels):
        for i in range(mp.num_basis):
            ax.plot(t, values[:, i].numpy(), color=colours[i], label=f"$w_{{{i + 1}}}$")
        ax.set_ylabel(label_w)
        ax.ticklabel_format(axis="y", style="sci", scilimits=(-2, 2))
        goal_ax = ax.twinx()  # the goal column is ~1000x larger than the weight columns
        goal_ax.plot(t, values[:, -1].numpy(), color="k", ls="--", lw=2, label="goal $g$")
        goal_ax.set_ylabel(label_g)
        _align_zero(ax, goal_ax)
        ax.set_title(f"{title} (weight columns left axis, goal column right axis)", fontsize=10)
        ax.grid(alpha=0.3)
    handles = axes[0].get_legend_handles_labels()[0] + goal_ax.get_legend_handles_labels()[0]
    fig.legend(handles=handles, loc="outside right center", title="column")

    ax = axes[2]
    for i in range(mp.num_basis):
        ax.plot(t, rbf[:, i].numpy(), color=colours[i])
    ax.set_title(r"Normalised RBFs $\varphi_i(x(t))$, $x = \exp(-\alpha_x t / \tau)$ (forcing basis)",
                 fontsize=10)
    ax.set_ylabel(r"$\varphi_i$")
    ax.set_xlabel("time t (s)")
    ax.set_xlim(t[0], t[-1])
    ax.grid(alpha=0.3)
    fig.suptitle(f"ProDMP basis: B = {mp.num_basis}, tau = {mp.tau:g} s, alpha = {mp.alpha:g}, "
                 f"alpha_phase = {mp.alpha_phase:g}")
    return fig


def _align_zero(*axes: Axes) -> None:
    """Set the y-limits of twin axes so that y = 0 lies at the same height on all of them."""
    limits = [ax.get_ylim() for ax in axes]
    f = max(-lo / (hi - lo) for lo, hi in limits)  # the largest height of zero, as a fraction
    for ax, (_, hi) in zip(axes, limits):
        ax.set_ylim(-f * hi / (1 - f), hi)


class _Plan(NamedTuple):
    """One plan: valid from `start` (s) on the grid `times[k:]`, until the next replanning time."""

    start: float
    k: int
    params: torch.Tensor
    traj: Trajectory


def _replanning_figure() -> Figure:
    """A 2-DoF trajectory replanned twice from its current state, its path, and a sampled distribution."""
    mp = ProDMP(num_dof=2, auto_scale_basis=True, **HYPERPARAMS)
    times = _times()
    g = torch.Generator().manual_seed(0)
    init_pos = torch.zeros(2, dtype=DTYPE)
    # DoF-major [w_1..w_B, g] per DoF; auto-scaled, so O(1) weights move the trajectory by O(1)
    params = torch.randn(mp.num_dof, mp.num_basis + 1, generator=g, dtype=DTYPE)
    params[:, -1] = torch.tensor([1.0, 0.5], dtype=DTYPE)  # goals
    params = params.flatten()
    starts = [0, *(round(t / STEP) for t in REPLAN_TIMES)]  # REPLAN_TIMES[i - 1] = times[starts[i]]
    plans: list[_Plan] = []

    def plan(i: int, at: BoundaryState | None) -> torch.Tensor:
        k = starts[i]
        p = params if at is None else plans[-1].params + 0.7 * torch.randn(mp.num_params, generator=g, dtype=DTYPE)
        traj = (mp.trajectory(p, times, init_pos=init_pos) if at is None else
                mp.trajectory(p, times[k:], **at._asdict()))
        plans.append(_Plan(float(times[k]), k, p, traj))
        return traj.pos

    replan(plan, times, starts)  # each plan starts from the state of the path executed so far

    fig = Figure(figsize=(11.0, 10.0), layout="constrained")
    axes = fig.subplots(3, 2)
    t = times.numpy()
    for d in range(mp.num_dof):
        for row, (name, unit) in enumerate([("position", "a.u."), ("velocity", "a.u./s")]):
            ax = axes[row, d]
            for i, segment in enumerate(plans):
                y = (segment.traj.pos if row == 0 else segment.traj.vel)[:, d].numpy()
                _plot_plan(ax, t[segment.k:], y, segment, i)
            for replan_time in REPLAN_TIMES:
                ax.axvline(replan_time, color="grey", lw=0.8, ls=":")
            symbol = "y" if row == 0 else r"\dot y"
            ax.set(xlabel="time t (s)", ylabel=f"{name} ${symbol}_{d}$ ({unit})", title=f"DoF {d}: {name}")
            ax.grid(alpha=0.3)
    axes[0, 0].legend(fontsize=8)

    ax = axes[2, 0]
    for i, segment in enumerate(plans):
        _plot_plan(ax, segment.traj.pos[:, 0].numpy(), segment.traj.pos[:, 1].numpy(), segment, i)
        ax.plot(*segment.traj.pos[0].numpy(), "o", color=f"C{i}", ms=5)
    ax.set(xlabel="$y_0$ (a.u.)", ylabel="$y_1$ (a.u.)", title="2-D path (dots: start and replanning states)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(alpha=0.3)

    _plot_samples(axes[2, 1], mp, times, plans[0].params, init_pos, g)
    fig.suptitle("ProDMP replanning from the current state (dotted lines: replanning times; "
                 "dashed: old plan after the switch)")
    return fig


def _plot_plan(ax: Axes, x: np.ndarray, y: np.ndarray, plan: _Plan, i: int) -> None:
    """Plot a plan solid while it is active and dashed after the next replanning time."""
    later = [t for t in REPLAN_TIMES if t > plan.start]
    n = len(x) if not later else round((later[0] - plan.start) / STEP) + 1  # samples up to the switch
    label = "initial plan" if plan.start == 0.0 else f"replanned at {plan.start:g} s"
    ax.plot(x[:n], y[:n], color=f"C{i}", label=label)
    if n < len(x):
        ax.plot(x[n - 1:], y[n - 1:], color=f"C{i}", ls="--", lw=1.0, alpha=0.7)


def _plot_samples(ax: Axes, mp: ProDMP, times: torch.Tensor, mean: torch.Tensor, init_pos: torch.Tensor,
                  g: torch.Generator) -> None:
    """20 samples of N(mean, chol chol^T) over the parameters, the mean and a +-2 std band, per DoF."""
    chol = 0.3 * torch.eye(mp.num_params, dtype=DTYPE)
    samples = mp.sample(mean, chol, times, num_samples=20, init_time=0.0, init_pos=init_pos, generator=g)
    centre = mp.trajectory(mean, times, init_pos=init_pos).pos  # (T, D)
    std = mp.std(chol, times, init_time=0.0, init_pos=init_pos)  # (T, D)
    t = times.numpy()
    for d in range(mp.num_dof):
        colour = f"C{d + 3}"
        ax.plot(t, samples.pos[..., d].numpy().T, color=colour, lw=0.5, alpha=0.5)
        ax.fill_between(t, (centre[:, d] - 2 * std[:, d]).numpy(), (centre[:, d] + 2 * std[:, d]).numpy(),
                        color=colour, alpha=0.2, label=f"DoF {d}: mean $\\pm$ 2 std")
        ax.plot(t, centre[:, d].numpy(), color=colour, lw=2)
    ax.set(xlabel="time t (s)", ylabel="position $y$ (a.u.)",
           title="20 samples from a Gaussian over the parameters")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
