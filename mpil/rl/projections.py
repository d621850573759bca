"""Trust-region projection layers (TRPL, Otto et al. 2021) for full-covariance Gaussian policies.

Given the network's provisional Gaussian p = N(mean, L L^T) and the old policy q = N(old_mean, L_o L_o^T), each
layer returns the Gaussian closest to p whose mean and covariance each lie within their own bound of q (the
decoupled per-state problems of Eq. 2.45 = Eq. 4.5 of the dissertation; Eq. 2.43 adds the entropy bound, applied
afterwards by `entropy_projection`). Inside a bound a part passes through unchanged (the very same values), outside
it is moved onto the bound. All maps are differentiable, batch-first (mean (..., n), lower Cholesky factors
(..., n, n), results per element), pure torch on any device, float32 or float64. `project_policy` applies them
to a policy's output (`ParamGaussian`) as the algorithms do, with the entropy bound of the config's schedule.

| kind        | mean measure (bounded by `mean_bound`)             | covariance measure (bounded by `cov_bound`)    |
|-------------|----------------------------------------------------|------------------------------------------------|
| "kl"        | 1/2 (mu - mu_o)^T Sigma_o^-1 (mu - mu_o)  [nats]   | KL covariance part (`mpil.gaussian.kl_cov`)    |
| "w2"        | Mahalanobis (mu - mu_o)^T Sigma_o^-1 (mu - mu_o)   | commuting W2 (`mpil.gaussian.w2_commuting_cov`) |
| "frobenius" | Mahalanobis, as for "w2"                           | ||Sigma - Sigma_o||_F^2                         |

With `scale_prec=False` the "w2" and "frobenius" mean measure is the squared Euclidean distance and the "w2"
covariance measure ||S - S_o||_F^2; the KL layer ignores the flag (every reference config uses KL with it on).
"""

from __future__ import annotations

import math
import numbers
from typing import Any, Literal

import torch
from torch import Tensor
from torch.autograd.function import once_differentiable

from mpil.gaussian import entropy, frobenius_sq, kl_cov, mahalanobis_sq, psd_sqrt, w2_commuting_cov
from mpil.models import ParamGaussian
from mpil.rl.config import ProjectionConfig

Kind = Literal["kl", "w2", "frobenius"]
KINDS: tuple[str, ...] = ("kl", "w2", "frobenius")

KL_RTOL = 1e-10  # relative accuracy of the KL dual's root, KL(projected || old) = bound (float64 scalar problem)
KL_MAX_ITER = 100  # safeguarded Newton; bisection alone would reach 2^-100 of the bracket


# --- argument checks ---------------------------------------------------------------------------------------------


def _check_kind(kind: str) -> None:
    if kind not in KINDS:
        raise ValueError(f"kind must be one of {KINDS}, got {kind!r}")


def _check_bound(name: str, value: object) -> float:
    if isinstance(value, bool) or not isinstance(value, numbers.Real) or not math.isfinite(value) or value <= 0:
        raise ValueError(f"{name} must be a finite number > 0, got {value!r}")
    return float(value)


def _check_like(name: str, value: Tensor, ref_name: str, ref: Tensor, shape: tuple[int, ...]) -> None:
    if tuple(value.shape) != shape:
        raise ValueError(f"{name} must have shape {shape} (from {ref_name}), got {tuple(value.shape)}")
    if value.dtype != ref.dtype or value.device != ref.device:
        raise ValueError(f"{name} must match {ref_name}'s dtype and device ({ref.dtype}, {ref.device}), "
                         f"got ({value.dtype}, {value.device})")


def _check_chols(chol: Tensor, old_chol: Tensor) -> None:
    if chol.ndim < 2 or chol.shape[-1] != chol.shape[-2]:
        raise ValueError(f"chol must be square lower Cholesky factors (..., n, n), got shape {tuple(chol.shape)}")
    _check_like("old_chol", old_chol, "chol", chol, tuple(chol.shape))


def _check_means(mean: Tensor, old_mean: Tensor, old_chol: Tensor) -> None:
    if mean.ndim < 1:
        raise ValueError(f"mean must be (..., n), got shape {tuple(mean.shape)}")
    _check_like("old_mean", old_mean, "mean", mean, tuple(mean.shape))
    _check_like("old_chol", old_chol, "mean", mean, (*mean.shape, mean.shape[-1]))


