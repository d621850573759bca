"""IL on robot demo episodes: segments cut from the stored episodes, and a short training run that learns."""

from __future__ import annotations

import functools
import json
import shutil

import numpy as np
import pytest
import torch

from cli.main import main
from mpil.builders.robot_demos import build_robot_demos
from mpil.data import open_dataset
from mpil.envs.pick import GRASP_XY, GRASP_Z
from mpil.il.config import load_il_config
from mpil.il import closed_loop
from mpil.il.data import load_split
from mpil.il.train import load_run, train
from mpil.rollout.sim import execute_plans
from mpil.runs import DivergedError, read_metrics


@pytest.fixture(scope="module")
def push_set(tmp_path_factory):
    out = tmp_path_factory.mktemp("push")
    return build_robot_demos("box_push", out, num_demos=10, seed=3, workers=1, progress=False)


def _cfg(path, *extra):
    return load_il_config("configs/il/box_push.yaml", [f"data.path={path}", "train.progress=false",
                                                      "train.batch_size=256", *extra])


def test_segments_are_cut_from_the_stored_episodes(push_set):
    cfg = _cfg(push_set, "data.segment_stride=7")
    segments = load_split(cfg.data, "train")
    arrays, times = segments.arrays, segments.times
    assert times.shape == (26,) and float(times[-1]) == pytest.approx(0.5)
    with open_dataset(push_set) as ds:
        episodes = ds.split("train")
        steps, _ = ds.episode(int(episodes[0]), None)
    n = len(steps["operator/command"])
    first = arrays["episode"] == int(episodes[0])
    assert int(first.sum()) == len(range(0, n - 1, 7))
    rows = torch.nonzero(first).flatten()
    command, command_vel = steps["operator/command"], steps["operator/command_vel"]
    for j, b in zip(rows.tolist(), range(0, n - 1, 7)):
        # the boundary is the last executed command c_{b-1} (c_0 at rest before the first step) ...
        np.testing.assert_allclose(arrays["state_pos"][j], command[max(b - 1, 0)], rtol=1e-6)
        np.testing.assert_allclose(arrays["state_vel"][j], command_vel[b - 1] if b else 0.0, rtol=1e-6, atol=1e-7)
        # ... and local time k dt is the command of step b - 1 + k, held after the end
        rows_k = np.arange(b - 1, b + 25).clip(0, n - 1)
        np.testing.assert_allclose(arrays["trajectories"][j], command[rows_k], rtol=1e-6)
        obs = np.concatenate([steps[k] for k in ("obs/box_pos", "obs/box_quat", "obs/ee_pos", "obs/ee_vel")], -1)
        for m, row in enumerate(range(b - 4, b + 1)):
            assert bool(arrays["mask"][j, m]) == (row >= 0)
            if row >= 0:
                np.testing.assert_allclose(arrays["obs"][j, m, :-1], obs[row], rtol=1e-6)
                assert float(arrays["obs"][j, m, -1]) == pytest.approx((row - b) * 0.02)


def test_a_short_run_on_demo_segments_lowers_the_validation_loss(push_set, tmp_path):
    run = train(_cfg(push_set, "train.epochs=6", "data.segment_stride=2"), tmp_path / "run")
    rows = read_metrics(run)
    assert rows[-1]["valid_loss"] < rows[0]["valid_loss"] - 1.0
    assert rows[-1]["valid_rmse"] < rows[0]["valid_rmse"]
    cfg, model, ckpt = load_run(run, "last")
    assert ckpt["obs_shape"] == [3 + 4 + 3 + 3 + 1] and model.needs_state  # box pose, tip pos and vel, stamp


