"""Trajectory execution, the scripted teleop operator and demo replay."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch

import mpil.envs  # noqa: F401
from mpil.builders.teleop import TELEOP_PD, OperatorConfig, Submovements, pick_demo, push_demo
from mpil.envs import BoxPushingEnv
from mpil.rollout.sim import execute_prodmp
from mpil.mp import ProDMP


def _goal_params(goal: np.ndarray) -> torch.Tensor:
    p = torch.zeros(len(goal), 6, dtype=torch.float64)
    p[:, -1] = torch.as_tensor(goal)
    return p.flatten()


def test_joint_execution_tracks_prodmp():
    env = gym.make("mpil/BoxPushingDense-v0")
    obs, _ = env.reset(seed=0, options={"box": (0.45, 0.0, 0.0), "target": (0.45, 0.35, 0.0)})
    mp = ProDMP(7, 5, tau=2.0, alpha=10.0, basis_width=2.0, duration=2.0)
    q0 = obs[:7]
    params = _goal_params(q0 + np.array([0.05, 0.05, 0.0, 0.05, 0.0, -0.05, 0.05]))
    ro = execute_prodmp(env, mp, params, obs=obs, pd=TELEOP_PD)
    times = torch.arange(1, 101, dtype=torch.float64) * 0.02
    ref = mp.trajectory(params, times, init_pos=torch.as_tensor(q0), init_vel=torch.zeros(7, dtype=torch.float64))
    np.testing.assert_allclose(ro.desired_q, ref.pos.numpy(), atol=1e-12)
    assert ro.rewards.shape == (100,) and ro.q.shape == (101, 7) and ro.truncated
    assert np.abs(ro.q[1:] - ro.desired_q).max() < 0.02  # rad
    # replanning from the last desired state continues the same ProDMP trajectory (initial-condition consistency)
    obs, _ = env.reset(seed=0, options={"box": (0.45, 0.0, 0.0), "target": (0.45, 0.35, 0.0)})
    ro2 = execute_prodmp(env, mp, params, obs=obs, pd=TELEOP_PD, replan_every=25)
    assert ro2.plan_steps == [0, 25, 50, 75]
    np.testing.assert_allclose(ro2.desired_q, ro.desired_q, atol=1e-9)


def test_xy_execution_moves_rod_tip():
    env = gym.make("mpil/BoxPushingDense-v0")
    obs, _ = env.reset(seed=0, options={"box": (0.45, 0.0, 0.0), "target": (0.45, 0.35, 0.0)})
    tip = env.unwrapped.rod_tip
    mp = ProDMP(2, 5, tau=2.0, alpha=10.0, basis_width=2.0, duration=2.0)
    ro = execute_prodmp(env, mp, _goal_params(tip[:2] + [0.0, 0.02]), obs=obs, space="xy", pd=TELEOP_PD)
    np.testing.assert_allclose(env.unwrapped.rod_tip[:2], ro.desired_pos[-1], atol=5e-3)
    with pytest.raises(ValueError, match="num_dof"):
        execute_prodmp(env, mp, _goal_params(tip[:2]), obs=obs, space="joint")


def test_submovements_are_minimum_jerk():
    sub = Submovements(np.zeros(1), 0.5)
    sub.add(0.0, np.ones(1))
    assert sub(0.25)[0][0] == pytest.approx(0.5)
    assert sub(0.25)[1][0] == pytest.approx(1.875 / 0.5)  # peak speed 15/8 of the mean
    assert sub(1.0)[0][0] == pytest.approx(1.0) and sub(1.0)[1][0] == 0.0


@pytest.mark.parametrize("seed", [0, 5])
def test_push_demo_succeeds_and_replays(seed):
    demo = push_demo(seed)
    assert demo["success"] and demo["q"].shape == (150, 7) and demo["command"].shape == (150, 2)
    # replaying the recorded torques in a fresh env reproduces every state
    env = BoxPushingEnv(**demo["env_kwargs"])
    obs, _ = env.reset(seed=seed)
    for k in range(150):
        np.testing.assert_allclose(env.q, demo["q"][k], atol=1e-9)
        np.testing.assert_allclose(env.box_pose[0], demo["box_pos"][k], atol=1e-9)
        # the recorded joint targets through the same PD give the recorded torques
        np.testing.assert_allclose(TELEOP_PD.action(demo["desired_q"][k], demo["desired_qd"][k], env.q, env.qdot),
                                   demo["action"][k], atol=1e-12)
        obs, *_ = env.step(demo["action"][k])
    np.testing.assert_allclose(obs, demo["final_obs"], atol=1e-9)


def test_push_demos_are_accurate_on_average():
    """Final box errors over 24 demos: the builder keeps the successful ones (0-1 % of attempts fail); their
    mean errors stay below about 2x the means of the 225-demo set (5.1 mm, 3.4 mm, 2.2 deg), a few standard
    errors of a 24-demo mean above them (these 24: 6.7 mm, 3.6 mm, 1.8 deg)."""
    demos = [push_demo(seed) for seed in range(100, 124)]
    kept = [d for d in demos if d["success"]]
    assert len(kept) >= 22
    assert np.mean([d["final_x_err"] for d in kept]) < 0.010
    assert np.mean([d["final_y_err"] for d in kept]) < 0.008
    assert np.rad2deg(np.mean([d["final_yaw_err"] for d in kept])) < 4.0


@pytest.mark.parametrize(("field", "value", "message"), [
    ("decision_period", 0.0, "decision_period must be > 0"), ("reposition_base", -0.1, "reposition_base must be > 0"),
    ("reposition_rate", -1.0, "reposition_rate must be >= 0"), ("slide_across", -0.1, "slide_across must be >= 0"),
    ("contact_count", 4, "contact_count must be odd"), ("slip_prob", 1.5, "slip_prob must be in"),
])
def test_operator_config_rejects_bad_values(field, value, message):
    with pytest.raises(ValueError, match=message):
        OperatorConfig(**{field: value})


@pytest.mark.parametrize("seed", [0, 1])
def test_pick_demo_succeeds(seed):
    demo = pick_demo(seed)
    assert demo["success"] and demo["shifted"][-1] and demo["held"][-1]
    assert 0.1 <= demo["shift_size"] <= 0.35
    assert demo["command"].shape == (200, 4) and demo["action"].shape == (200, 8)
