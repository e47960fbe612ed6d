"""Output shapes of every network, the decoder's cached path, the presets and parameter counts."""

import pytest
import torch

from experiments.config import preset_config
from experiments.presets import PRESET_NAMES
from lightning_modules.components.canonicalizer_net import CanonicalizerNet
from lightning_modules.components.centroid_frame import CentroidFrame
from lightning_modules.components.decoder import SDFDecoder
from lightning_modules.components.encoders import HandleEncoderNet, StyleResidualEncoderNet
from lightning_modules.components.fourier_features import FourierFeatures
from lightning_modules.components.local_handle_refiner import LocalHandleRefiner
from lightning_modules.components.mlp import MLP
from lightning_modules.components.pointnet import PointNetEmbedding, max_over_points
from lightning_modules.components.query_warp import QueryWarp
from lightning_modules.config import count_parameters, loss_config, network_config, optim_config


@pytest.fixture
def cfg():
    return network_config(preset_config("tiny")["network"])


def test_pointnet_and_mlp_shapes():
    emb = PointNetEmbedding(4, [8, 16, 32])
    out = emb(torch.randn(3, 50, 4))
    assert out.shape == (3, 64)
    # max ++ avg: the first half is never below the second
    assert (out[:, :32] >= out[:, 32:] - 1e-6).all()
    assert MLP(64, [32, 16], 5)(out).shape == (3, 5)
    with pytest.raises(ValueError):
        emb(torch.randn(3, 50, 3))


@pytest.mark.parametrize("dtype", [torch.float32, torch.bfloat16])
def test_max_over_points_matches_amax_in_values_and_gradients_with_ties(dtype):
    torch.manual_seed(0)
    x = torch.randn(3, 50, 7).to(dtype)
    x[0, [4, 9, 20], 2] = 5.0  # a three-way tie: each gets a third of the gradient
    x[1, :, 5] = -1.0  # every point ties
    x.requires_grad_()
    grad = torch.randn(3, 7).to(dtype)
    ours = max_over_points(x)
    (ours_grad,) = torch.autograd.grad(ours, x, grad)
    ref = x.amax(dim=1)
    (ref_grad,) = torch.autograd.grad(ref, x, grad)
    assert torch.equal(ours, ref) and torch.equal(ours_grad, ref_grad)
    assert torch.allclose(ours_grad[0, [4, 9, 20], 2].float(), grad[0, 2].float() / 3, rtol=1e-2)


@pytest.mark.parametrize("frozen", [False, True])
def test_pointnet_fused_layers_match_the_sequential_layers_in_values_and_gradients(frozen, monkeypatch):
    """Trained (weights, biases and input gradients) and frozen (the input's alone, as L_ind re-encodes
    through the frozen handle encoder), in fp32 and under bf16 autocast."""
    torch.manual_seed(0)
    emb = PointNetEmbedding(4, [16, 32, 24])
    emb.requires_grad_(not frozen)
    x = torch.randn(3, 50, 4)
    runs = {}
    for fused in (True, False):
        monkeypatch.setattr(PointNetEmbedding, "fused_layers", fused)
        for bf16 in (False, True):
            emb.zero_grad()
            points = x.clone().requires_grad_()
            with torch.autocast("cpu", dtype=torch.bfloat16, enabled=bf16):
                out = emb(points)
            (out.float() * torch.linspace(-1, 1, out.shape[-1])).sum().backward()
            grads = [p.grad for p in emb.parameters()]
            assert all(g is None for g in grads) if frozen else all(g.dtype == torch.float32 for g in grads)
            runs[fused, bf16] = [out.detach().float(), points.grad] + ([] if frozen else grads)
    for bf16, tol in ((False, 1e-6), (True, 0.02)):
        for ours, ref in zip(runs[True, bf16], runs[False, bf16]):
            assert torch.allclose(ours.float(), ref.float(), atol=tol * ref.abs().max().item()), bf16


def test_pointnet_is_permutation_invariant():
    emb = PointNetEmbedding(3, [8, 16])
    x = torch.randn(2, 40, 3)
    assert torch.allclose(emb(x), emb(x[:, torch.randperm(40)]), atol=1e-6)


