"""Ridge fits from demonstrations, Gaussian fits from many demos, and float64 gradchecks."""

from __future__ import annotations

import torch
from torch.autograd import gradcheck

from mpil.mp import ProDMP, ProMP, validation


def test_ridge_recovers_generated_parameters(generator):
    mp = ProDMP(2, 10, tau=3.0, alpha=25.0, alpha_phase=2.0, duration=3.0, auto_scale_basis=True)
    true = torch.randn(5, mp.num_params, generator=generator, dtype=torch.float64)
    y_b = torch.randn(5, 2, generator=generator, dtype=torch.float64)
    v_b = torch.randn(5, 2, generator=generator, dtype=torch.float64)
    times = torch.linspace(0, 3, 301, dtype=torch.float64)
    demo = mp.trajectory(true, times, init_pos=y_b, init_vel=v_b)
    fitted = mp.fit(times, demo.pos, init_vel=v_b, ridge=1e-12)
    assert torch.allclose(fitted, true, atol=1e-5 * true.abs().max())
    # with the initial velocity estimated from the demo's own samples the trajectory is still reproduced
    refit = mp.trajectory(mp.fit(times, demo.pos, ridge=1e-10), times, init_pos=y_b, init_vel=v_b).pos
    assert (refit - demo.pos).abs().max() < 1e-2 * demo.pos.abs().max()


def test_fit_uses_each_demos_own_nonuniform_time_stamps(generator):
    mp = ProDMP(1, 8, tau=2.0, alpha=25.0, alpha_phase=3.0, duration=2.0, auto_scale_basis=True,
                init_pos_in_params=True)
    true = torch.randn(3, mp.num_params, generator=generator, dtype=torch.float64)
    # three demos with different, non-uniform time stamps (sorted random), all starting at rest at t = 0
    times = torch.rand(3, 120, generator=generator, dtype=torch.float64).sort(-1).values * 2.0
    times[:, 0] = 0.0
    demo = mp.trajectory(true, times).pos
    fitted = mp.fit(times, demo, init_vel=torch.zeros(3, 1, dtype=torch.float64), ridge=1e-12)
    assert torch.allclose(fitted, true, atol=1e-5 * true.abs().max())


def test_fit_gaussian_recovers_parameter_distribution(generator):
    mp = ProMP(2, 6, tau=1.0)
    mean = torch.randn(12, generator=generator, dtype=torch.float64)
    a = torch.randn(12, 12, generator=generator, dtype=torch.float64) * 0.3
    chol = torch.linalg.cholesky(a @ a.T + 0.01 * torch.eye(12, dtype=torch.float64))
    times = torch.linspace(0, 1, 100, dtype=torch.float64)
    demos = mp.sample(mean, chol, times, 20_000, generator=generator).pos
    fit_mean, fit_chol = mp.fit_gaussian(times, demos, ridge=1e-12, cov_reg=0.0)
    cov = chol @ chol.T
    n = demos.shape[0]
    # five standard errors of the Monte-Carlo mean and covariance estimates
    assert ((fit_mean - mean).abs() < 5 * (cov.diagonal() / n).sqrt()).all()
    var = cov.diagonal()
    assert ((fit_chol @ fit_chol.T - cov).abs() < 5 * ((var[:, None] * var + cov**2) / n).sqrt()).all()


def test_gradcheck_params_chol_and_initial_conditions():
    mp = ProDMP(2, 4, tau=1.0, alpha=25.0, alpha_phase=2.0, auto_scale_basis=True)
    times = torch.linspace(0.2, 1.0, 6, dtype=torch.float64)
    gen = torch.Generator().manual_seed(0)
    params = torch.randn(3, mp.num_params, dtype=torch.float64, generator=gen, requires_grad=True)
    y_b = torch.randn(3, 2, dtype=torch.float64, generator=gen, requires_grad=True)
    v_b = torch.randn(3, 2, dtype=torch.float64, generator=gen, requires_grad=True)
    t_b = torch.tensor([0.1, 0.15, 0.2], dtype=torch.float64, requires_grad=True)

    def traj(p, y, v, t):
        out = mp.trajectory(p, times, init_time=t, init_pos=y, init_vel=v)
        return out.pos, out.vel

    with validation(False):  # the finite differences move t_b = 0.2 past times[0] = 0.2 by eps
        assert gradcheck(traj, (params, y_b, v_b, t_b))
    a = torch.randn(mp.num_params, mp.num_params, dtype=torch.float64, generator=gen)
    chol = torch.linalg.cholesky(a @ a.T + torch.eye(mp.num_params, dtype=torch.float64)).requires_grad_()
    target = torch.randn(6, 2, dtype=torch.float64, generator=gen)
    pairs = torch.tensor([[0, 3], [1, 5], [2, 4]])

    def nll(mean, chol, y):
        return mp.pairwise_nll(target, mean, chol, times, pairs, init_pos=y)

    assert gradcheck(nll, (params[0].detach().requires_grad_(), chol, y_b[0].detach().requires_grad_()))
    assert gradcheck(lambda c: mp.std(c, times, init_pos=y_b[0].detach()), (chol,))
