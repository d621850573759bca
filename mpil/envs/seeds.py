"""Env reset seeds in three ranges, so that no evaluation episode can start where a demo or a training episode did.

* demos: attempt i of a build with dataset seed s resets with `demo_seed(s, i)`, a uint32, in [0, 2^32);
* RL training: episode k of iteration j resets with `episode_seeds(seed, j, count)`, in [0, 2^31 + count);
* evaluation: start k resets with `eval_seeds(...)[k]` >= EVAL_SEED = 2^32, above both; in blocks: block
  TEST_BLOCK (0) for the final numbers (`mpil eval rl`, `mpil eval il`'s fresh starts), block VALIDATION_BLOCK (1)
  for the evaluations during RL training, which may choose a checkpoint (`train.keep: best`).

So evaluation starts are disjoint from every demo's start (box and target poses are a function of the seed)
by construction, not by a lucky draw.
"""

from __future__ import annotations

import numpy as np

EVAL_SEED = 2**32
EVAL_BLOCK = 2**20  # evaluation starts of one `eval_seeds(seed=...)` block: at most this many
TEST_BLOCK, VALIDATION_BLOCK = 0, 1


def demo_seed(seed: int, index: int) -> int:
    """The env and operator seed of attempt `index` of a demo build with dataset seed `seed` (< 2^32)."""
    return int(np.random.SeedSequence([seed, index]).generate_state(1, np.uint32)[0])


def episode_seeds(seed: int, iteration: int, count: int) -> list[int]:
    """Reset seeds of the `count` training episodes of RL iteration `iteration` (distinct across iterations
    up to collisions of the 2^31 bases; below EVAL_SEED)."""
    if not 0 <= count <= EVAL_BLOCK:
        raise ValueError(f"count must be in [0, {EVAL_BLOCK}], got {count}")
    base = int(np.random.SeedSequence([seed, iteration]).generate_state(1, np.uint32)[0]) % (2**31)
    return [base + k for k in range(count)]


def eval_seeds(count: int, seed: int = 0) -> list[int]:
    """Reset seeds of `count` evaluation starts: block `seed` of the evaluation range (`mpil eval rl` evaluates
    on TEST_BLOCK, RL training on VALIDATION_BLOCK; `mpil eval il` takes its fresh starts from block
    `closed_loop.seed`)."""
    if not 0 <= count <= EVAL_BLOCK:
        raise ValueError(f"count must be in [0, {EVAL_BLOCK}], got {count}")
    if seed < 0:
        raise ValueError(f"seed must be >= 0, got {seed}")
    return [EVAL_SEED + seed * EVAL_BLOCK + k for k in range(count)]
