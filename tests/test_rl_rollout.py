"""Episodic rollouts on vector envs, the policy, the critic's normaliser, and the RL metrics."""

from __future__ import annotations

import dataclasses
import math
from itertools import product

import numpy as np
import pytest
import torch
from scipy.stats import trim_mean

from mpil.metrics import iqm, jerk_metrics, stratified_bootstrap_ci
from mpil.rl.config import BOX_PUSHING_MP
from mpil.rl.critic import RunningNorm
from mpil.rl.policy import build_policy
from mpil.rl.rollout import VectorCollector


def test_rollouts_do_not_depend_on_the_number_of_workers() -> None:
    """Three box-pushing episodes (an uneven split over two workers), random parameters from the contexts."""
    mp = dataclasses.replace(BOX_PUSHING_MP, relative_goal=True)
    results = []
    for workers in (1, 2):
        collector = VectorCollector("mpil/BoxPushingDense-v0", mp, capacity=3, workers=workers)
        try:
            rng = np.random.default_rng(0)
            noise = rng.normal(size=(3, collector.mp.num_params))
            results.append(collector.collect([7, 8, 9], lambda c: noise + c[:, 14:15]))
            if workers == 2:  # fewer episodes than workers: the second one idles
                single = collector.collect([7], lambda c: noise[:1] + c[:, 14:15])
        finally:
            collector.close()
    one, two = results
    assert one.states.shape == (3, 101, 29) and one.desired_pos.shape == (3, 100, 7)
    for name in ("contexts", "params", "init_pos", "init_vel", "states", "desired_pos", "desired_vel", "rewards",
                 "q", "success"):
        np.testing.assert_array_equal(getattr(one, name), getattr(two, name), err_msg=name)
    assert one.final.keys() == two.final.keys() and "box_goal_pos_dist" in one.final
    np.testing.assert_array_equal(single.states[0], one.states[0])
    # different seeds give different episodes, and the start state is the measured one at rest
    assert not np.array_equal(one.contexts[0], one.contexts[1])
    np.testing.assert_array_equal(one.init_pos, one.q[:, 0])
    assert np.abs(one.init_vel).max() == 0.0
    np.testing.assert_allclose(one.states[:, :, -1], np.broadcast_to(0.02 * np.arange(101), (3, 101)))


def test_policy_init_and_shapes() -> None:
    policy = build_policy(5, 12, [16, 16], "leaky_relu", min_std=1e-4, init_std=1.0, contextual_cov=False).double()
    pred = policy(torch.randn(4, 5, dtype=torch.float64))
    assert pred.mean.shape == (4, 12) and pred.chol.shape == (12, 12)
    torch.testing.assert_close(pred.chol, torch.eye(12, dtype=torch.float64))
    assert pred.mean.abs().max() < 0.1  # output gain 0.01
    chol = torch.tril(torch.randn(12, 12, dtype=torch.float64), -1) * 0.1 + torch.diag(torch.rand(12) + 0.1).double()
    policy.set_chol(chol)
    torch.testing.assert_close(policy(torch.zeros(1, 5, dtype=torch.float64)).chol, chol)
    contextual = build_policy(5, 3, [8], "tanh", min_std=1e-4, init_std=0.5, contextual_cov=True)
    assert contextual(torch.randn(4, 5)).chol.shape == (4, 3, 3)


def test_running_norm_matches_the_statistics_of_all_batches() -> None:
    g = torch.Generator().manual_seed(0)
    batches = [torch.randn(n, 3, generator=g, dtype=torch.float64) * 2 + 1 for n in (5, 17, 40)]
    norm = RunningNorm(3)
    for b in batches:
        norm.update(b)
    allx = torch.cat(batches)
    torch.testing.assert_close(norm.mean, allx.mean(0), rtol=1e-5, atol=1e-5)
    torch.testing.assert_close(norm.var, allx.var(0, unbiased=False), rtol=1e-5, atol=1e-5)


def test_iqm_matches_scipy_trim_mean() -> None:
    rng = np.random.default_rng(3)
    for n in (1, 3, 4, 7, 10):
        x = rng.normal(size=n)
        assert iqm(x) == pytest.approx(trim_mean(x, 0.25))
    x = rng.normal(size=(6, 9))
    np.testing.assert_allclose(iqm(x, axis=0), trim_mean(x, 0.25, axis=0))


def test_bootstrap_interval_matches_the_exact_bootstrap_distribution() -> None:
    """For 4 runs x 2 tasks the stratified bootstrap distribution has (4^4)^2 equally likely resamples:
    enumerate them for the exact percentiles and compare with the Monte Carlo interval."""
    scores = np.array([[0.1, 0.5], [0.4, 0.9], [0.35, 0.2], [0.8, 0.6]])
    picks = np.array(list(product(range(4), repeat=4)))  # every resample of one task
    per_task = [scores[picks, j] for j in range(2)]  # (256, 4) each
    stats = np.array([iqm(np.stack([a, b], -1)) for a in per_task[0] for b in per_task[1]])
    est, mc_low, mc_high = stratified_bootstrap_ci(scores, repetitions=20000, seed=1)
    assert est == pytest.approx(iqm(scores))
    # the distribution is discrete: each Monte Carlo bound is a quantile of the exact one within 0.5 % mass
    for bound, level in ((mc_low, 0.025), (mc_high, 0.975)):
        below, at_most = (stats < bound - 1e-12).mean(), (stats <= bound + 1e-12).mean()
        assert below - 0.005 <= level <= at_most + 0.005


def test_jerk_metrics_of_a_cubic() -> None:
    """q(t) = (t^3, 2 t^3) has the constant jerk (6, 12): |j| = 6 sqrt 5, |j|^2 = 180."""
    dt, steps = 0.01, 101
    t = dt * np.arange(steps)
    pos = np.stack([t**3, 2 * t**3], -1)
    m = jerk_metrics(pos, dt)
    assert m["max_jerk"] == pytest.approx(6 * math.sqrt(5), rel=1e-6)
    assert m["mean_sq_jerk"] == pytest.approx(180, rel=1e-6)
    duration = t[-1]
    v_peak = math.sqrt(5) * (t[-1] ** 3 - t[-2] ** 3) / dt  # the last finite-difference speed
    assert m["dimensionless_jerk"] == pytest.approx(duration**3 / v_peak**2 * 180 * dt * (steps - 3), rel=1e-6)
    with pytest.raises(ValueError, match="T >= 4"):
        jerk_metrics(pos[:3], dt)