def test_a_run_whose_weights_collapsed_is_stopped(push_set, tmp_path):
    """The state an MSE run with Adam's coupled weight decay reached (box_push_episodic with 3 x 256 layers and
    weight_decay 5e-5): the hidden weights at exactly 0, the same prediction for every observation."""
    one_view = ["data.history_steps=1", "data.segment_stride=3"]  # one observation each: no mask to tell apart
    run = train(_cfg(push_set, "train.epochs=1", *one_view), tmp_path / "run")
    last = run / "checkpoints" / "last.pt"
    state = torch.load(last, weights_only=False)
    for name, value in state["model"].items():
        if name.startswith(("encoder.", "decoder.")) and name.endswith("weight"):
            value.zero_()
    torch.save(state, last)
    with pytest.raises(DivergedError, match="epoch 2: the network gives every validation sample the same output"):
        train(_cfg(push_set, "train.epochs=3", *one_view), run)


def test_config_keys_missing_from_the_dataset_are_named(push_set):
    with pytest.raises(ValueError, match="'obs/box_vel' is not an array of"):
        load_split(_cfg(push_set, "data.observation_keys=[obs/box_vel]").data, "train")


# -- the closed-loop harness ----------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def pick_set(tmp_path_factory):
    out = tmp_path_factory.mktemp("pick")
    return build_robot_demos("pick", out, num_demos=2, seed=5, workers=1, progress=False, allow_empty_splits=True)


@pytest.fixture(scope="module")
def push_runs(push_set, tmp_path_factory):
    """A ProDMP and a ProMP run, 3 epochs each on the small set (their config's networks)."""
    root = tmp_path_factory.mktemp("runs")
    return {name: train(load_il_config(f"configs/il/{config}.yaml", [
        f"data.path={push_set}", "train.progress=false", "train.batch_size=256", "train.epochs=3",
        "data.segment_stride=3", "closed_loop.rollouts=2"]), root / name)
        for name, config in (("prodmp", "box_push"), ("promp", "box_push_promp"))}


def _replayed(path, task, space, columns):
    """Replay each demo's recorded commands (`columns(steps)` -> positions, velocities) through the harness."""
    with open_dataset(path) as ds:
        for i in range(len(ds)):
            steps, attrs = ds.episode(i, None)
            start = closed_loop.Start(int(attrs["seed"]), json.loads(attrs["env_kwargs"]), "demo", i)
            policy = closed_loop.ReplayPolicy(*columns(steps))
            result = closed_loop.rollout(policy, task, start, space=space, replan_every=25, seed=0, index=i,
                                         keep=True)
            yield steps, attrs, result, result["observed"]


def test_replaying_the_operators_commands_reproduces_the_stored_demos(push_set, pick_set):
    for steps, attrs, result, history in _replayed(push_set, "box_push", "xy",
                                                   lambda s: (s["operator/command"], s["operator/command_vel"])):
        assert result["x_mm"] == pytest.approx(1e3 * attrs["final_x_err"], abs=1e-9)
        assert result["y_mm"] == pytest.approx(1e3 * attrs["final_y_err"], abs=1e-9)
        assert result["yaw_deg"] == pytest.approx(np.rad2deg(attrs["final_yaw_err"]), abs=1e-9)
        assert result["success"] and not result["simulation_failed"]  # the set keeps successful demos only
        for key in ("obs/box_pos", "obs/box_quat", "obs/ee_pos", "obs/ee_vel", "obs/state"):  # what policies see
            np.testing.assert_allclose(history[key], steps[key], atol=1e-12)

    def joints(s):
        pos = np.concatenate([s["desired/joint_pos"], s["operator/command"][:, 3:]], 1)
        return pos, np.concatenate([s["desired/joint_vel"], np.zeros((len(pos), 1))], 1)

    for steps, attrs, result, history in _replayed(pick_set, "pick", "joint_gripper", joints):
        assert result["success"] and result["shift_cm"] == pytest.approx(100 * attrs["shift_size"], abs=1e-9)
        np.testing.assert_allclose(history["obs/object_pos"], steps["obs/object_pos"], atol=1e-12)
        assert result["final_dist_cm"] == pytest.approx(100 * np.linalg.norm(
            steps["next_obs/ee_pos"][-1] - steps["next_obs/object_pos"][-1]), abs=1e-9)


