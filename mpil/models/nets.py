"""Small building blocks shared by the encoders, decoders and baselines."""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import torch
from torch import Tensor, nn
from torch.nn import functional as F

ACTIVATIONS: dict[str, type[nn.Module]] = {"leaky_relu": nn.LeakyReLU, "relu": nn.ReLU, "tanh": nn.Tanh,
                                            "elu": nn.ELU}


def activation(name: str) -> nn.Module:
    """The activation module called `name` (one of ACTIVATIONS)."""
    if name not in ACTIVATIONS:
        raise ValueError(f"activation must be one of {sorted(ACTIVATIONS)}, got {name!r}")
    return ACTIVATIONS[name]()


def mlp(in_features: int, hidden: Sequence[int], out_features: int, act: str = "leaky_relu") -> nn.Sequential:
    """Fully connected net in -> hidden... -> out with `act` between layers and a linear output."""
    sizes = [int(in_features), *map(int, hidden), int(out_features)]
    if any(s < 1 for s in sizes):
        raise ValueError(f"layer sizes must be >= 1, got {sizes}")
    layers: list[nn.Module] = []
    for i, (a, b) in enumerate(zip(sizes[:-1], sizes[1:])):
        layers.append(nn.Linear(a, b))
        if i < len(sizes) - 2:
            layers.append(activation(act))
    return nn.Sequential(*layers)


def positive(raw: Tensor, floor: float) -> Tensor:
    """softplus(raw) + floor: a variance or standard deviation bounded away from zero with finite gradients."""
    return F.softplus(raw) + floor


def num_tril(n: int) -> int:
    """Entries of an n x n lower-triangular matrix: n (n + 1) / 2 (1485 for the 54 digit parameters)."""
    return n * (n + 1) // 2


def tril_from_vector(raw: Tensor, n: int, min_diag: float) -> Tensor:
    """Lower Cholesky factor (..., n, n) from n (n + 1) / 2 unconstrained entries (..., n(n+1)/2).

    The diagonal goes through `positive` (so it is >= min_diag and the factor is always valid); the strictly
    lower entries are used as they are.
    """
    if raw.shape[-1] != num_tril(n):
        raise ValueError(f"raw must end in n(n+1)/2 = {num_tril(n)} entries for n = {n}, got {raw.shape[-1]}")
    rows, cols = torch.tril_indices(n, n, device=raw.device)
    chol = raw.new_zeros(*raw.shape[:-1], n, n)
    chol[..., rows, cols] = raw
    diag = positive(chol.diagonal(dim1=-2, dim2=-1), min_diag)
    return chol.tril(-1) + torch.diag_embed(diag)


class LatentGaussian(NamedTuple):
    """A factorised Gaussian in latent space: mean and variance (..., L)."""

    mean: Tensor
    var: Tensor
