"""`mpil build-dataset mnist`: synthetic-MNIST digit images paired with the pen trajectories that write them.

Per sample i (digit i mod 10, its own random stream keyed by (seed, i), so the result does not depend on
the number of workers):

1. a random stroke of the digit (`strokes.digit_waypoints`), written in 3 s at 100 Hz (301 samples,
   starting and ending at rest, `strokes.minimum_jerk_path`);
2. layout units -> pixels (7 units = 40 px, so the 4-unit digit is ~23 px tall), then a random affine
   augmentation (rotation 8 deg, shift 3 px, scale 10 % per axis, shear 0.1, about the image centre);
3. the 40x40 white-on-black image rendered from the augmented trajectory with OpenCV (anti-aliased
   polyline at 4x resolution, area-averaged down), so image and trajectory agree exactly;
4. three noisy views: the image kept only inside the union of two random ellipses, plus Gaussian pixel
   noise (std 0.25 of full scale), clipped;
5. the ProDMP parameters fitted to the trajectory (ridge regression, 25 basis functions + goal per DoF,
   alpha 25, alpha_phase 2, tau 3 s, start point in the parameter vector) and the fit RMSE (px).

Pixel convention: 0-based (x = column, y = row, y down), pixel (r, c) covers [c-0.5, c+0.5] x [r-0.5, r+0.5].
"""

from __future__ import annotations

import contextlib
import os
from dataclasses import asdict
from datetime import UTC, datetime
from itertools import repeat
from pathlib import Path

import numpy as np
from tqdm import tqdm

from mpil.builders.digits import IMAGE_SIZE, SPLITS, MnistConfig, make_chunk, split_sizes
from mpil.workers import worker_pool
from mpil.data.schema import ArraySpec, DatasetInfo
from mpil.data.store import dataset_output, write_samples
from mpil.io import package_version

BUILDER_VERSION = 2  # 2: closed loops start and end at fixed angles (their start is not visible)
LICENSE = "CC0-1.0 (generated data; the generator is part of mpil)"
ATTRIBUTION = ("Synthetic-MNIST recipe of Pahic et al. (IJS) as used by IMEDNet, NDP and ProDMP (Li et al. 2023); "
               "clean-room re-implementation in mpil")


def fit_prodmp(cfg: MnistConfig, trajectories: np.ndarray, batch: int = 4096) -> tuple[np.ndarray, np.ndarray]:
    """ProDMP parameters (N, 54) and fit RMSE (N,) in px of pixel trajectories (N, T, 2), in float64."""
    import torch

    mp = cfg.prodmp().to(torch.float64)
    times = torch.as_tensor(cfg.times)
    basis = mp.basis(times)
    params, rmse = [], []
    for start in range(0, len(trajectories), batch):
        trajs = torch.as_tensor(trajectories[start:start + batch], dtype=torch.float64)
        p = mp.fit(times, trajs, ridge=cfg.ridge)
        pos = mp.trajectory(p, basis).pos
        params.append(p.numpy())
        rmse.append((pos - trajs).square().sum(-1).mean(-1).sqrt().numpy())
    return np.concatenate(params).astype(np.float32), np.concatenate(rmse).astype(np.float32)


def stratified_splits(labels: np.ndarray, fractions: tuple[float, float, float], seed: int) -> dict[str, np.ndarray]:
    """Train/valid/test indices, the same fractions in every class, drawn with the dataset seed."""
    rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(1,)))
    out: dict[str, list[np.ndarray]] = {name: [] for name in SPLITS}
    for label in np.unique(labels):
        idx = rng.permutation(np.flatnonzero(labels == label))
        n_train, n_valid, _ = split_sizes(len(idx), fractions)
        for name, part in zip(out, np.split(idx, [n_train, n_train + n_valid])):
            out[name].append(part)
    return {name: np.sort(np.concatenate(parts)) for name, parts in out.items()}