@pytest.mark.parametrize("space, columns", [
    ("joint", lambda s: (s["desired/joint_pos"], s["desired/joint_vel"])),  # Sec. 3.5.4's 7-DoF route
    ("xyz", lambda s: (s["operator/command"][:, :3], s["operator/command_vel"]))])  # the TCP through the IK
def test_the_demos_arm_with_the_scripted_gripper_picks_and_closes_only_at_the_cube(pick_set, space, columns):
    """The arm-only routes: the demo's joint targets or TCP commands, the env's gripper rule."""
    for steps, _, result, history in _replayed(pick_set, "pick", space, columns):
        assert result["success"]
        fingers = history["obs/state"][:, 14:16].sum(1)  # m, the opening of both fingers before each step
        grip = np.asarray(steps["operator/command"][:, 3])  # the operator's own command, -1 closed
        closed_at = int(np.argmax(fingers < 0.07))  # the rule's first closing (the fingers start at 0.08)
        # the rule closes near where the operator did (within 0.3 s), not during the approach
        assert abs(closed_at - int(np.argmax(grip < 0.0))) <= 15
        tcp, cube = history["obs/ee_pos"][closed_at - 1], history["obs/object_pos"][closed_at - 1]
        assert np.linalg.norm(tcp[:2] - cube[:2]) <= GRASP_XY and abs(tcp[2] - cube[2]) <= GRASP_Z


@pytest.mark.parametrize("space", ["joint", "xyz"])
def test_the_arm_only_spaces_on_the_pick_need_a_gripper_rule(space):
    env = closed_loop.make_env("pick", {})
    obs, _ = env.reset(seed=0)
    hold = lambda step, o, pos, vel, times: (np.repeat(pos[None], len(times), 0), np.zeros((len(times), len(pos))))  # noqa: E731
    with pytest.raises(ValueError, match=f"space '{space}' on an env with a gripper action needs gripper="):
        execute_plans(env, hold, obs=obs, space=space, pd=closed_loop.TASK_PD["pick"], replan_every=50)
    ro = execute_plans(env, hold, obs=obs, space=space, pd=closed_loop.TASK_PD["pick"], replan_every=50,
                       num_steps=5, gripper=closed_loop.scripted_grip)
    assert np.all(ro.actions[:, 7] == 1.0)  # the cube is far from the start pose: open


def test_prodmp_replans_continuously_and_promp_jumps(push_set, push_runs):
    start = closed_loop.starts(str(push_set), 1)[0]
    jumps = {}
    for name, run in push_runs.items():
        policy = closed_loop.model_policy(str(run), "last", "mean")
        jumps[name] = closed_loop.rollout(policy, "box_push", start, space="xy", replan_every=25, seed=0, index=0)
    # ProDMP: each plan starts at the last executed command's position and velocity (Eq. 3.14), up to round-off
    assert jumps["prodmp"]["max_pos_jump"] < 1e-12 and jumps["prodmp"]["max_vel_jump"] < 1e-9
    # ProMP: no initial-condition terms, so the new plan starts wherever its weights put it
    assert jumps["promp"]["max_pos_jump"] > 1e-4 and jumps["promp"]["max_vel_jump"] > 1e-3


def test_the_closed_loop_evaluation_does_not_depend_on_the_worker_count(push_set, push_runs):
    start_list = closed_loop.starts(str(push_set), 2, seed=7)
    assert [s.source for s in start_list] == ["test", "fresh"]  # the set's one test demo, then a fresh seed
    factory = functools.partial(closed_loop.model_policy, str(push_runs["prodmp"]), "last", "sample")
    one, two = (closed_loop.evaluate(factory, "box_push", start_list, space="xy", replan_every=25, seed=3,
                                     workers=w, progress=False) for w in (1, 2))
    assert one == two
    assert one[0]["x_mm"] != one[1]["x_mm"]