# --- measures ----------------------------------------------------------------------------------------------------


def mean_distance(kind: Kind, mean: Tensor, old_mean: Tensor, old_chol: Tensor, *, scale_prec: bool = True) -> Tensor:
    """The mean measure the `kind` layer bounds (module table), per element (...,)."""
    _check_kind(kind)
    diff = mean - old_mean
    if kind == "kl":
        return 0.5 * mahalanobis_sq(diff, old_chol)
    return mahalanobis_sq(diff, old_chol) if scale_prec else (diff**2).sum(-1)


def cov_distance(kind: Kind, chol: Tensor, old_chol: Tensor, *, scale_prec: bool = True) -> Tensor:
    """The covariance measure the `kind` layer bounds (module table), per element (...,)."""
    _check_kind(kind)
    if kind == "kl":
        return kl_cov(chol, old_chol)
    if kind == "w2":
        return w2_commuting_cov(_sqrt_of(chol), _sqrt_of(old_chol), scale_prec=scale_prec)
    return frobenius_sq(chol, old_chol)


def distance(kind: Kind, mean: Tensor, chol: Tensor, old_mean: Tensor, old_chol: Tensor, *,
             scale_prec: bool = True) -> tuple[Tensor, Tensor]:
    """(mean measure, covariance measure) of the `kind` layer between p = (mean, chol) and q = (old_mean, old_chol)."""
    return (mean_distance(kind, mean, old_mean, old_chol, scale_prec=scale_prec),
            cov_distance(kind, chol, old_chol, scale_prec=scale_prec))


def _sqrt_of(chol: Tensor) -> Tensor:
    return psd_sqrt(chol @ chol.transpose(-1, -2))


# --- closed-form projections -------------------------------------------------------------------------------------


def _ball_projection(x: Tensor, old: Tensor, dist: Tensor, bound: float, event_dims: int) -> Tensor:
    """old + (x - old) sqrt(bound / dist) where dist > bound, else x.

    For a squared norm dist = ||x - old||^2, this is argmin_y ||y - x||^2 s.t. ||y - old||^2 <= bound, i.e.
    y = (x + omega old) / (1 + omega) with omega = sqrt(dist / bound) - 1: the mean, W2 and Frobenius projections.
    """
    active = dist > bound
    scale = torch.sqrt(bound / torch.where(active, dist, bound))  # guarded: sqrt'(0) would poison the gradient
    shape = dist.shape + (1,) * event_dims
    return torch.where(active.reshape(shape), old + (x - old) * scale.reshape(shape), x)


def project_mean(kind: Kind, mean: Tensor, old_mean: Tensor, old_chol: Tensor, bound: float, *,
                 scale_prec: bool = True) -> Tensor:
    """Mean projection of Eq. 2.45 (closed form, shared by all kinds): mean (..., n) -> projected mean (..., n).

    Every mean measure is a squared norm of mean - old_mean (weighted by Sigma_o^-1 for "kl" and with
    `scale_prec`: TRPL takes the old covariance in both objective and constraint, which decouples mean and
    covariance), so the projection moves the mean towards old_mean onto the sphere of radius sqrt(bound), or keeps
    it where it is inside. `bound` is in the measure's units (nats for "kl").
    """
    _check_means(mean, old_mean, old_chol)
    bound = _check_bound("bound", bound)
    dist = mean_distance(kind, mean, old_mean, old_chol, scale_prec=scale_prec)
    return _ball_projection(mean, old_mean, dist, bound, 1)


def frobenius_cov_projection(chol: Tensor, old_chol: Tensor, bound: float) -> Tensor:
    """Frobenius covariance projection: Sigma~ = Sigma_o + (Sigma - Sigma_o) sqrt(bound / ||Sigma - Sigma_o||_F^2).

    The exact minimiser of ||Sigma~ - Sigma||_F^2 s.t. ||Sigma~ - Sigma_o||_F^2 <= bound (units^4); a convex
    combination of two covariances, so positive definite. Returns its lower Cholesky factor (..., n, n).
    """
    _check_chols(chol, old_chol)
    bound = _check_bound("bound", bound)
    cov, old_cov = chol @ chol.transpose(-1, -2), old_chol @ old_chol.transpose(-1, -2)
    dist = frobenius_sq(chol, old_chol)
    projected = torch.linalg.cholesky(_ball_projection(cov, old_cov, dist, bound, 2))
    return torch.where((dist > bound)[..., None, None], projected, chol)


