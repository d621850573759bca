"""The model part of an experiment config (`ModelConfig`) and the factory that wires the parts together."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

from mpil.models.aggregation import BayesianAggregator, MeanAggregator
from mpil.models.decoders import GaussianDecoder
from mpil.models.encoders import ImageEncoder, VectorEncoder
from mpil.models.heads import MPHead, MPSpec
from mpil.models.losses import NOISE_VAR
from mpil.models.models import CNMP, MPModel, StepBC, TrajectoryModel


@dataclass
class ModelConfig:
    """The network and its likelihood.

    type: "mp" (encoder -> aggregator -> decoder -> MP head; ProDMP, ProMP, NN-DMP, ProDMP+MSE), "cnmp" or
    "bc" (per-step behaviour cloning, `StepBC`: mean_hidden is its MLP; mp.num_dof its command size).
    encoder: "image" (CNN of Table A.1 for square single-channel images) or "vector" (MLP for state vectors).
    mp: the primitive (`MPSpec`). aggregator: "bayesian" (Eq. 3.21) or "mean". loss: "pairwise_nll",
    "step_nll", "trajectory_nll" or "mse". full_cov: predict the Cholesky factor (False: mean only).
    """

    type: Literal["mp", "cnmp", "bc"] = "mp"
    encoder: Literal["image", "vector"] = "image"
    mp: MPSpec = field(default_factory=MPSpec)
    aggregator: Literal["bayesian", "mean"] = "bayesian"
    loss: Literal["pairwise_nll", "step_nll", "trajectory_nll", "mse"] = "pairwise_nll"
    full_cov: bool = True
    latent_dim: int = 128
    encoder_hidden: list[int] = field(default_factory=lambda: [128, 128, 128])
    mean_hidden: list[int] = field(default_factory=lambda: [128, 128, 128])
    chol_hidden: list[int] = field(default_factory=lambda: [256, 256, 256, 256])
    dropout: float = 0.5
    activation: str = "leaky_relu"
    min_std: float = 1e-3
    num_points: int = 10
    noise_var: float = NOISE_VAR

    def __post_init__(self) -> None:
        if self.type not in ("mp", "cnmp", "bc"):
            raise ValueError(f"model.type must be 'mp', 'cnmp' or 'bc', got {self.type!r}")
        if self.aggregator not in ("bayesian", "mean"):
            raise ValueError(f"model.aggregator must be 'bayesian' or 'mean', got {self.aggregator!r}")
        # added to the covariance's diagonal before a Cholesky factorisation: negative or NaN breaks it far later
        if not (math.isfinite(self.noise_var) and self.noise_var >= 0.0):
            raise ValueError(f"model.noise_var must be a finite variance >= 0 (units of the trajectory squared), got "
                             f"{self.noise_var}")
        if not (math.isfinite(self.min_std) and self.min_std > 0.0):
            raise ValueError(f"model.min_std must be a finite std > 0, got {self.min_std}")
        if not 0.0 <= self.dropout < 1.0:
            raise ValueError(f"model.dropout must be in [0, 1), got {self.dropout}")


def build_model(cfg: ModelConfig, obs_shape: tuple[int, ...] = (40, 40)) -> TrajectoryModel:
    """The model of `cfg` for observations of shape `obs_shape`: (H, W) images (square, single channel, px)
    for the image encoder, (F,) vectors for the vector encoder."""
    needs_var = cfg.type == "mp" and cfg.full_cov  # only the Cholesky decoder consumes sigma^2_z
    variance = cfg.type != "bc" and (needs_var or cfg.aggregator == "bayesian")
    if cfg.encoder == "image":
        if len(obs_shape) != 2 or obs_shape[0] != obs_shape[1]:
            raise ValueError(f"model.encoder 'image' needs square (H, W) observations, got shape {tuple(obs_shape)}")
        encoder: ImageEncoder | VectorEncoder = ImageEncoder(
            obs_shape[0], cfg.latent_dim, dropout=cfg.dropout, hidden=cfg.encoder_hidden, act=cfg.activation,
            variance=variance)
    else:
        if len(obs_shape) != 1:
            raise ValueError(f"model.encoder 'vector' needs (F,) observations, got shape {tuple(obs_shape)}")
        encoder = VectorEncoder(obs_shape[0], cfg.latent_dim, hidden=cfg.encoder_hidden, act=cfg.activation,
                                variance=variance)
    if cfg.type == "bc":
        return StepBC(encoder, cfg.mp.num_dof, cfg.latent_dim, cfg.mean_hidden, cfg.activation)
    if cfg.type == "cnmp":
        return CNMP(encoder, cfg.mp.num_dof, cfg.mp.tau, cfg.latent_dim, cfg.mean_hidden, cfg.activation,
                    num_points=cfg.num_points)
    head = MPHead(cfg.mp)
    aggregator = BayesianAggregator(cfg.latent_dim) if cfg.aggregator == "bayesian" else MeanAggregator()
    decoder = GaussianDecoder(cfg.latent_dim, head.num_params, cfg.mean_hidden, cfg.chol_hidden, cfg.activation,
                              full_cov=cfg.full_cov, min_std=cfg.min_std)
    return MPModel(encoder, aggregator, decoder, head, loss_kind=cfg.loss, num_points=cfg.num_points,
                   noise_var=cfg.noise_var)
