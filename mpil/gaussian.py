"""Full-covariance Gaussian helpers shared by the movement primitives, the models and the trust-region projections.

Pure torch, batch-first: vectors (..., n), covariances and lower Cholesky factors (..., n, n). Every regulariser
acts per batch element, so a value never depends on what else is in the batch.
"""

from __future__ import annotations

import math

import torch
from torch import Tensor


def add_jitter(cov: Tensor, rel: float, floor: float) -> Tensor:
    """Symmetrise `cov` (..., n, n) and add (floor + rel * mean diagonal) * I per batch element.

    The jitter depends only on each element's own matrix, so log-likelihoods never depend on what else is in
    the batch (the reference library's batch-global `max().item()` jitter does).
    """
    cov = 0.5 * (cov + cov.transpose(-1, -2))
    diag_mean = cov.diagonal(dim1=-2, dim2=-1).mean(-1, keepdim=True)
    eye = torch.eye(cov.shape[-1], dtype=cov.dtype, device=cov.device)
    return cov + (floor + rel * diag_mean)[..., None] * eye


def gaussian_log_prob(value: Tensor, mean: Tensor, cov_chol: Tensor) -> Tensor:
    """log N(value | mean, L L^T) for (..., n) vectors and a lower Cholesky factor L (..., n, n)."""
    diff = (value - mean).unsqueeze(-1)
    z = torch.linalg.solve_triangular(cov_chol, diff, upper=False).squeeze(-1)
    half_logdet = cov_chol.diagonal(dim1=-2, dim2=-1).log().sum(-1)
    n = value.shape[-1]
    return -0.5 * (z**2).sum(-1) - half_logdet - 0.5 * n * math.log(2 * math.pi)
