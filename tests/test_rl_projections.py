"""Trust-region projection layers and the Gaussian measures behind them, against independent references:
numpy/scipy formulas, Monte Carlo, scipy.optimize solutions of the same constrained problems, finite differences."""

from __future__ import annotations

import ast
from pathlib import Path

import numpy as np
import pytest
import scipy.linalg as sla
import torch
from scipy import optimize, stats

from mpil.gaussian import entropy, frobenius_sq, kl_parts, psd_sqrt, w2_commuting_cov, w2_parts
from mpil.rl import (
    cov_distance,
    distance,
    entropy_projection,
    entropy_target,
    kl_cov_projection,
    mean_distance,
    project,
    project_cov,
    project_mean,
    trust_region_loss,
)

KINDS = ("kl", "w2", "frobenius")
DEVICES = ["cpu"] + (["cuda"] if torch.cuda.is_available() else [])
MEAN_BOUND, COV_BOUND = 0.05, 5e-4  # TOP-ERL box dense (reference notes Sec. 6.7)


def random_chol(gen: torch.Generator, batch: int, n: int, spread: float = 0.5) -> torch.Tensor:
    """Lower Cholesky factors of random well-conditioned covariances with log-eigenvalues in [-spread, spread]."""
    q, _ = torch.linalg.qr(torch.randn(batch, n, n, generator=gen, dtype=torch.float64))
    evals = torch.exp(spread * (2 * torch.rand(batch, n, generator=gen, dtype=torch.float64) - 1))
    return torch.linalg.cholesky((q * evals.unsqueeze(-2)) @ q.transpose(-1, -2))


def perturbed(gen: torch.Generator, chol: torch.Tensor, size: torch.Tensor) -> torch.Tensor:
    """Cholesky factor of L (I + size X)(I + size X)^T L^T for random X: a covariance near L L^T (size per element)."""
    n = chol.shape[-1]
    x = torch.randn(chol.shape, generator=gen, dtype=chol.dtype) / n**0.5
    f = chol @ (torch.eye(n, dtype=chol.dtype) + size[:, None, None] * x)
    return torch.linalg.cholesky(f @ f.transpose(-1, -2))


def instance(gen: torch.Generator, batch: int, n: int) -> tuple[torch.Tensor, ...]:
    """(mean, chol, old_mean, old_chol) in float64: even rows move far (both bounds active), odd rows very little."""
    old_chol = random_chol(gen, batch, n)
    size = torch.where(torch.arange(batch) % 2 == 0, 0.5, 1e-3).to(torch.float64)
    chol = perturbed(gen, old_chol, size)
    old_mean = torch.randn(batch, n, generator=gen, dtype=torch.float64)
    step = torch.randn(batch, n, generator=gen, dtype=torch.float64)
    mean = old_mean + size[:, None] * 2 * (old_chol @ step.unsqueeze(-1)).squeeze(-1)
    return mean, chol, old_mean, old_chol


def cov_np(chol: torch.Tensor) -> np.ndarray:
    c = chol.detach().cpu().double().numpy()
    return c @ np.swapaxes(c, -1, -2)


def kl_np(mu: np.ndarray, cov: np.ndarray, mu_o: np.ndarray, cov_o: np.ndarray) -> tuple[float, float]:
    """(mean part, covariance part) of KL(N(mu, cov) || N(mu_o, cov_o)) with inverses and slogdet."""
    prec_o = np.linalg.inv(cov_o)
    d = mu - mu_o
    cov_part = 0.5 * (np.trace(prec_o @ cov) - len(mu) + np.linalg.slogdet(cov_o)[1] - np.linalg.slogdet(cov)[1])
    return 0.5 * d @ prec_o @ d, cov_part


# --- measures ----------------------------------------------------------------------------------------------------