def test_mpil_eval_il_runs_a_robot_run_in_closed_loop(push_runs, tmp_path, capsys):
    assert main(["eval", "il", str(push_runs["prodmp"]), str(push_runs["promp"]), "--rollouts", "1",
                 "--workers", "1", "--quiet", "--out", str(tmp_path)]) == 0
    text = capsys.readouterr().out
    assert "box_push, replanning every 25 steps, 1 test-split and 0 fresh starts" in text
    metrics = json.loads((tmp_path / push_runs["prodmp"].name / "closed_loop.json").read_text())
    assert set(metrics["modes"]) == {"mean", "sample"} and metrics["modes"]["mean"]["rollouts"] == 1
    assert metrics["modes"]["mean"]["simulation_failures"] == 0
    assert (tmp_path / "commands.png").exists()


def test_a_checkpoint_of_another_task_is_refused(push_runs, pick_set, tmp_path):
    run = tmp_path / "moved"
    shutil.copytree(push_runs["prodmp"], run)
    config = (run / "config.yaml").read_text()
    (run / "config.yaml").write_text(config.replace(f"path: {load_run(run)[0].data.path}", f"path: {pick_set}"))
    with pytest.raises(ValueError, match="a checkpoint of the box_push task, but its data.path .* holds pick"):
        closed_loop.evaluate_run(run, rollouts=1, progress=False)


def test_a_dataset_without_the_arrays_of_a_config_is_named(pick_set):
    cfg = load_il_config("configs/il/box_push.yaml", [f"data.path={pick_set}"])
    with pytest.raises(ValueError, match="'obs/box_pos' is not an array of"):
        load_split(cfg.data, "train")
    with pytest.raises(ValueError, match="neither an array name nor 'name\\[a:b\\]'"):
        load_il_config("configs/il/pick_4s.yaml", ['data.target=[desired/joint_pos, "operator/command[3]"]'])


def test_pick_segments_are_the_joint_targets_with_their_velocities(pick_set):
    cfg = load_il_config("configs/il/pick_4s.yaml", [f"data.path={pick_set}", "data.segment_stride=50"])
    segments = load_split(cfg.data, "train")
    with open_dataset(pick_set) as ds:
        steps, _ = ds.episode(int(ds.split("train")[0]), None)
    assert segments.arrays["trajectories"].shape[1:] == (201, 7)  # the arm only: the gripper is scripted
    np.testing.assert_allclose(segments.arrays["state_vel"][1], steps["desired/joint_vel"][49], rtol=1e-6, atol=1e-7)
    np.testing.assert_allclose(segments.arrays["trajectories"][1, 1:51], steps["desired/joint_pos"][50:100],
                               rtol=1e-6, atol=1e-7)


def test_pick_segments_join_joint_targets_and_the_gripper_with_differenced_velocities(pick_set):
    cfg = load_il_config("configs/il/pick_4s.yaml", [f"data.path={pick_set}", "data.segment_stride=50",
                                                  'data.target=[desired/joint_pos, "operator/command[3:4]"]',
                                                  "data.target_vel=[]", "model.mp.num_dof=8"])
    segments = load_split(cfg.data, "train")
    with open_dataset(pick_set) as ds:
        e = int(ds.split("train")[0])
        steps, _ = ds.episode(e, None)
    target = np.concatenate([steps["desired/joint_pos"], steps["operator/command"][:, 3:4]], 1)
    vel = np.gradient(target, 0.02, axis=0, edge_order=2)  # numpy's differences as the reference
    rows = torch.nonzero(segments.arrays["episode"] == e).flatten().tolist()
    assert segments.arrays["trajectories"].shape[1:] == (201, 8) and len(rows) == 4  # b = 0, 50, 100, 150
    for j, b in zip(rows, (0, 50, 100, 150)):
        np.testing.assert_allclose(segments.arrays["state_pos"][j], target[max(b - 1, 0)], rtol=1e-6, atol=1e-7)
        np.testing.assert_allclose(segments.arrays["state_vel"][j], vel[b - 1] if b else 0.0, rtol=1e-5, atol=1e-5)
        np.testing.assert_allclose(segments.arrays["trajectories"][j, -1], target[-1], rtol=1e-6)  # held at the end
