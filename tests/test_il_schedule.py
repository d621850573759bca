"""The learning-rate schedule of train-il against its formula, and its config checks."""

from __future__ import annotations

import math

import pytest

from mpil.il.config import load_il_config
from mpil.il.schedule import learning_rate


def test_warmup_then_cosine_to_the_floor():
    kw = {"lr": 2e-3, "warmup_steps": 4, "decay_steps": 24, "final_fraction": 0.01}
    lrs = [learning_rate(s, **kw) for s in range(30)]
    assert lrs[:4] == pytest.approx([0.5e-3, 1e-3, 1.5e-3, 2e-3])  # linear, the first step not at 0
    for s in range(4, 24):
        cos = 0.5 * (1 + math.cos(math.pi * (s - 4) / 20))
        assert lrs[s] == pytest.approx(2e-3 * (0.01 + 0.99 * cos))
    assert lrs[4] == pytest.approx(2e-3) and lrs[14] == pytest.approx(2e-3 * 0.505)  # peak, half-way
    assert all(a > b for a, b in zip(lrs[4:24], lrs[5:24]))  # strictly decreasing
    assert lrs[23] > lrs[24] == lrs[29] == pytest.approx(2e-5)  # then the floor, also past the end


def test_constant_and_warmup_only():
    assert [learning_rate(s, lr=1e-3) for s in (0, 7, 10**6)] == [1e-3] * 3
    assert [learning_rate(s, lr=1.0, warmup_steps=2) for s in range(4)] == [0.5, 1.0, 1.0, 1.0]


@pytest.mark.parametrize("kw, message", [({"step": -1}, "must be >= 0"),
                                         ({"warmup_steps": 5, "decay_steps": 5}, "must exceed warmup_steps"),
                                         ({"final_fraction": 1.5}, r"final_fraction must be in \[0, 1\]")])
def test_bad_schedules_raise(kw, message):
    with pytest.raises(ValueError, match=message):
        learning_rate(**{"step": 0, "lr": 1e-3, **kw})


@pytest.mark.parametrize("override, message", [
    (["train.warmup_epochs=-1"], "train.warmup_epochs and train.decay_epochs must be >= 0"),
    (["train.decay_epochs=-2"], "train.warmup_epochs and train.decay_epochs must be >= 0"),
    (["train.warmup_epochs=3", "train.decay_epochs=3"], r"train.decay_epochs \(3\) must exceed"),
    (["train.final_lr_fraction=-0.1"], r"train.final_lr_fraction must be in \[0, 1\]")])
def test_schedule_config_ranges_are_checked(override, message):
    with pytest.raises(ValueError, match=message):
        load_il_config("configs/il/one_digit.yaml", override)
