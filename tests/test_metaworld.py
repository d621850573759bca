"""Meta-World on mpil's MuJoCo: the installed package, seeded contexts, the expert demos in the store, the LeRobot
export, the conformance bench against its stored reference, and the message where metaworld is missing.

Real metaworld throughout (`make venv` installs it). Independent facts the tests check against: metaworld's own
success flag and reset space, a replay of the stored actions in a fresh env, the reference run stored in the
repository (made once on MuJoCo 4.0.1) and the issue's figure measured before it (97.3 % any-step success).
"""

from __future__ import annotations

import dataclasses

import importlib.metadata
import json
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from mpil.bench.metaworld import REFERENCE, run_metaworld_benchmark
from mpil.builders.metaworld_demos import build_metaworld_demos, describe_attempts
from mpil.envs.seeds import demo_seed
from mpil.data import open_dataset
from mpil.data.lerobot_export import export_lerobot, load_lerobot
from mpil.envs.meta_world import (EPISODE_STEPS, METAWORLD_VERSION, MT50_TASKS, OBS_GOAL, check_task, expert,
                                  make_env, run_expert, seeded_reset, task_names)

ROOT = Path(__file__).resolve().parents[1]
os.environ["HF_HUB_OFFLINE"] = "1"  # a broken export must fail here, not turn into a Hub download


def test_installed_version_is_the_pinned_one() -> None:
    pin = re.search(r"^METAWORLD := metaworld==(\S+)$", (ROOT / "Makefile").read_text(), re.M)
    assert pin and pin.group(1) == METAWORLD_VERSION == importlib.metadata.version("metaworld")
    assert len(task_names()) == 50


def test_env_steps_and_seeded_contexts() -> None:
    env = make_env("push-v3")
    space = env._random_reset_space
    first = seeded_reset(env, 7)
    context = env._last_rand_vec.copy()
    assert first.shape == (39,) and np.all((space.low <= context) & (context <= space.high))
    assert np.array_equal(first[OBS_GOAL][:2], context[3:5])  # push-v3's rand_vec: object xyz, goal xyz (z reset)
    obs, reward, terminated, truncated, info = env.step(np.array([0.5, 0.0, 0.0, -1.0]))
    assert obs.shape == (39,) and np.isfinite(reward) and not terminated and not truncated
    assert obs[0] > first[0]  # the hand moved along +x
    assert set(info) >= {"success", "near_object", "grasp_success"}
    assert np.array_equal(seeded_reset(env, 7), first)  # same seed, same context, same start
    assert not np.array_equal(seeded_reset(env, 8)[OBS_GOAL], first[OBS_GOAL])
    env.close()


def test_unknown_task_lists_the_valid_ones(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match=r"got 'reach-v2'; valid: assembly-v3, .*reach-v3"):
        check_task("reach-v2")
    from cli.main import main

    assert main(["build-dataset", "metaworld", "--task", "nope", "--out", str(tmp_path / "x"), "--quiet"]) == 1
    assert not (tmp_path / "x").exists()


BLOCKER = """
import sys
class Block:
    def find_spec(self, name, path=None, target=None):
        if name == "metaworld" or name.startswith("metaworld."):
            raise ModuleNotFoundError(f"No module named {name!r}", name=name)
sys.meta_path.insert(0, Block())
import mpil.envs  # the env layer imports without metaworld
from cli.main import main
sys.exit(main(sys.argv[1:]))
"""


def test_missing_metaworld_says_how_to_install(tmp_path: Path) -> None:
    out = tmp_path / "ds"
    result = subprocess.run([sys.executable, "-c", BLOCKER, "build-dataset", "metaworld", "--task", "reach-v3",
                             "--out", str(out), "--quiet"], capture_output=True, text=True, timeout=120,
                            env={**os.environ, "PYTHONPATH": str(ROOT)})
    lines = result.stderr.strip().splitlines()
    assert result.returncode == 1 and len(lines) == 1, result.stderr
    assert "pip install --no-deps metaworld==3.1.2" in lines[0] and lines[0].startswith("mpil: error: ")
    assert not (out / "dataset.h5").exists()


@pytest.fixture(scope="module")
def demo_sets(tmp_path_factory) -> tuple[Path, Path]:
    """Two demos of box-close (whose expert fails at the last step now and then) built with 1 and 2 workers."""
    root = tmp_path_factory.mktemp("mw")
    return tuple(build_metaworld_demos("box-close-v3", root / f"w{w}", num_demos=2, seed=5, workers=w,
                                       progress=False, allow_empty_splits=True) for w in (1, 2))


