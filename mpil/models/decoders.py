"""Decoders D_mu, D_L (Fig. 3.4): latent state -> Gaussian over MP parameters, N(mu_wg, L L^T).

As in the dissertation (and Volpp et al.), the latent posterior is not sampled: its mean feeds the mean
decoder and its variance the Cholesky decoder. Outputs are in normalised parameter units; `MPHead` maps them
to the primitive's own units.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

from torch import Tensor, nn

from mpil.models.nets import LatentGaussian, mlp, num_tril, tril_from_vector


class ParamGaussian(NamedTuple):
    """Mean (..., P) and lower Cholesky factor (..., P, P) of a Gaussian over flat MP parameters.

    `chol` is None for mean-only models (trained with MSE).
    """

    mean: Tensor
    chol: Tensor | None


class GaussianDecoder(nn.Module):
    """MLP decoders for the parameter mean and the full Cholesky factor (Table A.1 sizes by default).

    Args:
        latent_dim: size of the latent state (128).
        num_params: P, e.g. 54 for the digits (2-D start point + 2 x (25 weights + goal)).
        mean_hidden: hidden sizes of D_mu (128, 128, 128).
        chol_hidden: hidden sizes of D_L (256 x 4); its output has P (P + 1) / 2 entries (1485 for P = 54).
        full_cov: False builds no D_L (mean-only models such as NN-DMP and ProDMP + MSE).
        min_std: floor on the Cholesky diagonal (normalised units), so the factor is always valid.
    """

    def __init__(self, latent_dim: int, num_params: int, mean_hidden: Sequence[int] = (128, 128, 128),
                 chol_hidden: Sequence[int] = (256, 256, 256, 256), act: str = "leaky_relu",
                 full_cov: bool = True, min_std: float = 1e-3) -> None:
        super().__init__()
        if not min_std > 0:
            raise ValueError(f"min_std must be > 0, got {min_std}")
        self.num_params, self.min_std = int(num_params), float(min_std)
        self.mean_net = mlp(latent_dim, mean_hidden, num_params, act)
        self.chol_net = mlp(latent_dim, chol_hidden, num_tril(num_params), act) if full_cov else None

    def forward(self, latent: LatentGaussian) -> ParamGaussian:
        mean = self.mean_net(latent.mean)
        if self.chol_net is None:
            return ParamGaussian(mean, None)
        return ParamGaussian(mean, tril_from_vector(self.chol_net(latent.var), self.num_params, self.min_std))