def test_measures_match_numpy_and_scipy(generator: torch.Generator) -> None:
    mean, chol, old_mean, old_chol = instance(generator, 6, 4)
    km, kc = kl_parts(mean, chol, old_mean, old_chol)
    wm, wc = w2_parts(mean, chol, old_mean, old_chol)
    wsm, wsc = w2_parts(mean, chol, old_mean, old_chol, scale_prec=True)
    fro, ent = frobenius_sq(chol, old_chol), entropy(chol)
    for b in range(6):
        mu, mu_o, cov, cov_o = mean[b].numpy(), old_mean[b].numpy(), cov_np(chol[b]), cov_np(old_chol[b])
        np.testing.assert_allclose([km[b], kc[b]], kl_np(mu, cov, mu_o, cov_o), rtol=1e-9, atol=1e-14)
        root_o = sla.sqrtm(cov_o).real
        w2_cov = np.trace(cov + cov_o - 2 * sla.sqrtm(root_o @ cov @ root_o).real)
        np.testing.assert_allclose([wm[b], wc[b]], [np.sum((mu - mu_o) ** 2), w2_cov], rtol=1e-8)
        white = np.linalg.inv(root_o)  # the W2 distance of both distributions whitened by q
        a = white @ cov @ white
        scaled = np.trace(a + np.eye(4) - 2 * sla.sqrtm(a).real)
        np.testing.assert_allclose([wsm[b], wsc[b]], [(mu - mu_o) @ np.linalg.inv(cov_o) @ (mu - mu_o), scaled],
                                   rtol=1e-8)
        np.testing.assert_allclose(fro[b], np.sum((cov - cov_o) ** 2), rtol=1e-12)
        np.testing.assert_allclose(ent[b], stats.multivariate_normal(mu, cov).entropy(), rtol=1e-12)


def test_kl_matches_monte_carlo(generator: torch.Generator) -> None:
    mean, chol, old_mean, old_chol = (x[:1] for x in instance(generator, 2, 3))
    km, kc = kl_parts(mean, chol, old_mean, old_chol)
    p = stats.multivariate_normal(mean[0].numpy(), cov_np(chol[0]))
    q = stats.multivariate_normal(old_mean[0].numpy(), cov_np(old_chol[0]))
    x = p.rvs(200_000, random_state=np.random.default_rng(0))
    log_ratio = p.logpdf(x) - q.logpdf(x)
    stderr = log_ratio.std() / np.sqrt(len(x))
    assert abs(log_ratio.mean() - float(km + kc)) < 4 * stderr


def test_commuting_w2_equals_exact_w2_when_covariances_commute(generator: torch.Generator) -> None:
    q, _ = torch.linalg.qr(torch.randn(3, 4, 4, generator=generator, dtype=torch.float64))
    covs = [(q * torch.rand(3, 1, 4, generator=generator, dtype=torch.float64).add(0.2)) @ q.mT for _ in range(2)]
    chol, old_chol = (torch.linalg.cholesky(c) for c in covs)
    zero = torch.zeros(3, 4, dtype=torch.float64)
    for scale_prec in (False, True):
        exact = w2_parts(zero, chol, zero, old_chol, scale_prec=scale_prec)[1]
        approx = w2_commuting_cov(psd_sqrt(covs[0]), psd_sqrt(covs[1]), scale_prec=scale_prec)
        torch.testing.assert_close(approx, exact, rtol=1e-10, atol=1e-12)
    # and they differ when the covariances do not commute (the approximation is not the exact distance)
    chol2 = random_chol(generator, 3, 4)
    exact = w2_parts(zero, chol2, zero, old_chol, scale_prec=True)[1]
    assert not torch.allclose(cov_distance("w2", chol2, old_chol), exact, rtol=1e-3)


def test_psd_sqrt_matches_scipy_and_differentiates_at_repeated_eigenvalues(generator: torch.Generator) -> None:
    cov = cov_np(random_chol(generator, 2, 4))
    np.testing.assert_allclose(psd_sqrt(torch.from_numpy(cov)).numpy(), [sla.sqrtm(c).real for c in cov], rtol=1e-10)
    isotropic = 0.7 * torch.eye(3, dtype=torch.float64)  # eigh's own backward divides by eigenvalue gaps of 0 here
    for x in (torch.from_numpy(cov), isotropic):
        assert torch.autograd.gradcheck(psd_sqrt, (x.clone().requires_grad_(),))


