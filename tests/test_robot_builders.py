"""The robot demo builders: store round trip, worker independence, replay, LeRobot export with video."""

from __future__ import annotations

import json
import os
from pathlib import Path

import cv2
import numpy as np
import pytest

from mpil.builders.quality import demo_quality, plot_quality
from mpil.builders.robot_demos import build_box_push, build_pick, build_robot_demos, demo_seed
from mpil.metrics import smoothness
from mpil.builders.teleop import TELEOP_PD
from mpil.data import open_dataset
from mpil.data.lerobot_export import export_lerobot
from mpil.envs import BoxPushingEnv, PickShiftEnv
from mpil.envs.geometry import ROD_DOWN_QUAT

os.environ["HF_HUB_OFFLINE"] = "1"  # a broken export must fail here, not turn into a Hub download


@pytest.fixture(scope="module")
def push_sets(tmp_path_factory) -> tuple[Path, Path]:
    root = tmp_path_factory.mktemp("push")
    return (build_box_push(root / "w1", num_demos=3, seed=4, workers=1, progress=False),
            build_box_push(root / "w2", num_demos=3, seed=4, workers=2, progress=False))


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
        # the kept attempts are the successful ones, in attempt order
        assert kept == sorted(set(range(extra["attempts"])) - set(_rejected_attempts(extra)))


def test_demo_quality_matches_replayed_final_poses(push_sets, tmp_path) -> None:
    """The quality report's final errors, recomputed from the box and target poses after replaying each
    episode's stored torques in a fresh env (yaw from the quaternion by atan2)."""
    quality = demo_quality(push_sets[0])
    errors = []
    with open_dataset(push_sets[0]) as ds:
        for i in range(len(ds)):
            steps, attrs = ds.episode(i)
            env = BoxPushingEnv(**json.loads(attrs["env_kwargs"]))
            env.reset(seed=int(attrs["seed"]))
            for action in steps["actions"]:
                env.step(action)
            (bp, bq), (tp, tq) = env.box_pose, env.target_pose
            yaw = [np.arctan2(2 * (q[0] * q[3] + q[1] * q[2]), 1 - 2 * (q[2] ** 2 + q[3] ** 2)) for q in (bq, tq)]
            errors.append([1e3 * abs(bp[0] - tp[0]), 1e3 * abs(bp[1] - tp[1]),
                           np.rad2deg(abs((yaw[0] - yaw[1] + np.pi) % (2 * np.pi) - np.pi))])
    errors = np.array(errors)
    for j, key in enumerate(("x_mm", "y_mm", "yaw_deg")):
        assert quality["per_demo"][key] == pytest.approx(errors[:, j], abs=1e-6)
        assert quality["final_error"][key] == pytest.approx([errors[:, j].mean(), errors[:, j].std()], abs=1e-6)
    assert quality["demos"] == 3 and quality["command_asa"] > 0
    height, width, _ = cv2.imread(str(plot_quality(quality, tmp_path / "quality.png"))).shape
    assert width > 3 * height  # three panels side by side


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


def test_pick_set_is_worker_independent_and_replays(tmp_path) -> None:
    one = build_pick(tmp_path / "w1", num_demos=3, seed=1, workers=1, progress=False)
    two = build_pick(tmp_path / "w2", num_demos=3, seed=1, workers=2, progress=False)
    with open_dataset(one, verify=True) as a, open_dataset(two, verify=True) as b:
        assert a.checksum == b.checksum
        steps, attrs = a.episode(0)
    assert 0.1 <= attrs["shift_size"] <= 0.35 and steps["info/shifted"][-1] and steps["info/held"][-1]
    assert np.linalg.norm(attrs["shift"]) == pytest.approx(attrs["shift_size"])
    env = PickShiftEnv()
    env.reset(seed=int(attrs["seed"]))
    for k in range(200):
        np.testing.assert_allclose(env._obs(), steps["obs/state"][k], atol=1e-9)
        *_, info = env.step(steps["actions"][k])
    assert info["is_success"]
    # the quality report's shifts against each episode's shift vector and the step its shifted flag rises
    quality = demo_quality(one)
    with open_dataset(one) as ds:
        for i in range(len(ds)):
            steps, attrs = ds.episode(i, ("time", "info/shifted"))
            assert quality["per_demo"]["shift_cm"][i] == pytest.approx(100 * np.linalg.norm(attrs["shift"]))
            t = steps["time"][np.argmax(steps["info/shifted"])]  # flags are taken after the step from t to t + dt
            assert t - 1e-9 <= quality["per_demo"]["shift_time_s"][i] <= t + 0.02 + 1e-9
    height, width, _ = cv2.imread(str(plot_quality(quality, tmp_path / "shifts.png"))).shape
    assert width > 3 * height  # shift, shift time, reaction delay


def test_bad_arguments_name_themselves(tmp_path) -> None:
    with pytest.raises(ValueError, match="builder"):
        build_robot_demos("stack", tmp_path, num_demos=1)
    with pytest.raises(ValueError, match="num_demos"):
        build_box_push(tmp_path, num_demos=0)
    with pytest.raises(ValueError, match="workers"):
        build_pick(tmp_path, num_demos=1, workers=0)
    with pytest.raises(ValueError, match="max_attempts"):
        build_robot_demos("pick", tmp_path, num_demos=2, max_attempts=1)


def test_lerobot_round_trip_with_camera_video(tmp_path, monkeypatch) -> None:
    monkeypatch.setenv("HF_LEROBOT_HOME", str(tmp_path / "lerobot-home"))
    from lerobot.datasets import LeRobotDataset

    data = build_box_push(tmp_path / "cam", num_demos=1, seed=4, cameras=True, progress=False)
    out = export_lerobot(data, tmp_path / "lr", progress=False)
    lr = LeRobotDataset("local/box_push", root=out, video_backend="pyav")
    assert lr.num_episodes == 1 and len(lr) == 150 and lr.fps == 50
    assert lr.meta.video_keys == ["observation.images.front"]
    with open_dataset(data) as ds:
        steps, attrs = ds.episode(0)
    for t in (0, 75, 149):
        item = lr[t]
        np.testing.assert_allclose(item["observation.state"].numpy(), steps["obs/state"][t], rtol=1e-6, atol=1e-6)
        np.testing.assert_allclose(item["action"].numpy(), steps["actions"][t], rtol=1e-6, atol=1e-7)
        assert int(item["episode.seed"]) == attrs["seed"]
        frame = item["observation.images.front"].permute(1, 2, 0).numpy() * 255
        error = np.abs(frame - steps["obs/front_image"][t]).mean()
        assert error < 6  # lossy video of the right frame
