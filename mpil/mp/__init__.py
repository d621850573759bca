"""Movement primitives in pure torch: phases, RBF bases, DMP (numerical), ProMP and ProDMP (closed form).

Batch-first with any leading batch dims, time before DoF: positions (..., T, D). Differentiable, stateless,
float32/float64, CPU/GPU, usable under torch.compile and torch.func.vmap.
"""

from mpil.mp._checks import set_validation, validation
from mpil.mp.basis import NormalizedRBF
from mpil.mp.differences import finite_difference_velocity
from mpil.mp.dmp import DMP
from mpil.mp.linear import BoundaryState, Features, LinearMP, Trajectory, combine, random_time_pairs
from mpil.mp.phase import ExponentialPhase, LinearPhase
from mpil.mp.prodmp import ProDMP, TimeBasis
from mpil.mp.promp import ProMP

__all__ = [
    "BoundaryState", "DMP", "ExponentialPhase", "Features", "LinearMP", "LinearPhase", "NormalizedRBF", "ProDMP",
    "ProMP", "TimeBasis", "Trajectory", "combine", "finite_difference_velocity", "random_time_pairs",
    "set_validation", "validation",
]