def array_specs(cfg: MnistConfig) -> tuple[ArraySpec, ...]:
    t, p = len(cfg.times), 2 * (cfg.num_basis + 1) + 2
    return (
        ArraySpec("images", "uint8", (IMAGE_SIZE, IMAGE_SIZE), "intensity",
                  "the digit, white on black, rendered from its trajectory", role="image", camera="digit"),
        ArraySpec("noisy_images", "uint8", (cfg.num_views, IMAGE_SIZE, IMAGE_SIZE), "intensity",
                  "noisy views: the image inside random ellipses plus pixel noise", role="image", camera="noisy"),
        ArraySpec("trajectories", "float32", (t, 2), "px",
                  "pen position (x = column, y = row, 0-based, y down) at `times`", role="state",
                  per_step=True, names=("x", "y")),
        ArraySpec("labels", "int64", (), "1", "the digit 0-9", role="label"),
        ArraySpec("prodmp_params", "float32", (p,), "px",
                  "ProDMP parameters fitted to the trajectory: [x0, y0, w_x (B), g_x, w_y (B), g_y]"),
        ArraySpec("fit_rmse", "float32", (), "px", "RMS distance between the trajectory and its ProDMP fit"),
        ArraySpec("pen_width", "float32", (), "px", "stroke width used to render the image"),
        ArraySpec("affine", "float32", (2, 3), "px",
                  "augmentation [A | b] mapping the un-augmented pixel path to the trajectory"),
        ArraySpec("times", "float32", (t,), "s", "sample times of every trajectory", role="time", shared=True),
    )


def build_mnist(out_dir: Path | str, cfg: MnistConfig = MnistConfig(), *, workers: int = 1,
                progress: bool = True, chunk_size: int = 250) -> Path:
    """Build the digit dataset into `out_dir/dataset.h5` (atomically) and return the file path.

    `workers` processes generate the samples in chunks; the fit runs once over all of them. The result
    is identical for any `workers` and `chunk_size`. `out_dir` is locked for the build (a second build into
    it fails at once) and what killed builds left in it is removed (`mpil.data.store.dataset_output`).
    """
    if workers < 1:
        raise ValueError(f"workers must be >= 1, got {workers}")
    with dataset_output(out_dir):
        return _build(out_dir, cfg, workers, progress, chunk_size)


def _build(out_dir: Path | str, cfg: MnistConfig, workers: int, progress: bool, chunk_size: int) -> Path:
    """The build of `build_mnist`, in its locked output folder."""
    n = cfg.num_samples
    chunks = [range(s, min(s + chunk_size, n)) for s in range(0, n, chunk_size)]
    done: list[dict[str, np.ndarray]] = []
    bar = tqdm(total=n, desc="mnist samples", unit="sample", disable=not progress)
    pool = worker_pool(workers)
    with pool or contextlib.nullcontext():
        results = (pool.map if pool else map)(make_chunk, chunks, repeat(cfg))  # both keep the chunk order
        for indices, chunk in results:
            done.append(chunk)
            bar.update(len(indices))
    bar.close()
    arrays = {k: np.concatenate([chunk[k] for chunk in done]) for k in done[0]}

    if progress:
        tqdm.write("fitting ProDMP parameters ...")
    arrays["prodmp_params"], arrays["fit_rmse"] = fit_prodmp(cfg, arrays["trajectories"])
    arrays["times"] = cfg.times.astype(np.float32)
    info = DatasetInfo(
        builder="mnist", builder_version=BUILDER_VERSION, layout="samples", seed=cfg.seed,
        params=asdict(cfg), arrays=array_specs(cfg), splits=SPLITS, fps=cfg.rate,
        task="write the digit {labels}", license=LICENSE, attribution=ATTRIBUTION,
        created=datetime.now(UTC).isoformat(timespec="seconds"),
        extra={"prodmp": dict(num_dof=2, num_basis=cfg.num_basis, tau=cfg.duration, alpha=cfg.alpha,
                              alpha_phase=cfg.alpha_phase, basis_width=cfg.basis_width, init_pos_in_params=True),
               "pixel_convention": "0-based, x = column, y = row (down); pixel centres at integers",
               "mpil_version": package_version()},
    )
    return write_samples(out_dir, info, arrays, stratified_splits(arrays["labels"], cfg.split_fractions, cfg.seed))


def default_workers() -> int:
    """Worker processes used when none are asked for: the usable cores."""
    return max(1, len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1)
