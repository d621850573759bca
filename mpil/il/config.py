"""Typed IL experiment configs (loaded by `mpil.config.load_config` with `key.sub=value` overrides).

Defaults are the dissertation's digit settings (Sec. 3.5.2, Tables A.1-A.3, reference notes Sec. 2.3 of the
digit dataset) except the learning rate: Adam, lr 1e-3 (Table A.1: 2e-4, which reaches 3.9 px instead of
0.72 px; configs/il/one_digit_table_a1.yaml keeps it), weight decay 5e-5, gradient-norm clip 20, batch 512,
latent 128, ProDMP with 25 bases, tau 3 s, alpha 25, alpha_phase 2, pairwise NLL over 10 random points (45
pairs) per batch.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

from mpil.config import load_config
from mpil.models.config import ModelConfig
from mpil.policies.processor import array_columns


@dataclass
class DataConfig:
    """Which dataset and how observations are formed.

    path: dataset folder (holding dataset.h5).
    Samples layout (digits): observation: the per-sample image array, "images" (one clean image) or
    "noisy_images" (M noisy views). obs_counts: the loss is averaged over the aggregation of the
    first m views for each m here (views shuffled per sample and batch). replan_fractions: per entry of
    obs_counts, the fraction of the motion at which that prediction starts from the ground-truth state
    (three-step writing, Table A.3); empty = all start at t = 0. labels: keep only these digits (empty = all).
    normalization_samples: training trajectories fitted to set the parameter normalisation.
    Episodes layout (robot demos, segments cut at every `segment_stride`-th step; see `mpil.il.data`):
    observation_keys: per-step arrays concatenated into one observation vector (an entry "name[a:b]" takes
    columns a..b-1, as for target); history_steps: observations
    of the last this many steps up to the replanning time, each one observation of the aggregation;
    target: the arrays whose future the model predicts, their columns concatenated; an entry "name[a:b]" takes
    columns a..b-1 of an array (e.g. [desired/joint_pos, "operator/command[3:4]"] for the pick's joints and
    gripper); target_vel: their velocity arrays, one per target entry (empty = finite differences);
    target_start: arrays of the measured coordinates before each step, one per target entry (e.g. obs/q): the first
    segment of an episode starts from their first row at rest instead of the first command (c_{-1} := c_0), i.e.
    from the state an episodic RL ProDMP is conditioned on at the reset (`mpil.rl.rollout`; empty = c_0);
    horizon_steps: predicted steps after the replanning time. episode_time: also give every observation the
    replanning time init_time (s since the episode start) as a feature, in front of its time stamp, so that a model
    predicting "to the end" knows how much of the episode is left.
    A split is read into memory once (the digits: ~120 MB for 14,000 samples with noisy views).
    """

    path: str = "datasets/mnist/data"
    observation: str = "images"
    obs_counts: list[int] = field(default_factory=lambda: [1])
    replan_fractions: list[float] = field(default_factory=list)
    labels: list[int] = field(default_factory=list)
    normalization_samples: int = 2000
    observation_keys: list[str] = field(default_factory=list)
    history_steps: int = 5
    target: list[str] = field(default_factory=lambda: ["operator/command"])
    target_vel: list[str] = field(default_factory=list)
    target_start: list[str] = field(default_factory=list)
    horizon_steps: int = 25
    segment_stride: int = 1
    episode_time: bool = False

    def __post_init__(self) -> None:
        if not self.obs_counts or any(m < 1 for m in self.obs_counts):
            raise ValueError(f"data.obs_counts must be a non-empty list of counts >= 1, got {self.obs_counts}")
        if self.replan_fractions and len(self.replan_fractions) != len(self.obs_counts):
            raise ValueError(f"data.replan_fractions must be empty or match data.obs_counts "
                             f"({len(self.obs_counts)} entries), got {self.replan_fractions}")
        if any(not 0.0 <= f < 1.0 for f in self.replan_fractions):
            raise ValueError(f"data.replan_fractions must lie in [0, 1), got {self.replan_fractions}")
        for name in ("history_steps", "horizon_steps", "segment_stride", "normalization_samples"):
            if getattr(self, name) < 1:
                raise ValueError(f"data.{name} must be >= 1, got {getattr(self, name)}")
        if not self.target:
            raise ValueError("data.target must name at least one array")
        for key in (*self.observation_keys, *self.target, *self.target_vel, *self.target_start):
            array_columns(key)  # raises on a malformed column range
        if self.target_vel and len(self.target_vel) != len(self.target):
            raise ValueError(f"data.target_vel must be empty or name one array per data.target entry "
                             f"({len(self.target)}), got {self.target_vel}")
        if self.target_start and len(self.target_start) != len(self.target):
            raise ValueError(f"data.target_start must be empty or name one array per data.target entry "
                             f"({len(self.target)}), got {self.target_start}")
        if self.observation == "images" and max(self.obs_counts) > 1:
            raise ValueError("data.obs_counts > 1 needs several views per sample: set data.observation to "
                             "'noisy_images'")


@dataclass
class ClosedLoopConfig:
    """How `mpil eval il` runs a robot run in closed loop (Sec. 3.5.3-3.5.4; `mpil.il.closed_loop`).

    space: the command space the target lives in ("xy": rod-tip x-y through IK; "joint": the 7 arm joints, on the
    pick with the env's scripted gripper; "xyz": the TCP's x-y-z through IK, on the pick with the scripted
    gripper; "joint_gripper": 7 joints and the gripper; `mpil.rollout.sim`).
    replan_every: control steps between plans (25 = 0.5 s at 50 Hz; 150 = one plan for a 3 s episode; 1 =
    per-step behaviour cloning). modes: "mean" and/or "sample" execution.
    rollouts: starts evaluated (the test split's demo seeds first, then fresh seeds). seed: of the fresh
    starts and the samples.
    """

    space: Literal["xy", "xyz", "joint", "joint_gripper"] = "xy"
    replan_every: int = 25
    modes: list[Literal["mean", "sample"]] = field(default_factory=lambda: ["mean", "sample"])
    rollouts: int = 100
    seed: int = 0

    def __post_init__(self) -> None:
        if self.replan_every < 1 or self.rollouts < 1:
            raise ValueError(f"closed_loop.replan_every and closed_loop.rollouts must be >= 1, got "
                             f"{self.replan_every}, {self.rollouts}")
        if not self.modes:
            raise ValueError("closed_loop.modes must name 'mean' and/or 'sample'")


@dataclass
class TrainConfig:
    """Optimisation and bookkeeping.

    lr: the peak learning rate. Schedule (`mpil.il.schedule.learning_rate`, per iteration): a linear warmup
    over the first warmup_epochs, then a cosine decay to lr * final_lr_fraction at the end of epoch
    decay_epochs (0: no decay, lr stays constant), the floor after it (so a run extended past decay_epochs
    goes on at the floor rate). threads: torch CPU threads (0 = torch's default, which on a loaded machine
    is slower than 1). select_by: the validation metric that picks the best checkpoint.
    """

    epochs: int = 40
    batch_size: int = 512
    lr: float = 1e-3
    warmup_epochs: float = 0.0
    decay_epochs: int = 0
    final_lr_fraction: float = 0.0
    weight_decay: float = 5e-5
    grad_clip: float = 20.0
    seed: int = 1234
    threads: int = 0
    select_by: Literal["loss", "rmse"] = "loss"
    progress: bool = True

    def __post_init__(self) -> None:
        if self.epochs < 1 or self.batch_size < 1:
            raise ValueError(f"train.epochs and train.batch_size must be >= 1, got {self.epochs}, "
                             f"{self.batch_size}")
        if not 0.0 < self.lr <= 1.0:  # Adam's step is about lr per parameter: above 1 nothing trains
            raise ValueError(f"train.lr must be in (0, 1], got {self.lr}")
        if not self.warmup_epochs >= 0.0 or self.decay_epochs < 0:
            raise ValueError(f"train.warmup_epochs and train.decay_epochs must be >= 0, got {self.warmup_epochs}, "
                             f"{self.decay_epochs}")
        if self.decay_epochs and self.decay_epochs <= self.warmup_epochs:
            raise ValueError(f"train.decay_epochs ({self.decay_epochs}) must exceed train.warmup_epochs "
                             f"({self.warmup_epochs}), or be 0 (no decay)")
        if not 0.0 <= self.final_lr_fraction <= 1.0:
            raise ValueError(f"train.final_lr_fraction must be in [0, 1], got {self.final_lr_fraction}")
        if not self.grad_clip > 0.0:  # a clip <= 0 zeroes or flips every gradient
            raise ValueError(f"train.grad_clip must be > 0 (the largest gradient norm), got {self.grad_clip}")
        if not self.weight_decay >= 0.0:
            raise ValueError(f"train.weight_decay must be >= 0, got {self.weight_decay}")
        if self.threads < 0:
            raise ValueError(f"train.threads must be >= 0 (0: torch's default), got {self.threads}")
        if self.select_by not in ("loss", "rmse"):
            raise ValueError(f"train.select_by must be 'loss' or 'rmse', got {self.select_by!r}")


@dataclass
class ILConfig:
    """One imitation-learning experiment."""

    name: str = "il"
    data: DataConfig = field(default_factory=DataConfig)
    model: ModelConfig = field(default_factory=ModelConfig)
    train: TrainConfig = field(default_factory=TrainConfig)
    closed_loop: ClosedLoopConfig = field(default_factory=ClosedLoopConfig)

    def __post_init__(self) -> None:
        if self.closed_loop.replan_every > self.data.horizon_steps:
            raise ValueError(f"closed_loop.replan_every ({self.closed_loop.replan_every} steps) must not exceed "
                             f"data.horizon_steps ({self.data.horizon_steps}): a plan must cover its segment")


def check_horizon(cfg: ILConfig, episode_steps: int, fps: float, where: str) -> None:
    """ValueError unless data.horizon_steps fits the demos at `where` (their longest episode has `episode_steps`
    control steps at `fps` Hz) and, for an MP model, the time range [0, model.mp.tau] (s) its primitive covers,
    where a segment's local times 0 .. horizon_steps / fps s must lie. Checked before training starts."""
    steps, tau = cfg.data.horizon_steps, cfg.model.mp.tau
    if steps > episode_steps:  # every segment would be mostly the held last command
        raise ValueError(f"data.horizon_steps ({steps}) exceeds the episodes of {where}: at most {episode_steps} "
                         "steps (its longest episode)")
    if cfg.model.type == "mp" and steps / fps > tau * (1 + 1e-9):  # round-off of steps / fps, e.g. 150 / 50
        raise ValueError(f"data.horizon_steps ({steps} steps = {steps / fps:g} s at {fps:g} Hz) exceeds "
                         f"model.mp.tau ({tau:g} s), the time the primitive covers")


def load_il_config(path: Path | str | None = None, overrides: list[str] | tuple[str, ...] = ()) -> ILConfig:
    """An `ILConfig` from a YAML file (or the defaults) with "key.sub=value" overrides."""
    return load_config(ILConfig, path, overrides)