def test_network_output_shapes(cfg):
    b, n = 3, 70
    assert CanonicalizerNet.from_config(cfg)(torch.randn(b, n, 3)).shape == (b, cfg.canonicalizer.points, 3)
    assert HandleEncoderNet.from_config(cfg)(torch.randn(b, n, 4)).shape == (b, cfg.n_handles, 3)
    style, residual = StyleResidualEncoderNet.from_config(cfg)(torch.randn(b, n, 4))
    assert style.shape == (b, cfg.style_encoder.style_dim) and residual.shape == (b, cfg.style_encoder.residual_dim)
    style, residual = StyleResidualEncoderNet.from_config(cfg, shared_trunk=False)(torch.randn(b, n, 4))
    assert style.shape == (b, cfg.style_encoder.style_dim) and residual.shape == (b, cfg.style_encoder.residual_dim)
    style, residual = StyleResidualEncoderNet.from_config(cfg, residual_dim=0)(torch.randn(b, n, 4))
    assert residual.shape == (b, 0)
    dec = SDFDecoder.from_config(cfg)
    assert dec(torch.randn(b, 3 * cfg.n_handles + cfg.style_encoder.style_dim), torch.randn(b, n, 3)).shape == (b, n)


def test_decoder_cached_path_matches_concatenated_reference():
    torch.manual_seed(0)
    dec = SDFDecoder(latent_dim=11, width=24, depth=6, skip_layers=[3])
    lat, xyz = torch.randn(4, 11), torch.randn(4, 33, 3)
    ref = dec.forward_concat(lat, xyz)
    out = dec(lat, xyz)
    cached = dec.forward_cached(dec.latent_cache(lat), xyz)
    assert torch.equal(out, cached)  # forward IS the cached path
    assert torch.allclose(out, ref, atol=1e-5)
    # a cache is reused for other points of the same shapes
    xyz2 = torch.randn(4, 7, 3)
    assert torch.allclose(dec.forward_cached(dec.latent_cache(lat), xyz2), dec.forward_concat(lat, xyz2), atol=1e-5)
    # gradients agree too
    lat1, lat2 = lat.clone().requires_grad_(), lat.clone().requires_grad_()
    dec(lat1, xyz).square().sum().backward()
    dec.forward_concat(lat2, xyz).square().sum().backward()
    assert torch.allclose(lat1.grad, lat2.grad, atol=1e-4)


@pytest.mark.parametrize("skips", [[3], [2, 4]])
def test_decoder_inference_path_matches_the_autograd_path(skips):
    """With gradients off, forward_cached runs shape by shape with the per-shape terms fused into the
    GEMMs; it must give the batched (autograd) path's values, in fp32 and in bf16."""
    torch.manual_seed(0)
    dec = SDFDecoder(latent_dim=11, width=24, depth=6, skip_layers=skips)
    lat, xyz = torch.randn(3, 11), torch.randn(3, 50, 3)
    with torch.enable_grad():
        batched = dec(lat, xyz)
    with torch.no_grad():
        fused = dec(lat, xyz)
        cached = dec.forward_cached(dec.latent_cache(lat), xyz)
    assert fused.shape == (3, 50)
    assert torch.allclose(fused, batched, atol=1e-5)
    assert torch.equal(fused, cached)
    dec.inference_chunk_points = 7  # 50 points in chunks of 7: the last chunk is short
    with torch.no_grad():
        assert torch.allclose(dec(lat, xyz), batched, atol=1e-5)
    with torch.inference_mode(), torch.autocast("cpu", dtype=torch.bfloat16):
        autocast = dec(lat, xyz)
    assert torch.allclose(autocast.float(), batched, atol=0.05 * batched.abs().max().item())
    half = SDFDecoder(latent_dim=11, width=24, depth=6, skip_layers=skips)
    half.load_state_dict(dec.state_dict())
    half = half.to(torch.bfloat16)
    with torch.inference_mode():
        out = half(lat.to(torch.bfloat16), xyz.to(torch.bfloat16))
    assert out.dtype == torch.bfloat16
    assert torch.allclose(out.float(), batched, atol=0.05 * batched.abs().max().item())


