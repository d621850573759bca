"""MuJoCo scenes, gymnasium environments, IK and PD tracking for the Panda tasks and hopper jump.

Importing this package registers the gymnasium ids of `mpil.envs.registration`. On a machine without a
display it defaults MUJOCO_GL to "egl" (MuJoCo reads it when it is first imported), so that
`render_mode="rgb_array"` works headless; set MUJOCO_GL yourself (e.g. "osmesa") to override.
"""

import os

if not os.environ.get("DISPLAY"):
    os.environ.setdefault("MUJOCO_GL", "egl")

from mpil.envs.box_pushing import BoxPushingEnv  # noqa: E402
from mpil.envs.hopper_jump import HopperJumpEnv  # noqa: E402
from mpil.envs.ik import DiffIK  # noqa: E402
from mpil.envs.pick import PickShiftEnv  # noqa: E402
from mpil.envs.registration import ENV_IDS, register_envs  # noqa: E402

register_envs()

__all__ = ["ENV_IDS", "BoxPushingEnv", "DiffIK", "HopperJumpEnv", "PickShiftEnv", "register_envs"]
