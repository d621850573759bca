"""Typed IL experiment configs: YAML -> nested dataclasses, validated, with `key.sub=value` overrides.

Defaults are the dissertation's digit settings (Sec. 3.5.2, Tables A.1-A.3, reference notes Sec. 2.3 of the
digit dataset): Adam, lr 2e-4, weight decay 5e-5, gradient-norm clip 20, batch 512, latent 128, ProDMP with
25 bases, tau 3 s, alpha 25, alpha_phase 2, pairwise NLL over 10 random points (45 pairs) per batch.
"""

from __future__ import annotations

import dataclasses
import types
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import yaml

from mpil.models.heads import MPSpec
from mpil.models.losses import NOISE_VAR


@dataclass
class DataConfig:
    """Which dataset and how observations are formed.

    path: dataset folder (holding dataset.h5). observation: the per-sample image array, "images" (one clean
    image) or "noisy_images" (M noisy views). obs_counts: the loss is averaged over the aggregation of the
    first m views for each m here (views shuffled per sample and batch). replan_fractions: per entry of
    obs_counts, the fraction of the motion at which that prediction starts from the ground-truth state
    (three-step writing, Table A.3); empty = all start at t = 0. labels: keep only these digits (empty = all).
    normalization_samples: training trajectories fitted to set the parameter normalisation.
    A split is read into memory once (the digits: ~120 MB for 14,000 samples with noisy views).
    """

    path: str = "datasets/mnist/data"
    observation: str = "images"
    obs_counts: list[int] = field(default_factory=lambda: [1])
    replan_fractions: list[float] = field(default_factory=list)
    labels: list[int] = field(default_factory=list)
    normalization_samples: int = 2000

    def __post_init__(self) -> None:
        if not self.obs_counts or any(m < 1 for m in self.obs_counts):
            raise ValueError(f"data.obs_counts must be a non-empty list of counts >= 1, got {self.obs_counts}")
        if self.replan_fractions and len(self.replan_fractions) != len(self.obs_counts):
            raise ValueError(f"data.replan_fractions must be empty or match data.obs_counts "
                             f"({len(self.obs_counts)} entries), got {self.replan_fractions}")
        if any(not 0.0 <= f < 1.0 for f in self.replan_fractions):
            raise ValueError(f"data.replan_fractions must lie in [0, 1), got {self.replan_fractions}")
        if self.observation == "images" and max(self.obs_counts) > 1:
            raise ValueError("data.obs_counts > 1 needs several views per sample: set data.observation to "
                             "'noisy_images'")


@dataclass
class ModelConfig:
    """The network and its likelihood.

    type: "mp" (encoder -> aggregator -> decoder -> MP head; ProDMP, ProMP, NN-DMP, ProDMP+MSE) or "cnmp".
    mp: the primitive (`MPSpec`). aggregator: "bayesian" (Eq. 3.21) or "mean". loss: "pairwise_nll",
    "step_nll", "trajectory_nll" or "mse". full_cov: predict the Cholesky factor (False: mean only).
    """

    type: Literal["mp", "cnmp"] = "mp"
    mp: MPSpec = field(default_factory=MPSpec)
    aggregator: Literal["bayesian", "mean"] = "bayesian"
    loss: Literal["pairwise_nll", "step_nll", "trajectory_nll", "mse"] = "pairwise_nll"
    full_cov: bool = True
    latent_dim: int = 128
    encoder_hidden: list[int] = field(default_factory=lambda: [128, 128, 128])
    mean_hidden: list[int] = field(default_factory=lambda: [128, 128, 128])
    chol_hidden: list[int] = field(default_factory=lambda: [256, 256, 256, 256])
    dropout: float = 0.5
    activation: str = "leaky_relu"
    min_std: float = 1e-3
    num_points: int = 10
    noise_var: float = NOISE_VAR

    def __post_init__(self) -> None:
        if self.type not in ("mp", "cnmp"):
            raise ValueError(f"model.type must be 'mp' or 'cnmp', got {self.type!r}")
        if self.aggregator not in ("bayesian", "mean"):
            raise ValueError(f"model.aggregator must be 'bayesian' or 'mean', got {self.aggregator!r}")


