"""ProDMP against an independent ODE solution, exact boundary conditions, replanning, numerics, auto-scaling."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from conftest import dmp_ode_reference
from mpil.mp import ProDMP, validation

SETTINGS = [  # alpha, alpha_phase, tau, duration, num_basis, basis_width
    (25.0, 2.0, 3.0, 3.0, 25, 2.0),  # the digit setting of the paper
    (10.0, 3.0, 2.0, 2.0, 8, 3.0),  # TCE box pushing
    (25.0, 3.0, 1.0, 6.0, 5, 3.0),  # far beyond the reference library's 6-tau table (here 6 tau exactly)
    (60.0, 2.0, 0.5, 5.0, 6, 3.0),  # stiff and long: 10 tau, alpha*s up to 600
    (10.0, 3.0, 2.0, 2.0, 1, 3.0),  # a single basis: the forcing is x w
]


def _random_params(mp: ProDMP, gen: torch.Generator) -> torch.Tensor:
    b = mp.num_basis
    scale = torch.tensor(([300.0] * b + [1.0]) * mp.num_dof, dtype=torch.float64)
    return torch.randn(mp.num_params, generator=gen, dtype=torch.float64) * scale


@pytest.mark.parametrize("setting", SETTINGS)
def test_matches_scipy_dop853(setting, generator):
    alpha, alpha_phase, tau, duration, b, width = setting
    mp = ProDMP(2, b, tau=tau, alpha=alpha, alpha_phase=alpha_phase, duration=duration, basis_width=width)
    for _ in range(3):
        params = _random_params(mp, generator)
        t_b = float(torch.rand((), generator=generator, dtype=torch.float64)) * 0.6 * duration
        y_b = torch.randn(2, generator=generator, dtype=torch.float64)
        v_b = 3 * torch.randn(2, generator=generator, dtype=torch.float64)
        times = torch.linspace(t_b, duration, 157, dtype=torch.float64)
        traj = mp.trajectory(params, times, init_time=t_b, init_pos=y_b, init_vel=v_b)
        ref_pos, ref_vel = dmp_ode_reference(mp, params, t_b, y_b, v_b, times)
        for got, ref in ((traj.pos, ref_pos), (traj.vel, ref_vel)):
            err = np.abs(got.numpy() - ref).max() / np.abs(ref).max()
            assert err < 1e-6, f"relative error {err:.2e} in setting {setting}"


def test_acceleration_is_the_ode_right_hand_side(generator):
    mp = ProDMP(2, 10, tau=2.0, alpha=25.0, alpha_phase=3.0, duration=2.0)
    params = _random_params(mp, generator)
    y_b, v_b = torch.randn(2, dtype=torch.float64), torch.randn(2, dtype=torch.float64)
    times = torch.linspace(0.2, 2.0, 91, dtype=torch.float64)
    traj = mp.trajectory(params, times, init_time=0.2, init_pos=y_b, init_vel=v_b, acceleration=True)
    blocks = params.reshape(2, 11)
    x = mp.phase(times)
    force = (x[:, None] * mp.rbf(x)) @ blocks[:, :10].T
    rhs = (25.0 * (25.0 / 4 * (blocks[:, 10] - traj.pos) - 2.0 * traj.vel) + force) / 4.0
    assert torch.allclose(traj.acc, rhs, rtol=1e-8, atol=1e-8 * rhs.abs().max())


def test_initial_conditions_hold_exactly_per_batch_element(generator):
    mp = ProDMP(3, 12, tau=3.0, alpha=25.0, alpha_phase=2.0, duration=3.0, auto_scale_basis=True)
    n = 16
    params = torch.randn(n, mp.num_params, generator=generator, dtype=torch.float64) * 5
    t_b = torch.rand(n, generator=generator, dtype=torch.float64) * 2.9
    y_b = torch.randn(n, 3, generator=generator, dtype=torch.float64)
    v_b = torch.randn(n, 3, generator=generator, dtype=torch.float64)
    traj = mp.trajectory(params, t_b[:, None], init_time=t_b, init_pos=y_b, init_vel=v_b)
    assert (traj.pos[:, 0] - y_b).abs().max() < 1e-9
    assert (traj.vel[:, 0] - v_b).abs().max() < 1e-9


def test_replanning_is_continuous(generator):
    mp = ProDMP(2, 10, tau=3.0, alpha=25.0, alpha_phase=2.0, duration=3.0, auto_scale_basis=True)
    times = torch.linspace(0, 3, 301, dtype=torch.float64)
    old = torch.randn(mp.num_params, generator=generator, dtype=torch.float64)
    first = mp.trajectory(old, times, init_pos=torch.zeros(2, dtype=torch.float64))
    k = 100  # replan at t = 1 s from the executed state
    new = old + torch.randn(mp.num_params, generator=generator, dtype=torch.float64)
    second = mp.trajectory(new, times[k:], init_time=times[k], init_pos=first.pos[k], init_vel=first.vel[k])
    assert torch.allclose(second.pos[0], first.pos[k], atol=1e-10)
    assert torch.allclose(second.vel[0], first.vel[k], atol=1e-10)
    # the new plan departs from the old one afterwards, smoothly
    assert (second.pos[-1] - first.pos[-1]).abs().max() > 1e-3
    assert (second.pos[1] - first.pos[k + 1]).abs().max() < 1e-2


def test_float32_no_overflow_for_stiff_long_settings():
    mp = ProDMP(2, 8, tau=1.0, alpha=80.0, alpha_phase=3.0, duration=10.0, auto_scale_basis=True)
    times = torch.linspace(0, 10, 2001)
    params = torch.randn(3, mp.num_params)
    init = torch.full((3,), 9.5)  # late boundary: the reference's Wronskian e^{-alpha s_b} is 0 here
    traj = mp.trajectory(params, times[1900:], init_time=init, init_pos=torch.zeros(3, 2), init_vel=torch.ones(3, 2))
    assert torch.isfinite(traj.pos).all() and torch.isfinite(traj.vel).all()
    ref = mp.double().trajectory(params.double(), times[1900:].double(), init_time=init.double(),
                                 init_pos=torch.zeros(3, 2, dtype=torch.float64),
                                 init_vel=torch.ones(3, 2, dtype=torch.float64))
    assert torch.allclose(traj.pos.double(), ref.pos, rtol=1e-4, atol=1e-4)


@pytest.mark.parametrize("t_b", [2.37, 29.37])
def test_float32_keeps_its_precision_at_late_times(t_b, generator):
    """float32 against DOP853 at t ~ 2-4 s and t ~ 30 s: (t - t_b) / tau is formed in float64, so late absolute
    times lose nothing (forming t / tau - t_b / tau in float32 gave ~1e-5 relative at 30 s, ~1e-6 at 3 s)."""
    mp = ProDMP(2, 8, tau=0.7, alpha=25.0, alpha_phase=3.0, duration=32.0)
    params = _random_params(mp, generator).float()
    t_b = torch.tensor(t_b, dtype=torch.float32)
    times = torch.linspace(float(t_b), float(t_b) + 2.0, 201, dtype=torch.float32)
    y_b, v_b = torch.tensor([0.3, -0.5]), torch.tensor([1.0, -2.0])
    ref_pos, ref_vel = dmp_ode_reference(mp, params, float(t_b), y_b.double(), v_b.double(), times.double())
    fast = mp.trajectory(params, times, init_time=t_b, init_pos=y_b, init_vel=v_b)
    slow = mp._linear_mean(params, mp.features(times, init_time=t_b, init_pos=y_b, init_vel=v_b))
    for traj in (fast, slow):
        for got, ref in ((traj.pos, ref_pos), (traj.vel, ref_vel)):
            err = np.abs(got.double().numpy() - ref).max() / np.abs(ref).max()
            assert err < 1e-6, f"float32 relative error {err:.2e} at t_b = {float(t_b)} s"


def test_auto_scale_does_not_depend_on_duration(generator):
    """The same auto-scaled parameters give the same trajectory on [0, tau] whatever the covered duration."""
    kw = dict(tau=2.0, alpha=10.0, alpha_phase=3.0, basis_width=3.0, auto_scale_basis=True)  # TCE box pushing
    mps = [ProDMP(2, 8, duration=duration, **kw) for duration in (2.0, 4.0, 5.3, 16.0)]
    params = torch.randn(4, mps[0].num_params, generator=generator, dtype=torch.float64)
    y_b = torch.randn(4, 2, generator=generator, dtype=torch.float64)
    times = torch.linspace(0.0, 2.0, 201, dtype=torch.float64)
    ref = mps[0].trajectory(params, times, init_pos=y_b).pos
    for mp in mps[1:]:
        assert (mp.trajectory(params, times, init_pos=y_b).pos - ref).abs().max() < 1e-10 * ref.abs().max()


def test_auto_scale_divides_by_the_peaks_over_six_tau():
    """Scale = weights_scale / max over [0, 6 tau] of each column's unit response (mp_pytorch 0.1.4's range):
    weight peaks from DOP853 unit-weight solves, the goal peak by hand: Phi_g(6) = 1 - (1 + 3 alpha) e^{-3 alpha}."""
    tau, alpha = 2.0, 10.0
    mp = ProDMP(1, 6, tau=tau, alpha=alpha, alpha_phase=3.0, basis_width=3.0, duration=tau, auto_scale_basis=True,
                weights_scale=0.3, goal_scale=0.5)
    times = np.linspace(0.0, 6 * tau, 24001)
    for i in range(mp.num_basis):
        unit = torch.zeros(mp.num_params, dtype=torch.float64)
        unit[i] = 1.0
        pos, _ = dmp_ode_reference(mp, unit, 0.0, [0.0], [0.0], times)
        assert abs(float(mp.param_scale[i]) * pos.max() / 0.3 - 1) < 1e-6, f"weight column {i}"
    goal_peak = 1 - (1 + 3 * alpha) * np.exp(-3 * alpha)
    assert abs(float(mp.param_scale[-1]) * goal_peak / 0.5 - 1) < 1e-14


def test_goal_is_reached_and_goal_basis_closed_form():
    mp = ProDMP(1, 6, tau=1.0, alpha=25.0, alpha_phase=3.0, duration=4.0)
    params = torch.tensor([0.0] * 6 + [2.0], dtype=torch.float64)
    times = torch.linspace(0, 4, 81, dtype=torch.float64)
    pos = mp.trajectory(params, times, init_pos=torch.zeros(1, dtype=torch.float64)).pos[:, 0]
    s = times
    expected = 2.0 * (1 - (1 + 12.5 * s) * torch.exp(-12.5 * s))
    assert torch.allclose(pos, expected, atol=1e-12)


def test_relative_goal_and_init_pos_in_params_agree_with_explicit_form(generator):
    kw = dict(tau=2.0, alpha=25.0, alpha_phase=2.0, duration=2.0, goal_scale=0.5, weights_scale=20.0)
    plain = ProDMP(2, 7, **kw)
    rel = ProDMP(2, 7, relative_goal=True, init_pos_in_params=True, **kw)
    times = torch.linspace(0, 2, 50, dtype=torch.float64)
    y_b = torch.randn(2, dtype=torch.float64)
    blocks = torch.randn(2, 8, generator=generator, dtype=torch.float64)
    with_rel = rel.trajectory(torch.cat([y_b, blocks.flatten()]), times).pos
    shifted = blocks.clone()
    shifted[:, -1] += y_b / 0.5  # g_eff = goal_scale * g + y_b
    explicit = plain.trajectory(shifted.flatten(), times, init_pos=y_b).pos
    assert torch.allclose(with_rel, explicit, atol=1e-12)


def test_features_agree_with_fast_trajectory(generator):
    mp = ProDMP(2, 9, tau=3.0, alpha=25.0, alpha_phase=2.0, duration=3.0, relative_goal=True, init_pos_in_params=True,
                auto_scale_basis=True)
    params = torch.randn(4, mp.num_params, generator=generator, dtype=torch.float64)
    times = torch.linspace(0.5, 3.0, 40, dtype=torch.float64)
    t_b = torch.tensor([0.5, 0.1, 0.0, 0.3], dtype=torch.float64)
    v_b = torch.randn(4, 2, generator=generator, dtype=torch.float64)
    fast = mp.trajectory(params, times, init_time=t_b, init_vel=v_b)
    slow = mp._linear_mean(params, mp.features(times, init_time=t_b, init_vel=v_b))
    assert torch.allclose(fast.pos, slow.pos, atol=1e-11) and torch.allclose(fast.vel, slow.vel, atol=1e-9)


def test_module_dtype_casts_keep_working():
    mp = ProDMP(2, 5, tau=1.0, alpha=25.0, alpha_phase=2.0)
    ref = mp.trajectory(torch.ones(12, dtype=torch.float64), torch.linspace(0, 1, 7, dtype=torch.float64),
                        init_pos=torch.zeros(2, dtype=torch.float64)).pos
    cast = mp.float().trajectory(torch.ones(12), torch.linspace(0, 1, 7), init_pos=torch.zeros(2)).pos
    assert torch.allclose(cast.double(), ref, rtol=1e-5, atol=1e-6)


@pytest.mark.slow
def test_matches_scipy_dop853_on_many_random_settings(generator):
    for _ in range(20):
        r = lambda lo, hi: lo + (hi - lo) * float(torch.rand((), generator=generator))  # noqa: E731
        tau = r(0.3, 4.0)
        setting = (r(5.0, 80.0), r(1.0, 5.0), tau, tau * r(1.0, 8.0), int(r(2, 30)), r(1.0, 4.0))
        test_matches_scipy_dop853(setting, generator)


FOLDED = [(25.0, 6.0, 6.0), (25.0, 3.0, 3.0), (10.0, 2.0, 2.0), (30.0, 1.0, 1.0)]  # alpha, tau, duration


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
@pytest.mark.parametrize("alpha, tau, duration", FOLDED)
def test_folded_basis_agrees_with_the_per_element_form(alpha, tau, duration, dtype, generator):
    """A precomputed basis folds the IC terms into two shared columns; per-element t_b, y_b, v_b give the same
    positions, velocities and accelerations as the per-element xi form to round-off: float64 ~1e-15, float32
    amplified by at most 1 + alpha duration / (2 tau) (the two folded terms partly cancel)."""
    mp = ProDMP(2, 10, tau=tau, alpha=alpha, alpha_phase=2.0, duration=duration)
    n = 12
    params = torch.stack([_random_params(mp, generator) for _ in range(n)]).to(dtype)
    t_b = (torch.rand(n, generator=generator, dtype=torch.float64) * 0.8 * duration).to(dtype)
    y_b = torch.randn(n, 2, generator=generator, dtype=torch.float64).to(dtype)
    v_b = 3 * torch.randn(n, 2, generator=generator, dtype=torch.float64).to(dtype)
    times = torch.maximum(torch.linspace(0, duration, 301, dtype=dtype), t_b[:, None])  # from each t_b on
    folded, plain = mp.basis(times), mp.basis(times, fold=False)
    assert folded.rows is not None and plain.rows is None
    assert torch.equal(folded.values, plain.values)
    kw = dict(init_time=t_b, init_pos=y_b, init_vel=v_b, acceleration=True)
    got, ref = mp.trajectory(params, folded, **kw), mp.trajectory(params, plain, **kw)
    tol = 4 * torch.finfo(dtype).eps * (1 + 0.5 * alpha * duration / tau)
    for a, b in zip(got, ref):
        assert (a - b).abs().max() <= tol * b.abs().max()
    assert (got.pos[:, 0] - y_b).abs().max() <= tol * y_b.abs().max()  # the boundary state, to round-off


def test_folded_basis_matches_scipy_dop853(generator):
    """The folded path against the independent ODE solution, per-element boundary times, float64."""
    mp = ProDMP(2, 25, tau=3.0, alpha=25.0, alpha_phase=2.0, duration=3.0, basis_width=2.0)  # the digit setting
    for _ in range(3):
        params = _random_params(mp, generator)
        t_b = float(torch.rand((), generator=generator, dtype=torch.float64)) * 2.0
        y_b, v_b = torch.randn(2, generator=generator, dtype=torch.float64), torch.randn(2, dtype=torch.float64)
        times = torch.linspace(t_b, 3.0, 157, dtype=torch.float64)
        basis = mp.basis(times)
        assert basis.rows is not None
        traj = mp.trajectory(params, basis, init_time=torch.tensor(t_b, dtype=torch.float64), init_pos=y_b,
                             init_vel=v_b)
        ref_pos, ref_vel = dmp_ode_reference(mp, params, t_b, y_b, v_b, times)
        for got, ref in ((traj.pos, ref_pos), (traj.vel, ref_vel)):
            assert np.abs(got.numpy() - ref).max() / np.abs(ref).max() < 1e-6


def test_fold_is_off_where_the_shared_columns_would_overflow():
    """alpha duration / (2 tau) = 400: e^{-alpha s / 2} spans e^{+-200}, no fold; the per-element form is used."""
    mp = ProDMP(2, 8, tau=1.0, alpha=80.0, alpha_phase=3.0, duration=10.0)
    assert mp.basis(torch.linspace(0, 10, 11)).rows is None


def test_folded_trajectory_gradients():
    mp = ProDMP(2, 4, tau=1.0, alpha=25.0, alpha_phase=2.0, auto_scale_basis=True)
    basis = mp.basis(torch.linspace(0.2, 1.0, 6, dtype=torch.float64))
    assert basis.rows is not None
    gen = torch.Generator().manual_seed(0)
    args = [torch.randn(3, mp.num_params, dtype=torch.float64, generator=gen, requires_grad=True),
            torch.randn(3, 2, dtype=torch.float64, generator=gen, requires_grad=True),
            torch.randn(3, 2, dtype=torch.float64, generator=gen, requires_grad=True),
            torch.tensor([0.1, 0.15, 0.2], dtype=torch.float64, requires_grad=True)]

    def traj(p, y, v, t):
        out = mp.trajectory(p, basis, init_time=t, init_pos=y, init_vel=v, acceleration=True)
        return out.pos, out.vel, out.acc

    with validation(False):  # the finite differences move t_b = 0.2 past times[0] = 0.2 by eps
        assert torch.autograd.gradcheck(traj, args)


def test_time_major_product_for_many_rows():
    """From MANY_ROWS parameter rows on, the folded trajectory is computed time-major with its own backward:
    gradcheck through the parameters, the initial conditions and (via the basis) the times; the values and
    gradients equal those of the same elements computed one at a time (the row-major product), whatever the
    layout of the upstream gradient."""
    from mpil.mp._basis_table import MANY_ROWS

    mp = ProDMP(2, 4, tau=1.0, alpha=25.0, alpha_phase=2.0, auto_scale_basis=True)
    n = MANY_ROWS // 2
    gen = torch.Generator().manual_seed(0)
    times = torch.linspace(0.2, 0.9, 7, dtype=torch.float64, requires_grad=True)
    args = [torch.randn(n, mp.num_params, dtype=torch.float64, generator=gen, requires_grad=True),
            torch.randn(n, 2, dtype=torch.float64, generator=gen, requires_grad=True),
            torch.randn(n, 2, dtype=torch.float64, generator=gen, requires_grad=True),
            (0.1 + 0.1 * torch.rand(n, dtype=torch.float64, generator=gen)).requires_grad_()]

    def traj(p, y, v, t_b, grid):
        out = mp.trajectory(p, mp.basis(grid), init_time=t_b, init_pos=y, init_vel=v)
        return out.pos, out.vel

    with validation(False):  # the finite differences move times[0] = 0.2 past t_b by eps
        assert torch.autograd.gradcheck(traj, (*args, times))
    basis = mp.basis(torch.linspace(0.2, 1.0, 501, dtype=torch.float64))
    many = mp.trajectory(args[0], basis, init_time=args[3], init_pos=args[1], init_vel=args[2])
    assert many.pos.stride()[-2:] == (2 * n, 1)  # time-major: (T, rows) in memory
    upstream = [torch.randn(n, 501, 2, dtype=torch.float64, generator=gen) for _ in range(2)]
    for layout in (lambda g, out: g, lambda g, out: torch.empty_like(out).copy_(g)):
        grads = torch.autograd.grad([many.pos, many.vel], args, [layout(g, o) for g, o in zip(upstream, many[:2])],
                                    retain_graph=True)
        for i in range(n):
            one = mp.trajectory(args[0][i], basis, init_time=args[3][i], init_pos=args[1][i], init_vel=args[2][i])
            assert torch.allclose(one.pos, many.pos[i], rtol=0, atol=1e-12 * float(one.pos.detach().abs().max()))
            want = torch.autograd.grad([one.pos, one.vel], args, [upstream[0][i], upstream[1][i]], allow_unused=True)
            for got, ref in zip(grads, want):
                assert torch.allclose(got[i], ref[i], rtol=1e-10, atol=1e-12)


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_many_and_few_point_evaluations_agree(dtype):
    """The basis at many times (Horner's rule over the whole grid) equals the basis at a few of them (one small
    product per point) and the boundary rows, to round-off."""
    mp = ProDMP(2, 10, tau=2.0, alpha=25.0, alpha_phase=2.0, duration=2.0)
    times = torch.linspace(0, 2, 1001, dtype=dtype)
    many, few = mp.basis(times).values, mp.basis(times[::50]).values
    assert many.shape == (3, 1001, 11) and few.shape == (3, 21, 11)
    scale = many.abs().amax((-2, -1), keepdim=True)
    assert ((many[:, ::50] - few).abs() <= 8 * torch.finfo(dtype).eps * scale).all()


def test_a_boundary_at_the_number_zero_equals_a_zero_tensor(generator):
    mp = ProDMP(2, 6, tau=1.0, alpha=25.0, alpha_phase=2.0)
    params = torch.randn(4, mp.num_params, generator=generator, dtype=torch.float64)
    y_b, v_b = torch.randn(4, 2, dtype=torch.float64), torch.randn(4, 2, dtype=torch.float64)
    grid = torch.linspace(0, 1, 50, dtype=torch.float64)
    for times in (grid, mp.basis(grid)):
        number = mp.trajectory(params, times, init_pos=y_b, init_vel=v_b)
        tensor = mp.trajectory(params, times, init_time=torch.zeros(4, dtype=torch.float64), init_pos=y_b, init_vel=v_b)
        assert torch.allclose(number.pos, tensor.pos, rtol=0, atol=1e-13)
        assert torch.allclose(number.vel, tensor.vel, rtol=0, atol=1e-12)


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_in_place_and_graph_evaluations_agree(dtype):
    """The many-point basis runs its Horner steps in place unless a graph runs through the times: both give the
    same numbers, and the graph's gradient with respect to the times is the basis' time derivative."""
    mp = ProDMP(2, 10, tau=2.0, alpha=25.0, alpha_phase=2.0, duration=2.0)
    times = torch.linspace(0.01, 1.99, 400, dtype=dtype)
    plain = mp.basis(times).values
    tracked = times.clone().requires_grad_()
    graph = mp.basis(tracked).values
    assert torch.equal(graph.detach(), plain)
    (grad,) = torch.autograd.grad(graph[0].sum(), tracked)  # d/dt of sum_k Phi_k(t) = sum_k dPhi_k/dt
    assert torch.allclose(grad, plain[1].sum(-1), rtol=1e-4 if dtype == torch.float32 else 1e-10)


def test_plain_times_batched_grids_match_shared_grid(generator):
    """Per-element grids (..., T) give the rows of the shared grid (the basis reshaped per element)."""
    mp = ProDMP(2, 6, tau=1.0, alpha=25.0, alpha_phase=2.0)
    grid = torch.linspace(0.0, 1.0, 300, dtype=torch.float64)
    params = torch.randn(3, mp.num_params, generator=generator, dtype=torch.float64)
    y_b = torch.randn(3, 2, generator=generator, dtype=torch.float64)
    shared = mp.trajectory(params, grid, init_pos=y_b, acceleration=True)
    batched = mp.trajectory(params, grid.expand(3, -1), init_pos=y_b, acceleration=True)
    for a, b in zip(shared, batched):
        assert torch.allclose(a, b, rtol=0, atol=1e-12 * float(a.abs().max()))


@pytest.mark.parametrize("setting", [(25.0, 2.0, 6.0, 6.0, 10, 2.0), SETTINGS[0], SETTINGS[1]])
def test_float32_cubic_is_as_accurate_as_the_quintic(setting, generator):
    """float32 positions and velocities at many points come from the cubic on the 5x finer grid: its own error
    (measured when the module is built) is below float32's round-off / 16, and its float32 evaluation lies as
    close to the float64 quintic as the float32 quintic does (a few eps of each column's peak)."""
    from mpil.mp._basis_table import CUBIC_TOLERANCE, cubic_from_quintic

    alpha, alpha_phase, tau, duration, b, width = setting
    mp = ProDMP(2, b, tau=tau, alpha=alpha, alpha_phase=alpha_phase, duration=duration, basis_width=width)
    table = mp._basis_table
    assert table.cubic_single is not None
    assert cubic_from_quintic(table.coef, 5)[1] <= CUBIC_TOLERANCE
    times = torch.sort(torch.rand(3001, generator=generator) * duration).values
    s = times.double() / tau
    ref = table.evaluate(s, 2, torch.float64, stack_dim=-3)
    cubic = table.evaluate(s, 2, torch.float32, stack_dim=-3).double()
    kept, table.cubic_single = table.cubic_single, None  # the float32 quintic, for comparison
    quintic = table.evaluate(s, 2, torch.float32, stack_dim=-3).double()
    table.cubic_single = kept
    peak = ref.abs().amax(-2, keepdim=True)
    eps = torch.finfo(torch.float32).eps
    assert ((cubic - ref).abs() <= 4 * eps * peak).all()
    assert ((quintic - ref).abs() <= 4 * eps * peak).all()
    assert not torch.equal(cubic, quintic)  # the cubic was used
    # the float32 trajectory from plain times against the float64 one
    params = _random_params(mp, generator)
    y_b, v_b = torch.randn(2, dtype=torch.float64), torch.randn(2, dtype=torch.float64)
    t_b = 0.3 * duration
    grid = torch.linspace(t_b, duration, 2001, dtype=torch.float64)
    want = mp.trajectory(params, grid, init_time=torch.tensor(t_b, dtype=torch.float64), init_pos=y_b, init_vel=v_b)
    got = mp.trajectory(params.float(), grid.float(), init_time=torch.tensor(t_b), init_pos=y_b.float(),
                        init_vel=v_b.float())
    for a, ref_ in zip(got[:2], want[:2]):
        assert (a.double() - ref_).abs().max() <= 1e-6 * ref_.abs().max()


@pytest.mark.parametrize("setting", [(25.0, 2.0, 6.0, 6.0, 10, 2.0), SETTINGS[0], SETTINGS[1]])
def test_contracted_float32_plain_times_match_scipy_dop853(setting, generator):
    """float32 plain times at a batch of one or two contract the cubic's table with the parameters first (from a
    boundary at the number 0 with the IC columns E_0, F_0 in the same contraction): positions and velocities
    against DOP853 as close as the basis route's (the same elements in a batch of 64), the boundary state to its
    last rounding, the gradient (a batch of one: with a graph only 1 contracts) against the float64 path's."""
    alpha, alpha_phase, tau, duration, b, width = setting
    mp = ProDMP(2, b, tau=tau, alpha=alpha, alpha_phase=alpha_phase, duration=duration, basis_width=width)
    s = torch.linspace(0, duration, 6001, dtype=torch.float64) / tau
    contracts = mp._basis_table.contracts
    assert contracts(4, s, 2, torch.float32) and not contracts(128, s, 2, torch.float32)
    tracked = torch.zeros(1, requires_grad=True)
    assert contracts(2, s, 2, torch.float32, tracked) and not contracts(8, s, 2, torch.float32, tracked)
    eps = torch.finfo(torch.float32).eps
    for t_b, batch in ((0.0, ()), (0.0, (2,)), (0.3 * duration, ()), (0.3 * duration, (2,))):
        rows = batch[0] if batch else 1
        params = torch.stack([_random_params(mp, generator) for _ in range(rows)]).reshape(*batch, mp.num_params)
        y_b = torch.randn(*batch, 2, generator=generator, dtype=torch.float64)
        v_b = 3 * torch.randn(*batch, 2, generator=generator, dtype=torch.float64)
        grid = torch.linspace(t_b, duration, 6001, dtype=torch.float64)
        init_time = t_b if t_b == 0.0 else torch.tensor(t_b, dtype=torch.float32)
        leaf = params.float().requires_grad_(not batch)
        got = mp.trajectory(leaf, grid.float(), init_time=init_time, init_pos=y_b.float(), init_vel=v_b.float())
        many = lambda x: x.float().reshape(rows, -1).repeat(64 // rows, 1)  # noqa: E731
        base = mp.trajectory(many(params), grid.float(), init_time=init_time, init_pos=many(y_b),
                             init_vel=many(v_b))
        for i in range(rows):
            ref_pos, ref_vel = dmp_ode_reference(mp, params.reshape(rows, -1)[i], t_b, y_b.reshape(rows, 2)[i],
                                                 v_b.reshape(rows, 2)[i], grid)
            for a, b_, ref in ((got.pos, base.pos, ref_pos), (got.vel, base.vel, ref_vel)):
                err = np.abs(a.detach().double().reshape(rows, 6001, 2)[i].numpy() - ref).max() / np.abs(ref).max()
                err_base = np.abs(b_[i].double().numpy() - ref).max() / np.abs(ref).max()
                assert err <= 3e-6 and err <= 1.5 * err_base + 1e-7, (setting, t_b, batch, err, err_base)
        for a, state in ((got.pos, y_b), (got.vel, v_b)):
            assert (a[..., 0, :].double() - state).abs().max() <= 2 * eps * a.abs().max()
        if batch:
            continue
        weights = torch.randn(2, *got.pos.shape, generator=generator)
        (grad,) = torch.autograd.grad((got.pos * weights[0] + got.vel * weights[1]).sum(), leaf)
        leaf64 = params.clone().requires_grad_()
        init_time64 = t_b if t_b == 0.0 else torch.tensor(t_b, dtype=torch.float64)
        want = mp.trajectory(leaf64, grid, init_time=init_time64, init_pos=y_b, init_vel=v_b)
        (grad64,) = torch.autograd.grad((want.pos * weights[0] + want.vel * weights[1]).sum(), leaf64)
        assert (grad.double() - grad64).abs().max() <= 1e-5 * grad64.abs().max()


def test_contracted_and_basis_routes_agree_for_broadcast_batches(generator):
    """One parameter vector and three initial states (the contraction broadcasts [w | a]) and a batch of 64 (too
    many rows to contract: the basis and its product) give the float64 result to float32 accuracy."""
    mp = ProDMP(2, 10, tau=6.0, alpha=25.0, alpha_phase=2.0, duration=6.0, basis_width=2.0)
    grid = torch.linspace(0, 6, 6001, dtype=torch.float64)
    for params, y_b in ((_random_params(mp, generator), torch.randn(3, 2, dtype=torch.float64)),
                        (torch.stack([_random_params(mp, generator) for _ in range(64)]),
                         torch.randn(64, 2, dtype=torch.float64))):
        want = mp.trajectory(params, grid, init_pos=y_b)
        got = mp.trajectory(params.float(), grid.float(), init_pos=y_b.float())
        assert got.pos.shape == want.pos.shape == (y_b.shape[0], 6001, 2)
        for a, ref in zip(got[:2], want[:2]):
            assert (a.double() - ref).abs().max() <= 1e-6 * ref.abs().max()
    # the parameter conventions are applied before the contraction: auto-scaled basis, relative goal, y_b in params
    mp = ProDMP(2, 10, tau=6.0, alpha=25.0, alpha_phase=2.0, duration=6.0, basis_width=2.0, auto_scale_basis=True,
                relative_goal=True, init_pos_in_params=True)
    params = torch.randn(mp.num_params, generator=generator, dtype=torch.float64)
    v_b = torch.randn(2, generator=generator, dtype=torch.float64)
    want = mp.trajectory(params, grid, init_vel=v_b)
    got = mp.trajectory(params.float(), grid.float(), init_vel=v_b.float())
    for a, ref in zip(got[:2], want[:2]):
        assert (a.double() - ref).abs().max() <= 1e-6 * ref.abs().max()


def test_cubic_is_off_where_it_would_not_be_accurate_enough():
    """A coarse grid (h alpha = 0.1) gives the cubic ~1e-7 relative error: float32 keeps the quintic there."""
    mp = ProDMP(2, 10, tau=1.0, alpha=25.0, alpha_phase=2.0, grid_step=4e-3)
    assert mp._basis_table.cubic_single is None
    times = torch.linspace(0, 1, 1001)
    assert torch.equal(mp.basis(times).values[:2], mp._basis(times, 2, fold=False).values)


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_shared_boundary_with_plain_times_holds_to_the_last_rounding(dtype, generator):
    """Plain times (T,) and one boundary time: t_b is evaluated with the grid (one more column of the same
    polynomial and GEMM), so at t = t_b the state is w.Phi + (y_b - w.Phi), off y_b by its last rounding only."""
    mp = ProDMP(2, 10, tau=6.0, alpha=25.0, alpha_phase=2.0, duration=6.0, basis_width=2.0)
    eps = torch.finfo(dtype).eps
    for _ in range(5):
        params = (_random_params(mp, generator) * 0.2).to(dtype).expand(3, -1)
        t_b = (torch.rand((), generator=generator, dtype=torch.float64) * 5).to(dtype)
        times = torch.cat([t_b[None], torch.linspace(float(t_b), 6.0, 500, dtype=dtype)[1:]])
        y_b = torch.randn(3, 2, generator=generator, dtype=torch.float64).to(dtype)
        v_b = torch.randn(3, 2, generator=generator, dtype=torch.float64).to(dtype)
        traj = mp.trajectory(params, times, init_time=t_b, init_pos=y_b, init_vel=v_b)
        ref = mp.trajectory(params, mp.basis(times, fold=False), init_time=t_b, init_pos=y_b, init_vel=v_b)
        for got, want, state in ((traj.pos, ref.pos, y_b), (traj.vel, ref.vel, v_b)):
            assert (got[:, 0] - state).abs().max() <= 2 * eps * got.abs().max()
            assert (got - want).abs().max() <= 8 * eps * want.abs().max()
