"""`--policy.type=prodmp`: the configuration of mpil's deep ProDMP as a LeRobot policy.

The network is mpil's own (`mpil.models.config.ModelConfig`, the `model` section of an mpil IL config, under
`--policy.model.*`); its defaults are the box-push model of Table 3.2 (`configs/il/box_push.yaml`,
`BoxPushModel`). What LeRobot
adds is how its frames become mpil's training segments (`mpil.lerobot.modeling_prodmp`).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Literal

from lerobot.configs import FeatureType, NormalizationMode, PreTrainedConfig
from lerobot.optim import AdamConfig
from lerobot.utils.constants import ACTION

from mpil.models import MPSpec
from mpil.models.config import ModelConfig

VECTOR_FEATURES = (FeatureType.STATE, FeatureType.ENV)
"""The input feature types the policy reads (concatenated in name order, one vector per step)."""


# draccus builds a section given in part (--policy.model.latent_dim=64) from its class's defaults, so the
# box-push defaults of configs/il/box_push.yaml (Table 3.2) are those of two subclasses that change nothing else
@dataclass(frozen=True)
class BoxPushMP(MPSpec):
    """`MPSpec` with the box-push ProDMP's defaults (0.5 s, from the given state); num_dof follows the action."""

    tau: float = 0.5
    init: Literal["predicted", "given"] = "given"


@dataclass
class BoxPushModel(ModelConfig):
    """`ModelConfig` with the box-push model's defaults (vector encoder, 3 x 256 Cholesky MLP, no dropout)."""

    encoder: Literal["image", "vector"] = "vector"
    mp: BoxPushMP = field(default_factory=BoxPushMP)
    chol_hidden: list[int] = field(default_factory=lambda: [256, 256, 256])
    dropout: float = 0.0
    noise_var: float = 1e-8  # (m^2): 0.1 mm, trajectories in metres


@PreTrainedConfig.register_subclass("prodmp")
@dataclass
class ProDMPConfig(PreTrainedConfig):
    """mpil's deep ProDMP (encoder, Bayesian aggregation, Gaussian decoders, ProDMP layer; pairwise-time NLL).

    At a frame b the policy sees the state/environment vectors of frames b - n_obs_steps + 1 .. b, each with its
    time stamp (s, <= 0), and predicts the actions of frames b .. b + horizon_steps - 1 as a ProDMP starting
    from the previous action a_{b-1} and its velocity (central difference, per s); in closed loop it replans
    every n_action_steps frames from the state its last plan reached.

    fps: the dataset's frames per second (mpil's tasks: 50); a training batch whose time stamps disagree is
        refused. start_state_feature: the input whose first D values are the measured position in the action's
        space at the episode start (the first plan starts there, at rest). mode: "mean" or "sample" execution.
    model: mpil's model section; model.mp.num_dof is set to the action's size.
    optimizer_*: Adam (mpil's train-il defaults: lr 1e-3, weight decay 5e-5, gradient norm clipped at 20).
    Inputs and outputs are not normalised by LeRobot's processors: the model standardises its inputs and its
    ProDMP parameters with statistics of the first training batch, as mpil's trainer does with a subset.
    """

    n_obs_steps: int = 5
    horizon_steps: int = 25
    n_action_steps: int = 25
    fps: int = 50
    start_state_feature: str = "observation.state"
    mode: str = "mean"
    model: BoxPushModel = field(default_factory=BoxPushModel)
    normalization_mapping: dict[str, NormalizationMode] = field(default_factory=lambda: {
        "STATE": NormalizationMode.IDENTITY, "ENV": NormalizationMode.IDENTITY,
        "ACTION": NormalizationMode.IDENTITY})
    optimizer_lr: float = 1e-3
    optimizer_weight_decay: float = 5e-5
    optimizer_grad_clip_norm: float = 20.0

    def __post_init__(self) -> None:
        super().__post_init__()
        if not 1 <= self.n_action_steps <= self.horizon_steps:
            raise ValueError(f"policy.n_action_steps must lie in [1, horizon_steps = {self.horizon_steps}], got "
                             f"{self.n_action_steps}")
        if self.horizon_steps < 2:  # the first segment's one-sided boundary velocity reads a_{b+1}
            raise ValueError(f"policy.horizon_steps must be >= 2, got {self.horizon_steps}")
        if self.n_obs_steps < 1 or self.fps < 1:
            raise ValueError(f"policy.n_obs_steps and policy.fps must be >= 1, got {self.n_obs_steps}, {self.fps}")
        if self.mode not in ("mean", "sample"):
            raise ValueError(f"policy.mode must be 'mean' or 'sample', got {self.mode!r}")
        if self.model.type != "mp" or self.model.encoder != "vector" or self.model.mp.init != "given":
            raise ValueError("policy.model: the LeRobot ProDMP is an MP model (type mp) with a vector encoder that "
                             "plans from the given state (mp.init given)")
        if self.model.loss == "pairwise_nll" and self.horizon_steps + 1 < self.model.num_points:
            raise ValueError(f"policy.model.num_points ({self.model.num_points}) time points are drawn from the "
                             f"horizon_steps + 1 = {self.horizon_steps + 1} of a segment: lower it or raise "
                             "policy.horizon_steps")
        if self.horizon_steps / self.fps > self.model.mp.tau + 1e-9:
            raise ValueError(f"policy.horizon_steps ({self.horizon_steps} frames at {self.fps} fps) must fit "
                             f"policy.model.mp.tau ({self.model.mp.tau} s)")

    @property
    def vector_features(self) -> list[str]:
        """The inputs read, in the order their values are concatenated."""
        return sorted(k for k, f in self.input_features.items() if f.type in VECTOR_FEATURES)

    def validate_features(self) -> None:
        if ACTION not in self.output_features:
            raise ValueError(f"the ProDMP policy predicts '{ACTION}'; the dataset's outputs are "
                             f"{sorted(self.output_features)}")
        present = sorted(self.input_features)
        if not self.vector_features:
            raise ValueError(f"the ProDMP policy reads state or environment-state features; the dataset has "
                             f"{present}")
        dof = self.output_features[ACTION].shape[0]
        start = self.input_features.get(self.start_state_feature)
        if start is None or start.shape[0] < dof:
            raise ValueError(f"policy.start_state_feature {self.start_state_feature!r} must be an input with at "
                             f"least {dof} values (the action's size); the inputs are {present}")
        if self.model.mp.num_dof != dof:
            self.model = replace(self.model, mp=replace(self.model.mp, num_dof=dof))

    @property
    def observation_delta_indices(self) -> list[int]:
        return list(range(1 - self.n_obs_steps, 1))

    @property
    def action_delta_indices(self) -> list[int]:
        # a_{b-2}, a_{b-1} for the boundary state at local time 0, then the horizon a_b .. a_{b+H-1}
        return list(range(-2, self.horizon_steps))

    @property
    def reward_delta_indices(self) -> None:
        return None

    def get_optimizer_preset(self) -> AdamConfig:
        return AdamConfig(lr=self.optimizer_lr, weight_decay=self.optimizer_weight_decay,
                          grad_clip_norm=self.optimizer_grad_clip_norm)

    def get_scheduler_preset(self) -> None:
        return None
