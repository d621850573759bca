"""The shared timing rules of `mpil bench`: interleaved rounds, repeat budgets, spread, pinned threads."""

from __future__ import annotations

import time

import pytest
import torch

from mpil.bench.timing import interleave, pinned_threads, ratio, spread


def test_interleave_times_every_case_in_every_round():
    calls: list[str] = []
    cases = {name: (lambda name=name: calls.append(name)) for name in "abc"}
    timings = interleave(cases, rounds=4, repeats=3, warmup=1)
    assert set(timings) == set("abc")
    # one warm-up each, then per round one untimed settling call and 3 timed ones
    assert all(calls.count(name) == 1 + 4 * (1 + 3) for name in "abc")
    assert all(t["samples"] == 12 and len(t["round_medians_ms"]) == 4 for t in timings.values())
    # the order changes between rounds: not every round is a, b, c
    rounds = [calls[3 + 12 * r: 3 + 12 * (r + 1)][::4] for r in range(4)]
    assert len({tuple(r) for r in rounds}) > 1


def test_a_slow_case_gets_fewer_repeats_within_the_budget():
    timings = interleave({"slow": lambda: time.sleep(0.02), "fast": lambda: None}, rounds=2, repeats=5,
                         budget_s=0.03)
    assert timings["slow"]["repeats_per_round"] == 1 and timings["fast"]["repeats_per_round"] == 5
    assert timings["slow"]["median_ms"] >= 20 and timings["slow"]["cpu_median_ms"] < 5  # sleeping costs no CPU
    assert ratio(timings, "slow", "fast") > 1


def test_spread_of_known_samples():
    wall = [[0.001, 0.003], [0.002, 0.004]]
    out = spread(wall, wall)
    assert out["median_ms"] == pytest.approx(2.5) and out["min_ms"] == pytest.approx(1.0)
    assert out["max_ms"] == pytest.approx(4.0) and out["q1_ms"] == pytest.approx(1.75)
    assert out["round_medians_ms"] == pytest.approx([2.0, 3.0]) and out["cpu_median_ms"] == pytest.approx(2.5)


def test_pinned_threads_restores_the_count():
    before = torch.get_num_threads()
    with pinned_threads(1):
        assert torch.get_num_threads() == 1
    assert torch.get_num_threads() == before
    with pytest.raises(ValueError, match="threads"):
        with pinned_threads(0):
            pass
    with pytest.raises(ValueError, match="rounds and repeats"):
        interleave({"a": lambda: None}, rounds=0)
