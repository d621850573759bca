"""Trajectory metrics shared by the dataset reports and the evaluations (numpy, no torch)."""

from __future__ import annotations

import numpy as np


def smoothness(pos: np.ndarray, dt: float) -> tuple[float, float]:
    """Mean squared acceleration (units^2/s^4) and squared jerk (units^2/s^6) of a path (T, D), by finite
    differences at step dt (s), summed over D and averaged over the steps."""
    acc = np.diff(pos, 2, axis=0) / dt**2
    jerk = np.diff(pos, 3, axis=0) / dt**3
    return float((acc**2).sum(-1).mean()), float((jerk**2).sum(-1).mean())
