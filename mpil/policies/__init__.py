"""Policies as saved units: a model with its observation processor and action space, in one file.

`load(path)` reads a policy file (or a train-il run folder's policy.pt) into a `TrajectoryPolicy`; train-il writes
one with every best checkpoint; `mpil eval il`, RL fine-tuning's --init and integrations read it.
"""

from mpil.policies.policy import (POLICY_FILE, ActionSpace, History, Mode, Plan, TrajectoryPolicy, gripper_rule, load,
                                  step_velocity)
from mpil.policies.processor import ObservationProcessor, array_columns

__all__ = ["POLICY_FILE", "ActionSpace", "History", "Mode", "ObservationProcessor", "Plan", "TrajectoryPolicy",
           "array_columns", "gripper_rule", "load", "step_velocity"]
