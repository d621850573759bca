"""ProMP: the probabilistic movement primitive y_d(t) = Psi(t)^T w_d (Sec. 2.1.2, Paraschos et al. 2013).

The basis is a normalised RBF over the linear phase x = clip(t / tau, 0, 1). Velocities use the exact time
derivative of the basis (the reference library takes finite differences and has no velocity covariance).
Parameter layout (flat, DoF-major): [w_1..w_B] for DoF 1, then DoF 2, ...
"""

from __future__ import annotations

import torch
from torch import Tensor

from mpil.mp._checks import check_count, check_positive, check_same_dtype, check_times, check_trailing, check_within
from mpil.mp.basis import NormalizedRBF
from mpil.mp.linear import Features, LinearMP, ridge_solve
from mpil.mp.phase import LinearPhase


class ProMP(LinearMP[Tensor]):
    """ProMP for `num_dof` DoFs with `num_basis` learnable RBFs per DoF.

    Args:
        tau: movement duration (s); the phase runs from 0 to 1 over [0, tau] and holds afterwards.
        duration: end of the allowed time range (s), default tau.
        basis_width, num_basis_outside: see `NormalizedRBF`.
        num_zero_start, num_zero_goal: extra bases with weights fixed to zero (pull to rest at the ends).
        weights_scale: fixed multiplier (> 0) of the weights.

    ProMPs have no initial-condition terms: pin a start (or any via-point) with `condition`.
    """

    def __init__(self, num_dof: int, num_basis: int, *, tau: float = 1.0, duration: float | None = None,
                 basis_width: float = 3.0, num_basis_outside: int = 0, num_zero_start: int = 0,
                 num_zero_goal: int = 0, weights_scale: float = 1.0) -> None:
        super().__init__()
        self.num_dof = check_count("num_dof", num_dof)
        self.num_basis = check_count("num_basis", num_basis)
        self.tau = check_positive("tau", tau)
        self.duration = check_positive("duration", tau if duration is None else duration)
        self.weights_scale = check_positive("weights_scale", weights_scale)
        self.phase = LinearPhase(self.tau)
        self.rbf = NormalizedRBF(num_basis, self.phase, basis_width, num_basis_outside, num_zero_start,
                                 num_zero_goal)
        self.num_params = num_dof * num_basis
        self.register_buffer("dof_index", torch.arange(self.num_params).reshape(num_dof, num_basis),
                             persistent=False)

    def features(self, times: Tensor, init_time: Tensor | float = 0.0, init_pos: Tensor | None = None,
                 init_vel: Tensor | None = None) -> Features:
        """Psi(t) and dPsi/dt (..., T, B) scaled by weights_scale; zero offsets (..., T, D)."""
        if init_pos is not None or init_vel is not None:
            raise ValueError("init_pos/init_vel: a ProMP has no initial-condition terms; use condition() to "
                             "pin the start")
        check_times("times", times)
        check_within("times", times, 0.0, self.duration)
        psi, dpsi_dx = self.rbf.with_derivative(self.phase(times))
        dpsi = dpsi_dx * self.phase.rate(times)[..., None]
        zero = torch.zeros(*times.shape, self.num_dof, dtype=times.dtype, device=times.device)
        return Features(psi * self.weights_scale, dpsi * self.weights_scale, zero, zero)

    def fit(self, times: Tensor, trajs: Tensor, *, ridge: float = 1e-9) -> Tensor:
        """Ridge-regression weights (..., P) for demonstrations `trajs` (..., T, D) on their own `times`."""
        d = self.num_dof
        check_trailing("trajs", trajs, (None, d), f"(..., T, {d})")
        check_trailing("times", times, (trajs.shape[-2],), f"(..., {trajs.shape[-2]}) matching trajs")
        check_same_dtype(times=times, trajs=trajs)
        return ridge_solve(self.features(times).pos_basis, trajs, ridge).flatten(-2)
