"""Gymnasium ids of the mpil environments (registered when `mpil.envs` is imported).

| id | env | reward | steps |
|---|---|---|---|
| mpil/BoxPushingDense-v0 | random box and target poses (the TCE/TOP-ERL `RandomInit` setting) | dense | 100 (2 s) |
| mpil/BoxPushingTemporalSparse-v0 | same | temporal sparse | 100 |
| mpil/BoxPushingTemporalSpatialSparse-v0 | same | temporal-spatial sparse | 100 |
| mpil/BoxPushingFixedTarget-v0 | random box, fixed target FIXED_TARGET (imitation, Sec. 3.5.3) | dense | 150 (3 s) |
| mpil/PickShift-v0 | picking with one object shift (Sec. 3.5.4) | shaped | 200 (4 s) |
| mpil/HopperJump-v0 | gymnasium's hopper jumping to a random goal (environments.md Sec. 2) | dense | 250 (2 s) |
| mpil/HopperJumpSparse-v0 | same | sparse (paid at the last step; TCE/TOP-ERL) | 250 |
| mpil/MetaWorld-<task>-v0 | a Meta-World MT50 task, random context each episode (needs metaworld) | dense | 500 |
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium.envs.registration import register, registry

from mpil.envs.meta_world import EPISODE_STEPS, MT50_TASKS

# target of the imitation variant (x m, y m, yaw rad); boxes start >= 0.15 m away, yaw within 45 deg of it
FIXED_TARGET = (0.5, 0.0, 0.0)
FIXED_TARGET_KWARGS: dict[str, Any] = dict(reward_type="dense", fixed_target=FIXED_TARGET, min_target_distance=0.15,
                           box_yaw_range=(-np.pi / 4, np.pi / 4), episode_steps=150)
# the benchmark of TCE / TOP-ERL (App. B.1.5): random box and target poses, the target >= 0.3 m away, 2 s
RANDOM_TARGET_KWARGS: dict[str, Any] = dict(reward_type="dense", episode_steps=100)
BOX_TARGETS: dict[str, dict[str, Any]] = {"fixed": FIXED_TARGET_KWARGS, "random": RANDOM_TARGET_KWARGS}
"""The box-push demo tasks by `mpil build-dataset box-push --target`: their BoxPushingEnv settings."""

ENV_IDS: dict[str, tuple[str, dict[str, Any], int]] = {
    "mpil/BoxPushingDense-v0": ("mpil.envs.box_pushing:BoxPushingEnv", RANDOM_TARGET_KWARGS, 100),
    "mpil/BoxPushingTemporalSparse-v0": ("mpil.envs.box_pushing:BoxPushingEnv",
                                         dict(reward_type="temporal_sparse"), 100),
    "mpil/BoxPushingTemporalSpatialSparse-v0": ("mpil.envs.box_pushing:BoxPushingEnv",
                                                dict(reward_type="temporal_spatial_sparse"), 100),
    "mpil/BoxPushingFixedTarget-v0": ("mpil.envs.box_pushing:BoxPushingEnv", FIXED_TARGET_KWARGS, 150),
    "mpil/PickShift-v0": ("mpil.envs.pick:PickShiftEnv", dict(episode_steps=200), 200),
    "mpil/HopperJump-v0": ("mpil.envs.hopper_jump:HopperJumpEnv", dict(reward_type="dense"), 250),
    "mpil/HopperJumpSparse-v0": ("mpil.envs.hopper_jump:HopperJumpEnv", dict(reward_type="sparse"), 250),
}


# one per MT50 task (`mpil.envs.meta_world.MetaWorldEpisodicEnv`); metaworld is imported only when one is made
METAWORLD_IDS: dict[str, tuple[str, dict[str, Any], int]] = {
    f"mpil/MetaWorld-{task}-v0": ("mpil.envs.meta_world:MetaWorldEpisodicEnv", dict(task=task), EPISODE_STEPS)
    for task in MT50_TASKS}


def register_envs() -> None:
    """Register every id of ENV_IDS and METAWORLD_IDS once (idempotent)."""
    for env_id, (entry_point, kwargs, steps) in {**ENV_IDS, **METAWORLD_IDS}.items():
        if env_id not in registry:
            register(id=env_id, entry_point=entry_point, kwargs=kwargs, max_episode_steps=steps)