def w2_cov_projection(chol: Tensor, old_chol: Tensor, bound: float, *, scale_prec: bool = True) -> Tensor:
    """W2 covariance projection in the square-root parameterisation Sigma = S^2 (commuting approximation).

    S~ = S_o + (S - S_o) / (1 + eta), eta = sqrt(c / bound) - 1 with c = ||S_o^-1 S - I||_F^2 (`scale_prec`) or
    ||S - S_o||_F^2: the exact minimiser of that squared norm of S~ - S subject to its bound around S_o, over
    symmetric S~. It equals the W2 projection where Sigma and Sigma_o commute.
    Returns the lower Cholesky factor of S~^2 (..., n, n).
    """
    _check_chols(chol, old_chol)
    bound = _check_bound("bound", bound)
    sqrt, old_sqrt = _sqrt_of(chol), _sqrt_of(old_chol)
    dist = w2_commuting_cov(sqrt, old_sqrt, scale_prec=scale_prec)
    proj_sqrt = _ball_projection(sqrt, old_sqrt, dist, bound, 2)
    proj_cov = proj_sqrt @ proj_sqrt
    projected = torch.linalg.cholesky(0.5 * (proj_cov + proj_cov.transpose(-1, -2)))
    return torch.where((dist > bound)[..., None, None], projected, chol)


# --- KL covariance projection ------------------------------------------------------------------------------------
# In q's whitened coordinates (x -> L_o^-1 x) the old covariance is I and the new one A = M M^T, M = L_o^-1 L. The
# solution family of Eq. 2.44 (without the entropy multiplier), Sigma~^-1 = (eta Sigma_o^-1 + Sigma^-1) / (eta + 1),
# becomes Sigma~_w(eta) = (1 + eta) (I + eta A)^-1 A, whose eigenvalues are 1 + delta_i with
# delta_i = (a_i - 1) / (1 + eta a_i) for the eigenvalues a_i of A. So the dual's stationarity condition
# g'(eta) = bound - KL(Sigma~(eta) || Sigma_o) = 0 of Eq. 2.45's covariance part is one scalar equation per sample:
#     KL(eta) = 1/2 sum_i (delta_i - log(1 + delta_i)) = bound,
# with KL decreasing in eta from KL(0) = KL(Sigma || Sigma_o) to 0.


def _kl_dual_root(eigvals: Tensor, bound: float) -> tuple[Tensor, Tensor, int]:
    """eta >= 0 with KL(eta) = bound (eta = 0 where KL(0) <= bound), from a's eigenvalues (..., n), in float64.

    Newton on log KL - log bound in v = log(1 + eta), safeguarded by the bracket [lo, hi] of the sign changes (a
    step outside it bisects). In that variable log KL is nearly linear (slope -2 both for small covariance changes,
    KL ~ KL(0) / (1 + eta)^2, and for large eta), so the start v0 = log(KL(0) / bound) / 2 is usually within a few
    Newton steps of the root. Returns eta (...,), the slope dKL/deta = -1/2 sum delta_i^2 / (1 + eta) there and the
    number of Newton iterations (evaluations of KL).
    """
    a = eigvals.to(torch.float64)

    def kl_at(v: Tensor) -> tuple[Tensor, Tensor]:
        delta = (a - 1) / (1 + torch.expm1(v).unsqueeze(-1) * a)
        return 0.5 * (delta - torch.log1p(delta)).sum(-1), delta

    kl0, _ = kl_at(torch.zeros(a.shape[:-1], dtype=a.dtype, device=a.device))
    active = kl0 > bound
    v = torch.where(active, 0.5 * torch.log(kl0 / bound), 0.0)
    lo, hi = torch.zeros_like(v), torch.full_like(v, math.inf)
    frozen = ~active
    iterations = 0
    while not bool(frozen.all()):
        if iterations == KL_MAX_ITER:
            raise RuntimeError(f"KL projection: the dual's root was not found for {int((~frozen).sum())} samples in "
                               f"{KL_MAX_ITER} iterations (non-finite input?)")
        iterations += 1
        kl, delta = kl_at(v)
        f = torch.log(kl / bound)
        converged = (kl / bound - 1).abs() <= KL_RTOL
        lo, hi = torch.where(f > 0, torch.maximum(lo, v), lo), torch.where(f < 0, torch.minimum(hi, v), hi)
        step = v + f * kl / (0.5 * (delta**2).sum(-1))  # v - f / f', f' = -1/2 sum delta^2 / KL
        inside = (step > lo) & (step < hi)
        # a converged sample takes one more (polishing) Newton step, which squares its error, but never a bisection
        fallback = torch.where(converged, v, torch.where(torch.isfinite(hi), 0.5 * (lo + hi), 2 * v + 1))
        v = torch.where(frozen, v, torch.where(inside, step, fallback))
        frozen = frozen | converged
    eta = torch.where(active, torch.expm1(v), 0.0)
    _, delta = kl_at(v)
    return eta, -0.5 * (delta**2).sum(-1) / (1 + eta), iterations


