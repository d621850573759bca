"""Bad input raises a ValueError naming the argument; float grids ending at tau pass the range checks; the hot
path works under vmap and torch.compile and reads no tensor value on the host with the value checks off."""

from __future__ import annotations

import json

import pytest
import torch

from mpil.mp import DMP, ProDMP, ProMP, validation

MP = ProDMP(2, 5, tau=1.0, alpha=25.0, alpha_phase=2.0, duration=1.0)
TIMES = torch.linspace(0, 1, 11)
LATE = TIMES[5:]  # from 0.5 s: after every boundary time drawn below
OK = dict(init_pos=torch.zeros(2))


@pytest.mark.parametrize("kwargs, name", [
    (dict(tau=0.0), "tau"), (dict(tau=-1.0), "tau"), (dict(alpha=0.0), "alpha"),
    (dict(duration=float("inf")), "duration"), (dict(basis_width=0.0), "basis_width"),
    (dict(weights_scale=float("nan")), "weights_scale"), (dict(goal_scale=float("inf")), "goal_scale"),
    (dict(weights_scale=0.0), "weights_scale"),
])
def test_bad_hyperparameters(kwargs, name):
    with pytest.raises(ValueError, match=name):
        ProDMP(2, 5, **kwargs)
    if name != "basis_width":
        with pytest.raises(ValueError, match=name):
            DMP(2, 5, **kwargs) if name not in ("duration", "weights_scale") else ProMP(2, 5, **kwargs)


@pytest.mark.parametrize("grid_step", [1e-12, 1e-7])
def test_grid_step_too_fine_for_memory(grid_step):
    # 1e-12 would need 1e12 cells (8 TB); the limit is on the table size, so it names duration too
    with pytest.raises(ValueError, match="grid_step.*duration"):
        ProDMP(2, 5, grid_step=grid_step)


def test_bad_counts():
    with pytest.raises(ValueError, match="num_dof"):
        ProDMP(0, 5)
    with pytest.raises(ValueError, match="num_basis"):
        ProMP(2, 2.5)


