"""One imitation policy as one saved unit: model + observation processor + action space (+ where it came from).

A `TrajectoryPolicy` holds any `mpil.models` model (ProDMP, ProMP, NN-DMP, CNMP, per-step BC; the ProDMP
settings are in its `ModelConfig`), the `ObservationProcessor` that forms its inputs and the `ActionSpace` it
plans in. `predict(obs, mask)` gives the model's prediction for a set of observations (for an MP model the
Gaussian over the primitive's parameters); `plan(history, init_pos, init_vel, times)` the command trajectory of the next
segment for the closed loop. `save(path)` writes it as one file, `load(path)` reads it back.

The policy file (torch.save of plain types and tensors, read with weights_only=True; written atomically):
    format "mpil.policy", version 1, kind "trajectory"
    model_config (ModelConfig as a dict), obs_shape (one observation's shape), weights (the state dict)
    processor, action_space (the dataclasses as dicts)
    task (the dataset builder, e.g. "box_push"), data {"path": absolute, "fingerprint": the dataset checksum}
    epoch (the training epoch of the weights), config (the resolved training config, provenance)
"""

from __future__ import annotations

import copy
import dataclasses
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal, NamedTuple

import numpy as np
import torch
from torch import Tensor

from mpil.config import config_to_dict, convert
from mpil.envs.control import ARM_ONLY_SPACES, Space
from mpil.models import MPModel, TrajectoryModel
from mpil.mp import BoundaryState
from mpil.models.config import ModelConfig, build_model
from mpil.policies.processor import ObservationProcessor
from mpil.runs import save_checkpoint

FORMAT, VERSION, KIND = "mpil.policy", 1, "trajectory"
POLICY_FILE = "policy.pt"  # the name train-il gives it in a run folder
FIELDS = ("model_config", "obs_shape", "weights", "processor", "action_space", "task", "data", "epoch", "config")
Mode = Literal["mean", "sample"]
History = list[dict[str, np.ndarray]]  # per control step so far: the arrays named as the dataset stores them


def gripper_rule(task: str | None, space: str) -> Literal["none", "planned", "scripted"]:
    """Who commands the gripper: "scripted" (the env's rule, `PickShiftEnv.scripted_grip`) for a pick policy that
    plans the arm only (space "joint" or "xyz"), "planned" when the policy's space includes it, else "none"."""
    if task != "pick":
        return "none"
    return "scripted" if space in ARM_ONLY_SPACES else "planned"


@dataclass(frozen=True)
class ActionSpace:
    """What a policy's plans command.

    space: "image" (digit strokes, px), a command space of `mpil.rollout.sim` ("xy": the rod tip's x-y, m;
    "xyz": the TCP's x-y-z, m; "joint": the 7 arm joints, rad; "joint_gripper": those and the gripper; ...), or
    "lerobot" (a LeRobot dataset's `action` vector, whatever it commands: `mpil.lerobot`).
    gripper: `gripper_rule`.
    dt: the control step (s). horizon_steps: control steps a plan covers after its start. replan_every: control
    steps between plans in closed loop (None: the policy plans once per input, the digits).
    """

    space: Literal["image", "lerobot"] | Space
    dt: float
    horizon_steps: int
    replan_every: int | None = None
    gripper: Literal["none", "planned", "scripted"] = "none"

    def __post_init__(self) -> None:
        if not self.dt > 0 or self.horizon_steps < 1:
            raise ValueError(f"action_space: dt must be > 0 s and horizon_steps >= 1, got {self.dt}, "
                             f"{self.horizon_steps}")
        if self.replan_every is not None and not 1 <= self.replan_every <= self.horizon_steps:
            raise ValueError(f"action_space.replan_every must lie in [1, horizon_steps = {self.horizon_steps}], got "
                             f"{self.replan_every}")


class Plan(NamedTuple):
    """A planned segment: positions and velocities (n + 1, D) at the plan's times; std (H + 1, D) the predicted
    std over the whole horizon (when asked for and the model has a distribution), else None."""

    pos: np.ndarray
    vel: np.ndarray
    std: np.ndarray | None


