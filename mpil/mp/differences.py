"""Finite-difference velocities of sampled trajectories: the boundary velocity of a demo or of an executed path."""

from __future__ import annotations

import torch
from torch import Tensor

from mpil.mp._checks import check_trailing


def finite_difference_velocity(traj: Tensor, times: Tensor) -> Tensor:
    """Velocities (..., T, D) (units/s) of positions `traj` (..., T, D) sampled at `times` (T,) or (..., T) s.

    Second-order accurate everywhere: central differences inside, one-sided three-point differences at the two
    ends, for uniform and non-uniform steps. The end formulas use only one side, so the velocity at the last
    point of a path executed so far is causal (it uses no future positions).
    """
    if traj.dim() < 2 or traj.shape[-2] < 3:
        raise ValueError(f"traj must have shape (..., T, D) with T >= 3, got {tuple(traj.shape)}")
    check_trailing("times", times, (traj.shape[-2],), f"(..., {traj.shape[-2]}) matching traj")
    if times.dim() == 1:
        return torch.gradient(traj, spacing=(times.to(traj.dtype),), dim=-2, edge_order=2)[0]
    t = times.to(traj.dtype)[..., None]  # (..., T, 1)
    h = t[..., 1:, :] - t[..., :-1, :]
    h1, h2 = h[..., :-1, :], h[..., 1:, :]  # steps before and after each interior point
    y0, y1, y2 = traj[..., :-2, :], traj[..., 1:-1, :], traj[..., 2:, :]
    inner = (-h2 / (h1 * (h1 + h2)) * y0 + (h2 - h1) / (h1 * h2) * y1 + h1 / (h2 * (h1 + h2)) * y2)
    a, b = h[..., :1, :], h[..., 1:2, :]
    first = (-(2 * a + b) / (a * (a + b)) * traj[..., :1, :] + (a + b) / (a * b) * traj[..., 1:2, :]
             - a / (b * (a + b)) * traj[..., 2:3, :])
    a, b = h[..., -1:, :], h[..., -2:-1, :]  # last step, the one before
    last = ((2 * a + b) / (a * (a + b)) * traj[..., -1:, :] - (a + b) / (a * b) * traj[..., -2:-1, :]
            + a / (b * (a + b)) * traj[..., -3:-2, :])
    return torch.cat([first, inner, last], -2)