@pytest.mark.parametrize("call, name", [
    (lambda: MP.trajectory(torch.zeros(11), TIMES, **OK), "params"),
    (lambda: MP.trajectory(torch.zeros(12), TIMES, init_pos=torch.zeros(3)), "init_pos"),
    (lambda: MP.trajectory(torch.zeros(12), TIMES), "init_pos"),
    (lambda: MP.trajectory(torch.zeros(12), TIMES, init_vel=torch.zeros(2, 1), **OK), "init_vel"),
    (lambda: MP.trajectory(torch.zeros(12), torch.linspace(0, 2, 5), **OK), "times"),
    (lambda: MP.trajectory(torch.zeros(12), TIMES, init_time=1.5, **OK), "init_time"),
    (lambda: MP.trajectory(torch.full((12,), float("nan")), TIMES, **OK), "params"),
    (lambda: MP.trajectory(torch.zeros(12), TIMES, init_pos=torch.tensor([0.0, float("inf")])), "init_pos"),
    (lambda: MP.trajectory(torch.zeros(12, dtype=torch.int64), TIMES, **OK), "params"),
    (lambda: MP.std(torch.eye(11), TIMES, **OK), "chol"),
    (lambda: MP.fit(TIMES[:5], torch.zeros(11, 2)), "times"),
    (lambda: MP.fit(TIMES, torch.zeros(11, 3)), "trajs"),
    (lambda: ProMP(2, 4).trajectory(torch.zeros(8), TIMES, init_pos=torch.zeros(2)), "init_pos"),
    (lambda: DMP(2, 5).trajectory(torch.zeros(12), TIMES, init_pos=torch.zeros(2), method="midpoint"), "method"),
    # non-finite, empty, out of range
    (lambda: MP.trajectory(torch.zeros(12), TIMES, init_time=float("nan"), **OK), "init_time.*non-finite"),
    (lambda: MP.trajectory(torch.zeros(12), torch.tensor([0.5, float("nan")]), **OK), "times.*non-finite"),
    (lambda: MP.trajectory(torch.zeros(12), torch.zeros(0), **OK), "times.*at least one"),
    (lambda: MP.basis(torch.zeros(3, 0)), "times.*at least one"),
    (lambda: ProMP(2, 4).trajectory(torch.zeros(8), torch.zeros(0)), "times.*at least one"),
    (lambda: DMP(2, 5).trajectory(torch.zeros(12), torch.zeros(0), init_pos=torch.zeros(2)), "times.*at least one"),
    (lambda: MP.trajectory(torch.zeros(12), TIMES, init_time=0.5, **OK), "times must not lie before init_time"),
    (lambda: MP.std(torch.eye(12), TIMES, init_time=torch.tensor([0.0, 0.3]), **OK), "before init_time"),
    (lambda: MP.fit(TIMES, torch.zeros(11, 2), init_time=0.2), "before init_time"),
    (lambda: MP.sample(torch.zeros(12), torch.eye(12), TIMES, 0, **OK), "num_samples"),
    (lambda: MP.sample(torch.zeros(12), torch.eye(12), TIMES, -2, **OK), "num_samples"),
    (lambda: MP.pair_marginals(torch.zeros(12), torch.eye(12), TIMES, torch.tensor([[0, 11]]), **OK),
     r"pairs.*\[0, 11\)"),
    (lambda: MP.pairwise_nll(torch.zeros(11, 2), torch.zeros(12), torch.eye(12), TIMES, torch.tensor([[-1, 3]]), **OK),
     "pairs"),
    (lambda: MP.fit(TIMES, torch.zeros(11, 2), ridge=-1.0), "ridge"),
    (lambda: ProMP(2, 4).fit(TIMES, torch.zeros(11, 2), ridge=float("nan")), "ridge"),
    (lambda: ProMP(2, 4).fit_gaussian(TIMES, torch.zeros(3, 11, 2), cov_reg=-1.0), "cov_reg"),
    # mixed float32 / float64: the message lists each argument with its dtype
    (lambda: MP.trajectory(torch.zeros(12, dtype=torch.float64), TIMES, **OK), "params torch.float64"),
    (lambda: MP.trajectory(torch.zeros(12), TIMES, init_pos=torch.zeros(2, dtype=torch.float64)),
     "init_pos torch.float64"),
    (lambda: MP.trajectory(torch.zeros(12), TIMES, init_time=torch.tensor(0.0, dtype=torch.float64), **OK),
     "init_time has dtype torch.float64"),
    (lambda: MP.trajectory(torch.zeros(12), MP.basis(TIMES.double()), **OK), "times torch.float64"),
    (lambda: MP.std(torch.eye(12, dtype=torch.float64), TIMES, **OK), "chol torch.float64"),
    (lambda: MP.pairwise_nll(torch.zeros(11, 2, dtype=torch.float64), torch.zeros(12), torch.eye(12), TIMES,
                             torch.tensor([[0, 3]]), **OK), "traj torch.float64"),
    (lambda: MP.fit(TIMES, torch.zeros(11, 2, dtype=torch.float64)), "trajs torch.float64"),
    (lambda: ProMP(2, 4).trajectory(torch.zeros(8, dtype=torch.float64), TIMES), "params torch.float64"),
    (lambda: DMP(2, 5).trajectory(torch.zeros(12), TIMES, init_pos=torch.zeros(2, dtype=torch.float64)),
     "init_pos torch.float64"),
])
def test_bad_inputs_name_the_argument(call, name):
    with pytest.raises(ValueError, match=name):
        call()


TAUS = [0.1, 0.3, 0.7, 1.1, 2.9, 13.7]


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
@pytest.mark.parametrize("tau", TAUS)
def test_grids_ending_at_tau_pass_the_range_checks(tau, dtype):
    """linspace(0, tau, T) and init_time = tau in float32 end a few ulps past a tau float32 cannot hold."""
    times = torch.linspace(0, tau, 31, dtype=dtype)
    end = torch.tensor(tau, dtype=dtype)
    gen = torch.Generator().manual_seed(0)
    prodmp = ProDMP(2, 5, tau=tau, alpha=25.0, alpha_phase=2.0)
    promp = ProMP(2, 5, tau=tau)
    y = torch.zeros(2, dtype=dtype)
    demos = torch.randn(3, 31, 2, generator=gen, dtype=torch.float64).cumsum(1).to(dtype)
    prodmp.trajectory(torch.zeros(12, dtype=dtype), times, init_pos=y)
    at_end = prodmp.trajectory(torch.ones(12, dtype=dtype), end[None], init_time=end, init_pos=y)
    assert torch.equal(at_end.pos[0], y)  # the boundary state holds exactly at init_time = tau
    assert prodmp.fit(times, demos).shape == (3, 12)
    assert promp.fit(times, demos).shape == (3, 10)
    assert torch.isfinite(promp.trajectory(torch.ones(10, dtype=dtype), times).pos).all()


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_times_past_the_range_are_still_refused(dtype):
    tau = 0.3
    prodmp = ProDMP(2, 5, tau=tau, alpha=25.0, alpha_phase=2.0)
    late = torch.tensor([0.0, tau * (1 + 1e-4)], dtype=dtype)  # 3e-5 s: far beyond round-off in either dtype
    with pytest.raises(ValueError, match=r"\[0, 0.3\] s, got values in \[0, 0.3000\d+\] s \(3e-05 s outside\)"):
        prodmp.trajectory(torch.zeros(12, dtype=dtype), late, init_pos=torch.zeros(2, dtype=dtype))
    with pytest.raises(ValueError, match="init_time"):
        prodmp.trajectory(torch.zeros(12, dtype=dtype), late[:1], init_time=-1e-4, init_pos=torch.zeros(2, dtype=dtype))


