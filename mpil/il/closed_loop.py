"""Closed-loop evaluation of robot IL policies in MuJoCo (Sec. 3.5.3-3.5.4, Tables 3.2-3.3, Figs. 3.10-3.11).

One harness for every model: a `Policy` maps what the robot has observed so far and the current command state
to a command trajectory for the next segment; `rollout` executes it through the operator's own path (the
task's IK + the operator's stiff joint PD, `TASK_PD`, `mpil.rollout.sim.execute_plans`), replanning every
`replan_every` control steps from the last executed command (position and velocity) with the latest
observations. A pick policy in the 7-DoF joint space (Sec. 3.5.4) plans the arm only: the gripper follows the
env's scripted rule (`PickShiftEnv.scripted_grip`: closed while the cube is between the fingers or held).
Policies:

* `ModelPolicy`: a `mpil.policies.TrajectoryPolicy` (any `mpil.models` model: ProDMP, ProMP, CNMP, per-step
  BC), executing the mean or one sample of each plan;
* `ReplayPolicy`: a demo's recorded commands (the harness check: it reproduces the demo's stored errors);
* `mpil.il.lerobot_policy.DiffusionPolicy`: LeRobot's Diffusion Policy.

Starts (`starts`): the env seeds of the dataset's test split (box starts no training demo used; or of another
split, `mpil eval il --split`), then fresh seeds. Every rollout draws its samples from a generator seeded by
(seed, rollout index), and runs in a fresh env, so `evaluate` gives identical results for any number of worker
processes.

Per rollout (`rollout`): box pushing: final |x|, |y| errors (mm), |yaw| error (deg), success (box within
5 cm and 0.5 rad), ASA of the executed command (`mpil.metrics.smoothness`, the dataset quality report's
measure; m^2/s^4); picking: success, shift distance (cm), the TCP's final and closest distance to the cube
(cm), the ASA of the arm's command (rad^2/s^4). Both: the
largest position and velocity jump of the command at the replanning instants.
"""

from __future__ import annotations

import functools
import json
import time
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from multiprocessing import get_context
from pathlib import Path
from typing import Any, Protocol, cast

import gymnasium as gym
import numpy as np
import torch
from tqdm import tqdm

from mpil.builders.teleop import PICK_PD, TELEOP_PD
from mpil.data import open_dataset
from mpil.envs.box_pushing import BoxPushingEnv
from mpil.envs.control import SPACE_DOF, Space, frame_quat, frame_state
from mpil.envs.geometry import ROD_DOWN_QUAT
from mpil.envs.pick import PickShiftEnv
from mpil.envs.seeds import eval_seeds
from mpil.il.train import LoadedPolicy, check_trained_data, load_policy
from mpil.io import save_figure, write_atomic, write_json_atomic
from mpil.metrics import smoothness
from mpil.policies import History, Mode, TrajectoryPolicy, array_columns, gripper_rule, step_velocity
from mpil.rollout.sim import execute_plans

TASKS = ("box_push", "pick")
TASK_PD = {"box_push": TELEOP_PD, "pick": PICK_PD}  # the joint PD each task's operator tracked its IK with


# -- starts and observations --------------------------------------------------------------------------------
@dataclass(frozen=True)
class Start:
    """One start of a task: env seed and constructor kwargs; source the split whose demo it starts ("test" by
    default; `demo` its episode index) or "fresh" (a seed no demo used)."""

    seed: int
    env_kwargs: dict[str, Any]
    source: str
    demo: int = -1


def dataset_task(path: str) -> str:
    """The builder of the robot demo set at `path` (ValueError unless box_push or pick)."""
    with open_dataset(path) as ds:
        builder = ds.info.builder
    if builder not in TASKS:
        raise ValueError(f"{path}: closed-loop evaluation needs a box_push or pick demo set, got builder "
                         f"{builder!r}")
    return builder


def starts(path: str, count: int, seed: int = 0, split: str = "test") -> list[Start]:
    """`count` starts of the demo set at `path`: the demo seeds of its `split` first, then fresh starts, block
    `seed` of the evaluation seeds (`mpil.envs.seeds.eval_seeds`), which no demo build's attempt (kept or
    rejected) can have used."""
    with open_dataset(path) as ds:
        attrs = [ds.episode(i, [])[1] for i in range(len(ds))]
        demos = [int(i) for i in ds.split(split)]
    kwargs = json.loads(attrs[demos[0] if demos else 0].get("env_kwargs", "{}"))
    for key in ("width", "height", "camera"):  # rendering settings of the build, not of the task
        kwargs.pop(key, None)
    out = [Start(int(attrs[i]["seed"]), kwargs, split, i) for i in demos[:count]]
    return out + [Start(s, kwargs, "fresh") for s in eval_seeds(count - len(out), seed)]


