"""Imitation-learning models behind one interface: the deep ProDMP model of Fig. 3.4 and its baselines.

* `MPModel`: encoder -> aggregator -> decoder -> `MPHead`. With a ProDMP head and the pairwise NLL it is the
  dissertation's model; a ProMP head gives the ProMP baseline; a DMP head with a mean-only decoder and MSE is
  NN-DMP (numerical integration); a ProDMP head with MSE is the "ProDMP + MSE" ablation.
* `CNMP`: mean aggregation and a decoder queried per time step for an independent Gaussian (Seker et al.).

Every model maps observations (batch, M, ...) with an optional mask (batch, M) to an opaque prediction, then
answers `mean_trajectory`, `sample`, `loss` (training) and `nll` (evaluation) for it. Trajectories are
(..., T, D) on a time grid (T,) in s; `state` is an optional `BoundaryState` to start (replan) from, and
`start_index` restricts a loss to the times from that index on (the part after a replanning point).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, Literal

import torch
from torch import Tensor, nn

from mpil.models import losses
from mpil.models.aggregation import MeanAggregator
from mpil.models.decoders import GaussianDecoder, ParamGaussian
from mpil.models.encoders import VectorEncoder
from mpil.models.heads import MPHead
from mpil.mp import BoundaryState
from mpil.models.nets import LatentGaussian, mlp, positive

LossKind = Literal["pairwise_nll", "step_nll", "trajectory_nll", "mse"]
LOSSES: tuple[str, ...] = ("pairwise_nll", "step_nll", "trajectory_nll", "mse")


class TrajectoryModel(nn.Module):
    """Interface of the IL models (see module doc). Subclasses set `num_dof` and `has_distribution`."""

    num_dof: int
    has_distribution: bool
    encoder: nn.Module
    needs_state = False  # True when every prediction must be given a BoundaryState (robot state)

    def fit_normalization(self, times: Tensor, trajs: Tensor, obs: Tensor | None = None) -> None:
        """Set the fixed normalisations from training data: outputs from demos `trajs` (N, T, D) on `times`
        (T,), and, for a vector encoder, its inputs from observations `obs` (N, M, F)."""
        self.fit_output_normalization(times, trajs)
        if obs is not None and isinstance(self.encoder, VectorEncoder):
            self.encoder.fit_normalization(obs)

    def fit_output_normalization(self, times: Tensor, trajs: Tensor) -> None:
        raise NotImplementedError  # pragma: no cover

    def encode(self, obs: Tensor) -> LatentGaussian:
        """Latent observations (..., M, L) of observations (..., M, ...)."""
        return self.encoder(obs)

    def predict(self, latents: LatentGaussian, mask: Tensor | None = None) -> Any:
        raise NotImplementedError  # pragma: no cover

    def forward(self, obs: Tensor, mask: Tensor | None = None) -> Any:
        """Prediction from a set of observations (..., M, ...); `mask` (..., M) marks the present ones."""
        return self.predict(self.encode(obs), mask)

    def mean_trajectory(self, pred: Any, times: Tensor, state: BoundaryState | None = None) -> Tensor:
        raise NotImplementedError  # pragma: no cover

    def sample(self, pred: Any, times: Tensor, num_samples: int, *, state: BoundaryState | None = None,
               generator: torch.Generator | None = None) -> Tensor:
        raise NotImplementedError  # pragma: no cover

    def loss(self, pred: Any, traj: Tensor, times: Tensor, *, state: BoundaryState | None = None,
             start_index: int = 0, generator: torch.Generator | None = None) -> Tensor:
        raise NotImplementedError  # pragma: no cover

    def nll(self, pred: Any, traj: Tensor, times: Tensor, *, pairs: Tensor | None = None,
            state: BoundaryState | None = None) -> Tensor:
        raise NotImplementedError  # pragma: no cover


class MPModel(TrajectoryModel):
    """Encoder, aggregator, Gaussian decoder and MP head (Fig. 3.4), trained with `loss_kind`.

    Args:
        loss_kind: "pairwise_nll" (Eq. 3.22, the default), "step_nll" (ablation), "trajectory_nll" (small T)
            or "mse" (of the mean trajectory; NN-DMP and the MSE ablation).
        num_points: random time points per batch for the pairwise NLL (10 -> all 45 pairs).
        noise_var: observation noise sigma_n^2 of Eq. 3.20 (units^2) added to trajectory covariances.
    """

    def __init__(self, encoder: nn.Module, aggregator: nn.Module, decoder: GaussianDecoder, head: MPHead, *,
                 loss_kind: LossKind = "pairwise_nll", num_points: int = 10,
                 noise_var: float = losses.NOISE_VAR) -> None:
        super().__init__()
        if loss_kind not in LOSSES:
            raise ValueError(f"loss_kind must be one of {LOSSES}, got {loss_kind!r}")
        if decoder.num_params != head.num_params:
            raise ValueError(f"decoder predicts {decoder.num_params} parameters but the head's primitive has "
                             f"{head.num_params}")
        self.has_distribution = head.is_linear and decoder.chol_net is not None
        if loss_kind != "mse" and not self.has_distribution:
            raise ValueError(f"loss_kind={loss_kind!r} needs a covariance: use a ProDMP/ProMP head and a "
                             "decoder with full_cov=True, or loss_kind='mse'")
        if not noise_var > 0:
            raise ValueError(f"noise_var must be > 0, got {noise_var}")
        self.encoder, self.aggregator, self.decoder, self.head = encoder, aggregator, decoder, head
        self.num_dof = head.num_dof
        self.loss_kind, self.num_points, self.noise_var = loss_kind, int(num_points), float(noise_var)
        self.needs_state = head.spec.init == "given"

    def fit_output_normalization(self, times: Tensor, trajs: Tensor) -> None:
        self.head.fit_normalization(times, trajs)

    def predict(self, latents: LatentGaussian, mask: Tensor | None = None) -> ParamGaussian:
        """Gaussian over the primitive's parameters (mean (..., P), chol (..., P, P) or None)."""
        return self.head.denormalize(self.decoder(self.aggregator(latents, mask)))

    def mean_trajectory(self, pred: ParamGaussian, times: Tensor, state: BoundaryState | None = None) -> Tensor:
        return self.head.trajectory(pred, times, state)

    def sample(self, pred: ParamGaussian, times: Tensor, num_samples: int, *, state: BoundaryState | None = None,
               generator: torch.Generator | None = None) -> Tensor:
        return self.head.sample(pred, times, num_samples, state, generator).pos

    def loss(self, pred: ParamGaussian, traj: Tensor, times: Tensor, *, state: BoundaryState | None = None,
             start_index: int = 0, generator: torch.Generator | None = None) -> Tensor:
        if self.loss_kind == "mse":
            return losses.mse(self.mean_trajectory(pred, times[start_index:], state), traj[..., start_index:, :])
        if self.loss_kind == "pairwise_nll":
            pairs = losses.draw_pairs(times.shape[-1], self.num_points, start_index, generator, times.device)
            return self.nll(pred, traj, times, pairs=pairs, state=state)
        mp, params, init = self.head.linear_params(pred, state)
        assert params.chol is not None  # linear_params checked it
        fn = losses.step_nll if self.loss_kind == "step_nll" else losses.trajectory_nll
        return fn(mp, traj[..., start_index:, :], params.mean, params.chol, times[start_index:],
                  noise_var=self.noise_var, **init)

    def nll(self, pred: ParamGaussian, traj: Tensor, times: Tensor, *, pairs: Tensor | None = None,
            state: BoundaryState | None = None) -> Tensor:
        """Pairwise NLL (Eq. 3.22) on `pairs` (K, 2) of time indices, or the whole-trajectory NLL if None."""
        mp, params, init = self.head.linear_params(pred, state)
        assert params.chol is not None  # linear_params checked it
        if pairs is None:
            return losses.trajectory_nll(mp, traj, params.mean, params.chol, times, noise_var=self.noise_var,
                                         **init)
        return losses.pairwise_nll(mp, traj, params.mean, params.chol, times, pairs=pairs,
                                   noise_var=self.noise_var, **init)