def step_velocity(pos: np.ndarray, init_pos: np.ndarray, dt: float) -> np.ndarray:
    """Velocities (n + 1, D) of a plan without its own: backward differences of the commands, starting from
    the executed command init_pos, and the first step's difference at the plan's start."""
    steps = np.diff(np.concatenate([init_pos[None], pos[1:]]), axis=0) / dt
    return np.concatenate([steps[:1], steps])


class TrajectoryPolicy:
    """A model with its observation processor and action space (see the module doc).

    Args:
        model: the network (its weights; any `TrajectoryModel`).
        model_config, obs_shape: what rebuilds it (`mpil.models.config.build_model`).
        processor, action: its inputs and outputs.
        task: the dataset builder it was trained on (None if unknown); data_path, data_fingerprint: the
            training dataset (absolute path, checksum; None if unknown); epoch: the training epoch of the
            weights; config: the resolved training config.
    """

    def __init__(self, model: TrajectoryModel, model_config: ModelConfig, obs_shape: tuple[int, ...],
                 processor: ObservationProcessor, action: ActionSpace, *, task: str | None, data_path: str,
                 data_fingerprint: str | None, epoch: int, config: dict[str, Any]) -> None:
        self.model, self.model_config, self.obs_shape = model, model_config, tuple(obs_shape)
        self.processor, self.action = processor, action
        self.task, self.data_path, self.data_fingerprint = task, data_path, data_fingerprint
        self.epoch, self.config = int(epoch), config

    def in_float64(self) -> TrajectoryPolicy:
        """A copy whose model runs in float64 (eval mode), as the closed loop plans."""
        other = copy.copy(self)
        other.model = copy.deepcopy(self.model).double().eval()
        return other

    def check_mode(self, mode: str) -> None:
        """ValueError unless `mode` is "mean" or "sample", and "sample" only for a model with a distribution."""
        if mode not in ("mean", "sample"):
            raise ValueError(f"mode must be 'mean' or 'sample', got {mode!r}")
        if mode == "sample" and not self.model.has_distribution:
            raise ValueError(f"{type(self.model).__name__} has no distribution to sample; use mode 'mean'")

    def predict(self, obs: Tensor, mask: Tensor | None = None) -> Any:
        """The model's prediction for observation sets obs (..., M, *obs_shape) with mask (..., M): for an MP
        model the Gaussian over the primitive's parameters (`ParamGaussian`), else the model's own output."""
        return self.model(obs, mask)

    @torch.no_grad()
    def plan(self, history: History, init_pos: np.ndarray, init_vel: np.ndarray, times: np.ndarray, *,
             mode: Mode = "mean", generator: torch.Generator | None = None, std_samples: int = 0) -> Plan:
        """The command trajectory at `times` (n + 1,) s (times[0] the replanning time) from the observed steps
        `history` (its last entry the current step b) and the command state init_pos, init_vel (D,) (the last
        executed command and its velocity, per s), the boundary state at local time 0.

        Executes the mean or, with mode "sample", one sample of the prediction (drawn from `generator`). Models
        with a linear MP head (ProDMP, ProMP) give analytic velocities, and a ProDMP starts exactly at
        (init_pos, init_vel) (Eqs. 3.16, 3.17); the others take backward differences (`step_velocity`). With
        `std_samples`, also the predicted std over the whole horizon from that many samples (drawn first)."""
        self.check_mode(mode)
        model, dt, dtype = self.model, float(times[1] - times[0]), self.dtype
        b = len(history) - 1
        first = max(b - self.processor.history_steps + 1, 0)  # the window's steps only
        steps = {name: np.stack([h[name] for h in history[first:]]) for name in self.processor.arrays}
        obs, mask = self.processor.window(steps, b, dt, first)
        pred = self.predict(torch.as_tensor(obs, dtype=dtype)[None], torch.from_numpy(mask)[None])
        local = torch.as_tensor(times - times[0], dtype=dtype)
        state = BoundaryState(torch.zeros(1, dtype=dtype), torch.as_tensor(init_pos, dtype=dtype)[None],
                              torch.as_tensor(init_vel, dtype=dtype)[None])
        std = None
        if std_samples and model.has_distribution:
            grid = torch.arange(self.action.horizon_steps + 1, dtype=dtype) * dt
            std = model.sample(pred, grid, std_samples, state=state, generator=generator)[0].std(0).numpy()
        if isinstance(model, MPModel) and model.head.is_linear:
            mp, params, init = model.head.resolve(pred, state)
            theta = params.mean
            if mode == "sample":
                assert params.chol is not None  # check_mode: the model has a distribution
                eps = torch.randn(theta.shape[-1], 1, generator=generator, dtype=theta.dtype)
                theta = theta + (params.chol @ eps)[..., 0]
            traj = mp.trajectory(theta, local, **init)
            return Plan(traj.pos[0].numpy(), traj.vel[0].numpy(), std)
        if mode == "sample":
            pos = model.sample(pred, local, 1, state=state, generator=generator)[0, 0].numpy()
        else:
            pos = model.mean_trajectory(pred, local, state)[0].numpy()
        return Plan(pos, step_velocity(pos, init_pos, dt), std)

    @property
    def dtype(self) -> torch.dtype:
        """The dtype the model computes in."""
        return next(self.model.parameters()).dtype

    def save(self, path: Path | str) -> Path:
        """Write the policy file (see the module doc) to `path`, atomically. Returns the path."""
        path = Path(path)
        payload = {"format": FORMAT, "version": VERSION, "kind": KIND,
                   "model_config": config_to_dict(self.model_config), "obs_shape": list(self.obs_shape),
                   "weights": self.model.state_dict(), "processor": dataclasses.asdict(self.processor),
                   "action_space": dataclasses.asdict(self.action), "task": self.task,
                   "data": {"path": self.data_path, "fingerprint": self.data_fingerprint}, "epoch": self.epoch,
                   "config": self.config}
        save_checkpoint(path, payload)
        return path


