"""Argument checks for `mpil.mp`.

Shape and hyperparameter checks are static (no device sync) and always run. Checks on tensor *values*
(finite entries, times inside the covered range) need a host sync; like `torch.distributions`' argument
validation they run by default and can be switched off for speed with `set_validation(False)` or the
`validation(False)` context manager. They are skipped automatically while `torch.compile` traces and inside
`torch.func` transforms (vmap, grad), where data-dependent Python control flow is not allowed.
"""

from __future__ import annotations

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


def _values_checkable(tensor: Tensor) -> bool:
    if not _validate_values or torch.compiler.is_compiling():
        return False
    return not torch._C._functorch.is_functorch_wrapped_tensor(tensor)


def check_positive(name: str, value: float) -> float:
    """Return `value` as float if it is a finite number > 0, else raise ValueError naming `name`."""
    value = float(value)
    if not value > 0 or value == float("inf"):
        raise ValueError(f"{name} must be a finite number > 0, got {value}")
    return value


def check_count(name: str, value: int, minimum: int = 1) -> int:
    """Return `value` if it is an integer >= minimum, else raise ValueError naming `name`."""
    if isinstance(value, bool) or int(value) != value or value < minimum:
        raise ValueError(f"{name} must be an integer >= {minimum}, got {value!r}")
    return int(value)


def as_tensor(name: str, value: Tensor | float, like: Tensor) -> Tensor:
    """Turn a number into a tensor on `like`'s device and dtype; tensors must be floating point."""
    if isinstance(value, Tensor):
        if not value.is_floating_point():
            raise ValueError(f"{name} must be a floating-point tensor, got dtype {value.dtype}")
        return value.to(device=like.device, dtype=like.dtype)
    return torch.as_tensor(float(value), device=like.device, dtype=like.dtype)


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


def check_finite(name: str, tensor: Tensor) -> None:
    """Raise ValueError naming `name` if `tensor` holds NaN or inf (value check, see module doc)."""
    if _values_checkable(tensor) and not bool(torch.isfinite(tensor.detach()).all()):
        raise ValueError(f"{name} contains non-finite values (NaN or inf)")


def check_within(name: str, tensor: Tensor, low: float, high: float, unit: str = "s") -> None:
    """Raise ValueError naming `name` if any entry lies outside [low, high] (value check)."""
    if not _values_checkable(tensor) or tensor.numel() == 0:
        return
    lo, hi = float(tensor.detach().min()), float(tensor.detach().max())
    # a relative slack of 1e-9 absorbs round-off in times computed as k * dt
    slack = 1e-9 * max(1.0, abs(high))
    if lo < low - slack or hi > high + slack:
        raise ValueError(
            f"{name} must lie in the covered range [{low:g}, {high:g}] {unit}, got values in [{lo:g}, {hi:g}] {unit}"
        )
