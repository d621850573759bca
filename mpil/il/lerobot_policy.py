"""LeRobot's Diffusion Policy (Chi et al. 2023) as a closed-loop `Policy`: the "what a user would pick instead"
row of Table 3.2, trained by lerobot's own trainer on the box-push demos exported with `mpil export lerobot`
(docs/guides/lerobot.md has the commands) and run in the same harness, starts and metrics as the ProDMP models.

The export maps the operator's x-y command to the LeRobot `action`, the rod tip position to
`observation.state` and the env observation (joints, box and target pose) to
`observation.environment_state` (`--rename`); frame k holds the observations before step k and the command
of step k. So at step b the policy gets the observations of steps b - n_obs_steps + 1 .. b (the first one
repeated before the start, as lerobot's queues do) and its action chunk (`n_action_steps` commands) is the
commands of steps b, b + 1, ...; the harness replans every n_action_steps steps. Its noise comes from the
rollout's generator, so rollouts are reproducible and independent of the worker count.
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any

import numpy as np
import torch

from mpil.il.closed_loop import Start, check_observed, dataset_task, evaluate_policy, starts
from mpil.policies import History, step_velocity

# LeRobot feature -> the per-step array of the demo set it was exported from (`mpil export lerobot --rename`)
FEATURES = {"observation.state": "obs/ee_pos", "observation.environment_state": "obs/state",
            "observation.ee_vel": "obs/ee_vel"}
EXPORT_RENAME = "operator/command=action,obs/state=observation.environment_state,obs/ee_pos=observation.state"


class DiffusionPolicy:
    """A lerobot Diffusion Policy checkpoint (`.../checkpoints/<step>/pretrained_model`), see the module doc."""

    info: dict[str, Any] | None = None

    def __init__(self, pretrained: Path | str) -> None:
        logging.getLogger("lerobot.utils.import_utils").setLevel(logging.ERROR)
        from lerobot.policies import make_pre_post_processors
        from lerobot.policies.diffusion.modeling_diffusion import DiffusionPolicy as LeRobotDiffusion

        pretrained = Path(pretrained)
        if not (pretrained / "config.json").exists():
            raise ValueError(f"{pretrained}: not a lerobot pretrained_model folder (no config.json)")
        self.policy = LeRobotDiffusion.from_pretrained(str(pretrained)).eval()
        self.config = self.policy.config
        missing = [k for k in self.config.input_features if k not in FEATURES]
        if missing:
            raise ValueError(f"{pretrained}: the policy reads {', '.join(missing)}, which the closed loop does not "
                             f"provide (it provides {', '.join(FEATURES)})")
        self.pre, self.post = make_pre_post_processors(self.config, pretrained_path=str(pretrained))
        self.generator = torch.Generator()

    @property
    def replan_every(self) -> int:
        """Control steps per action chunk (the policy's n_action_steps)."""
        return int(self.config.n_action_steps)

    def reset(self, rng: np.random.Generator) -> None:
        self.generator.manual_seed(int(rng.integers(2**62)))

    @torch.no_grad()
    def plan(self, history: History, init_pos: np.ndarray, init_vel: np.ndarray,
             times: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        b, n, m = len(history) - 1, len(times) - 1, int(self.config.n_obs_steps)
        frames = []
        for row in np.arange(b - m + 1, b + 1).clip(0):
            step = {k: torch.as_tensor(np.ravel(history[row][a]), dtype=torch.float32) for k, a in FEATURES.items()
                    if k in self.config.input_features}
            frames.append(self.pre(step))
        batch: dict[str, Any] = {k: torch.stack([f[k] for f in frames], 1) for k in frames[0]
                                 if k in self.config.input_features}
        action_dim = self.config.output_features["action"].shape[0]
        noise = torch.randn(1, self.config.horizon, action_dim, generator=self.generator)
        chunk = self.post(self.policy.predict_action_chunk(batch, noise=noise))[0].double().numpy()
        rows = np.arange(n).clip(max=len(chunk) - 1)  # a plan longer than the chunk holds its last command
        pos = np.concatenate([init_pos[None], chunk[rows]])
        return pos, step_velocity(pos, init_pos, float(times[1] - times[0]))


def diffusion_policy(pretrained: str) -> DiffusionPolicy:
    """A picklable factory of `DiffusionPolicy` for the harness's workers."""
    return DiffusionPolicy(pretrained)


def evaluate_lerobot(pretrained: Path | str, data: Path | str, out: Path | str | None = None, *,
                     rollouts: int = 100, workers: int = 1, seed: int = 0, progress: bool = True) -> dict[str, Any]:
    """`mpil eval lerobot`: a Diffusion Policy checkpoint in closed loop on the box-push starts of the demo
    set `data` (test split, then fresh seeds, as `mpil eval il`), replanning every n_action_steps, one
    sample per chunk ("sample" mode). Written to `out` (default <pretrained>/../eval) as `evaluate_policy`."""
    import functools

    pretrained = Path(pretrained)
    task = dataset_task(str(data))
    if task != "box_push":
        raise ValueError(f"{data}: the Diffusion Policy row is for box pushing, got {task} demos")
    policy = DiffusionPolicy(pretrained)  # fail here, not in a worker, on a bad checkpoint
    check_observed(task, list(FEATURES.values()), str(pretrained))
    start_list: list[Start] = starts(str(data), rollouts, seed)
    out = pretrained.parent / "eval" if out is None else Path(out)
    return evaluate_policy("lerobot_diffusion", {"sample": functools.partial(diffusion_policy, str(pretrained))},
                           task, start_list, space="xy", replan_every=policy.replan_every, seed=seed,
                           workers=workers, out=out, progress=progress,
                           about={"policy": str(pretrained), "n_obs_steps": policy.config.n_obs_steps,
                                  "horizon": policy.config.horizon,
                                  "params": sum(p.numel() for p in policy.policy.parameters())})