def load(path: Path | str) -> TrajectoryPolicy:
    """The policy of a policy file, or of a run folder's policy.pt (model in eval mode, float32 as trained).

    Refuses, in one line naming the file and what is missing: a file that is not a readable policy file (e.g. a
    truncated one, or a training checkpoint), one of another kind or format version, one that lacks a field."""
    path = Path(path)
    if path.is_dir():
        if not (path / POLICY_FILE).is_file():
            raise ValueError(f"{path}: no {POLICY_FILE} (train-il writes one with its best checkpoint; a run trained "
                             "before policy files has none: train it again)")
        path = path / POLICY_FILE
    if not path.is_file():
        raise ValueError(f"{path}: no such policy file")
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as e:  # truncated or foreign files raise anything from EOFError to unpickling errors
        raise ValueError(f"{path}: not a readable policy file ({type(e).__name__}: {str(e).splitlines()[0]})") \
            from None
    if not isinstance(payload, dict) or payload.get("format") != FORMAT:
        raise ValueError(f"{path}: not an mpil policy file (no format tag {FORMAT!r}; a train-il run keeps its "
                         f"policy in RUN/{POLICY_FILE})")
    if payload.get("version") != VERSION:
        raise ValueError(f"{path}: policy file format version {payload.get('version')!r}, this mpil reads version "
                         f"{VERSION}")
    if payload.get("kind") != KIND:
        raise ValueError(f"{path}: a policy of kind {payload.get('kind')!r}; mpil.policies.load reads {KIND!r} "
                         "policies")
    data = payload.get("data")
    missing = [name for name in FIELDS if name not in payload]
    if "data" in payload:
        missing += [f"data.{k}" for k in ("path", "fingerprint") if not isinstance(data, dict) or k not in data]
    if missing:
        raise ValueError(f"{path}: the policy file lacks {', '.join(missing)}")
    assert isinstance(data, dict)  # a mapping with path and fingerprint, checked just above
    try:
        model_config = convert(ModelConfig, payload["model_config"], "model_config")
        processor = convert(ObservationProcessor, payload["processor"], "processor")
        action = convert(ActionSpace, payload["action_space"], "action_space")
        model = build_model(model_config, tuple(payload["obs_shape"]))
        model.load_state_dict(payload["weights"])
    except (ValueError, RuntimeError) as e:  # RuntimeError: weights of another shape
        raise ValueError(f"{path}: {str(e).splitlines()[0]}") from None
    return TrajectoryPolicy(model.eval(), model_config, tuple(payload["obs_shape"]), processor, action,
                            task=payload["task"], data_path=data["path"], data_fingerprint=data["fingerprint"],
                            epoch=payload["epoch"], config=payload["config"])
