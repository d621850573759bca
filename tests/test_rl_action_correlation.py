"""Fig. 4.7's quantity: the correlation of the executed joint targets over time x DoF, checked against a
Monte-Carlo estimate from trajectories of sampled parameters."""

from __future__ import annotations

import numpy as np
import torch

from mpil.models import MPSpec, make_prodmp
from mpil.rl.evaluate import action_correlation, correlation, cross_dof_correlation


def _mp_and_chol(full: bool):
    spec = MPSpec(num_dof=3, num_basis=4, tau=2.0, init="given", weights_scale=0.3, goal_scale=0.3,
                  relative_goal=True)
    mp = make_prodmp(spec, duration=2.0).double()
    g = torch.Generator().manual_seed(0)
    p = mp.num_params
    a = torch.randn(p, p, generator=g, dtype=torch.float64)
    cov = a @ a.T / p + 0.1 * torch.eye(p, dtype=torch.float64)
    if not full:  # no correlation between the DoFs' parameters: zero every entry of two different DoFs
        dof = torch.empty(p, dtype=torch.long)
        for d, index in enumerate(mp.dof_index):
            dof[index] = d
        cov = cov * (dof[:, None] == dof[None, :])
    return mp, torch.linalg.cholesky(cov), cov


def test_action_correlation_matches_sampled_trajectories():
    mp, chol, _ = _mp_and_chol(full=True)
    times = torch.linspace(0.1, 2.0, 8, dtype=torch.float64)
    analytic = action_correlation(mp, chol, times)
    g = torch.Generator().manual_seed(1)
    params = torch.randn(200_000, mp.num_params, generator=g, dtype=torch.float64) @ chol.T + 0.3
    start = torch.tensor([0.2, -0.4, 1.0], dtype=torch.float64)
    traj = mp.trajectory(params, times, init_pos=start.expand(len(params), 3),
                         init_vel=torch.zeros(len(params), 3, dtype=torch.float64)).pos  # (N, T, D)
    samples = traj.permute(0, 2, 1).reshape(len(params), -1).numpy()  # DoF-major
    sampled = correlation(np.cov(samples, rowvar=False))
    assert analytic.shape == (24, 24)
    np.testing.assert_allclose(analytic, sampled, atol=0.01)
    assert cross_dof_correlation(analytic, 3) > 0.02  # (independent DoFs: 0, the next test)


def test_independent_dofs_have_no_cross_dof_correlation():
    mp, chol, cov = _mp_and_chol(full=False)
    corr = action_correlation(mp, chol, torch.linspace(0.1, 2.0, 8, dtype=torch.float64))
    assert cross_dof_correlation(corr, 3) < 1e-12
    assert np.abs(corr[:8, :8]).min() > 0  # within a DoF the basis still correlates the times