def test_value_checks_can_be_switched_off():
    with validation(False):
        out = MP.trajectory(torch.zeros(12), torch.linspace(0, 2, 5), **OK)  # out of range: clamped
    assert out.pos.shape == (5, 2)


def test_value_checks_off_read_no_tensor_value_on_the_host(monkeypatch):
    """With the checks off, the hot paths never turn a tensor value into a Python value (no device sync)."""
    basis = MP.basis(LATE)
    params, chol = torch.zeros(3, 12), torch.eye(12).expand(3, 12, 12)
    t_b, y_b = torch.full((3,), 0.25), torch.zeros(3, 2)
    pairs = torch.tensor([[0, 3], [2, 5]])

    def read(*_args):
        raise AssertionError("a tensor value was read on the host")

    for name in ("item", "tolist", "__bool__", "__float__", "__int__", "__index__"):
        monkeypatch.setattr(torch.Tensor, name, read)
    with validation(False):
        MP.trajectory(params, basis, init_time=t_b, init_pos=y_b, acceleration=True)
        MP.std(chol, basis, init_time=t_b, init_pos=y_b)
        MP.sample(params, chol, basis, 2, init_time=t_b, init_pos=y_b)
        MP.pairwise_nll(torch.zeros(3, 6, 2), params, chol, LATE, pairs, init_time=t_b, init_pos=y_b)
        ProMP(2, 6).pairwise_nll(torch.zeros(6, 2), torch.zeros(12), torch.eye(12), LATE, pairs)


def test_vmap_matches_batched_call():
    gen = torch.Generator().manual_seed(0)
    params = torch.randn(6, 12, generator=gen)
    y_b = torch.randn(6, 2, generator=gen)
    t_b = torch.rand(6, generator=gen) * 0.5
    batched = MP.trajectory(params, LATE, init_time=t_b, init_pos=y_b)
    mapped = torch.func.vmap(lambda p, y, t: MP.trajectory(p, LATE, init_time=t, init_pos=y).pos)(params, y_b, t_b)
    assert torch.allclose(mapped, batched.pos, atol=1e-6)
    grads = torch.func.vmap(torch.func.grad(lambda p, y: MP.trajectory(p, TIMES, init_pos=y).pos.sum()))(params, y_b)
    assert torch.isfinite(grads).all()


def test_torch_compile_matches_eager():
    basis = MP.basis(LATE)
    fn = lambda p, t, y: MP.trajectory(p, basis, init_time=t, init_pos=y).pos  # noqa: E731
    gen = torch.Generator().manual_seed(1)
    args = (torch.randn(4, 12, generator=gen), torch.rand(4, generator=gen) * 0.5, torch.randn(4, 2, generator=gen))
    compiled = torch.compile(fn, backend="eager", fullgraph=True)
    assert torch.allclose(compiled(*args), fn(*args), atol=1e-6)


