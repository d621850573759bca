"""Build an IL model from its config (`ModelConfig`): the one place that wires the parts together."""

from __future__ import annotations

from mpil.il.config import ModelConfig
from mpil.models import (CNMP, BayesianAggregator, GaussianDecoder, ImageEncoder, MeanAggregator, MPHead,
                         MPModel, TrajectoryModel)


def build_model(cfg: ModelConfig, image_size: int = 40) -> TrajectoryModel:
    """The model of `cfg` for square single-channel images of side `image_size` (px)."""
    needs_var = cfg.type == "mp" and cfg.full_cov  # only the Cholesky decoder consumes sigma^2_z
    encoder = ImageEncoder(image_size, cfg.latent_dim, dropout=cfg.dropout, hidden=cfg.encoder_hidden,
                           act=cfg.activation, variance=needs_var or cfg.aggregator == "bayesian")
    if cfg.type == "cnmp":
        return CNMP(encoder, cfg.mp.num_dof, cfg.mp.tau, cfg.latent_dim, cfg.mean_hidden, cfg.activation,
                    num_points=cfg.num_points)
    head = MPHead(cfg.mp)
    aggregator = BayesianAggregator(cfg.latent_dim) if cfg.aggregator == "bayesian" else MeanAggregator()
    decoder = GaussianDecoder(cfg.latent_dim, head.num_params, cfg.mean_hidden, cfg.chol_hidden, cfg.activation,
                              full_cov=cfg.full_cov, min_std=cfg.min_std)
    return MPModel(encoder, aggregator, decoder, head, loss_kind=cfg.loss, num_points=cfg.num_points,
                   noise_var=cfg.noise_var)
