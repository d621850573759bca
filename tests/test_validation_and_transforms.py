"""Bad input raises a ValueError naming the argument; the hot path works under vmap and torch.compile."""

from __future__ import annotations

import json

import pytest
import torch

from mpil.mp import DMP, ProDMP, ProMP, validation

MP = ProDMP(2, 5, tau=1.0, alpha=25.0, alpha_phase=2.0, duration=1.0)
TIMES = torch.linspace(0, 1, 11)
OK = dict(init_pos=torch.zeros(2))


@pytest.mark.parametrize("kwargs, name", [
    (dict(tau=0.0), "tau"), (dict(tau=-1.0), "tau"), (dict(alpha=0.0), "alpha"),
    (dict(duration=float("inf")), "duration"), (dict(basis_width=0.0), "basis_width"),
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
])
def test_bad_inputs_name_the_argument(call, name):
    with pytest.raises(ValueError, match=name):
        call()


def test_value_checks_can_be_switched_off():
    with validation(False):
        out = MP.trajectory(torch.zeros(12), torch.linspace(0, 2, 5), **OK)  # out of range: clamped
    assert out.pos.shape == (5, 2)


def test_vmap_matches_batched_call():
    gen = torch.Generator().manual_seed(0)
    params = torch.randn(6, 12, generator=gen)
    y_b = torch.randn(6, 2, generator=gen)
    t_b = torch.rand(6, generator=gen) * 0.5
    batched = MP.trajectory(params, TIMES, init_time=t_b, init_pos=y_b)
    mapped = torch.func.vmap(lambda p, y, t: MP.trajectory(p, TIMES, init_time=t, init_pos=y).pos)(params, y_b, t_b)
    assert torch.allclose(mapped, batched.pos, atol=1e-6)
    grads = torch.func.vmap(torch.func.grad(lambda p, y: MP.trajectory(p, TIMES, init_pos=y).pos.sum()))(params, y_b)
    assert torch.isfinite(grads).all()


def test_torch_compile_matches_eager():
    basis = MP.basis(TIMES)
    fn = lambda p, t, y: MP.trajectory(p, basis, init_time=t, init_pos=y).pos  # noqa: E731
    gen = torch.Generator().manual_seed(1)
    args = (torch.randn(4, 12, generator=gen), torch.rand(4, generator=gen) * 0.5, torch.randn(4, 2, generator=gen))
    compiled = torch.compile(fn, backend="eager", fullgraph=True)
    assert torch.allclose(compiled(*args), fn(*args), atol=1e-6)


def test_bench_writes_json_with_every_method_and_pass(tmp_path):
    from mpil.bench.mp import run_mp_benchmark

    out = tmp_path / "mp.json"
    run_mp_benchmark(out, repeats=1, batches=(1,))
    rows = json.loads(out.read_text())["results"]
    keys = {(r["method"], r["pass"], r["batch"]) for r in rows}
    assert keys == {(m, p, 1) for m in ("prodmp", "dmp_euler", "floor") for p in ("fp", "fp_ic", "bp", "bp_ic")}
    assert all(r["ms"] > 0 for r in rows)
