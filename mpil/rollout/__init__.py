"""Executing movement primitives: replanned paths in trajectory space (`replanning`) and in the simulator
through IK and PD tracking (`sim`). Imports torch; the numpy-only control law lives in `mpil.envs.control`."""

from mpil.rollout.replanning import Replanned, replan

__all__ = ["Replanned", "replan"]
