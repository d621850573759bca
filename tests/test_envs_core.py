"""Environments: checker, seeding, rewards against hand computations, zero action, rendering, benchmark."""

from __future__ import annotations

import json

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import mpil.envs  # noqa: F401  (registers the ids)
from mpil.envs import ENV_IDS, BoxPushingEnv
from mpil.envs.geometry import ROD_DOWN_QUAT
from mpil.envs.scene import Q_MAX

# zero-action and zero-parameter returns of the reference box pushing at seed 0 (environments.md Sec. 6)
REFERENCE_ZERO_ACTION = -194.518
REFERENCE_ZERO_PRODMP = -576.357
# The zero-parameter ProDMP drives the arm to q = 0 (straight up). On the reference's own MJCF (run on mujoco 4.0.1
# through this pipeline: -569.3, zero action -194.49) its light wrist links let the 50 Hz PD spin joints 1/3/5 at
# 10-20 rad/s near that singular pose, paying ~-224 of joint-velocity penalty. Our arm has 0.1 kg m^2 of armature per
# joint (it keeps the PD stable on the capsule links): the same armature on the reference MJCF gives -380.8, a gap
# of +188.5 that is the dynamics, not the wrapper (ProDMP, PD gains, rewards). docs/envs.md, "Reference parity".
ARMATURE_GAP = 188.5


@pytest.mark.parametrize("env_id", list(ENV_IDS))
def test_check_env(env_id):
    env = gym.make(env_id)
    check_env(env.unwrapped, skip_render_check=True)
    assert env.spec.max_episode_steps == ENV_IDS[env_id][2]


@pytest.mark.parametrize("env_id", ["mpil/BoxPushingDense-v0", "mpil/PickShift-v0"])
def test_same_seed_same_episode(env_id):
    def episode(seed):
        env = gym.make(env_id)
        obs, _ = env.reset(seed=seed)
        actions = np.random.default_rng(0).uniform(-1, 1, (30, env.action_space.shape[0]))
        return np.array([obs] + [env.step(a)[0] for a in actions])

    a, b, c = episode(3), episode(3), episode(4)
    np.testing.assert_array_equal(a, b)
    assert not np.allclose(a[0], c[0])


def test_reset_ranges_and_start_pose():
    env = BoxPushingEnv()
    for seed in range(5):
        obs, _ = env.reset(seed=seed)
        box, target = obs[14:16], obs[21:23]
        assert np.all((box >= [0.3, -0.45]) & (box <= [0.6, 0.45]))
        assert np.linalg.norm(box - target) >= 0.3
        np.testing.assert_allclose(env.rod_tip[:2], box, atol=1e-3)  # the rod stands in the box


def _place(env, box, target, tip, rod_quat=ROD_DOWN_QUAT):
    """Reset with hand-set poses, then put the rod tip at `tip` with orientation `rod_quat` by IK."""
    env.reset(seed=0, options={"box": box, "target": target})
    q = env.ik.solve(np.asarray(tip, float), rod_quat, env.q, iterations=200)
    env.data.qpos[env.arm_qpos] = q
    import mujoco

    mujoco.mj_forward(env.model, env.data)
    return q


def test_reward_terms_against_hand_computation():
    env = BoxPushingEnv("dense")
    # box at (0.5, 0.1) yaw 0.3, target at (0.5, 0.3) yaw 0: d = 0.2 m, rotation 0.3 rad
    _place(env, (0.5, 0.1, 0.3), (0.5, 0.3, 0.0), tip=(0.5, 0.2, 0.045))
    torque = np.array([1.0, -2.0, 0.5, 0.0, 3.0, 0.0, -1.0])
    terms = env.reward_terms(torque)
    assert terms["distance"] == pytest.approx(0.2, abs=1e-6)
    assert terms["rotation"] == pytest.approx(0.3, abs=1e-6)
    # box centre (0.5, 0.1, -0.01) to the tip (0.5, 0.2, 0.045): sqrt(0.1^2 + 0.055^2)
    assert terms["tcp_box"] == pytest.approx(-2 * np.hypot(0.1, 0.055), abs=1e-4)
    assert terms["energy"] == pytest.approx(1 + 4 + 0.25 + 9 + 1)
    assert terms["rod_penalty"] == 0.0
    assert terms["joint_penalty"] == 0.0
    base = -2 * np.hypot(0.1, 0.055)
    assert _reward(env, terms, False) == pytest.approx(base - 3.5 * 0.2 - 0.3 / np.pi - 5e-4 * 15.25, abs=2e-4)
    sparse = BoxPushingEnv("temporal_sparse")
    assert _reward(sparse, terms, False) == pytest.approx(base - 0.02 * 15.25, abs=2e-4)
    qd = terms["qdot_norm"]
    assert _reward(sparse, terms, True) == pytest.approx(
        base - 0.02 * 15.25 - 350 * 0.2 - 100 * 0.3 / np.pi - 50 * qd, abs=2e-4)
    spatial = BoxPushingEnv("temporal_spatial_sparse")
    assert _reward(spatial, terms, True) == pytest.approx(base - 0.02 * 15.25, abs=2e-4)  # d >= 0.1: no bonus
    # box 0.04 m from the target, 0.1 rad off: bonus 300 + clip(-1050 * 0.04) + clip(-150 * 0.1 / pi)
    _place(spatial, (0.5, 0.26, 0.1), (0.5, 0.3, 0.0), tip=(0.5, 0.26, 0.045))
    t2 = spatial.reward_terms(np.zeros(7))
    assert t2["tcp_box"] == pytest.approx(-2 * 0.055, abs=1e-4)
    expected = -2 * 0.055 + 300 - 42 - 150 * 0.1 / np.pi
    assert _reward(spatial, t2, True) == pytest.approx(expected, abs=2e-4)


