"""Hopper jump: checker, seeding, model, rewards by hand, contact latch, termination, reference episodes."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils import seeding
from gymnasium.utils.env_checker import check_env

import mpil.envs  # noqa: F401  (registers the ids)
from mpil.envs import HopperJumpEnv
from mpil.envs import hopper_jump as hj

# zero-action and zero-parameter ProDMP returns of the reference at seed 0 (environments.md Sec. 6); ours run on
# mujoco 4.0.1 (the reference's MJCF there gives the same values as gymnasium's hopper.xml: -12.478 / 10.688)
REFERENCE_ZERO_DENSE, REFERENCE_ZERO_SPARSE, REFERENCE_DROP_HEIGHT = -13.402, 10.710, 1.4997
REFERENCE_ZERO_PRODMP_DENSE = 155.167


def _run(env, action_fn, seed=0):
    obs, info = env.reset(seed=seed)
    total, steps = 0.0, 0
    while True:
        obs, reward, terminated, truncated, info = env.step(action_fn(obs))
        total += reward
        steps += 1
        if terminated or truncated:
            return total, steps, terminated, truncated, info


@pytest.mark.needs_egl
def test_check_env_and_render():
    env = gym.make("mpil/HopperJumpSparse-v0", render_mode="rgb_array", width=64, height=48)
    check_env(env.unwrapped)
    env.reset(seed=0)
    frame = env.render()
    assert frame.shape == (48, 64, 3) and frame.std() > 1.0
    assert env.spec.max_episode_steps == 250


def test_model_is_gymnasiums_hopper_with_the_reference_additions():
    import mujoco  # after mpil.envs, which picks the headless GL backend before MuJoCo loads

    env = HopperJumpEnv()
    m = env.model
    assert (m.nq, m.nv, m.nu) == (6, 6, 3)
    assert m.opt.integrator == mujoco.mjtIntegrator.mjINT_RK4 and m.opt.timestep == 0.002
    np.testing.assert_allclose(m.actuator_gear[:, 0], 200.0)
    assert env.dt == pytest.approx(0.008) and env.episode_steps * env.dt == pytest.approx(hj.MP_DURATION)
    # standing straight at qpos0: torso at 1.25 m, thigh 0.2 m below, leg body 0.7 m below that, foot capsule
    # centre 0.1 m above the foot body at z = 0 and 0.065 m ahead: the site is 0.065 m behind, 0.06 m below
    data = mujoco.MjData(m)
    mujoco.mj_forward(m, data)
    np.testing.assert_allclose(data.site_xpos[m.site("foot_site").id], [0.0, 0.0, 0.04], atol=1e-12)


def test_same_seed_same_episode():
    def episode(seed):
        env = gym.make("mpil/HopperJump-v0")
        obs, _ = env.reset(seed=seed)
        actions = np.random.default_rng(0).uniform(-1, 1, (40, 3))
        return np.array([obs] + [env.step(a)[0] for a in actions])

    a, b, c = episode(3), episode(3), episode(4)
    np.testing.assert_array_equal(a, b)
    assert not np.allclose(a[0], c[0])


def test_reset_reproduces_the_reference_draws():
    env = HopperJumpEnv()
    for seed in range(4):
        obs, info = env.reset(seed=seed)
        rng, _ = seeding.np_random(seed)  # the reference: goal first, then the 6 qpos noise entries
        goal = rng.uniform(0.3, 1.35)
        noise = rng.uniform([0, 0, 0, -0.5, -0.2, 0], [0, 0, 0, 0, 0, 0.785])
        np.testing.assert_allclose(obs[:6], [0, 1.5, 0, 0, 0, 0] + noise)
        np.testing.assert_allclose(obs[6:12], 0.0)
        assert obs[15] == goal and info["goal"][0] == goal
        np.testing.assert_allclose(obs[12:15], env.foot_pos - [goal, 0, 0])
        assert env.model.body("goal_site_body").pos[0] == goal


def test_reward_terms_against_hand_computation():
    # straight leg, torso upright at x = 0.2 m, z = 1.4 m: the foot site sits 1.21 m below the torso
    qpos = np.array([0.2, 1.4, 0.0, 0.0, 0.0, 0.0])
    dense, sparse = HopperJumpEnv("dense"), HopperJumpEnv("sparse")
    for env in (dense, sparse):
        env.reset(seed=0, options={"goal": 0.8, "qpos": qpos})
    np.testing.assert_allclose(dense.foot_pos, [0.2, 0.0, 0.19], atol=1e-12)
    assert dense.torso_height == pytest.approx(1.4)
    goal_dist = np.hypot(0.6, 0.19)
    assert dense.goal_distance() == pytest.approx(goal_dist)
    a = np.array([0.5, -1.0, 0.2])
    ctrl = 1e-3 * (0.25 + 1.0 + 0.04)
    assert dense.reward(a, goal_dist, True, end=False) == pytest.approx(-3 * goal_dist + 3 * 1.4 + 1 - ctrl)
    assert dense.reward(a, goal_dist, False, end=False) == pytest.approx(-3 * goal_dist + 3 * 1.4 - ctrl)
    assert sparse.reward(a, goal_dist, True, end=False) == pytest.approx(-ctrl)
    sparse.max_height = 1.7
    # no landing contact yet: the contact distance counts 5 m
    assert sparse.reward(a, goal_dist, True, end=True) == pytest.approx(-3 * goal_dist + 17 - 2 * 5 + 2 - ctrl)
    sparse.contact_dist = 0.3
    assert sparse.reward(a, goal_dist, True, end=True) == pytest.approx(-3 * goal_dist + 17 - 0.6 + 2 - ctrl)


def test_health_and_floor_contact_by_hand():
    env = HopperJumpEnv()
    env.reset(seed=0, options={"qpos": np.array([0.0, 1.4, 3.0, 0.0, 0.0, 0.0])})
    assert env.is_healthy()  # the torso angle is unbounded
    assert not env.foot_floor_contact()  # foot site 0.19 m up
    env.reset(seed=0, options={"qpos": np.array([0.0, 0.45, 0.0, 0.0, 0.0, 0.0])})
    assert not env.is_healthy()  # z below 0.5 m
    env.reset(seed=0, options={"qpos": np.array([0.0, 1.2, 0.0, 0.0, 0.0, 0.0])})
    assert env.is_healthy() and env.foot_floor_contact()  # the foot capsule (radius 0.06) dips into the floor
    env.data.qvel[2] = 150.0
    assert not env.is_healthy()


def test_contact_latch_sets_the_landing_distance_once():
    env = HopperJumpEnv()
    env.reset(seed=0)
    contacts = iter([False, True, True, False, False, True, False, True])
    env.foot_floor_contact = lambda: next(contacts)
    seen = []
    for dist in (1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0):
        env._update_contact_flags(dist)
        seen.append((env.init_floor_contact, env.has_left_floor, env.contact_with_floor, env.contact_dist))
    assert seen[0] == (False, False, False, None)
    assert seen[1] == (True, False, False, None)  # first touch
    assert seen[3] == (True, True, False, None)  # left the floor
    assert seen[5] == (True, True, True, 6.0)  # landed: goal distance of that step
    assert seen[-1] == (True, True, True, 6.0)  # latched


def test_take_off_step_is_the_first_step_off_the_floor_after_touching_it():
    """Against the foot-floor contacts seen after each step: first touch, then the first step without it."""
    env = HopperJumpEnv("sparse")
    for seed, thrust in ((0, None), (1, (40, 60))):
        env.reset(seed=seed)
        contacts, infos = [], []
        for t in range(250):
            push = thrust is not None and thrust[0] < t < thrust[1]
            infos.append(env.step(np.full(3, 1.0 if push else (0.0 if thrust is None else -0.5)))[4])
            contacts.append(env.foot_floor_contact())
        first_touch = contacts.index(True)
        expected = contacts.index(False, first_touch) + 1  # 1-based control step
        assert infos[-1]["take_off_step"] == expected
        assert [i["has_left_floor"] for i in infos].index(True) == expected - 1
        assert all(i["take_off_step"] == 0 for i in infos[:expected - 1])


@pytest.mark.parametrize("env_id", ["mpil/HopperJump-v0", "mpil/HopperJumpSparse-v0"])
def test_never_terminates_and_truncates_at_250_steps(env_id):
    env = gym.make(env_id)
    # full thigh torque throws the hopper over; still no termination, only the time limit
    total, steps, terminated, truncated, info = _run(env, lambda obs: np.array([1.0, -1.0, 1.0]))
    assert steps == 250 and truncated and not terminated and np.isfinite(total)
    bare = HopperJumpEnv()
    bare.reset(seed=0)
    flags = [bare.step(np.zeros(3))[2:4] for _ in range(250)]
    assert flags[-1] == (False, True) and all(f == (False, False) for f in flags[:-1])


def test_sparse_pays_only_at_the_last_step():
    env = HopperJumpEnv("sparse")
    env.reset(seed=1)
    steps = [env.step(np.full(3, 0.5)) for _ in range(250)]
    rewards = [s[1] for s in steps]
    np.testing.assert_allclose(rewards[:-1], -1e-3 * 0.75)
    info = steps[-1][4]
    contact = info["contact_dist"] or 5.0
    expected = -3 * info["goal_dist"] + 10 * info["max_height"] - 2 * contact + 2 * info["healthy"] - 1e-3 * 0.75
    assert rewards[-1] == pytest.approx(expected)


def test_zero_action_episode_matches_the_reference():
    dense, steps, *_ = _run(HopperJumpEnv("dense"), lambda obs: np.zeros(3))
    sparse, _, _, _, info = _run(HopperJumpEnv("sparse"), lambda obs: np.zeros(3))
    assert steps == 250
    # the hopper only drops: its max height is the start height; the landing timing differs between MuJoCo
    # versions (the reference ran 2.3.3), which moves the dense sum by ~1 over 250 steps
    assert info["max_height"] == pytest.approx(REFERENCE_DROP_HEIGHT, abs=1e-3)
    assert sparse == pytest.approx(REFERENCE_ZERO_SPARSE, abs=0.1)
    assert dense == pytest.approx(REFERENCE_ZERO_DENSE, abs=1.5)
    assert info["goal_dist"] > 0 and info["contact_dist"] > 0


def test_zero_parameter_prodmp_episode_matches_the_reference():
    import torch

    from mpil.envs.control import HOPPER_JUMP_PD
    from mpil.rollout.sim import execute_prodmp
    from mpil.mp import ProDMP

    env = HopperJumpEnv("dense")
    obs, _ = env.reset(seed=0)
    mp = ProDMP(num_dof=3, num_basis=hj.MP_NUM_BASIS, tau=hj.MP_TAU, alpha=hj.MP_ALPHA, duration=hj.MP_DURATION)
    rollout = execute_prodmp(env, mp, torch.zeros(18, dtype=torch.float64), obs=obs, pd=HOPPER_JUMP_PD)
    assert rollout.actions.shape == (250, 3) and np.all(np.abs(rollout.actions) <= 1.0)
    # PD gains 1.0 / 0.1 in normalised action: the first action is 1.0 (q_des - q) + 0.1 (qd_des - qd)
    expected = np.clip(1.0 * (rollout.desired_q[0] - rollout.q[0]) + 0.1 * (rollout.desired_qd[0] - rollout.qd[0]),
                       -1, 1)
    np.testing.assert_allclose(rollout.actions[0], expected, atol=1e-12)
    assert rollout.episode_return == pytest.approx(REFERENCE_ZERO_PRODMP_DENSE, rel=0.03)


def test_bad_arguments():
    with pytest.raises(ValueError, match="reward_type"):
        HopperJumpEnv("medium")
    with pytest.raises(ValueError, match="qpos"):
        HopperJumpEnv().reset(seed=0, options={"qpos": np.zeros(5)})
