"""The synthetic-MNIST builder: images are renderings of their own trajectories, classes are learnable,
shapes vary within a class, the ProDMP fit reproduces the trajectories (checked by integrating the DMP ODE
with scipy), and the build does not depend on the number of workers."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from conftest import dmp_ode_reference
from mpil.builders.digits import MnistConfig
from mpil.builders.mnist import build_mnist
from mpil.data import open_dataset

PER_DIGIT = 40


@pytest.fixture(scope="module")
def digits(tmp_path_factory: pytest.TempPathFactory) -> dict[str, np.ndarray]:
    path = build_mnist(tmp_path_factory.mktemp("mnist"), MnistConfig(per_digit=PER_DIGIT, seed=7), progress=False)
    with open_dataset(path, verify=True) as ds:
        out = {s.name: ds.read(s.name) for s in ds.info.arrays if not s.shared}
        out["times"] = ds.shared("times")
        out.update({f"split_{k}": ds.split(k) for k in ds.info.splits})
        out["info"] = ds.info
    return out


def test_shapes_dtypes_and_label_order(digits) -> None:
    n = 10 * PER_DIGIT
    assert digits["images"].shape == (n, 40, 40) and digits["images"].dtype == np.uint8
    assert digits["noisy_images"].shape == (n, 3, 40, 40) and digits["noisy_images"].dtype == np.uint8
    assert digits["trajectories"].shape == (n, 301, 2) and digits["trajectories"].dtype == np.float32
    assert digits["prodmp_params"].shape == (n, 54)
    np.testing.assert_allclose(digits["times"], np.linspace(0, 3, 301), atol=1e-6)
    np.testing.assert_array_equal(digits["labels"], np.arange(n) % 10)
    info = digits["info"]
    assert info.params["per_digit"] == PER_DIGIT and info.seed == 7
    assert info.extra["prodmp"] == dict(num_dof=2, num_basis=25, tau=3.0, alpha=25.0, alpha_phase=2.0,
                                        basis_width=2.0, init_pos_in_params=True)


def test_splits_are_stratified_disjoint_and_complete(digits) -> None:
    parts = [digits[f"split_{k}"] for k in ("train", "valid", "test")]
    assert sorted(np.concatenate(parts).tolist()) == list(range(10 * PER_DIGIT))
    for part, fraction in zip(parts, (0.7, 0.15, 0.15)):
        counts = np.bincount(digits["labels"][part], minlength=10)
        assert (counts == round(fraction * PER_DIGIT)).all()


def test_trajectories_start_and_end_at_rest_inside_the_image(digits) -> None:
    traj = digits["trajectories"]
    speed = np.linalg.norm(np.diff(traj, axis=1), axis=-1) / 0.01  # px/s
    assert speed[:, 0].max() < 0.05 and speed[:, -1].max() < 0.05
    assert speed.max(1).min() > 8  # every digit is written (a plain "1": ~23 px at 1.875 x mean speed)
    assert traj.min() > 0 and traj.max() < 39
    height = traj[..., 1].max(1) - traj[..., 1].min(1)
    assert 18 < np.median(height) < 28  # "about 23 px tall"


def distance_to_polyline(points: np.ndarray, traj: np.ndarray) -> np.ndarray:
    """Distance (P,) of points (P, 2) to the polyline traj (T, 2): an independent rasterisation reference."""
    a, b = traj[:-1], traj[1:]
    ab = b - a
    t = np.clip(((points[:, None] - a) * ab).sum(-1) / np.maximum((ab**2).sum(-1), 1e-12), 0, 1)
    closest = a + t[..., None] * ab
    return np.linalg.norm(points[:, None] - closest, axis=-1).min(1)


def test_every_image_is_the_rendering_of_its_own_trajectory(digits) -> None:
    rows, cols = np.mgrid[0:40, 0:40]
    centres = np.column_stack([cols.ravel(), rows.ravel()]).astype(float)
    own, other = [], []
    rng = np.random.default_rng(0)
    for i in rng.choice(10 * PER_DIGIT, 60, replace=False):
        ink = digits["images"][i].ravel() > 127
        pen = distance_to_polyline(centres, digits["trajectories"][i]) <= digits["pen_width"][i] / 2
        own.append((ink & pen).sum() / (ink | pen).sum())
        far = distance_to_polyline(centres[ink], digits["trajectories"][i])
        assert far.max() < digits["pen_width"][i] / 2 + 1.0  # no ink away from the stroke
        same_class = (digits["labels"] == digits["labels"][i]) & (np.arange(len(digits["labels"])) != i)
        j = rng.choice(np.flatnonzero(same_class))
        pen_j = distance_to_polyline(centres, digits["trajectories"][j]) <= digits["pen_width"][j] / 2
        other.append((ink & pen_j).sum() / (ink | pen_j).sum())
    assert min(own) > 0.6 and np.mean(own) > 0.75
    assert np.mean(other) < 0.45  # another sample of the same digit does not match


def test_classes_are_learnable_from_the_images(digits) -> None:
    """Logistic regression on raw pixels: far above the 10 % of chance on held-out samples."""
    x = torch.as_tensor(digits["images"].reshape(-1, 1600), dtype=torch.float32) / 255
    y = torch.as_tensor(digits["labels"])
    train, test = digits["split_train"], np.concatenate([digits["split_valid"], digits["split_test"]])
    torch.manual_seed(0)
    model = torch.nn.Linear(1600, 10)
    opt = torch.optim.Adam(model.parameters(), lr=1e-2, weight_decay=1e-4)
    for _ in range(300):
        opt.zero_grad()
        torch.nn.functional.cross_entropy(model(x[train]), y[train]).backward()
        opt.step()
    accuracy = (model(x[test]).argmax(1) == y[test]).float().mean().item()
    assert accuracy > 0.75, accuracy


def test_shapes_vary_within_a_class_beyond_pose(digits) -> None:
    """Undo each sample's augmentation; the un-augmented strokes of one digit still differ in shape."""
    a, b = digits["affine"][:, :, :2], digits["affine"][:, :, 2]
    raw = np.einsum("nij,ntj->nti", np.linalg.inv(a), digits["trajectories"] - b[:, None])
    for digit in range(10):
        strokes = raw[digits["labels"] == digit]
        strokes = strokes - strokes.mean(1, keepdims=True)
        spread = np.sqrt(((strokes - strokes.mean(0)) ** 2).sum(-1).mean())
        assert spread > 1.0, (digit, spread)  # px RMS around the class mean shape


