"""Set aggregation of latent observations into one latent state (Sec. 3.4, Fig. 3.4 "A").

Inputs are the encoder outputs for M observations, r and sigma^2_r (..., M, L), and an optional mask (..., M)
(True = observation present) so a batch can mix different numbers of observations. Both aggregators are
invariant to the order of the observations.
"""

from __future__ import annotations

import math

import torch
from torch import Tensor, nn

from mpil.models.nets import LatentGaussian


def _check(latents: LatentGaussian, mask: Tensor | None) -> Tensor:
    """The mask as a float (..., M, 1) weight, all ones when None."""
    mean, var = latents
    if mean.dim() < 2 or mean.shape != var.shape:
        raise ValueError(f"latent mean and var must both have shape (..., M, L), got {tuple(mean.shape)} and "
                         f"{tuple(var.shape)}")
    if mask is None:
        return mean.new_ones(mean.shape[:-1]).unsqueeze(-1)
    if mask.dtype != torch.bool or mask.shape != mean.shape[:-1]:
        raise ValueError(f"mask must be a bool tensor of shape {tuple(mean.shape[:-1])} (..., M), got "
                         f"{tuple(mask.shape)} {mask.dtype}")
    return mask.to(mean.dtype).unsqueeze(-1)


class BayesianAggregator(nn.Module):
    """Bayesian aggregation (Eq. 3.21; Volpp et al.): the Gaussian posterior over z from a learned prior
    N(mu_0, sigma^2_0) and M Gaussian "observations" of z, N(r_m, sigma^2_{r_m}), all factorised:

        sigma^2_z = [1 / sigma^2_0 + sum_m 1 / sigma^2_{r_m}]^-1
        mu_z      = mu_0 + sigma^2_z * sum_m (r_m - mu_0) / sigma^2_{r_m}

    Observations with a smaller variance get a larger weight; with no observation the posterior is the prior.
    Parameter-free apart from the prior (initialised to mean `prior_mean`, variance `prior_var`).
    """

    def __init__(self, latent_dim: int, prior_mean: float = 0.0, prior_var: float = 1.0,
                 learn_prior: bool = True) -> None:
        super().__init__()
        if not prior_var > 0:
            raise ValueError(f"prior_var must be > 0, got {prior_var}")
        mean = torch.full((latent_dim,), float(prior_mean))
        log_var = torch.full((latent_dim,), math.log(prior_var))
        self.prior_mean = nn.Parameter(mean, requires_grad=learn_prior)
        self.prior_log_var = nn.Parameter(log_var, requires_grad=learn_prior)

    def forward(self, latents: LatentGaussian, mask: Tensor | None = None) -> LatentGaussian:
        weight = _check(latents, mask)
        r, var_r = latents
        mu0, var0 = self.prior_mean.to(r.dtype), self.prior_log_var.to(r.dtype).exp()
        precision = weight / var_r  # masked observations carry zero precision
        var_z = 1.0 / (1.0 / var0 + precision.sum(-2))
        mean_z = mu0 + var_z * (precision * (r - mu0)).sum(-2)
        return LatentGaussian(mean_z, var_z)


class MeanAggregator(nn.Module):
    """Mean aggregation (CNMP, neural processes): every observation counts the same.

    Returns the average r and, so that variance decoders keep their input, the average sigma^2_r divided by
    the number of observations (the variance of the mean of independent observations). Each batch element
    needs at least one observation.
    """

    def forward(self, latents: LatentGaussian, mask: Tensor | None = None) -> LatentGaussian:
        weight = _check(latents, mask)
        count = weight.sum(-2).clamp(min=1.0)
        mean = (weight * latents.mean).sum(-2) / count
        var = (weight * latents.var).sum(-2) / count**2
        return LatentGaussian(mean, var)
