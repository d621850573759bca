"""What the IL trainer learns from: digit samples and segments of robot episodes, as tensors in memory.

Both loaders return a `TrainingSet`: per-sample tensors indexed along dim 0 and the time grid (T,) s the
trajectories live on.
* Digit samples (samples layout, Sec. 3.5.2): obs (N, M views, H, W), trajectories (N, T, D), labels (N,).
* Episode segments (episodes layout, the robot demos, Sec. 3.5.3-3.5.4): one sample per replanning step b of
  an episode (init_time = b dt), as the closed loop (`mpil.il.closed_loop`) meets it: before the action of step b it
  has seen the observations up to step b and executed the commands up to step b - 1.
  obs (N, M, F + 1), mask (N, M): the observation window at b (`mpil.policies.ObservationProcessor.window`,
  the closed loop's too): the observation vectors of the last M steps up to b, each with its time stamp
  relative to init_time (s, <= 0) as the last feature (with data.episode_time, init_time itself before it), one
  observation each for the Bayesian aggregation, masked before the episode start; state_pos / state_vel
  (N, D): the last executed command c_{b-1} and its velocity (the boundary state the prediction starts from;
  before the first step, c_0 at rest, or with data.target_start the measured start state at rest);
  trajectories (N, H + 1, D): c_{b-1}, c_b, ..., c_{b-1+H} on the segment's local time grid 0, dt, ..., H dt
  (held at its last value past the episode's end, where the operator's command rests), so local time k dt
  is the command of step b - 1 + k.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import torch
from torch import Tensor

from mpil.data import open_dataset
from mpil.data.store import StoredDataset
from mpil.il.config import DataConfig
from mpil.mp import finite_difference_velocity
from mpil.policies.processor import ObservationProcessor, array_columns, concat_columns


class TrainingSet(NamedTuple):
    """Per-sample tensors (dim 0 indexes samples) and the shared time grid (T,) s."""

    arrays: dict[str, Tensor]
    times: Tensor

    def __len__(self) -> int:
        return self.arrays["obs"].shape[0]

    @property
    def is_segments(self) -> bool:
        """Whether the samples are episode segments that start from a given boundary state."""
        return "state_pos" in self.arrays

    def take(self, index: Tensor | slice) -> dict[str, Tensor]:
        """The rows `index` of every array."""
        return {k: v[index] for k, v in self.arrays.items()}


def load_split(data: DataConfig, split: str) -> TrainingSet:
    """The samples of one split of the dataset at data.path, in memory (see the module doc)."""
    with open_dataset(data.path) as ds:
        if ds.info.layout == "episodes":
            return _segments(ds, data, split)
        return _samples(ds, data, split)


def _samples(ds: StoredDataset, data: DataConfig, split: str) -> TrainingSet:
    spec = next((a for a in ds.info.arrays if a.name == data.observation), None)
    if spec is None or spec.role != "image":
        images = [a.name for a in ds.info.arrays if a.role == "image"]
        raise ValueError(f"data.observation must name an image array of {ds.path} ({', '.join(images)}), got "
                         f"{data.observation!r}")
    index = ds.split(split)
    labels = torch.from_numpy(ds.read("labels", index))
    if data.labels:
        index = index[torch.isin(labels, torch.tensor(data.labels)).numpy()]
    if len(index) == 0:
        raise ValueError(f"split {split!r} of {data.path} has no samples with labels {data.labels}")
    arrays = {key: torch.from_numpy(ds.read(key, index)) for key in (data.observation, "trajectories", "labels")}
    times = torch.from_numpy(ds.shared("times")).float()
    obs = arrays.pop(data.observation)
    arrays["obs"] = obs[:, None] if obs.dim() == 3 else obs  # always (N, M views, H, W)
    if max(data.obs_counts) > arrays["obs"].shape[1]:
        raise ValueError(f"data.obs_counts asks for {max(data.obs_counts)} views but {data.observation!r} has "
                         f"{arrays['obs'].shape[1]}")
    return TrainingSet(arrays, times)


def observation_processor(data: DataConfig, layout: str) -> ObservationProcessor:
    """How a model trained on `data` observes, for a dataset of `layout` ("episodes": segments of robot
    episodes, "samples": digit views)."""
    if layout == "episodes":
        return ObservationProcessor("vectors", list(data.observation_keys), data.history_steps,
                                    ["episode_time", "stamp"] if data.episode_time else ["stamp"])
    return ObservationProcessor("images", [data.observation], max(data.obs_counts))


def _segments(ds: StoredDataset, data: DataConfig, split: str) -> TrainingSet:
    if not data.observation_keys:
        raise ValueError(f"{ds.path} holds episodes: set data.observation_keys to the per-step arrays that form "
                         "an observation (e.g. obs/box_pos, obs/ee_pos)")
    known = {spec.name for spec in ds.info.arrays}
    processor = observation_processor(data, "episodes")
    names = list(dict.fromkeys([*processor.arrays, *(array_columns(k)[0]
                                                     for k in data.target + data.target_vel + data.target_start)]))
    for key in names:
        if key not in known:
            raise ValueError(f"data: {key!r} is not an array of {ds.path} (it has {', '.join(sorted(known))})")
    fps = ds.info.fps
    if not fps:
        raise ValueError(f"{ds.path}: the dataset has no fps, so its steps have no time")
    dt, h = 1.0 / fps, data.horizon_steps
    columns: dict[str, list[np.ndarray]] = {k: [] for k in ("obs", "mask", "state_pos", "state_vel",
                                                            "trajectories", "episode")}
    for e in ds.split(split):
        steps, _ = ds.episode(int(e), names)
        target = concat_columns(steps, data.target)
        if data.target_vel:
            vel = concat_columns(steps, data.target_vel)
            if vel.shape != target.shape:
                raise ValueError(f"data.target_vel {data.target_vel} gives {vel.shape[1]} columns, data.target "
                                 f"{data.target} {target.shape[1]}")
        else:
            vel = finite_difference_velocity(torch.from_numpy(target), torch.arange(len(target)) * dt).numpy()
        n = len(target)
        # c_{-1} := c_0 (or the measured start) at rest, then the command rests at its last value after the end
        first = concat_columns(steps, data.target_start)[:1] if data.target_start else target[:1]
        if first.shape[1:] != target.shape[1:]:
            raise ValueError(f"data.target_start {data.target_start} gives {first.shape[1]} columns, data.target "
                             f"{data.target} {target.shape[1]}")
        padded = np.concatenate([first, target, np.repeat(target[-1:], h, 0)])
        padded_vel = np.concatenate([np.zeros_like(vel[:1]), vel])
        b = np.arange(0, n - 1, data.segment_stride)  # the replanning steps
        obs, mask = processor.window(steps, b, dt)
        columns["obs"].append(obs)
        columns["mask"].append(mask)
        columns["state_pos"].append(padded[b])
        columns["state_vel"].append(padded_vel[b])
        columns["trajectories"].append(padded[b[:, None] + np.arange(h + 1)])
        columns["episode"].append(np.full(len(b), e))
    if not sum(map(len, columns["obs"])):
        raise ValueError(f"split {split!r} of {ds.path} has no episode segments")
    arrays = {k: torch.from_numpy(np.concatenate(v)) for k, v in columns.items()}
    for k in ("obs", "state_pos", "state_vel", "trajectories"):
        arrays[k] = arrays[k].float()
    return TrainingSet(arrays, torch.arange(h + 1, dtype=torch.float32) * dt)
