"""`mpil bench mp`: the trajectory-generation workload of Table 3.1, ProDMP against its floor and its baselines.

Workload: 2 DoF, 6 s at 1000 Hz (6001 time steps), 22 ProDMP parameters (10 basis functions + goal per DoF)
predicted by a 10-128-22 MLP from a random input. Passes, each timed with autograd recording as in training:

* fp     forward, boundary states fixed (init_time 0, one position and velocity per batch element);
* fp_ic  forward with new boundary states every call: a random init_time in [0, 6) s, position and velocity
         per batch element (the grid stays [0, 6] s: before init_time the closed form continues backwards, which costs
         the same);
* bp     forward + backward to the MLP weights of fixed upstream gradients dL/dpos, dL/dvel (drawn once per
         batch size): what a loss hands the trajectory layer, without the loss itself. A loss over the 1.5 M
         outputs of batch 64 costs the same for every method and, on a memory-bound CPU, more than the layer
         (an MSE, `square().mean()`, ~10 passes over the outputs: ~6.4 ms of CPU on the 2-core development
         machine, against ~2.5 ms for ProDMP's own backward); it would only add one constant to every column;
* bp_ic  the same with new initial conditions.

Methods, all on the same grid and parameters, in one process:

* `prodmp_basis`   mpil.mp.ProDMP with `basis(times)` precomputed once (the initial-condition terms folded in);
* `prodmp_times`   the same with the plain `times` tensor, evaluated every call (at batch 1 from the table
                   contracted with the parameters, at batch 64 the basis and its product);
* `prodmp_basis_compiled`  the precomputed-basis path after `ProDMP.compile()` (only with `compile=True`:
                   each new signature compiles once, ~3-60 s; the first call's wall and CPU time are
                   recorded in `compile_first_call`);
* `floor`          the MLP and one bare einsum of the same precomputed position and velocity basis with its
                   parameters, into the same output shapes and memory layout (checked against ProDMP from rest,
                   where the initial-condition terms vanish): the least work any method must do;
                   `floor_no_mlp` the einsum alone on fixed parameters;
* `dmp_euler`      mpil.mp.DMP, explicit Euler on the grid (from the grid start: its IC passes draw new
                   positions and velocities);
* `mp_pytorch_prodmp`, `mp_pytorch_dmp`  mp_pytorch 0.1.4's ProDMP and Euler DMP (when the `bench` extra is
                   installed), its ProDMP table at its default step dt = 0.01 (the cost of its lookup does not
                   depend on the step; dt = 0.001 takes a minute to build), times and initial conditions set
                   once in the fixed passes.

All timings run on `threads` torch threads, interleaved round-robin (`mpil.bench.timing`), with the load
average recorded; compare methods by the ratios of their medians within one run.
"""

from __future__ import annotations

import importlib.util
import os
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import torch
from torch import nn

from mpil.bench.timing import finish_machine_info, interleave, load_average, machine_info, pinned_threads
from mpil.bench.timing import median_ms  # noqa: F401  (re-exported: other benchmarks import it from here)
from mpil.io import write_json_atomic
from mpil.mp import DMP, BoundaryState, ProDMP, TimeBasis, validation

HYPERPARAMS: dict[str, Any] = dict(num_dof=2, num_basis=10, tau=6.0, alpha=25.0, alpha_phase=2.0, duration=6.0,
                                   basis_width=2.0)
TIME_STEPS = 6001
PASSES = ("fp", "fp_ic", "bp", "bp_ic")
MP_PYTORCH_DT = 0.01
# the Euler loops' backward takes 10 s (mpil) and 70 s (mp_pytorch) per call at batch 64: timed at batch 1 only
SLOW_BACKWARD = ("dmp_euler", "mp_pytorch_dmp")

Outputs = tuple[torch.Tensor, torch.Tensor]
Pipeline = Callable[[bool], Outputs]


def has_mp_pytorch() -> bool:
    """Whether the optional `bench` extra (mp_pytorch 0.1.4) is importable."""
    return importlib.util.find_spec("mp_pytorch") is not None


