"""The MP layer (Fig. 3.4, gray "ProDMPs" node): a Gaussian over parameters -> trajectory distributions.

Decoders work in normalised units; the head maps them to the primitive's parameters with a fixed affine map
theta = loc + scale * raw (buffers, saved in checkpoints, set from the training data with `fit_normalization`),
so a 54-dim ProDMP vector whose weights are O(10^3) px is O(1) for the network.

Initial conditions (the boundary state at t_b):
* ``init="predicted"`` (digits): the start point y_b is part of the parameters, [y_b (D), (w, g) per DoF], the
  layout of ``ProDMP(..., init_pos_in_params=True)``; it starts at rest at t = 0.
* ``init="given"`` (robots): the current state (t_b, y_b, dy_b/dt) is passed in as a `BoundaryState`.
A predicted-start model can still replan from a given state: the head then uses the marginal of the
(w, g) block and a ProDMP conditioned on that state, so position and velocity are continuous at t_b.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Literal, NamedTuple

import torch
from torch import Tensor, nn

from mpil.mp import DMP, LinearMP, ProDMP, ProMP, Trajectory
from mpil.gaussian import add_jitter
from mpil.models.decoders import ParamGaussian


Primitive = ProMP | ProDMP | DMP


class BoundaryState(NamedTuple):
    """State the trajectory must start from: time (...,) in s, position and velocity (..., D)."""

    time: Tensor
    pos: Tensor
    vel: Tensor


@dataclass(frozen=True)
class MPSpec:
    """Which movement primitive, with its hyperparameters (digits: Sec. 3.5.2 / Table A.1).

    kind: "prodmp" (closed form), "promp" (no dynamics, no initial conditions) or "dmp" (numerically
    integrated, NN-DMP baseline; mean only). init: "predicted" or "given" (see module doc; ProMP only
    "predicted": its start is whatever its weights give). dmp_method: "euler" or "rk4" for kind "dmp".
    """

    kind: Literal["prodmp", "promp", "dmp"] = "prodmp"
    num_dof: int = 2
    num_basis: int = 25
    tau: float = 3.0
    alpha: float = 25.0
    alpha_phase: float = 2.0
    basis_width: float = 2.0
    init: Literal["predicted", "given"] = "predicted"
    dmp_method: Literal["euler", "rk4"] = "euler"

    def __post_init__(self) -> None:
        if self.kind not in ("prodmp", "promp", "dmp"):
            raise ValueError(f"mp kind must be 'prodmp', 'promp' or 'dmp', got {self.kind!r}")
        if self.init not in ("predicted", "given"):
            raise ValueError(f"mp init must be 'predicted' or 'given', got {self.init!r}")
        if self.kind == "promp" and self.init == "given":
            raise ValueError("mp init='given' needs initial-condition terms, which a ProMP lacks; use 'prodmp'")


def _prodmp(spec: MPSpec, init_pos_in_params: bool) -> ProDMP:
    return ProDMP(spec.num_dof, spec.num_basis, tau=spec.tau, alpha=spec.alpha, alpha_phase=spec.alpha_phase,
                  basis_width=spec.basis_width, init_pos_in_params=init_pos_in_params)


class MPHead(nn.Module):
    """Parameter Gaussian (normalised) -> trajectories via `mpil.mp`; see the module doc."""

    loc: Tensor  # buffers
    scale: Tensor
    mp: Primitive
    fitter: ProMP | ProDMP

    def __init__(self, spec: MPSpec) -> None:
        super().__init__()
        self.spec = spec
        self.num_dof = spec.num_dof
        predicted = spec.init == "predicted"
        self.predicts_start = predicted and spec.kind != "promp"
        if spec.kind == "promp":
            self.mp = ProMP(spec.num_dof, spec.num_basis, tau=spec.tau, basis_width=spec.basis_width)
            self.fitter = self.mp
        elif spec.kind == "prodmp":
            self.mp = _prodmp(spec, predicted)
            self.fitter = self.mp
        else:  # same ODE and parameter layout as ProDMP, so ProDMP fits give DMP parameters
            self.mp = DMP(spec.num_dof, spec.num_basis, tau=spec.tau, alpha=spec.alpha,
                          alpha_phase=spec.alpha_phase, basis_width=spec.basis_width)
            self.fitter = _prodmp(spec, predicted)
        # a ProDMP without the start point in its parameters, for replanning from a given state
        self.mp_state = _prodmp(spec, False) if spec.kind == "prodmp" and predicted else None
        self.num_params = self.fitter.num_params
        self.register_buffer("loc", torch.zeros(self.num_params))
        self.register_buffer("scale", torch.ones(self.num_params))

    @property
    def is_linear(self) -> bool:
        """Whether the head has a Gaussian trajectory distribution (ProDMP, ProMP) rather than a mean only."""
        return self.spec.kind != "dmp"

    # -- normalisation --------------------------------------------------------------------------------------
    def fit_normalization(self, times: Tensor, trajs: Tensor, min_scale: float = 1e-6) -> Tensor:
        """Set loc/scale to the mean/std of the parameters fitted (ridge) to demos `trajs` (N, T, D).

        A predicted start is at rest, so the fit then pins the initial velocity to zero as the model does.
        Returns the fitted parameters (N, P).
        """
        rest: dict[str, Any] = ({"init_vel": trajs.new_zeros(trajs.shape[0], self.num_dof)} if self.predicts_start
                                else {})
        params = self.fitter.fit(times.to(trajs.dtype), trajs, **rest)
        self.loc.copy_(params.mean(0))
        self.scale.copy_(params.std(0).clamp(min=min_scale))
        return params

    def denormalize(self, raw: ParamGaussian) -> ParamGaussian:
        """Normalised decoder outputs -> parameters of the primitive (mean (..., P), chol (..., P, P))."""
        mean = self.loc + self.scale * raw.mean
        chol = None if raw.chol is None else self.scale[:, None] * raw.chol
        return ParamGaussian(mean, chol)

    # -- the primitive for a given boundary ------------------------------------------------------------------
    def resolve(self, params: ParamGaussian, state: BoundaryState | None
                ) -> tuple[Primitive, ParamGaussian, dict[str, Any]]:
        """The primitive, parameter Gaussian and initial-condition kwargs that produce the trajectory."""
        if state is None:
            if self.spec.init == "given":
                raise ValueError("state (BoundaryState) is required: this head has init='given'")
            return self.mp, params, {}
        if self.spec.kind == "promp":  # no initial-condition terms: a replan switches to the new prediction
            return self.mp, params, {}
        init = {"init_time": state.time, "init_pos": state.pos, "init_vel": state.vel}
        if not self.predicts_start:
            return self.mp, params, init
        d = self.num_dof
        chol = params.chol
        if chol is not None:  # marginal of the (w, g) block: rows d: of L give its covariance
            rows = chol[..., d:, :]
            chol = torch.linalg.cholesky(add_jitter(rows @ rows.transpose(-1, -2), 0.0, 1e-12))
        if self.spec.kind == "dmp":
            return self.mp, ParamGaussian(params.mean[..., d:], None), init
        assert self.mp_state is not None  # built for every predicted-start ProDMP head
        return self.mp_state, ParamGaussian(params.mean[..., d:], chol), init

    def trajectory(self, params: ParamGaussian, times: Tensor, state: BoundaryState | None = None) -> Tensor:
        """Mean trajectory (..., T, D). For kind "dmp", times[0] must be the boundary time (0 without state)."""
        mp, params, init = self.resolve(params, state)
        if self.spec.kind == "dmp":
            assert isinstance(mp, DMP)
            mean = params.mean
            if state is None:  # [y_b, (w, g)...] or, with init="given", handled by resolve
                init = {"init_pos": mean[..., :self.num_dof]}
                mean = mean[..., self.num_dof:]
            return mp.trajectory(mean, times, init_pos=init["init_pos"], init_vel=init.get("init_vel"),
                                 method=self.spec.dmp_method).pos
        return mp.trajectory(params.mean, times, **init).pos

    def sample(self, params: ParamGaussian, times: Tensor, num_samples: int, state: BoundaryState | None = None,
               generator: torch.Generator | None = None) -> Trajectory:
        """Trajectory samples (..., S, T, D): sample the parameters, then map them (Sec. 3.5.2)."""
        mp, params, init = self.linear_params(params, state)
        assert params.chol is not None  # linear_params checked it
        return mp.sample(params.mean, params.chol, times, num_samples, generator=generator, **init)

    def linear_params(self, params: ParamGaussian, state: BoundaryState | None
                      ) -> tuple[LinearMP[Any], ParamGaussian, dict[str, Any]]:
        """As `resolve`, for the Gaussian operations: raises unless the head has a trajectory distribution."""
        if not self.is_linear or params.chol is None:
            raise ValueError("this model has no parameter covariance (a DMP head or a mean-only decoder), so "
                             "it has no trajectory distribution")
        mp, params, init = self.resolve(params, state)
        assert isinstance(mp, LinearMP)  # is_linear: not a DMP
        return mp, params, init
