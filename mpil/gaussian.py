"""Full-covariance Gaussian helpers shared by the movement primitives, the models and the trust-region projections.

Pure torch, batch-first: vectors (..., n), covariances and lower Cholesky factors (..., n, n). Every regulariser
acts per batch element, so a value never depends on what else is in the batch.
"""

from __future__ import annotations

import math
from typing import Any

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


# --- Measures between batched Gaussians p = N(mean, L L^T) and q = N(other_mean, L_o L_o^T) ---------------------
# Each returns (mean part, covariance part), one value per batch element (...,); both parts are in the squared units
# of the measure (nats for the KL, units^2 of the variable for the unscaled W2 and Frobenius measures).


def _whiten(chol: Tensor, other_chol: Tensor) -> Tensor:
    """M = L_o^-1 L (lower triangular): p's covariance in q's whitened coordinates is M M^T."""
    return torch.linalg.solve_triangular(other_chol, chol, upper=False)


def mahalanobis_sq(diff: Tensor, chol: Tensor) -> Tensor:
    """diff^T (L L^T)^-1 diff for diff (..., n) and a lower Cholesky factor L (..., n, n), by a triangular solve."""
    z = torch.linalg.solve_triangular(chol, diff.unsqueeze(-1), upper=False).squeeze(-1)
    return (z**2).sum(-1)


def _logdet(chol: Tensor) -> Tensor:
    return 2 * chol.diagonal(dim1=-2, dim2=-1).log().sum(-1)


def kl_parts(mean: Tensor, chol: Tensor, other_mean: Tensor, other_chol: Tensor) -> tuple[Tensor, Tensor]:
    """KL(p || q) in nats, split as in TRPL's decoupled bounds (Eq. 2.45):

    mean part 1/2 (mu - mu_o)^T Sigma_o^-1 (mu - mu_o), covariance part
    1/2 [tr(Sigma_o^-1 Sigma) - n + log|Sigma_o| - log|Sigma|]; their sum is the KL.
    """
    return 0.5 * mahalanobis_sq(mean - other_mean, other_chol), kl_cov(chol, other_chol)


def kl_cov(chol: Tensor, other_chol: Tensor) -> Tensor:
    """Covariance part of KL(p || q): 1/2 [||L_o^-1 L||_F^2 - n + log|Sigma_o| - log|Sigma|] in nats, per element."""
    n = chol.shape[-1]
    return 0.5 * ((_whiten(chol, other_chol) ** 2).sum((-2, -1)) - n + _logdet(other_chol) - _logdet(chol))


def w2_parts(mean: Tensor, chol: Tensor, other_mean: Tensor, other_chol: Tensor, *,
             scale_prec: bool = False) -> tuple[Tensor, Tensor]:
    """Exact squared 2-Wasserstein distance W2(p, q)^2 (the general, non-commuting Bures form), split into parts.

    Unscaled: ||mu - mu_o||^2 and tr(Sigma + Sigma_o - 2 (Sigma_o^1/2 Sigma Sigma_o^1/2)^1/2); the last trace is the
    nuclear norm of L_o^T L. With `scale_prec` both distributions are first whitened by q (x -> L_o^-1 x): the mean
    part becomes the Mahalanobis distance and the covariance part tr(A) + n - 2 tr(A^1/2), A = L_o^-1 Sigma L_o^-T.
    The W2 projection bounds the commuting approximation `w2_commuting_cov` instead, which equals this covariance
    part when Sigma and Sigma_o commute.
    """
    if scale_prec:
        m = _whiten(chol, other_chol)
        n = mean.shape[-1]
        cov_part = (m**2).sum((-2, -1)) + n - 2 * torch.linalg.svdvals(m).sum(-1)
        return mahalanobis_sq(mean - other_mean, other_chol), cov_part
    cross = torch.linalg.svdvals(other_chol.transpose(-1, -2) @ chol).sum(-1)
    cov_part = (chol**2).sum((-2, -1)) + (other_chol**2).sum((-2, -1)) - 2 * cross
    return ((mean - other_mean) ** 2).sum(-1), cov_part


def w2_commuting_cov(sqrt: Tensor, other_sqrt: Tensor, *, scale_prec: bool = False) -> Tensor:
    """Covariance part of W2^2 under the commuting approximation, from symmetric square roots S, S_o (..., n, n).

    Unscaled ||S - S_o||_F^2 = tr(Sigma + Sigma_o - 2 S S_o); with `scale_prec` ||S_o^-1 S - I||_F^2
    = tr(I + S_o^-1 Sigma S_o^-1 - 2 S_o^-1 S), the TRPL W2 layer's measure (reference notes Sec. 3.3).
    Both equal the exact covariance part of `w2_parts` when Sigma and Sigma_o commute.
    """
    if scale_prec:
        eye = torch.eye(sqrt.shape[-1], dtype=sqrt.dtype, device=sqrt.device)
        return ((torch.linalg.solve(other_sqrt, sqrt) - eye) ** 2).sum((-2, -1))
    return ((sqrt - other_sqrt) ** 2).sum((-2, -1))


def frobenius_sq(chol: Tensor, other_chol: Tensor) -> Tensor:
    """||Sigma - Sigma_o||_F^2 (units^4 of the variable), the TRPL Frobenius layer's covariance measure."""
    return ((chol @ chol.transpose(-1, -2) - other_chol @ other_chol.transpose(-1, -2)) ** 2).sum((-2, -1))


def entropy(chol: Tensor) -> Tensor:
    """Differential entropy of N(., L L^T) in nats: n/2 (1 + log 2 pi) + sum log diag L, per element (...,)."""
    n = chol.shape[-1]
    return 0.5 * n * (1 + math.log(2 * math.pi)) + chol.diagonal(dim1=-2, dim2=-1).log().sum(-1)


class _PSDSqrt(torch.autograd.Function):
    """Symmetric square root of a symmetric positive (semi-)definite matrix by eigendecomposition.

    The backward solves the Sylvester equation S X + X S = G in the eigenbasis, X_ij = G_ij / (s_i + s_j), which
    stays finite for repeated eigenvalues (e.g. an isotropic initial covariance), where eigh's own backward divides
    by eigenvalue gaps.
    """

    @staticmethod
    def forward(ctx: Any, cov: Tensor) -> Tensor:
        evals, evecs = torch.linalg.eigh(cov)
        roots = evals.clamp_min(0).sqrt()
        ctx.save_for_backward(roots, evecs)
        return (evecs * roots.unsqueeze(-2)) @ evecs.transpose(-1, -2)

    @staticmethod
    def backward(ctx: Any, grad: Tensor) -> Tensor:
        roots, evecs = ctx.saved_tensors
        grad = 0.5 * (grad + grad.transpose(-1, -2))
        inner = evecs.transpose(-1, -2) @ grad @ evecs
        inner = inner / (roots.unsqueeze(-1) + roots.unsqueeze(-2))
        return evecs @ inner @ evecs.transpose(-1, -2)


def psd_sqrt(cov: Tensor) -> Tensor:
    """Symmetric square root S of a positive-definite covariance (..., n, n): S S = cov, S = S^T > 0.

    The input is symmetrised first, so the gradient is that of a function of the symmetric part.
    """
    return _PSDSqrt.apply(0.5 * (cov + cov.transpose(-1, -2)))