@pytest.mark.parametrize("skips", [[3], [2, 4]])
def test_decoder_fused_training_path_matches_the_plain_path_in_values_and_gradients(skips):
    torch.manual_seed(0)
    dec = SDFDecoder(latent_dim=11, width=24, depth=6, skip_layers=skips)
    lat, xyz = torch.randn(3, 11, requires_grad=True), torch.randn(3, 50, 3, requires_grad=True)
    results = []
    for fused in (True, False):
        dec.fused_training = fused
        lat.grad = xyz.grad = None
        dec.zero_grad()
        out = dec(lat, xyz)
        out.square().sum().backward()
        results.append((out.detach(), lat.grad.clone(), xyz.grad.clone(), [p.grad.clone() for p in dec.parameters()]))
        with torch.autocast("cpu", dtype=torch.bfloat16):
            results[-1] += (dec(lat, xyz).float().detach(),)
    (f_out, f_lat, f_xyz, f_par, f_bf16), (p_out, p_lat, p_xyz, p_par, p_bf16) = results
    assert torch.allclose(f_out, p_out, atol=1e-6) and torch.allclose(f_lat, p_lat, atol=1e-6)
    assert torch.allclose(f_xyz, p_xyz, atol=1e-6)
    assert all(torch.allclose(a, b, atol=1e-5) for a, b in zip(f_par, p_par))
    assert torch.allclose(f_bf16, p_bf16, atol=0.02 * p_out.abs().max().item())


def decoder_inputs(k: int = 0, sigma: float = 0.3, handle_input: bool = True, bands: int = 0) -> dict:
    """The decoder inputs of a test decoder: the warp for k > 0 handles, Fourier features for bands > 0."""
    inputs = {"warp": QueryWarp(k, sigma, handle_input)} if k else {}
    return inputs | ({"fourier": FourierFeatures(bands)} if bands else {})


def test_fused_path_of_the_cpu_preset_decoder_matches_the_plain_path_in_values_and_gradients():
    """The preset's decoder (handle warp with a learned width, Fourier features, handles not read by the MLP):
    every parameter's gradient, the warp width's included (it flows back through the point features),
    and the latent's, in fp32 and under bf16 autocast."""
    torch.manual_seed(0)
    dec = SDFDecoder.from_config(network_config(preset_config("cpu")["network"]))
    assert list(dec.inputs) == ["warp", "fourier"] and dec.handles_through_inputs_only
    dec.inputs["warp"].reference_handles.normal_(0.0, 0.3)
    lat = torch.randn(4, dec.latent_dim) * 0.3
    xyz = torch.rand(4, 96, 3) * 2 - 1
    runs = {}
    for fused in (True, False):
        for bf16 in (False, True):
            dec.fused_training = fused
            dec.zero_grad()
            code = lat.clone().requires_grad_()
            with torch.autocast("cpu", dtype=torch.bfloat16, enabled=bf16):
                out = dec(code, xyz)
            assert out.dtype == (torch.bfloat16 if bf16 else torch.float32)
            (out.float() * torch.linspace(-1, 1, 96)).sum().backward()
            runs[fused, bf16] = (
                out.detach().float(),
                code.grad.clone(),
                {k: p.grad.clone() for k, p in dec.named_parameters()},
            )
    for bf16, tol in ((False, 1e-5), (True, 0.03)):
        (f_out, f_lat, f_par), (p_out, p_lat, p_par) = runs[True, bf16], runs[False, bf16]

        def scale(t: torch.Tensor, tol: float = tol) -> float:
            return tol * max(t.abs().max().item(), 1e-12)

        assert torch.allclose(f_out, p_out, atol=scale(p_out)), bf16
        assert torch.allclose(f_lat, p_lat, atol=scale(p_lat)), bf16
        assert p_par["inputs.warp.log_sigma"].abs().item() > 0
        for name in p_par:
            assert torch.allclose(f_par[name], p_par[name], atol=scale(p_par[name])), (bf16, name)


