"""Issue 27, part 2: optional system parts named and their tests skipped, the MuJoCo pin, robot builds too small
for training refused up front, and `min_var` / `jitter` of the Gaussian losses validated."""

from __future__ import annotations

import importlib.metadata
import ast
import os
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest
import torch
from packaging.requirements import Requirement

from conftest import SYSTEM_PARTS, torchcodec_finds_ffmpeg
from mpil.builders.robot_demos import MIN_DEMOS, build_robot_demos, split_sizes, splits
from mpil.mp import ProDMP, random_time_pairs

ROOT = Path(__file__).parents[1]
FFMPEG_TEST = "tests/test_data_cli.py::test_lerobot_round_trip_prints_no_traceback"


def run(*args: str, timeout: float = 300) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "HF_HUB_OFFLINE": "1", "OMP_NUM_THREADS": "1"}
    return subprocess.run([sys.executable, *args], capture_output=True, text=True, timeout=timeout, cwd=ROOT, env=env)


# -- A: optional system parts ------------------------------------------------------------------------------------
def test_ffmpeg_check_agrees_with_torchcodec() -> None:
    """The conftest check answers as torchcodec's own loading does in a fresh process."""
    loads = run("-c", "import torchcodec._core").returncode == 0
    assert torchcodec_finds_ffmpeg() == loads


def test_missing_ffmpeg_is_named_once_and_its_test_skipped_with_the_apt_line() -> None:
    """Without FFmpeg the header names it and the test is skipped with the apt line; with it the test runs (here
    only collected: it runs in its own file)."""
    missing = not torchcodec_finds_ffmpeg()
    result = run("-m", "pytest", FFMPEG_TEST, "-rs", "-p", "no:cacheprovider", *([] if missing else ["--co"]))
    out = result.stdout
    assert result.returncode == 0, out
    header = [line for line in out.split("collected")[0].splitlines() if "optional system parts" in line]
    assert len(header) == 1 and (header[0].startswith("missing") and "FFmpeg" in header[0]) == missing, out
    if missing:
        skip = next(line for line in out.splitlines() if line.startswith("SKIPPED"))
        assert "1 skipped" in out and "FFmpeg" in skip and "sudo apt-get install ffmpeg" in skip, out


@pytest.mark.needs_egl
def test_a_test_file_importing_mujoco_first_renders_headless(tmp_path: Path) -> None:
    """MuJoCo reads MUJOCO_GL once, at its import: the conftest sets it as `mpil.envs` does, so a test file that
    imports mujoco before mpil.envs (as tests/test_robot_builders.py does) renders too, run alone or first."""
    if os.environ.get("DISPLAY"):
        pytest.skip("with a display MuJoCo picks its own GL backend")
    test = tmp_path / "test_mujoco_first.py"
    test.write_text("import mujoco\n\n\ndef test_render():\n"
                    "    mujoco.Renderer(mujoco.MjModel.from_xml_string('<mujoco/>'), 8, 8).render()\n")
    env = {k: v for k, v in os.environ.items() if k != "MUJOCO_GL"} | {"PYTHONPATH": str(ROOT / "tests")}
    result = subprocess.run([sys.executable, "-m", "pytest", "-p", "conftest", "-p", "no:cacheprovider", "-q",
                             str(test)], capture_output=True, text=True, timeout=300, cwd=tmp_path, env=env)
    assert result.returncode == 0 and "1 passed" in result.stdout, result.stdout[-3000:]


def test_render_tests_carry_the_egl_marker_and_parts_name_their_apt_line() -> None:
    """A test that renders (an rgb_array env or demo cameras) without the marker would fail, not skip, where
    EGL is missing."""
    this = "test_render_tests_carry_the_egl_marker_and_parts_name_their_apt_line"  # its own text names rgb_array
    for path in sorted((ROOT / "tests").glob("test_*.py")):
        for node in ast.parse(path.read_text()).body:
            if not isinstance(node, ast.FunctionDef) or node.name == this:
                continue
            source = ast.unparse(node)
            marks = {ast.unparse(d) for d in node.decorator_list}
            if "rgb_array" in source or "cameras=True" in source:
                assert "pytest.mark.needs_egl" in marks, f"{path.name}::{node.name} renders without needs_egl"
    for part in SYSTEM_PARTS:
        assert part.apt.startswith("sudo apt-get install "), part