class _Inputs:
    """The network, its input and the initial conditions of one batch size; new ones drawn per IC call."""

    def __init__(self, batch: int, num_params: int, generator: torch.Generator) -> None:
        self.batch, self.generator = batch, generator
        self.net = nn.Sequential(nn.Linear(10, 128), nn.ReLU(), nn.Linear(128, num_params))
        self.x = torch.randn(batch, 10, generator=generator)
        self.fixed = BoundaryState(torch.zeros(batch), torch.randn(batch, 2, generator=generator),
                                   torch.randn(batch, 2, generator=generator))
        # the upstream gradients of the backward passes, of the scale of an MSE's (2 y / N)
        scale = 1.0 / (batch * TIME_STEPS * 2)
        self.grads = tuple(scale * torch.randn(batch, TIME_STEPS, 2, generator=generator) for _ in range(2))

    def initial(self, new: bool) -> BoundaryState:
        if not new:
            return self.fixed
        g, b, duration = self.generator, self.batch, HYPERPARAMS["duration"]
        return BoundaryState(torch.rand(b, generator=g) * duration, torch.randn(b, 2, generator=g),
                             torch.randn(b, 2, generator=g))


def _mpil_pipelines(inputs: _Inputs, times: torch.Tensor, compiled: bool = False,
                    prodmp_class: type = ProDMP) -> dict[str, Pipeline]:
    prodmp, dmp = prodmp_class(**HYPERPARAMS), DMP(**HYPERPARAMS)
    basis = prodmp.basis(times)
    net, x = inputs.net, inputs.x

    def run_prodmp(grid: torch.Tensor | TimeBasis, mp: ProDMP = prodmp) -> Pipeline:
        def run(new_ic: bool) -> Outputs:
            state = inputs.initial(new_ic)
            # the fixed boundary is at the start (a number: ProDMP's cheaper path)
            init_time: torch.Tensor | float = state.init_time if new_ic else 0.0
            traj = mp.trajectory(net(x), grid, init_time=init_time, init_pos=state.init_pos, init_vel=state.init_vel)
            return traj.pos, traj.vel
        return run

    def run_dmp(new_ic: bool) -> Outputs:
        state = inputs.initial(new_ic)
        traj = dmp.trajectory(net(x), times, init_pos=state.init_pos, init_vel=state.init_vel, method="euler")
        return traj.pos, traj.vel

    # floor: the [pos; vel] basis rows (2, T, K), contracted with the parameters in one einsum that writes the
    # (batch, D, 2, T) layout ProDMP returns; no initial-condition terms, so it matches ProDMP from rest
    rows = (basis.values[:2] * prodmp.param_scale.to(times.dtype)).contiguous()
    k = prodmp.num_basis + 1
    fixed_params = net(x).detach().requires_grad_()

    def floor(params: torch.Tensor) -> Outputs:
        out = torch.einsum("ptk,bdk->bdpt", rows, params.unflatten(-1, (2, k)))
        return out[:, :, 0].transpose(-1, -2), out[:, :, 1].transpose(-1, -2)

    pipelines = {"prodmp_basis": run_prodmp(basis), "prodmp_times": run_prodmp(times),
                 "floor": lambda new_ic: floor(net(x)), "floor_no_mlp": lambda new_ic: floor(fixed_params),
                 "dmp_euler": run_dmp}
    if compiled:
        pipelines["prodmp_basis_compiled"] = run_prodmp(basis, ProDMP(**HYPERPARAMS, compile=True))
    with torch.no_grad():
        ref = torch.cat(pipelines["prodmp_basis"](False))
        if not torch.allclose(ref, torch.cat(pipelines["prodmp_times"](False)), rtol=1e-4, atol=1e-5):
            raise RuntimeError("the plain-times ProDMP does not reproduce the precomputed-basis output")
        rest = prodmp.trajectory(net(x), basis, init_pos=torch.zeros(inputs.batch, 2))
        if not torch.allclose(torch.cat([rest.pos, rest.vel]), torch.cat(floor(net(x))), rtol=1e-4, atol=1e-5):
            raise RuntimeError("the benchmark floor does not reproduce ProDMP from rest")
    return pipelines


