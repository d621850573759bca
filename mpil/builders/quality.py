"""Quality of built robot demo sets (`mpil dataset quality`): final errors against Table 3.2's human demos,
pick shifts against Table 3.3, and the smoothness of commands and end-effector paths."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from mpil.data.store import open_dataset
from mpil.io import save_figure
from mpil.metrics import smoothness

# Table 3.2 of the dissertation: final box errors of the human box-pushing demos
HUMAN_PUSH_ERRORS = {"x_mm": (4.2, 2.9), "y_mm": (4.8, 3.4), "yaw_deg": (1.76, 1.28)}


def _mean_std(values: list[float]) -> list[float]:
    return [float(np.mean(values)), float(np.std(values))]


def demo_quality(path: Path | str) -> dict[str, Any]:
    """Quality of a built box_push or pick demo set (`mpil dataset quality`).

    box_push: final box error per axis (mean and std over the demos, mm and deg) next to the human demos of
    Table 3.2; pick: the shift size (cm), time and the operator's reaction delay (s); the per-demo values of
    either under "per_demo". Both: the rejection rate of the build, and the smoothness of the operator's
    command and of the measured end-effector path (`smoothness` per demo, averaged over demos; the command's
    x-y, or x-y-z for pick).
    """
    with open_dataset(path) as ds:
        builder, extra, n = ds.info.builder, ds.info.extra, len(ds)
        if builder not in ("box_push", "pick"):
            raise ValueError(f"{ds.path}: demo_quality needs a box_push or pick dataset, got builder {builder!r}")
        dt = 1.0 / ds.info.fps
        attrs, command, ee = [], [], []
        for i in range(n):
            steps, a = ds.episode(i, ("operator/command", "obs/ee_pos"))
            attrs.append(a)
            command.append(smoothness(steps["operator/command"][:, :3], dt))
            ee.append(smoothness(steps["obs/ee_pos"], dt))
    result: dict[str, Any] = {"path": str(path), "builder": builder, "demos": n,
                              "attempts": extra.get("attempts"), "rejection_rate": extra.get("rejection_rate"),
                              "command_asa": float(np.mean([c[0] for c in command])),
                              "command_sq_jerk": float(np.mean([c[1] for c in command])),
                              "ee_asa": float(np.mean([e[0] for e in ee])),
                              "ee_sq_jerk": float(np.mean([e[1] for e in ee]))}
    if builder == "box_push":
        per_demo = {"x_mm": [1e3 * float(a["final_x_err"]) for a in attrs],
                    "y_mm": [1e3 * float(a["final_y_err"]) for a in attrs],
                    "yaw_deg": [float(np.rad2deg(a["final_yaw_err"])) for a in attrs]}
        result["final_error"] = {k: _mean_std(v) for k, v in per_demo.items()}
        result["human_final_error"] = {k: list(v) for k, v in HUMAN_PUSH_ERRORS.items()}
    else:
        per_demo = {"shift_cm": [100 * float(a["shift_size"]) for a in attrs],
                    "shift_time_s": [float(a["shift_time"]) for a in attrs],
                    "reaction_delay_s": [float(a["reaction_delay"]) for a in attrs]}
        result.update({k: _mean_std(v) for k, v in per_demo.items()})
    result["per_demo"] = per_demo
    return result


_AXIS_LABELS = {"x_mm": "final |x error| (mm)", "y_mm": "final |y error| (mm)", "yaw_deg": "final |yaw error| (deg)",
                "shift_cm": "shift (cm)", "shift_time_s": "shift time (s)", "reaction_delay_s": "reaction delay (s)"}


def plot_quality(q: dict[str, Any], out: Path | str) -> Path:
    """Histograms of the per-demo values of `demo_quality` (written atomically as PNG): box_push, the final
    errors with this set's mean and the human mean +- std of Table 3.2; pick, the shift with Table 3.3's
    N(22.8, 5.6) cm density, the shift time and the reaction delay."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from mpil.envs.pick import SHIFT_MEAN, SHIFT_STD

    per_demo = q["per_demo"]
    fig, axes = plt.subplots(1, len(per_demo), figsize=(4.2 * len(per_demo), 3.2))
    for ax, (key, values) in zip(axes, per_demo.items()):
        values = np.asarray(values)
        ax.hist(values, bins=30, color="tab:blue", alpha=0.75, density=True, label=f"these {len(values)} demos")
        ax.axvline(values.mean(), color="tab:blue", lw=2, label=f"mean {values.mean():.2f}")
        if key in HUMAN_PUSH_ERRORS:
            mean, std = HUMAN_PUSH_ERRORS[key]
            ax.axvspan(mean - std, mean + std, color="tab:orange", alpha=0.15)
            ax.axvline(mean, color="tab:orange", ls="--", lw=2, label=f"human {mean} +- {std}")
        elif key == "shift_cm":  # the pick env draws the shift size from Table 3.3's distribution
            mean, std = 100 * SHIFT_MEAN, 100 * SHIFT_STD
            grid = np.linspace(values.min(), values.max(), 200)
            density = np.exp(-0.5 * ((grid - mean) / std) ** 2) / (std * np.sqrt(2 * np.pi))
            ax.plot(grid, density, color="tab:orange", ls="--", lw=2, label=f"Table 3.3: N({mean:.1f}, {std:.1f})")
        ax.set_xlabel(_AXIS_LABELS[key])
        ax.legend(fontsize=8)
    axes[0].set_ylabel("density")
    fig.suptitle(f"{q['builder']}: {q['demos']} demos ({q['path']})")
    fig.tight_layout()
    return save_figure(fig, out)


def format_quality(q: dict[str, Any]) -> str:
    """`demo_quality` as text."""
    rate = q["rejection_rate"]
    lines = [f"{q['path']}: {q['builder']}, {q['demos']} demos from {q['attempts']} attempts "
             f"(rejected {'?' if rate is None else f'{100 * rate:.1f} %'})"]
    if "final_error" in q:
        lines.append(f"{'final box error':<16} {'x (mm)':>14} {'y (mm)':>14} {'yaw (deg)':>14}")
        for name, key in (("these demos", "final_error"), ("human, Tab. 3.2", "human_final_error")):
            lines.append(f"{name:<16} " + " ".join(f"{m:>7.2f} +- {s:<4.2f}" for m, s in q[key].values()))
    else:
        for key, title in (("shift_cm", "shift (cm)"), ("shift_time_s", "shift time (s)"),
                           ("reaction_delay_s", "reaction delay (s)")):
            lines.append(f"{title:<19} {q[key][0]:.2f} +- {q[key][1]:.2f}")
    lines.append(f"smoothness: command ASA {q['command_asa']:.3g} m^2/s^4, squared jerk {q['command_sq_jerk']:.3g} "
                 f"m^2/s^6; end effector ASA {q['ee_asa']:.3g}, squared jerk {q['ee_sq_jerk']:.3g}")
    return "\n".join(lines)
