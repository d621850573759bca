"""Episodic reinforcement learning with movement-primitive policies: trust-region projection layers (TRPL)."""

from mpil.rl.projections import (
    KINDS,
    cov_distance,
    distance,
    entropy_projection,
    entropy_target,
    frobenius_cov_projection,
    kl_cov_projection,
    mean_distance,
    project,
    project_cov,
    project_mean,
    trust_region_loss,
    w2_cov_projection,
)

__all__ = [
    "KINDS", "cov_distance", "distance", "entropy_projection", "entropy_target", "frobenius_cov_projection",
    "kl_cov_projection", "mean_distance", "project", "project_cov", "project_mean", "trust_region_loss",
    "w2_cov_projection",
]