def _kl_interpolation(m: Tensor, eta: Tensor) -> tuple[Tensor, Tensor]:
    """Cholesky factor of Sigma~_w(eta) = (1 + eta) (I + eta A)^-1 A, A = M M^T, and KL(Sigma~_w || I), per element.

    A linear solve rather than inverses: I + eta A is well conditioned (eigenvalues >= 1), and in whitened
    coordinates the result is close to I, which keeps float32 accurate.
    """
    n = m.shape[-1]
    a = m @ m.transpose(-1, -2)
    e = eta[..., None, None]
    cov = (1 + e) * torch.linalg.solve(torch.eye(n, dtype=m.dtype, device=m.device) + e * a, a)
    chol = torch.linalg.cholesky(0.5 * (cov + cov.transpose(-1, -2)))
    kl = 0.5 * (chol**2).sum((-2, -1)) - 0.5 * n - chol.diagonal(dim1=-2, dim2=-1).log().sum(-1)
    return chol, kl


class _KLDualEta(torch.autograd.Function):
    """eta*(M) of the KL covariance projection, with the implicit-function-theorem backward.

    On the active set h(eta, M) = KL(Sigma~_w(eta, M) || I) - bound = 0, so d eta / d M = -(dh/dM) / (dh/deta);
    inactive samples have eta = 0 and no gradient. dh/deta is the solver's closed-form slope; dh/dM comes from
    autograd through `_kl_interpolation`, which differentiates stably for repeated eigenvalues (no
    eigendecomposition on the gradient path).
    """

    @staticmethod
    def forward(ctx: Any, m: Tensor, bound: float) -> Tensor:
        # svdvals: the small eigenvalues of M M^T more accurately than eigvalsh
        eta, slope, _ = _kl_dual_root(torch.linalg.svdvals(m) ** 2, bound)
        eta = eta.to(m.dtype)
        ctx.save_for_backward(m, eta, slope.to(m.dtype))
        return eta

    @staticmethod
    @once_differentiable
    def backward(ctx: Any, grad_eta: Tensor) -> tuple[Tensor, None]:
        m, eta, slope = ctx.saved_tensors
        active = eta > 0
        weight = torch.where(active, -grad_eta / torch.where(active, slope, 1.0), 0.0)
        with torch.enable_grad():
            m_leaf = m.detach().requires_grad_()
            _, kl = _kl_interpolation(m_leaf, eta)
            (grad_m,) = torch.autograd.grad(kl, m_leaf, grad_outputs=weight)
        return grad_m, None


