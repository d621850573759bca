"""Shared test helpers: an independent high-accuracy DMP reference solved with scipy."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from scipy.integrate import solve_ivp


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


@pytest.fixture
def generator() -> torch.Generator:
    return torch.Generator().manual_seed(1234)
