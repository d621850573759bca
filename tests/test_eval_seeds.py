"""Evaluation starts never coincide with a demo's start: the seed ranges of mpil.envs.seeds, and the random-target
box-push demos (the RL benchmark's task) with their operator coverage."""

from __future__ import annotations

import numpy as np
import pytest

from mpil.builders.robot_demos import build_box_push, format_coverage
from mpil.data import open_dataset
from mpil.envs import BoxPushingEnv
from mpil.envs.geometry import quat_yaw, wrap_angle
from mpil.envs.seeds import EVAL_SEED, demo_seed, episode_seeds, eval_seeds
from mpil.il.closed_loop import Start, starts


def test_the_three_seed_ranges_cannot_meet():
    demos = [demo_seed(s, i) for s in (0, 1, 77, 2**31) for i in range(2000)]
    training = [k for it in range(200) for k in episode_seeds(5, it, 152)]
    evaluation = eval_seeds(1000) + eval_seeds(1000, seed=3)
    assert max(demos) < EVAL_SEED and max(training) < EVAL_SEED <= min(evaluation)
    assert len(set(evaluation)) == 2000  # blocks do not overlap
    with pytest.raises(ValueError, match="count"):
        eval_seeds(2**21)


@pytest.fixture(scope="module")
def random_set(tmp_path_factory):
    return build_box_push(tmp_path_factory.mktemp("random") / "set", num_demos=8, seed=0, progress=False,
                          target="random")


def _start_pose(env: BoxPushingEnv, seed: int) -> np.ndarray:
    env.reset(seed=seed)
    (box, box_q), (target, target_q) = env.box_pose, env.target_pose
    return np.array([*box[:2], quat_yaw(box_q), *target[:2], quat_yaw(target_q)])


def test_random_target_demos_are_the_benchmark_task_and_record_the_operator_coverage(random_set):
    with open_dataset(random_set, verify=True) as ds:
        extra, params = ds.info.extra, ds.info.params
        episodes = [ds.episode(i, ["obs/box_pos", "obs/box_quat", "obs/target_pos", "obs/target_quat"])
                    for i in range(len(ds))]
    assert params["target"] == "random" and extra["attempts"] == 8 + extra["rejected"]
    cov = extra["coverage"]
    assert np.sum(cov["attempts"]) == extra["attempts"] and np.sum(cov["kept"]) == 8
    assert np.all(np.asarray(cov["kept"]) <= np.asarray(cov["attempts"]))
    targets = []
    for steps, attrs in episodes:
        assert steps["obs/box_pos"].shape == (100, 3)  # 2 s at 50 Hz
        box, target = steps["obs/box_pos"][0], steps["obs/target_pos"][0]
        distance = np.linalg.norm(box[:2] - target[:2])
        yaw = abs(wrap_angle(quat_yaw(steps["obs/target_quat"][0]) - quat_yaw(steps["obs/box_quat"][0])))
        assert distance >= 0.3 and attrs["start_distance"] == pytest.approx(distance, abs=1e-9)
        assert attrs["start_yaw_diff"] == pytest.approx(yaw, abs=1e-9)
        # the demo's bin of the coverage holds a kept demo
        row = np.searchsorted(cov["distance_edges_m"], distance) - 1
        col = min(np.searchsorted(cov["yaw_edges_rad"], yaw) - 1, len(cov["yaw_edges_rad"]) - 2)
        assert cov["kept"][row][col] >= 1
        targets.append(target[:2])
    assert np.ptp(np.array(targets), axis=0).min() > 0.05  # the target moves from demo to demo
    assert "operator coverage: kept / attempted (8 / " in format_coverage(cov)


def test_fresh_evaluation_starts_are_no_attempt_of_the_build(random_set):
    """The fresh starts of `mpil eval il` (and RL's evaluation block) are not the start of any attempt of the
    build, kept or rejected (the rejected ones are the operator's hard cases: a biased test set). The set has the
    default seeds of both (dataset seed 0, closed_loop.seed 0): fresh seeds drawn like demo seeds would meet."""
    with open_dataset(random_set) as ds:
        extra = ds.info.extra
        kept = {int(ds.episode(i, [])[1]["seed"]) for i in range(len(ds))}
    attempted = {demo_seed(0, i) for i in range(extra["attempts"])}
    assert kept | set(extra["rejected_seeds"]) == attempted
    chosen = starts(str(random_set), 12, seed=0)
    fresh = [s for s in chosen if s.source == "fresh"]
    assert len(fresh) == 12 - sum(s.source == "test" for s in chosen) > 0
    assert not {s.seed for s in fresh} & attempted
    env = BoxPushingEnv(**fresh[0].env_kwargs)
    demo_poses = np.array([_start_pose(env, s) for s in sorted(attempted)])
    for s in [*fresh, *(Start(k, fresh[0].env_kwargs, "fresh") for k in eval_seeds(20))]:
        gap = np.abs(demo_poses - _start_pose(env, s.seed)).max(axis=1)
        assert gap.min() > 1e-3  # a different box or target pose from every attempt's
    env.close()
