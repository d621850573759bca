"""Integrated DMP (Euler, RK4) against the ODE reference and ProDMP; ProMP operators; the normalised RBFs."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from conftest import dmp_ode_reference
from mpil.mp import DMP, ExponentialPhase, LinearPhase, NormalizedRBF, ProDMP, ProMP, combine

HP = dict(tau=2.0, alpha=25.0, alpha_phase=3.0, duration=2.0, basis_width=3.0)


def test_euler_and_rk4_converge_to_scipy_at_their_order(generator):
    dmp, prodmp = DMP(2, 6, **HP), ProDMP(2, 6, **HP)
    params = torch.randn(dmp.num_params, generator=generator, dtype=torch.float64) * torch.tensor(
        ([200.0] * 6 + [1.0]) * 2, dtype=torch.float64)
    y_b = torch.tensor([0.3, -0.2], dtype=torch.float64)
    v_b = torch.tensor([1.0, 0.5], dtype=torch.float64)
    times = torch.linspace(0, 2, 41, dtype=torch.float64)
    ref, _ = dmp_ode_reference(dmp, params, 0.0, y_b, v_b, times)
    errors = {}
    for method in ("euler", "rk4"):
        errors[method] = []
        for substeps in (2, 4, 8, 16):
            pos = dmp.trajectory(params, times, init_pos=y_b, init_vel=v_b, method=method, substeps=substeps).pos
            errors[method].append(np.abs(pos.numpy() - ref).max())
    euler, rk4 = np.array(errors["euler"]), np.array(errors["rk4"])
    assert np.all(np.diff(euler) < 0) and np.all(np.diff(rk4) < 0)
    orders_e = np.log2(euler[:-1] / euler[1:])
    orders_r = np.log2(rk4[:-1] / rk4[1:])
    assert np.all(orders_e > 0.8) and np.all(orders_e < 1.3)
    assert np.all(orders_r > 3.5)
    assert rk4[-1] < 1e-6
    # ProDMP from the same hyperparameters, parameters and initial state equals the fine RK4 solution
    closed = prodmp.trajectory(params, times, init_pos=y_b, init_vel=v_b)
    fine = dmp.trajectory(params, times, init_pos=y_b, init_vel=v_b, method="rk4", substeps=64)
    assert torch.allclose(closed.pos, fine.pos, atol=1e-7) and torch.allclose(closed.vel, fine.vel, atol=1e-5)


@pytest.mark.parametrize("phase", [LinearPhase(2.0), ExponentialPhase(2.0, 3.0)], ids=["linear", "exponential"])
@pytest.mark.parametrize("num_basis", [1, 2, 7])
@pytest.mark.parametrize("width", [0.5, 3.0, 30.0])
def test_rbf_values_sum_to_one(phase, num_basis, width):
    """sum_i phi_i = 1 at every phase, so the slopes sum to 0; a single basis is the constant 1."""
    rbf = NormalizedRBF(num_basis, phase, width=width)
    x = phase(torch.linspace(0.0, 2.0, 201, dtype=torch.float64))
    values, slopes = rbf.with_derivative(x)
    assert torch.allclose(values.sum(-1), torch.ones(201, dtype=torch.float64), rtol=0, atol=1e-14)
    assert torch.allclose(slopes.sum(-1), torch.zeros(201, dtype=torch.float64), rtol=0, atol=1e-9)
    assert torch.equal(rbf(x), values)
    # the slopes are d/dx of the values (central differences in x)
    eps = 1e-6
    numeric = (rbf(x + eps) - rbf(x - eps)) / (2 * eps)
    assert torch.allclose(slopes, numeric, rtol=1e-5, atol=1e-5 * numeric.abs().max())


def test_promp_velocity_is_derivative_of_position(generator):
    mp = ProMP(2, 8, tau=1.0, num_zero_start=1, num_zero_goal=1)
    params = torch.randn(mp.num_params, generator=generator, dtype=torch.float64)
    times = torch.linspace(0.01, 0.99, 99, dtype=torch.float64)
    eps = 1e-6
    numeric = (mp.trajectory(params, times + eps).pos - mp.trajectory(params, times - eps).pos) / (2 * eps)
    assert torch.allclose(mp.trajectory(params, times).vel, numeric, atol=1e-6)


def test_conditioning_hits_via_points(generator):
    for mp, ic in ((ProMP(2, 10, tau=2.0), {}),
                   (ProDMP(2, 10, tau=2.0, alpha=25.0, alpha_phase=2.0, auto_scale_basis=True),
                    {"init_pos": torch.zeros(2, dtype=torch.float64)})):
        mean = torch.zeros(mp.num_params, dtype=torch.float64)
        chol = torch.eye(mp.num_params, dtype=torch.float64)
        via_t = torch.tensor([0.8, 1.6], dtype=torch.float64)
        via_y = torch.tensor([[1.0, -1.0], [0.5, 2.0]], dtype=torch.float64)
        via_v = torch.tensor([[0.0, 0.0], [1.0, 0.0]], dtype=torch.float64)
        m, c = mp.condition(mean, chol, via_t, pos=via_y, pos_var=1e-8, vel=via_v, vel_var=1e-8, **ic)
        traj = mp.trajectory(m, via_t, **ic)
        assert torch.allclose(traj.pos, via_y, atol=1e-4) and torch.allclose(traj.vel, via_v, atol=1e-3)
        std_before = mp.std(chol, via_t, **ic)
        std_after = mp.std(c, via_t, **ic)
        assert (std_after < 1e-3).all() and (std_before > 1e-2).all()


def test_combine_and_blend_follow_the_product_of_gaussians():
    t, d = 5, 2
    m1, m2 = torch.zeros(t, d, dtype=torch.float64), torch.ones(t, d, dtype=torch.float64)
    c1 = torch.eye(d, dtype=torch.float64).expand(t, d, d)
    c2 = 3 * torch.eye(d, dtype=torch.float64).expand(t, d, d)
    mean, cov = combine(torch.stack([m1, m2]), torch.stack([c1, c2]), torch.ones(2, t, dtype=torch.float64))
    # equal activations: precision-weighted mean 1/(1 + 1/3) * (0 + 1/3) = 0.25, variance 1 / (1 + 1/3)
    assert torch.allclose(mean, torch.full((t, d), 0.25, dtype=torch.float64))
    assert torch.allclose(cov, 0.75 * torch.eye(d, dtype=torch.float64).expand(t, d, d))
    fade = torch.linspace(0, 1, t, dtype=torch.float64)
    mean, _ = combine(torch.stack([m1, m2]), torch.stack([c1, c2]), torch.stack([1 - fade, fade]))
    assert torch.allclose(mean[0], m1[0]) and torch.allclose(mean[-1], m2[-1])
    assert (mean[1:, 0] > mean[:-1, 0]).all()
