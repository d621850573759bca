"""Bayesian aggregation (Eq. 3.21) and mean aggregation."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from mpil.models import BayesianAggregator, LatentGaussian, MeanAggregator


def _latents(shape=(4, 3, 6), seed=0) -> LatentGaussian:
    g = torch.Generator().manual_seed(seed)
    return LatentGaussian(torch.randn(*shape, generator=g, dtype=torch.float64),
                          0.05 + torch.rand(*shape, generator=g, dtype=torch.float64))


def _prior(agg: BayesianAggregator, mean: float, var: float) -> BayesianAggregator:
    with torch.no_grad():
        agg.prior_mean.fill_(mean)
        agg.prior_log_var.fill_(np.log(var))
    return agg.double()


@pytest.mark.parametrize("agg", [BayesianAggregator(6), MeanAggregator()])
def test_order_invariant_and_mask_equals_dropping(agg):
    agg = agg.double()
    lat = _latents((4, 5, 6))
    mask = torch.tensor([[1, 1, 1, 1, 1], [1, 0, 1, 0, 0], [0, 0, 1, 1, 1], [1, 1, 0, 0, 0]], dtype=torch.bool)
    out = agg(lat, mask)
    perm = torch.tensor([3, 0, 4, 2, 1])
    permuted = agg(LatentGaussian(lat.mean[:, perm], lat.var[:, perm]), mask[:, perm])
    for a, b in zip(out, permuted):
        torch.testing.assert_close(a, b)
    for i in range(4):  # masked observations count as absent
        keep = mask[i]
        alone = agg(LatentGaussian(lat.mean[i:i + 1, keep], lat.var[i:i + 1, keep]))
        torch.testing.assert_close(alone.mean[0], out.mean[i])
        torch.testing.assert_close(alone.var[0], out.var[i])


def test_one_observation_matches_numerical_product_of_gaussians():
    """Posterior from a prior N(m0, v0) and one observation N(r, v_r), by quadrature of the product density."""
    agg = _prior(BayesianAggregator(3), 0.4, 2.0)
    r = torch.tensor([[[1.5, -0.7, 0.1]]], dtype=torch.float64)
    v = torch.tensor([[[0.3, 1.7, 0.05]]], dtype=torch.float64)
    with torch.no_grad():
        out = agg(LatentGaussian(r, v))
    z = np.linspace(-15, 15, 200_001)
    for k in range(3):
        log_density = -0.5 * (z - 0.4) ** 2 / 2.0 - 0.5 * (z - float(r[0, 0, k])) ** 2 / float(v[0, 0, k])
        dens = np.exp(log_density - log_density.max())
        dens /= np.trapezoid(dens, z)
        mean = np.trapezoid(z * dens, z)
        var = np.trapezoid((z - mean) ** 2 * dens, z)
        assert float(out.mean[0, k]) == pytest.approx(mean, abs=1e-8)
        assert float(out.var[0, k]) == pytest.approx(var, rel=1e-6)


def test_more_informative_observation_gets_more_weight():
    agg = _prior(BayesianAggregator(2), 0.0, 1.0)
    r = torch.tensor([[[2.0, 2.0], [-2.0, -2.0]]], dtype=torch.float64, requires_grad=True)
    var = torch.tensor([[[0.1, 1.0], [1.0, 0.1]]], dtype=torch.float64)
    out = agg(LatentGaussian(r, var))
    (grad,) = torch.autograd.grad(out.mean.sum(), r)
    # dim 0: observation 0 is 10x more certain and dominates; dim 1: the other way round
    assert grad[0, 0, 0] > 5 * grad[0, 1, 0] and grad[0, 1, 1] > 5 * grad[0, 0, 1]
    assert out.mean[0, 0] > 1.0 and out.mean[0, 1] < -1.0
    # and more observations never increase the posterior variance
    assert bool((out.var < agg(LatentGaussian(r[:, :1], var[:, :1])).var).all())


def test_no_observation_gives_the_prior_and_prior_is_learned():
    agg = _prior(BayesianAggregator(3), 0.5, 3.0)
    lat = _latents((2, 2, 3))
    out = agg(lat, torch.zeros(2, 2, dtype=torch.bool))
    torch.testing.assert_close(out.mean, torch.full((2, 3), 0.5, dtype=torch.float64))
    torch.testing.assert_close(out.var, torch.full((2, 3), 3.0, dtype=torch.float64))
    agg(lat).mean.sum().backward()
    assert agg.prior_mean.grad is not None and agg.prior_log_var.grad is not None


def test_mean_aggregation_is_the_plain_average():
    lat = _latents((2, 4, 3))
    out = MeanAggregator()(lat)
    torch.testing.assert_close(out.mean, lat.mean.mean(1))
    torch.testing.assert_close(out.var, lat.var.mean(1) / 4)


def test_bad_inputs_raise():
    agg = BayesianAggregator(3)
    lat = _latents((2, 4, 3))
    with pytest.raises(ValueError, match="mask"):
        agg(lat, torch.ones(2, 3, dtype=torch.bool))
    with pytest.raises(ValueError, match="mask"):
        agg(lat, torch.ones(2, 4))
    with pytest.raises(ValueError, match="var"):
        agg(LatentGaussian(lat.mean, lat.var[..., :2]))
    with pytest.raises(ValueError, match="prior_var"):
        BayesianAggregator(3, prior_var=0.0)
