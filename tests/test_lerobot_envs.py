"""mpil's tasks as LeRobot environments (`mpil.lerobot.envs`), checked with the real lerobot: discovery and
`make_env`, the export's features, one step against the harness's execution, and a Diffusion Policy evaluated by
lerobot's own evaluation loop against mpil's harness on the same checkpoint, starts and noise."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
import torch

from mpil.builders.robot_demos import build_robot_demos
from mpil.data import open_dataset
from mpil.data.lerobot_export import export_lerobot, load_lerobot
from mpil.envs.control import measured_state
from mpil.envs.geometry import ROD_DOWN_QUAT
from mpil.il import closed_loop
from mpil.il.lerobot_policy import EXPORT_RENAME
from mpil.lerobot.envs import TASKS, LeRobotTaskEnv
from mpil.policies import step_velocity
from mpil.rollout.sim import execute_plans

os.environ["HF_HUB_OFFLINE"] = "1"  # nothing may download
ROOT = Path(__file__).resolve().parents[1]
ENV_TYPE = {t.name: env_type for env_type, t in TASKS.items()}  # "box_push" -> "mpil_box_push"


@pytest.fixture(autouse=True)
def _isolated_lerobot_home(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("HF_LEROBOT_HOME", str(tmp_path / "lerobot-home"))


@pytest.fixture(scope="module", params=["box_push", "pick"])
def demos(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory) -> tuple[str, Path, Path]:
    """(task, demo set, its LeRobot export as docs/guides/lerobot.md exports it) of 8 demos (1 in the test split)."""
    task = request.param
    root = tmp_path_factory.mktemp(task)
    data = build_robot_demos(task, root / "data", num_demos=8, seed=3, workers=1, progress=False)
    rename = dict(pair.split("=") for pair in EXPORT_RENAME.split(","))
    export = export_lerobot(data, root / "lerobot", arrays=["operator/command", "obs/ee_pos", "obs/ee_vel"],
                            rename=rename, progress=False)
    return task, Path(data), export


def test_discovery_registers_the_env_types_and_make_env_builds_them() -> None:
    # a fresh interpreter: the types exist only after lerobot's parser imported the discovery package
    script = """
import sys
from dataclasses import dataclass
from lerobot.configs import parser
from lerobot.envs import make_env
from lerobot.envs.configs import EnvConfig

@dataclass
class Args:
    env: EnvConfig

@parser.wrap()
def run(args: Args) -> None:
    vec = make_env(args.env, n_envs=2)[args.env.type][0]
    obs, _ = vec.reset(seed=[0, 1])
    print(args.env.type, args.env.gym_id, sorted((k, v.shape) for k, v in obs.items()))
    vec.close()