# --- projections -------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("device", DEVICES)
@pytest.mark.parametrize("dtype", [torch.float64, torch.float32])
@pytest.mark.parametrize("kind", KINDS)
def test_projection_meets_bounds_and_is_identity_inside(generator: torch.Generator, kind: str,
                                                        dtype: torch.dtype, device: str) -> None:
    for n in (3, 20):
        args = [x.to(dtype=dtype, device=device) for x in instance(generator, 8, n)]
        mean, chol, old_mean, old_chol = args
        proj_mean, proj_chol = project(kind, *args, MEAN_BOUND, COV_BOUND)
        # measured in float64, so float32 is judged by its output, not by float32 arithmetic in the check
        d64 = [x.double() for x in (proj_mean, proj_chol, old_mean, old_chol)]
        d_mean, d_cov = distance(kind, *d64)
        in_mean, in_cov = distance(kind, *[x.double() for x in args])
        rtol = 1e-6 if dtype == torch.float64 else 1e-3
        for d, d_in, bound, out, inp in ((d_mean, in_mean, MEAN_BOUND, proj_mean, mean),
                                         (d_cov, in_cov, COV_BOUND, proj_chol, chol)):
            active = d_in > bound
            assert active.any() and (~active).any()
            torch.testing.assert_close(d[active], torch.full_like(d[active], bound), rtol=rtol, atol=0)
            assert torch.equal(out[~active], inp[~active])
        assert torch.equal(proj_chol, proj_chol.tril()) and bool((proj_chol.diagonal(dim1=-2, dim2=-1) > 0).all())


@pytest.mark.parametrize("kind", KINDS)
def test_projection_handles_far_and_degenerate_updates(generator: torch.Generator, kind: str) -> None:
    """Covariances scaled by 1e-3 .. 1e3, an isotropic pair, and a rank-one-like change: on the bound."""
    n = 5
    old_chol = random_chol(generator, 4, n)
    factors = torch.tensor([1e-3, 1.0, 1e3, 1.0], dtype=torch.float64)[:, None, None] ** 0.5
    chol = old_chol * factors
    chol[1] = 2.0 * torch.eye(n, dtype=torch.float64)
    old_chol[1] = torch.eye(n, dtype=torch.float64)
    spike = torch.eye(n, dtype=torch.float64) + 30 * torch.outer(*(2 * [torch.ones(n, dtype=torch.float64)])) / n
    chol[3] = torch.linalg.cholesky(old_chol[3] @ spike @ old_chol[3].T)
    d = cov_distance(kind, project_cov(kind, chol, old_chol, COV_BOUND), old_chol)
    torch.testing.assert_close(d, torch.full_like(d, COV_BOUND), rtol=1e-6, atol=0)


def _tril_from(params: np.ndarray, n: int) -> np.ndarray:
    chol = np.zeros((n, n))
    chol[np.tril_indices(n)] = params
    return chol


def _sym_from(params: np.ndarray, n: int) -> np.ndarray:
    x = _tril_from(params, n)
    return x + np.tril(x, -1).T


def _scipy_minimise(objective, constraint, x0: np.ndarray) -> np.ndarray:
    """argmin objective(x) s.t. constraint(x) >= 0, by SLSQP to tight tolerances. SLSQP's line search can stall
    next to the optimum at this ftol (it did with two BLAS threads), so a stalled run is polished by trust-constr
    from where it stopped."""
    res = optimize.minimize(objective, x0, method="SLSQP", constraints=[{"type": "ineq", "fun": constraint}],
                            options={"ftol": 1e-12, "maxiter": 1000})
    if not res.success:
        res = optimize.minimize(objective, res.x, method="trust-constr",
                                constraints=[optimize.NonlinearConstraint(constraint, 0.0, np.inf)],
                                options={"xtol": 1e-14, "gtol": 1e-12, "maxiter": 5000})
        assert res.status in (1, 2) and constraint(res.x) >= -1e-12, res.message
    return res.x


