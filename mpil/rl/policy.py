"""The episodic policy: context observation s -> Gaussian pi(w|s) = N(w | mu(s), L L^T) over ProDMP parameters w.

It is the same kind of object as the IL model (`mpil.models`): observations -> a `ParamGaussian` over the
flat, DoF-major ProDMP parameters [w_1..w_B, g] per DoF. The mean is any module `obs (N, F) -> (N, P)`: by
default an MLP with orthogonal initialisation (gain sqrt 2 on hidden layers, 0.01 on the output, zero biases),
or the mean path of an IL `MPModel` (`il_mean`), so an imitation-learned policy can be fine-tuned.

The Cholesky factor is state-independent by default (every reference config): one learned vector of
P + P(P-1)/2 entries, diagonal through softplus(x) + min_std, strictly-lower entries raw; initialised to
init_std * I. With `contextual_cov` a second MLP of the context outputs that vector instead.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch
from torch import Tensor, nn

from mpil.models import MPModel, MPSpec, ParamGaussian, VectorEncoder, tril_from_vector
from mpil.models.nets import mlp, num_tril
from mpil.mp import ProDMP
from mpil.policies import ObservationProcessor


def orthogonal_mlp(in_features: int, hidden: Sequence[int], out_features: int, act: str,
                   output_gain: float) -> nn.Sequential:
    """`mpil.models.nets.mlp` with orthogonal weights (gain sqrt 2 hidden, `output_gain` output), zero biases."""
    net = mlp(in_features, hidden, out_features, act)
    linears = [m for m in net if isinstance(m, nn.Linear)]
    for i, layer in enumerate(linears):
        nn.init.orthogonal_(layer.weight, gain=output_gain if i == len(linears) - 1 else math.sqrt(2))
        nn.init.zeros_(layer.bias)
    return net


def _softplus_inverse(y: float) -> float:
    return math.log(math.expm1(y))


class EpisodicPolicy(nn.Module):
    """obs (N, F) -> ParamGaussian(mean (N, P), chol (P, P) shared, or (N, P, P) with a contextual covariance).

    Args:
        mean_net: module obs (N, F) -> mean (N, P) in ProDMP parameter units.
        num_params: P.
        min_std: floor on the diagonal of L (parameter units); init_std: initial diagonal of L.
        cov_net: module obs (N, F) -> (N, P(P+1)/2) raw factor entries (a contextual covariance), or None.
    """

    def __init__(self, mean_net: nn.Module, num_params: int, *, min_std: float = 1e-4, init_std: float = 1.0,
                 cov_net: nn.Module | None = None) -> None:
        super().__init__()
        if not 0 < min_std < init_std:
            raise ValueError(f"need 0 < min_std < init_std, got min_std={min_std}, init_std={init_std}")
        self.mean_net, self.cov_net = mean_net, cov_net
        self.num_params, self.min_std = int(num_params), float(min_std)
        raw = torch.zeros(num_tril(self.num_params))
        rows, cols = torch.tril_indices(self.num_params, self.num_params)
        raw[rows == cols] = _softplus_inverse(init_std - min_std)
        # with a contextual covariance the vector is the bias the network's (near-zero) output is added to
        self.chol_raw = nn.Parameter(raw)

    @property
    def contextual_cov(self) -> bool:
        return self.cov_net is not None

    def forward(self, obs: Tensor) -> ParamGaussian:
        mean = self.mean_net(obs)
        raw = self.chol_raw if self.cov_net is None else self.chol_raw + self.cov_net(obs)
        return ParamGaussian(mean, tril_from_vector(raw, self.num_params, self.min_std))

    @torch.no_grad()
    def set_chol(self, chol: Tensor) -> None:
        """Overwrite the state-independent factor with `chol` (P, P) (BBRL's `set_variance`)."""
        if self.cov_net is not None:
            raise ValueError("set_variance needs a state-independent covariance (policy.contextual_cov: false)")
        rows, cols = torch.tril_indices(self.num_params, self.num_params, device=chol.device)
        raw = chol[rows, cols].clone()
        diag = rows == cols
        # inverse of softplus(x) + min_std, safe for diagonals at the floor
        excess = (raw[diag] - self.min_std).clamp_min(1e-12)
        raw[diag] = excess + torch.log(-torch.expm1(-excess))
        self.chol_raw.copy_(raw.to(self.chol_raw))


def sample_params(dist: ParamGaussian, eps: Tensor) -> Tensor:
    """Reparameterised samples w = mu + L eps of N(mu, L L^T) from standard normal draws eps (differentiable in mu
    and L): dist over (N, P) (L (P, P) shared or (N, P, P)), eps (N, P), or (N, S, P) for S samples per context
    -> w, eps's shape."""
    assert dist.chol is not None  # a policy's Gaussian has a factor
    extra = (1,) * (eps.dim() - dist.mean.dim())  # the sample dims between the batch and the parameters
    mean = dist.mean.reshape(*dist.mean.shape[:1], *extra, -1)
    chol = dist.chol if dist.chol.dim() == 2 else dist.chol.reshape(*dist.chol.shape[:1], *extra, *dist.chol.shape[1:])
    return mean + (chol @ eps[..., None]).squeeze(-1)


def build_policy(obs_dim: int, num_params: int, hidden: Sequence[int], activation: str, *, min_std: float,
                 init_std: float, contextual_cov: bool, mean_net: nn.Module | None = None) -> EpisodicPolicy:
    """The reference policy (orthogonal MLP mean, optional contextual covariance), or one around `mean_net`."""
    if mean_net is None:
        mean_net = orthogonal_mlp(obs_dim, hidden, num_params, activation, output_gain=0.01)
    cov_net = orthogonal_mlp(obs_dim, hidden, num_tril(num_params), activation, output_gain=0.01) \
        if contextual_cov else None
    return EpisodicPolicy(mean_net, num_params, min_std=min_std, init_std=init_std, cov_net=cov_net)


class ILMean(nn.Module):
    """The mean path of an IL `MPModel` as a policy mean: obs (N, F) -> its parameter mean in the RL ProDMP's
    parameters (N, P): times the IL ProDMP's fixed parameter scale, divided by the RL one's (`inv_scale`; the
    IL head usually predicts unscaled parameters, the RL policy scaled ones).

    processor: the IL policy's observation processor; the context is the observation at the episode start
    (init_time = 0), which it turns into the one-observation set the model was trained on (its time features 0)."""

    def __init__(self, model: MPModel, inv_scale: Tensor, processor: ObservationProcessor) -> None:
        super().__init__()
        self.model, self.processor = model, processor
        self.register_buffer("inv_scale", inv_scale)

    def forward(self, obs: Tensor) -> Tensor:
        return self.model(self.processor.episode_start(obs)).mean * self.inv_scale


SHARED_MP_KEYS = ("num_dof", "num_basis", "tau", "alpha", "alpha_phase", "basis_width", "relative_goal")
"""The `mp` settings an IL model must share with the RL task to start its policy (the scales may differ)."""


def il_mean(model: nn.Module, *, obs_dim: int, spec: MPSpec, prodmp: ProDMP, source: str,
            processor: ObservationProcessor) -> ILMean:
    """Check that an IL model fits the task and wrap its mean (`ILMean`); ValueError naming the mismatch.

    Args:
        model: an IL model (of an `mpil.policies` policy file).
        obs_dim: the task's context size F.
        spec, prodmp: the RL config's `mp` and the task's ProDMP built from it.
        source: how to name the model in messages (the --init run).
        processor: the IL policy's observation processor (its time features follow the context's F values).
    """
    if not isinstance(model, MPModel):
        raise ValueError(f"--init {source}: a {type(model).__name__} has no ProDMP parameter mean; need an MP model")
    il = model.head.spec
    if not isinstance(model.encoder, VectorEncoder) or processor.kind != "vectors":
        raise ValueError(f"--init {source}: the model has an image encoder; the task's context is a vector of "
                         f"{obs_dim} values")
    if spec.relative_goal:
        raise ValueError(f"--init {source}: the IL model predicts absolute goals; set mp.relative_goal=false")
    checks = [("observation size", model.encoder.in_features - len(processor.time_features), obs_dim),
              ("mp.kind", il.kind, "prodmp"), ("mp.init", il.init, "given")]
    checks += [(f"mp.{key}", getattr(il, key), getattr(spec, key)) for key in SHARED_MP_KEYS]
    for name, have, need in checks:
        if have != need:
            raise ValueError(f"--init {source}: the IL model's {name} is {have!r}, the task needs {need!r}")
    assert isinstance(model.head.mp, ProDMP)  # kind "prodmp", checked above
    d = spec.num_dof
    return ILMean(model, model.head.mp.param_scale.repeat(d) / prodmp.param_scale.repeat(d), processor)
