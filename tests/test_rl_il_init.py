"""IL -> RL: the controller the imitation target is made for, and the episodic IL model as the RL policy.

* compensated targets against the PD law itself and a hand computation, and a demo replayed through the soft
  reference PD from them; the demo's own desired joints as a fitted ProDMP through the operator's PD;
* an episodic IL model, trained by `mpil train-il` on demos, loaded with --init gives the policy mean its own
  mean parameters for the same context; an --init of the wrong context size or goal convention is refused;
* train.iterations = 0 evaluates and saves the initial policy (the "IL only" row).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from mpil.builders.robot_demos import build_robot_demos
from mpil.builders.teleop import TELEOP_PD
from mpil.data import open_dataset
from mpil.envs.box_pushing import BoxPushingEnv
from mpil.envs.control import BOX_PUSHING_PD, JointPD
from mpil.il.config import load_il_config
from mpil.il.train import train
from mpil.rl.config import RLConfig, load_rl_config
from mpil.bench.replay import replay_prodmp
from mpil.rl.session import make_collector, policy_for
from mpil.rl.tce import train as train_tce
from mpil.rollout.replay import compensated_target, replay_demo
from mpil.runs import load_checkpoint, load_model, read_metrics

IL_CONFIG = "configs/il/box_push_episodic.yaml"
RL_CONFIG = "configs/rl/box_push_il_tce_cpu.yaml"


@pytest.fixture(scope="module")
def push_set(tmp_path_factory) -> Path:
    return build_robot_demos("box_push", tmp_path_factory.mktemp("push"), num_demos=10, seed=5, workers=1,
                             progress=False)


def test_compensated_target_by_hand() -> None:
    pd = JointPD(kp=np.array([10.0, 4.0]), kd=np.array([1.0, 0.5]))
    q, qd = np.array([[0.1, 0.2], [0.3, 0.4]]), np.array([[1.0, 2.0], [3.0, 4.0]])
    torque = np.array([[2.0, -1.0], [0.5, 3.0]])
    pos, vel = compensated_target(q, qd, torque, pd, dt=0.02)
    # step 0: e = 0, de/dt = tau / kd = (2, -2); step 1: e = 0.02 (2, -2) = (0.04, -0.04),
    # de/dt = (tau - kp e) / kd = ((0.5 - 0.4) / 1, (3 + 0.16) / 0.5) = (0.1, 6.32)
    np.testing.assert_allclose(pos, [[0.1, 0.2], [0.34, 0.36]], atol=1e-12)
    np.testing.assert_allclose(vel, [[3.0, 0.0], [3.1, 10.32]], atol=1e-12)


def test_the_pd_commands_the_applied_torque_from_compensated_targets() -> None:
    rng = np.random.default_rng(0)
    q, qd = rng.normal(size=(40, 7)), rng.normal(size=(40, 7))
    torque = rng.uniform(-9.0, 9.0, size=(40, 7))  # inside the 10-Nm saturation
    pos, vel = compensated_target(q, qd, torque, BOX_PUSHING_PD, dt=0.02)
    for k in range(40):
        action = BOX_PUSHING_PD.action(pos[k], vel[k], q[k], qd[k])
        np.testing.assert_allclose(action * BOX_PUSHING_PD.torque_scale, torque[k], atol=1e-9)
    with pytest.raises(ValueError, match=r"must all be \(T, 7\)"):
        compensated_target(q[:, :3], qd[:, :3], torque[:, :3], BOX_PUSHING_PD, dt=0.02)


def _episode(path: Path, i: int) -> tuple[dict, dict]:
    with open_dataset(path) as ds:
        return ds.episode(i, ["obs/joint_pos", "obs/joint_vel", "desired/joint_pos", "desired/joint_vel",
                              "actions", "next_obs/box_pos"])


def test_the_soft_pd_replays_a_demo_from_compensated_targets(push_set: Path) -> None:
    steps, attrs = _episode(push_set, 0)
    env = BoxPushingEnv(**json.loads(attrs["env_kwargs"]))
    env.reset(seed=int(attrs["seed"]))
    pos, vel = compensated_target(steps["obs/joint_pos"], steps["obs/joint_vel"], steps["actions"] * 10.0,
                                  BOX_PUSHING_PD, env.dt)
    for k in range(len(pos)):
        env.step(BOX_PUSHING_PD.action(pos[k], vel[k], env.q, env.qdot))
    np.testing.assert_allclose(env.box_pose[0], steps["next_obs/box_pos"][-1], atol=1e-6)


@pytest.mark.parametrize(("pd", "target", "succeeds"), [(TELEOP_PD, "desired", True),
                                                         (BOX_PUSHING_PD, "desired", False),
                                                         (BOX_PUSHING_PD, "compensated", True)])
def test_a_fitted_demo_succeeds_only_through_the_controller_its_target_is_for(push_set, pd, target,
                                                                             succeeds) -> None:
    steps, attrs = _episode(push_set, 1)
    env = BoxPushingEnv(**json.loads(attrs["env_kwargs"]))
    ro = replay_demo(env, steps, attrs, replay_prodmp(25, 3.0), pd, target)
    assert ro.success is succeeds


@pytest.fixture(scope="module")
def il_run(push_set: Path, tmp_path_factory) -> Path:
    cfg = load_il_config(IL_CONFIG, [f"data.path={push_set}", "train.epochs=2", "train.progress=false"])
    return train(cfg, tmp_path_factory.mktemp("il") / "run")


def _rl_policy_from(run: Path) -> tuple[RLConfig, torch.nn.Module, torch.Tensor]:
    """The box-push RL config, the policy started from the IL run `run` (--init) and the RL ProDMP's scale."""
    cfg = load_rl_config(RL_CONFIG, ["env.episodes=2", "env.eval_episodes=2", "env.workers=1"])
    collector = make_collector(cfg)
    try:
        return cfg, policy_for(cfg, collector, run), collector.mp.param_scale.repeat(collector.num_dof)
    finally:
        collector.close()


