"""`--policy.type=prodmp`: the configuration of mpil's deep ProDMP as a LeRobot policy.

The network is mpil's own (`mpil.models.config.ModelConfig`, the `model` section of an mpil IL config, under
`--policy.model.*`); its defaults are the box-push model of Table 3.2 (`configs/il/box_push.yaml`). What LeRobot
adds is how its frames become mpil's training segments (`mpil.lerobot.modeling_prodmp`).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

from lerobot.configs import FeatureType, NormalizationMode, PreTrainedConfig
from lerobot.optim import AdamConfig
from lerobot.utils.constants import ACTION

from mpil.models import MPSpec
from mpil.models.config import ModelConfig

VECTOR_FEATURES = (FeatureType.STATE, FeatureType.ENV)
"""The input feature types the policy reads (concatenated in name order, one vector per step)."""


def box_push_model() -> ModelConfig:
    """The model section of `configs/il/box_push.yaml` (Table 3.2); `num_dof` follows the action feature."""
    return ModelConfig(type="mp", encoder="vector",
                       mp=MPSpec(kind="prodmp", num_dof=2, num_basis=25, tau=0.5, alpha=25.0, alpha_phase=2.0,
                                 basis_width=2.0, init="given"),
                       aggregator="bayesian", loss="pairwise_nll", full_cov=True, latent_dim=128,
                       encoder_hidden=[128, 128, 128], mean_hidden=[128, 128, 128], chol_hidden=[256, 256, 256],
                       dropout=0.0, noise_var=1e-8)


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
    model: ModelConfig = field(default_factory=box_push_model)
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
        if self.n_obs_steps < 1 or self.fps < 1:
            raise ValueError(f"policy.n_obs_steps and policy.fps must be >= 1, got {self.n_obs_steps}, {self.fps}")
        if self.mode not in ("mean", "sample"):
            raise ValueError(f"policy.mode must be 'mean' or 'sample', got {self.mode!r}")
        if self.model.type != "mp" or self.model.encoder != "vector" or self.model.mp.init != "given":
            raise ValueError("policy.model: the LeRobot ProDMP is an MP model (type mp) with a vector encoder that "
                             "plans from the given state (mp.init given)")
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
