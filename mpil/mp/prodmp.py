"""ProDMP: the closed-form solution of the DMP ODE as a linear basis model (Sec. 3.2-3.3, Eq. 3.1-3.20).

In scaled time s = t / tau the DMP of Eq. 2.1 reads y'' = alpha (alpha/4 (g - y) - y') + x(s) phi(x(s))^T w
(primes are d/ds). Its solution through the state (y_b, dy_b/dt) at any time t_b is (Eq. 3.16-3.17)

    y(s) = xi_1(s) y_b + xi_2(s) tau dy_b + H(s)^T [w; g],   H(s) = Phi(s) - xi_1(s) Phi(s_b) - xi_2(s) Phi'(s_b),

where Phi = [Phi_w, Phi_g] is the particular solution from rest at s = 0 (Eq. 3.10) and xi_1, xi_2 the
homogeneous solutions matched to the boundary state (Eq. 3.18):

* Phi_w(s) = int_0^s k(s - u) x(u) phi(u) du with the Green's function k(d) = d exp(-alpha d / 2) (Eq. 3.8-3.10
  in convolution form), integrated once on a fine grid and interpolated between its nodes (`mpil.mp._basis_table`:
  the quadrature, the Hermite tables, their evaluation and the fast products); Phi_w'' from the ODE itself.
* Phi_g, xi_1, xi_2 in closed form, the latter in Delta = s - s_b (no division by the Wronskian e^{-alpha s_b}).
* With a precomputed basis the initial-condition terms fold into the basis contraction (`_FOLD_LIMIT`): with
  h = alpha / 2 and a fixed reference s_r, c_1 xi_1 + c_2 xi_2 = e^{-h (s - s_r)} (a_0 + a_1 (s - s_r)) with
  per-element coefficients a_0, a_1, so [Phi | E | F], E = e^{-h (s - s_r)}, F = (s - s_r) E (closed form), is
  one shared basis and the whole trajectory one matrix product with [w; g; a_0; a_1] for any boundary states.
  From a boundary at the number 0 the same columns with s_r = 0, E_0 = e^{-h s}, F_0 = s E_0, join the
  float32 contraction of plain times (`BasisTable.contracted`), so that the whole trajectory is one contraction.

The boundary state (t_b, y_b, dy_b/dt) is what the public methods take as init_time, init_pos and init_vel
(`BoundaryState`); the code keeps the equations' symbols.

Parameter layout (flat, DoF-major): [w_1..w_B, g] for DoF 1, then DoF 2, ...; with `init_pos_in_params` the
D initial positions come first: [y_b (D), blocks...]. Units follow the space (rad, m, px); times in s.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Any, NamedTuple

import torch
from torch import Tensor

from mpil.mp._basis_table import (MAX_TABLE_ENTRIES, BasisTable, buffer_as, folded_products, integrate_forcing,
                                  orders_product)
from mpil.mp._checks import (as_tensor, check_count, check_not_before, check_positive, check_same_dtype, check_times,
                             check_trailing, check_within)
from mpil.mp.basis import NormalizedRBF
from mpil.mp.differences import finite_difference_velocity
from mpil.mp.linear import Features, LinearMP, Trajectory, ridge_solve
from mpil.mp.phase import ExponentialPhase

# auto_scale_basis takes the column peaks over s = t / tau in [0, 6] whatever the duration: the range of
# mp_pytorch 0.1.4's pre-computed table (pre_compute_length_factor), so its auto-scaled parameters carry over
_SCALE_RANGE = 6.0
# a precomputed basis folds the IC terms (module docstring) while h * duration / tau <= _FOLD_LIMIT: the shared
# columns and the coefficients stay within e^{+-_FOLD_LIMIT / 2}, and since a_0 E and a_1 F partly cancel their
# sum carries ~(1 + h |s_b - s_r| + h |s - s_r|) <= 1 + _FOLD_LIMIT rounding errors of the boundary mismatch
# (float32: ~5e-7 relative at alpha = 25 over [0, tau], against ~1e-7 per element); beyond, or with
# basis(times, fold=False) and for plain times, the xi terms are formed per batch element in Delta = s - s_b
_FOLD_LIMIT = 16.0


class TimeBasis(NamedTuple):
    """ProDMP basis evaluated at T query times; pass it instead of `times` to reuse it across calls.

    times (..., T) in s; values (..., 3, T, B+1): Phi, dPhi/dt (1/s) and d2Phi/dt2 (1/s^2), goal column last.
    rows (..., 3, T, B+3): the same with the two shared initial-condition columns E, F appended (see the module
    docstring), `values` being a view of it; None where the ProDMP does not fold (`_FOLD_LIMIT`).
    """

    times: Tensor
    values: Tensor
    rows: Tensor | None = None



class ProDMP(LinearMP[TimeBasis]):
    """Probabilistic Dynamic Movement Primitive (closed-form DMP) for `num_dof` DoFs.

    Args:
        num_dof: number of DoFs D.
        num_basis: weight basis functions B per DoF (each DoF has B weights and one goal).
        tau: time constant (s); the basis centres span [0, tau].
        alpha: spring-damper gain (beta = alpha / 4, critically damped).
        alpha_phase: decay rate of the phase x = exp(-alpha_phase t / tau).
        duration: end of the covered time range (s), default tau. Any length works; the table grows with it.
        basis_width: RBF bandwidth factor. num_basis_outside: extra centres beyond [0, tau].
        weights_scale, goal_scale: fixed multipliers (> 0) of the weights and the goal (a parameter scaling
            that keeps network outputs O(1)).
        auto_scale_basis: also divide each weight column by its peak Phi_w and the goal column by its peak
            Phi_g over t in [0, 6 tau] (mp_pytorch 0.1.4's convention), whatever `duration`, so every
            parameter moves the trajectory by at most its scale and means the same for every duration.
        relative_goal: the goal is relative to the initial position: g_eff = goal_scale g + y_b.
        init_pos_in_params: the initial position y_b is part of the (random) parameter vector, in front.
        grid_step: step of the internal grid in s = t / tau; default resolves the narrowest RBF and 1/alpha.
        compile: run `trajectory` compiled (`compile()`); off by default, so that no call waits for a compiler.

    `trajectory`, `features`, `sample`, `cov`, `std`, `step_marginals`, `log_prob` and `condition` accept
    `times` as a tensor (..., T) or as the `TimeBasis` returned by `basis(times)`; the pair methods take the
    time grid as a tensor. Times, parameters and initial conditions share one dtype.
    Initial conditions: init_time (s, a number or (...,)), init_pos (..., D), init_vel (..., D) in units/s,
    default zero velocity. Times must not lie before init_time (a value check).
    """

    param_scale: Tensor  # (B+1,): the fixed multipliers of the weights and the goal, auto-scaled or not
    _fold_m0: Tensor
    _fold_m1: Tensor
    _rest_map_single: Tensor

    def __init__(self, num_dof: int, num_basis: int, *, tau: float = 1.0, alpha: float = 25.0,
                 alpha_phase: float = 3.0, duration: float | None = None, basis_width: float = 3.0,
                 num_basis_outside: int = 0, weights_scale: float = 1.0, goal_scale: float = 1.0,
                 auto_scale_basis: bool = False, relative_goal: bool = False, init_pos_in_params: bool = False,
                 grid_step: float | None = None, compile: bool = False) -> None:
        super().__init__()
        self.num_dof = check_count("num_dof", num_dof)
        self.num_basis = check_count("num_basis", num_basis)
        self.tau = check_positive("tau", tau)
        self.alpha = check_positive("alpha", alpha)
        self.alpha_phase = check_positive("alpha_phase", alpha_phase)
        self.duration = check_positive("duration", tau if duration is None else duration)
        self.relative_goal = bool(relative_goal)
        self.init_pos_in_params = bool(init_pos_in_params)
        self.phase = ExponentialPhase(self.tau, self.alpha_phase)
        self.rbf = NormalizedRBF(num_basis, self.phase, basis_width, num_basis_outside)
        k = num_basis + 1
        self.num_params = num_dof * k + (num_dof if init_pos_in_params else 0)

        s_max = self.duration / self.tau
        if grid_step is None:
            rbf_width = 1.0 / (max(num_basis - 1, 1) * math.sqrt(basis_width))
            grid_step = min(1e-3, rbf_width / 30, 0.025 / self.alpha)
        cells = max(2, math.ceil(s_max / check_positive("grid_step", grid_step)))
        self.grid_step = s_max / cells
        # the auto-scale peaks need the basis up to s = _SCALE_RANGE, also when the table ends earlier
        span = max(cells, math.ceil(_SCALE_RANGE / self.grid_step)) if auto_scale_basis else cells
        if span * k > MAX_TABLE_ENTRIES:
            raise ValueError(f"grid_step={self.grid_step:g} over s in [0, {span * self.grid_step:g}] (duration / tau, "
                             f"or {_SCALE_RANGE:g} with auto_scale_basis) needs a table of {span} x {k} entries, more "
                             f"than {MAX_TABLE_ENTRIES}: use a larger grid_step or a shorter duration")
        val, d1, d2 = self._integrate_basis(span)
        table = slice(0, cells + 1)
        self._fold = 0.5 * self.alpha * s_max <= _FOLD_LIMIT
        self._fold_ref = 0.5 * s_max  # s_r: the middle of the range halves the largest h |s - s_r|
        # the IC columns from a boundary at the number 0, E_0 = e^{-h s} and F_0 = s E_0 with their d/ds, which
        # the float32 contraction of plain times covers too (`_trajectory`)
        nodes = self.tau * self.grid_step * torch.arange(cells + 1, dtype=torch.float64)
        chain = (self.tau ** torch.arange(3, dtype=torch.float64))[:, None, None]  # d/dt -> d/ds
        rest = self._ic_rows(nodes, 3, ref=0.0) * chain
        self._basis_table = BasisTable(val[table], d1[table], d2[table], self.grid_step, self.tau, s_max, rest)
        # the per-element IC terms c1 xi_1 + c2 xi_2 and their d/dt are combinations of e = exp(-h Delta) and
        # Delta e (h = alpha / 2, Delta = s - s_b, c2 = tau v); the coefficients, rows [c1, v] -> columns
        # (order o, [e, Delta e]), so that one product maps the boundary mismatch (..., D, 2) to (..., D, 3 * 2)
        h, tau = 0.5 * self.alpha, self.tau
        ic_map = torch.tensor([[1.0, h, 0.0, -h * h / tau, -h * h / tau**2, h**3 / tau**2],
                               [0.0, tau, 1.0, -h, -2 * h / tau, h * h / tau]], dtype=torch.float64)
        self.register_buffer("_ic_map", ic_map, persistent=False)
        self.register_buffer("_ic_map_single", ic_map.float(), persistent=False)
        # the fold matrix M(sigma) = e^{h sigma} (M0 + sigma M1) of `_folded`
        self.register_buffer("_fold_m0", torch.tensor([[1.0, 0.0], [h, self.tau]], dtype=torch.float64),
                             persistent=False)
        self.register_buffer("_fold_m1", torch.tensor([[-h, -self.tau], [0.0, 0.0]], dtype=torch.float64),
                             persistent=False)
        # M at a boundary at the number 0 (sigma = -s_r), the default, formed once
        start = math.exp(-h * self._fold_ref) * (self._fold_m0 - self._fold_ref * self._fold_m1)
        self.register_buffer("_fold_start", start, persistent=False)
        self.register_buffer("_fold_start_single", start.float(), persistent=False)
        # from a boundary at the number 0 the IC terms are c1 E_0 + (h c1 + tau v) F_0: [c1, v] -> their coefficients
        self.register_buffer("_rest_map_single", self._fold_m0.T.float(), persistent=False)

        scale = torch.full((k,), check_positive("weights_scale", weights_scale), dtype=torch.float64)
        scale[-1] = check_positive("goal_scale", goal_scale)
        if auto_scale_basis:
            scale = scale / self._peaks(val, d1, d2)
        self.register_buffer("param_scale", scale, persistent=False)
        self.register_buffer("param_scale_single", scale.float(), persistent=False)

        offset = num_dof if init_pos_in_params else 0
        index = offset + torch.arange(num_dof * k).reshape(num_dof, k)
        if init_pos_in_params:
            index = torch.cat([index, torch.arange(num_dof)[:, None]], 1)
        self.register_buffer("dof_index", index, persistent=False)
        self._compiled_trajectory: Callable[..., Trajectory] | None = None
        if compile:
            self.compile()

    def compile(self, **options: Any) -> None:
        """Run the math of `trajectory` through `torch.compile` from now on (opt-in: nothing is compiled
        otherwise). `options` go to torch.compile (default fullgraph=True; the graph has no breaks).

        The argument checks stay eager. Each new input signature (batch shape, dtype, TimeBasis or plain times,
        number or tensor init_time, acceleration) compiles once more on its first call, the first one of a
        process the longest (inductor's first-call costs and the speed-up per pass are measured in
        docs/notes/2026-12-24-prodmp-fast-paths.md); results equal the eager ones to float round-off.
        """
        self._compiled_trajectory = torch.compile(ProDMP._trajectory, **{"fullgraph": True, **options})

    # -- the basis ------------------------------------------------------------------------------------------
    def _peaks(self, val: Tensor, d1: Tensor, d2: Tensor) -> Tensor:
        """Peaks (B+1,) of the basis columns over s in [0, _SCALE_RANGE], from Phi, Phi', Phi'' on the grid.

        Phi_w >= 0 (a non-negative forcing through a non-negative kernel): its peak is the largest grid value,
        refined by the vertex of the local Taylor parabola, f - f'^2 / (2 f''), where f'' < 0. Phi_g rises
        monotonically: its peak is Phi_g(6) in closed form.
        """
        last = math.floor(_SCALE_RANGE / self.grid_step + 1e-9)
        f = val[: last + 1, :-1]
        node = f.argmax(0, keepdim=True)
        top, slope, curv = (x[: last + 1, :-1].gather(0, node)[0] for x in (val, d1, d2))
        # (the clamp only keeps the unused branch of torch.where finite)
        weights = torch.where(curv < 0, top - slope**2 / (2 * curv.clamp(max=-1e-300)), top)
        end = 0.5 * self.alpha * _SCALE_RANGE
        goal = torch.tensor([1 - (1 + end) * math.exp(-end)], dtype=val.dtype)
        return torch.cat([weights, goal])

    def _forcing(self, s: Tensor) -> Tensor:
        """x(s) phi(x(s)) at scaled times s (...,) -> (..., B)."""
        x = self.phase(s * self.tau)
        return x[..., None] * self.rbf(x)

    def _integrate_basis(self, cells: int) -> tuple[Tensor, Tensor, Tensor]:
        """Phi, dPhi/ds and d2Phi/ds2 on the grid s_n = n h, n = 0..cells, in float64, each (cells+1, B+1)."""
        h, a = self.grid_step, self.alpha
        s = h * torch.arange(cells + 1, dtype=torch.float64)
        phi_w, dphi_w = integrate_forcing(self._forcing, a, h, cells)
        ddphi_w = self._forcing(s) - a * dphi_w - 0.25 * a * a * phi_w  # the ODE itself
        e = torch.exp(-0.5 * a * s)
        phi_g = 1 - (1 + 0.5 * a * s) * e  # closed-form goal basis
        dphi_g = 0.25 * a * a * s * e
        ddphi_g = 0.25 * a * a * (1 - phi_g) - a * dphi_g
        cat = lambda w, g: torch.cat([w, g[:, None]], 1)  # noqa: E731
        return cat(phi_w, phi_g), cat(dphi_w, dphi_g), cat(ddphi_w, ddphi_g)

    def _ic_rows(self, times: Tensor, orders: int, ref: float | None = None) -> Tensor:
        """The shared IC columns E, F (module docstring) and their d/dt at `times` (..., T), in closed form:
        (..., orders, T, 2). `ref`: the reference s_r, default the fold's (0 gives E_0, F_0 of the contraction)."""
        h, tau = 0.5 * self.alpha, self.tau
        d = times.to(torch.float64) / tau - (self._fold_ref if ref is None else ref)
        e = torch.exp(-h * d)
        f = d * e
        rows = [(e, f), (-h / tau * e, (e - h * f) / tau), (h * h / tau**2 * e, (h * h * f - 2 * h * e) / tau**2)]
        return torch.stack([torch.stack(r, -1) for r in rows[:orders]], -3).to(times.dtype)

    def basis(self, times: Tensor, *, fold: bool = True) -> TimeBasis:
        """Evaluate the basis at `times` (..., T) in s, within [0, duration]; reuse the result across calls.

        With `fold` (where alpha duration / (2 tau) <= 16), the result also holds the two shared
        initial-condition columns, and `trajectory` then computes the whole trajectory as one matrix product
        whatever the initial conditions; it agrees with the per-element form (that plain `times` and
        fold=False use) to round-off: float64 ~1e-15, float32 ~(1 + alpha duration / (2 tau)) rounding errors
        of the boundary mismatch instead of ~1, the boundary state included.
        """
        check_times("times", times)
        check_within("times", times, 0.0, self.duration)
        return self._basis(times, 3, fold and self._fold)

    def _basis(self, times: Tensor, orders: int, fold: bool) -> TimeBasis:
        values = self._basis_table.evaluate(times.to(torch.float64) / self.tau, orders, times.dtype, stack_dim=-3)
        if not fold:
            return TimeBasis(times, values)  # (..., orders, T, K)
        rows = torch.cat([values, self._ic_rows(times, orders)], -1)
        return TimeBasis(times, rows[..., :-2], rows)

    def _as_basis(self, times: Tensor | TimeBasis, orders: int = 3) -> TimeBasis:
        """`times` itself if it is a TimeBasis, else the basis at the checked plain times without the fold."""
        if isinstance(times, TimeBasis):
            return times
        check_times("times", times)
        check_within("times", times, 0.0, self.duration)
        # plain times are used once: the per-element xi form costs no more there and keeps the boundary exact
        return self._basis(times, orders, fold=False)

    # -- initial conditions ---------------------------------------------------------------------------------
    def _boundary_time(self, init_time: Tensor | float, like: Tensor) -> Tensor | float:
        """Boundary time t_b (...,) in s as a tensor in the dtype of `like`, checked to lie in [0, duration];
        a boundary at the number 0 (the default) stays the number 0.0, where the particular solution starts
        from rest (Phi = dPhi/dt = 0: no boundary rows to evaluate)."""
        if not isinstance(init_time, Tensor) and float(init_time) == 0.0:
            return 0.0
        t_b = as_tensor("init_time", init_time, like)
        check_within("init_time", t_b, 0.0, self.duration)
        return t_b

    def _scaled_boundary(self, t_b: Tensor | float) -> Tensor | None:
        """s_b = t_b / tau in float64 (...,), None for a boundary at the number 0."""
        return t_b.to(torch.float64) / self.tau if isinstance(t_b, Tensor) else None

    def _delta(self, times: Tensor, t_b: Tensor | float) -> Tensor:
        """Scaled time since the boundary, (t - t_b) / tau (..., T), in the dtype of `times`.

        The difference comes first: t - t_b is exact in float32 where t_b >= t / 2 (Sterbenz) and otherwise
        off by one rounding of itself, whereas t / tau - t_b / tau would carry the round-off of the absolute
        times (~1e-5 relative at t ~ 30 s once multiplied by alpha / 2 in the exponent). The callers check
        that no time lies before t_b (`check_not_before`; a boundary at the number 0 lies before every time).
        """
        if not isinstance(t_b, Tensor):
            return times / self.tau
        return (times - t_b[..., None]) / self.tau

    def _xi(self, delta: Tensor) -> tuple[Tensor, ...]:
        """Homogeneous solutions matched to the boundary, in closed form in Delta = s - s_b (Sec. 3.4 of
        the reference notes): xi_1, xi_2 and their derivatives d/ds, each (..., T)."""
        half = 0.5 * self.alpha
        e = torch.exp(-half * delta)
        de = delta * e
        xi1, xi2 = e + half * de, de
        dxi1, dxi2 = -half * half * de, e - half * de
        return xi1, xi2, dxi1, dxi2

    def _initial_state(self, like: Tensor, init_pos: Tensor | None,
                       init_vel: Tensor | None) -> tuple[Tensor | None, Tensor]:
        """The checked initial position (..., D), None where it is part of the parameters (`init_pos_in_params`),
        and the initial velocity (..., D) in units/s, by default zero in the dtype and on the device of `like`."""
        d = self.num_dof
        if self.init_pos_in_params:
            if init_pos is not None:
                raise ValueError("init_pos must be None: this ProDMP has init_pos_in_params=True, so the "
                                 "initial position is the first num_dof entries of params")
            y_b = None
        else:
            if init_pos is None:
                raise ValueError(f"init_pos (..., {d}) is required (or build the ProDMP with "
                                 "init_pos_in_params=True)")
            y_b = check_trailing("init_pos", init_pos, (d,), f"(..., {d})")
        if init_vel is None:
            v_b = torch.zeros(d, dtype=like.dtype, device=like.device)
        else:
            v_b = check_trailing("init_vel", init_vel, (d,), f"(..., {d})")
        return y_b, v_b

    # -- trajectories -----------------------------------------------------------------------------------------
    def trajectory(self, params: Tensor, times: Tensor | TimeBasis, *, init_time: Tensor | float = 0.0,
                   init_pos: Tensor | None = None, init_vel: Tensor | None = None,
                   acceleration: bool = False) -> Trajectory:
        """Positions and velocities (..., T, D) of parameters `params` (..., P) from the given boundary state.

        The boundary state holds exactly at init_time; the batch dims of params, times and the initial
        conditions broadcast. `acceleration=True` also returns d2y/dt2. After `compile()` the computation runs
        compiled (the argument checks stay eager).
        """
        check_trailing("params", params, (self.num_params,), f"(..., {self.num_params})")
        grid = times.times if isinstance(times, TimeBasis) else times
        if not isinstance(times, TimeBasis):
            check_times("times", times)
            check_within("times", times, 0.0, self.duration)
        check_same_dtype(params=params, times=grid, init_pos=init_pos, init_vel=init_vel)
        y_b, v_b = self._initial_state(params, init_pos, init_vel)
        if y_b is None:  # the first D parameters
            y_b = params[..., : self.num_dof]
        t_b = self._boundary_time(init_time, params)
        if isinstance(t_b, Tensor):
            check_not_before("times", grid, t_b, "init_time", self.duration)
        run = ProDMP._trajectory if self._compiled_trajectory is None else self._compiled_trajectory
        return run(self, params, times, t_b, y_b, v_b, acceleration)

    def _trajectory(self, params: Tensor, times: Tensor | TimeBasis, t_b: Tensor | float, y_b: Tensor,
                    v_b: Tensor, acceleration: bool) -> Trajectory:
        """The math of `trajectory` on checked arguments (what `compile()` compiles)."""
        orders = 3 if acceleration else 2
        d, k = self.num_dof, self.num_basis + 1
        w = params[..., params.shape[-1] - d * k:].unflatten(-1, (d, k)) * buffer_as(self, "param_scale", params.dtype)
        if self.relative_goal:
            w = torch.cat([w[..., :-1], w[..., -1:] + y_b[..., None]], -1)
        s_b = self._scaled_boundary(t_b)
        # mismatch of the particular solution with the boundary state: [y_b - w.Phi(t_b), v_b - w.dPhi/dt(t_b)]
        yv = (y_b, v_b) if y_b.shape == v_b.shape else torch.broadcast_tensors(y_b, v_b)
        mismatch = torch.stack(yv, -1)  # (..., D, 2)
        # plain times (T,): their float64 scaled times s. With one boundary time, t_b is evaluated as one more time
        # of the grid (s_joint: s_b in front), so that w.Phi(t_b) comes out of the same polynomial and GEMM as
        # w.Phi(t) and the state at t = t_b, w.Phi + (y_b - w.Phi), is off the boundary state by its last rounding
        # only (and no separate boundary evaluation runs); not with a graph through t_b, which would take every
        # time of the grid off the in-place evaluation. Otherwise the boundary rows are the quintic's, the grid's
        # in float32 the cubic's: they agree to ~1e-9
        grid = times.times if isinstance(times, TimeBasis) else times
        s = grid.to(torch.float64) / self.tau if not isinstance(times, TimeBasis) and grid.dim() == 1 else None
        s_joint = None
        if (s is not None and s_b is not None and s_b.numel() == 1
                and not (torch.is_grad_enabled() and s_b.requires_grad)):
            s_joint = torch.cat([s_b.reshape(1), s])
        elif s_b is not None:  # [Phi(t_b); dPhi/dt(t_b)] (..., 2, K) in the dtype of the times
            mismatch = mismatch - w @ self._basis_table.evaluate(s_b, 2, params.dtype).transpose(-1, -2)
        out: Sequence[Tensor]
        if isinstance(times, TimeBasis) and times.rows is not None:
            out = self._folded(w, mismatch, s_b, times.rows, orders)
        elif s is not None and s_b is None and (table := self._basis_table).contracts(
                max(w.numel() // k, mismatch.numel() // 2), s, orders, grid.dtype, w, mismatch):
            # from a boundary at the number 0 the IC terms c1 E_0 + (h c1 + tau v) F_0 are two more columns of
            # the contraction
            coef = self._with_columns(w, mismatch @ self._rest_map_single)
            out = table.contracted(coef, s).unbind(-2)
        else:
            if s is not None:  # (..., D, orders, T), with s_joint the boundary time first
                particular = self._basis_table.particular(w, s if s_joint is None else s_joint, orders, grid.dtype)
            else:
                basis = times if isinstance(times, TimeBasis) else self._basis(times, orders, fold=False)
                particular = orders_product(w, basis.values[..., :orders, :, :])
            if s_joint is not None:
                mismatch = mismatch - particular[..., :2, 0]
                particular = particular[..., 1:]
            # c1 xi_1 + c2 xi_2 with xi_1 = e + h Delta e and xi_2 = Delta e, e = exp(-h Delta): every derivative
            # of it is a combination of e and Delta e, with coefficients (..., D, orders, 2) linear in [c1, v]
            coef = (mismatch @ buffer_as(self, "_ic_map", params.dtype)[:, : 2 * orders]).unflatten(-1, (orders, 2))
            delta = self._delta(grid, t_b)
            e = torch.exp(-0.5 * self.alpha * delta)
            homogeneous = torch.stack([e, delta * e], -2)  # (..., 2, T)
            combined = self._combine(particular.flatten(-3, -2), coef.flatten(-3, -2), homogeneous)
            out = combined.unflatten(-2, (d, orders)).unbind(-2)
        pos, vel, *acc = (y.transpose(-1, -2) for y in out)
        return Trajectory(pos, vel, acc[0] if acceleration else None)

    def _folded(self, w: Tensor, mismatch: Tensor, s_b: Tensor | None, rows: Tensor, orders: int) -> list[Tensor]:
        """The trajectory as one product per order: [w | a_0 | a_1] (..., D, K+2) . rows[o] (..., T, K+2) ->
        (..., D, T) for o < orders, rows (..., 3, T, K+2).

        With h = alpha / 2, Delta = s - s_b, sigma = s_b - s_r and the boundary mismatch c1 (position) and
        c2 = tau v (v: velocity, `mismatch` (..., D, 2) holds [c1, v]), the homogeneous part c1 xi_1 + c2 xi_2
        is e^{-h Delta} (c1 + b Delta) with b = h c1 + c2 (Sec. 3.4 of the reference notes); since
        e^{-h Delta} = e^{h sigma} E(s) and Delta = (s - s_r) - sigma it equals a_0 E + a_1 F with
        a_0 = e^{h sigma} (c1 - b sigma) and a_1 = e^{h sigma} b: the same function, regrouped, i.e.
        [a_0, a_1] = [c1, v] M^T with M = e^{h sigma} [[1 - h sigma, -tau sigma], [h, tau]] (per element (..., 2, 2)).
        s_b: the float64 scaled boundary time t_b / tau (...,), None for the number 0.
        """
        if s_b is not None:
            # formed in float64: e^{h sigma} with h sigma up to _FOLD_LIMIT / 2 would lose digits in float32
            sigma = (s_b - self._fold_ref)[..., None, None]
            m = (torch.exp(0.5 * self.alpha * sigma) * torch.addcmul(self._fold_m0, sigma, self._fold_m1)).to(w.dtype)
        else:  # the number 0
            m = buffer_as(self, "_fold_start", w.dtype)
        return folded_products(self._with_columns(w, mismatch @ m.transpose(-1, -2)), rows, orders)

    @staticmethod
    def _with_columns(w: Tensor, a: Tensor) -> Tensor:
        """[w | a]: w (..., D, K) and the IC coefficients a (..., D, 2), batch dims broadcast -> (..., D, K+2)."""
        if w.shape[:-1] != a.shape[:-1]:
            lead = torch.broadcast_shapes(w.shape[:-1], a.shape[:-1])
            w, a = w.expand(*lead, w.shape[-1]), a.expand(*lead, 2)
        return torch.cat([w, a], -1)

    @staticmethod
    def _combine(particular: Tensor, coef: Tensor, homogeneous: Tensor) -> Tensor:
        """particular (..., R, T) + coef (..., R, 2) . homogeneous (..., 2, T) -> (..., R, T), as one fused
        multiply-add (a matrix product with two inner columns)."""
        d, t = particular.shape[-2:]
        lead = particular.shape[:-2]
        if coef.shape[:-2] != lead or (homogeneous.dim() > 2 and homogeneous.shape[:-2] != lead):
            # (torch.broadcast_shapes costs more than the rest of this function at batch 1)
            lead = torch.broadcast_shapes(lead, coef.shape[:-2], homogeneous.shape[:-2])
            particular, coef = particular.expand(*lead, d, t), coef.expand(*lead, d, 2)
        particular, coef = particular.reshape(-1, d, t), coef.reshape(-1, d, 2)
        if homogeneous.dim() == 2:  # shared boundary time and times: one matrix product for the whole batch
            out = torch.addmm(particular.reshape(-1, t), coef.reshape(-1, 2), homogeneous)
        else:
            if homogeneous.shape[:-2] != lead:
                homogeneous = homogeneous.expand(*lead, 2, t)
            out = torch.baddbmm(particular, coef, homogeneous.reshape(-1, 2, t))
        return out.reshape(*lead, d, t)

    def features(self, times: Tensor | TimeBasis, init_time: Tensor | float = 0.0, init_pos: Tensor | None = None,
                 init_vel: Tensor | None = None) -> Features:
        """Feature rows G(t) (..., T, K') with K' = B+1 (+1 for y_b) and offsets (..., T, D) (see LinearMP)."""
        tb = self._as_basis(times)
        check_same_dtype(times=tb.times, init_pos=init_pos, init_vel=init_vel)
        y_b, v_b = self._initial_state(tb.values, init_pos, init_vel)
        return self._features(tb, init_time, y_b, v_b)

    def _features(self, tb: TimeBasis, init_time: Tensor | float, y_b: Tensor | None, v_b: Tensor) -> Features:
        """`features` on checked arguments; y_b None: the initial position is a parameter, its coefficient one
        more feature column, not an offset."""
        phi, dphi = tb.values[..., 0, :, :], tb.values[..., 1, :, :]
        t_b = self._boundary_time(init_time, phi)
        if isinstance(t_b, Tensor):
            check_not_before("times", tb.times, t_b, "init_time", self.duration)
        s_b = self._scaled_boundary(t_b)
        xi1, xi2, dxi1, dxi2 = self._xi(self._delta(tb.times, t_b))
        tau, scale = self.tau, buffer_as(self, "param_scale", phi.dtype)
        # H = Phi - xi_1 Phi(t_b) - xi_2 tau dPhi/dt(t_b) and its time derivative (xi' are d/ds); from a boundary
        # at the number 0, H = Phi
        h, dh = phi, dphi
        if s_b is not None:
            phi_b, dphi_b = self._basis_table.evaluate(s_b, 2, phi.dtype).unbind(-2)
            row = lambda a, b: a[..., None] * phi_b[..., None, :] + b[..., None] * (tau * dphi_b)[..., None, :]  # noqa: E731
            h = phi - row(xi1, xi2)
            dh = dphi - row(dxi1, dxi2) / tau
        # coefficient of y_b: xi_1, plus the goal column when the goal is relative to y_b
        init_coef, dinit_coef = xi1, dxi1 / tau
        if self.relative_goal:
            init_coef, dinit_coef = init_coef + h[..., -1], dinit_coef + dh[..., -1]
        pos_basis, vel_basis = h * scale, dh * scale
        pos_offset = xi2[..., None] * (tau * v_b)[..., None, :]
        vel_offset = dxi2[..., None] * v_b[..., None, :]
        if y_b is None:
            pos_basis = torch.cat([pos_basis, init_coef[..., None]], -1)
            vel_basis = torch.cat([vel_basis, dinit_coef[..., None]], -1)
        else:
            pos_offset = pos_offset + init_coef[..., None] * y_b[..., None, :]
            vel_offset = vel_offset + dinit_coef[..., None] * y_b[..., None, :]
        return Features(pos_basis, vel_basis, pos_offset, vel_offset)

    # -- learning from demonstrations -------------------------------------------------------------------------
    def fit(self, times: Tensor, trajs: Tensor, *, init_time: Tensor | float | None = None,
            init_pos: Tensor | None = None, init_vel: Tensor | None = None, ridge: float = 1e-9) -> Tensor:
        """Ridge-regression parameters (..., P) reproducing demonstrations `trajs` (..., T, D).

        Every demo keeps its own time stamps `times` (..., T) (uniform or not) and its own initial state:
        by default t_b = times[0], y_b = trajs[0] and dy_b/dt from a second-order one-sided difference on the
        demo's own time steps. `ridge` penalises the parameters (absolute, units of G^T G).
        """
        d = self.num_dof
        check_trailing("trajs", trajs, (None, d), f"(..., T, {d})")
        check_trailing("times", times, (trajs.shape[-2],), f"(..., {trajs.shape[-2]}) matching trajs")
        check_same_dtype(times=times, trajs=trajs, init_pos=init_pos, init_vel=init_vel)
        if trajs.shape[-2] < 3:
            raise ValueError(f"trajs needs at least 3 time steps to fit, got {trajs.shape[-2]}")
        t_b = times[..., 0] if init_time is None else init_time
        y_b = trajs[..., 0, :] if init_pos is None else check_trailing("init_pos", init_pos, (d,), f"(..., {d})")
        if init_vel is None:
            init_vel = finite_difference_velocity(trajs[..., :3, :], times[..., :3])[..., 0, :]
        v_b = check_trailing("init_vel", init_vel, (d,), f"(..., {d})")
        feats = self._features(self.basis(times), t_b, y_b, v_b)
        blocks = ridge_solve(feats.pos_basis, trajs - feats.pos_offset, ridge).flatten(-2)
        if self.init_pos_in_params:
            blocks = torch.cat([y_b.expand(*blocks.shape[:-1], d), blocks], -1)
        return blocks
