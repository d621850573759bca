"""Gaussian machinery shared by every movement primitive whose trajectory is linear in its parameters.

ProMP and ProDMP both write one DoF d at time t as

    y_d(t) = G(t)^T theta_d + o_d(t),

with a feature row G(t) (the same for every DoF), the parameter block theta_d of that DoF and an offset o_d(t)
(the initial-condition terms of ProDMP; zero for ProMP). A Gaussian over the flat parameter vector,
N(mean, chol chol^T), therefore induces a Gaussian over trajectories, and every operation below works on the
factor A(t) = G(t)^T chol_d, never on a dense (D*T) x (D*T) covariance or a block-diagonal basis.

Shapes are batch-first with any leading batch dims, time before DoF: times (..., T), positions (..., T, D),
flat parameters (..., P), Cholesky factors (..., P, P).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, NamedTuple

import torch
from torch import Tensor, nn

from mpil.gaussian import add_jitter, gaussian_log_prob
from mpil.mp._checks import (check_count, check_indices, check_nonnegative, check_same_dtype, check_times,
                             check_trailing)


class Trajectory(NamedTuple):
    """Positions and velocities (..., T, D) in the units of the space and per second; `acc` when asked for."""

    pos: Tensor
    vel: Tensor
    acc: Tensor | None = None


class BoundaryState(NamedTuple):
    """The state a ProDMP starts from, the boundary condition (t_b, y_b, dy_b/dt) of Eqs. (3.16, 3.17): time
    init_time in s (a number or (...,)), position init_pos and velocity init_vel (..., D) in units and units/s.

    Its fields are the keyword arguments of the primitives' methods, so `mp.trajectory(params, times,
    **state._asdict())` starts the trajectory there; a replanning step starts from the executed state."""

    init_time: Tensor
    init_pos: Tensor
    init_vel: Tensor


class Features(NamedTuple):
    """The affine map from per-DoF parameters to positions and velocities at T times.

    pos_basis, vel_basis: (..., T, K') feature rows G(t) and dG/dt; pos_offset, vel_offset: (..., T, D).
    """

    pos_basis: Tensor
    vel_basis: Tensor
    pos_offset: Tensor
    vel_offset: Tensor


def random_time_pairs(num_times: int, num_points: int = 10, generator: torch.Generator | None = None,
                      device: torch.device | str | None = None) -> Tensor:
    """All unordered pairs of `num_points` distinct, sorted random time indices out of `num_times`.

    This is the pair set of the pairwise-time NLL used for imitation learning (Sec. 3.4): 10 points give 45
    pairs. Returns a LongTensor (num_points * (num_points - 1) / 2, 2). Redraw it every batch.
    """
    if not 2 <= num_points <= num_times:
        raise ValueError(f"num_points must be in [2, num_times={num_times}], got {num_points}")
    points = torch.randperm(num_times, generator=generator)[:num_points].sort().values
    first, second = torch.triu_indices(num_points, num_points, offset=1)
    return torch.stack([points[first], points[second]], -1).to(device)


def _grid(times: Any) -> Tensor:
    """The time tensor of `times`, given as a tensor or as a basis evaluated on it (ProDMP's TimeBasis); anything
    else passes through, for the checks to refuse."""
    return getattr(times, "times", times)


def _check_regularisers(jitter: float, min_var: float) -> tuple[float, float]:
    """The covariance regularisers of `add_jitter`, each a finite number >= 0: a negative one can make the
    covariance indefinite, and its Cholesky factor then fails with a LinAlgError that names neither."""
    return check_nonnegative("jitter", jitter), check_nonnegative("min_var", min_var)


def take_times(values: Tensor, index: Tensor, event_dims: int = 0) -> Tensor:
    """Select entries along the time axis: values (..., T, *event) at index (..., M) -> (..., M, *event).

    Batch dims of `values` and `index` broadcast.
    """
    split = values.dim() - 1 - event_dims
    event = values.shape[split + 1:]
    batch = torch.broadcast_shapes(values.shape[:split], index.shape[:-1])
    values = values.expand(*batch, *values.shape[split:])
    m = index.shape[-1]
    index = index.expand(*batch, m).reshape(*batch, m, *([1] * event_dims)).expand(*batch, m, *event)
    return torch.gather(values, len(batch), index)


class LinearMP[BasisT](nn.Module):
    """Base class: subclasses define `num_dof`, `num_params`, the index map `dof_index`, `features` and `fit`.

    `dof_index` (D, K') maps each DoF's K' parameters to their positions in the flat vector, so Gaussians are
    always given in the flat layout the user sees and regrouped per DoF here. `times` is a tensor (..., T) in s
    or, where a subclass evaluates its basis ahead, that basis (BasisT: ProDMP's TimeBasis; ProMP takes tensors
    only, LinearMP[Tensor]). Initial conditions, where the subclass has them (ProDMP): init_time in s (a number
    or (...,)), init_pos (..., D), init_vel (..., D) in units/s.
    """

    num_dof: int
    num_params: int
    dof_index: Tensor
    fit: Callable[..., Tensor]

    def features(self, times: Tensor | BasisT, init_time: Tensor | float = 0.0, init_pos: Tensor | None = None,
                 init_vel: Tensor | None = None) -> Features:  # pragma: no cover
        raise NotImplementedError

    # -- layout -------------------------------------------------------------------------------------------
    def _check_gaussian(self, mean: Tensor | None, chol: Tensor, times: Tensor | BasisT) -> None:
        """Shapes of the parameter Gaussian; it shares the dtype of `times` (a tensor or a TimeBasis)."""
        p = self.num_params
        check_trailing("chol", chol, (p, p), f"(..., {p}, {p})")
        if mean is not None:
            check_trailing("mean", mean, (p,), f"(..., {p})")
        check_same_dtype(mean=mean, chol=chol, times=_grid(times))

    def _per_dof(self, flat: Tensor) -> Tensor:
        """(..., P) -> (..., D, K')."""
        return flat[..., self.dof_index]

    def _chol_per_dof(self, chol: Tensor) -> Tensor:
        """Rows of a (..., P, P) factor regrouped per DoF: (..., D, K', P)."""
        return chol[..., self.dof_index, :]

    # -- trajectory distribution ---------------------------------------------------------------------------
    def _linear_mean(self, params: Tensor, feats: Features) -> Trajectory:
        theta = self._per_dof(params)
        pos = torch.einsum("...tk,...dk->...td", feats.pos_basis, theta) + feats.pos_offset
        vel = torch.einsum("...tk,...dk->...td", feats.vel_basis, theta) + feats.vel_offset
        return Trajectory(pos, vel)

    def _factor(self, chol: Tensor, basis: Tensor) -> Tensor:
        """A with A A^T = trajectory covariance: (..., T, D, P)."""
        return torch.einsum("...tk,...dkp->...tdp", basis, self._chol_per_dof(chol))

    def cov(self, chol: Tensor, times: Tensor | BasisT, *, velocity: bool = False, init_time: Tensor | float = 0.0,
            init_pos: Tensor | None = None, init_vel: Tensor | None = None) -> Tensor:
        """Full trajectory covariance (..., T, D, T, D) of positions (or velocities with `velocity=True`).

        Reshape to (..., T*D, T*D) for a time-major matrix. Costs O(T^2 D^2 P); prefer `std` or
        `pair_marginals` when the full matrix is not needed.
        """
        self._check_gaussian(None, chol, times)
        feats = self.features(times, init_time, init_pos, init_vel)
        a = self._factor(chol, feats.vel_basis if velocity else feats.pos_basis)
        return torch.einsum("...tdp,...sep->...tdse", a, a)

    def std(self, chol: Tensor, times: Tensor | BasisT, *, velocity: bool = False, init_time: Tensor | float = 0.0,
            init_pos: Tensor | None = None, init_vel: Tensor | None = None) -> Tensor:
        """Per-step standard deviation (..., T, D), in O(T D P K') without any covariance matrix."""
        self._check_gaussian(None, chol, times)
        feats = self.features(times, init_time, init_pos, init_vel)
        a = self._factor(chol, feats.vel_basis if velocity else feats.pos_basis)
        return a.pow(2).sum(-1).sqrt()

    def step_marginals(self, mean: Tensor, chol: Tensor, times: Tensor | BasisT, *, init_time: Tensor | float = 0.0,
                       init_pos: Tensor | None = None, init_vel: Tensor | None = None) -> tuple[Tensor, Tensor]:
        """Per-step Gaussians over positions: means (..., T, D) and DoF covariances (..., T, D, D)."""
        self._check_gaussian(mean, chol, times)
        feats = self.features(times, init_time, init_pos, init_vel)
        a = self._factor(chol, feats.pos_basis)
        return self._linear_mean(mean, feats).pos, a @ a.transpose(-1, -2)

    def pair_marginals(self, mean: Tensor, chol: Tensor, times: Tensor, pairs: Tensor, *,
                       init_time: Tensor | float = 0.0, init_pos: Tensor | None = None,
                       init_vel: Tensor | None = None, jitter: float = 1e-6, min_var: float = 1e-8
                       ) -> tuple[Tensor, Tensor]:
        """Joint Gaussian of the positions at K time pairs.

        Args:
            times: (..., T) time grid (s); pairs: LongTensor (..., K, 2) of indices into it.
            jitter, min_var: per-element regulariser added to each pair covariance (see `add_jitter`).

        Returns:
            mean (..., K, 2D) and covariance (..., K, 2D, 2D), ordered [y(t_a) (D), y(t_b) (D)].
            Only the 2K selected times are evaluated.
        """
        self._check_gaussian(mean, chol, times)
        check_times("times", times)
        jitter, min_var = _check_regularisers(jitter, min_var)
        if pairs.dtype not in (torch.int32, torch.int64) or pairs.shape[-1] != 2:
            raise ValueError(f"pairs must be an integer tensor of shape (..., K, 2), got {tuple(pairs.shape)} "
                             f"{pairs.dtype}")
        check_indices("pairs", pairs, times.shape[-1])
        k = pairs.shape[-2]
        sel = take_times(times, pairs.flatten(-2))
        feats = self.features(sel, init_time, init_pos, init_vel)
        m = self._linear_mean(mean, feats).pos  # (..., 2K, D)
        a = self._factor(chol, feats.pos_basis)  # (..., 2K, D, P)
        d, p = self.num_dof, a.shape[-1]
        m = m.reshape(*m.shape[:-2], k, 2 * d)
        a = a.reshape(*a.shape[:-3], k, 2 * d, p)
        return m, add_jitter(a @ a.transpose(-1, -2), jitter, min_var)

    def pairwise_nll(self, traj: Tensor, mean: Tensor, chol: Tensor, times: Tensor, pairs: Tensor, *,
                     init_time: Tensor | float = 0.0, init_pos: Tensor | None = None,
                     init_vel: Tensor | None = None, jitter: float = 1e-6, min_var: float = 1e-8) -> Tensor:
        """Pairwise-time negative log-likelihood (Eq. 3.22 / 4.4) of observed trajectories.

        -1/K sum_k log N(y(t_k), y(t'_k) | pair marginal), per batch element: returns (...,). Keeps the
        temporal correlation a per-step likelihood loses, at O(K (2D)^3) instead of O((TD)^3).

        Args:
            traj: observed positions (..., T, D) on the grid `times`; pairs: (..., K, 2) indices into T.
        """
        d = self.num_dof
        check_trailing("traj", traj, (None, d), f"(..., T, {d})")
        check_same_dtype(traj=traj, mean=mean)
        m, c = self.pair_marginals(mean, chol, times, pairs, init_time=init_time, init_pos=init_pos,
                                   init_vel=init_vel, jitter=jitter, min_var=min_var)
        obs = take_times(traj, pairs.flatten(-2), event_dims=1)
        obs = obs.reshape(*obs.shape[:-2], pairs.shape[-2], 2 * d)
        return -gaussian_log_prob(obs, m, torch.linalg.cholesky(c)).mean(-1)

    def log_prob(self, traj: Tensor, mean: Tensor, chol: Tensor, times: Tensor | BasisT, *,
                 init_time: Tensor | float = 0.0, init_pos: Tensor | None = None, init_vel: Tensor | None = None,
                 jitter: float = 1e-6, min_var: float = 1e-8) -> Tensor:
        """Exact log-likelihood (...,) of whole trajectories (..., T, D) under the full (TD x TD) Gaussian.

        O((TD)^3): meant for evaluation and short trajectories; train with `pairwise_nll`.
        """
        self._check_gaussian(mean, chol, times)
        jitter, min_var = _check_regularisers(jitter, min_var)
        d = self.num_dof
        check_trailing("traj", traj, (None, d), f"(..., T, {d})")
        check_same_dtype(traj=traj, mean=mean)
        feats = self.features(times, init_time, init_pos, init_vel)
        m = self._linear_mean(mean, feats).pos
        a = self._factor(chol, feats.pos_basis)
        a = a.reshape(*a.shape[:-3], -1, a.shape[-1])
        c = add_jitter(a @ a.transpose(-1, -2), jitter, min_var)
        flat = lambda y: y.reshape(*y.shape[:-2], -1)  # noqa: E731  (time-major flattening)
        return gaussian_log_prob(flat(traj), flat(m), torch.linalg.cholesky(c))

    def sample(self, mean: Tensor, chol: Tensor, times: Tensor | BasisT, num_samples: int = 1, *,
               init_time: Tensor | float = 0.0, init_pos: Tensor | None = None, init_vel: Tensor | None = None,
               generator: torch.Generator | None = None) -> Trajectory:
        """Reparameterised samples: theta = mean + chol eps, mapped through `trajectory`.

        Returns positions and velocities (..., num_samples, T, D); differentiable in mean and chol. Initial
        conditions broadcast against the batch dims (...), not the sample dim.
        """
        self._check_gaussian(mean, chol, times)
        num_samples = check_count("num_samples", num_samples)
        eps = torch.randn(*chol.shape[:-1], num_samples, generator=generator, dtype=chol.dtype,
                          device=chol.device)
        theta = mean[..., None, :] + (chol @ eps).transpose(-1, -2)
        unsq = lambda v: v if v is None or not isinstance(v, Tensor) or v.dim() == 0 else v.unsqueeze(-2)  # noqa: E731
        init_time = init_time.unsqueeze(-1) if isinstance(init_time, Tensor) and init_time.dim() > 0 else init_time
        return self.trajectory(theta, times, init_time=init_time, init_pos=unsq(init_pos),
                               init_vel=unsq(init_vel))

    def trajectory(self, params: Tensor, times: Tensor | BasisT, *, init_time: Tensor | float = 0.0,
                   init_pos: Tensor | None = None, init_vel: Tensor | None = None) -> Trajectory:
        """Mean trajectory of parameters `params` (..., P) at `times`."""
        check_trailing("params", params, (self.num_params,), f"(..., {self.num_params})")
        check_same_dtype(params=params, times=_grid(times))
        return self._linear_mean(params, self.features(times, init_time, init_pos, init_vel))

    # -- conditioning (ProMP operator, Paraschos et al. 2013) -------------------------------------------------
    def condition(self, mean: Tensor, chol: Tensor, times: Tensor | BasisT, pos: Tensor | None = None,
                  pos_var: float | Tensor = 1e-6, vel: Tensor | None = None, vel_var: float | Tensor = 1e-6, *,
                  init_time: Tensor | float = 0.0, init_pos: Tensor | None = None,
                  init_vel: Tensor | None = None) -> tuple[Tensor, Tensor]:
        """Condition the parameter Gaussian on via-points: positions and/or velocities at M times.

        Args:
            times: (..., M) via-point times (s); pos, vel: (..., M, D) desired values (either may be None).
            pos_var, vel_var: observation noise variance (units^2), a number or (..., M, D).

        Returns:
            The posterior (mean (..., P), chol (..., P, P)): a Kalman update in parameter space.
        """
        self._check_gaussian(mean, chol, times)
        if pos is None and vel is None:
            raise ValueError("condition needs pos or vel (or both)")
        check_same_dtype(mean=mean, pos=pos, vel=vel)
        feats = self.features(times, init_time, init_pos, init_vel)
        rows, targets, noise = [], [], []
        for value, var, basis, offset, name in ((pos, pos_var, feats.pos_basis, feats.pos_offset, "pos"),
                                                (vel, vel_var, feats.vel_basis, feats.vel_offset, "vel")):
            if value is None:
                continue
            check_trailing(name, value, (basis.shape[-2], self.num_dof), f"(..., M, {self.num_dof})")
            rows.append(self._observation_matrix(basis))
            targets.append((value - offset).flatten(-2))
            noise.append(torch.as_tensor(var, dtype=value.dtype, device=value.device).expand_as(value).flatten(-2))
        obs_mat = torch.cat(rows, -2)  # (..., n_obs, P)
        target = torch.cat(targets, -1)
        sigma = chol @ chol.transpose(-1, -2)
        s_ht = sigma @ obs_mat.transpose(-1, -2)
        innov = add_jitter(obs_mat @ s_ht, 0.0, 0.0) + torch.diag_embed(torch.cat(noise, -1))
        gain = torch.linalg.solve(innov, s_ht.transpose(-1, -2)).transpose(-1, -2)  # (..., P, n_obs)
        new_mean = mean + (gain @ (target - (obs_mat @ mean.unsqueeze(-1)).squeeze(-1)).unsqueeze(-1)).squeeze(-1)
        new_sigma = sigma - gain @ s_ht.transpose(-1, -2)
        return new_mean, torch.linalg.cholesky(add_jitter(new_sigma, 1e-9, 1e-12))

    def _observation_matrix(self, basis: Tensor) -> Tensor:
        """Dense (..., M*D, P) map from flat parameters to the time-major values at M times (M small)."""
        d, kp = self.dof_index.shape
        m = basis.shape[-2]
        eye = torch.eye(d, dtype=basis.dtype, device=basis.device)
        per_dof = torch.einsum("...mk,de->...mdek", basis, eye).reshape(*basis.shape[:-2], m * d, d * kp)
        out = torch.zeros(*per_dof.shape[:-1], self.num_params, dtype=basis.dtype, device=basis.device)
        return out.index_copy(-1, self.dof_index.reshape(-1), per_dof)

    # -- learning from demonstrations ---------------------------------------------------------------------
    def fit_gaussian(self, times: Tensor, trajs: Tensor, *, ridge: float = 1e-9, cov_reg: float = 1e-8,
                     **fit_kwargs: Tensor | float | None) -> tuple[Tensor, Tensor]:
        """Maximum-likelihood Gaussian over parameters from N demos (N, T, D) on times (N, T) or (T,).

        Each demo is fitted with `fit` (its own time stamps and initial state); returns the mean (P,) and the
        lower Cholesky factor (P, P) of the sample covariance + cov_reg * I.
        """
        cov_reg = check_nonnegative("cov_reg", cov_reg)
        params = self.fit(times, trajs, ridge=ridge, **fit_kwargs)
        if params.dim() != 2 or params.shape[0] < 2:
            raise ValueError(f"trajs must hold at least two demos as (N, T, D), got {tuple(trajs.shape)}")
        mean = params.mean(0)
        centred = params - mean
        cov = centred.T @ centred / params.shape[0]
        return mean, torch.linalg.cholesky(add_jitter(cov, 0.0, cov_reg))


def combine(means: Tensor, covs: Tensor, activations: Tensor) -> tuple[Tensor, Tensor]:
    """Combine or blend per-step trajectory Gaussians (the ProMP co-activation operator).

    p*(y_t) ∝ prod_i N(y_t | mu_i(t), Sigma_i(t))^{a_i(t)}: Sigma* = (sum_i a_i Sigma_i^-1)^-1 and
    mu* = Sigma* sum_i a_i Sigma_i^-1 mu_i. Constant activations combine (co-activate) primitives; activations
    that fade from one primitive to the next over time blend them.

    Args:
        means: (N, ..., T, D) per-step means of N primitives; covs: (N, ..., T, D, D).
        activations: (N, ..., T) non-negative weights; at every step at least one must be > 0.

    Returns:
        mean (..., T, D) and covariance (..., T, D, D).
    """
    if means.shape[:-1] != covs.shape[:-2] or activations.shape != means.shape[:-1]:
        raise ValueError(f"combine needs means (N, ..., T, D), covs (N, ..., T, D, D) and activations "
                         f"(N, ..., T); got {tuple(means.shape)}, {tuple(covs.shape)}, {tuple(activations.shape)}")
    precisions = torch.linalg.inv(add_jitter(covs, 0.0, 1e-12))
    weighted = activations[..., None, None] * precisions
    info = weighted.sum(0)
    cov = torch.linalg.inv(info)
    mean = (cov @ (weighted @ means.unsqueeze(-1)).sum(0)).squeeze(-1)
    return mean, 0.5 * (cov + cov.transpose(-1, -2))


def ridge_solve(basis: Tensor, targets: Tensor, ridge: float) -> Tensor:
    """Least squares with an L2 penalty, one shared design for all DoFs.

    Solves (G^T G + ridge I) theta_d = G^T y_d for basis G (..., T, K) and targets (..., T, D); returns
    (..., D, K). `ridge` (>= 0) is absolute, in the units of G^T G.
    """
    ridge = check_nonnegative("ridge", ridge)
    gram = basis.transpose(-1, -2) @ basis
    eye = torch.eye(gram.shape[-1], dtype=gram.dtype, device=gram.device)
    rhs = basis.transpose(-1, -2) @ targets
    if basis.dim() == 2 and rhs.dim() > 2:
        # One design for the whole batch: one solve with every demo as extra right-hand-side columns.
        # A broadcast batched solve factorises the same matrix per demo and is ~1000x slower on a busy CPU.
        k, d = rhs.shape[-2:]
        cols = rhs.movedim(-2, 0).reshape(k, -1)
        solved = torch.linalg.solve(gram + ridge * eye, cols).reshape(k, *rhs.shape[:-2], d).movedim(0, -2)
        return solved.transpose(-1, -2)
    return torch.linalg.solve(gram + ridge * eye, rhs).transpose(-1, -2)
