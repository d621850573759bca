"""Argument checks for `mpil.mp`.

Shape and hyperparameter checks are static (no device sync) and always run. Checks on tensor *values*
(finite entries, times inside the covered range) need a host sync; like `torch.distributions`' argument
validation they run by default and can be switched off for speed with `set_validation(False)` or the
`validation(False)` context manager. They are skipped automatically while `torch.compile` traces and inside
`torch.func` transforms (vmap, grad), where data-dependent Python control flow is not allowed.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from contextlib import contextmanager

import torch
from torch import Tensor

_validate_values = True


def set_validation(enabled: bool) -> None:
    """Switch the value checks (finite entries, time ranges) on or off globally."""
    global _validate_values
    _validate_values = bool(enabled)


@contextmanager
def validation(enabled: bool) -> Iterator[None]:
    """Context manager that sets the value checks on or off and restores the previous setting."""
    previous = _validate_values
    set_validation(enabled)
    try:
        yield
    finally:
        set_validation(previous)


def _values_checkable(*tensors: Tensor) -> bool:
    if not _validate_values or torch.compiler.is_compiling():
        return False
    return not any(torch._C._functorch.is_functorch_wrapped_tensor(t) for t in tensors)


def check_positive(name: str, value: float) -> float:
    """Return `value` as float if it is a finite number > 0, else raise ValueError naming `name`."""
    value = float(value)
    if not value > 0 or value == float("inf"):
        raise ValueError(f"{name} must be a finite number > 0, got {value}")
    return value


def check_nonnegative(name: str, value: float) -> float:
    """Return `value` as float if it is a finite number >= 0, else raise ValueError naming `name`."""
    value = float(value)
    if not 0 <= value < float("inf"):
        raise ValueError(f"{name} must be a finite number >= 0, got {value}")
    return value


def check_count(name: str, value: int, minimum: int = 1) -> int:
    """Return `value` if it is an integer >= minimum, else raise ValueError naming `name`."""
    if isinstance(value, bool) or int(value) != value or value < minimum:
        raise ValueError(f"{name} must be an integer >= {minimum}, got {value!r}")
    return int(value)


def as_tensor(name: str, value: Tensor | float, like: Tensor) -> Tensor:
    """Turn a number into a tensor on `like`'s device and dtype; a tensor must already have `like`'s dtype."""
    if isinstance(value, Tensor):
        if not value.is_floating_point():
            raise ValueError(f"{name} must be a floating-point tensor, got dtype {value.dtype}")
        if value.dtype != like.dtype:
            raise ValueError(f"{name} has dtype {value.dtype} but the other inputs are {like.dtype}; "
                             "pass all tensors in one dtype")
        return value.to(device=like.device)
    return torch.as_tensor(float(value), device=like.device, dtype=like.dtype)


def check_same_dtype(**tensors: Tensor | None) -> None:
    """Raise ValueError naming the arguments unless all given tensors (None skipped) share one dtype."""
    given = {name: t for name, t in tensors.items() if isinstance(t, Tensor)}
    if len({t.dtype for t in given.values()}) > 1:
        listing = ", ".join(f"{name} {t.dtype}" for name, t in given.items())
        raise ValueError(f"inputs must share one dtype, got {listing}; cast them to one dtype")


def check_trailing(name: str, tensor: Tensor, trailing: tuple[int | None, ...], what: str) -> Tensor:
    """Check that `tensor` is floating point and ends in the dimensions `trailing` (None: any size).

    `what` names the expected layout in the error message, e.g. "(..., T, D) with D = 2".
    """
    if not isinstance(tensor, Tensor):
        raise ValueError(f"{name} must be a torch.Tensor, got {type(tensor).__name__}")
    if not tensor.is_floating_point():
        raise ValueError(f"{name} must be a floating-point tensor, got dtype {tensor.dtype}")
    if tensor.dim() < len(trailing) or any(
        want is not None and have != want for have, want in zip(tensor.shape[tensor.dim() - len(trailing):], trailing)
    ):
        raise ValueError(f"{name} must have shape {what}, got {tuple(tensor.shape)}")
    check_finite(name, tensor)
    return tensor


def check_times(name: str, times: Tensor) -> Tensor:
    """Check a time tensor (..., T) with T >= 1, floating point and finite (the latter a value check)."""
    check_trailing(name, times, (None,), "(..., T)")
    if times.shape[-1] == 0:
        raise ValueError(f"{name} must hold at least one time, got shape {tuple(times.shape)}")
    return times


def check_finite(name: str, tensor: Tensor) -> None:
    """Raise ValueError naming `name` if `tensor` holds NaN or inf (value check, see module doc)."""
    if _values_checkable(tensor) and not bool(torch.isfinite(tensor.detach()).all()):
        raise ValueError(f"{name} contains non-finite values (NaN or inf)")


def time_slack(dtype: torch.dtype, scale: float) -> float:
    """Round-off allowance (s) for times of `dtype` and magnitude up to `scale` (s) at a range boundary.

    64 units of round-off of the dtype, so that a float32 `linspace(0, tau, T)` or `k * dt` may end a few
    ulps past a tau that float32 cannot represent (0.1, 0.3, ...); at least 1e-9 relative, the allowance
    float64 times summed step by step need. Either way far below any time step that matters, and a time
    inside the slack only sees the basis held at its end value.
    """
    return max(64 * torch.finfo(dtype).eps, 1e-9) * abs(scale)


def check_within(name: str, tensor: Tensor, low: float, high: float, unit: str = "s") -> None:
    """Raise ValueError naming `name` if any entry is non-finite or outside [low, high] (value check)."""
    if not _values_checkable(tensor) or tensor.numel() == 0:
        return
    lo, hi = torch.stack(torch.aminmax(tensor.detach())).tolist()  # one sync; NaN propagates into both
    if not (math.isfinite(lo) and math.isfinite(hi)):
        raise ValueError(f"{name} contains non-finite values (NaN or inf)")
    slack = time_slack(tensor.dtype, max(abs(low), abs(high)))
    outside = max(low - lo, hi - high)
    if outside > slack:
        raise ValueError(f"{name} must lie in the covered range [{low:g}, {high:g}] {unit}, got values in "
                         f"[{lo:.10g}, {hi:.10g}] {unit} ({outside:.3g} {unit} outside)")


def check_not_before(name: str, times: Tensor, start: Tensor, start_name: str, scale: float) -> None:
    """Raise ValueError unless times (..., T) >= start (...,) per batch element (value check).

    `scale` (s) is the magnitude of the times, for the round-off slack.
    """
    if not _values_checkable(times, start) or times.numel() == 0:
        return
    early = float((start.detach()[..., None] - times.detach()).max())
    if early > time_slack(times.dtype, scale):
        raise ValueError(f"{name} must not lie before {start_name}, where the boundary state holds (before it the "
                         f"solution runs backwards and grows exponentially); got a time {early:.3g} s before it")


def check_indices(name: str, index: Tensor, size: int) -> None:
    """Raise ValueError unless the integer tensor `index` lies in [0, size) (value check)."""
    if not _values_checkable(index) or index.numel() == 0:
        return
    lo, hi = int(index.min()), int(index.max())
    if lo < 0 or hi >= size:
        raise ValueError(f"{name} must index into [0, {size}), got indices in [{lo}, {hi}]")