def test_decoder_fourier_features_are_exact_and_every_path_agrees():
    torch.manual_seed(0)
    dec = SDFDecoder(latent_dim=3 * 2 + 5, width=24, depth=5, skip_layers=[2], inputs=decoder_inputs(2, 0.3, False, 3))
    assert (
        dec.xyz_dim == 3 + 6 * 3 and dec.layers[0].in_features == 11 + 21 and dec.layers[2].in_features == 24 + 11 + 21
    )
    point = torch.tensor([[0.25, -0.5, 1.0]])
    feats = dec.inputs["fourier"](point)[0]
    # sin(2^f pi x), cos(2^f pi x) by hand: x = 0.25 -> sin(pi/4), sin(pi/2), sin(pi); x = -0.5 -> sin(-pi/2), ...
    assert torch.allclose(feats[:3], point[0])
    assert torch.allclose(feats[3:6], torch.tensor([2**-0.5, 1.0, 0.0]), atol=1e-6)  # sin, x = 0.25, f = 0..2
    assert torch.allclose(feats[6:9], torch.tensor([-1.0, 0.0, 0.0]), atol=1e-6)  # sin, x = -0.5
    assert torch.allclose(feats[12:15], torch.tensor([2**-0.5, 0.0, -1.0]), atol=1e-6)  # cos, x = 0.25
    dec.inputs["warp"].reference_handles.normal_()
    lat, xyz = torch.randn(3, 11), torch.rand(3, 40, 3) * 2 - 1
    with torch.enable_grad():
        batched = dec(lat, xyz)
        dec.fused_training = True
        fused_training = dec(lat, xyz)
    with torch.no_grad():
        inference = dec(lat, xyz)
    assert torch.allclose(dec.forward_concat(lat, xyz), batched, atol=1e-5)
    assert torch.allclose(fused_training, batched, atol=1e-5) and torch.allclose(inference, batched, atol=1e-5)
    with pytest.raises(ValueError, match="bands"):
        FourierFeatures(0)
    with pytest.raises(ValueError, match="before inputs that change them"):  # the warp reads 3D points
        SDFDecoder(
            latent_dim=11,
            width=8,
            depth=2,
            skip_layers=[],
            inputs={"fourier": FourierFeatures(2), "warp": QueryWarp(2)},
        )


def decoder_paths_agree(dec: SDFDecoder, lat: torch.Tensor, xyz: torch.Tensor) -> torch.Tensor:
    """Assert that the autograd, inference and concatenated paths give the same SDF; returns it."""
    with torch.enable_grad():
        batched = dec(lat, xyz)
    with torch.no_grad():
        inference = dec(lat, xyz)
    assert torch.allclose(inference, batched, atol=1e-5)
    assert torch.allclose(dec.forward_concat(lat, xyz), batched, atol=1e-5)
    return batched


def test_decoder_handle_warp_paths_agree_and_reduce_to_the_plain_decoder_at_the_reference():
    torch.manual_seed(0)
    k = 3
    warped = SDFDecoder(latent_dim=3 * k + 2, width=24, depth=4, skip_layers=[2], inputs=decoder_inputs(k, 0.3))
    plain = SDFDecoder(latent_dim=3 * k + 2, width=24, depth=4, skip_layers=[2])
    plain.load_state_dict({n: v for n, v in warped.state_dict().items() if n in plain.state_dict()})
    ref = torch.randn(k, 3) * 0.5
    warped.inputs["warp"].reference_handles.copy_(ref)
    lat, xyz = torch.randn(2, 3 * k + 2), torch.randn(2, 40, 3)
    decoder_paths_agree(warped, lat, xyz)
    at_ref = lat.clone()
    at_ref[:, : 3 * k] = ref.flatten()
    assert torch.allclose(warped(at_ref, xyz), plain(at_ref, xyz), atol=1e-5)
    # The handles reach the output through the warp too: a gradient on every handle coordinate.
    lat_g = lat.clone().requires_grad_()
    warped(lat_g, xyz).sum().backward()
    assert (lat_g.grad[:, : 3 * k].abs() > 0).all()


def test_decoder_without_handle_input_is_the_reference_shape_moved_by_the_warp():
    torch.manual_seed(0)
    k = 3
    dec = SDFDecoder(latent_dim=3 * k + 2, width=24, depth=4, skip_layers=[2], inputs=decoder_inputs(k, 0.3, False))
    ref = torch.randn(k, 3) * 0.5
    dec.inputs["warp"].reference_handles.copy_(ref)
    style, xyz = torch.randn(1, 2), torch.randn(1, 40, 3)
    at_ref = torch.cat([ref.flatten()[None], style], dim=1)
    moved = at_ref.clone()
    moved[:, :3] += torch.tensor([0.3, 0.0, -0.2])
    with torch.enable_grad():
        batched = dec(moved, xyz)
    warped_xyz = dec.inputs["warp"](xyz, moved[:, : 3 * k].view(1, k, 3))
    assert torch.allclose(batched, dec(at_ref, warped_xyz), atol=1e-5)  # only the warp sees the handles
    with torch.no_grad():
        assert torch.allclose(dec(moved, xyz), batched, atol=1e-5)
    assert torch.allclose(dec.forward_concat(moved, xyz), batched, atol=1e-5)
    with pytest.raises(ValueError, match="3k <= latent_dim"):
        SDFDecoder(latent_dim=5, width=8, depth=2, skip_layers=[], inputs=decoder_inputs(k, 0.3, False))


