"""The robot demo builders: store round trip, worker independence, replay, LeRobot export with video."""

from __future__ import annotations

import json
import os
from pathlib import Path

import cv2
import mujoco
import numpy as np
import pytest

from mpil.builders.quality import demo_quality, plot_quality
from mpil.builders.robot_demos import build_box_push, build_pick, build_robot_demos
from mpil.envs.seeds import demo_seed
from mpil.builders.teleop import TELEOP_PD, OperatorConfig
from mpil.metrics import smoothness
from mpil.data import open_dataset
from mpil.data.lerobot_export import export_lerobot
from mpil.envs import BoxPushingEnv, PickShiftEnv
from mpil.envs.geometry import ROD_DOWN_QUAT

os.environ["HF_HUB_OFFLINE"] = "1"  # a broken export must fail here, not turn into a Hub download


@pytest.fixture(scope="module")
def push_sets(tmp_path_factory) -> tuple[Path, Path]:
    root = tmp_path_factory.mktemp("push")
    return (build_box_push(root / "w1", num_demos=3, seed=4, workers=1, progress=False, allow_empty_splits=True),
            build_box_push(root / "w2", num_demos=3, seed=4, workers=2, progress=False, allow_empty_splits=True))


def test_box_push_round_trip_and_worker_independence(push_sets) -> None:
    one, two = push_sets
    with open_dataset(one, verify=True) as a, open_dataset(two, verify=True) as b:
        assert a.checksum == b.checksum and len(a) == 3
        extra = a.info.extra
        assert extra["attempts"] == 3 + extra["rejected"]
        assert extra["rejection_rate"] == pytest.approx(extra["rejected"] / extra["attempts"])
        assert sorted(np.concatenate([a.split(s) for s in a.info.splits])) == [0, 1, 2]
        kept = []
        for i in range(3):
            steps, attrs = a.episode(i)
            kept.append(int(attrs["attempt"]))
            assert attrs["seed"] == demo_seed(4, int(attrs["attempt"]))
            assert steps["obs/joint_pos"].shape == (150, 7) and steps["operator/command"].shape == (150, 2)
            assert steps["success"][-1] and steps["dones"][-1] and not steps["dones"][:-1].any()
            np.testing.assert_allclose(steps["time"], np.arange(150) * 0.02)
            # the info of step k describes the state stored at step k + 1
            final = np.linalg.norm(steps["obs/box_pos"][-1] - steps["obs/target_pos"][-1])
            assert final == pytest.approx(steps["info/box_goal_pos_dist"][-2], rel=1e-12)
            # next_obs is the state after the step: the next step's obs, and at the end the final state, whose
            # box errors are the stored final errors (obs[-1] misses the last step's motion)
            observed = [s.name for s in a.info.arrays if s.name.startswith("obs/")]
            assert len(observed) == 10 and all(f"next_obs/{n[4:]}" in steps for n in observed)
            for name in observed:
                np.testing.assert_array_equal(steps[f"next_obs/{name[4:]}"][:-1], steps[name][1:])
            box, target = steps["next_obs/box_pos"][-1], steps["next_obs/target_pos"][-1]
            assert abs(box[0] - target[0]) == pytest.approx(attrs["final_x_err"], abs=1e-12)
            assert abs(box[1] - target[1]) == pytest.approx(attrs["final_y_err"], abs=1e-12)
            yaw = [_yaw(q) for q in (steps["next_obs/box_quat"][-1], steps["next_obs/target_quat"][-1])]
            assert abs((yaw[0] - yaw[1] + np.pi) % (2 * np.pi) - np.pi) == pytest.approx(attrs["final_yaw_err"],
                                                                                      abs=1e-12)
            assert np.linalg.norm(box - target) == pytest.approx(steps["info/box_goal_pos_dist"][-1], rel=1e-12)
        # the kept attempts are the successful ones, in attempt order
        assert kept == sorted(set(range(extra["attempts"])) - set(_rejected_attempts(extra)))


