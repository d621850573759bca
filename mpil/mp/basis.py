"""Normalised radial basis functions over a phase (the ProMP basis and the DMP/ProDMP forcing basis).

Centres are equally spaced in *time* over [0, tau] and mapped to phase, so an exponential phase bunches them
near x = 0 exactly as the DMP literature does. The bandwidth of basis i follows the phase distance to the next
centre: h_i = width / (c_{i+1} - c_i)^2, with one auxiliary centre one spacing past the last.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor

from mpil.mp._checks import check_count, check_positive
from mpil.mp.phase import ExponentialPhase, LinearPhase


@dataclass(frozen=True)
class NormalizedRBF:
    """Normalised RBFs phi_i(x) = exp(-h_i (x - c_i)^2 / 2) / sum_j exp(-h_j (x - c_j)^2 / 2).

    Args:
        num_basis: number of learnable basis functions B.
        phase: the phase generator whose `tau` spans the centres.
        width: bandwidth factor (`basis_bandwidth_factor` in mp_pytorch); larger means narrower.
        num_basis_outside: centres placed beyond each end of [0, tau] (all learnable), widening the support.
        num_zero_start: extra bases before the learnable ones whose weights are fixed at zero (ProMP padding:
            they pull the trajectory to rest at the start); they take part in the normalisation only.
        num_zero_goal: the same at the end.

    The values sum to 1 over all num_total bases at every phase; a single basis (num_total = 1) is therefore
    the constant 1, whatever `width` (mp_pytorch leaves a single basis unnormalised with h = 1).
    """

    num_basis: int
    phase: LinearPhase | ExponentialPhase
    width: float = 3.0
    num_basis_outside: int = 0
    num_zero_start: int = 0
    num_zero_goal: int = 0

    def __post_init__(self) -> None:
        check_count("num_basis", self.num_basis)
        check_positive("basis_width", self.width)
        check_count("num_basis_outside", self.num_basis_outside, minimum=0)
        check_count("num_zero_start", self.num_zero_start, minimum=0)
        check_count("num_zero_goal", self.num_zero_goal, minimum=0)
        if self.num_total > 1 and self.num_total - 2 * self.num_basis_outside - 1 <= 0:
            raise ValueError(
                f"num_basis_outside={self.num_basis_outside} leaves no centre inside [0, tau] "
                f"for {self.num_total} basis functions"
            )

    @property
    def num_total(self) -> int:
        return self.num_basis + self.num_zero_start + self.num_zero_goal

    def centres_and_bandwidths(self, dtype: torch.dtype = torch.float64,
                               device: torch.device | str | None = None) -> tuple[Tensor, Tensor]:
        """Phase centres c (num_total,) and bandwidths h (num_total,).

        A single basis sits at tau / 2 with the auxiliary centre one tau later (spacing tau).
        """
        tau, n, out = self.phase.tau, self.num_total, self.num_basis_outside
        spacing = tau if n == 1 else tau / (n - 2 * out - 1)
        start = tau / 2 if n == 1 else -out * spacing
        times = start + spacing * torch.arange(n + 1, dtype=dtype, device=device)
        c = self.phase.unbounded(times)
        h = self.width / (c[1:] - c[:-1]) ** 2
        return c[:-1], h

    def _normalized(self, x: Tensor) -> tuple[Tensor, Tensor]:
        if self.num_total == 1:
            # phi / sum(phi) with one basis: exactly 1 with zero slope, also where phi underflows
            one = torch.ones_like(x)[..., None]
            return one, torch.zeros_like(one)
        c, h = self.centres_and_bandwidths(x.dtype, x.device)
        diff = x[..., None] - c
        phi = torch.exp(-0.5 * h * diff**2)
        # d/dx of phi_i / sum: (phi_i' sum - phi_i sum') / sum^2
        dphi = -h * diff * phi
        total = phi.sum(-1, keepdim=True) + (1e-300 if x.dtype == torch.float64 else 1e-30)
        dtotal = dphi.sum(-1, keepdim=True)
        return phi / total, (dphi * total - phi * dtotal) / total**2

    def __call__(self, x: Tensor) -> Tensor:
        """Learnable normalised basis values at phase `x` (...,) -> (..., num_basis)."""
        return self._learnable(self._normalized(x)[0])

    def with_derivative(self, x: Tensor) -> tuple[Tensor, Tensor]:
        """Values and d/dx of the learnable normalised bases at phase `x`, each (..., num_basis)."""
        value, slope = self._normalized(x)
        return self._learnable(value), self._learnable(slope)

    def _learnable(self, values: Tensor) -> Tensor:
        return values[..., self.num_zero_start : self.num_zero_start + self.num_basis]