def test_the_episodic_il_model_is_the_policy_mean(il_run: Path, push_set: Path, tmp_path: Path) -> None:
    cfg, policy, scale = _rl_policy_from(il_run)
    model, _ = load_model(il_run)
    with open_dataset(push_set) as ds:  # the IL observation keys at t = 0 are the RL context, in its order
        steps, _ = ds.episode(0, ["obs/state", "obs/box_pos", "obs/box_quat", "obs/joint_pos"])
    context = torch.as_tensor(steps["obs/state"][0, cfg.env.context], dtype=torch.float32)
    il_obs = np.concatenate([steps["obs/box_pos"][0], steps["obs/box_quat"][0], steps["obs/joint_pos"][0], [0.0]])
    np.testing.assert_array_equal(context.numpy(), il_obs[:-1].astype(np.float32))
    with torch.no_grad():
        expected = model(torch.as_tensor(il_obs, dtype=torch.float32)[None, None]).mean / scale
        got = policy(context[None]).mean
    torch.testing.assert_close(got.double(), expected.double(), rtol=1e-6, atol=1e-7)


def test_an_init_that_does_not_fit_the_task_is_refused(il_run: Path) -> None:
    for overrides, match in [(["env.context=[14,15,16]"], r"observation size is 14, the task needs 3"),
                             (["mp.relative_goal=true"], r"set mp.relative_goal=false"),
                             (["mp.num_basis=8"], r"mp.num_basis is 25, the task needs 8")]:
        cfg = load_rl_config(RL_CONFIG, ["env.episodes=1", "env.eval_episodes=1", "env.workers=1", *overrides])
        collector = make_collector(cfg)
        try:
            with pytest.raises(ValueError, match=rf"--init .*run: .*{match}"):
                policy_for(cfg, collector, il_run)
        finally:
            collector.close()


def test_zero_iterations_evaluate_and_save_the_initial_policy(tmp_path: Path) -> None:
    run = train_tce(load_rl_config("configs/rl/bandit.yaml", ["train.iterations=0", "train.progress=false"]),
                    tmp_path / "run")
    rows = read_metrics(run)
    assert [r["iteration"] for r in rows] == [0] and rows[0]["eval_success"] is not None
    assert load_checkpoint(run / "checkpoints" / "last.pt")["iteration"] == 0


def test_an_il_policy_with_the_episode_time_feature_is_the_policy_mean(il_run: Path, push_set: Path,
                                                                        tmp_path: Path) -> None:
    """With data.episode_time the IL observations end in two time features (t_b and the stamp), both 0 at the
    episode start: the RL mean must append both (it appended one, so the model refused or misread the context)."""
    from mpil.policies import load as load_policy

    il_cfg = load_il_config("configs/il/box_push_episodic.yaml", [f"data.path={push_set}", "train.epochs=1",
                                                                  "train.progress=false", "data.episode_time=true"])
    run = train(il_cfg, tmp_path / "il_time")
    assert load_policy(run).processor.time_features == ["episode_time", "stamp"]
    cfg, policy, scale = _rl_policy_from(run)
    model, _ = load_model(run)
    with open_dataset(push_set) as ds:
        steps, _ = ds.episode(0, ["obs/state"])
    context = torch.as_tensor(steps["obs/state"][0, cfg.env.context], dtype=torch.float32)
    with torch.no_grad():
        il_obs = torch.cat([context, torch.zeros(2)])  # t_b = 0 and the stamp 0, by hand
        expected = model(il_obs[None, None]).mean / scale
        got = policy(context[None]).mean
    torch.testing.assert_close(got.double(), expected.double(), rtol=1e-6, atol=1e-7)