print("before", "mpil_box_push" in EnvConfig.get_known_choices())
sys.argv = ["x", "--env.discover_packages_path=mpil.lerobot", "--env.type=" + sys.argv[1]]
run()
"""
    env = {**os.environ, "PYTHONPATH": str(ROOT), "OMP_NUM_THREADS": "1"}
    for env_type, spec in TASKS.items():
        out = subprocess.run([sys.executable, "-c", script, env_type], capture_output=True, text=True, env=env,
                             timeout=300, check=True).stdout.splitlines()
        assert out[0] == "before False"
        assert out[-1] == (f"{env_type} mpil_lerobot/{spec.gym_task} [('agent_pos', (2, 3)), "
                           f"('ee_vel', (2, 3)), ('environment_state', (2, {spec.state_dim}))]")


def test_observations_and_actions_are_the_exports_features(demos: tuple[str, Path, Path]) -> None:
    from lerobot.envs import make_env
    from lerobot.envs.factory import make_env_config
    from lerobot.envs.utils import env_to_policy_features, preprocess_observation

    task, data, export = demos
    cfg = make_env_config(ENV_TYPE[task], starts=str(data))
    exported = load_lerobot(export)
    policy_features = env_to_policy_features(cfg)
    names = [k for k in exported.meta.features if k.startswith("observation.") or k == "action"]
    assert sorted(policy_features) == sorted(names)
    for name in names:
        assert policy_features[name].shape == tuple(exported.meta.features[name]["shape"]), name
    # start 0 of the demo set is its test demo: the env's first observation is that demo's first frame
    with open_dataset(data) as ds:
        test_demo = int(ds.split("test")[0])
    episode = int(json.loads((export / "meta" / "info.json").read_text())["splits"]["test"].split(":")[0])
    frame = exported[int(exported.meta.episodes["dataset_from_index"][episode])]
    assert int(frame["episode.source_index"]) == test_demo
    vec = make_env(cfg, n_envs=1)[cfg.type][0]
    obs = preprocess_observation(vec.reset(seed=[0])[0])
    vec.close()
    for name in names:
        if name != "action":
            torch.testing.assert_close(obs[name][0], frame[name].float(), rtol=0, atol=0, msg=name)


@pytest.mark.parametrize("task", ["box_push", "pick"])
def test_one_step_moves_the_robot_as_the_closed_loop_does(task: str) -> None:
    env = LeRobotTaskEnv(task)
    obs, info = env.reset(seed=11)
    space = TASKS[ENV_TYPE[task]].space
    reference = closed_loop.make_env(task, env.env_kwargs)
    reference.reset(seed=11)
    start, _ = measured_state(reference, space)
    command = start + np.r_[0.02, -0.01, np.zeros(len(start) - 2)]  # 2 cm in x, -1 cm in y (gripper kept)
    if space == "xyz_gripper":
        command[-1] = -1.0  # close the gripper
    np.testing.assert_array_equal(obs["agent_pos"], reference.unwrapped.data.site_xpos[
        reference.unwrapped.model.site(reference.unwrapped.ik.frame).id])
    obs, reward, terminated, truncated, info = env.step(command.astype(np.float32))

    def plan(step, _obs, init_pos, init_vel, times):  # the harness executing a policy's one command
        pos = np.stack([init_pos, command.astype(np.float32).astype(float)])
        return pos, step_velocity(pos, init_pos, float(times[1] - times[0]))

    ro = execute_plans(reference, plan, obs=reference.unwrapped._obs(), space=space, pd=closed_loop.TASK_PD[task],
                       replan_every=1, num_steps=1, orientation=ROD_DOWN_QUAT)
    base = reference.unwrapped
    np.testing.assert_array_equal(obs["environment_state"], base._obs())
    assert reward == ro.rewards[0] and not (terminated or truncated)
    assert not np.array_equal(ro.q[1], ro.q[0])  # the arm moved


def test_bad_input_is_named() -> None:
    from lerobot.envs.factory import make_env_config

    with pytest.raises(ValueError, match=r"--env.task: mpil_box_push has the task 'BoxPushingFixedTarget-v0', "
                                         r"got 'PushT-v0'"):
        make_env_config("mpil_box_push", task="PushT-v0")
    with pytest.raises(ValueError, match=r"action must have shape \(2,\)"):
        env = LeRobotTaskEnv("box_push")
        env.reset(seed=0)
        env.step(np.zeros(3, np.float32))


def test_starts_of_another_task_are_refused(demos: tuple[str, Path, Path]) -> None:
    task, data, _ = demos
    other = "pick" if task == "box_push" else "box_push"
    with pytest.raises(ValueError, match=rf"--env.starts .*: a {task} demo set, not one of {other}"):
        LeRobotTaskEnv(other, starts=str(data))


# -- a Diffusion Policy through lerobot-eval's loop and through mpil's harness ----------------------------------
class FinalInfos(gym.vector.VectorWrapper):
    """Records the info of every finished episode of a vector env (its "final_info"), in order; forwards the
    sub-env calls lerobot's rollout makes."""

    def __init__(self, env: gym.vector.VectorEnv) -> None:
        super().__init__(env)
        self.infos: list[dict[str, Any]] = []

    def step(self, actions):  # type: ignore[no-untyped-def]
        out = self.env.step(actions)
        info = out[-1]
        if "final_info" in info:
            final = info["final_info"]
            for i in np.flatnonzero(info["_final_info"]):
                self.infos.append({k: v[i] for k, v in final.items() if not k.startswith("_")})
        return out

    def call(self, name: str, *args: Any, **kwargs: Any) -> tuple[Any, ...]:
        return self.env.call(name, *args, **kwargs)

    def get_attr(self, name: str) -> tuple[Any, ...]:
        return self.env.get_attr(name)


