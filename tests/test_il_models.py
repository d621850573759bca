"""Encoders, decoders, the MP head and the IL models (ProDMP, ProMP, NN-DMP, CNMP)."""

from __future__ import annotations

import pytest
import torch

from mpil.mp import BoundaryState, ProDMP
from mpil.models import (CNMP, BayesianAggregator, GaussianDecoder, ImageEncoder, MPHead,
                         MPModel, MPSpec, ParamGaussian, VectorEncoder, tril_from_vector)
from mpil.models.nets import LatentGaussian

TIMES = torch.linspace(0, 3, 301)


def _digit_model(kind="prodmp", loss_kind="pairwise_nll", full_cov=True, variance=True) -> MPModel:
    torch.manual_seed(0)
    head = MPHead(MPSpec(kind=kind))
    return MPModel(ImageEncoder(variance=variance), BayesianAggregator(128),
                   GaussianDecoder(128, head.num_params, full_cov=full_cov), head, loss_kind=loss_kind)


def test_table_a1_sizes():
    enc = ImageEncoder()
    assert enc.mean_tower.flat_features == 980
    assert [m.out_channels for m in enc.mean_tower.conv if isinstance(m, torch.nn.Conv2d)] == [10, 20]
    dec = GaussianDecoder(128, 54)
    assert dec.mean_net[-1].out_features == 54 and dec.chol_net[-1].out_features == 1485
    assert [m.out_features for m in dec.chol_net if isinstance(m, torch.nn.Linear)] == [256] * 4 + [1485]
    assert MPHead(MPSpec()).num_params == 54 and MPHead(MPSpec(kind="promp")).num_params == 50


def test_image_encoder_shapes_dtypes_and_dropout():
    enc = ImageEncoder().eval()
    imgs = torch.randint(0, 256, (2, 3, 40, 40), dtype=torch.uint8)
    out = enc(imgs)
    assert out.mean.shape == out.var.shape == (2, 3, 128) and bool((out.var >= 1e-4).all())
    torch.testing.assert_close(enc(imgs.float() / 255).mean, out.mean)
    torch.testing.assert_close(enc(imgs[1]).mean, out.mean[1])  # observations are encoded independently
    enc.train()
    assert not torch.equal(enc(imgs).mean, enc(imgs).mean)  # dropout is active in training
    with pytest.raises(ValueError, match="images"):
        enc(torch.zeros(2, 32, 32))
    vec = VectorEncoder(5, latent_dim=7)
    assert vec(torch.zeros(4, 2, 5)).var.shape == (4, 2, 7)
    with pytest.raises(ValueError, match="obs"):
        vec(torch.zeros(4, 3))


def test_channels_last_encoder_matches_the_default_layout_and_loads_its_checkpoints():
    torch.manual_seed(0)
    fast, plain = ImageEncoder(), ImageEncoder(channels_last=False)
    plain.load_state_dict(fast.state_dict())  # the layout is not part of the weights
    assert fast.mean_tower.conv[3].weight.is_contiguous(memory_format=torch.channels_last)
    assert not plain.mean_tower.conv[3].weight.is_contiguous(memory_format=torch.channels_last)
    imgs = torch.randint(0, 256, (16, 2, 40, 40), dtype=torch.uint8)
    for mode in ("eval", "train"):
        getattr(fast, mode)(), getattr(plain, mode)()
        torch.manual_seed(1)  # the same dropout masks
        a = fast(imgs)
        torch.manual_seed(1)
        b = plain(imgs)
        torch.testing.assert_close(a.mean, b.mean, rtol=1e-5, atol=1e-6)
        torch.testing.assert_close(a.var, b.var, rtol=1e-5, atol=1e-6)
    (a.mean.square().sum() + a.var.sum()).backward()
    (b.mean.square().sum() + b.var.sum()).backward()
    for (name, pa), pb in zip(fast.named_parameters(), plain.parameters()):
        torch.testing.assert_close(pa.grad, pb.grad, rtol=1e-4, atol=1e-5, msg=name)
    plain.set_channels_last(True)
    assert plain.mean_tower.conv[3].weight.is_contiguous(memory_format=torch.channels_last)


def test_tril_from_vector_is_a_valid_cholesky_factor():
    raw = 10 * torch.randn(16, 1485, generator=torch.Generator().manual_seed(0))
    chol = tril_from_vector(raw, 54, 1e-3)
    assert torch.equal(chol, chol.tril())
    assert bool((chol.diagonal(dim1=-2, dim2=-1) >= 1e-3).all())
    torch.distributions.MultivariateNormal(torch.zeros(54), scale_tril=chol, validate_args=True)
    # an independent factorisation of L L^T returns L (unique lower factor with a positive diagonal)
    chol = tril_from_vector(0.02 * raw, 54, 1e-3)
    sigma = chol.double() @ chol.double().transpose(-1, -2)
    torch.testing.assert_close(torch.linalg.cholesky(sigma), chol.double(), rtol=1e-6, atol=1e-6)
    with pytest.raises(ValueError, match="n\\(n\\+1\\)/2"):
        tril_from_vector(raw, 53, 1e-3)


