"""Episodic reinforcement learning with movement-primitive policies: trust-region projection layers (TRPL), the
ProDMP policy, critics, rollouts, and the algorithms (`mpil.rl.tce`, `mpil.rl.bbrl`, `mpil.rl.top_erl`; `trainer`
by name, one of `mpil.rl.config.ALGOS`)."""

from collections.abc import Callable
from pathlib import Path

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
    "w2_cov_projection", "trainer",
]


def trainer(algo: str) -> Callable[..., Path]:
    """The `train(cfg, out, *, init=None, collector=None) -> run folder` of algorithm `algo` (one of ALGOS); it
    refuses a config that names another algo."""
    import importlib

    from mpil.rl.config import ALGOS

    if algo not in ALGOS:
        raise ValueError(f"algo must be one of {ALGOS}, got {algo!r}")
    return importlib.import_module(f"mpil.rl.{algo}").train