class CNMP(TrajectoryModel):
    """Conditional neural movement primitive: mean-aggregated latent z, decoder (z, t / tau) -> mean, std.

    Table A.1: decoder MLP (L + 1)-128-128-128-(2 D). Per-step, per-DoF independent Gaussians, so samples
    carry no temporal or DoF correlation, and there are no initial-condition terms (a given `state` is ignored:
    a replan switches to the new prediction). Training queries `num_points` random target times per batch
    (as CNMPs are trained, and the same budget as the pairwise loss of the MP models): an unbiased estimate
    of the all-steps NLL at a thirtieth of the decoder cost for 301 steps.
    """

    has_distribution = True
    loc: Tensor  # buffers
    scale: Tensor

    def __init__(self, encoder: nn.Module, num_dof: int, tau: float, latent_dim: int = 128,
                 hidden: Sequence[int] = (128, 128, 128), act: str = "leaky_relu", min_std: float = 1e-2,
                 num_points: int = 10) -> None:
        super().__init__()
        if not tau > 0 or not min_std > 0:
            raise ValueError(f"tau and min_std must be > 0, got tau={tau}, min_std={min_std}")
        if num_points < 1:
            raise ValueError(f"num_points must be >= 1, got {num_points}")
        self.num_points = int(num_points)
        self.encoder, self.aggregator = encoder, MeanAggregator()
        self.num_dof, self.tau, self.min_std = int(num_dof), float(tau), float(min_std)
        self.decoder = mlp(latent_dim + 1, hidden, 2 * num_dof, act)
        self.register_buffer("loc", torch.zeros(num_dof))
        self.register_buffer("scale", torch.ones(num_dof))

    def fit_output_normalization(self, times: Tensor, trajs: Tensor) -> None:
        """Output normalisation: per-DoF mean and std of the demos `trajs` (N, T, D)."""
        self.loc.copy_(trajs.mean((0, 1)))
        self.scale.copy_(trajs.std((0, 1)).clamp(min=1e-6))

    def predict(self, latents: LatentGaussian, mask: Tensor | None = None) -> Tensor:
        """The aggregated latent z (..., L)."""
        return self.aggregator(latents, mask).mean

    def _steps(self, z: Tensor, times: Tensor) -> tuple[Tensor, Tensor]:
        """Per-step mean and std (..., T, D)."""
        t = (times / self.tau).to(z.dtype).expand(*z.shape[:-1], -1)[..., None]
        out = self.decoder(torch.cat([z[..., None, :].expand(*t.shape[:-1], -1), t], -1))
        mean, raw_std = out.chunk(2, -1)
        return self.loc + self.scale * mean, self.scale * positive(raw_std, self.min_std)

    def mean_trajectory(self, pred: Tensor, times: Tensor, state: BoundaryState | None = None) -> Tensor:
        return self._steps(pred, times)[0]

    def sample(self, pred: Tensor, times: Tensor, num_samples: int, *, state: BoundaryState | None = None,
               generator: torch.Generator | None = None) -> Tensor:
        mean, std = self._steps(pred, times)
        eps = torch.randn(*mean.shape[:-2], num_samples, *mean.shape[-2:], generator=generator,
                          dtype=mean.dtype, device=mean.device)
        return mean[..., None, :, :] + std[..., None, :, :] * eps

    def loss(self, pred: Tensor, traj: Tensor, times: Tensor, *, state: BoundaryState | None = None,
             start_index: int = 0, generator: torch.Generator | None = None) -> Tensor:
        steps = torch.randint(start_index, times.shape[-1], (self.num_points,), generator=generator,
                              device=times.device)  # the step NLL is a mean over steps: unbiased
        mean, std = self._steps(pred, times[steps])
        return losses.diagonal_step_nll(traj[..., steps, :], mean, std)

    def nll(self, pred: Tensor, traj: Tensor, times: Tensor, *, pairs: Tensor | None = None,
            state: BoundaryState | None = None) -> Tensor:
        """Pairwise NLL (sum of the two steps' NLLs, averaged over pairs) or the whole-trajectory NLL."""
        mean, std = self._steps(pred, times)
        per_step = losses.diagonal_step_nll(traj[..., None, :], mean[..., None, :], std[..., None, :])  # (..., T)
        if pairs is None:
            return per_step.sum(-1)
        return per_step[..., pairs].sum(-1).mean(-1)


