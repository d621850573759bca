"""Quaternion helpers (w, x, y, z order, MuJoCo's convention). Angles in rad."""

from __future__ import annotations

from typing import overload

import numpy as np


def rotation_distance(p: np.ndarray, q: np.ndarray) -> float:
    """Angle (rad, in [0, pi]) of the rotation between unit quaternions p and q: 2 arccos |p . q|.

    The reference (environments.md Sec. 1.4) does not clip the dot product; we clip it to 1 so that
    rounding cannot produce NaN.
    """
    return float(2.0 * np.arccos(min(abs(float(np.dot(p, q))), 1.0)))


def yaw_quat(theta: float) -> np.ndarray:
    """Unit quaternion (w, x, y, z) of a rotation by `theta` rad about the world z axis."""
    return np.array([np.cos(theta / 2), 0.0, 0.0, np.sin(theta / 2)])


def quat_yaw(q: np.ndarray) -> float:
    """Yaw (rad, in (-pi, pi]) of quaternion q (w, x, y, z): the heading of its rotated x axis."""
    w, x, y, z = q
    return float(np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z)))


@overload
def wrap_angle(a: float) -> float: ...
@overload
def wrap_angle(a: np.ndarray) -> np.ndarray: ...
def wrap_angle(a: float | np.ndarray) -> float | np.ndarray:
    """Angle(s) wrapped to [-pi, pi)."""
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


ROD_DOWN_QUAT = np.array([0.0, 1.0, 0.0, 0.0])  # hand z axis pointing at the table (environments.md Sec. 1.4)
