"""Shared test helpers: an independent high-accuracy DMP reference solved with scipy; a bandit collector killed
mid-run (`interrupted`, for the RL exact-resume tests); the optional system parts (FFmpeg for torchcodec, EGL for
MuJoCo's offscreen renderer): the run names the missing ones in its header and skips the tests that need them
(markers `needs_ffmpeg`, `needs_egl`), naming the apt line."""

from __future__ import annotations

import ctypes
import functools
import importlib.util
import os
import signal
import subprocess
import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
import torch
from scipy.integrate import solve_ivp

# As `mpil.envs` does, before any test module imports MuJoCo (which reads MUJOCO_GL once, at its import): a test
# file that imports mujoco before mpil.envs then renders headless too
if not os.environ.get("DISPLAY"):
    os.environ.setdefault("MUJOCO_GL", "egl")


def dmp_ode_reference(mp, params: torch.Tensor, t_b: float, y_b, v_b, times) -> tuple[np.ndarray, np.ndarray]:
    """Solve tau^2 y'' = alpha (alpha/4 (g - y) - tau y') + x phi(x)^T w with DOP853 (rtol 1e-11).

    Uses only the phase and RBF objects of `mp` for the forcing term, not its basis tables.
    `params` is one flat parameter vector in the DoF-major layout [w_1..w_B, g] per DoF.
    """
    d, b = mp.num_dof, mp.num_basis
    blocks = params.detach().double().reshape(d, b + 1)
    w = blocks[:, :b].numpy()
    g = blocks[:, b].numpy()
    alpha, tau = mp.alpha, mp.tau

    def rhs(t, z):
        y, v = z[:d], z[d:]
        x = mp.phase(torch.tensor(t, dtype=torch.float64))
        force = w @ (x * mp.rbf(x)).numpy()
        return np.concatenate([v, (alpha * (alpha / 4 * (g - y) - tau * v) + force) / tau**2])

    times = np.asarray(times, dtype=np.float64)
    sol = solve_ivp(rhs, (t_b, float(times[-1])), np.concatenate([np.asarray(y_b), np.asarray(v_b)]),
                    method="DOP853", rtol=1e-11, atol=1e-13, t_eval=times, dense_output=False)
    assert sol.success, sol.message
    return sol.y[:d].T, sol.y[d:].T


def default_sigint() -> None:
    """`preexec_fn` for a child a test interrupts: SIGINT back to its default action. A test run started in the
    background of a shell (`make test &`) inherits SIGINT ignored, and Python then installs no KeyboardInterrupt
    handler, so the child would never see the Ctrl-C the test sends."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


@pytest.fixture
def generator() -> torch.Generator:
    return torch.Generator().manual_seed(1234)


@pytest.fixture
def interrupted() -> type:
    """The class `Interrupted(mp, stop)`: the bandit collector (`mpil.rl.rollout.BanditCollector`) killed with a
    KeyboardInterrupt during its `stop`-th collect, as Ctrl-C stops a run (the exact-resume tests)."""
    from mpil.rl.rollout import BanditCollector

    class Interrupted(BanditCollector):
        def __init__(self, mp, stop: int) -> None:
            super().__init__(mp)
            self.calls, self.stop = 0, stop

        def collect(self, seeds, act):
            self.calls += 1
            if self.calls == self.stop:
                raise KeyboardInterrupt
            return super().collect(seeds, act)

    return Interrupted


# -- optional system parts (each checked once a run: the header and every skip read the same answer) -------------
@functools.cache
def torchcodec_finds_ffmpeg() -> bool:
    """Whether one of torchcodec's builds (FFmpeg majors 8 to 4) loads, as torchcodec loads it: dlopen of its core
    library, whose FFmpeg sonames the loader resolves, next to the torch libraries already in this process.

    torchcodec itself is not imported: a failed import prints its ~100-line traceback.
    """
    spec = importlib.util.find_spec("torchcodec")
    if spec is None or not spec.submodule_search_locations:
        return False
    root = Path(spec.submodule_search_locations[0])  # torch, imported above, holds the libtorch it links
    for major in (8, 7, 6, 5, 4):
        try:
            ctypes.CDLL(str(root / f"libtorchcodec_core{major}.so"))
            return True
        except OSError:  # that FFmpeg major's libraries (libavutil.so.N, ...) are not installed
            continue
    return False


@functools.cache
def mujoco_renders() -> bool:
    """Whether MuJoCo renders an offscreen frame with the GL backend of the tests (MUJOCO_GL, set above).

    In a subprocess: a failed GL start may abort the process.
    """
    code = ("import mujoco; m = mujoco.MjModel.from_xml_string('<mujoco/>'); r = mujoco.Renderer(m, 8, 8); "
            "r.update_scene(mujoco.MjData(m)); r.render()")
    try:
        return subprocess.run([sys.executable, "-c", code], capture_output=True, timeout=120).returncode == 0
    except subprocess.TimeoutExpired:
        return False


@dataclass(frozen=True)
class SystemPart:
    """An optional system part that `make test` does not install (the README's apt line does)."""

    marker: str
    what: str
    apt: str
    present: Callable[[], bool]


SYSTEM_PARTS = (
    SystemPart("needs_ffmpeg", "FFmpeg's shared libraries (4 to 8) for torchcodec", "sudo apt-get install ffmpeg",
               torchcodec_finds_ffmpeg),
    SystemPart("needs_egl", "EGL with Mesa for MuJoCo's offscreen renderer",
               "sudo apt-get install libegl1 libegl-mesa0 libgl1-mesa-dri libopengl0 libglvnd0 libgbm1",
               mujoco_renders),
)
# The tests that render, marked here since their files do not carry the marker yet (node ids without parameters)
def pytest_report_header(config: pytest.Config) -> str:
    missing = [p for p in SYSTEM_PARTS if not p.present()]
    if not missing:
        return "optional system parts: all found (" + "; ".join(p.what for p in SYSTEM_PARTS) + ")"
    return ("missing optional system parts, their tests are skipped: "
            + "; ".join(f"{p.what} (`{p.apt}`)" for p in missing))


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Skip the tests of missing parts (a skip marker, so that the report names the test's line)."""
    for item in items:
        for part in SYSTEM_PARTS:
            if item.get_closest_marker(part.marker) and not part.present():
                item.add_marker(pytest.mark.skip(reason=f"needs {part.what}, which this machine lacks: {part.apt}"))
