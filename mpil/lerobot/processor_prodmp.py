"""The pre- and post-processors of `--policy.type=prodmp`: LeRobot's defaults (batching, device), with the
identity normalisation of `ProDMPConfig` (the model standardises its own inputs and parameters)."""

from __future__ import annotations

from typing import Any

import torch
from lerobot.processor import PolicyAction, PolicyProcessorPipeline, make_default_pre_post_processors

from mpil.lerobot.configuration_prodmp import ProDMPConfig


def make_prodmp_pre_post_processors(
        config: ProDMPConfig, dataset_stats: dict[str, dict[str, torch.Tensor]] | None = None
) -> tuple[PolicyProcessorPipeline[dict[str, Any], dict[str, Any]],
           PolicyProcessorPipeline[PolicyAction, PolicyAction]]:
    return make_default_pre_post_processors(config, dataset_stats, normalizer_device=config.device)
