"""The tabulated ProDMP basis: how Phi(s) is integrated, stored, evaluated at any times and multiplied.

`mpil.mp.prodmp` writes a trajectory as the particular solution w . Phi(s) plus homogeneous terms (Eq. 3.10,
3.16-3.17); this module holds the numerics behind Phi and its products with the parameters (see
shared/reference/movement-primitives.md, Sec. 8). Measured speeds of the paths below, and where each one wins:
docs/notes/2026-12-24-prodmp-fast-paths.md.

* `integrate_forcing`: Phi_w(s) = int_0^s k(s - u) x(u) phi(u) du with the bounded kernel k(d) = d exp(-alpha d / 2)
  (the Green's-function form of Eq. 3.8-3.10), integrated once in float64: Gauss-Legendre quadrature on every
  cell of a fine grid, the sum over cells as one FFT convolution. No e^{+alpha s / 2} factor appears, so nothing
  overflows or cancels for any alpha, tau or duration.
* `BasisTable`: between grid nodes the basis is a quintic Hermite interpolant of (Phi, Phi', Phi''), accurate to
  ~1e-13 relative, with continuous derivatives for autograd. It is evaluated by Horner's rule in the dtype of the
  times (cell and offset located in float64), from a table kept in float64 and float32. float32 positions and
  velocities at many times with no graph through the times use a cubic Hermite interpolant of the quintic's
  (Phi, Phi') on a 5x finer grid instead (4 coefficients per cell, not 6), kept where its error, measured against
  the quintic when the table is built, is below 1/16 of float32's round-off (~2e-9 of each column's peak at
  ProDMP's default grid step, alpha = 25).
* `BasisTable.contracted`: float32 plain times (T,) for a few parameter rows (`BasisTable.contracts`) contract the
  cubic's table with the parameters first and gather each point's 4 coefficients of the result: no (T, K) basis
  is formed. The table's extra columns (ProDMP's initial-condition columns from a boundary at the number 0) ride
  along, so that a whole trajectory is one contraction, one gather and Horner's rule.
* `folded_products`: many rows on a precomputed basis compute the product time-major (`TimeMajorProduct`), the
  orientation MKL is fast at, with the backward written out.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
import torch
from torch import Tensor, nn

# Gauss-Legendre points per grid cell: the quadrature stays at float64 round-off up to a grid step of 0.025 at
# alpha = 25 (where 4 points lose 5 digits)
QUADRATURE_ORDER = 6
# largest basis table (grid cells x columns); building it peaks at ~250 bytes per entry, ~2 GB here
MAX_TABLE_ENTRIES = 1 << 23
# up to this many points (boundary states) the basis is evaluated as one small matrix product per point, the
# fewest operations; beyond, Horner's rule over whole (points, K) slabs
FEW_POINTS = 256
# from this many parameter rows (batch x DoF) on, a product with a shared precomputed basis is computed time-major
# (`TimeMajorProduct`): below it the (rows, T) product is faster
MANY_ROWS = 16
# float32 positions and velocities at many points use a cubic Hermite interpolant of (Phi, dPhi/ds) on a grid
# CUBIC_REFINE times finer (4 coefficients per cell instead of 6: 4 gathers and 5 multiply-adds instead of 6
# and 9), where its error, measured against the quintic when the table is built, is below CUBIC_TOLERANCE
# relative to each column's peak (value and slope): 1/16 of float32's round-off. Up to CUBIC_MAX_ENTRIES
# table entries (refined cells x columns, 16 bytes each)
CUBIC_REFINE = 5
CUBIC_TOLERANCE = 2.0**-23 / 16
CUBIC_MAX_ENTRIES = 1 << 20


def integrate_forcing(forcing: Callable[[Tensor], Tensor], alpha: float, step: float,
                      cells: int) -> tuple[Tensor, Tensor]:
    """The response of y'' + alpha y' + alpha^2 / 4 y = f(s) from rest at s = 0 and its d/ds on the grid
    s_n = n step, n = 0..cells, in float64: each (cells+1, B) for the forcing f = `forcing` (s (...,) -> (..., B)).

    The response is int_0^s k(s - u) f(u) du with k(d) = d e^{-alpha d / 2} (its d/ds with k' in place of k:
    k(0) = 0 leaves no boundary term), Gauss-Legendre on every cell, the sum over cells one FFT convolution.
    """
    h, a = step, alpha
    nodes, weights = np.polynomial.legendre.leggauss(QUADRATURE_ORDER)
    u = torch.from_numpy((nodes + 1) / 2)
    wq = torch.from_numpy(weights / 2)
    s = h * torch.arange(cells + 1, dtype=torch.float64)
    # forcing at the Gauss points of every cell, pre-multiplied by the quadrature weights
    force = forcing(s[:-1, None] + h * u) * (h * wq)[:, None]  # (cells, Q, B)
    # kernel at lag j cells minus the node offset: k(d) = d e^{-a d/2}, k'(d) = (1 - a d/2) e^{-a d/2}
    lag = (torch.arange(cells + 1, dtype=torch.float64)[:, None] - u) * h
    decay = torch.exp(-0.5 * a * lag)
    kern = torch.stack([lag * decay, (1 - 0.5 * a * lag) * decay], -1)  # (cells+1, Q, 2)
    kern[0] = 0.0  # the response at s_n only integrates cells below s_n
    size = 1 << (2 * cells + 1).bit_length()
    spectrum = torch.einsum("fqc,fqb->fcb", torch.fft.rfft(kern, size, dim=0), torch.fft.rfft(force, size, dim=0))
    conv = torch.fft.irfft(spectrum, size, dim=0)[: cells + 1]  # (cells+1, 2, B)
    return conv[:, 0], conv[:, 1]


def hermite_coefficients(val: Tensor, d1: Tensor, d2: Tensor, h: float) -> Tensor:
    """Quintic Hermite coefficients a_0..a_5 (6, N, K) of each grid cell in the local coordinate u in [0, 1]."""
    f0, f1 = val[:-1], val[1:]
    g0, g1 = h * d1[:-1], h * d1[1:]
    c0, c1 = h * h * d2[:-1], h * h * d2[1:]
    df = f1 - f0
    a3 = 10 * df - 6 * g0 - 4 * g1 - 1.5 * c0 + 0.5 * c1
    a4 = -15 * df + 8 * g0 + 7 * g1 + 1.5 * c0 - c1
    a5 = 6 * df - 3 * g0 - 3 * g1 - 0.5 * c0 + 0.5 * c1
    return torch.stack([f0, g0, 0.5 * c0, a3, a4, a5])  # (6, N, K): one coefficient per contiguous slab


def cubic_from_quintic(coef: Tensor, refine: int) -> tuple[Tensor, float]:
    """Cubic Hermite coefficients c_0..c_3 (4, refine N, K) in float64 on the grid `refine` times finer than the
    quintic's (6, N, K), in the local coordinate v in [0, 1] of a fine cell: interpolating the quintic's value
    and slope at the fine nodes. Also its largest error relative to each column's peak, value or slope, measured
    against the quintic where the cubic's error peaks, v = 1/2 (value) and v = 1/2 +- 1/sqrt(12) (slope)."""
    m = torch.arange(6, dtype=coef.dtype)

    def quintic(u: Tensor) -> tuple[Tensor, Tensor]:  # value and d/du at offsets u (J,) in every cell: (N, J, K)
        powers = u[:, None] ** m
        slope = torch.cat([torch.zeros_like(u)[:, None], m[1:] * u[:, None] ** m[:-1]], 1)
        return torch.einsum("jm,mnk->njk", powers, coef), torch.einsum("jm,mnk->njk", slope, coef)

    n, k = coef.shape[1:]
    offsets = torch.arange(refine, dtype=coef.dtype) / refine
    val, der = quintic(offsets)
    last_val, last_der = quintic(torch.ones(1, dtype=coef.dtype))
    f = torch.cat([val.reshape(n * refine, k), last_val[-1]])  # at the refine N + 1 fine nodes
    g = torch.cat([der.reshape(n * refine, k), last_der[-1]]) / refine  # d/dv = (d/du) / refine
    df = f[1:] - f[:-1]
    cubic = torch.stack([f[:-1], g[:-1], 3 * df - 2 * g[:-1] - g[1:], -2 * df + g[:-1] + g[1:]])
    # the error at the fine cells' probe points, against the quintic there
    probe = torch.tensor([0.5 - 12**-0.5, 0.5, 0.5 + 12**-0.5], dtype=coef.dtype)
    want_val, want_der = quintic((offsets[:, None] + probe / refine).reshape(-1))  # (N, refine * 3, K)
    v = probe[:, None] ** torch.arange(4, dtype=coef.dtype)  # (3, 4)
    dv = torch.stack([torch.zeros_like(probe), torch.ones_like(probe), 2 * probe, 3 * probe**2], 1)
    fine = cubic.reshape(4, n, refine, k)
    got_val = torch.einsum("jm,mnrk->nrjk", v, fine).reshape(n, refine * 3, k)
    got_der = torch.einsum("jm,mnrk->nrjk", dv, fine).reshape(n, refine * 3, k) * refine
    peak_val, peak_der = f.abs().amax(0).clamp(min=1e-300), (g * refine).abs().amax(0).clamp(min=1e-300)
    error = max(float(((got_val - want_val).abs().amax((0, 1)) / peak_val).max()),
                float(((got_der - want_der).abs().amax((0, 1)) / peak_der).max()))
    return cubic, error