def _reward(env: BoxPushingEnv, terms: dict[str, float], end: bool) -> float:
    return sum(env.reward_parts(terms, end).values())


@pytest.mark.parametrize("reward_type", ["dense", "temporal_sparse", "temporal_spatial_sparse"])
def test_the_return_parts_of_an_episode_add_up_to_its_return(reward_type):
    env = BoxPushingEnv(reward_type, episode_steps=30)
    env.reset(seed=3)
    rng = np.random.default_rng(0)
    rewards, info = [], {}
    for _ in range(30):
        _, reward, _, _, info = env.step(rng.uniform(-0.3, 0.3, 7))
        rewards.append(reward)
    parts = {k: v for k, v in info.items() if k.startswith("return_")}
    expected = {"dense": {"base", "distance", "rotation", "energy"}}.get(reward_type, {"base", "energy", "final"})
    assert set(parts) >= {f"return_{p}" for p in expected - {"final"}}
    assert sum(parts.values()) == pytest.approx(sum(rewards), rel=1e-12)
    env.close()


def test_joint_and_rod_penalties_by_hand():
    import mujoco

    env = BoxPushingEnv()
    env.reset(seed=0)
    q = env.q
    q[3] = Q_MAX[3] + 0.2  # joint 4 0.2 rad beyond its upper limit
    env.data.qpos[env.arm_qpos] = q
    env.data.qvel[env.arm_dof] = [3.175, 0, 0, 0, 0, 0, 0]  # joint 1 1.0 rad/s beyond 2.175
    mujoco.mj_forward(env.model, env.data)
    assert env.reward_terms(np.zeros(7))["joint_penalty"] == pytest.approx(-1.2, abs=1e-9)
    # rod tilted 60 deg about the world x axis: angle pi/3 > pi/4, penalty -1/3
    tilt = np.array([np.cos(np.pi / 6), np.sin(np.pi / 6), 0.0, 0.0])
    w1, x1, y1, z1 = tilt
    w2, x2, y2, z2 = ROD_DOWN_QUAT
    quat = np.array([w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2, w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
                     w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2, w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2])
    _place(env, (0.45, 0.0, 0.0), (0.45, 0.35, 0.0), tip=(0.45, 0.0, 0.2), rod_quat=quat)
    assert env.reward_terms(np.zeros(7))["rod_penalty"] == pytest.approx(-1 / 3, abs=1e-4)


def test_zero_action_episode():
    env = gym.make("mpil/BoxPushingDense-v0")
    obs, _ = env.reset(seed=1)
    box0 = obs[14:21].copy()
    total, steps, done = 0.0, 0, False
    while not done:
        obs, r, terminated, truncated, info = env.step(np.zeros(7))
        total += r
        steps += 1
        done = terminated or truncated
    assert steps == 100 and truncated and not info["is_success"] and np.isfinite(total)
    np.testing.assert_allclose(obs[14:21], box0, atol=1e-3)  # the box stays put
    assert -400 < total < -100  # random-init poses; the fixed-start parity is test_zero_action_parity_with_reference


@pytest.mark.needs_egl
def test_rgb_array_render():
    env = gym.make("mpil/PickShift-v0", render_mode="rgb_array", width=64, height=48)
    env.reset(seed=0)
    frame = env.render()
    assert frame.shape == (48, 64, 3) and frame.dtype == np.uint8 and frame.std() > 1.0


def test_bad_arguments():
    with pytest.raises(ValueError, match="reward_type"):
        BoxPushingEnv("sparse")
    with pytest.raises(ValueError, match="render_mode"):
        BoxPushingEnv(render_mode="human")


def test_envs_benchmark(tmp_path):
    from mpil.bench.envs import run_envs_benchmark

    payload = run_envs_benchmark(tmp_path / "envs.json", steps=300)
    saved = json.loads((tmp_path / "envs.json").read_text())
    assert set(saved["results"]) == {"raw_mj_step", "env_step", "env_episode"}
    assert payload["results"]["env_step"] > 0


def test_raw_baseline_replays_the_env_torques():
    from mpil.bench.envs import _env_steps, _raw_steps

    env = BoxPushingEnv()
    actions = np.random.default_rng(0).uniform(-1, 1, (150, 7))  # crosses one reset
    _, controls, starts = _env_steps(env, actions, seed=0)
    assert sorted(starts) == [0, 100]
    final = env.data.qpos.copy()
    assert np.abs(controls[:, :7]).max() > 5.0  # torques that move the arm, not a static hold
    env.reset(seed=5)  # somewhere else entirely
    _raw_steps(env.model, env.data, controls, starts)
    np.testing.assert_array_equal(env.data.qpos, final)  # the same physics as the env's steps


