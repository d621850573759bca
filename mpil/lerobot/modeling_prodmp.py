"""`ProDMPPolicy`: mpil's policy unit (`mpil.policies.TrajectoryPolicy`: one model, one observation processor)
as a LeRobot `PreTrainedPolicy`, trained by `lerobot-train` and run by `lerobot-eval`.

Training (`forward`): a LeRobot batch holds, per sampled frame b, the stacked input frames b - M + 1 .. b (with
`<key>_is_pad` before the episode start) and the actions a_{b-2} .. a_{b+H-1} (padded past the end with the last
action, as mpil's segments hold the command there). That is mpil's episode segment (`mpil.il.data`): the
observation set from `ObservationProcessor.frames_window`, the target a_{b-1} .. a_{b-1+H} on local times
0, dt, .., H dt, and the boundary state (a_{b-1}, (a_b - a_{b-2}) / 2 dt) at local time 0 (one-sided at b = 1;
at b = 0 the copies of a_0 put it at rest, as mpil's c_{-1} := c_0). The loss is the model's own (pairwise-time NLL).

Closed loop (`select_action`): every n_action_steps frames the policy plans with `TrajectoryPolicy.plan` (in
float64, like mpil's harness) from the state its previous plan reached (the first plan from the measured
start position, at rest) and queues the planned actions of the next frames: LeRobot's action chunk is the
replanned ProDMP segment.
"""

from __future__ import annotations

from collections import deque
from typing import Any

import numpy as np
import torch
from lerobot.policies.pretrained import PreTrainedPolicy
from lerobot.utils.constants import ACTION
from torch import Tensor

from mpil.lerobot.configuration_prodmp import ProDMPConfig
from mpil.models.config import build_model
from mpil.models.models import MPModel
from mpil.mp import BoundaryState
from mpil.policies import ActionSpace, ObservationProcessor, TrajectoryPolicy


