"""Replanning in trajectory space: a sequence of plans, each started from the state of the path executed so far.

The digit evaluation (three-step writing, Fig. 3.8) and the ProDMP demo figure execute plans this way; the
simulator does the same through PD tracking (`mpil.rollout.sim`). A ProDMP started from the executed state
(position and velocity) continues it smoothly; a primitive without initial-condition terms (ProMP, CNMP)
jumps to its new plan.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import torch
from torch import Tensor

from mpil.mp import BoundaryState, finite_difference_velocity


class Replanned(NamedTuple):
    """The executed path (..., T, D), the start index of each plan, the plans themselves (plan i on
    times[starts[i]:]) and the position / velocity jump (..., number of replans) at each switch."""

    executed: Tensor
    starts: list[int]
    plans: list[Tensor]
    pos_jumps: Tensor
    vel_jumps: Tensor


def replan(plan: Callable[[int, BoundaryState | None], Tensor], times: Tensor, starts: list[int]) -> Replanned:
    """Execute `plan(i, state)` for i = 0, 1, ...: plan i covers times[starts[i]:] and is executed until the
    next start. The first plan gets no state (it starts where the primitive says); each later one gets the
    executed path's state at its start, with the velocity from past steps only (causal second-order
    differences), as a controller would know it. starts[0] must be 0; later starts need 2 executed steps.
    """
    if not starts or starts[0] != 0 or any(b <= a + 1 for a, b in zip(starts, starts[1:])):
        raise ValueError(f"starts must begin at 0 and increase by >= 2 steps, got {starts}")
    if starts[-1] > times.shape[0] - 3:
        raise ValueError(f"the last start ({starts[-1]}) must leave >= 3 of the {times.shape[0]} times")
    executed = plan(0, None)
    plans, pos_jumps, vel_jumps = [executed], [], []
    for i, k in enumerate(starts[1:], 1):
        vel = finite_difference_velocity(executed[..., :k + 1, :], times[:k + 1])[..., -1, :]
        new = plan(i, BoundaryState(times[k], executed[..., k, :], vel))
        new_vel = finite_difference_velocity(new[..., :3, :], times[k:k + 3])[..., 0, :]
        pos_jumps.append((new[..., 0, :] - executed[..., k, :]).norm(dim=-1))
        vel_jumps.append((new_vel - vel).norm(dim=-1))
        executed = torch.cat([executed[..., :k, :], new], -2)
        plans.append(new)
    lead = executed.shape[:-2]
    stack = (lambda xs: torch.stack(xs, -1)) if pos_jumps else (lambda xs: executed.new_zeros(*lead, 0))
    return Replanned(executed, list(starts), plans, stack(pos_jumps), stack(vel_jumps))