def kl_cov_projection(chol: Tensor, old_chol: Tensor, bound: float) -> Tensor:
    """KL covariance projection: argmin KL(Sigma~ || Sigma) s.t. KL_cov(Sigma~ || Sigma_o) <= bound (nats), Eq. 2.45.

    The solution Sigma~^-1 = (eta* Sigma_o^-1 + Sigma^-1) / (eta* + 1) (Eq. 2.44 without the entropy term) with
    the dual's root eta* per element, found in batched float64 torch from the eigenvalues of Sigma in Sigma_o's
    whitened coordinates; gradients by implicit differentiation (`_KLDualEta`). It flows into both
    chol and old_chol, first order only (the implicit backward is not itself differentiable). Returns the lower
    Cholesky factor (..., n, n). A non-contextual covariance needs one call on its single (n, n) factor, not one per
    batch element.
    """
    _check_chols(chol, old_chol)
    bound = _check_bound("bound", bound)
    m = torch.linalg.solve_triangular(old_chol, chol, upper=False)
    eta = _KLDualEta.apply(m, bound)
    chol_w, _ = _kl_interpolation(m, eta)
    return torch.where((eta > 0)[..., None, None], old_chol @ chol_w, chol)


# --- public entry ------------------------------------------------------------------------------------------------


def project_cov(kind: Kind, chol: Tensor, old_chol: Tensor, bound: float, *, scale_prec: bool = True) -> Tensor:
    """Dispatch to `kl_cov_projection`, `w2_cov_projection` or `frobenius_cov_projection`."""
    _check_kind(kind)
    if kind == "kl":
        return kl_cov_projection(chol, old_chol, bound)
    if kind == "w2":
        return w2_cov_projection(chol, old_chol, bound, scale_prec=scale_prec)
    return frobenius_cov_projection(chol, old_chol, bound)


def project(kind: Kind, mean: Tensor, chol: Tensor, old_mean: Tensor, old_chol: Tensor, mean_bound: float,
            cov_bound: float, *, scale_prec: bool = True) -> tuple[Tensor, Tensor]:
    """Trust-region projection of p = N(mean, chol chol^T) around q = N(old_mean, old_chol old_chol^T), Eq. 2.45.

    mean, old_mean (..., n); chol, old_chol (..., n, n) lower Cholesky factors; bounds > 0 in the units of the
    `kind`'s measures (module table). Returns the projected (mean (..., n), chol (..., n, n)); each part is the input
    itself where it already satisfies its bound.
    """
    if chol.shape[:-1] != mean.shape:
        raise ValueError(f"chol must have shape {(*mean.shape, mean.shape[-1])} (from mean), got {tuple(chol.shape)}")
    mean_bound, cov_bound = _check_bound("mean_bound", mean_bound), _check_bound("cov_bound", cov_bound)
    return (project_mean(kind, mean, old_mean, old_chol, mean_bound, scale_prec=scale_prec),
            project_cov(kind, chol, old_chol, cov_bound, scale_prec=scale_prec))


def trust_region_loss(kind: Kind, mean: Tensor, chol: Tensor, proj_mean: Tensor, proj_chol: Tensor, *,
                      coeff: float = 1.0, scale_prec: bool = True, mean_only: bool = False) -> Tensor:
    """L_TR = coeff * mean over the batch of d_mean(mu, sg(mu~)) + d_cov(Sigma, sg(Sigma~)): the raw policy p against
    its projection, held fixed (sg: stop-gradient).

    The gradient pulls the network's raw output towards its own (stop-gradient) projection so that it does not
    drift away from the trust region. Distances are the `kind` layer's own measures (for "kl" the KL in nats).
    `mean_only` drops the covariance term (the reference's `set_variance`, where the covariance is overwritten).
    Returns a scalar.
    """
    d_mean, d_cov = distance(kind, mean, chol, proj_mean.detach(), proj_chol.detach(), scale_prec=scale_prec)
    return coeff * (d_mean if mean_only else d_mean + d_cov).mean()


# --- entropy control (Eq. 2.43's H >= beta) ----------------------------------------------------------------------