def _mp_pytorch_pipelines(inputs: _Inputs, times: torch.Tensor, reference: Pipeline) -> dict[str, Pipeline]:
    from mp_pytorch.mp import MPFactory

    hp = HYPERPARAMS
    args = dict(num_basis=hp["num_basis"], basis_bandwidth_factor=hp["basis_width"], num_basis_outside=0,
                alpha=hp["alpha"], alpha_phase=hp["alpha_phase"], dt=MP_PYTORCH_DT)
    prodmp = MPFactory.init_mp("prodmp", args, num_dof=hp["num_dof"], tau=hp["tau"])
    dmp = MPFactory.init_mp("dmp", args, num_dof=hp["num_dof"], tau=hp["tau"])
    net, x = inputs.net, inputs.x

    def runner(mp: Any, with_time: bool) -> Pipeline:
        mp.update_inputs(times=times, params=net(x).detach(), **inputs.fixed._asdict())

        def run(new_ic: bool) -> Outputs:
            if new_ic:
                state = inputs.initial(True)
                if not with_time:  # its DMP starts at the grid start
                    state = state._replace(init_time=torch.zeros_like(state.init_time))
                mp.update_inputs(times=times, params=net(x), **state._asdict())
            else:  # times and initial conditions stay set: only the parameters change
                mp.update_inputs(params=net(x))
            return mp.get_traj_pos(), mp.get_traj_vel()
        return run

    pipelines = {"mp_pytorch_prodmp": runner(prodmp, True), "mp_pytorch_dmp": runner(dmp, False)}
    with torch.no_grad():  # the same workload: its linear table interpolation agrees to ~1e-3
        ref, got = torch.cat(reference(False)), torch.cat(pipelines["mp_pytorch_prodmp"](False))
        if not torch.allclose(ref, got, rtol=1e-2, atol=1e-2 * float(ref.abs().max())):
            raise RuntimeError("mp_pytorch's ProDMP does not reproduce the mpil ProDMP output on the workload")
    return pipelines


def _case(run: Pipeline, pass_name: str, grads: tuple[torch.Tensor, ...]) -> Callable[[], None]:
    new_ic, backward = pass_name.endswith("_ic"), pass_name.startswith("bp")

    def step() -> None:
        pos, vel = run(new_ic)
        if backward:
            torch.autograd.backward([pos, vel], list(grads))
    return step


def _first_call(step: Callable[[], None]) -> dict[str, float]:
    """Wall and CPU seconds of one call: the CPU of this process and of its finished children (inductor's
    compile workers stay alive, so their CPU is missed: read the wall time as the cost of compiling)."""
    start, cpu = time.perf_counter(), os.times()
    step()
    end = os.times()
    used = sum(getattr(end, f) - getattr(cpu, f) for f in ("user", "system", "children_user", "children_system"))
    return {"wall_s": time.perf_counter() - start, "cpu_s": used}