@pytest.mark.parametrize("n", [2, 3])
def test_kl_projection_agrees_with_scipy(generator: torch.Generator, n: int) -> None:
    """min KL(S~ || S) s.t. KL_cov(S~ || S_o) <= eps, solved by SLSQP over the Cholesky entries of S~."""
    _, chol, _, old_chol = instance(generator, 4, n)
    ours = cov_np(kl_cov_projection(chol, old_chol, COV_BOUND))
    for b in range(0, 4, 2):  # the active rows
        cov, cov_o = cov_np(chol[b]), cov_np(old_chol[b])
        zero = np.zeros(n)

        def cov_of(p: np.ndarray) -> np.ndarray:
            c = _tril_from(p, n)
            return c @ c.T

        x = _scipy_minimise(lambda p, cov=cov: kl_np(zero, cov_of(p), zero, cov)[1],
                            lambda p, cov_o=cov_o: COV_BOUND - kl_np(zero, cov_of(p), zero, cov_o)[1],
                            old_chol[b].numpy()[np.tril_indices(n)])
        np.testing.assert_allclose(ours[b], cov_of(x), rtol=1e-4, atol=1e-6)
        # and ours is at least as good: its objective is not above the scipy optimum (beyond tolerance)
        assert kl_np(zero, ours[b], zero, cov)[1] <= kl_np(zero, cov_of(x), zero, cov)[1] * (1 + 1e-6)


@pytest.mark.parametrize("n", [2, 3])
@pytest.mark.parametrize("kind", ["w2", "frobenius"])
def test_closed_form_cov_projections_agree_with_scipy(generator: torch.Generator, kind: str, n: int) -> None:
    """Frobenius: min ||S~ - S||_F^2 s.t. ||S~ - S_o||_F^2 <= eps over symmetric S~; W2 (scaled, commuting): the
    same over symmetric square roots R~ with the norm ||R_o^-1 (.)||_F."""
    _, chol, _, old_chol = instance(generator, 4, n)
    ours = cov_np(project_cov(kind, chol, old_chol, COV_BOUND))
    for b in range(0, 4, 2):
        cov, cov_o = cov_np(chol[b]), cov_np(old_chol[b])
        if kind == "frobenius":
            target, centre, metric = cov, cov_o, np.eye(n)
        else:
            target, centre = sla.sqrtm(cov).real, sla.sqrtm(cov_o).real
            metric = np.linalg.inv(centre)
        x = _scipy_minimise(lambda p, t=target, w=metric: np.sum((w @ (_sym_from(p, n) - t)) ** 2),
                            lambda p, c=centre, w=metric: COV_BOUND - np.sum((w @ (_sym_from(p, n) - c)) ** 2),
                            centre[np.tril_indices(n)])
        expected = _sym_from(x, n) if kind == "frobenius" else _sym_from(x, n) @ _sym_from(x, n)
        np.testing.assert_allclose(ours[b], expected, rtol=1e-5, atol=1e-7)


@pytest.mark.parametrize(("kind", "scale_prec"), [("kl", True), ("w2", True), ("w2", False), ("frobenius", False)])
def test_mean_projection_agrees_with_scipy(generator: torch.Generator, kind: str, scale_prec: bool) -> None:
    mean, _, old_mean, old_chol = instance(generator, 2, 3)
    ours = project_mean(kind, mean, old_mean, old_chol, MEAN_BOUND, scale_prec=scale_prec)[0].numpy()
    cov_o = cov_np(old_chol[0])
    weight = np.linalg.inv(cov_o) if kind == "kl" or scale_prec else np.eye(3)
    half = 0.5 if kind == "kl" else 1.0

    def dist(x: np.ndarray, y: np.ndarray) -> float:
        return half * (x - y) @ weight @ (x - y)

    mu, mu_o = mean[0].numpy(), old_mean[0].numpy()
    x = _scipy_minimise(lambda p: dist(p, mu), lambda p: MEAN_BOUND - dist(p, mu_o), mu_o)
    np.testing.assert_allclose(ours, x, rtol=1e-6, atol=1e-8)