def make_env(task: str, env_kwargs: dict[str, Any]) -> BoxPushingEnv | PickShiftEnv:
    """The env of `task` ("box_push": the fixed-target box pushing of the demos; "pick": the shifting cube)."""
    if task == "box_push":
        return BoxPushingEnv(**env_kwargs)
    if task == "pick":
        return PickShiftEnv(**env_kwargs)
    raise ValueError(f"task must be one of {TASKS}, got {task!r}")


def observe(env: gym.Env) -> dict[str, np.ndarray]:
    """The per-step arrays the demo builders store for the env's current state (before a step), by name."""
    base = cast(BoxPushingEnv | PickShiftEnv, env.unwrapped)
    ee_pos, ee_vel = frame_state(env)
    out = {"obs/joint_pos": base.q, "obs/joint_vel": base.qdot, "obs/ee_pos": ee_pos, "obs/ee_quat": frame_quat(env),
           "obs/ee_vel": ee_vel, "obs/state": base._obs()}
    if isinstance(base, BoxPushingEnv):
        (box_pos, box_quat), (target_pos, target_quat) = base.box_pose, base.target_pose
        out.update({"obs/box_pos": box_pos, "obs/box_quat": box_quat, "obs/target_pos": target_pos,
                    "obs/target_quat": target_quat})
    else:
        out.update({"obs/object_pos": base.object_pos, "obs/object_quat": base.object_quat})
    return out


def scripted_grip(env: gym.Env) -> float:
    """The pick env's scripted gripper command (`PickShiftEnv.scripted_grip`), for plans of the arm only."""
    return cast(PickShiftEnv, env.unwrapped).scripted_grip()


# -- policies -----------------------------------------------------------------------------------------------
class Policy(Protocol):
    """Observations in, a command trajectory out.

    `plan(history, init_pos, init_vel, times)`: history of observed steps (the last entry is the current step b), the
    current command state init_pos, init_vel (D,) (the last executed command and its velocity, per s), times (n + 1,) s
    (times[0] = init_time); returns the command positions and velocities (n + 1, D) at `times`. `reset(rng)` is
    called before each rollout with its own generator. `info` holds what the last plan reports (e.g. the
    predicted std for Fig. 3.11b), or None.
    """

    info: dict[str, Any] | None

    def reset(self, rng: np.random.Generator) -> None: ...

    def plan(self, history: History, init_pos: np.ndarray, init_vel: np.ndarray,
             times: np.ndarray) -> tuple[np.ndarray, np.ndarray]: ...