def _yaw(q: np.ndarray) -> float:
    """Yaw (rad) of a wxyz quaternion, by atan2."""
    return float(np.arctan2(2 * (q[0] * q[3] + q[1] * q[2]), 1 - 2 * (q[2] ** 2 + q[3] ** 2)))


def test_demo_quality_matches_replayed_final_poses(push_sets, tmp_path) -> None:
    """The quality report's final errors, recomputed from the box and target poses after replaying each
    episode's stored torques in a fresh env (yaw from the quaternion by atan2); the stored post-step states
    end in the replayed env's final state."""
    quality = demo_quality(push_sets[0])
    errors = []
    with open_dataset(push_sets[0]) as ds:
        for i in range(len(ds)):
            steps, attrs = ds.episode(i)
            env = BoxPushingEnv(**json.loads(attrs["env_kwargs"]))
            env.reset(seed=int(attrs["seed"]))
            box_xy = []
            for action in steps["actions"]:
                obs, *_ = env.step(action)
                box_xy.append(env.box_pose[0][:2])
            speed = np.linalg.norm(np.diff(box_xy[-11:], axis=0), axis=1) / 0.02
            assert quality["per_demo"]["final_box_speed_mm_s"][i] == pytest.approx(
                1e3 * np.sqrt(np.mean(speed**2)), abs=1e-9)
            (bp, bq), (tp, tq) = env.box_pose, env.target_pose
            np.testing.assert_allclose(steps["next_obs/state"][-1], obs, atol=1e-9)
            np.testing.assert_allclose(steps["next_obs/box_pos"][-1], bp, atol=1e-9)
            np.testing.assert_allclose(steps["next_obs/ee_pos"][-1], env.rod_tip, atol=1e-9)
            yaw = [_yaw(q) for q in (bq, tq)]
            errors.append([1e3 * abs(bp[0] - tp[0]), 1e3 * abs(bp[1] - tp[1]),
                           np.rad2deg(abs((yaw[0] - yaw[1] + np.pi) % (2 * np.pi) - np.pi))])
    errors = np.array(errors)
    for j, key in enumerate(("x_mm", "y_mm", "yaw_deg")):
        assert quality["per_demo"][key] == pytest.approx(errors[:, j], abs=1e-6)
        assert quality["final_error"][key] == pytest.approx([errors[:, j].mean(), errors[:, j].std()], abs=1e-6)
    assert quality["demos"] == 3 and quality["command_asa"] > 0
    height, width, _ = cv2.imread(str(plot_quality(quality, tmp_path / "quality.png"))).shape
    assert 1.5 * height < width < 2.5 * height  # the three final errors, then the final box speed


def test_smoothness_of_a_cubic_is_known():
    dt = 0.02
    t = np.arange(0, 1, dt)
    path = np.stack([t**3, 2 * t], axis=1)  # acceleration 6t, jerk 6; the second axis is straight
    asa, jerk = smoothness(path, dt)
    assert asa == pytest.approx(np.mean((6 * t[1:-1]) ** 2), rel=1e-9)
    assert jerk == pytest.approx(36.0, rel=1e-9)


def _rejected_attempts(extra: dict) -> list[int]:
    return [i for i in range(extra["attempts"]) if demo_seed(4, i) in extra["rejected_seeds"]]


