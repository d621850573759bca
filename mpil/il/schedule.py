"""The learning-rate schedule of `mpil train-il`: a linear warmup, then a cosine decay to a floor.

The rate is a pure function of the global iteration, so a resumed run continues on the same schedule without
any saved scheduler state, and a finished run extended with more epochs goes on at the floor rate.
"""

from __future__ import annotations

import math


def learning_rate(step: int, *, lr: float, warmup_steps: int = 0, decay_steps: int = 0,
                  final_fraction: float = 0.0) -> float:
    """The learning rate of iteration `step` (0-based, counted over the whole run).

    * step < warmup_steps: lr (step + 1) / warmup_steps (linear warmup, so the first step is not at 0);
    * warmup_steps <= step < decay_steps: lr [f + (1 - f) (1 + cos(pi (step - W) / (D - W))) / 2], a cosine
      from lr down to lr f, with W = warmup_steps, D = decay_steps, f = final_fraction;
    * step >= decay_steps: lr f. decay_steps = 0 means no decay: lr after the warmup.
    """
    if step < 0 or warmup_steps < 0 or decay_steps < 0:
        raise ValueError(f"step, warmup_steps and decay_steps must be >= 0, got {step}, {warmup_steps}, "
                         f"{decay_steps}")
    if decay_steps and decay_steps <= warmup_steps:
        raise ValueError(f"decay_steps ({decay_steps}) must exceed warmup_steps ({warmup_steps}), or be 0")
    if not 0.0 <= final_fraction <= 1.0:
        raise ValueError(f"final_fraction must be in [0, 1], got {final_fraction}")
    if step < warmup_steps:
        return lr * (step + 1) / warmup_steps
    if not decay_steps:
        return lr
    if step >= decay_steps:
        return lr * final_fraction
    progress = (step - warmup_steps) / (decay_steps - warmup_steps)
    return lr * (final_fraction + (1.0 - final_fraction) * 0.5 * (1.0 + math.cos(math.pi * progress)))
