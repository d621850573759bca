"""`mpil bench replay`: box-push demos replayed open loop through each joint PD, raw and as fitted ProDMPs.

The measurement behind the IL -> RL controller choice (docs/rl.md, "Imitation -> RL"): for each case, the
success rate over the demos of a set and the mean final box errors. Cases: the demo's desired joints tracked
directly (`replay_desired`), and ProDMPs of `num_basis` per joint fitted to the "desired" or "compensated"
target (`mpil.rollout.replay`), each through the operator's stiff `TELEOP_PD` and the reference's soft
`BOX_PUSHING_PD`.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from mpil.builders.teleop import TELEOP_PD
from mpil.data import open_dataset
from mpil.envs.box_pushing import BoxPushingEnv
from mpil.envs.control import BOX_PUSHING_PD, JointPD
from mpil.io import write_json_atomic
from mpil.mp import ProDMP
from mpil.rollout.replay import Target, replay_demo, replay_desired

PDS: dict[str, JointPD] = {"teleop": TELEOP_PD, "box_pushing": BOX_PUSHING_PD}
CASES: tuple[tuple[str, Target | None, int], ...] = (
    ("teleop", None, 0), ("box_pushing", None, 0),
    ("teleop", "desired", 25), ("teleop", "desired", 8), ("box_pushing", "desired", 25),
    ("box_pushing", "compensated", 25), ("box_pushing", "compensated", 8), ("teleop", "compensated", 25))
"""(pd, target, bases): target None replays the stored desired joints without a ProDMP."""


def replay_prodmp(num_basis: int, duration: float) -> ProDMP:
    """The joint ProDMP of the replay (and of the IL -> RL configs): tau = the episode, alpha 25, alpha_x 2,
    basis width 2 (`mpil.models.MPSpec`'s defaults, which the IL trainer uses)."""
    return ProDMP(7, num_basis, tau=duration, alpha=25.0, alpha_phase=2.0, basis_width=2.0, duration=duration)


def run_replay_benchmark(data: Path | str, out: Path | str, *, demos: int = 30) -> dict:
    """Replay the first `demos` episodes of the box-push set `data` in every case; writes and returns
    {case: {"success": k / n, "successes": k, "demos": n, "final_pos_cm": mean, "final_rot_deg": mean}}."""
    results: dict[str, dict[str, float]] = {}
    with open_dataset(data) as ds:
        count = min(demos, len(ds))
        episodes = [ds.episode(i, ["obs/joint_pos", "obs/joint_vel", "desired/joint_pos", "desired/joint_vel",
                                   "actions"]) for i in range(count)]
    envs: dict[str, BoxPushingEnv] = {}  # one per recording setting (all demos of a set share one)
    for pd_name, target, bases in CASES:
        finals = []
        for steps, attrs in episodes:
            env = envs.setdefault(attrs["env_kwargs"], BoxPushingEnv(**json.loads(attrs["env_kwargs"])))
            if target is None:
                finals.append(replay_desired(env, steps, attrs, PDS[pd_name]))
            else:
                mp = replay_prodmp(bases, env.episode_steps * env.dt)
                finals.append(replay_demo(env, steps, attrs, mp, PDS[pd_name], target).infos[-1])
        name = f"{pd_name} {'raw desired' if target is None else f'{target} ProDMP {bases} bases'}"
        ok = [bool(i.get("is_success", False)) for i in finals]
        results[name] = {"success": float(np.mean(ok)), "successes": int(sum(ok)), "demos": count,
                         "final_pos_cm": float(np.mean([i["box_goal_pos_dist"] for i in finals]) * 100),
                         "final_rot_deg": float(np.degrees(np.mean([i["box_goal_rot_dist"] for i in finals])))}
    write_json_atomic(Path(out), results)
    return results


def format_results(results: dict) -> str:
    """One line per case."""
    return "\n".join(f"{name:>40}  {r['successes']:>3}/{r['demos']}  final {r['final_pos_cm']:.1f} cm, "
                     f"{r['final_rot_deg']:.1f} deg" for name, r in results.items())