class StepBC(TrajectoryModel):
    """Per-step behaviour cloning (the baseline of Table 3.2): an MLP from the current observation to the next
    command, trained with the MSE (in normalised units: the command minus its training mean, over its std).

    The current observation is the last one of the set (..., M, F) (M = 1 in its config); the next command is
    the target at local time dt of a segment (`mpil.il.data`: local 0 is the last executed command). Its
    "trajectory" holds that command at every asked time, so a closed loop replans it every step.
    """

    has_distribution = False
    loc: Tensor  # buffers
    scale: Tensor

    def __init__(self, encoder: nn.Module, num_dof: int, latent_dim: int = 128,
                 hidden: Sequence[int] = (128, 128, 128), act: str = "leaky_relu") -> None:
        super().__init__()
        self.encoder, self.num_dof = encoder, int(num_dof)
        self.decoder = mlp(latent_dim, hidden, num_dof, act)
        self.register_buffer("loc", torch.zeros(num_dof))
        self.register_buffer("scale", torch.ones(num_dof))

    def fit_output_normalization(self, times: Tensor, trajs: Tensor) -> None:
        """Per-DoF mean and std of the next commands trajs[:, 1] (N, D)."""
        self.loc.copy_(trajs[:, 1].mean(0))
        self.scale.copy_(trajs[:, 1].std(0).clamp(min=1e-6))

    def predict(self, latents: LatentGaussian, mask: Tensor | None = None) -> Tensor:
        """The next command in normalised units (..., D), from the latent of the current observation."""
        return self.decoder(latents.mean[..., -1, :])

    def mean_trajectory(self, pred: Tensor, times: Tensor, state: BoundaryState | None = None) -> Tensor:
        return (self.loc + self.scale * pred)[..., None, :].expand(*pred.shape[:-1], times.shape[-1], -1)

    def loss(self, pred: Tensor, traj: Tensor, times: Tensor, *, state: BoundaryState | None = None,
             start_index: int = 0, generator: torch.Generator | None = None) -> Tensor:
        return (pred - (traj[..., 1, :] - self.loc) / self.scale).pow(2).mean(-1)