def test_demos_are_the_experts_successes_and_replay(demo_sets) -> None:
    one, two = demo_sets
    with open_dataset(one, verify=True) as a, open_dataset(two, verify=True) as b:
        assert a.checksum == b.checksum and len(a) == 2  # independent of the worker count
        extra = a.info.extra
        assert extra["attempts"] == 2 + extra["rejected"] and a.info.fps == 80.0
        assert describe_attempts(extra).startswith(f"kept 2 of {extra['attempts']} attempts")
        env, policy = make_env("box-close-v3"), expert("box-close-v3")
        assert extra["rejected_attempts"], "seed 5 was chosen for a build with a rejected attempt"
        for rejected in extra["rejected_attempts"]:  # each failure is the expert's, at the last step
            assert rejected["seed"] == demo_seed(5, rejected["index"])
            episode = run_expert(env, policy, seeded_reset(env, rejected["seed"]))
            assert not episode.success_last and episode.success_any == rejected["success_any"]
        for i in range(len(a)):
            steps, attrs = a.episode(i)
            assert len(steps["actions"]) == EPISODE_STEPS and steps["success"][-1] and steps["dones"][-1]
            assert attrs["seed"] == demo_seed(5, int(attrs["attempt"]))
            assert np.array_equal(attrs["goal_pos"], steps["obs/state"][0, OBS_GOAL])
            # replaying the stored actions in a fresh env from the stored seed gives the stored states and flags
            replay = make_env("box-close-v3")
            obs = seeded_reset(replay, int(attrs["seed"]))
            assert np.array_equal(obs, steps["obs/state"][0]) and np.array_equal(replay._last_rand_vec,
                                                                                   attrs["rand_vec"])
            for t in range(EPISODE_STEPS):
                obs, reward, _, _, info = replay.step(steps["actions"][t])
                assert reward == steps["rewards"][t] and bool(info["success"]) == steps["success"][t]
            assert np.array_equal(obs, steps["next_obs/state"][-1])
            assert attrs["first_success"] == int(np.argmax(steps["success"])) + 1


def test_demos_export_to_lerobot(demo_sets, tmp_path: Path) -> None:
    out = export_lerobot(demo_sets[0], tmp_path / "lr", progress=False)
    ds = load_lerobot(out)
    assert ds.meta.total_episodes == 2 and ds.meta.fps == 80
    frame = ds[0]
    assert frame["task"] == "Meta-World box-close-v3" and frame["action"].shape == (4,)
    assert frame["observation.state"].shape == (39,) and frame["episode.goal_pos"].shape == (3,)
    with open_dataset(demo_sets[0]) as store:
        steps, attrs = store.episode(int(frame["episode.source_index"]))
    np.testing.assert_allclose(frame["observation.state"].numpy(), steps["obs/state"][0], rtol=1e-6)
    np.testing.assert_allclose(frame["episode.goal_pos"].numpy(), attrs["goal_pos"], rtol=1e-6)


def test_stored_reference_is_the_measured_one() -> None:
    ref = json.loads(REFERENCE.read_text())
    assert ref["machine"]["mujoco"] == "4.0.1" and ref["machine"]["metaworld"] == METAWORLD_VERSION
    assert ref["config"]["seed"] == 42 and ref["config"]["episodes"] == 3 and len(ref["results"]) == 50
    # the figure, measured before this reference: 146 of 150 episodes succeed at some step, box-close 2/3
    assert round(100 * ref["totals"]["success_any_rate"], 1) == 97.3
    assert ref["results"]["box-close-v3"]["success_any"] == 2


def test_bench_matches_the_reference_and_flags_a_change(tmp_path: Path) -> None:
    tasks = ["reach-v3", "box-close-v3", "coffee-button-v3"]
    payload = run_metaworld_benchmark(tmp_path / "b.json", tasks=tasks, episodes=1, workers=1, progress=False)
    ref = json.loads(REFERENCE.read_text())
    for name in tasks:  # the same episodes as the reference's first
        assert payload["results"][name]["episodes"][0] == ref["results"][name]["episodes"][0]
    assert payload["comparison"]["comparable"] and payload["comparison"]["changed"] == []
    assert json.loads((tmp_path / "b.json").read_text())["machine"]["metaworld"] == METAWORLD_VERSION
    # an upgrade that changed a task: the reference says reach-v3 failed its first episode
    ref["results"]["reach-v3"]["episodes"][0]["success_last"] = False
    (tmp_path / "ref.json").write_text(json.dumps(ref))
    changed = run_metaworld_benchmark(tmp_path / "c.json", tasks=["reach-v3"], episodes=1, progress=False,
                                      reference=tmp_path / "ref.json")
    assert changed["comparison"]["changed"] == ["reach-v3"]


@pytest.mark.slow
def test_bench_all_tasks_match_the_reference(tmp_path: Path) -> None:
    """All 50 tasks x 3 episodes on 2 workers (about 75 s on 2 cores) give the stored reference's results."""
    payload = run_metaworld_benchmark(tmp_path / "b.json", workers=2, progress=False)
    ref = json.loads(REFERENCE.read_text())
    assert payload["comparison"]["changed"] == []
    assert {n: r["episodes"] for n, r in payload["results"].items()} == \
        {n: r["episodes"] for n, r in ref["results"].items()}