@pytest.mark.parametrize("kind", KINDS)
def test_gradcheck_through_projection(generator: torch.Generator, kind: str) -> None:
    """Finite differences vs autograd (incl. the KL layer's implicit backward), w.r.t. new and old parameters, with
    active and inactive rows in the batch; factors enter as free lower-triangular entries, as from a network."""
    mean, chol, old_mean, old_chol = instance(generator, 4, 3)

    def f(m, c, om, oc):
        return torch.cat([x.flatten() for x in project(kind, m, c.tril(), om, oc.tril(), MEAN_BOUND, COV_BOUND)])

    inputs = tuple(x.clone().requires_grad_() for x in (mean, chol, old_mean, old_chol))
    assert torch.autograd.gradcheck(f, inputs, eps=1e-6, atol=1e-6, rtol=1e-4)


def test_kl_gradcheck_at_isotropic_covariances() -> None:
    """Repeated eigenvalues everywhere (the policy's isotropic initialisation): the implicit backward stays exact."""
    eye = torch.eye(3, dtype=torch.float64)
    inputs = ((1.5 * eye).requires_grad_(), eye.clone().requires_grad_())
    assert torch.autograd.gradcheck(lambda c, oc: kl_cov_projection(c.tril(), oc.tril(), COV_BOUND), inputs)


@pytest.mark.parametrize("kind", KINDS)
def test_batch_of_one_equals_row_in_batch(generator: torch.Generator, kind: str) -> None:
    args = instance(generator, 6, 4)
    batched = project(kind, *args, MEAN_BOUND, COV_BOUND)
    for b in range(6):
        single = project(kind, *(x[b:b + 1] for x in args), MEAN_BOUND, COV_BOUND)
        unbatched = project(kind, *(x[b] for x in args), MEAN_BOUND, COV_BOUND)  # no batch dimension at all
        for s, u, full in zip(single, unbatched, batched):
            torch.testing.assert_close(s[0], full[b], rtol=1e-12, atol=1e-14)
            torch.testing.assert_close(u, full[b], rtol=1e-12, atol=1e-14)


def test_bad_input_raises_value_error(generator: torch.Generator) -> None:
    mean, chol, old_mean, old_chol = instance(generator, 2, 3)
    cases = [
        (dict(kind="kl2"), "kind"),
        (dict(mean_bound=0.0), "mean_bound"),
        (dict(cov_bound=-1e-3), "cov_bound"),
        (dict(cov_bound=float("nan")), "cov_bound"),
        (dict(old_mean=old_mean[:1]), "old_mean"),
        (dict(old_chol=old_chol[..., :2, :2]), "old_chol"),
        (dict(chol=chol[:1]), "chol"),
        (dict(old_mean=old_mean.float()), "old_mean"),
    ]
    base = dict(kind="kl", mean=mean, chol=chol, old_mean=old_mean, old_chol=old_chol, mean_bound=MEAN_BOUND,
                cov_bound=COV_BOUND)
    for change, name in cases:
        with pytest.raises(ValueError, match=name):
            project(**{**base, **change})
    with pytest.raises(ValueError, match="chol"):
        kl_cov_projection(chol[..., :2], old_chol[..., :2], COV_BOUND)


# --- trust-region loss and entropy control -----------------------------------------------------------------------


def test_trust_region_loss_is_the_kl_to_the_fixed_projection(generator: torch.Generator) -> None:
    mean, chol, old_mean, old_chol = instance(generator, 4, 3)
    mean.requires_grad_(), chol.requires_grad_()
    proj_mean, proj_chol = project("kl", mean, chol, old_mean, old_chol, MEAN_BOUND, COV_BOUND)
    loss = trust_region_loss("kl", mean, chol, proj_mean, proj_chol, coeff=2.0)
    parts = [kl_np(mean[b].detach().numpy(), cov_np(chol[b]), proj_mean[b].detach().numpy(), cov_np(proj_chol[b]))
             for b in range(4)]
    np.testing.assert_allclose(loss.item(), 2.0 * np.mean([sum(p) for p in parts]), rtol=1e-10)
    mean_only = trust_region_loss("kl", mean, chol, proj_mean, proj_chol, mean_only=True)
    np.testing.assert_allclose(mean_only.item(), np.mean([p[0] for p in parts]), rtol=1e-10)
    # the projection is held fixed: the gradient is that of the KL in its first argument only, and it vanishes on
    # the rows inside both bounds (odd rows, projection = input), to round-off (MKL on an AMD EPYC leaves 1e-16
    # where the Xeon gave exact zeros), against gradients of order 1e-2 on the projected rows
    grad_mean, grad_chol = torch.autograd.grad(loss, (mean, chol))
    for grad in (grad_mean, grad_chol.tril()):
        assert grad[1::2].abs().max() <= 1e-12 * grad[::2].abs().max()
    assert grad_mean[::2].abs().min() > 0


