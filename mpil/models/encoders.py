"""Observation encoders E_mu, E_sigma^2 (Fig. 3.4): one observation -> latent observation r_m and variance.

Each encoder holds two towers of the same architecture, one for r_m and one for sigma^2_{r_m} (Table A.1 lists
"Obs. encoder" and "Unc. encoder" with one setting). The variance says how informative the observation is;
Bayesian aggregation (Eq. 3.21) weights observations by its inverse. Observations carry any leading batch
dims, typically (batch, M observations, ...).
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import Tensor, nn

from mpil.models.nets import LatentGaussian, activation, mlp, positive


class _ConvTower(nn.Module):
    """Table A.1: conv 5x5 (1 -> c1), max-pool 2, conv 5x5 (c1 -> c2) with dropout, max-pool 2, then an MLP."""

    def __init__(self, image_size: int, channels: Sequence[int], kernel: int, dropout: float,
                 hidden: Sequence[int], latent_dim: int, act: str) -> None:
        super().__init__()
        c1, c2 = channels
        self.conv = nn.Sequential(
            nn.Conv2d(1, c1, kernel), nn.MaxPool2d(2), activation(act),
            nn.Conv2d(c1, c2, kernel), nn.Dropout2d(dropout), nn.MaxPool2d(2), activation(act),
            nn.Flatten(),
        )
        with torch.no_grad():
            flat = self.conv(torch.zeros(1, 1, image_size, image_size)).shape[-1]  # 980 for 40x40
        self.flat_features = flat
        self.mlp = mlp(flat, hidden, latent_dim, act)

    def forward(self, x: Tensor) -> Tensor:
        return self.mlp(self.conv(x))


class ImageEncoder(nn.Module):
    """CNN encoder for square single-channel images (..., H, W), uint8 in [0, 255] or float in [0, 1].

    Defaults are Table A.1: 40x40 input, channels 10 and 20, kernel 5, dropout 0.5 on the second conv,
    MLP 980-128-128-128-128, leaky ReLU. Returns LatentGaussian(r (..., L), sigma^2 (..., L)).
    `variance=False` builds no uncertainty tower and returns sigma^2 = 1 (for models that only use r).
    `channels_last=True` keeps the conv weights and activations in the NHWC memory format, in which the CPU conv
    and pooling kernels run faster (encoder forward 1.7x, backward 1.3x at batch 512, one thread); the same
    numbers to round-off, and the layout is not saved in the state dict, so checkpoints load into either.
    """

    def __init__(self, image_size: int = 40, latent_dim: int = 128, channels: Sequence[int] = (10, 20),
                 kernel: int = 5, dropout: float = 0.5, hidden: Sequence[int] = (128, 128, 128),
                 act: str = "leaky_relu", min_var: float = 1e-4, variance: bool = True,
                 channels_last: bool = True) -> None:
        super().__init__()
        if len(channels) != 2:
            raise ValueError(f"channels must name the two conv layers' outputs, got {tuple(channels)}")
        if not 0.0 <= dropout < 1.0:
            raise ValueError(f"dropout must be in [0, 1), got {dropout}")
        self.image_size, self.latent_dim, self.min_var = int(image_size), int(latent_dim), float(min_var)
        self.mean_tower = _ConvTower(image_size, channels, kernel, dropout, hidden, latent_dim, act)
        self.var_tower = (_ConvTower(image_size, channels, kernel, dropout, hidden, latent_dim, act)
                          if variance else None)
        self.set_channels_last(channels_last)

    def set_channels_last(self, channels_last: bool) -> None:
        """Switch the memory format of the conv weights (load_state_dict copies keep it) and activations."""
        self.memory_format = torch.channels_last if channels_last else torch.contiguous_format
        # torch's stubs of Module.to lack its (documented) memory_format keyword
        self.to(memory_format=self.memory_format)  # type: ignore[call-overload]

    def forward(self, images: Tensor) -> LatentGaussian:
        s = self.image_size
        if images.dim() < 2 or images.shape[-2:] != (s, s):
            raise ValueError(f"images must have shape (..., {s}, {s}), got {tuple(images.shape)}")
        lead = images.shape[:-2]
        x = images.float() / 255.0 if images.dtype == torch.uint8 else images
        x = x.reshape(-1, 1, s, s).contiguous(memory_format=self.memory_format)
        mean = self.mean_tower(x).reshape(*lead, self.latent_dim)
        if self.var_tower is None:
            return LatentGaussian(mean, torch.ones_like(mean))
        var = positive(self.var_tower(x), self.min_var).reshape(*lead, self.latent_dim)
        return LatentGaussian(mean, var)


class VectorEncoder(nn.Module):
    """MLP encoder for vector observations (..., in_features) (robot state, object pose, ...).

    Arguments as for `ImageEncoder`. Inputs are standardised by fixed buffers `loc`, `scale` (saved in
    checkpoints; set from the training observations by `fit_normalization`), since state features mix units
    and scales (m, rad, m/s).
    """

    loc: Tensor  # buffers
    scale: Tensor

    def __init__(self, in_features: int, latent_dim: int = 128, hidden: Sequence[int] = (128, 128, 128),
                 act: str = "leaky_relu", min_var: float = 1e-4, variance: bool = True) -> None:
        super().__init__()
        self.in_features, self.latent_dim, self.min_var = int(in_features), int(latent_dim), float(min_var)
        self.mean_net = mlp(in_features, hidden, latent_dim, act)
        self.var_net = mlp(in_features, hidden, latent_dim, act) if variance else None
        self.register_buffer("loc", torch.zeros(in_features))
        self.register_buffer("scale", torch.ones(in_features))

    def fit_normalization(self, obs: Tensor, min_scale: float = 1e-6) -> None:
        """Set loc/scale to the per-feature mean and std of observations `obs` (..., in_features)."""
        flat = obs.reshape(-1, self.in_features).to(self.loc.dtype)
        self.loc.copy_(flat.mean(0))
        self.scale.copy_(flat.std(0).clamp(min=min_scale))

    def forward(self, obs: Tensor) -> LatentGaussian:
        if obs.dim() < 1 or obs.shape[-1] != self.in_features:
            raise ValueError(f"obs must have shape (..., {self.in_features}), got {tuple(obs.shape)}")
        obs = (obs - self.loc) / self.scale
        mean = self.mean_net(obs)
        if self.var_net is None:
            return LatentGaussian(mean, torch.ones_like(mean))
        return LatentGaussian(mean, positive(self.var_net(obs), self.min_var))