def test_replaying_stored_commands_reproduces_stored_states(push_sets) -> None:
    """Operator commands -> mink IK -> TELEOP_PD in a fresh env give the stored targets, torques and states."""
    with open_dataset(push_sets[0]) as ds:
        steps, attrs = ds.episode(1)
    env = BoxPushingEnv(**json.loads(attrs["env_kwargs"]))
    env.reset(seed=int(attrs["seed"]))
    env.ik.reset(env.q)
    height = env.rod_tip[2]
    for k in range(150):
        np.testing.assert_allclose(env.q, steps["obs/joint_pos"][k], atol=1e-9)
        np.testing.assert_allclose(env.box_pose[0], steps["obs/box_pos"][k], atol=1e-9)
        q_des, qd_des = env.ik.step(np.append(steps["operator/command"][k], height), ROD_DOWN_QUAT, env.dt)
        np.testing.assert_allclose(q_des, steps["desired/joint_pos"][k], atol=1e-9)
        action = TELEOP_PD.action(q_des, qd_des, env.q, env.qdot)
        np.testing.assert_allclose(action, steps["actions"][k], atol=1e-12)
        _, reward, terminated, _, info = env.step(action)
        assert reward == pytest.approx(steps["rewards"][k], abs=1e-9)
    assert terminated and info["is_success"]


@pytest.fixture(scope="module")
def pick_set(tmp_path_factory) -> Path:
    return build_pick(tmp_path_factory.mktemp("pick") / "w1", num_demos=3, seed=1, workers=1, progress=False,
                      allow_empty_splits=True)


def test_pick_set_is_worker_independent_and_replays(pick_set, tmp_path) -> None:
    two = build_pick(tmp_path / "w2", num_demos=3, seed=1, workers=2, progress=False, allow_empty_splits=True)
    with open_dataset(pick_set, verify=True) as a, open_dataset(two, verify=True) as b:
        assert a.checksum == b.checksum
        steps, attrs = a.episode(0)
    assert 0.1 <= attrs["shift_size"] <= 0.35 and steps["info/shifted"][-1] and steps["info/held"][-1]
    assert np.linalg.norm(attrs["shift"]) == pytest.approx(attrs["shift_size"])
    env = PickShiftEnv()
    env.reset(seed=int(attrs["seed"]))
    for k in range(200):
        np.testing.assert_allclose(env._obs(), steps["obs/state"][k], atol=1e-9)
        obs, *_, info = env.step(steps["actions"][k])
        np.testing.assert_allclose(obs, steps["next_obs/state"][k], atol=1e-9)
        np.testing.assert_allclose(env.object_pos, steps["next_obs/object_pos"][k], atol=1e-9)
    assert info["is_success"]
    # the quality report's shifts against each episode's shift vector and the step its shifted flag rises
    quality = demo_quality(pick_set)
    with open_dataset(pick_set) as ds:
        for i in range(len(ds)):
            steps, attrs = ds.episode(i, ("time", "info/shifted"))
            assert quality["per_demo"]["shift_cm"][i] == pytest.approx(100 * np.linalg.norm(attrs["shift"]))
            t = steps["time"][np.argmax(steps["info/shifted"])]  # flags are taken after the step from t to t + dt
            assert t - 1e-9 <= quality["per_demo"]["shift_time_s"][i] <= t + 0.02 + 1e-9
    height, width, _ = cv2.imread(str(plot_quality(quality, tmp_path / "shifts.png"))).shape
    assert 1.5 * height < width < 2.5 * height  # two rows of three: the shifts, then the lift