class ProDMPPolicy(PreTrainedPolicy):
    """See the module doc; `config` must have its input and output features set (`validate_features`)."""

    config_class = ProDMPConfig
    name = "prodmp"

    def __init__(self, config: ProDMPConfig, **kwargs: Any) -> None:
        super().__init__(config)
        config.validate_features()
        self.config: ProDMPConfig = config
        keys = config.vector_features
        obs_dim = sum(config.input_features[k].shape[0] for k in keys) + 1  # + the time stamp
        processor = ObservationProcessor("vectors", keys, history_steps=config.n_obs_steps, time_features=["stamp"])
        action = ActionSpace("lerobot", dt=1.0 / config.fps, horizon_steps=config.horizon_steps,
                             replan_every=config.n_action_steps)
        model = build_model(config.model, (obs_dim,))
        assert isinstance(model, MPModel)  # ProDMPConfig checks model.type "mp"
        self.model = model
        self.unit = TrajectoryPolicy(self.model, config.model, (obs_dim,), processor, action, task=None,
                                     data_path="", data_fingerprint=None, epoch=0, config={})
        # the model's input and parameter statistics come from the first training batch (`forward`)
        self.register_buffer("normalization_fitted", torch.zeros((), dtype=torch.bool))
        self.reset()

    @property
    def dt(self) -> float:
        return 1.0 / self.config.fps

    def get_optim_params(self) -> Any:
        return self.model.parameters()

    # -- training -------------------------------------------------------------------------------------------
    def segments(self, batch: dict[str, Tensor]) -> tuple[Tensor, Tensor, Tensor, BoundaryState]:
        """mpil's episode segments of a LeRobot batch: obs (B, M, F + 1), mask (B, M), target (B, H + 1, D),
        boundary state (see the module doc)."""
        keys, h = self.config.vector_features, self.config.horizon_steps
        self._check_frames(batch)
        frames = torch.cat([batch[k].reshape(*batch[k].shape[:2], -1) for k in keys], -1).float()
        pad = batch.get(f"{keys[0]}_is_pad", torch.zeros(frames.shape[:2], dtype=torch.bool, device=frames.device))
        obs, mask = self.unit.processor.frames_window(frames, pad, self.dt)
        actions = batch[ACTION].float()
        if actions.shape[1] != h + 2:
            raise ValueError(f"the batch holds {actions.shape[1]} actions per sample; the ProDMP policy needs "
                             f"{h + 2} (action_delta_indices)")
        target = actions[:, 1:]
        # mpil's command velocity: central differences, one-sided at the first frame (b = 1: a_{b-2} is a pad)
        vel = (actions[:, 2] - actions[:, 0]) / (2 * self.dt)
        action_pad = batch.get(f"{ACTION}_is_pad")
        if action_pad is not None:
            first = action_pad[:, 0] & ~action_pad[:, 1]
            one_sided = (-3 * actions[:, 1] + 4 * actions[:, 2] - actions[:, 3]) / (2 * self.dt)
            vel = torch.where(first[:, None], one_sided, vel)
        return obs, mask, target, BoundaryState(target.new_zeros(target.shape[0]), target[:, 0], vel)

    def _check_frames(self, batch: dict[str, Tensor]) -> None:
        """A batch whose frame times disagree with policy.fps is refused (the time stamps would be wrong)."""
        if "timestamp" not in batch or "frame_index" not in batch:
            return
        index = batch["frame_index"].double()
        moved = index > 0
        if moved.any():
            fps = (index[moved] / batch["timestamp"].double()[moved]).median().item()
            if abs(fps - self.config.fps) > 1e-3 * self.config.fps:
                raise ValueError(f"the dataset runs at {fps:.4g} fps, policy.fps is {self.config.fps}")

    def forward(self, batch: dict[str, Tensor]) -> tuple[Tensor, dict]:
        obs, mask, target, state = self.segments(batch)
        times = torch.arange(self.config.horizon_steps + 1, device=target.device, dtype=target.dtype) * self.dt
        if not bool(self.normalization_fitted):
            self.model.fit_normalization(times.double(), target.double(), obs)
            self.normalization_fitted.fill_(True)
        pred = self.model(obs, mask)
        loss = self.model.loss(pred, target, times, state=state).mean()
        return loss, {"nll": float(loss.detach())}

    # -- closed loop ------------------------------------------------------------------------------------------
    def reset(self) -> None:
        """Forget the episode (called by lerobot-eval at every reset): observation history, queued actions."""
        self._history: list[list[dict[str, np.ndarray]]] = []
        self._queue: deque[Tensor] = deque()
        self._state: list[tuple[np.ndarray, np.ndarray]] = []
        self._planner: TrajectoryPolicy | None = None

    @torch.no_grad()
    def predict_action_chunk(self, batch: dict[str, Tensor], **kwargs: Any) -> Tensor:
        """The next n_action_steps actions (B, n, D) of every env, planned from the current observations."""
        n = self.config.n_action_steps
        if not bool(self.normalization_fitted):
            raise ValueError("the ProDMP policy has not been trained (its normalisation is unset)")
        if self._planner is None:
            self._planner = self.unit.in_float64()
        self._observe(batch)
        times = np.arange(n + 1) * self.dt
        chunks = []
        for i, history in enumerate(self._history):
            plan = self._planner.plan(history, *self._state[i], times, mode=self.config.mode)  # type: ignore[arg-type]
            self._state[i] = (plan.pos[-1], plan.vel[-1])  # where the next plan starts
            chunks.append(plan.pos[1:])
        device = batch[self.config.vector_features[0]].device
        return torch.as_tensor(np.stack(chunks), dtype=torch.float32, device=device)

    @torch.no_grad()
    def select_action(self, batch: dict[str, Tensor], **kwargs: Any) -> Tensor:
        """The action (B, D) of this frame: the next one of the current plan, replanning when it is used up."""
        if self._queue:
            self._observe(batch)
        else:
            self._queue.extend(self.predict_action_chunk(batch).transpose(0, 1))
        return self._queue.popleft()

    def _observe(self, batch: dict[str, Tensor]) -> None:
        """Record this frame's observations for the next plan's history (a plan reads the last M); at the
        episode's first frame also the start state, the start feature's first D values at rest."""
        keys = self.config.vector_features
        rows = {k: batch[k].detach().double().cpu().numpy().reshape(batch[k].shape[0], -1) for k in keys}
        if not self._history:
            envs = rows[keys[0]].shape[0]
            self._history = [[] for _ in range(envs)]
            dof = self.config.output_features[ACTION].shape[0]
            start = batch[self.config.start_state_feature].detach().double().cpu().numpy()[:, :dof]
            self._state = [(start[i], np.zeros(dof)) for i in range(envs)]
        for i, history in enumerate(self._history):
            history.append({k: rows[k][i] for k in keys})
            del history[:-self.config.n_obs_steps]