def test_entropy_schedule_and_projection(generator: torch.Generator) -> None:
    assert entropy_target(0, 100, 5.0, -1.0) == 5.0
    assert entropy_target(100, 100, 5.0, -1.0) == -1.0
    assert entropy_target(25, 100, 5.0, -1.0) == pytest.approx(3.5)
    assert entropy_target(0, 100, 5.0, -1.0, schedule="exp", temperature=0.5) == 5.0
    assert entropy_target(10, 100, 5.0, -1.0, schedule="exp", temperature=0.5) == pytest.approx(-1.0 + 6.0 * 0.5)
    for bad in (dict(step=101), dict(step=-1), dict(schedule="cosine"), dict(schedule="exp", temperature=0.0)):
        with pytest.raises(ValueError):
            entropy_target(**{**dict(step=1, total_steps=100, initial=5.0, final=-1.0), **bad})

    chol = random_chol(generator, 3, 4)
    cov = cov_np(chol)
    h = np.array([stats.multivariate_normal(np.zeros(4), c).entropy() for c in cov])
    target = torch.tensor([h[0] + 0.3, h[1] - 0.3, h[2] + 2.0], dtype=torch.float64)
    raised = entropy_projection(chol, target)
    h_raised = [stats.multivariate_normal(np.zeros(4), c).entropy() for c in cov_np(raised)]
    np.testing.assert_allclose(h_raised, [target[0], h[1], target[2]], rtol=1e-12)
    assert torch.equal(raised[1], chol[1])
    corr = [np.diag(d ** -0.5) @ c @ np.diag(d ** -0.5) for c in cov_np(raised) for d in [np.diag(c)]]
    np.testing.assert_allclose(corr, [np.diag(d ** -0.5) @ c @ np.diag(d ** -0.5) for c in cov for d in [np.diag(c)]],
                               rtol=1e-12)
    h_eq = [stats.multivariate_normal(np.zeros(4), c).entropy()
            for c in cov_np(entropy_projection(chol, target, equality=True))]
    np.testing.assert_allclose(h_eq, target.numpy(), rtol=1e-12)


def test_mean_distance_kinds(generator: torch.Generator) -> None:
    """The KL mean measure is half the Mahalanobis one of W2/Frobenius; without scale_prec it is Euclidean."""
    mean, _, old_mean, old_chol = instance(generator, 2, 3)
    maha = mean_distance("w2", mean, old_mean, old_chol)
    torch.testing.assert_close(mean_distance("kl", mean, old_mean, old_chol), 0.5 * maha)
    torch.testing.assert_close(mean_distance("frobenius", mean, old_mean, old_chol), maha)
    torch.testing.assert_close(mean_distance("w2", mean, old_mean, old_chol, scale_prec=False),
                               ((mean - old_mean) ** 2).sum(-1))


def test_lower_layers_do_not_import_rl() -> None:
    """mpil.mp, mpil.data and mpil.envs stay usable without the RL package (no import of mpil.rl, at any depth)."""
    root = Path(__file__).resolve().parents[1] / "mpil"
    for package in ("mp", "data", "envs"):
        for source in (root / package).rglob("*.py"):
            for node in ast.walk(ast.parse(source.read_text())):
                if isinstance(node, ast.Import):
                    names = [a.name for a in node.names]
                elif isinstance(node, ast.ImportFrom) and node.module:  # `from mpil import rl` names mpil.rl too
                    names = [node.module] + [f"{node.module}.{a.name}" for a in node.names]
                else:
                    continue
                assert not any(n == "mpil.rl" or n.startswith("mpil.rl.") for n in names), source
