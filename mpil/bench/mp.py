"""`mpil bench mp`: the trajectory-generation workload of Table 3.1, ProDMP vs Euler DMP vs the einsum floor.

Workload: 2 DoF, 6 s at 1000 Hz (6001 time steps), 22 ProDMP parameters (10 basis functions + goal per DoF)
predicted by a 10-128-22 MLP from a random input. Passes, each timed with autograd recording as in training:

* fp     forward, initial conditions fixed;
* fp_ic  forward with new initial conditions (position, velocity, time) per batch element every call;
* bp     forward + backward of an MSE loss to the MLP weights;
* bp_ic  the same with new initial conditions.

Methods: `prodmp` (mpil.mp.ProDMP with its basis precomputed for the fixed time grid), `dmp_euler`
(mpil.mp.DMP, explicit Euler on the same grid) and `floor`, a bare einsum of the precomputed position and
velocity basis with the same parameters plus a precomputed offset: the least work that yields the same output
(checked against ProDMP before timing).
"""

from __future__ import annotations

import platform
import statistics
import time
from collections.abc import Callable
from pathlib import Path

import torch
from torch import nn

from mpil.io import write_json_atomic
from mpil.mp import DMP, ProDMP, validation

HYPERPARAMS = dict(num_dof=2, num_basis=10, tau=6.0, alpha=25.0, alpha_phase=2.0, duration=6.0, basis_width=2.0)
PASSES = ("fp", "fp_ic", "bp", "bp_ic")


def median_ms(fn: Callable[[], None], repeats: int) -> float:
    """Median wall time of `repeats` calls of `fn` in ms, after one warm-up call."""
    fn()  # warm-up
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return 1e3 * statistics.median(times)


Outputs = tuple[torch.Tensor, torch.Tensor]


def _pipelines(batch: int, generator: torch.Generator) -> dict[str, Callable[[bool], Outputs]]:
    prodmp, dmp = ProDMP(**HYPERPARAMS), DMP(**HYPERPARAMS)
    times = torch.linspace(0.0, HYPERPARAMS["duration"], 6001)
    basis = prodmp.basis(times)
    net = nn.Sequential(nn.Linear(10, 128), nn.ReLU(), nn.Linear(128, prodmp.num_params))
    x = torch.randn(batch, 10, generator=generator)
    fixed = (0.0, torch.randn(batch, 2, generator=generator), torch.randn(batch, 2, generator=generator))

    def initial(new: bool) -> tuple[torch.Tensor, ...]:
        if not new:
            return fixed
        return (torch.zeros(batch), torch.randn(batch, 2), torch.randn(batch, 2))

    # floor: precomputed [pos; vel] basis and offset for the fixed initial state
    feats = prodmp.features(basis, init_time=fixed[0], init_pos=fixed[1], init_vel=fixed[2])
    floor_basis = torch.stack([feats.pos_basis, feats.vel_basis], 0)  # (2, T, K)
    # offsets stored in the (batch, 2, D, T) memory layout the einsum writes, so the add runs contiguously
    floor_offset = torch.stack([feats.pos_offset, feats.vel_offset], 1).transpose(-1, -2).contiguous()

    def run_prodmp(new_ic: bool) -> Outputs:
        t_b, y_b, v_b = initial(new_ic)
        traj = prodmp.trajectory(net(x), basis, init_time=t_b, init_pos=y_b, init_vel=v_b)
        return traj.pos, traj.vel

    def run_dmp(new_ic: bool) -> Outputs:
        _, y_b, v_b = initial(new_ic)
        traj = dmp.trajectory(net(x), times, init_pos=y_b, init_vel=v_b, method="euler")
        return traj.pos, traj.vel

    def run_floor(new_ic: bool) -> Outputs:
        theta = net(x).unflatten(-1, (2, prodmp.num_basis + 1))
        pos, vel = (torch.einsum("ptk,bdk->bpdt", floor_basis, theta) + floor_offset).transpose(-1, -2).unbind(1)
        return pos, vel

    with torch.no_grad():
        ref, got = torch.cat(run_prodmp(False)), torch.cat(run_floor(False))
        if not torch.allclose(ref, got, rtol=1e-4, atol=1e-5):
            raise RuntimeError("benchmark floor does not reproduce the ProDMP output")
    return {"prodmp": run_prodmp, "dmp_euler": run_dmp, "floor": run_floor}


def run_mp_benchmark(out: Path, repeats: int = 20, batches: tuple[int, ...] = (1, 64), seed: int = 0) -> dict:
    """Time every method and pass at each batch size; print a table and write JSON to `out`.

    The Euler DMP is timed with max(3, repeats // 4) repeats (one call takes a few hundred ms).
    Returns the JSON payload: {"results": [{"method", "pass", "batch", "ms"}, ...], "speedup": ..., ...}.
    """
    if repeats < 1:
        raise ValueError(f"repeats must be >= 1, got {repeats}")
    torch.manual_seed(seed)
    generator = torch.Generator().manual_seed(seed)
    results = []
    with validation(False):  # time the math, not the argument checks
        for batch in batches:
            pipelines = _pipelines(batch, generator)
            for name, run in pipelines.items():
                n = max(3, repeats // 4) if name == "dmp_euler" else repeats
                for pass_name in PASSES:
                    new_ic, backward = pass_name.endswith("_ic"), pass_name.startswith("bp")

                    def step() -> None:
                        pos, vel = run(new_ic)
                        if backward:
                            (pos.square().mean() + vel.square().mean()).backward()

                    results.append({"method": name, "pass": pass_name, "batch": batch, "ms": median_ms(step, n)})
    ms = {(r["method"], r["pass"], r["batch"]): r["ms"] for r in results}
    speedup = {
        f"{p}@{b}": {"vs_dmp_euler": ms["dmp_euler", p, b] / ms["prodmp", p, b],
                     "vs_floor": ms["prodmp", p, b] / ms["floor", p, b]}
        for b in batches for p in PASSES
    }
    payload = {
        "benchmark": "mp (Table 3.1 workload)",
        "config": {**HYPERPARAMS, "time_steps": 6001, "mlp": [10, 128, 22], "repeats": repeats},
        "machine": {"cpu": platform.processor() or platform.machine(), "threads": torch.get_num_threads(),
                    "torch": torch.__version__},
        "results": results,
        "speedup": speedup,
    }
    write_json_atomic(out, payload)
    print(_table(ms, batches, speedup))
    return payload


def _table(ms: dict, batches: tuple[int, ...], speedup: dict) -> str:
    lines = [f"{'batch':>5} {'pass':>6} {'prodmp ms':>10} {'dmp_euler ms':>13} {'floor ms':>9} "
             f"{'DMP/ProDMP':>11} {'ProDMP/floor':>13}"]
    for b in batches:
        for p in PASSES:
            s = speedup[f"{p}@{b}"]
            lines.append(f"{b:>5} {p:>6} {ms['prodmp', p, b]:>10.3f} {ms['dmp_euler', p, b]:>13.1f} "
                         f"{ms['floor', p, b]:>9.3f} {s['vs_dmp_euler']:>10.0f}x {s['vs_floor']:>12.2f}x")
    return "\n".join(lines)