# -- B: the MuJoCo pin -------------------------------------------------------------------------------------------
def test_mujoco_pin_excludes_4_0_0_and_admits_the_installed_version() -> None:
    deps = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["dependencies"]
    spec = next(Requirement(d) for d in deps if Requirement(d).name == "mujoco").specifier
    assert "4.0.0" not in spec  # its sparse Cholesky gave the Newton solver a wrong factor
    assert "4.0.1" in spec and "3.10.0" in spec and "4.1.0" not in spec
    assert importlib.metadata.version("mujoco") in spec


# -- 17: robot builds too small for train-il ---------------------------------------------------------------------
def test_min_demos_is_the_smallest_set_with_every_split() -> None:
    assert min(split_sizes(MIN_DEMOS)) > 0 and min(split_sizes(MIN_DEMOS - 1)) == 0
    for n in (1, 3, MIN_DEMOS, 10, 225):
        assert tuple(len(s) for s in splits(n, 0).values()) == split_sizes(n)


@pytest.mark.parametrize("builder", ["box_push", "pick"])
def test_too_few_demos_are_refused_before_building(builder: str, tmp_path: Path) -> None:
    with pytest.raises(ValueError, match=rf"--num-demos\) must be >= {MIN_DEMOS}.*valid and test splits empty"):
        build_robot_demos(builder, tmp_path / "out", num_demos=1)
    assert not (tmp_path / "out").exists()  # refused before the output folder was locked and any demo ran


@pytest.mark.parametrize("command", ["box-push", "pick"])
def test_cli_refuses_too_few_demos_in_one_line(command: str, tmp_path: Path) -> None:
    result = run("-m", "cli", "build-dataset", command, "--out", str(tmp_path / "out"), "--num-demos", "1",
                 "--quiet")
    assert result.returncode == 1 and result.stderr.count("\n") == 1, result.stderr
    assert result.stderr.startswith("mpil: error: ") and f"--num-demos) must be >= {MIN_DEMOS}" in result.stderr


def test_small_sets_stay_available_when_asked_for(tmp_path: Path) -> None:
    """Replay, export and determinism tests need no training splits."""
    data = build_robot_demos("box_push", tmp_path / "one", num_demos=1, progress=False, allow_empty_splits=True)
    assert data.exists()


# -- 18: min_var and jitter of the Gaussian likelihoods ----------------------------------------------------------
@pytest.fixture(scope="module")
def gaussian() -> tuple[ProDMP, torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    g = torch.Generator().manual_seed(0)
    mp = ProDMP(num_dof=2, num_basis=4, tau=1.0, init_pos_in_params=True)
    times = torch.linspace(0.0, 1.0, 21)  # s
    mean = torch.randn(mp.num_params, generator=g)
    chol = torch.eye(mp.num_params) * 0.1
    traj = torch.randn(21, 2, generator=g)
    return mp, traj, mean, chol, times, random_time_pairs(21, 5, g)


@pytest.mark.parametrize("name", ["min_var", "jitter"])
@pytest.mark.parametrize("value", [-1.0, float("nan"), float("inf")])
def test_negative_regularisers_name_themselves(gaussian, name: str, value: float) -> None:
    mp, traj, mean, chol, times, pairs = gaussian
    with pytest.raises(ValueError, match=rf"^{name} must be a finite number >= 0, got"):
        mp.pairwise_nll(traj, mean, chol, times, pairs, **{name: value})
    with pytest.raises(ValueError, match=rf"^{name} must be"):
        mp.pair_marginals(mean, chol, times, pairs, **{name: value})
    with pytest.raises(ValueError, match=rf"^{name} must be"):
        mp.log_prob(traj, mean, chol, times, **{name: value})


def test_zero_regularisers_stay_allowed(gaussian) -> None:
    mp, traj, mean, chol, times, pairs = gaussian
    assert torch.isfinite(mp.pairwise_nll(traj, mean, chol, times, pairs, jitter=0.0, min_var=0.0))