def buffer_as(module: nn.Module, name: str, dtype: torch.dtype) -> Tensor:
    """The float64 buffer `name` of `module`, or its float32 copy `name_single` for float32 work, in `dtype`."""
    table = getattr(module, name)
    if table.dtype != dtype:
        table = getattr(module, name + "_single")
    return table if table.dtype == dtype else table.to(dtype)


class BasisTable(nn.Module):
    """Phi and its time derivatives at any scaled times s = t / tau in [0, s_max], interpolated from Phi, dPhi/ds
    and d2Phi/ds2 on a uniform grid.

    Args:
        val, d1, d2: Phi, dPhi/ds and d2Phi/ds2 (N+1, K) in float64 at the nodes s_n = n step.
        step: grid step in s. tau: time constant (s): d/dt = (1 / tau) d/ds. s_max: end of the covered range in s;
            times beyond it see the basis held at its end value.
        extra: value, d/ds and d2/ds2 (3, N+1, C) of C more columns at the nodes, which only `contracted` covers.

    The tables are float64 and float32 (the `_single` buffers) unless the module was cast (e.g. `.float()`),
    which then only costs accuracy; the cubic (`CUBIC_REFINE`) is float32 only, None where it would not be
    accurate enough or too large.
    """

    coef: Tensor
    cubic_single: Tensor | None
    cubic_rows_single: Tensor | None

    def __init__(self, val: Tensor, d1: Tensor, d2: Tensor, step: float, tau: float, s_max: float,
                 extra: Tensor) -> None:
        super().__init__()
        self.step, self.tau, self.s_max = step, tau, s_max
        coef = hermite_coefficients(val, d1, d2, step)
        cells, k = coef.shape[1:]
        self.num_columns = k  # K, the width of the basis
        # float64 for accuracy (the boundary state, float64 times); a float32 copy so that float32 times are
        # evaluated at float32 speed (module casts such as `.float()` cast both)
        self.register_buffer("coef", coef, persistent=False)
        self.register_buffer("coef_single", coef.float(), persistent=False)
        # float32 positions and velocities at many points: the cubic on the finer grid, where accurate enough (the
        # cubic also covers the extra columns, in `cubic_rows_single` only: `contracted`)
        cubic = rows = None
        if cells * CUBIC_REFINE * (k + extra.shape[-1]) <= CUBIC_MAX_ENTRIES:
            extra_coef = hermite_coefficients(extra[0], extra[1], extra[2], step)
            cubic, error = cubic_from_quintic(torch.cat([coef, extra_coef], -1), CUBIC_REFINE)
            if error <= CUBIC_TOLERANCE:
                cubic = cubic.float()
                # column-major, (K + C, 4 refined cells): a few parameter rows contract the whole table in one
                # GEMM before the gather (`contracted`)
                rows = cubic.permute(2, 0, 1).reshape(cubic.shape[-1], -1).contiguous()
                cubic = cubic[..., :k].contiguous()
            else:
                cubic = None
        self.register_buffer("cubic_single", cubic, persistent=False)
        self.register_buffer("cubic_rows_single", rows, persistent=False)
        # d^j/du^j u^m = m! / (m - j)! u^(m - j) for j = 0, 1, 2, times (du/dt)^j = (1 / (h tau))^j: (3, 6)
        m = torch.arange(6, dtype=torch.float64)
        exponent = (m - torch.arange(3, dtype=torch.float64)[:, None]).clamp(min=0)
        falling = torch.stack([torch.ones(6, dtype=torch.float64), m, m * (m - 1)])
        chain = (1.0 / (step * tau)) ** torch.arange(3, dtype=torch.float64)[:, None]
        self.register_buffer("pow_exponent", exponent, persistent=False)
        self.register_buffer("pow_exponent_single", exponent.float(), persistent=False)
        self.register_buffer("pow_factor", falling * chain, persistent=False)
        self.register_buffer("pow_factor_single", (falling * chain).float(), persistent=False)

    def _locate(self, s: Tensor, dtype: torch.dtype, step: float, cells: int) -> tuple[Tensor, Tensor]:
        """Table cell (long) and offset u in [0, 1] (in `dtype`) of float64 scaled times s (...,), on the grid of
        `cells` cells of width `step` (in s).

        Located in float64: a float32 s / h at s ~ 40 loses ~1e-3 of u. u carries the gradient of s.
        """
        pos = s.clamp(0.0, self.s_max) / step
        cell = pos.detach().long().clamp(max=cells - 1)  # pos >= 0: truncation is the floor (out of place: vmap)
        return cell, (pos - cell).to(dtype)

    def _cubic(self, s: Tensor, orders: int, dtype: torch.dtype) -> Tensor | None:
        """The cubic table (`CUBIC_REFINE`) where it serves the basis at float64 scaled times s: float32 positions
        and velocities at many points, with no graph through the times, where the cubic is accurate; else None."""
        cubic = self.cubic_single
        if (s.numel() > FEW_POINTS and not (torch.is_grad_enabled() and s.requires_grad) and orders <= 2
                and dtype == torch.float32 and cubic is not None and cubic.dtype == torch.float32):
            return cubic
        return None

    def evaluate(self, s: Tensor, orders: int, dtype: torch.dtype, stack_dim: int = -2) -> Tensor:
        """Phi and its first `orders` - 1 derivatives d/dt at float64 scaled times s (...,) in `dtype`, stacked
        at `stack_dim`: (..., orders, K) by default, (..., orders, T, K) with -3 for s (..., T).

        The polynomial runs in `dtype` from the table of that dtype: float32 positions and velocities at many
        points without a graph through the times from the cubic table, all else from the quintic.
        """
        graph = torch.is_grad_enabled() and s.requires_grad
        few = s.numel() <= FEW_POINTS
        cubic = self._cubic(s, orders, dtype)
        if cubic is not None:
            coef, step = cubic, self.step / CUBIC_REFINE
        else:
            coef, step = buffer_as(self, "coef", dtype), self.step
        cell, u = self._locate(s, dtype, step, coef.shape[1])
        k = coef.shape[-1]
        if few:
            # a few points (boundary states): [d^j/du^j u^m] (n, orders, 6) times the cell's coefficients, one
            # small matrix product per point, the fewest operations
            a = coef.index_select(1, cell.reshape(-1)).transpose(0, 1)  # (n, 6, K)
            exponent, factor = buffer_as(self, "pow_exponent", dtype), buffer_as(self, "pow_factor", dtype)
            powers = u.reshape(-1, 1, 1) ** exponent[:orders] * factor[:orders]
            out = (powers @ a).reshape(*s.shape, orders, k)
            return out if stack_dim == -2 else out.movedim(-2, stack_dim)
        # many points: Horner's rule for p = sum_m a_m u^m with p' and p''/2 alongside, u broadcast to (n, K) once
        # so that every step runs over contiguous memory. Each step gathers its own coefficient a_m (n, K) from
        # the (N, K) slab of the table, so that the working set (p, p', p'', u, a_m) stays in cache
        n, degree = s.numel(), coef.shape[0] - 1
        cell = cell.reshape(-1)
        u = u.reshape(n, 1).expand(n, k).contiguous()
        rate = 1.0 / (step * self.tau)  # du/dt
        if graph:  # a graph through the times: out-of-place steps (always the quintic)
            p, dp, ddp = coef[5].index_select(0, cell), None, None
            for m in range(4, -1, -1):
                if orders > 2 and dp is not None:
                    ddp = dp if ddp is None else torch.addcmul(dp, ddp, u)
                if orders > 1:
                    dp = p if dp is None else torch.addcmul(p, dp, u)
                p = torch.addcmul(coef[m].index_select(0, cell), p, u)
            steps = [p]
            if dp is not None:
                steps.append(dp * rate)
            if ddp is not None:
                steps.append(ddp * (2 * rate * rate))
            out = torch.stack(steps)
        else:  # in place, into the output (no new (n, K) buffer per step: each large allocation page-faults)
            # level j (p, p', p''/2) starts from a_degree and is first updated at step m = degree - 1 - j, the
            # highest level last: until then every level is a_degree, held once in the top level's buffer, and
            # each level's first update writes into its own (no copies)
            out = torch.empty(orders, n, k, dtype=dtype, device=coef.device)
            level = [torch.index_select(coef[degree], 0, cell, out=out[orders - 1])] * orders
            for m in range(degree - 1, -1, -1):
                for j in range(orders - 1, 0, -1):  # the higher levels first, from the lower ones of step m + 1
                    if m < degree - j:
                        level[j] = torch.addcmul(level[j - 1], level[j], u, out=out[j])
                level[0] = torch.addcmul(coef[m].index_select(0, cell), level[0], u, out=out[0])
            if orders > 1:
                out[1].mul_(rate)
            if orders > 2:
                out[2].mul_(2 * rate * rate)
        out = out.reshape(orders, *s.shape, k).movedim(0, stack_dim)
        return out if s.dim() == 1 else out.contiguous()

    def contracts(self, rows: int, s: Tensor, orders: int, dtype: torch.dtype, *inputs: Tensor) -> bool:
        """Whether `rows` parameter rows at float64 scaled times s (T,) take `contracted`: the cubic applies and
        the table has at most T K / rows cells, a quarter of that where a graph runs through the contracted
        `inputs`, whose backward scatters into the whole table per row."""
        if self._cubic(s, orders, dtype) is None or (table := self.cubic_rows_single) is None:
            return False
        tracked = torch.is_grad_enabled() and any(x.requires_grad for x in inputs)
        return rows * table.shape[1] <= 4 * self.num_columns * s.numel() // (4 if tracked else 1)

    def contracted(self, coef: Tensor, s: Tensor) -> Tensor:
        """coef (..., D, K') . [Phi | extra][:K'] and its d/dt at float64 scaled times s (T,) from the cubic:
        (..., D, 2, T); only where `contracts`.

        The table is contracted first, C = coef . table (rows, 4 cells), then each point's 4 coefficients of C
        are gathered and Horner's rule runs on (rows, T): no (T, K) basis is formed. Where the table has fewer
        cells than T K / rows (`contracts`) that is less work than the basis and its product, and the product
        runs in the orientation MKL is fast at, (rows, K) . (K, cells), rather than (rows, K) . (T, K)^T.
        """
        k = coef.shape[-1]
        table = self.cubic_rows_single
        assert table is not None  # (`contracts` holds)
        table = table[:k]
        rows, cells, step = coef.numel() // k, table.shape[1] // 4, self.step / CUBIC_REFINE
        cell, u = self._locate(s, table.dtype, step, cells)
        contracted = (coef.reshape(rows, k) @ table).reshape(rows * 4, cells)
        # unbind, not four selects: the backward of a select zero-fills the whole (rows, 4, T) gradient
        x0, x1, x2, x3 = contracted.index_select(1, cell).reshape(rows, 4, s.numel()).unbind(1)
        pos = torch.addcmul(x2, x3, u)
        vel = torch.addcmul(pos, x3, u)  # dp/du = x1 + 2 x2 u + 3 x3 u^2, alongside
        pos = torch.addcmul(x1, pos, u)
        vel = torch.addcmul(pos, vel, u)
        pos = torch.addcmul(x0, pos, u)
        return torch.stack([pos, vel * (1.0 / (step * self.tau))], 1).reshape(*coef.shape[:-1], 2, s.numel())

    def particular(self, w: Tensor, s: Tensor, orders: int, dtype: torch.dtype) -> Tensor:
        """The particular solution w . Phi and its first `orders` - 1 derivatives d/dt at float64 scaled times
        s (T,): w (..., D, K) -> (..., D, orders, T) in `dtype`; `contracted` where it is less work, else the
        basis at s and one product."""
        if self.contracts(w.numel() // w.shape[-1], s, orders, dtype, w):
            return self.contracted(w, s)
        return orders_product(w, self.evaluate(s, orders, dtype, stack_dim=-3))


def product(w: Tensor, basis: Tensor) -> Tensor:
    """w (..., D, K) . basis (..., T, K) -> (..., D, T), one GEMM into contiguous time. The folded path runs one
    per order, each into its own tensor, so that the backward takes the gradient of each output as it comes (one
    (..., D, orders, T) output would first stack the position and velocity gradients into one copy)."""
    return w @ basis.transpose(-1, -2)


def orders_product(w: Tensor, values: Tensor) -> Tensor:
    """w (..., D, K) . values (..., orders, T, K) -> (..., D, orders, T): one GEMM over all orders."""
    return product(w, values.flatten(-3, -2)).unflatten(-1, values.shape[-3:-1])


def folded_products(coef: Tensor, rows: Tensor, orders: int) -> list[Tensor]:
    """coef (..., D, K') . rows[..., o, :, :] (..., T, K')^T -> (..., D, T) for each order o < orders, rows
    (..., 3, T, K'): time-major (`TimeMajorProduct`) for a shared basis and `MANY_ROWS` rows or more, else one
    `product` per order, which functorch transforms and torch.compile also take."""
    if (rows.dim() == 3 and coef.numel() >= MANY_ROWS * coef.shape[-1] and not torch.compiler.is_compiling()
            and not torch._C._functorch.is_functorch_wrapped_tensor(coef)):
        return [TimeMajorProduct.apply(coef, rows[o]) for o in range(orders)]
    return [product(coef, rows[..., o, :, :]) for o in range(orders)]


class TimeMajorProduct(torch.autograd.Function):
    """coef (..., R', K) . basis (T, K)^T -> (..., R', T) for many rows (`MANY_ROWS`), the result laid out
    time-major, (T, rows) in memory, with the backward written out.

    MKL runs these skinny products faster as (T, K) . (K, rows) than as (rows, K) . (K, T), and the gradient
    faster as (K, T) . (T, rows) than as (rows, T) . (T, K), the orientation autograd would take. A gradient in
    the result's own layout (an elementwise loss's) needs no copy, any other one is copied once to (rows, T).
    Old-style (ctx in forward): the setup_context form costs more per call.
    """

    @staticmethod
    def forward(ctx: Any, coef: Tensor, basis: Tensor) -> Tensor:
        ctx.save_for_backward(coef, basis)
        k = coef.shape[-1]
        return (basis @ coef.reshape(-1, k).T).T.reshape(*coef.shape[:-1], basis.shape[0])

    @staticmethod
    def backward(ctx: Any, grad: Tensor) -> tuple[Tensor | None, Tensor | None]:
        coef, basis = ctx.saved_tensors
        k = coef.shape[-1]
        grad = grad.reshape(-1, basis.shape[0])  # a view for the time-major layout, else one copy
        grad_coef = (basis.T @ grad.T).T.reshape(coef.shape) if ctx.needs_input_grad[0] else None
        grad_basis = grad.T @ coef.reshape(-1, k) if ctx.needs_input_grad[1] else None
        return grad_coef, grad_basis