def test_decoder_gradients_are_finite_for_extreme_latents():
    torch.manual_seed(0)
    dec = GaussianDecoder(8, 6, mean_hidden=(16,), chol_hidden=(16,))
    latent = LatentGaussian(torch.tensor([[1e3] * 8, [-1e3] * 8, [0.0] * 8]), torch.tensor([[1e-6] * 8, [1e4] * 8,
                                                                                              [1.0] * 8]))
    out = dec(latent)
    assert bool(torch.isfinite(out.chol).all()) and bool((out.chol.diagonal(dim1=-2, dim2=-1) > 0).all())
    (out.mean.sum() + out.chol.diagonal(dim1=-2, dim2=-1).log().sum() + out.chol.sum()).backward()
    assert all(bool(torch.isfinite(p.grad).all()) for p in dec.parameters())


def test_full_model_loss_gradients_are_finite():
    model = _digit_model()
    imgs = torch.randint(0, 256, (3, 2, 40, 40), dtype=torch.uint8)
    traj = 20 + 5 * torch.randn(3, 301, 2)
    loss = model.loss(model(imgs), traj, TIMES, generator=torch.Generator().manual_seed(0)).mean()
    loss.backward()
    assert torch.isfinite(loss)
    grads = [p.grad for p in model.parameters() if p.requires_grad]
    assert all(g is not None and bool(torch.isfinite(g).all()) for g in grads)


def test_head_normalization_round_trip_and_replanning_continuity():
    head = MPHead(MPSpec()).double()
    mp = ProDMP(2, 25, tau=3.0, alpha=25.0, alpha_phase=2.0, basis_width=2.0, init_pos_in_params=True).double()
    g = torch.Generator().manual_seed(0)
    times = TIMES.double()
    # demos from known parameters: the fitted normalisation recovers their mean
    params = torch.randn(200, 54, generator=g, dtype=torch.float64)
    params[:, :2] = 20 + 3 * params[:, :2]
    params[:, 2:] = 300 * params[:, 2:] + 20
    params[:, 27] = params[:, 53] = 20.0  # goals at the image centre
    trajs = mp.trajectory(params, times).pos
    fitted = head.fit_normalization(times, trajs)
    torch.testing.assert_close(mp.trajectory(fitted, times).pos, trajs, rtol=0, atol=1e-2)
    raw = ParamGaussian(torch.zeros(1, 54, dtype=torch.float64), 0.3 * torch.eye(54, dtype=torch.float64)[None])
    pred = head.denormalize(raw)
    torch.testing.assert_close(pred.mean[0], fitted.mean(0))
    torch.testing.assert_close(pred.chol[0].diagonal(), 0.3 * fitted.std(0))
    # replanning from the state of a previous trajectory at t_b = 0.75 s: continuous in position and velocity
    prev = mp.trajectory(params[:1], times)
    state = BoundaryState(times[75:76], prev.pos[:, 75], prev.vel[:, 75])
    mp_state, wg, init = head.resolve(pred, state)
    new = mp_state.trajectory(wg.mean, times[75:], **init)
    torch.testing.assert_close(new.pos[:, 0], prev.pos[:, 75])
    torch.testing.assert_close(new.vel[:, 0], prev.vel[:, 75])
    samples = head.sample(pred, times[75:], 8, state, generator=g)
    torch.testing.assert_close(samples.pos[:, :, 0], prev.pos[:, None, 75].expand(1, 8, 2))
    # the replanned (w, g) covariance is the marginal of the predicted one
    cov = pred.chol @ pred.chol.transpose(-1, -2)
    torch.testing.assert_close(wg.chol @ wg.chol.transpose(-1, -2), cov[:, 2:, 2:])


def test_dmp_head_integrates_the_same_motion_as_prodmp():
    """NN-DMP head (RK4 integration) and ProDMP head on the same parameters, independent of each other."""
    g = torch.Generator().manual_seed(1)
    params = torch.randn(2, 54, generator=g, dtype=torch.float64)
    params[:, :2] = 20.0
    params[:, 2:] = 300 * params[:, 2:]
    pro = MPHead(MPSpec()).double()
    dmp = MPHead(MPSpec(kind="dmp", dmp_method="rk4")).double()
    times = torch.linspace(0, 3, 3001, dtype=torch.float64)
    a = pro.trajectory(ParamGaussian(params, None), times)
    b = dmp.trajectory(ParamGaussian(params, None), times)
    torch.testing.assert_close(a, b, atol=1e-4 * a.abs().max(), rtol=0)
    state = BoundaryState(times[1000:1001].expand(2), a[:, 1000], torch.zeros(2, 2, dtype=torch.float64))
    assert torch.allclose(dmp.trajectory(ParamGaussian(params, None), times[1000:], state)[:, 0], a[:, 1000])


