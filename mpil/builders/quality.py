"""Quality of built robot demo sets (`mpil dataset quality`): final errors against Table 3.2's human demos,
pick shifts against Table 3.3, how the pick lift ends (overshoot, settling), and the smoothness of commands
and end-effector paths."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from mpil.builders.robot_demos import format_coverage
from mpil.data.store import open_dataset
from mpil.io import save_figure
from mpil.metrics import smoothness

# Table 3.2 of the dissertation: final box errors of the human box-pushing demos
HUMAN_PUSH_ERRORS = {"x_mm": (4.2, 2.9), "y_mm": (4.8, 3.4), "yaw_deg": (1.76, 1.28)}
LIFT_OVERSHOOT_TARGET_CM = 1.0  # the pick lift should pass its commanded height by at most this (issue 12)
SETTLE_WINDOW = 0.2  # s at the end of a pick demo over which the TCP speed is taken


def _mean_std(values: list[float]) -> list[float]:
    return [float(np.mean(values)), float(np.std(values))]


def push_settling(steps: dict[str, np.ndarray], dt: float) -> dict[str, float]:
    """How still the box is at the end of one push demo: final_box_speed_mm_s, its RMS x-y speed over the last
    SETTLE_WINDOW s, from its positions after each step (`next_obs/box_pos`; the store keeps no box velocity)."""
    xy = steps["next_obs/box_pos"][-int(round(SETTLE_WINDOW / dt)) - 1:, :2]
    speed = np.linalg.norm(np.diff(xy, axis=0), axis=1) / dt
    return {"final_box_speed_mm_s": 1e3 * float(np.sqrt(np.mean(speed**2)))}


def lift_settling(steps: dict[str, np.ndarray], attrs: dict[str, Any], dt: float) -> dict[str, float]:
    """How the lift of one pick demo ends, from the TCP states after each step (`next_obs/ee_pos`, `ee_vel`)
    and the operator's lift (episode attributes `lift_time` s, `lift_goal` m):

    lift_overshoot_cm: how far the TCP rises above the lift's commanded height from the lift's start on
    (0 when it stays below); final_height_err_cm: TCP height minus the commanded height at the end;
    final_speed_cm_s: RMS TCP speed over the last SETTLE_WINDOW s (the operator's tremor alone gives ~2 cm/s).
    """
    z = steps["next_obs/ee_pos"][:, 2]
    goal = float(np.asarray(attrs["lift_goal"])[2])
    start = int(round(float(attrs["lift_time"]) / dt))  # row `start` is the state after the lift's first step
    speed = np.linalg.norm(steps["next_obs/ee_vel"][-int(round(SETTLE_WINDOW / dt)):], axis=1)
    return {"lift_overshoot_cm": 100 * max(float(z[start:].max()) - goal, 0.0),
            "final_height_err_cm": 100 * (float(z[-1]) - goal),
            "final_speed_cm_s": 100 * float(np.sqrt(np.mean(speed**2)))}


def demo_quality(path: Path | str) -> dict[str, Any]:
    """Quality of a built box_push or pick demo set (`mpil dataset quality`).

    box_push: final box error per axis (mean and std over the demos, mm and deg) next to the human demos of
    Table 3.2, and how still the box is at the end (`push_settling`); pick: the shift size (cm), time and the
    operator's reaction delay (s), and how the lift ends (`lift_settling`, with the share of demos within
    LIFT_OVERSHOOT_TARGET_CM); the per-demo values of either under "per_demo". Both: the rejection rate of the
    build, and the smoothness of the operator's command and of the measured end-effector path (`smoothness`
    per demo, averaged over demos; the command's x-y, or x-y-z for pick). Sets built before builder v4 store
    no post-step states and are refused (ValueError).
    """
    with open_dataset(path) as ds:
        builder, extra, n = ds.info.builder, ds.info.extra, len(ds)
        if builder not in ("box_push", "pick"):
            raise ValueError(f"{ds.path}: demo_quality needs a box_push or pick dataset, got builder {builder!r}")
        after = ("next_obs/box_pos",) if builder == "box_push" else ("next_obs/ee_pos", "next_obs/ee_vel")
        if after[0] not in {s.name for s in ds.info.arrays}:
            raise ValueError(f"{ds.path}: {builder} builder v{ds.info.builder_version} stored no post-step states "
                             "(next_obs) for the final settling; rebuild the set")
        dt = 1.0 / ds.info.fps
        attrs, command, ee, settling = [], [], [], []
        for i in range(n):
            steps, a = ds.episode(i, ("operator/command", "obs/ee_pos", *after))
            attrs.append(a)
            command.append(smoothness(steps["operator/command"][:, :3], dt))
            ee.append(smoothness(steps["obs/ee_pos"], dt))
            settling.append(push_settling(steps, dt) if builder == "box_push" else lift_settling(steps, a, dt))
    settled = {k: [d[k] for d in settling] for k in settling[0]}
    result: dict[str, Any] = {"path": str(path), "builder": builder, "demos": n,
                              "attempts": extra.get("attempts"), "rejection_rate": extra.get("rejection_rate"),
                              "coverage": extra.get("coverage"),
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
        per_demo.update(settled)
        result["final_box_speed_mm_s"] = _mean_std(settled["final_box_speed_mm_s"])
    else:
        per_demo = {"shift_cm": [100 * float(a["shift_size"]) for a in attrs],
                    "shift_time_s": [float(a["shift_time"]) for a in attrs],
                    "reaction_delay_s": [float(a["reaction_delay"]) for a in attrs], **settled}
        result.update({k: _mean_std(v) for k, v in per_demo.items()})
        overshoot = np.asarray(per_demo["lift_overshoot_cm"])
        result["lift_overshoot_max_cm"] = float(overshoot.max())
        result["lift_overshoot_target_cm"] = LIFT_OVERSHOOT_TARGET_CM
        result["lift_overshoot_within_target"] = float(np.mean(overshoot <= LIFT_OVERSHOOT_TARGET_CM))
    result["per_demo"] = per_demo
    return result


_AXIS_LABELS = {"x_mm": "final |x error| (mm)", "y_mm": "final |y error| (mm)", "yaw_deg": "final |yaw error| (deg)",
                "shift_cm": "shift (cm)", "shift_time_s": "shift time (s)", "reaction_delay_s": "reaction delay (s)",
                "lift_overshoot_cm": "lift overshoot (cm)", "final_height_err_cm": "final TCP height - command (cm)",
                "final_speed_cm_s": f"TCP speed, last {SETTLE_WINDOW} s (RMS, cm/s)",
                "final_box_speed_mm_s": f"box speed, last {SETTLE_WINDOW} s (RMS, mm/s)"}
_PANELS_PER_ROW = 3


def plot_quality(q: dict[str, Any], out: Path | str) -> Path:
    """Histograms of the per-demo values of `demo_quality` (written atomically as PNG), three per row:
    box_push, the final errors with this set's mean and the human mean +- std of Table 3.2, then the final
    box speed; pick, the shift
    with Table 3.3's N(22.8, 5.6) cm density, the shift time and the reaction delay, then the lift overshoot
    (with its target), the final height error and the final TCP speed."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from mpil.envs.pick import SHIFT_MEAN, SHIFT_STD

    per_demo = q["per_demo"]
    rows = -(-len(per_demo) // _PANELS_PER_ROW)
    fig, axes = plt.subplots(rows, _PANELS_PER_ROW, figsize=(4.2 * _PANELS_PER_ROW, 3.2 * rows), squeeze=False)
    for ax in axes.flat[len(per_demo):]:
        ax.set_visible(False)
    for ax, (key, values) in zip(axes.flat, per_demo.items()):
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
        elif key == "lift_overshoot_cm":
            ax.axvline(LIFT_OVERSHOOT_TARGET_CM, color="tab:red", ls="--", lw=2,
                       label=f"target <= {LIFT_OVERSHOOT_TARGET_CM} cm")
        ax.set_xlabel(_AXIS_LABELS[key])
        ax.legend(fontsize=8)
    for row in axes:
        row[0].set_ylabel("density")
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
        speed = q["final_box_speed_mm_s"]
        lines.append(f"final box speed  {speed[0]:.2f} +- {speed[1]:.2f} mm/s (RMS over the last {SETTLE_WINDOW} s, "
                     f"max {max(q['per_demo']['final_box_speed_mm_s']):.1f})")
    else:
        notes = {"lift_overshoot_cm": f"max {q['lift_overshoot_max_cm']:.2f}; "
                                      f"{100 * q['lift_overshoot_within_target']:.0f} % within the target "
                                      f"<= {q['lift_overshoot_target_cm']} cm",
                 "final_height_err_cm": "TCP height - lift command, at the end",
                 "final_speed_cm_s": f"RMS over the last {SETTLE_WINDOW} s"}
        for key, title in (("shift_cm", "shift (cm)"), ("shift_time_s", "shift time (s)"),
                           ("reaction_delay_s", "reaction delay (s)"), ("lift_overshoot_cm", "lift overshoot (cm)"),
                           ("final_height_err_cm", "final height error (cm)"),
                           ("final_speed_cm_s", "final TCP speed (cm/s)")):
            note = f"  ({notes[key]})" if key in notes else ""
            lines.append(f"{title:<24} {q[key][0]:6.2f} +- {q[key][1]:<5.2f}{note}".rstrip())
    if q.get("coverage"):
        lines.append(format_coverage(q["coverage"]))
    lines.append(f"smoothness: command ASA {q['command_asa']:.3g} m^2/s^4, squared jerk {q['command_sq_jerk']:.3g} "
                 f"m^2/s^6; end effector ASA {q['ee_asa']:.3g}, squared jerk {q['ee_sq_jerk']:.3g}")
    return "\n".join(lines)