def test_task_list_and_ids_match_metaworld() -> None:
    import gymnasium as gym
    import metaworld

    import mpil.envs  # noqa: F401  (registers the ids)

    assert MT50_TASKS == tuple(metaworld.env_dict.ALL_V3_ENVIRONMENTS)
    assert all(gym.registry[f"mpil/MetaWorld-{t}-v0"].max_episode_steps == EPISODE_STEPS for t in MT50_TASKS)


def test_episodic_env_tracks_a_prodmp_with_the_p_controller() -> None:
    """A ProDMP to reach-v3's goal, tracked by the collectors' PD law with METAWORLD_P: the actions are the
    reference's P-controller on metaworld's mocap target (100 per m, clipped; finger passed through), and the
    episode succeeds by metaworld's flag at its last step only."""
    import gymnasium as gym
    import torch

    from mpil.envs.control import METAWORLD_P
    from mpil.mp import ProDMP
    from mpil.rollout.sim import execute_prodmp

    env = gym.make("mpil/MetaWorld-reach-v3-v0")
    obs, context = env.reset(seed=1)
    again, _ = env.reset(seed=1)
    assert np.array_equal(obs, again) and np.array_equal(context["goal_pos"], obs[OBS_GOAL])
    mp = ProDMP(num_dof=4, num_basis=8, duration=EPISODE_STEPS * env.unwrapped.dt, tau=5.0)
    goal_cm = 100 * context["goal_pos"]
    params = np.concatenate([np.full(9, goal_cm[0]), np.full(9, goal_cm[1]), np.full(9, goal_cm[2]),
                             np.full(9, 0.5)])
    # q: metaworld's mocap target in cm, 0 for the finger
    assert np.array_equal(env.unwrapped.q, np.r_[100 * env.unwrapped.metaworld_env.data.mocap_pos[0], 0.0])
    rollout = execute_prodmp(env, mp, torch.as_tensor(params), obs=obs, pd=METAWORLD_P)
    expected = np.clip(rollout.desired_pos[:, :3] - rollout.q[:-1, :3], -1, 1)
    np.testing.assert_allclose(rollout.actions[:, :3], expected, atol=1e-12)
    np.testing.assert_allclose(rollout.actions[:, 3], np.clip(rollout.desired_pos[:, 3], -1, 1))
    assert len(rollout.actions) == EPISODE_STEPS and rollout.truncated and not rollout.terminated
    flags = [info["success"] for info in rollout.infos]
    assert flags[-1] and rollout.success  # metaworld's flag at the last step
    assert not any(info["is_success"] for info in rollout.infos[:-1])


def test_rl_collector_drives_the_episodic_env() -> None:
    from mpil.rl.config import BOX_PUSHING_MP, check_env_id
    from mpil.rl.rollout import VectorCollector

    check_env_id("mpil/MetaWorld-reach-v3-v0")
    mp = dataclasses.replace(BOX_PUSHING_MP, num_dof=4, num_basis=4, tau=5.0, basis_width=5.0, weights_scale=0.1,
                             goal_scale=0.1, relative_goal=True)
    collector = VectorCollector("mpil/MetaWorld-reach-v3-v0", mp, pd="metaworld", context=list(range(36, 39)),
                                capacity=2, workers=1)
    try:
        batch = collector.collect([3, 4], lambda c: np.zeros((len(c), collector.mp.num_params)))
    finally:
        collector.close()
    assert batch.rewards.shape == (2, EPISODE_STEPS) and batch.contexts.shape == (2, 3)
    env = make_env("reach-v3")
    for k, seed in enumerate((3, 4)):
        obs = seeded_reset(env, seed)  # the collector's context is the goal of metaworld's seeded context
        assert np.array_equal(batch.contexts[k], obs[OBS_GOAL])
        np.testing.assert_allclose(batch.init_pos[k], np.r_[100 * env.data.mocap_pos[0], 0.0])


def test_episodic_env_passes_gymnasiums_checker() -> None:
    import gymnasium as gym
    from gymnasium.utils.env_checker import check_env

    with pytest.warns(UserWarning, match="infinity"):  # the observation is unbounded, as in the other mpil envs
        check_env(gym.make("mpil/MetaWorld-push-v3-v0").unwrapped, skip_render_check=True)


def test_a_task_whose_expert_never_holds_success_fails_clearly(tmp_path: Path) -> None:
    """handle-press-v3's expert succeeds at some step but not at the last one (the stored reference: 0/3 at the
    last step, 3/3 at any step)."""
    with pytest.raises(ValueError, match=r"only 0 of 1 demos succeeded in 2 attempts \(max_attempts\); the expert "
                                         r"failed at the last step in 2 .*2 of which succeeded at an earlier step"):
        build_metaworld_demos("handle-press-v3", tmp_path / "hp", num_demos=1, max_attempts=2, progress=False,
                              allow_empty_splits=True)
    assert not (tmp_path / "hp" / "dataset.h5").exists()