def run_mp_benchmark(out: Path, *, repeats: int = 10, rounds: int = 3, batches: tuple[int, ...] = (1, 64),
                     threads: int = 1, seed: int = 0, mp_pytorch: bool | None = None, compiled: bool = False) -> dict:
    """Time every method and pass at each batch size; print a table and write JSON to `out`.

    Every case runs `repeats` times per round for `rounds` interleaved rounds (cases slower than 0.3 s / repeats
    fewer times per round). `mp_pytorch`: time mp_pytorch 0.1.4 too (default: when it is installed).
    `compiled`: also time the precomputed-basis path after `ProDMP.compile()`, its first call per pass and batch
    (the compilation) recorded apart, before the timed rounds.
    Returns the JSON payload: {"results": [{"method", "pass", "batch", "median_ms", "q1_ms", ...}, ...],
    "ratios": {...}, "machine": {..., "threads", "load_average_before", "load_average_after"},
    "compile_first_call": {"fp@1": {"wall_s", "cpu_s"}, ...}, ...}.
    """
    if repeats < 1 or rounds < 1:
        raise ValueError(f"repeats and rounds must be >= 1, got {repeats} and {rounds}")
    use_mp_pytorch = has_mp_pytorch() if mp_pytorch is None else mp_pytorch
    if use_mp_pytorch and not has_mp_pytorch():
        raise ValueError("mp_pytorch is not installed: pip install 'mpil[bench]' (mp_pytorch==0.1.4)")
    with pinned_threads(threads), validation(False):  # time the math, not the argument checks
        info = machine_info()
        torch.manual_seed(seed)
        generator = torch.Generator().manual_seed(seed)
        times = torch.linspace(0.0, HYPERPARAMS["duration"], TIME_STEPS)
        cases, keys, first_calls = {}, {}, {}
        for batch in batches:
            inputs = _Inputs(batch, ProDMP(**HYPERPARAMS).num_params, generator)
            pipelines = _mpil_pipelines(inputs, times, compiled)
            if use_mp_pytorch:
                pipelines |= _mp_pytorch_pipelines(inputs, times, pipelines["prodmp_basis"])
            for method, run in pipelines.items():
                for pass_name in PASSES:
                    if method in SLOW_BACKWARD and batch > 1 and pass_name.startswith("bp"):
                        continue
                    name = f"{method}/{pass_name}/{batch}"
                    cases[name], keys[name] = _case(run, pass_name, inputs.grads), (method, pass_name, batch)
                    if method == "prodmp_basis_compiled":
                        first_calls[f"{pass_name}@{batch}"] = _first_call(cases[name])
        # the repeats per round from each case's second call: the first pays one-time costs (torch's first
        # backward with given gradients imports sympy, 0.3-0.6 s), which left a case one repeat per round
        timings = interleave(cases, rounds=rounds, repeats=repeats, budget_s=0.3, warmup=2)
        info = finish_machine_info(info)
    results = [{"method": m, "pass": p, "batch": b, **timings[name]} for name, (m, p, b) in keys.items()]
    ratios = {}
    for key in ("median_ms", "cpu_median_ms"):
        ms = {(r["method"], r["pass"], r["batch"]): r[key] for r in results}
        ratios[key] = {f"{p}@{b}": _ratios(ms, p, b) for b in batches for p in PASSES}
    payload = {
        "benchmark": "mp (Table 3.1 workload)",
        "command": f"mpil bench mp --threads {threads} --repeats {repeats} --rounds {rounds}"
                   + (" --compile" if compiled else ""),
        "config": {**HYPERPARAMS, "time_steps": TIME_STEPS, "mlp": [10, 128, 22], "repeats": repeats,
                   "rounds": rounds, "batches": list(batches), "seed": seed,
                   "backward": "fixed upstream gradients of pos and vel (no loss)",
                   "mp_pytorch": {"version": "0.1.4", "table_dt": MP_PYTORCH_DT} if use_mp_pytorch else None},
        "machine": info,
        "results": results,
        "ratios": ratios["median_ms"],  # of the wall-clock medians
        "cpu_ratios": ratios["cpu_median_ms"],  # of the thread CPU-time medians
        "compile_first_call": first_calls,
    }
    write_json_atomic(out, payload)
    print(format_table(payload))
    return payload


def _ratios(ms: dict, p: str, b: int) -> dict[str, float]:
    """Time ratios of one pass and batch: the ProDMP paths over the floor, the baselines over them."""
    get = lambda m: ms.get((m, p, b))  # noqa: E731
    pairs = {"prodmp_basis_over_floor": ("prodmp_basis", "floor"),
             "prodmp_basis_over_floor_no_mlp": ("prodmp_basis", "floor_no_mlp"),
             "prodmp_times_over_floor": ("prodmp_times", "floor"),
             "prodmp_basis_compiled_over_floor": ("prodmp_basis_compiled", "floor"),
             "prodmp_basis_over_prodmp_basis_compiled": ("prodmp_basis", "prodmp_basis_compiled"),
             "dmp_euler_over_prodmp_basis": ("dmp_euler", "prodmp_basis"),
             "mp_pytorch_prodmp_over_prodmp_basis": ("mp_pytorch_prodmp", "prodmp_basis"),
             "mp_pytorch_prodmp_over_prodmp_times": ("mp_pytorch_prodmp", "prodmp_times"),
             "mp_pytorch_dmp_over_prodmp_basis": ("mp_pytorch_dmp", "prodmp_basis")}
    return {name: x / y for name, (a, c) in pairs.items() if (x := get(a)) is not None and (y := get(c)) is not None}