def entropy_target(step: int, total_steps: int, initial: float, final: float, *,
                   schedule: Literal["linear", "exp"] = "linear", temperature: float | None = None) -> float:
    """Entropy lower bound beta (nats) at `step` of `total_steps` (iterations, warm-up included).

    `initial` is the policy entropy H_0 at the first update, `final` the target d * h_t (the per-dimension target
    h_t times the dimension). linear: H_0 + step (final - H_0) / total_steps; exp: final + (H_0 - final)
    temperature^(10 step / total_steps).
    """
    if not isinstance(total_steps, int) or total_steps <= 0:
        raise ValueError(f"total_steps must be a positive int, got {total_steps!r}")
    if not 0 <= step <= total_steps:
        raise ValueError(f"step must be in [0, total_steps={total_steps}], got {step!r}")
    if schedule == "linear":
        return initial + step * (final - initial) / total_steps
    if schedule == "exp":
        temperature = _check_bound("temperature", temperature)
        return final + (initial - final) * temperature ** (10 * step / total_steps)
    raise ValueError(f"schedule must be 'linear' or 'exp', got {schedule!r}")


def entropy_projection(chol: Tensor, target: float | Tensor, *, equality: bool = False) -> Tensor:
    """Scale L by exp((beta - H) / n) where H(N(., L L^T)) < beta, raising the entropy by exactly beta - H.

    `target` beta in nats, a number or a tensor broadcastable to the batch (...,). With `equality` the rescaling
    is applied everywhere, so the entropy equals beta (the reference's `entropy_eq`). Elements at or above the
    bound are returned unchanged. chol (..., n, n) -> (..., n, n).
    """
    if chol.ndim < 2 or chol.shape[-1] != chol.shape[-2]:
        raise ValueError(f"chol must be square lower Cholesky factors (..., n, n), got shape {tuple(chol.shape)}")
    gap = target - entropy(chol)
    if not equality:
        gap = gap.clamp_min(0)
    return chol * torch.exp(gap / chol.shape[-1])[..., None, None]


# --- a policy's trust region, as the algorithms apply it ----------------------------------------------------------


def entropy_bound(cfg: ProjectionConfig, iteration: int, iterations: int, initial: float, dim: int) -> float | None:
    """beta of Eq. 2.43 at `iteration` of `iterations` (`entropy_target`, schedule cfg.entropy) from H_0 = `initial`
    nats towards dim x cfg.entropy_target; None for cfg.entropy "none" (no bound)."""
    if cfg.entropy == "none":
        return None
    return entropy_target(iteration, iterations, initial, dim * cfg.entropy_target, schedule=cfg.entropy,
                          temperature=cfg.entropy_temperature if cfg.entropy == "exp" else None)


def project_policy(pred: ParamGaussian, old: ParamGaussian, cfg: ProjectionConfig,
                   beta: float | None = None) -> ParamGaussian:
    """pi~: the policy output pi_theta = `pred` projected into the trust region around `old` (Eq. 2.45 = Eq. 4.5 with
    cfg.kind's measures: d_mean(mu~, mu_old) <= cfg.mean_bound, d_cov(Sigma~, Sigma_old) <= cfg.cov_bound), then its
    entropy raised to H(pi~) >= beta where it is below (Eq. 2.43; None: no bound).

    mean (N, P); chol (P, P) shared, projected once, or (N, P, P). RuntimeError when `pred` is not finite or a
    projection fails (a Cholesky factorisation, the KL dual's root).
    """
    assert pred.chol is not None and old.chol is not None  # a policy's Gaussian has a factor (no mean-only one)
    if not bool(torch.isfinite(pred.mean).all() & torch.isfinite(pred.chol).all()):
        raise RuntimeError("the policy's output is not finite")
    old_chol = old.chol.expand(*old.mean.shape, old.mean.shape[-1])  # the mean measure's Sigma_old per context
    mean = project_mean(cfg.kind, pred.mean, old.mean, old_chol, cfg.mean_bound)
    chol = project_cov(cfg.kind, pred.chol, old.chol, cfg.cov_bound)
    return ParamGaussian(mean, chol if beta is None else entropy_projection(chol, beta))


def policy_distances(kind: Kind, new: ParamGaussian, old: ParamGaussian) -> dict[str, float]:
    """The size of a policy update: batch means of the `kind` layer's mean and covariance measures between two outputs
    of the policy, as {"mean_distance", "cov_distance"}."""
    assert new.chol is not None and old.chol is not None  # a policy's Gaussian has a factor (no mean-only one)
    d_mean, d_cov = distance(kind, new.mean, new.chol, old.mean, old.chol)
    return {"mean_distance": float(d_mean.mean()), "cov_distance": float(d_cov.mean())}
