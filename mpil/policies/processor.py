"""What a policy observes: `ObservationProcessor` turns the per-step arrays of an episode, as the dataset stores
them or as the closed loop observes them, into the set of observations a model reads.

Vector observations (the robot demos, Sec. 3.5.3-3.5.4): at a replanning step b (init_time = b dt) the set holds the
observation vectors of the last M = history_steps steps b - M + 1 .. b (the arrays `keys`, their columns
concatenated), each followed by its time features, one observation each for the Bayesian aggregation (Eq. 3.21),
with a mask that is False for steps before the episode start. Training (`mpil.il.data`) and the closed loop
(`TrajectoryPolicy.plan`) build the set with the one function `ObservationProcessor.window`.

Image observations (the digits, Sec. 3.5.2): the set is the M views of one sample as the dataset stores them.

Input normalisation (the vector encoder's per-feature loc and scale, fitted to the training observations) is part
of the model's weights (`mpil.models.VectorEncoder`), so it travels with them.
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
import torch
from torch import Tensor

# the time features that may follow each observation vector, in this order (s)
TIME_FEATURES = (["stamp"], ["episode_time", "stamp"])


def array_columns(key: str) -> tuple[str, slice]:
    """"name" -> (name, all columns); "name[a:b]" -> (name, slice(a, b)) (ValueError if malformed)."""
    match = re.fullmatch(r"([^\[\]]+)(?:\[(\d*):(\d*)\])?", key)
    if match is None:
        raise ValueError(f"data: {key!r} is neither an array name nor 'name[a:b]' (a column range)")
    name, a, b = match.groups()
    return name, slice(int(a) if a else None, int(b) if b else None)


def concat_columns(steps: Mapping[str, np.ndarray], keys: list[str]) -> np.ndarray:
    """Per-step arrays (T, ...) by name -> (T, F): the columns of each of `keys` ("name" or "name[a:b]", see
    `array_columns`), concatenated in their order."""
    picks = [array_columns(k) for k in keys]
    return np.concatenate([steps[name].reshape(len(steps[name]), -1)[:, cols] for name, cols in picks], -1)


@dataclass(frozen=True)
class ObservationProcessor:
    """Which observations a policy reads and how they form its input set (see the module doc).

    kind: "vectors" (per-step state arrays) or "images" (the views of a sample).
    keys: vectors: the per-step arrays concatenated into one observation vector, "name" or "name[a:b]" (columns
        a..b-1), in this order; images: the one image array (e.g. "noisy_images").
    history_steps: vectors: the steps per set (M); images: the most views the model aggregates.
    time_features: what follows each observation vector: ["stamp"] (the step's time relative to init_time, s, <= 0)
        or ["episode_time", "stamp"] (init_time itself, s since the episode start, first); images: none.
    """

    kind: Literal["vectors", "images"]
    keys: list[str]
    history_steps: int = 1
    time_features: list[str] = field(default_factory=list)

    def __post_init__(self) -> None:
        if self.kind not in ("vectors", "images"):
            raise ValueError(f"processor.kind must be 'vectors' or 'images', got {self.kind!r}")
        if not self.keys or self.history_steps < 1:
            raise ValueError(f"processor: needs at least one key and history_steps >= 1, got {self.keys}, "
                             f"{self.history_steps}")
        for key in self.keys:
            array_columns(key)  # raises on a malformed column range
        if self.kind == "vectors" and list(self.time_features) not in TIME_FEATURES:
            raise ValueError(f"processor.time_features must be one of {list(TIME_FEATURES)}, got "
                             f"{self.time_features}")
        if self.kind == "images" and (len(self.keys) != 1 or self.time_features):
            raise ValueError(f"processor: image observations have one array and no time features, got keys "
                             f"{self.keys}, time_features {self.time_features}")

    @property
    def arrays(self) -> list[str]:
        """The per-step arrays read, each once, in the order of `keys`."""
        return list(dict.fromkeys(array_columns(k)[0] for k in self.keys))

    def window(self, steps: Mapping[str, np.ndarray], b: int | np.ndarray, dt: float,
               first: int = 0) -> tuple[np.ndarray, np.ndarray]:
        """The observation sets at replanning steps `b` (int or array (...,)) of one episode.

        Args:
            steps: its per-step arrays (T, ...) by name, of the steps `first`, first + 1, ... (at least those of
                every window: from max(b - M + 1, 0) up to the largest b).
            b: the replanning steps (each the current step: its observation is the set's last).
            dt: the control step (s).
            first: the episode step of the arrays' first row.

        Returns:
            obs (..., M, F + len(time_features)): the observation vectors of steps b - M + 1 .. b (those before
            the start repeat step 0), each followed by its time features; mask (..., M): False before the start.
        """
        if self.kind != "vectors":
            raise ValueError("processor: image observations are views of one sample, not a window of steps")
        b = np.asarray(b)
        rows = b[..., None] + np.arange(1 - self.history_steps, 1)
        features = self._time_features(rows - b[..., None], b, dt)
        return np.concatenate([concat_columns(steps, self.keys)[rows.clip(0) - first], *features], -1), rows >= 0

    def frames_window(self, frames: Tensor, pad: Tensor, dt: float) -> tuple[Tensor, Tensor]:
        """The observation sets of stacked frames, as LeRobot's loaders and queues give them: `frames`
        (..., M, F) the observation vectors of steps b - M + 1 .. b (the keys' columns concatenated), `pad`
        (..., M) True for the copies standing in for steps before the start. Returns obs and mask as `window`.
        Only the ["stamp"] time features: the frames do not say how far into the episode b is."""
        if self.kind != "vectors" or self.time_features != ["stamp"]:
            raise ValueError(f"processor: stacked frames need vector observations with time_features ['stamp'], "
                             f"got {self.kind!r}, {self.time_features}")
        if frames.shape[-2] != self.history_steps or pad.shape != frames.shape[:-1]:
            raise ValueError(f"processor: frames (..., {self.history_steps}, F) and pad (..., {self.history_steps}) "
                             f"expected, got {tuple(frames.shape)} and {tuple(pad.shape)}")
        offsets = np.arange(1 - self.history_steps, 1)
        (stamps,) = self._time_features(offsets, np.zeros(()), dt)
        column = torch.as_tensor(stamps, dtype=frames.dtype, device=frames.device).expand(*frames.shape[:-1], 1)
        return torch.cat([frames, column], -1), ~pad.bool()

    def _time_features(self, offsets: np.ndarray, b: np.ndarray, dt: float) -> list[np.ndarray]:
        """The time features (..., M, 1) each of window rows `offsets` steps from the replanning step b."""
        stamps = (offsets * dt)[..., None]
        if self.time_features[0] == "episode_time":
            return [np.broadcast_to((b * dt)[..., None, None], stamps.shape), stamps]
        return [stamps]

    def episode_start(self, obs: Tensor) -> Tensor:
        """The set (..., 1, F + len(time_features)) of observation vectors `obs` (..., F) at the episode start
        (init_time = 0): their time features are 0. The steps before the start are masked in a window, so the one
        observation gives the same aggregation (an episodic policy's context, e.g. an RL policy's mean)."""
        if self.kind != "vectors":
            raise ValueError("processor: image observations have no episode start")
        return torch.cat([obs, obs.new_zeros(*obs.shape[:-1], len(self.time_features))], -1)[..., None, :]