def format_table(payload: dict) -> str:
    """The printed table: wall median ms [q1, q3] and CPU median ms per method, pass and batch, then ratios."""
    info = payload["machine"]
    methods = list(dict.fromkeys(r["method"] for r in payload["results"]))
    loads = ["/".join(f"{x:.1f}" for x in info.get(k, [])) or "n/a" for k in ("load_average_before",
                                                                               "load_average_after")]
    lines = [f"{info['cpu']}, {info['cores']} cores, {info['threads']} torch thread(s), load {loads[0]} before, "
             f"{loads[1]} after; wall median ms [q1, q3] | CPU median ms",
             f"{'batch':>5} {'pass':>6} " + " ".join(f"{m:>28}" for m in methods)]
    cell = {(r["method"], r["pass"], r["batch"]): r for r in payload["results"]}
    for b in payload["config"]["batches"]:
        for p in PASSES:
            row = [f"{c['median_ms']:.3f} [{c['q1_ms']:.2f}, {c['q3_ms']:.2f}] | {c['cpu_median_ms']:.3f}"
                   if (c := cell.get((m, p, b))) else "-" for m in methods]
            lines.append(f"{b:>5} {p:>6} " + " ".join(f"{c:>28}" for c in row))
    lines.append("ratios of the wall (CPU) medians")
    for key, ratios in payload["ratios"].items():
        cpu = payload["cpu_ratios"][key]
        lines.append(f"  {key:>9} " + ", ".join(f"{name} {v:.2f} ({cpu[name]:.2f})" for name, v in ratios.items()))
    if payload.get("compile_first_call"):
        calls = payload["compile_first_call"].items()
        lines.append("first call of prodmp_basis_compiled (compiling), wall s (CPU s of this process): "
                     + ", ".join(f"{key} {c['wall_s']:.1f} ({c['cpu_s']:.1f})" for key, c in calls))
    return "\n".join(lines)


def profile_backward(batch: int = 64, *, rounds: int = 3, repeats: int = 10, seed: int = 0,
                     mp_pytorch: bool | None = None) -> dict:
    """What the backward pass of the workload costs, by part (thread CPU-time medians in ms, one thread).

    Per method (the precomputed-basis ProDMP, the floor, mp_pytorch's ProDMP where installed): `fixed` the `bp`
    step as `run_mp_benchmark` times it (fixed upstream gradients), `mse` the same step with the loss
    `pos.square().mean() + vel.square().mean()` backpropagated instead, and `loss_alone` that loss's forward
    and backward on the method's (detached) outputs. Then torch.profiler's top operators by self CPU time of
    ProDMP's `fixed` and `mse` steps. Prints the figures and returns them.
    """
    from torch.profiler import ProfilerActivity, profile

    use_mp_pytorch = has_mp_pytorch() if mp_pytorch is None else mp_pytorch
    with pinned_threads(1), validation(False):
        torch.manual_seed(seed)
        generator = torch.Generator().manual_seed(seed)
        times = torch.linspace(0.0, HYPERPARAMS["duration"], TIME_STEPS)
        inputs = _Inputs(batch, ProDMP(**HYPERPARAMS).num_params, generator)
        pipelines = _mpil_pipelines(inputs, times)
        methods = {"prodmp_basis": pipelines["prodmp_basis"], "floor": pipelines["floor"]}
        if use_mp_pytorch:
            methods["mp_pytorch_prodmp"] = _mp_pytorch_pipelines(inputs, times, pipelines["prodmp_basis"])[
                "mp_pytorch_prodmp"]

        def mse_step(run: Pipeline) -> Callable[[], None]:
            def step() -> None:
                pos, vel = run(False)
                (pos.square().mean() + vel.square().mean()).backward()
            return step

        def loss_alone(run: Pipeline) -> Callable[[], None]:
            pos, vel = (y.detach().requires_grad_() for y in run(False))
            return lambda: (pos.square().mean() + vel.square().mean()).backward()

        cases = {}
        for method, run in methods.items():
            cases[f"{method}/fixed"] = _case(run, "bp", inputs.grads)
            cases[f"{method}/mse"] = mse_step(run)
            cases[f"{method}/loss_alone"] = loss_alone(run)
        timings = interleave(cases, rounds=rounds, repeats=repeats)
        load = load_average()
        tables = {}
        for name in ("prodmp_basis/fixed", "prodmp_basis/mse"):
            with profile(activities=[ProfilerActivity.CPU]) as prof:
                for _ in range(repeats):
                    cases[name]()
            tables[name] = prof.key_averages().table(sort_by="self_cpu_time_total", row_limit=10)
    result: dict[str, Any] = {"batch": batch, "load_average_after": load,
                              "cpu_median_ms": {name: t["cpu_median_ms"] for name, t in timings.items()}}
    for name, ms in result["cpu_median_ms"].items():
        print(f"{name:>32} {ms:8.3f} ms CPU")
    for name, table in tables.items():
        print(f"torch.profiler, {name} ({repeats} steps; the profiler's own overhead inflates small operators):")
        print(table)
    return result