class ReplayPolicy:
    """A demo's recorded commands, positions (T, D) and velocities (T, D) (None: backward differences):
    plan at step b returns the commands of steps b..b+n-1 (held after the end)."""

    info: dict[str, Any] | None = None

    def __init__(self, pos: np.ndarray, vel: np.ndarray | None = None) -> None:
        self.pos, self.vel = np.asarray(pos, float), None if vel is None else np.asarray(vel, float)

    def reset(self, rng: np.random.Generator) -> None:
        pass

    def plan(self, history: History, init_pos: np.ndarray, init_vel: np.ndarray,
             times: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        b, n = len(history) - 1, len(times) - 1
        rows = np.arange(b, b + n).clip(max=len(self.pos) - 1)
        pos = np.concatenate([init_pos[None], self.pos[rows]])
        if self.vel is None:
            return pos, step_velocity(pos, init_pos, float(times[1] - times[0]))
        return pos, np.concatenate([init_vel[None], self.vel[rows]])


class ModelPolicy:
    """A `mpil.policies.TrajectoryPolicy` in the harness, in float64: executes the mean or one sample of each
    plan (`TrajectoryPolicy.plan`), drawn from the rollout's generator. `info["std"]` (H + 1, D): the predicted
    std of the trajectory over the whole horizon (from `std_samples` samples), for distribution models."""

    def __init__(self, policy: TrajectoryPolicy, mode: Mode = "mean", std_samples: int = 0) -> None:
        policy.check_mode(mode)
        self.policy, self.mode, self.std_samples = policy.in_float64(), mode, int(std_samples)
        self.info: dict[str, Any] | None = None
        self.generator = torch.Generator()

    def reset(self, rng: np.random.Generator) -> None:
        self.generator.manual_seed(int(rng.integers(2**62)))

    def plan(self, history: History, init_pos: np.ndarray, init_vel: np.ndarray,
             times: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        plan = self.policy.plan(history, init_pos, init_vel, times, mode=self.mode, generator=self.generator,
                                std_samples=self.std_samples)
        if plan.std is not None:
            self.info = {"std": plan.std}
        return plan.pos, plan.vel


# -- one rollout and many -----------------------------------------------------------------------------------
def rollout(policy: Policy, task: str, start: Start, *, space: Space, replan_every: int | None, seed: int,
            index: int, keep: bool = False) -> dict[str, Any]:
    """Run `policy` from `start` in closed loop (see the module doc); the metrics of the rollout.

    The policy's generator is seeded by (seed, index). With `keep`, also the executed command "command"
    (T, D), the plan steps, each plan's `policy.info` ("plans") and what the policy observed ("observed":
    name -> (T, ...) arrays, as the dataset stores them).
    """
    env = make_env(task, start.env_kwargs)
    history: History = []
    plans: list[dict[str, Any]] = []
    policy.reset(np.random.default_rng(np.random.SeedSequence([seed, index])))

    def plan(step: int, _obs: np.ndarray, init_pos: np.ndarray, init_vel: np.ndarray,
             times: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        out = policy.plan(history, np.asarray(init_pos, float), np.asarray(init_vel, float), times)
        if keep:
            plans.append({"step": step, **(policy.info or {})})
        return out

    obs, _ = env.reset(seed=start.seed)
    ro = execute_plans(env, plan, obs=obs, space=space, pd=TASK_PD[task], replan_every=replan_every,
                       orientation=ROD_DOWN_QUAT, observe=lambda e: history.append(observe(e)),
                       gripper=scripted_grip if gripper_rule(task, space) == "scripted" else None)
    base, info = cast(BoxPushingEnv | PickShiftEnv, env.unwrapped), ro.infos[-1]
    env.close()
    assert ro.plan_start_pos is not None and ro.plan_start_vel is not None  # execute_plans records them
    prev = np.asarray(ro.plan_steps[1:], dtype=int) - 1
    pos_jumps = np.linalg.norm(ro.plan_start_pos[1:] - ro.desired_pos[prev], axis=-1)
    vel_jumps = np.linalg.norm(ro.plan_start_vel[1:] - ro.desired_vel[prev], axis=-1)
    command = ro.desired_pos if space == "xy" else ro.desired_pos[:, :7]
    result: dict[str, Any] = {
        "index": index, "seed": start.seed, "source": start.source, "demo": start.demo, "success": ro.success,
        # a failed simulation ends the episode (the env's flag): counted apart from the policy's own failures
        "simulation_failed": bool(info.get("simulation_failed", False)),
        "asa": smoothness(command, base.dt)[0],
        "max_pos_jump": float(pos_jumps.max(initial=0.0)), "max_vel_jump": float(vel_jumps.max(initial=0.0))}
    if task == "box_push":
        result.update(x_mm=1e3 * info["box_goal_x_err"], y_mm=1e3 * info["box_goal_y_err"],
                      yaw_deg=float(np.rad2deg(info["box_goal_yaw_err"])))
    else:
        assert isinstance(base, PickShiftEnv)
        dist = np.array([i["tcp_object_dist"] for i in ro.infos])
        result.update(shift_cm=100 * float(np.linalg.norm(base.shift)), shift_time_s=float(base.shift_time),
                      final_dist_cm=100 * float(dist[-1]), closest_cm=100 * float(dist.min()))
    if keep:
        result.update(command=ro.desired_pos, plan_steps=list(ro.plan_steps), plans=plans, dt=base.dt,
                      observed={k: np.stack([h[k] for h in history]) for k in history[0]})
    return result


PolicyFactory = Callable[[], Policy]
_worker_policy: Policy | None = None


def _init_worker(factory: PolicyFactory) -> None:
    global _worker_policy
    torch.set_num_threads(1)
    _worker_policy = factory()


Job = tuple[str, Start, dict[str, Any]]  # rollout's task, start and keyword arguments


def _run_one(args: Job) -> dict[str, Any]:
    assert _worker_policy is not None
    return rollout(_worker_policy, *args[:2], **args[2])


def evaluate(factory: PolicyFactory, task: str, start_list: Sequence[Start], *, space: Space,
             replan_every: int | None,
             seed: int = 0, workers: int = 1, keep: int = 0, progress: bool = True,
             desc: str = "rollouts") -> list[dict[str, Any]]:
    """The `rollout` results for every start, in order, from `workers` spawned processes (each builds its
    policy once with `factory`, a picklable callable); the first `keep` rollouts keep their arrays.
    Identical for any `workers` (torch runs single-threaded in every process)."""
    if workers < 1:
        raise ValueError(f"workers must be >= 1, got {workers}")
    if space not in SPACE_DOF:
        raise ValueError(f"space must be one of {tuple(SPACE_DOF)}, got {space!r}")
    jobs: list[Job] = [(task, s, {"space": space, "replan_every": replan_every, "seed": seed, "index": i,
                                  "keep": i < keep}) for i, s in enumerate(start_list)]
    bar = tqdm(total=len(jobs), desc=desc, unit="rollout", disable=not progress, leave=False)
    results = []
    if workers == 1:
        threads = torch.get_num_threads()
        torch.set_num_threads(1)
        try:
            policy = factory()
            for job in jobs:
                results.append(rollout(policy, *job[:2], **job[2]))
                bar.update(1)
        finally:
            torch.set_num_threads(threads)
    else:
        with ProcessPoolExecutor(workers, mp_context=get_context("spawn"), initializer=_init_worker,
                                 initargs=(factory,)) as pool:
            for result in pool.map(_run_one, jobs):
                results.append(result)
                bar.update(1)
    bar.close()
    return results


def summarize(results: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """Mean and std over rollouts of every numeric metric, the success rate and the number of rollouts whose
    simulation failed (they count as failures in the success rate)."""
    out: dict[str, Any] = {"rollouts": len(results), "success_rate": float(np.mean([r["success"] for r in results])),
                           "simulation_failures": int(sum(r["simulation_failed"] for r in results))}
    for key in ("x_mm", "y_mm", "yaw_deg", "asa", "shift_cm", "final_dist_cm", "closest_cm", "max_pos_jump",
                "max_vel_jump"):
        if key in results[0]:
            values = np.array([r[key] for r in results], dtype=float)
            out[key] = [float(values.mean()), float(values.std())]
    return out


# -- a train-il policy in closed loop (`mpil eval il` on robot runs) ----------------------------------------
def model_policy(run: str, which: str | None, mode: Mode, std_samples: int = 0) -> ModelPolicy:
    """The `ModelPolicy` of a train-il run's checkpoint `which` or of a policy file (`which` None), a picklable
    factory (`mpil.il.train.load_policy`)."""
    return ModelPolicy(load_policy(run, which).policy, mode, std_samples)


ARRAYS = ("command", "plan_steps", "plans", "dt", "observed")  # what `rollout` keeps besides the metrics
KEEP = 3  # rollouts per mode whose commands (and predicted stds) are kept for the figures


def evaluate_run(run: LoadedPolicy | Path | str, out: Path | str | None = None, *, rollouts: int | None = None,
                 workers: int = 1, which: str | None = None, modes: Sequence[Mode] | None = None,
                 progress: bool = True, split: str = "test") -> dict[str, Any]:
    """Closed-loop metrics of a robot policy: a train-il run folder (its checkpoint `which`, default best), a
    policy file, or one loaded (`mpil.il.train.load_policy`). Its action space gives the command space and
    the replanning (a run's from its config.yaml's closed_loop section, a file's as trained); the config's
    closed_loop section the modes, rollouts and seed. Starts: those of the dataset's `split` (then fresh
    ones); written to `out` (default RUN/eval, or FILE_eval beside a policy file) by `evaluate_policy`.
    Refused unless the dataset is the one the policy was trained on. Returns the metrics."""
    loaded = run if isinstance(run, LoadedPolicy) else load_policy(run, which)
    cfg, policy, name = loaded.cfg, loaded.policy, loaded.name
    task = dataset_task(cfg.data.path)
    if policy.task is not None and policy.task != task:
        raise ValueError(f"{name} is a checkpoint of the {policy.task} task, but its data.path {cfg.data.path} holds "
                         f"{task} demos")
    check_trained_data(loaded)
    loop, action, num_dof = cfg.closed_loop, policy.action, policy.model.num_dof
    if num_dof != SPACE_DOF[action.space]:
        raise ValueError(f"{name}: the model predicts {num_dof} DoF, but closed_loop.space {action.space!r} "
                         f"commands {SPACE_DOF[action.space]} (a checkpoint of another task?)")
    assert action.space not in ("image", "lerobot")  # SPACE_DOF has only the command spaces
    check_observed(task, policy.processor.keys, name)
    std = 64 if task == "pick" and policy.model.has_distribution else 0
    factories: dict[str, PolicyFactory] = {mode: functools.partial(ModelPolicy, policy, mode, std)
                                           for mode in (loop.modes if modes is None else modes)}
    start_list = starts(cfg.data.path, loop.rollouts if rollouts is None else rollouts, loop.seed, split)
    return evaluate_policy(cfg.name, factories, task, start_list, space=action.space,
                           replan_every=action.replan_every, seed=loop.seed, workers=workers,
                           out=loaded.out if out is None else Path(out), progress=progress, about=loaded.about,
                           split=split)


def check_observed(task: str, keys: Sequence[str], what: str) -> None:
    """ValueError unless the closed loop observes every array of `keys` on `task`."""
    known = set(observe(make_env(task, {})))
    missing = [k for k in keys if array_columns(k)[0] not in known]
    if missing:
        raise ValueError(f"{what}: the closed loop does not observe {', '.join(missing)} on {task} "
                         f"(it observes {', '.join(sorted(known))})")


def evaluate_policy(name: str, factories: dict[str, PolicyFactory], task: str, start_list: Sequence[Start], *,
                    space: Space, replan_every: int | None, seed: int, workers: int, out: Path, progress: bool = True,
                    about: dict[str, Any] | None = None, split: str = "test") -> dict[str, Any]:
    """`evaluate` each mode's policy (mode -> factory) on `start_list` (demo starts of `split`, then fresh
    ones) and write to `out`: closed_loop.json
    (per mode the `summarize` of its rollouts and its wall time, with `about` and the settings),
    rollouts.jsonl (one line per rollout), kept_<mode>.npz (the executed commands of the first KEEP
    rollouts, for `plot_commands`; for pick with the predicted stds of every plan) and commands.png
    (the executed commands with the replanning instants). Returns the metrics."""
    metrics: dict[str, Any] = {"name": name, **(about or {}), "task": task, "space": space,
                               "replan_every": replan_every, "split": split,
                               "starts": {split: sum(s.source == split for s in start_list),
                                          "fresh": sum(s.source == "fresh" for s in start_list)},
                               "workers": workers, "modes": {}}
    lines = []
    out.mkdir(parents=True, exist_ok=True)
    for mode, factory in factories.items():
        clock = time.perf_counter()
        results = evaluate(factory, task, start_list, space=space, replan_every=replan_every, seed=seed,
                           workers=workers, keep=KEEP, progress=progress, desc=f"{name} {mode}")
        metrics["modes"][mode] = {**summarize(results), "wall_s": time.perf_counter() - clock}
        kept = [r for r in results if "command" in r]
        arrays = {"command": np.stack([r["command"] for r in kept]),
                  "plan_steps": np.array([r["plan_steps"] for r in kept]), "dt": kept[0]["dt"]}
        if kept[0]["plans"] and "std" in kept[0]["plans"][0]:
            arrays["std"] = np.stack([np.stack([p["std"] for p in r["plans"]]) for r in kept])
            arrays["shift_time"] = np.array([r.get("shift_time_s", np.nan) for r in kept])
        np.savez(out / f"kept_{mode}.npz", **arrays)
        lines += [json.dumps({"mode": mode, **{k: v for k, v in r.items() if k not in ARRAYS}}) for r in results]
    write_json_atomic(out / "closed_loop.json", metrics)
    write_atomic(out / "rollouts.jsonl", lambda f: f.write(("\n".join(lines) + "\n").encode()))
    first_mode = next(iter(factories))
    plot_commands({name: out}, out / "commands.png", mode=first_mode)
    kept_file = out / f"kept_{first_mode}.npz"
    if task == "pick" and "std" in np.load(kept_file):
        plot_pick_std(kept_file, out / "pick_std.png", space=space)
    return metrics


def describe_source(metrics: dict[str, Any]) -> str:
    """What an evaluation's metrics evaluated: "RUN (best checkpoint, epoch N)", "FILE (policy file, epoch N)",
    or the policy's or evaluation's name."""
    if "run" in metrics:
        return f"{metrics['run']} ({metrics['checkpoint']} checkpoint, epoch {metrics['epoch']})"
    if "epoch" in metrics:
        return f"{metrics['policy']} (policy file, epoch {metrics['epoch']})"
    return metrics.get("policy", metrics.get("name", ""))


def format_closed_loop(metrics: dict[str, Any]) -> str:
    """`evaluate_run`'s metrics as a table (Table 3.2 or 3.3 layout), one row per mode."""
    box = metrics["task"] == "box_push"
    cols = ([("x_mm", "x mm"), ("y_mm", "y mm"), ("yaw_deg", "yaw deg"), ("asa", "ASA")] if box
            else [("shift_cm", "shift cm"), ("final_dist_cm", "final TCP-cube cm"), ("asa", "ASA")])
    source = describe_source(metrics)
    split = metrics.get("split", "test")  # files written before the split was recorded: the test split
    lines = [f"{source}: {metrics['task']}, "
             f"replanning every {metrics['replan_every']} steps, {metrics['starts'][split]} {split}-split and "
             f"{metrics['starts']['fresh']} fresh starts",
             f"{'mode':<7}" + "".join(f"{title:>18}" for _, title in cols) + f"{'success':>9}{'jump mm':>9}"
             + f"{'sim fail':>9}{'wall s':>8}"]
    for mode, row in metrics["modes"].items():
        cells = "".join(f"{row[k][0]:>10.3g} +- {row[k][1]:<4.2g}" for k, _ in cols)
        lines.append(f"{mode:<7}{cells}{100 * row['success_rate']:>8.0f}%{1e3 * row['max_pos_jump'][0]:>9.3g}"
                     f"{row.get('simulation_failures', '-'):>9}{row['wall_s']:>8.0f}")
    return "\n".join(lines)


def plot_commands(evals: dict[str, Path], out: Path | str, *, mode: str = "mean", rollout: int = 0) -> Path:
    """Fig. 3.10: the executed y command (box pushing; the first joint for picking) over time of one rollout
    (the same start for every run), with its replanning instants, one panel per run (label -> eval folder)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(evals), figsize=(4.2 * len(evals), 3.0), squeeze=False, sharey=True)
    for ax, (label, folder) in zip(axes[0], evals.items()):
        kept = np.load(Path(folder) / f"kept_{mode}.npz")
        command, plan_steps, dt = kept["command"][rollout], kept["plan_steps"][rollout], float(kept["dt"])
        column = 1 if command.shape[1] == 2 else 0
        t = np.arange(1, len(command) + 1) * dt
        ax.plot(t, 1e3 * command[:, column] if column else command[:, column], color="tab:blue", lw=1.4)
        for k in plan_steps[1:]:
            ax.axvline(k * dt, color="0.75", lw=0.8, ls="--")
        ax.set_title(label, fontsize=9)
        ax.set_xlabel("time (s)")
    axes[0, 0].set_ylabel("executed y command (mm)" if column else "executed joint 1 command (rad)")
    fig.suptitle(f"executed command, {mode} execution; dashed: replanning instants", fontsize=9)
    fig.tight_layout()
    return save_figure(fig, out)


def plot_pick_std(kept: Path | str, out: Path | str, rollout: int = 0, space: Space = "joint") -> Path:
    """Fig. 3.11b: the predicted std of each replanned distribution over time (mean over the arm's joints, rad,
    or in space "xyz" over the TCP's x, y, z, m), plans before the cube's shift in orange, after it in blue."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    data = np.load(kept)
    std, steps, dt = data["std"][rollout], data["plan_steps"][rollout], float(data["dt"])
    shift, end = float(data["shift_time"][rollout]), len(data["command"][rollout])
    fig, ax = plt.subplots(figsize=(5.5, 3.2))
    labelled = set()
    for plan_std, step in zip(std, steps):
        plan_std = plan_std[:end - step + 1]  # up to the episode's end
        t = (step + np.arange(len(plan_std))) * dt
        after = step * dt > shift
        label = "plans after the shift" if after else "plans before the shift"
        ax.plot(t, plan_std[:, :7].mean(-1), color="tab:blue" if after else "tab:orange", lw=1.4,
                label=None if label in labelled else label)
        labelled.add(label)
    ax.axvline(shift, color="k", ls=":", lw=1, label=f"shift at {shift:.2f} s")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("predicted std, mean over x, y, z (m)" if space == "xyz" else "predicted std, mean over joints (rad)")
    ax.legend(fontsize=7)
    fig.tight_layout()
    return save_figure(fig, out)
