"""State-value critic V_phi(s) and its input normalisation, shared by TCE (Eq. 4.8) and BBRL (Eq. 4.1).

`ValueNet`: V(s) as an orthogonally initialised MLP (gain sqrt 2 hidden, 1 output). `RunningNorm`: the
running mean / variance of the critic's inputs (SB3-style parallel update, no clipping), updated once per
iteration with the new batch before V is evaluated (TCE's `norm_step_obs`); BBRL's critic sees the context.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import Tensor, nn

from mpil.rl.policy import orthogonal_mlp


class RunningNorm(nn.Module):
    """Running mean and variance of feature vectors (F,), as buffers (saved in checkpoints)."""

    mean: Tensor
    var: Tensor
    count: Tensor

    def __init__(self, features: int, eps: float = 1e-8) -> None:
        super().__init__()
        self.eps = float(eps)
        self.register_buffer("mean", torch.zeros(features, dtype=torch.float64))
        self.register_buffer("var", torch.ones(features, dtype=torch.float64))
        self.register_buffer("count", torch.tensor(1e-4, dtype=torch.float64))

    @torch.no_grad()
    def update(self, x: Tensor) -> None:
        """Merge the statistics of a batch x (..., F) (Chan et al.'s parallel update)."""
        flat = x.reshape(-1, x.shape[-1]).to(self.mean)
        n = flat.shape[0]
        batch_mean, batch_var = flat.mean(0), flat.var(0, unbiased=False)
        delta = batch_mean - self.mean
        total = self.count + n
        self.mean += delta * n / total
        self.var.copy_((self.var * self.count + batch_var * n + delta**2 * self.count * n / total) / total)
        self.count.copy_(total)

    def forward(self, x: Tensor) -> Tensor:
        return ((x - self.mean.to(x)) / torch.sqrt(self.var.to(x) + self.eps))


class ValueNet(nn.Module):
    """V(s): states (..., F) -> values (...,), on inputs normalised by its `RunningNorm`."""

    def __init__(self, features: int, hidden: Sequence[int] = (256, 256), act: str = "leaky_relu") -> None:
        super().__init__()
        self.norm = RunningNorm(features)
        self.net = orthogonal_mlp(features, hidden, 1, act, output_gain=1.0)

    def forward(self, states: Tensor) -> Tensor:
        return self.net(self.norm(states)).squeeze(-1)


def fit_value(critic: ValueNet, opt: torch.optim.Optimizer, states: Tensor, targets: Tensor, *, epochs: int,
              minibatches: int, generator: torch.Generator) -> float:
    """Regress V(states) (M, F) onto targets (M,) with MSE: `epochs` passes of `minibatches` shuffled splits.
    Returns the mean loss of the last pass."""
    m = states.shape[0]
    size = -(-m // minibatches)
    losses: list[float] = []
    for _ in range(epochs):
        order = torch.randperm(m, generator=generator).to(states.device)
        losses = []
        for start in range(0, m, size):
            idx = order[start:start + size]
            loss = (critic(states[idx]) - targets[idx]).pow(2).mean()
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            losses.append(loss.item())
    return sum(losses) / len(losses)