def _compile_cases(mp: ProDMP):
    """Trajectory arguments over the compiled signatures: precomputed (folded) basis and plain times (> 256 of
    them: the many-point evaluation), boundary at the number 0 and per element, with and without acceleration;
    then one element on 2001 plain times (the table contracted first) and 16 on the basis (time-major)."""
    gen = torch.Generator().manual_seed(3)
    grid = torch.linspace(0.5, 1.0, 300)
    params = torch.randn(4, mp.num_params, generator=gen)
    kw = dict(init_pos=torch.randn(4, 2, generator=gen), init_vel=torch.randn(4, 2, generator=gen))
    t_b = torch.rand(4, generator=gen) * 0.5
    for times in (mp.basis(grid), grid):
        yield params, times, kw
        yield params, times, dict(kw, init_time=t_b, acceleration=True)
    one = dict(init_pos=kw["init_pos"][0], init_vel=kw["init_vel"][0])
    yield params[0], torch.linspace(0.0, 1.0, 2001), one
    yield params[0], torch.linspace(0.5, 1.0, 2001), dict(one, init_time=t_b[0])
    yield params.repeat(4, 1), mp.basis(grid), dict(init_pos=kw["init_pos"].repeat(4, 1), init_time=t_b.repeat(4))


def _check_compiled_equals_eager(backend: str) -> None:
    eager = ProDMP(2, 5, tau=1.0, alpha=25.0, alpha_phase=2.0, duration=1.0)
    compiled = ProDMP(2, 5, tau=1.0, alpha=25.0, alpha_phase=2.0, duration=1.0)
    compiled.compile(backend=backend)
    for params, times, kw in _compile_cases(eager):
        p_eager, p_compiled = params.clone().requires_grad_(), params.clone().requires_grad_()
        want, got = eager.trajectory(p_eager, times, **kw), compiled.trajectory(p_compiled, times, **kw)
        for a, b in zip(got, want):
            if b is not None:
                assert torch.allclose(a, b, rtol=1e-5, atol=1e-5 * float(b.detach().abs().max()))
        sum(y.sum() for y in want if y is not None).backward()
        sum(y.sum() for y in got if y is not None).backward()
        assert torch.allclose(p_compiled.grad, p_eager.grad, rtol=1e-5, atol=1e-5 * float(p_eager.grad.abs().max()))


def test_compile_switch_runs_the_same_math():
    """ProDMP.compile() (here through AOTAutograd without code generation, the fast check) gives the eager
    values and gradients on every signature; the argument checks stay eager."""
    _check_compiled_equals_eager("aot_eager")
    mp = ProDMP(2, 5, tau=1.0, alpha=25.0, alpha_phase=2.0, duration=1.0, compile=True)
    with pytest.raises(ValueError, match="times"):
        mp.trajectory(torch.zeros(12), torch.linspace(0, 2, 5), init_pos=torch.zeros(2))


@pytest.mark.slow
def test_compiled_with_inductor_equals_eager():
    """The default inductor backend (C++ code generation, ~3-60 s per signature): equal to float round-off."""
    _check_compiled_equals_eager("inductor")


def test_nothing_is_compiled_by_default(monkeypatch):
    def refuse(*args, **kwargs):
        raise AssertionError("torch.compile was called without being asked for")

    monkeypatch.setattr(torch, "compile", refuse)
    mp = ProDMP(2, 5, tau=1.0, alpha=25.0, alpha_phase=2.0, duration=1.0)
    for params, times, kw in _compile_cases(mp):
        mp.trajectory(params, times, **kw)
    with pytest.raises(AssertionError, match="without being asked"):
        mp.compile()


def test_bench_writes_json_with_every_method_and_pass(tmp_path):
    from mpil.bench.mp import run_mp_benchmark

    out = tmp_path / "mp.json"
    payload = run_mp_benchmark(out, repeats=1, rounds=1, batches=(1,), mp_pytorch=False)
    saved = json.loads(out.read_text())
    keys = {(r["method"], r["pass"], r["batch"]) for r in saved["results"]}
    methods = ("prodmp_basis", "prodmp_times", "floor", "floor_no_mlp", "dmp_euler")
    assert keys == {(m, p, 1) for m in methods for p in ("fp", "fp_ic", "bp", "bp_ic")}
    assert all(r["median_ms"] > 0 and r["cpu_median_ms"] > 0 and r["samples"] == 1 for r in saved["results"])
    assert saved["machine"]["threads"] == 1 and len(saved["machine"]["load_average_before"]) == 3
    assert set(saved["ratios"]["fp_ic@1"]) >= {"prodmp_basis_over_floor", "prodmp_times_over_floor"}
    assert payload["config"]["mp_pytorch"] is None and payload["compile_first_call"] == {}
