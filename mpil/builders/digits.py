"""Digit samples for the synthetic-MNIST builder: stroke -> pixels -> augmentation -> image -> noisy views.

Imports no torch and no storage code, so the builder's worker processes start fast. The pipeline itself is
described in `mpil.builders.mnist`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import cv2
import numpy as np

from mpil.builders.strokes import digit_waypoints, minimum_jerk_path

if TYPE_CHECKING:
    from mpil.mp import ProDMP

IMAGE_SIZE = 40
PX_PER_UNIT = IMAGE_SIZE / 7.0
MAX_VARIATION = 2.0  # beyond it strokes leave the image (at 2, about 1 in 5000 touches the border)
SPLITS = ("train", "valid", "test")


@dataclass(frozen=True)
class MnistConfig:
    """Every parameter of the digit builder (all recorded in the dataset metadata).

    Attributes:
        per_digit: samples per digit (N = 10 per_digit). seed: the dataset seed.
        duration: writing time (s). rate: sampling rate (Hz); T = duration * rate + 1 samples.
        variation: scale of the shape variability of the strokes (`strokes.digit_waypoints`), in
            [0, MAX_VARIATION].
        pen_width / pen_width_jitter: stroke width (px) and its uniform +- jitter per sample.
        rotation_deg, shift_px, scale, shear: half-ranges of the uniform affine augmentation.
        num_views, ellipses_per_view, ellipse_radius_px, noise_std: the noisy views (std in units of full scale).
        split_fractions: train / valid / test, drawn per class with the dataset seed; a split with a
            positive fraction must get at least one sample per class.
        num_basis, alpha, alpha_phase, basis_width, ridge: the ProDMP fit (tau = duration).
    """

    per_digit: int = 2000
    seed: int = 0
    duration: float = 3.0
    rate: float = 100.0
    variation: float = 1.0
    pen_width: float = 2.2
    pen_width_jitter: float = 0.4
    rotation_deg: float = 8.0
    shift_px: float = 3.0
    scale: float = 0.1
    shear: float = 0.1
    num_views: int = 3
    ellipses_per_view: int = 2
    ellipse_radius_px: tuple[int, int] = (5, 9)
    noise_std: float = 0.25
    split_fractions: tuple[float, float, float] = (0.7, 0.15, 0.15)
    num_basis: int = 25
    alpha: float = 25.0
    alpha_phase: float = 2.0
    basis_width: float = 2.0
    ridge: float = 1e-9

    def __post_init__(self) -> None:
        for name in ("per_digit", "num_views", "ellipses_per_view", "num_basis"):
            if int(getattr(self, name)) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")
        if self.seed < 0:
            raise ValueError(f"seed must be >= 0, got {self.seed}")
        for name in ("duration", "rate", "pen_width", "alpha", "alpha_phase", "basis_width"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)}")
        if not 0 <= self.variation <= MAX_VARIATION:  # also refuses NaN
            raise ValueError(f"variation must be in [0, {MAX_VARIATION:g}] (beyond it strokes leave the "
                             f"{IMAGE_SIZE}-px image), got {self.variation}")
        if len(self.split_fractions) != 3 or min(self.split_fractions) < 0 or not math.isclose(
                sum(self.split_fractions), 1.0):
            raise ValueError(f"split_fractions must be 3 non-negative numbers summing to 1, got {self.split_fractions}")
        sizes = split_sizes(self.per_digit, self.split_fractions)
        empty = [name for name, size, f in zip(SPLITS, sizes, self.split_fractions) if f > 0 and size == 0]
        if empty:  # train-il needs train and valid samples, evaluation test samples
            enough = next((n for n in range(self.per_digit, 10_000) if all(
                size > 0 or f == 0 for size, f in zip(split_sizes(n, self.split_fractions), self.split_fractions))),
                None)
            raise ValueError(f"per_digit={self.per_digit} leaves the {' and '.join(empty)} split"
                             f"{'s' if len(empty) > 1 else ''} empty (split_fractions {self.split_fractions})"
                             + (f"; use per_digit >= {enough}" if enough else ""))

    @property
    def num_samples(self) -> int:
        return 10 * self.per_digit

    @property
    def times(self) -> np.ndarray:
        """The shared time grid (T,) in s."""
        return np.linspace(0.0, self.duration, round(self.duration * self.rate) + 1)

    def prodmp(self) -> ProDMP:  # imported lazily so workers never load torch
        """The ProDMP whose parameters `prodmp_params` are (parameter layout: [x0, y0, w_x.., g_x, w_y.., g_y])."""
        from mpil.mp import ProDMP

        return ProDMP(2, self.num_basis, tau=self.duration, alpha=self.alpha, alpha_phase=self.alpha_phase,
                      basis_width=self.basis_width, init_pos_in_params=True)


def split_sizes(count: int, fractions: tuple[float, float, float]) -> tuple[int, int, int]:
    """Train, valid and test sizes of one class of `count` samples (rounded; test takes the rest)."""
    n_train, n_valid = round(fractions[0] * count), round(fractions[1] * count)
    return n_train, n_valid, count - n_train - n_valid


def sample_rng(seed: int, index: int) -> np.random.Generator:
    """The random stream of sample `index`: independent of how samples are split over workers."""
    return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(0, index)))


def random_affine(rng: np.random.Generator, cfg: MnistConfig) -> np.ndarray:
    """A (2, 3) pixel-space affine map [A | b]: shear, scale, rotate about the image centre, then shift."""
    u = lambda: rng.uniform(-1.0, 1.0)  # noqa: E731
    theta = math.radians(cfg.rotation_deg * u())
    rot = np.array([[math.cos(theta), -math.sin(theta)], [math.sin(theta), math.cos(theta)]])
    scale = np.diag([1 + cfg.scale * u(), 1 + cfg.scale * u()])
    shear = np.array([[1.0, 0.0], [cfg.shear * u(), 1.0]])
    a = rot @ scale @ shear
    centre = np.full(2, (IMAGE_SIZE - 1) / 2)
    shift = cfg.shift_px * np.array([u(), u()])
    return np.column_stack([a, centre - a @ centre + shift])


def layout_to_pixels(points: np.ndarray) -> np.ndarray:
    """Layout units (y up, origin at the centre) -> 0-based pixel coordinates (x = column, y = row down)."""
    centre = (IMAGE_SIZE - 1) / 2
    return np.column_stack([centre + PX_PER_UNIT * points[:, 0], centre - PX_PER_UNIT * points[:, 1]])


def render_stroke(traj_px: np.ndarray, pen_width: float, size: int = IMAGE_SIZE, supersample: int = 4) -> np.ndarray:
    """Render a pen trajectory (T, 2) in pixels as a white-on-black uint8 image (size, size), anti-aliased."""
    shift_bits = 4  # OpenCV's sub-pixel precision: coordinates in 1/16 px
    pts = ((traj_px + 0.5) * supersample - 0.5) * (1 << shift_bits)
    canvas = np.zeros((size * supersample, size * supersample), np.uint8)
    cv2.polylines(canvas, [np.round(pts).astype(np.int32)], False, 255,
                  thickness=max(1, round(pen_width * supersample)), lineType=cv2.LINE_AA, shift=shift_bits)
    return cv2.resize(canvas, (size, size), interpolation=cv2.INTER_AREA)


def noisy_views(image: np.ndarray, rng: np.random.Generator, cfg: MnistConfig) -> np.ndarray:
    """(num_views, H, W) uint8 copies of `image`, visible only inside random ellipses, with pixel noise."""
    h, w = image.shape
    rows, cols = np.mgrid[0:h, 0:w]
    lo, hi = cfg.ellipse_radius_px
    views = np.empty((cfg.num_views, h, w), np.uint8)
    for k in range(cfg.num_views):
        mask = np.zeros((h, w), bool)
        for _ in range(cfg.ellipses_per_view):
            radius = rng.integers(lo, hi + 1)
            cr, cc = rng.integers(hi // 2, h - hi // 2), rng.integers(hi // 2, w - hi // 2)
            ecc = rng.uniform(0.5, 1.5)
            mask |= np.sqrt(ecc * (rows - cr) ** 2 + (cols - cc) ** 2 / ecc) <= radius
        noisy = image / 255.0 * mask + rng.normal(scale=cfg.noise_std, size=(h, w))
        views[k] = np.round(np.clip(noisy, 0.0, 1.0) * 255)
    return views


def make_sample(index: int, cfg: MnistConfig) -> dict[str, Any]:
    """Everything of sample `index` except the ProDMP fit (done for all samples at once)."""
    rng = sample_rng(cfg.seed, index)
    digit = index % 10
    path = layout_to_pixels(minimum_jerk_path(digit_waypoints(digit, rng, cfg.variation), cfg.times))
    affine = random_affine(rng, cfg)
    traj = path @ affine[:, :2].T + affine[:, 2]
    width = cfg.pen_width + cfg.pen_width_jitter * rng.uniform(-1.0, 1.0)
    image = render_stroke(traj, width)
    return dict(images=image, noisy_images=noisy_views(image, rng, cfg), trajectories=traj.astype(np.float32),
                labels=np.int64(digit), pen_width=np.float32(width), affine=affine.astype(np.float32))


def make_chunk(indices: range, cfg: MnistConfig) -> tuple[range, dict[str, np.ndarray]]:
    cv2.setNumThreads(1)
    samples = [make_sample(i, cfg) for i in indices]
    return indices, {k: np.stack([s[k] for s in samples]) for k in samples[0]}


