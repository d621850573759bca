"""Trajectory distributions against Monte-Carlo estimates and scipy densities; the pairwise-time NLL."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from scipy.stats import multivariate_normal

from mpil.mp import ProDMP, ProMP, random_time_pairs

N_MC = 200_000


def _gaussian(p: int, gen: torch.Generator, scale: float = 1.0) -> tuple[torch.Tensor, torch.Tensor]:
    mean = torch.randn(p, generator=gen, dtype=torch.float64)
    a = torch.randn(p, p, generator=gen, dtype=torch.float64) * scale / math.sqrt(p)
    chol = torch.linalg.cholesky(a @ a.T + 0.05 * torch.eye(p, dtype=torch.float64))
    return mean, chol


def _mps():
    return [
        ProDMP(2, 6, tau=2.0, alpha=25.0, alpha_phase=2.0, duration=2.0, auto_scale_basis=True,
               init_pos_in_params=True, relative_goal=True),
        ProDMP(2, 6, tau=2.0, alpha=25.0, alpha_phase=2.0, duration=2.0, auto_scale_basis=True),
        ProMP(2, 6, tau=2.0),
    ]


def _ic(mp) -> dict:
    if isinstance(mp, ProDMP) and not mp.init_pos_in_params:
        return dict(init_time=0.3, init_pos=torch.tensor([0.5, -1.0], dtype=torch.float64),
                    init_vel=torch.tensor([1.0, 0.0], dtype=torch.float64))
    return {}


@pytest.mark.parametrize("mp", _mps(), ids=["prodmp-initpos-relgoal", "prodmp", "promp"])
def test_cov_std_and_pairs_match_monte_carlo(mp, generator):
    mean, chol = _gaussian(mp.num_params, generator)
    times = torch.linspace(0.3, 2.0, 12, dtype=torch.float64)
    ic = _ic(mp)
    samples = mp.sample(mean, chol, times, N_MC, generator=generator, **ic)
    pos = samples.pos.reshape(N_MC, -1)  # time-major (T*D)
    mc_cov = torch.cov(pos.T)
    cov = mp.cov(chol, times, **ic).reshape(24, 24)
    tol = 0.02 * cov.diagonal().max()
    assert (cov - mc_cov).abs().max() < tol
    atol = 0.02 * cov.diagonal().max().sqrt()
    assert torch.allclose(mp.trajectory(mean, times, **ic).pos.flatten(), pos.mean(0), atol=atol)
    std = mp.std(chol, times, **ic)
    assert torch.allclose(std**2, cov.diagonal().reshape(12, 2), rtol=1e-10, atol=1e-14)
    vel_cov = mp.cov(chol, times, velocity=True, **ic).reshape(24, 24)
    mc_vel = torch.cov(samples.vel.reshape(N_MC, -1).T)
    assert (vel_cov - mc_vel).abs().max() < 0.02 * vel_cov.diagonal().max()
    pairs = torch.tensor([[0, 5], [3, 11], [7, 8]])
    pm, pc = mp.pair_marginals(mean, chol, times, pairs, jitter=0.0, min_var=0.0, **ic)
    for k, (a, b) in enumerate(pairs.tolist()):
        idx = [2 * a, 2 * a + 1, 2 * b, 2 * b + 1]
        assert (pc[k] - mc_cov[idx][:, idx]).abs().max() < tol
        assert torch.allclose(pm[k], pos[:, idx].mean(0), atol=0.02 * cov.diagonal().max().sqrt())
    steps_mean, steps_cov = mp.step_marginals(mean, chol, times, **ic)
    assert torch.allclose(steps_cov[4], cov[8:10, 8:10], atol=1e-12)


@pytest.mark.parametrize("mp", _mps()[1:], ids=["prodmp", "promp"])
def test_log_prob_matches_scipy(mp, generator):
    mean, chol = _gaussian(mp.num_params, generator)
    times = torch.linspace(0.4, 2.0, 7, dtype=torch.float64)
    ic = _ic(mp)
    traj = mp.sample(mean, chol, times, 3, generator=generator, **ic).pos
    got = mp.log_prob(traj, mean, chol, times, jitter=0.0, min_var=1e-6, **ic)
    m = mp.trajectory(mean, times, **ic).pos.flatten().numpy()
    c = mp.cov(chol, times, **ic).reshape(14, 14).numpy() + 1e-6 * np.eye(14)
    ref = multivariate_normal(m, c).logpdf(traj.reshape(3, -1).numpy())
    assert np.allclose(got.numpy(), ref, rtol=1e-9)


def test_pairwise_nll_is_mean_of_pair_log_densities(generator):
    mp = ProDMP(2, 6, tau=2.0, alpha=25.0, alpha_phase=2.0, duration=2.0, auto_scale_basis=True,
                init_pos_in_params=True)
    mean, chol = _gaussian(mp.num_params, generator)
    times = torch.linspace(0, 2, 30, dtype=torch.float64)
    traj = mp.sample(mean, chol, times, 2, generator=generator).pos  # (2, T, D)
    pairs = random_time_pairs(30, 6, generator=generator)
    assert pairs.shape == (15, 2) and (pairs[:, 0] < pairs[:, 1]).all()
    nll = mp.pairwise_nll(traj, mean, chol, times, pairs, jitter=0.0, min_var=0.0)
    cov = mp.cov(chol, times).reshape(60, 60).numpy()
    m = mp.trajectory(mean, times).pos.flatten().numpy()
    for n in range(2):
        y = traj[n].flatten().numpy()
        ref = []
        for a, b in pairs.tolist():
            idx = [2 * a, 2 * a + 1, 2 * b, 2 * b + 1]
            ref.append(multivariate_normal(m[idx], cov[np.ix_(idx, idx)]).logpdf(y[idx]))
        assert np.isclose(nll[n].item(), -np.mean(ref), rtol=1e-9)


def test_jitter_is_per_element_not_per_batch(generator):
    mp = ProDMP(1, 5, tau=1.0, alpha=25.0, alpha_phase=2.0, auto_scale_basis=True, init_pos_in_params=True)
    mean, chol = _gaussian(mp.num_params, generator)
    times = torch.linspace(0, 1, 20, dtype=torch.float64)
    traj = mp.sample(mean, chol, times, 1, generator=generator).pos[0]
    pairs = random_time_pairs(20, 5, generator=generator)
    alone = mp.pairwise_nll(traj, mean, chol, times, pairs)
    other_chol = chol * 100  # a much wider neighbour in the same batch must not change the value
    batch = mp.pairwise_nll(torch.stack([traj, traj]), torch.stack([mean, mean]), torch.stack([chol, other_chol]),
                            times, pairs)
    assert torch.allclose(batch[0], alone, rtol=1e-12)