@dataclass
class TrainConfig:
    """Optimisation and bookkeeping. threads: torch CPU threads (0 = torch's default). select_by: the
    validation metric that picks the best checkpoint."""

    epochs: int = 40
    batch_size: int = 512
    lr: float = 2e-4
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
        if self.select_by not in ("loss", "rmse"):
            raise ValueError(f"train.select_by must be 'loss' or 'rmse', got {self.select_by!r}")


@dataclass
class ILConfig:
    """One imitation-learning experiment."""

    name: str = "il"
    data: DataConfig = field(default_factory=DataConfig)
    model: ModelConfig = field(default_factory=ModelConfig)
    train: TrainConfig = field(default_factory=TrainConfig)


def _convert(tp: Any, value: Any, where: str) -> Any:
    """`value` checked against / converted to the annotated type `tp`; ValueError naming `where`."""
    origin = typing.get_origin(tp)
    if dataclasses.is_dataclass(tp):
        if isinstance(value, tp):
            return value
        if not isinstance(value, dict):
            raise ValueError(f"{where} must be a mapping, got {value!r}")
        hints = typing.get_type_hints(tp)
        names = {f.name for f in dataclasses.fields(tp)}
        unknown = sorted(set(value) - names)
        if unknown:
            raise ValueError(f"{where}: unknown key(s) {', '.join(unknown)}; known: {', '.join(sorted(names))}")
        return tp(**{k: _convert(hints[k], v, f"{where}.{k}".lstrip(".")) for k, v in value.items()})
    if origin is Literal:
        if value not in typing.get_args(tp):
            raise ValueError(f"{where} must be one of {list(typing.get_args(tp))}, got {value!r}")
        return value
    if origin is list:
        if not isinstance(value, list):
            raise ValueError(f"{where} must be a list, got {value!r}")
        (item,) = typing.get_args(tp)
        return [_convert(item, v, f"{where}[{i}]") for i, v in enumerate(value)]
    if origin in (typing.Union, types.UnionType):
        errors = []
        for option in typing.get_args(tp):
            try:
                return _convert(option, value, where)
            except ValueError as e:
                errors.append(str(e))
        raise ValueError(errors[0])
    if tp is float and isinstance(value, (int, float, str)) and not isinstance(value, bool):
        try:  # YAML 1.1 reads "1e-3" (no dot) as a string
            return float(value)
        except ValueError:
            pass
    if tp is type(None) and value is None:
        return None
    if isinstance(tp, type) and isinstance(value, tp) and not (tp is int and isinstance(value, bool)):
        return value
    raise ValueError(f"{where} must be of type {getattr(tp, '__name__', tp)}, got {value!r}")


def _set(tree: dict, dotted: str, value: Any) -> None:
    *parents, leaf = dotted.split(".")
    for key in parents:
        tree = tree.setdefault(key, {})
        if not isinstance(tree, dict):
            raise ValueError(f"--set {dotted}: {key} is not a section")
    tree[leaf] = value


def load_config(path: Path | str | None = None, overrides: list[str] | tuple[str, ...] = ()) -> ILConfig:
    """Read a YAML config (or the defaults) and apply overrides "key.sub=value" (values parsed as YAML)."""
    tree: dict = {}
    if path is not None:
        tree = yaml.safe_load(Path(path).read_text()) or {}
        if not isinstance(tree, dict):
            raise ValueError(f"{path}: the config must be a YAML mapping")
    for item in overrides:
        key, sep, raw = item.partition("=")
        if not sep or not key:
            raise ValueError(f"--set expects key=value, got {item!r}")
        _set(tree, key.strip(), yaml.safe_load(raw))
    return _convert(ILConfig, tree, "")


def config_to_dict(cfg: ILConfig) -> dict:
    """Plain nested dict of a config (what is saved as the run's resolved config.yaml)."""
    return dataclasses.asdict(cfg)
