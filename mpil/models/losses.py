"""Losses on trajectory distributions from a linear movement primitive (ProDMP, ProMP).

All take observed trajectories `traj` (..., T, D) on the time grid `times` (T,) and a Gaussian over the flat
parameters (mean (..., P), chol (..., P, P)) of `mp`, plus the primitive's initial conditions, and return one
value per batch element (...,). `noise_var` is the observation noise sigma_n^2 of Eq. 3.20 (units^2), added to
every trajectory covariance so that it is full rank (a linear model with P parameters spans only P directions).
"""

from __future__ import annotations

import math
from typing import Any

import torch
from torch import Tensor

from mpil.mp import LinearMP, random_time_pairs
from mpil.gaussian import add_jitter, gaussian_log_prob

JITTER = 1e-6  # relative regulariser, per batch element (never batch-global, see reference notes Sec. 5)
NOISE_VAR = 1e-2  # default sigma_n^2 (units^2): 0.1 px on the digits' px scale


def draw_pairs(num_times: int, num_points: int = 10, start_index: int = 0,
               generator: torch.Generator | None = None, device: torch.device | str | None = None) -> Tensor:
    """All pairs of `num_points` random distinct time indices in [start_index, num_times): (K, 2), K = n(n-1)/2.

    Drawn afresh for every batch, so over training all pairs, near and far, constrain the covariance.
    """
    if not 0 <= start_index < num_times:
        raise ValueError(f"start_index must be in [0, {num_times}), got {start_index}")
    return random_time_pairs(num_times - start_index, num_points, generator, device) + start_index


def pairwise_nll(mp: LinearMP, traj: Tensor, mean: Tensor, chol: Tensor, times: Tensor, *, pairs: Tensor,
                 noise_var: float = NOISE_VAR, **init: Any) -> Tensor:
    """Pairwise-time NLL, Eq. 3.22: -1/K sum_k log N(y(t_k), y(t'_k) | pair marginal), per element (...,)."""
    return mp.pairwise_nll(traj, mean, chol, times, pairs, jitter=JITTER, min_var=noise_var, **init)


def step_nll(mp: LinearMP, traj: Tensor, mean: Tensor, chol: Tensor, times: Tensor, *,
             noise_var: float = NOISE_VAR, **init: Any) -> Tensor:
    """Single-time-step NLL: -1/T sum_t log N(y(t) | per-step marginal over the D DoFs), per element (...,).

    The ablation of Fig. 3.5 (d): it sees each step's variance (and the DoF correlation within a step) but no
    correlation between time steps.
    """
    m, c = mp.step_marginals(mean, chol, times, **init)
    return -gaussian_log_prob(traj, m, torch.linalg.cholesky(add_jitter(c, JITTER, noise_var))).mean(-1)


def trajectory_nll(mp: LinearMP, traj: Tensor, mean: Tensor, chol: Tensor, times: Tensor, *,
                   noise_var: float = NOISE_VAR, **init: Any) -> Tensor:
    """Exact NLL of whole trajectories under the (T D)-dimensional Gaussian of Eq. 3.20, per element (...,).

    O((T D)^3): use a coarse time grid for long trajectories.
    """
    return -mp.log_prob(traj, mean, chol, times, jitter=JITTER, min_var=noise_var, **init)


def diagonal_step_nll(traj: Tensor, mean: Tensor, std: Tensor) -> Tensor:
    """NLL of independent per-step, per-DoF Gaussians (the CNMP likelihood), averaged over T, summed over D."""
    z = (traj - mean) / std
    return (0.5 * z**2 + std.log() + 0.5 * math.log(2 * math.pi)).sum(-1).mean(-1)


def mse(pred: Tensor, traj: Tensor) -> Tensor:
    """Mean squared error over time and DoF (units^2), per element (...,): the NN-DMP / MSE-ablation loss."""
    return (pred - traj).pow(2).mean((-2, -1))


def mean_squared_distance(pred: Tensor, traj: Tensor) -> Tensor:
    """Mean over time of the squared Euclidean distance between trajectories (..., T, D) -> (...,), units^2.

    The RMSE reported everywhere (validation, evaluation, dataset fit error) is the root of its mean over
    trajectories: the RMS distance in px, not the RMS of single coordinates (which is smaller by up to sqrt(D)).
    """
    return (pred - traj).square().sum(-1).mean(-1)