def test_style_encoder_pool_batch_norm_separates_shapes_and_tracks_only_when_asked():
    torch.manual_seed(0)
    positions = torch.rand(1, 300, 3) * 2 - 1
    # Four "shapes" at the same positions whose distances differ by 5% of their common part: the case of
    # uniform samples of one collection.
    common = positions.norm(dim=-1, keepdim=True) - 0.5
    samples = torch.cat([positions.expand(4, -1, -1), common + 0.05 * torch.randn(4, 300, 1)], dim=-1)
    plain = StyleResidualEncoderNet([8, 16], [16], style_dim=6, residual_dim=2)
    normed = StyleResidualEncoderNet([8, 16], [16], style_dim=6, residual_dim=2, pool_batch_norm=True)
    normed.load_state_dict(plain.state_dict(), strict=False)
    normed.train()
    plain_style, normed_style = plain(samples)[0], normed(samples)[0]

    def relative_spread(style):
        return (style.std(dim=0).mean() / style.abs().mean()).item()

    assert relative_spread(normed_style) > 5 * relative_spread(plain_style)
    before = normed.pool_norm.running_mean.clone()
    normed(samples, track_stats=False)
    assert torch.equal(normed.pool_norm.running_mean, before)
    normed(samples)
    assert not torch.equal(normed.pool_norm.running_mean, before)
    normed.eval()  # running statistics: a shape's style does not depend on the batch it comes in
    with torch.no_grad():
        assert torch.allclose(normed(samples[:1])[0], normed(samples)[0][:1], atol=1e-6)


def test_style_encoder_recomputed_pool_statistics_are_the_population_statistics_of_its_weights():
    torch.manual_seed(0)
    positions = torch.rand(1, 200, 3) * 2 - 1
    common = positions.norm(dim=-1, keepdim=True) - 0.5
    shapes = torch.cat([positions.expand(10, -1, -1), common + 0.05 * torch.randn(10, 200, 1)], dim=-1)
    enc = StyleResidualEncoderNet([8, 16], [16], style_dim=6, residual_dim=2, pool_batch_norm=True)
    with torch.no_grad():
        pooled = enc.embedding.pool(enc.embedding.point_features(shapes))
    assert enc.recompute_pool_statistics([shapes[:4], shapes[4:]]) == 10
    assert torch.allclose(enc.pool_norm.running_mean, pooled.mean(0), atol=1e-7)
    assert torch.allclose(enc.pool_norm.running_var, pooled.var(0), rtol=1e-5)
    # In eval mode the styles are then those of a training-mode pass over the whole set at once (which
    # normalises with the biased variance: scaled to it here).
    enc.pool_norm.running_var.mul_(9 / 10)
    with torch.no_grad():
        enc.eval()
        eval_style = enc(shapes)[0]
        enc.train()
        assert torch.allclose(enc(shapes, track_stats=False)[0], eval_style, atol=1e-5)
    assert StyleResidualEncoderNet([8, 16], [16], style_dim=6, residual_dim=2).recompute_pool_statistics([shapes]) == 0
    with pytest.raises(ValueError, match="at least 2 shapes"):
        enc.recompute_pool_statistics([shapes[:1]])


def test_handle_encoder_surface_centroid_frame_is_translation_equivariant():
    torch.manual_seed(0)
    enc = HandleEncoderNet(4, [8, 16], [16]).add_wrapper("centroid_frame", CentroidFrame(0.05))
    samples = torch.randn(2, 64, 4)
    t = torch.tensor([0.2, -0.1, 0.3])
    moved = torch.cat([samples[..., :3] + t, samples[..., 3:]], dim=-1)
    assert torch.allclose(enc(moved), enc(samples) + t, atol=1e-5)
    with pytest.raises(ValueError, match="temperature"):
        CentroidFrame(0.0)
    with pytest.raises(ValueError, match="taken"):
        enc.add_wrapper("head", CentroidFrame())


