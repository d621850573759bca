"""The MP layer (Fig. 3.4, gray "ProDMPs" node): a Gaussian over parameters -> trajectory distributions.

Decoders work in normalised units; the head maps them to the primitive's parameters with a fixed affine map
theta = loc + scale * raw (buffers, saved in checkpoints, set from the training data with `fit_normalization`),
so a 54-dim ProDMP vector whose weights are O(10^3) px is O(1) for the network.

Where a trajectory starts (its boundary state, `mpil.mp.BoundaryState`):
* ``init="predicted"`` (digits): the start position is part of the parameters, [init_pos (D), (w, g) per DoF],
  the layout of ``ProDMP(..., init_pos_in_params=True)``; it starts at rest at t = 0.
* ``init="given"`` (robots): the current state (init_time, init_pos, init_vel) is passed in.
A predicted-start model can still replan from a given state: the head then uses the marginal of the
(w, g) block and a ProDMP conditioned on that state, so position and velocity are continuous at init_time.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Literal

import torch
from torch import Tensor, nn

from mpil.mp import DMP, BoundaryState, LinearMP, ProDMP, ProMP, Trajectory
from mpil.gaussian import add_jitter
from mpil.models.decoders import ParamGaussian


Primitive = ProMP | ProDMP | DMP


@dataclass(frozen=True)
class MPSpec:
    """Which movement primitive, with its hyperparameters: the `mp` section of the IL and the RL configs (digits:
    Sec. 3.5.2 / Table A.1; box pushing and hopper: Tables B.1, C.2).

    kind: "prodmp" (closed form), "promp" (no dynamics, no initial conditions) or "dmp" (numerically
    integrated, NN-DMP baseline; mean only). num_dof: the primitive's DoF (the RL task's actuated joints).
    num_basis, tau (s), alpha, alpha_phase, basis_width: `mpil.mp.ProDMP`'s. init: "predicted" or "given"
    (see module doc; ProMP only "predicted": its start is whatever its weights give; RL: "given"). dmp_method:
    "euler" or "rk4" for kind "dmp". weights_scale, goal_scale, auto_scale_basis, relative_goal: the parameter
    scaling and goal convention of `mpil.mp.ProDMP` (the RL policy's O(1) outputs; off for IL, whose head
    normalises its parameters with the data's statistics).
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
    weights_scale: float = 1.0
    goal_scale: float = 1.0
    auto_scale_basis: bool = False
    relative_goal: bool = False

    def __post_init__(self) -> None:
        if self.kind not in ("prodmp", "promp", "dmp"):
            raise ValueError(f"mp kind must be 'prodmp', 'promp' or 'dmp', got {self.kind!r}")
        if self.init not in ("predicted", "given"):
            raise ValueError(f"mp init must be 'predicted' or 'given', got {self.init!r}")
        if self.kind == "promp" and self.init == "given":
            raise ValueError("mp init='given' needs initial-condition terms, which a ProMP lacks; use 'prodmp'")
        for name in ("num_dof", "num_basis"):
            if getattr(self, name) < 1:
                raise ValueError(f"mp.{name} must be >= 1, got {getattr(self, name)}")
        for name in ("tau", "alpha", "alpha_phase", "basis_width", "weights_scale", "goal_scale"):
            if not (math.isfinite(getattr(self, name)) and getattr(self, name) > 0):
                raise ValueError(f"mp.{name} must be > 0, got {getattr(self, name)}")
        if self.kind != "prodmp" and self.auto_scale_basis:
            raise ValueError(f"mp.auto_scale_basis is for kind 'prodmp', got kind {self.kind!r}")
        if self.kind == "promp" and (self.relative_goal or self.goal_scale != 1.0):
            raise ValueError("mp.relative_goal and mp.goal_scale need a goal, which a ProMP lacks")


def make_prodmp(spec: MPSpec, *, duration: float | None = None, init_pos_in_params: bool = False) -> ProDMP:
    """The ProDMP of `spec` (whatever its kind: a DMP head fits its parameters with it) covering `duration` s
    (default: tau); `init_pos_in_params` puts the start position in front of the parameters."""
    if duration is not None and spec.tau > duration + 1e-9:
        raise ValueError(f"mp.tau ({spec.tau} s) must not exceed the episode's duration ({duration} s)")
    return ProDMP(spec.num_dof, spec.num_basis, tau=spec.tau, alpha=spec.alpha, alpha_phase=spec.alpha_phase,
                  duration=duration, basis_width=spec.basis_width, weights_scale=spec.weights_scale,
                  goal_scale=spec.goal_scale, auto_scale_basis=spec.auto_scale_basis,
                  relative_goal=spec.relative_goal, init_pos_in_params=init_pos_in_params)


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
            self.mp = ProMP(spec.num_dof, spec.num_basis, tau=spec.tau, basis_width=spec.basis_width,
                            weights_scale=spec.weights_scale)
            self.fitter = self.mp
        elif spec.kind == "prodmp":
            self.mp = make_prodmp(spec, init_pos_in_params=predicted)
            self.fitter = self.mp
        else:  # same ODE and parameter layout as ProDMP, so ProDMP fits give DMP parameters
            self.mp = DMP(spec.num_dof, spec.num_basis, tau=spec.tau, alpha=spec.alpha,
                          alpha_phase=spec.alpha_phase, basis_width=spec.basis_width,
                          weights_scale=spec.weights_scale, goal_scale=spec.goal_scale,
                          relative_goal=spec.relative_goal)
            self.fitter = make_prodmp(spec, init_pos_in_params=predicted)
        # a ProDMP without the start point in its parameters, for replanning from a given state
        self.mp_state = make_prodmp(spec) if spec.kind == "prodmp" and predicted else None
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
        init: dict[str, Any] = state._asdict()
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
            if state is None:  # [init_pos, (w, g)...] or, with init="given", handled by resolve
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
