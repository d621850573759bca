"""Phase generators: the clock x(t) that drives the basis functions.

Both generators map real time t (s) to a phase and give its time derivative, so bases built on them can
return exact velocities. They are plain immutable objects: no tensors are stored, so they work on any device
and dtype.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from torch import Tensor

from mpil.mp._checks import check_positive


@dataclass(frozen=True)
class LinearPhase:
    """x(t) = clip(t / tau, 0, 1): the ProMP phase. `tau` is the movement duration in s."""

    tau: float = 1.0

    def __post_init__(self) -> None:
        check_positive("tau", self.tau)

    def unbounded(self, t: Tensor) -> Tensor:
        """t / tau without the clip (used to place basis centres outside [0, tau])."""
        return t / self.tau

    def __call__(self, t: Tensor) -> Tensor:
        return (t / self.tau).clamp(0.0, 1.0)

    def rate(self, t: Tensor) -> Tensor:
        """dx/dt in 1/s: 1/tau inside [0, tau], 0 where the phase is clipped."""
        inside = (t >= 0) & (t <= self.tau)
        return inside.to(t.dtype) / self.tau


@dataclass(frozen=True)
class ExponentialPhase:
    """x(t) = exp(-alpha_phase * t / tau): the decaying DMP/ProDMP phase (Eq. 2.1).

    `tau` (s) is the DMP time constant, `alpha_phase` (dimensionless) the decay rate per tau. Times before 0
    are not clamped, so `unbounded` and `__call__` agree.
    """

    tau: float = 1.0
    alpha_phase: float = 3.0

    def __post_init__(self) -> None:
        check_positive("tau", self.tau)
        check_positive("alpha_phase", self.alpha_phase)

    def unbounded(self, t: Tensor) -> Tensor:
        return torch.exp(-self.alpha_phase / self.tau * t)

    def __call__(self, t: Tensor) -> Tensor:
        return self.unbounded(t)

    def rate(self, t: Tensor) -> Tensor:
        """dx/dt in 1/s."""
        return -self.alpha_phase / self.tau * self.unbounded(t)

    def time_of(self, x: float) -> float:
        """Inverse map: the time (s) at which the phase equals `x` > 0."""
        return -math.log(x) * self.tau / self.alpha_phase