def test_local_refiner_starts_as_the_identity_and_is_translation_equivariant():
    torch.manual_seed(0)
    enc = HandleEncoderNet(4, [8, 16], [16]).add_wrapper("centroid_frame", CentroidFrame(0.05))
    enc.add_wrapper("refiner", LocalHandleRefiner(4, [8, 16], [16], radius=0.5, neighbours=16, rounds=2))
    samples = torch.randn(2, 64, 4)
    centre = enc.centroid_frame.centroid(samples)
    local = torch.cat([samples[..., :3] - centre[:, None], samples[..., 3:]], dim=-1)
    global_reading = centre[:, None] + enc.head(enc.embedding(local)).view(2, 4, 3)
    assert torch.equal(enc(samples), global_reading)  # the refiner's output layer starts at zero
    for p in enc.refiner.head.net[-1].parameters():
        torch.nn.init.normal_(p, std=0.5)
    assert not torch.allclose(enc(samples), global_reading, atol=1e-3)
    t = torch.tensor([0.2, -0.1, 0.3])
    moved = torch.cat([samples[..., :3] + t, samples[..., 3:]], dim=-1)
    assert torch.allclose(enc(moved), enc(samples) + t, atol=1e-5)


def test_decoder_skip_layer_sees_the_input_again():
    dec = SDFDecoder(latent_dim=5, width=16, depth=8, skip_layers=[4])
    assert dec.layers[4].in_features == 16 + 5 + 3 and dec.layers[0].in_features == 5 + 3
    assert all(dec.layers[i].in_features == 16 for i in (1, 2, 3, 5, 6, 7))
    with pytest.raises(ValueError):
        SDFDecoder(latent_dim=5, width=16, depth=4, skip_layers=[4])


def test_decoder_geometric_init_is_a_sphere_sdf_that_keeps_its_scale_and_ignores_the_latent_at_first():
    torch.manual_seed(0)
    dec = SDFDecoder(24 + 16, 160, 6, [3], inputs=decoder_inputs(bands=4), init="geometric")
    xyz = torch.rand(2, 4096, 3) * 2 - 1
    latent = torch.randn(2, 24 + 16)
    with torch.no_grad():
        sdf = dec(latent, xyz)
        truth = xyz.norm(dim=-1) - 0.5
        assert torch.corrcoef(torch.stack([sdf.flatten(), truth.flatten()]))[0, 1] > 0.8
        assert (sdf[truth < -0.3] < 0).float().mean() > 0.9 and (sdf[truth > 0.6] > 0).float().mean() > 0.9
        # the latent, Fourier and skip-input columns start at zero: the latent has no effect yet
        assert torch.equal(sdf, dec(torch.zeros_like(latent), xyz))
        default = SDFDecoder(24 + 16, 160, 6, [3], inputs=decoder_inputs(bands=4))(latent, xyz)
        assert sdf.std() > 10 * default.std()  # PyTorch's init shrinks the activations layer by layer
    # the zero columns get gradients, so the latent starts to act after one step
    dec(latent, xyz).square().mean().backward()
    assert dec.layers[0].weight.grad[:, : 24 + 16].abs().sum() > 0
    assert dec.layers[3].weight.grad[:, 160:].abs().sum() > 0
    with pytest.raises(ValueError, match="init"):
        SDFDecoder(8, 16, 2, [1], init="sphere")
    with pytest.raises(ValueError, match="decoder.init"):
        network_config({"decoder": {"init": "sphere"}})


def test_paper_parameter_count():
    counts = count_parameters(network_config(preset_config("paper")["network"]))
    # worked out by hand: embedding 4->64->128->1024 = 140,736; heads 2048->512->256
    emb = (4 * 64 + 64) + (64 * 128 + 128) + (128 * 1024 + 1024)
    trunk = (2048 * 512 + 512) + (512 * 256 + 256)
    assert counts["handle_encoder"] == emb + trunk + (256 * 24 + 24)
    assert counts["style_residual_encoder"] == emb + trunk + 2 * (256 * 200 + 200)
    lat = 24 + 200 + 3
    assert counts["decoder"] == (lat * 512 + 512) + 6 * (512 * 512 + 512) + ((512 + lat) * 512 + 512) + (512 + 1)
    # the paper reports 4.5M for the network: the shared-trunk reading lands within 10%, separate heads do not
    assert abs(counts["main_total"] / 4.5e6 - 1) < 0.10
    assert abs(counts["main_total_separate_heads"] / 4.5e6 - 1) > 0.10
    assert counts["canonicalizer"] == (3 * 64 + 64) + (64 * 128 + 128) + (128 * 1024 + 1024) + trunk + (
        256 * 256 + 256
    ) + (256 * 256 + 256) + (256 * 512 + 512) + (512 * 6144 + 6144)