def compare_prodmp(before: Path, *, rounds: int = 10, repeats: int = 10, seed: int = 0,
                   mp_pytorch: bool | None = None) -> dict:
    """Before/after of the ProDMP layer in one process, so that both see the same machine.

    `before` is another version's mpil/mp/prodmp.py (e.g. `git show REV:mpil/mp/prodmp.py > before.py`),
    loaded as a module. Its ProDMP and this one run the workload's precomputed-basis (batch 1 and 64) and
    plain-`times` (batch 1) paths in every pass, interleaved in shuffled rounds with the floor and, where
    installed, mp_pytorch's ProDMP, on one thread. Prints the thread CPU-time medians (ms) side by side with the
    targets' ratios and returns {"cpu_median_ms": {"before/prodmp_times/bp_ic/1": ..., ...}, "load_average": [
    before, after]}.
    """
    spec = importlib.util.spec_from_file_location("prodmp_before", before)
    assert spec is not None and spec.loader is not None, f"{before}: not loadable as a Python module"
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    use_mp_pytorch = has_mp_pytorch() if mp_pytorch is None else mp_pytorch
    with pinned_threads(1), validation(False):
        load = [load_average()]
        torch.manual_seed(seed)
        generator = torch.Generator().manual_seed(seed)
        times = torch.linspace(0.0, HYPERPARAMS["duration"], TIME_STEPS)
        cases = {}
        for batch in (1, 64):
            inputs = _Inputs(batch, ProDMP(**HYPERPARAMS).num_params, generator)
            after = _mpil_pipelines(inputs, times)
            runs = {"floor": after["floor"]}
            for tag, pipelines in (("before", _mpil_pipelines(inputs, times, prodmp_class=module.ProDMP)),
                                   ("after", after)):
                runs[f"{tag}/prodmp_basis"] = pipelines["prodmp_basis"]
                if batch == 1:
                    runs[f"{tag}/prodmp_times"] = pipelines["prodmp_times"]
            if use_mp_pytorch:
                runs["mp_pytorch_prodmp"] = _mp_pytorch_pipelines(inputs, times, after["prodmp_basis"])[
                    "mp_pytorch_prodmp"]
            for name, run in runs.items():
                for pass_name in PASSES:
                    cases[f"{name}/{pass_name}/{batch}"] = _case(run, pass_name, inputs.grads)
        timings = interleave(cases, rounds=rounds, repeats=repeats, budget_s=0.3, warmup=2)
        load.append(load_average())
    cpu = {name: t["cpu_median_ms"] for name, t in timings.items()}
    print(f"thread CPU medians, ms, {rounds} interleaved rounds; load average {load[0]} before, {load[1]} after")
    for name in cpu:
        if name.startswith("before/"):
            rest = name[len("before/"):]
            print(f"  {rest:>24} before {cpu[name]:8.3f}  after {cpu['after/' + rest]:8.3f}  "
                  f"after/before {cpu['after/' + rest] / cpu[name]:.3f}")
    for tag in ("before", "after"):
        get = lambda method, p, b: cpu[f"{method}/{p}/{b}"]  # noqa: E731
        basis, plain = get(f"{tag}/prodmp_basis", "fp", 1), get(f"{tag}/prodmp_times", "fp", 1)
        gap = get(f"{tag}/prodmp_basis", "fp_ic", 64) / get("floor", "fp_ic", 64)
        line = f"  {tag}: fp_ic@64 precomputed / floor {gap:.3f}, (plain - precomputed) / precomputed at fp@1 " \
               f"{(plain - basis) / basis:.2f}"
        if use_mp_pytorch:
            line += ", mp_pytorch / plain at batch 1: " + ", ".join(
                f"{p} {get('mp_pytorch_prodmp', p, 1) / get(f'{tag}/prodmp_times', p, 1):.2f}" for p in PASSES)
            line += ", mp_pytorch / precomputed at batch 64: " + ", ".join(
                f"{p} {get('mp_pytorch_prodmp', p, 64) / get(f'{tag}/prodmp_basis', p, 64):.1f}"
                for p in ("bp", "bp_ic"))
        print(line)
    return {"cpu_median_ms": cpu, "load_average": load}
