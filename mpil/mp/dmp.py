"""DMP integrated numerically: the classic second-order system of Eq. 2.1, batched.

    tau^2 y'' = alpha (beta (g - y) - tau y') + f(x),   f(x) = x phi(x)^T w,   beta = alpha / 4,

with the exponential phase x = exp(-alpha_phase t / tau). This is the NN-DMP baseline of the dissertation: a
loop over time steps (explicit Euler as in Eq. 2.2, or classic RK4). It uses the same hyperparameters and
parameter layout as `ProDMP` ([w_1..w_B, g] per DoF), so the two can be checked against each other.
"""

from __future__ import annotations

from typing import Literal

import torch
from torch import Tensor, nn

from mpil.mp._checks import check_count, check_positive, check_same_dtype, check_times, check_trailing
from mpil.mp.basis import NormalizedRBF
from mpil.mp.linear import Trajectory
from mpil.mp.phase import ExponentialPhase


class DMP(nn.Module):
    """Numerically integrated DMP; arguments as for `ProDMP` (no auto-scaling, no random initial position)."""

    def __init__(self, num_dof: int, num_basis: int, *, tau: float = 1.0, alpha: float = 25.0,
                 alpha_phase: float = 3.0, duration: float | None = None, basis_width: float = 3.0,
                 num_basis_outside: int = 0, weights_scale: float = 1.0, goal_scale: float = 1.0,
                 relative_goal: bool = False) -> None:
        super().__init__()
        self.num_dof = check_count("num_dof", num_dof)
        self.num_basis = check_count("num_basis", num_basis)
        self.tau = check_positive("tau", tau)
        self.alpha = check_positive("alpha", alpha)
        self.duration = check_positive("duration", tau if duration is None else duration)
        self.weights_scale = check_positive("weights_scale", weights_scale)
        self.goal_scale = check_positive("goal_scale", goal_scale)
        self.relative_goal = bool(relative_goal)
        self.phase = ExponentialPhase(self.tau, check_positive("alpha_phase", alpha_phase))
        self.rbf = NormalizedRBF(num_basis, self.phase, basis_width, num_basis_outside)
        self.num_params = num_dof * (num_basis + 1)

    def _accel_terms(self, params: Tensor, t: Tensor, y_b: Tensor) -> Tensor:
        """alpha^2/4 g + f(x(t)), divided by tau^2: the state-independent part of the acceleration, (..., T, D)."""
        d, b = self.num_dof, self.num_basis
        blocks = params.unflatten(-1, (d, b + 1))
        goal = self.goal_scale * blocks[..., b]
        if self.relative_goal:
            goal = goal + y_b
        x = self.phase(t)
        force = torch.einsum("...tb,...db->...td", x[..., None] * self.rbf(x), self.weights_scale * blocks[..., :b])
        return (0.25 * self.alpha**2 * goal[..., None, :] + force) / self.tau**2

    def trajectory(self, params: Tensor, times: Tensor, *, init_pos: Tensor, init_vel: Tensor | None = None,
                   method: Literal["euler", "rk4"] = "euler", substeps: int = 1) -> Trajectory:
        """Integrate from the state (init_pos, init_vel) at times[..., 0] and report it at every time.

        Args:
            params: (..., D*(B+1)); times: increasing (T,) or (..., T) in s; init_pos, init_vel: (..., D).
            method: "euler" (Eq. 2.2, first order) or "rk4" (fourth order).
            substeps: integration steps per output interval (the step size is the interval / substeps).

        Returns:
            positions and velocities (..., T, D).
        """
        d = self.num_dof
        check_trailing("params", params, (self.num_params,), f"(..., {self.num_params})")
        check_times("times", times)
        y = check_trailing("init_pos", init_pos, (d,), f"(..., {d})")
        v = torch.zeros_like(y) if init_vel is None else check_trailing("init_vel", init_vel, (d,), f"(..., {d})")
        check_same_dtype(params=params, times=times, init_pos=y, init_vel=v)
        if method not in ("euler", "rk4"):
            raise ValueError(f"method must be 'euler' or 'rk4', got {method!r}")
        substeps = check_count("substeps", substeps)
        frac = torch.arange(substeps, dtype=times.dtype, device=times.device) / substeps
        step = times[..., 1:] - times[..., :-1]
        fine = (times[..., :-1, None] + frac * step[..., None]).flatten(-2)
        fine = torch.cat([fine, times[..., -1:]], -1)
        h = (step / substeps).repeat_interleave(substeps, -1)[..., None]  # (..., N, 1)
        drive = self._accel_terms(params, fine, y)  # (..., N+1, D)
        if method == "rk4":
            drive_mid = self._accel_terms(params, fine[..., :-1] + 0.5 * h[..., 0], y)
        stiff, damp = 0.25 * self.alpha**2 / self.tau**2, self.alpha / self.tau

        def accel(n_drive: Tensor, y: Tensor, v: Tensor) -> Tensor:
            return n_drive - stiff * y - damp * v

        pos, vel = [y], [v]
        for n in range(fine.shape[-1] - 1):
            hn = h[..., n, :]
            if method == "euler":
                y, v = y + hn * v, v + hn * accel(drive[..., n, :], y, v)
            else:
                k1y, k1v = v, accel(drive[..., n, :], y, v)
                k2y = v + 0.5 * hn * k1v
                k2v = accel(drive_mid[..., n, :], y + 0.5 * hn * k1y, k2y)
                k3y = v + 0.5 * hn * k2v
                k3v = accel(drive_mid[..., n, :], y + 0.5 * hn * k2y, k3y)
                k4y = v + hn * k3v
                k4v = accel(drive[..., n + 1, :], y + hn * k3y, k4y)
                y = y + hn / 6 * (k1y + 2 * k2y + 2 * k3y + k4y)
                v = v + hn / 6 * (k1v + 2 * k2v + 2 * k3v + k4v)
            if (n + 1) % substeps == 0:
                pos.append(y)
                vel.append(v)
        return Trajectory(torch.stack(pos, -2), torch.stack(vel, -2))