def test_prodmp_fit_reproduces_the_trajectories(digits) -> None:
    assert digits["fit_rmse"].mean() < 0.2 and digits["fit_rmse"].max() < 1.0
    mp = MnistConfig().prodmp()
    rng = np.random.default_rng(1)
    for i in rng.choice(10 * PER_DIGIT, 3, replace=False):
        params = torch.as_tensor(digits["prodmp_params"][i], dtype=torch.float64)
        y0, blocks = params[:2], params[2:]  # [x0, y0, w_x.., g_x, w_y.., g_y]
        pos, _ = dmp_ode_reference(mp, blocks, 0.0, y0.numpy(), np.zeros(2), digits["times"].astype(np.float64))
        rmse = np.sqrt(((pos - digits["trajectories"][i]) ** 2).sum(-1).mean())
        assert rmse < 0.5, rmse
        assert abs(rmse - digits["fit_rmse"][i]) < 0.01


def test_noisy_views_show_the_image_only_inside_ellipses(digits) -> None:
    clean = digits["images"].astype(float)
    noisy = digits["noisy_images"].astype(float)
    inked = clean > 200
    covered = np.abs(noisy - clean[:, None]) < 0.25 * 255 * 3  # within 3 noise std of the clean pixel
    visible_fraction = (covered & inked[:, None]).sum((2, 3)) / inked[:, None].sum((2, 3))
    assert 0.05 < visible_fraction.mean() < 0.9  # parts hidden, parts shown
    assert (noisy.std((2, 3)) > 20).all()  # every view carries pixel noise


def test_same_result_for_any_number_of_workers(tmp_path: Path) -> None:
    cfg = MnistConfig(per_digit=6, seed=11)
    one = build_mnist(tmp_path / "w1", cfg, workers=1, progress=False, chunk_size=7)
    two = build_mnist(tmp_path / "w2", cfg, workers=2, progress=False, chunk_size=4)
    with open_dataset(one, verify=True) as a, open_dataset(two, verify=True) as b:
        assert a.checksum == b.checksum
        for spec in a.info.arrays:
            if not spec.shared:
                np.testing.assert_array_equal(a.read(spec.name), b.read(spec.name))
    other_seed = build_mnist(tmp_path / "s12", MnistConfig(per_digit=6, seed=12), progress=False)
    with open_dataset(other_seed) as c, open_dataset(one) as a:
        assert not np.array_equal(c.read("trajectories"), a.read("trajectories"))


@pytest.mark.parametrize(("field", "value", "message"), [
    ("per_digit", 0, "per_digit must be >= 1"),
    ("duration", -1.0, "duration must be > 0"),
    ("split_fractions", (0.5, 0.5, 0.5), "split_fractions must be 3 non-negative numbers summing to 1"),
    ("variation", 1e6, r"variation must be in \[0, 2\] \(beyond it strokes leave the 40-px image\), got 1000000.0"),
    ("variation", float("nan"), r"variation must be in \[0, 2\].*got nan"),
    ("variation", -0.5, r"variation must be in \[0, 2\].*got -0.5"),
    ("seed", -1, "seed must be >= 0, got -1"),
    ("per_digit", 1, r"per_digit=1 leaves the valid and test splits empty .*; use per_digit >= 6"),
    ("per_digit", 5, r"per_digit=5 leaves the test split empty"),
])
def test_bad_builder_parameters(field: str, value, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        MnistConfig(**{field: value})


def test_recipe_file_matches_the_builder_defaults() -> None:
    import dataclasses

    import yaml

    recipe = yaml.safe_load((Path(__file__).parents[1] / "datasets/mnist/recipe.yaml").read_text())
    defaults = {k: list(v) if isinstance(v, tuple) else v for k, v in dataclasses.asdict(MnistConfig()).items()}
    assert recipe["params"] == defaults
