"""Trajectory metrics shared by the dataset reports and the evaluations (numpy, no torch)."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np


def smoothness(pos: np.ndarray, dt: float) -> tuple[float, float]:
    """Mean squared acceleration (units^2/s^4) and squared jerk (units^2/s^6) of a path (T, D), by finite
    differences at step dt (s), summed over D and averaged over the steps."""
    acc = np.diff(pos, 2, axis=0) / dt**2
    jerk = np.diff(pos, 3, axis=0) / dt**3
    return float((acc**2).sum(-1).mean()), float((jerk**2).sum(-1).mean())


def jerk_metrics(pos: np.ndarray, dt: float) -> dict[str, float]:
    """Smoothness of an executed path (T, D) at step dt (s), Table 4.1 of the dissertation, by finite differences.

    max_jerk: max over steps of |d^3 q/dt^3| (Euclidean over D; units/s^3); mean_sq_jerk: mean over steps of
    |d^3 q/dt^3|^2 (units^2/s^6); dimensionless_jerk: (duration^3 / v_peak^2) int |d^3 q/dt^3|^2 dt with the
    peak speed v_peak = max |dq/dt| (Hogan & Sternad 2009), free of the motion's amplitude and duration.
    """
    pos = np.asarray(pos, dtype=float)
    if pos.ndim != 2 or pos.shape[0] < 4:
        raise ValueError(f"pos must be (T, D) with T >= 4, got shape {pos.shape}")
    vel = np.diff(pos, 1, axis=0) / dt
    jerk_sq = ((np.diff(pos, 3, axis=0) / dt**3) ** 2).sum(-1)
    duration = dt * (pos.shape[0] - 1)
    v_peak = float(np.sqrt((vel**2).sum(-1)).max())
    return {"max_jerk": float(np.sqrt(jerk_sq.max())), "mean_sq_jerk": float(jerk_sq.mean()),
            "dimensionless_jerk": float(duration**3 / max(v_peak, 1e-12) ** 2 * jerk_sq.sum() * dt)}


def iqm(values: np.ndarray, axis: int | None = None) -> np.ndarray | float:
    """Interquartile mean: the mean of the values left after cutting floor(n / 4) from each end (n along
    `axis`, or of all values), as rliable's `scipy.stats.trim_mean(x, 0.25)`."""
    x = np.sort(np.asarray(values, dtype=float).ravel() if axis is None else np.asarray(values, dtype=float),
                axis=-1 if axis is None else axis)
    axis = -1 if axis is None else axis
    n = x.shape[axis]
    cut = n // 4
    return np.take(x, np.arange(cut, n - cut), axis=axis).mean(axis)


def stratified_bootstrap_ci(scores: np.ndarray, statistic: Callable[[np.ndarray], np.ndarray | float] = iqm, *,
                            repetitions: int = 5000, confidence: float = 0.95,
                            seed: int = 0) -> tuple[float, float, float]:
    """Point estimate and percentile bootstrap interval of `statistic` over runs (rliable's protocol).

    scores: (runs, tasks) (or (runs,) for one task). Each repetition resamples the runs with replacement
    within every task separately (stratified), and applies `statistic` to the whole resampled matrix.
    Returns (estimate, low, high) for the central `confidence` interval.
    """
    x = np.asarray(scores, dtype=float)
    x = x[:, None] if x.ndim == 1 else x
    if x.ndim != 2 or x.shape[0] < 1:
        raise ValueError(f"scores must be (runs, tasks) or (runs,), got shape {np.shape(scores)}")
    rng = np.random.default_rng(seed)
    runs, tasks = x.shape
    picks = rng.integers(0, runs, (repetitions, runs, tasks))
    resampled = np.take_along_axis(np.broadcast_to(x, (repetitions, runs, tasks)), picks, 1)
    stats = np.array([statistic(r) for r in resampled])
    tail = 100 * (1 - confidence) / 2
    low, high = np.percentile(stats, [tail, 100 - tail])
    return float(statistic(x)), float(low), float(high)