def test_baselines_share_the_interface():
    imgs = torch.randint(0, 256, (2, 1, 40, 40), dtype=torch.uint8)
    traj = 20 + torch.randn(2, 301, 2)
    g = torch.Generator().manual_seed(0)
    torch.manual_seed(0)
    models = {
        "prodmp": _digit_model(),
        "promp": _digit_model("promp"),
        "prodmp_mse": _digit_model(loss_kind="mse", full_cov=False, variance=False),
        "nn_dmp": _digit_model("dmp", loss_kind="mse", full_cov=False, variance=False),
        "cnmp": CNMP(ImageEncoder(variance=False), num_dof=2, tau=3.0),
    }
    for name, model in models.items():
        pred = model(imgs)
        assert model.mean_trajectory(pred, TIMES).shape == (2, 301, 2), name
        loss = model.loss(pred, traj, TIMES, generator=g)
        assert loss.shape == (2,) and bool(torch.isfinite(loss).all()), name
        if model.has_distribution:
            assert model.sample(pred, TIMES, 4, generator=g).shape == (2, 4, 301, 2), name
            pairs = torch.tensor([[0, 10], [50, 300]])
            assert model.nll(pred, traj, TIMES, pairs=pairs).shape == (2,), name
        else:
            with pytest.raises(ValueError, match="covariance"):
                model.sample(pred, TIMES, 4)


def test_cnmp_nll_is_a_sum_of_independent_steps():
    torch.manual_seed(0)
    model = CNMP(VectorEncoder(3, latent_dim=8, variance=False), num_dof=2, tau=3.0, latent_dim=8)
    pred = model(torch.randn(2, 1, 3))
    traj = torch.randn(2, 301, 2)
    per_pair = model.nll(pred, traj, TIMES, pairs=torch.tensor([[3, 7]]))
    single = [model.nll(pred, traj[:, t:t + 1], TIMES[t:t + 1]) for t in (3, 7)]
    torch.testing.assert_close(per_pair, single[0] + single[1])


def test_invalid_configurations_raise():
    with pytest.raises(ValueError, match="init='given'"):
        MPSpec(kind="promp", init="given")
    with pytest.raises(ValueError, match="kind"):
        MPSpec(kind="gmm")
    with pytest.raises(ValueError, match="covariance"):
        _digit_model("dmp", loss_kind="pairwise_nll", full_cov=False)
    with pytest.raises(ValueError, match="parameters"):
        MPModel(ImageEncoder(), BayesianAggregator(128), GaussianDecoder(128, 50), MPHead(MPSpec()))
    with pytest.raises(ValueError, match="loss_kind"):
        _digit_model(loss_kind="kl")
    head = MPHead(MPSpec(init="given"))
    with pytest.raises(ValueError, match="state"):
        head.trajectory(ParamGaussian(torch.zeros(52), None), TIMES)


def test_small_model_learns_context_to_trajectory_map():
    """A vector-observation ProDMP model fits trajectories whose parameters depend on the context."""
    torch.manual_seed(0)
    g = torch.Generator().manual_seed(0)
    mp = ProDMP(2, 5, tau=1.0, alpha=25.0, alpha_phase=3.0, auto_scale_basis=True, init_pos_in_params=True)
    ctx = torch.rand(256, 1, 3, generator=g) * 2 - 1
    mix = torch.randn(3, mp.num_params, generator=g)
    times = torch.linspace(0, 1, 41)
    trajs = mp.trajectory(ctx[:, 0] @ mix, times).pos + 0.01 * torch.randn(256, 41, 2, generator=g)
    head = MPHead(MPSpec(num_basis=5, tau=1.0, alpha_phase=3.0, basis_width=3.0))
    head.fit_normalization(times, trajs)
    model = MPModel(VectorEncoder(3, latent_dim=32, hidden=(64,)), BayesianAggregator(32),
                    GaussianDecoder(32, head.num_params, (64,), (64,)), head, noise_var=1e-4)
    opt = torch.optim.Adam(model.parameters(), lr=3e-3)

    def rmse() -> float:
        with torch.no_grad():
            return float((model.mean_trajectory(model(ctx), times) - trajs).pow(2).mean().sqrt())

    before = rmse()
    losses = []
    for _ in range(300):
        loss = model.loss(model(ctx), trajs, times, generator=g).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(loss.item())
    assert sum(losses[-20:]) / 20 < sum(losses[:20]) / 20 - 2.0
    assert rmse() < 0.3 * before
