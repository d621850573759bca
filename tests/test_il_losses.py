"""IL losses: the known-answer test of Fig. 3.5 and checks of each NLL against scipy."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from scipy import stats

from mpil.models import losses
from mpil.mp import ProDMP
from mpil.models.nets import num_tril, tril_from_vector

DT = torch.float64


def _correlated_dataset(n: int = 800, num_times: int = 31):
    """Trajectories from a known Gaussian over ProDMP parameters with one strong long-range correlation.

    A single random factor drives an early bump of DoF 1 (weights 1-3) and a late bump of DoF 2 (weights
    6-8), so y_1 early and y_2 late are almost perfectly correlated, across time and DoF, while the per-step
    variances alone say nothing about it (the two bumps barely overlap in time).
    """
    g = torch.Generator().manual_seed(0)
    mp = ProDMP(2, 10, tau=1.0, alpha=25.0, alpha_phase=3.0, auto_scale_basis=True).to(DT)
    k = mp.num_basis + 1
    w = torch.zeros(mp.num_params, dtype=DT)
    w[1:4] = torch.tensor([1.0, 1.5, 1.0])
    w[k + 6:k + 9] = torch.tensor([1.0, -1.5, 1.0])
    mean = 0.5 * torch.randn(mp.num_params, generator=g, dtype=DT)
    chol = torch.linalg.cholesky(torch.outer(w, w) + 0.05**2 * torch.eye(mp.num_params, dtype=DT))
    times = torch.linspace(0, 1, num_times, dtype=DT)
    y0 = torch.zeros(2, dtype=DT)
    theta = mean + torch.randn(n, mp.num_params, generator=g, dtype=DT) @ chol.T
    trajs = mp.trajectory(theta, times, init_pos=y0).pos + 0.01 * torch.randn(n, num_times, 2, generator=g, dtype=DT)
    return mp, times, y0, trajs, chol


def _fit(mp, times, y0, trajs, loss: str, steps: int = 300):
    """Fit a free Gaussian (mean, Cholesky factor) over parameters to `trajs` by Adam on `loss`."""
    p = mp.num_params
    mean = torch.zeros(p, dtype=DT, requires_grad=True)
    raw = torch.zeros(num_tril(p), dtype=DT, requires_grad=True)
    opt = torch.optim.Adam([mean, raw], lr=0.05)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, steps)
    g = torch.Generator().manual_seed(1)
    for _ in range(steps):
        chol = tril_from_vector(raw, p, 1e-4)
        if loss == "pairwise":
            pairs = losses.draw_pairs(times.shape[0], 10, generator=g)
            value = losses.pairwise_nll(mp, trajs, mean, chol, times, pairs=pairs, noise_var=1e-4, init_pos=y0)
        else:
            value = losses.step_nll(mp, trajs, mean, chol, times, noise_var=1e-4, init_pos=y0)
        opt.zero_grad()
        value.mean().backward()
        opt.step()
        sched.step()
    return tril_from_vector(raw, p, 1e-4).detach()


def _summary(cov: torch.Tensor, true_cov: torch.Tensor) -> tuple[float, float, float]:
    """Relative Frobenius error of the (T D)^2 covariance, of the per-step std, and corr(y_1 early, y_2 late)."""
    sd, true_sd = cov.diagonal().sqrt(), true_cov.diagonal().sqrt()
    i = int(true_sd[0::2].argmax())  # peak variance of DoF 1 (time-major layout: [t0 d0, t0 d1, t1 d0, ...])
    j = int(true_sd[1::2].argmax())
    corr = cov[2 * i, 2 * j + 1] / (sd[2 * i] * sd[2 * j + 1])
    return (float((cov - true_cov).norm() / true_cov.norm()), float((sd - true_sd).norm() / true_sd.norm()),
            float(corr))


def test_pairwise_nll_recovers_temporal_correlation_single_step_does_not():
    mp, times, y0, trajs, true_chol = _correlated_dataset()
    flat = lambda c: mp.cov(c, times, init_pos=y0).reshape(times.shape[0] * 2, -1)  # noqa: E731
    true_cov = flat(true_chol)
    # the reference itself: the Monte-Carlo covariance of the data (independent of the mp covariance code)
    mc = torch.cov(trajs.reshape(trajs.shape[0], -1).T)
    mc_err, _, mc_corr = _summary(mc, true_cov)
    assert mc_corr > 0.95 and mc_err < 0.1

    pair_err, pair_sd_err, pair_corr = _summary(flat(_fit(mp, times, y0, trajs, "pairwise")), true_cov)
    step_err, step_sd_err, step_corr = _summary(flat(_fit(mp, times, y0, trajs, "step")), true_cov)
    assert pair_err < 0.1 and pair_sd_err < 0.1 and pair_corr > 0.9
    # the single-step NLL gets each step's variance right but not the correlation between steps
    assert step_sd_err < 0.1
    assert abs(step_corr) < 0.5 and step_err > 0.25


def _linear_map(mp, times, y0):
    """Trajectory offset (T, D) and the design matrix (T D, P) from mean trajectories of unit parameters.

    Built from `trajectory` only (linearity), independent of the covariance code under test.
    """
    p = mp.num_params
    base = mp.trajectory(torch.zeros(p, dtype=DT), times, init_pos=y0).pos
    cols = mp.trajectory(torch.eye(p, dtype=DT), times, init_pos=y0).pos - base
    return base, cols.reshape(p, -1).T.numpy()


@pytest.fixture
def problem():
    g = torch.Generator().manual_seed(3)
    mp = ProDMP(2, 4, tau=1.0, auto_scale_basis=True).to(DT)
    p = mp.num_params
    mean = torch.randn(p, generator=g, dtype=DT)
    a = torch.randn(p, p, generator=g, dtype=DT)
    chol = torch.linalg.cholesky(a @ a.T / p + 0.1 * torch.eye(p, dtype=DT))
    times = torch.linspace(0.05, 1, 7, dtype=DT)
    y0 = torch.tensor([0.3, -0.2], dtype=DT)
    traj = torch.randn(7, 2, generator=g, dtype=DT)
    return mp, mean, chol, times, y0, traj


def _ref_cov(mp, mean, chol, times, y0, noise_var):
    base, design = _linear_map(mp, times, y0)
    sig = (chol @ chol.T).numpy()
    m = base.numpy().reshape(-1) + design @ mean.numpy()
    c = design @ sig @ design.T
    return m, c + (noise_var + losses.JITTER * np.diag(c).mean()) * np.eye(len(m)), design, sig


def test_trajectory_nll_matches_scipy(problem):
    mp, mean, chol, times, y0, traj = problem
    m, c, _, _ = _ref_cov(mp, mean, chol, times, y0, 1e-2)
    ref = -stats.multivariate_normal(m, c).logpdf(traj.numpy().reshape(-1))
    got = losses.trajectory_nll(mp, traj, mean, chol, times, noise_var=1e-2, init_pos=y0)
    assert float(got) == pytest.approx(ref, rel=1e-9)


def test_pairwise_and_step_nll_match_scipy(problem):
    mp, mean, chol, times, y0, traj = problem
    base, design = _linear_map(mp, times, y0)
    sig = (chol @ chol.T).numpy()
    m = base.numpy().reshape(-1) + design @ mean.numpy()
    y = traj.numpy().reshape(-1)
    pairs = torch.tensor([[0, 3], [1, 6], [2, 4]])

    def block_nll(idx):  # idx: time indices; rows t*2 + d of the time-major layout
        rows = np.array([2 * t + d for t in idx for d in range(2)])
        c = design[rows] @ sig @ design[rows].T
        c = c + (1e-3 + losses.JITTER * np.diag(c).mean()) * np.eye(len(rows))
        return -stats.multivariate_normal(m[rows], c).logpdf(y[rows])

    ref_pair = np.mean([block_nll(p.tolist()) for p in pairs])
    got_pair = losses.pairwise_nll(mp, traj, mean, chol, times, pairs=pairs, noise_var=1e-3, init_pos=y0)
    assert float(got_pair) == pytest.approx(ref_pair, rel=1e-9)
    ref_step = np.mean([block_nll([t]) for t in range(7)])
    got_step = losses.step_nll(mp, traj, mean, chol, times, noise_var=1e-3, init_pos=y0)
    assert float(got_step) == pytest.approx(ref_step, rel=1e-9)


def test_diagonal_step_nll_and_mse_match_scipy():
    g = torch.Generator().manual_seed(5)
    traj, mean = torch.randn(2, 3, 6, 2, generator=g, dtype=DT)
    std = 0.1 + torch.rand(3, 6, 2, generator=g, dtype=DT)
    ref = -stats.norm(mean.numpy(), std.numpy()).logpdf(traj.numpy()).sum(-1).mean(-1)
    np.testing.assert_allclose(losses.diagonal_step_nll(traj, mean, std).numpy(), ref, rtol=1e-12)
    np.testing.assert_allclose(losses.mse(mean, traj).numpy(), ((mean - traj).numpy() ** 2).mean((-2, -1)))


def test_draw_pairs_are_distinct_after_start_and_redrawn():
    g = torch.Generator().manual_seed(0)
    first = losses.draw_pairs(301, 10, start_index=75, generator=g)
    second = losses.draw_pairs(301, 10, start_index=75, generator=g)
    assert first.shape == (45, 2) and bool((first >= 75).all()) and bool((first < 301).all())
    assert bool((first[:, 0] < first[:, 1]).all())
    assert not torch.equal(first, second)
    with pytest.raises(ValueError, match="start_index"):
        losses.draw_pairs(10, 3, start_index=10)