def test_presets_build_and_reject_unknown_keys():
    assert set(PRESET_NAMES) == {"paper", "paper-small", "cpu", "tiny"}
    for name in PRESET_NAMES:
        p = preset_config(name)
        network_config(p["network"])
        loss_config(p["losses"])
        for stage in ("canonicalizer", "handle_encoder", "autoencoder"):
            optim_config(p[stage]["optim"])
    assert preset_config("paper")["canonicalizer"]["optim"]["weight_decay"] == 0.0
    assert preset_config("paper")["autoencoder"]["optim"]["weight_decay"] == 0.005
    assert preset_config("cpu")["network"]["n_handles"] == 8 and preset_config("tiny")["network"]["n_handles"] == 8
    with pytest.raises(ValueError, match="n_handle"):
        network_config({"n_handle": 8})
    with pytest.raises(ValueError, match="sigmaa"):  # inside a component's section too
        network_config({"decoder": {"inputs": {"warp": {"sigmaa": 0.1}}}})
    with pytest.raises(ValueError, match="unknown preset"):
        preset_config("huge")
    with pytest.raises(ValueError, match="lr_drop_unit"):
        optim_config({"lr_drop_unit": "hour"})


def test_configs_are_omegaconf_structured():
    from omegaconf import OmegaConf

    from lightning_modules.config import LossConfig, NetworkConfig, OptimConfig

    for cls in (NetworkConfig, LossConfig, OptimConfig):
        OmegaConf.structured(cls)
    merged = OmegaConf.merge(OmegaConf.structured(NetworkConfig), preset_config("cpu")["network"])
    assert network_config(OmegaConf.to_container(merged)).decoder.skip_layers == [3]


def test_handle_prior_starts_as_the_identity_and_learns_the_collections_handle_sets():
    """Handle sets of a mirror-symmetric collection: two handles at (-w, 0, 0) and (w, 0, 0), w in [0.3, 0.9]. The
    trained denoiser keeps a move along the collection (both handles out), removes most of a move across it, and
    draws a one-sided move of one handle as the pair moved: half of it reaches the mirrored handle."""
    from lightning_modules.components.handle_prior import HandlePrior

    torch.manual_seed(0)
    prior = HandlePrior(2, [64, 64])
    h = torch.randn(5, 2, 3)
    assert torch.equal(prior(h), h)  # untrained: the identity
    opt = torch.optim.Adam(prior.parameters(), lr=3e-3)
    for _ in range(600):
        w = 0.3 + 0.6 * torch.rand(64)
        sets = torch.zeros(64, 2, 3)
        sets[:, 0, 0], sets[:, 1, 0] = -w, w
        loss = prior.denoising_loss(sets, noise=0.05)
        opt.zero_grad()
        loss.backward()
        opt.step()
    base = torch.tensor([[[-0.6, 0.0, 0.0], [0.6, 0.0, 0.0]]])
    with torch.no_grad():
        g0 = prior(base)
        along = prior(base + torch.tensor([[[-0.05, 0.0, 0.0], [0.05, 0.0, 0.0]]])) - g0
        across = prior(base + torch.tensor([[[0.0, 0.05, 0.0], [0.0, -0.05, 0.03]]])) - g0
        one_sided = prior(base + torch.tensor([[[0.0, 0.0, 0.0], [0.05, 0.0, 0.0]]])) - g0
    assert along[0, 1, 0] / 0.05 > 0.8 and -along[0, 0, 0] / 0.05 > 0.8
    assert across.norm() / torch.tensor([0.05, 0.05, 0.03]).norm() < 0.3
    assert 0.3 < one_sided[0, 1, 0] / 0.05 < 0.7 and 0.3 < -one_sided[0, 0, 0] / 0.05 < 0.7
    with pytest.raises(ValueError, match="hidden widths"):
        HandlePrior(2, [])