def test_pick_lift_ends_within_a_centimetre_and_settles(pick_set) -> None:
    """Lift overshoot and settling of the quality report against the TCP of a fresh env that replays the
    stored torques (height from the tcp site, speed from mj_objectVelocity), with the lift's commanded
    height checked against the cube's height on the table plus the operator's lift; the overshoot meets the
    1-cm target and the arm has come to rest (final height within 5 mm, speed near the tremor's)."""
    quality = demo_quality(pick_set)
    with open_dataset(pick_set) as ds:
        for i in range(len(ds)):
            steps, attrs = ds.episode(i)
            env = PickShiftEnv()
            env.reset(seed=int(attrs["seed"]))
            site, resting = env.model.site("tcp").id, env.object_pos[2]
            heights, speeds = [], []
            for action in steps["actions"]:
                env.step(action)
                velocity = np.zeros(6)
                mujoco.mj_objectVelocity(env.model, env.data, mujoco.mjtObj.mjOBJ_SITE, site, velocity, 0)
                heights.append(env.data.site_xpos[site][2])
                speeds.append(np.linalg.norm(velocity[3:]))
            start = int(round(attrs["lift_time"] / 0.02))
            goal = attrs["lift_goal"][2]
            assert goal == pytest.approx(resting + OperatorConfig().lift_height, abs=1e-3)
            overshoot = 100 * max(max(heights[start:]) - goal, 0.0)
            final_speed = 100 * np.sqrt(np.mean(np.square(speeds[-10:])))
            assert quality["per_demo"]["lift_overshoot_cm"][i] == pytest.approx(overshoot, abs=1e-9)
            assert quality["per_demo"]["final_height_err_cm"][i] == pytest.approx(100 * (heights[-1] - goal),
                                                                                  abs=1e-9)
            assert quality["per_demo"]["final_speed_cm_s"][i] == pytest.approx(final_speed, abs=1e-9)
            assert overshoot <= 1.0 and abs(heights[-1] - goal) < 0.005 and final_speed < 5.0
    assert quality["lift_overshoot_within_target"] == 1.0 and quality["lift_overshoot_max_cm"] <= 1.0


def test_bad_arguments_name_themselves(tmp_path) -> None:
    with pytest.raises(ValueError, match="builder"):
        build_robot_demos("stack", tmp_path, num_demos=1)
    with pytest.raises(ValueError, match="num_demos"):
        build_box_push(tmp_path, num_demos=0)
    with pytest.raises(ValueError, match="workers"):
        build_pick(tmp_path, num_demos=1, workers=0)
    with pytest.raises(ValueError, match="max_attempts"):
        build_robot_demos("pick", tmp_path, num_demos=8, max_attempts=1)


@pytest.mark.needs_egl
def test_lerobot_round_trip_with_camera_video(tmp_path, monkeypatch) -> None:
    monkeypatch.setenv("HF_LEROBOT_HOME", str(tmp_path / "lerobot-home"))
    from lerobot.datasets import LeRobotDataset

    data = build_box_push(tmp_path / "cam", num_demos=1, seed=4, cameras=True, progress=False, allow_empty_splits=True)
    out = export_lerobot(data, tmp_path / "lr", progress=False)
    lr = LeRobotDataset("local/box_push", root=out, video_backend="pyav")
    assert lr.num_episodes == 1 and len(lr) == 150 and lr.fps == 50
    assert lr.meta.video_keys == ["observation.images.front"]
    with open_dataset(data) as ds:
        steps, attrs = ds.episode(0)
    assert lr.meta.info.splits == {"train": "0:1", "valid": "1:1", "test": "1:1"}
    assert not any(n.startswith(("observation.next_obs", "observation.info", "observation.success"))
                   for n in lr.meta.features)
    for t in (0, 75, 149):
        item = lr[t]
        np.testing.assert_allclose(item["observation.state"].numpy(), steps["obs/state"][t], rtol=1e-6, atol=1e-6)
        np.testing.assert_allclose(item["next.observation.state"].numpy(), steps["next_obs/state"][t], rtol=1e-6,
                                   atol=1e-6)
        np.testing.assert_allclose(item["next.observation.box_pos"].numpy(), steps["next_obs/box_pos"][t],
                                   rtol=1e-6, atol=1e-6)
        assert bool(item["next.success"]) == steps["success"][t] and bool(item["next.done"]) == steps["dones"][t]
        assert float(item["next.box_goal_pos_dist"]) == pytest.approx(steps["info/box_goal_pos_dist"][t], rel=1e-6)
        np.testing.assert_allclose(item["action"].numpy(), steps["actions"][t], rtol=1e-6, atol=1e-7)
        assert int(item["episode.seed"]) == attrs["seed"]
        frame = item["observation.images.front"].permute(1, 2, 0).numpy() * 255
        error = np.abs(frame - steps["obs/front_image"][t]).mean()
        assert error < 6  # lossy video of the right frame