@pytest.fixture(scope="module")
def diffusion(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """(box-push demo set, a tiny lerobot Diffusion Policy checkpoint trained on its export by lerobot-train)."""
    pytest.importorskip("diffusers", reason="lerobot's Diffusion Policy needs mpil's lerobot-train extra")
    root = tmp_path_factory.mktemp("dp")
    data = build_robot_demos("box_push", root / "data", num_demos=8, seed=3, workers=1, progress=False)
    rename = dict(pair.split("=") for pair in EXPORT_RENAME.split(","))
    export_lerobot(data, root / "lerobot", arrays=["operator/command", "obs/ee_pos", "obs/ee_vel"], rename=rename,
                   progress=False)
    train = Path(sys.executable).parent / "lerobot-train"
    subprocess.run([str(train), "--dataset.repo_id=local/box_push", f"--dataset.root={root / 'lerobot'}",
                    "--policy.type=diffusion", "--policy.device=cpu", "--policy.push_to_hub=false",
                    "--policy.pretrained_backbone_weights=null", "--policy.down_dims=[16,32]",
                    "--policy.diffusion_step_embed_dim=16", "--policy.horizon=16", "--policy.n_action_steps=8",
                    "--policy.n_obs_steps=2", "--policy.drop_n_last_frames=7", "--policy.noise_scheduler_type=DDIM",
                    "--policy.num_inference_steps=3", f"--output_dir={root / 'train'}", "--steps=3",
                    "--batch_size=4", "--num_workers=0", "--seed=1000", "--wandb.enable=false",
                    "--env_eval_freq=0", "--save_freq=3"],
                   check=True, capture_output=True, timeout=600,
                   env={**os.environ, "PYTHONPATH": str(ROOT), "OMP_NUM_THREADS": "1"})
    return Path(data), root / "train" / "checkpoints" / "last" / "pretrained_model"


@pytest.mark.slow
def test_lerobot_eval_gives_the_harness_episodes(diffusion: tuple[Path, Path], tmp_path: Path,
                                                 monkeypatch: pytest.MonkeyPatch) -> None:
    from lerobot.configs import parser
    from lerobot.configs.eval import EvalPipelineConfig
    from lerobot.envs import make_env, make_env_pre_post_processors
    from lerobot.policies import make_policy, make_pre_post_processors
    from lerobot.scripts.lerobot_eval import eval_policy

    from mpil.il.lerobot_policy import evaluate_lerobot

    data, pretrained = diffusion
    rollouts = 3  # the test split's demo, then 2 fresh starts
    harness = evaluate_lerobot(pretrained, data, tmp_path / "harness", rollouts=rollouts, seed=0, progress=False)
    rows = [json.loads(line) for line in (tmp_path / "harness" / "rollouts.jsonl").read_text().splitlines()]
    assert [r["source"] for r in rows] == ["test", "fresh", "fresh"]

    # lerobot-eval's own parsing, env, policy and processors, as its eval_main builds them
    def config(cfg: EvalPipelineConfig) -> EvalPipelineConfig:
        return cfg

    config.__annotations__["cfg"] = EvalPipelineConfig  # the class itself: parser.wrap reads it
    parse = parser.wrap()(config)
    monkeypatch.setattr(sys, "argv", ["lerobot-eval", "--env.discover_packages_path=mpil.lerobot",
                                      "--env.type=mpil_box_push", f"--env.starts={data}",
                                      f"--policy.path={pretrained}", "--policy.device=cpu", "--seed=0",
                                      f"--output_dir={tmp_path / 'lerobot'}"])
    cfg = parse()
    vec = FinalInfos(make_env(cfg.env, n_envs=1)[cfg.env.type][0])
    policy = make_policy(cfg=cfg.policy, env_cfg=cfg.env)
    pre, post = make_pre_post_processors(policy_cfg=cfg.policy, pretrained_path=cfg.policy.pretrained_path,
                                         preprocessor_overrides={"device_processor": {"device": "cpu"}})
    env_pre, env_post = make_env_pre_post_processors(env_cfg=cfg.env, policy_cfg=cfg.policy)
    successes = []
    for i in range(rollouts):
        # the noise the harness gives rollout i (DiffusionPolicy.reset with the generator of (seed, i)): lerobot
        # draws it from torch's global generator
        torch.manual_seed(int(np.random.default_rng(np.random.SeedSequence([0, i])).integers(2**62)))
        info = eval_policy(vec, policy, env_pre, env_post, pre, post, n_episodes=1, start_seed=cfg.seed + i)
        successes.append(info["per_episode"][0]["success"])
    vec.close()
    assert [r["success"] for r in rows] == successes
    assert len(vec.infos) == rollouts
    for row, final in zip(rows, vec.infos):
        assert (row["x_mm"], row["y_mm"]) == (1e3 * final["box_goal_x_err"], 1e3 * final["box_goal_y_err"])
        assert row["yaw_deg"] == float(np.rad2deg(final["box_goal_yaw_err"]))
    assert harness["modes"]["sample"]["success_rate"] == np.mean(successes)


@pytest.mark.slow
def test_the_lerobot_eval_command_evaluates_a_checkpoint(diffusion: tuple[Path, Path], tmp_path: Path) -> None:
    data, pretrained = diffusion
    command = [str(Path(sys.executable).parent / "lerobot-eval"), "--env.discover_packages_path=mpil.lerobot",
               "--env.type=mpil_box_push", f"--env.starts={data}", f"--policy.path={pretrained}",
               "--policy.device=cpu", "--eval.n_episodes=2", "--eval.batch_size=2", "--seed=0",
               f"--output_dir={tmp_path / 'eval'}"]
    subprocess.run(command, check=True, capture_output=True, timeout=600,
                   env={**os.environ, "PYTHONPATH": str(ROOT), "OMP_NUM_THREADS": "1"})
    metrics = json.loads((tmp_path / "eval" / "eval_info.json").read_text())["per_task"][0]["metrics"]
    assert len(metrics["successes"]) == 2 and len(metrics["sum_rewards"]) == 2
    # the episodes' returns differ: the two envs ran the demo set's first two starts, not one start twice
    assert metrics["sum_rewards"][0] != metrics["sum_rewards"][1]