@pytest.mark.parametrize("reward_type", ["dense", "temporal_sparse"])
def test_zero_action_parity_with_reference(reward_type):
    # fancy/BoxPushing{Dense,TemporalSparse}-v0 (fixed box start, target drawn in the reference's order), seed 0
    env = BoxPushingEnv(reward_type, random_init=False)
    obs, _ = env.reset(seed=0)
    np.testing.assert_allclose(obs[14:17], [0.4, 0.3, -0.01])
    total = sum(env.step(np.zeros(7))[1] for _ in range(100))
    assert total == pytest.approx(REFERENCE_ZERO_ACTION, abs=0.5)


def test_zero_parameter_prodmp_parity_with_reference():
    import torch

    from mpil.envs.control import BOX_PUSHING_PD
    from mpil.rollout.sim import execute_prodmp
    from mpil.mp import ProDMP

    env = BoxPushingEnv("dense", random_init=False)
    obs, _ = env.reset(seed=0)
    # the reference's ProDMP config: 5 basis functions, tau 1.5 s, alpha 10, 2 s, bandwidth 2, absolute goal
    mp = ProDMP(num_dof=7, num_basis=5, tau=1.5, alpha=10.0, duration=2.0, basis_width=2.0)
    rollout = execute_prodmp(env, mp, torch.zeros(42, dtype=torch.float64), obs=obs, pd=BOX_PUSHING_PD)
    assert rollout.rewards.shape == (100,)
    np.testing.assert_allclose(rollout.desired_q[-1], 0.0, atol=0.05)  # the goal is q = 0, not the start
    assert rollout.episode_return == pytest.approx(REFERENCE_ZERO_PRODMP + ARMATURE_GAP, abs=25.0)


def test_joint_ranges_are_the_reference_xml_ranges():
    import mujoco

    env = BoxPushingEnv()
    reference = [(-2.9671, 2.9671), (-1.8326, 1.8326), (-2.9671, 2.9671), (-3.1416, 0.0873), (-2.9671, 2.9671),
                 (-0.0873, 3.8223), (-2.9671, 2.9671)]
    ids = [env.model.joint(f"panda_joint{i}").id for i in range(1, 8)]
    np.testing.assert_allclose(env.model.jnt_range[ids], reference)
    np.testing.assert_allclose(env.ik.model.jnt_range[:7, 1], Q_MAX)  # the IK clips to Franka's limits
    # joint 4 past Franka's -0.0698 but inside the XML range: no limit pushes it back, the penalty charges it
    env.reset(seed=0)
    q = env.q
    q[3] = -0.03
    env.data.qpos[env.arm_qpos] = q
    mujoco.mj_forward(env.model, env.data)
    env.step(np.zeros(7))
    assert env.q[3] == pytest.approx(-0.03, abs=2e-3)
    assert env.reward_terms(np.zeros(7))["joint_penalty"] <= -(0.0698 - 0.03) + 2e-3


@pytest.mark.parametrize("env_id", list(ENV_IDS))
@pytest.mark.parametrize("kind", ["nan", "inf", "short", "long"])
def test_step_rejects_bad_actions(env_id, kind):
    env = gym.make(env_id)
    env.reset(seed=0)
    n = env.action_space.shape[0]
    action = {"nan": np.full(n, np.nan), "inf": np.r_[np.inf, np.zeros(n - 1)], "short": np.zeros(n - 1),
              "long": np.zeros(n + 1)}[kind]
    with pytest.raises(ValueError, match="action must"):
        env.step(action)


@pytest.mark.parametrize("env_id", ["mpil/BoxPushingDense-v0", "mpil/PickShift-v0", "mpil/HopperJump-v0"])
def test_simulation_failure_ends_the_episode_with_minus_50(env_id, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # MuJoCo logs its warning to MUJOCO_LOG.TXT in the working directory
    env = gym.make(env_id)
    env.reset(seed=0)
    env.unwrapped.data.qvel[:] = 1e12  # MuJoCo flags the state as unstable (and resets it)
    obs, reward, terminated, truncated, info = env.step(np.zeros(env.action_space.shape[0]))
    assert reward == -50.0 and terminated and not truncated and info["simulation_failed"]
    assert np.all(np.isfinite(obs)) and not info.get("is_success", False)


def test_pick_flags_a_flung_cube_as_a_failed_simulation():
    # a contact blow-up can launch the cube without any MuJoCo warning: its speed gives it away
    env = gym.make("mpil/PickShift-v0")
    env.reset(seed=0)
    base = env.unwrapped
    _, _, terminated, _, info = env.step(np.zeros(8))
    assert not terminated and not info["simulation_failed"]
    base.data.qvel[base._obj_dof:base._obj_dof + 3] = [8.0, 0.0, 3.0]  # m/s, from a blow-up
    _, reward, terminated, truncated, info = env.step(np.zeros(8))
    assert reward == -50.0 and terminated and not truncated and info["simulation_failed"]
