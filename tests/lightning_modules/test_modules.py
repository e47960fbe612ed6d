"""The three LightningModules: overfitting, the frozen handle encoder, checkpoints, precision, logging."""

import copy

import pytest
import torch
from torch.utils.data import DataLoader

from experiments.config import preset_config
from geometry.chamfer import chamfer_squared
from lightning_modules.canonicalizer_module import CanonicalizerModule
from lightning_modules.handle_encoder_module import HandleEncoderModule
from lightning_modules.style_autoencoder_module import StyleAutoencoderModule
from tests.lightning_modules.synthetic import collate, fit, with_corner_handles

TINY = preset_config("tiny")


def tiny_optim(stage: str, **kw) -> dict:
    return {**TINY[stage]["optim"], **kw}


@pytest.fixture(scope="module")
def handle_ckpt(tmp_path_factory, shapes4) -> str:
    """A handle encoder trained (real Trainer fit) on the corner handles of the 4 shapes."""
    torch.manual_seed(0)
    items = with_corner_handles(shapes4)
    module = HandleEncoderModule(TINY["network"], tiny_optim("handle_encoder", lr=3e-3))
    trainer = fit(module, items, max_steps=150)
    assert trainer.callback_metrics["train/loss"] < 0.02
    path = tmp_path_factory.mktemp("handles") / "handle_encoder.ckpt"
    trainer.save_checkpoint(path)
    return str(path)


def ae_module(handle_ckpt: str | None, ind: dict | None = None, **loss_overrides) -> StyleAutoencoderModule:
    """The tiny preset's autoencoder with LossConfig fields overridden (`ind`: fields of `losses.ind`)."""
    losses = {**TINY["losses"], **loss_overrides, "ind": {**TINY["losses"]["ind"], **(ind or {})}}
    return StyleAutoencoderModule(
        TINY["network"], losses, tiny_optim("autoencoder", lr=3e-3), handle_encoder_checkpoint=handle_ckpt
    )


# ---------------------------------------------------------------------------------------------- overfit


def overfit(module: StyleAutoencoderModule, shapes, steps: int):
    """Fit `steps` steps on `shapes`; returns (L_rec before, the loss terms after in eval mode, trainer)."""
    batch = collate(shapes)
    with torch.no_grad():
        before = module.compute_losses(batch)[1]["rec"].item()
    trainer = fit(module, shapes, max_steps=steps)
    module.eval()
    with torch.no_grad():
        terms = module.compute_losses(batch)[1]
    return before, terms, trainer


def test_canonicalizer_overfits_8_shapes(shapes8):
    torch.manual_seed(0)
    module = CanonicalizerModule(TINY["network"], tiny_optim("canonicalizer", lr=3e-3))
    batch = collate(shapes8)
    with torch.no_grad():
        before = chamfer_squared(module(batch["surface"]), batch["surface"]).mean().item()
    trainer = fit(module, shapes8, max_steps=150)
    module.eval()
    with torch.no_grad():
        after = chamfer_squared(module(batch["surface"]), batch["surface"]).mean().item()
    assert after < before / 5, (before, after)
    metrics = trainer.validate(module, DataLoader(shapes8, batch_size=4, collate_fn=collate), verbose=False)[0]
    assert 0 < metrics["val/chamfer"] < 0.5  # mean Euclidean Chamfer, normalised units


def test_autoencoder_overfits_4_shapes(shapes4, handle_ckpt):
    """All five terms active. lambda_ind is 10 here: with the paper's 100, L_ind (a norm over 3k + S
    numbers, not squared) dominates a tiny network for the first hundreds of steps, more than a test can
    spend; at 100 the same run still falls ~3.4x in 400 steps."""
    torch.manual_seed(0)
    module = ae_module(handle_ckpt, lambda_ind=10.0, handle_weight_init=0.1)
    before, terms, trainer = overfit(module, shapes4, steps=250)
    after = terms["rec"].item()
    assert after < before / 5, (before, after)
    assert set(terms) >= {"rec", "d", "ind", "spen", "rpen", "style_spread"}
    for key in (
        "train/loss",
        "train/loss_rec",
        "train/loss_d",
        "train/loss_ind",
        "train/loss_spen",
        "train/loss_rpen",
        "train/style_spread",
    ):
        assert key in trainer.callback_metrics and torch.isfinite(trainer.callback_metrics[key])


def test_decode_all_orders_by_index(shapes8):
    module = CanonicalizerModule(TINY["network"], tiny_optim("canonicalizer"))
    items = list(reversed(shapes8))
    decoded, index = module.decode_all(DataLoader(items, batch_size=3, collate_fn=collate), return_index=True)
    assert decoded.shape == (8, TINY["network"]["canonicalizer"]["points"], 3)
    assert index.tolist() == list(range(8))
    with torch.no_grad():
        assert torch.allclose(decoded[2], module(shapes8[2]["surface"][None])[0], atol=1e-6)


# ---------------------------------------------------------------------------------------------- frozen f_H


def test_handle_encoder_frozen_during_stage3(shapes4, handle_ckpt):
    module = ae_module(handle_ckpt)
    frozen = copy.deepcopy(module.handle_encoder.state_dict())
    reference = HandleEncoderModule.load_from_checkpoint(handle_ckpt).net.state_dict()
    assert all(torch.equal(frozen[k], reference[k]) for k in reference)  # weights came from the checkpoint
    trained_before = copy.deepcopy(module.decoder.state_dict())
    fit(module, shapes4, max_steps=4, batch_size=2)
    after = module.handle_encoder.state_dict()
    assert all(torch.equal(frozen[k], after[k]) for k in frozen)
    assert any(not torch.equal(trained_before[k], v) for k, v in module.decoder.state_dict().items())
    module.train()
    assert not module.handle_encoder.training and module.decoder.training
    assert all(not p.requires_grad for p in module.handle_encoder.parameters())
    opt = module.configure_optimizers()
    opt = opt["optimizer"] if isinstance(opt, dict) else opt
    in_opt = {id(p) for g in opt.param_groups for p in g["params"]}
    assert not any(id(p) in in_opt for p in module.handle_encoder.parameters())
    assert all(id(p) in in_opt for p in module.decoder.parameters())
    assert id(module.handle_weight_raw) in in_opt


def test_ind_gradients_pass_through_frozen_encoder(shapes4, handle_ckpt):
    module = ae_module(handle_ckpt)
    batch = collate(shapes4)
    uniform = batch["uniform"]
    with torch.no_grad():
        handles = module.handle_encoder(uniform)
    style, _ = module.style_encoder(uniform)
    module._independence(uniform, handles, style).backward()
    assert all(p.grad is None for p in module.handle_encoder.parameters())
    assert all(p.grad is not None and p.grad.abs().sum() > 0 for p in module.decoder.parameters())
    assert all(p.grad is not None and p.grad.abs().sum() > 0 for p in module.style_encoder.embedding.parameters())

    # The handle term alone: ||f_H(g(h_i, s_{i+1})) - h_i|| reaches the decoder only THROUGH f_H.
    module.zero_grad()
    style, _ = module.style_encoder(uniform)
    xyz = uniform[:-1, :, :3]
    sdf = module.decode(handles[:-1], style[1:], xyz)
    h_re = module.handle_encoder(torch.cat([xyz, sdf.unsqueeze(-1)], dim=-1))
    torch.linalg.vector_norm((h_re - handles[:-1]).flatten(1), dim=-1).mean().backward()
    assert all(p.grad is None for p in module.handle_encoder.parameters())
    assert module.decoder.output.weight.grad.abs().sum() > 0
    assert module.style_encoder.style_out.weight.grad.abs().sum() > 0


@pytest.mark.parametrize("matched", [False, True])
def test_ind_decoder_only_strategy_leaves_the_style_encoder_alone(shapes4, handle_ckpt, matched):
    """`losses.ind.strategy=decoder_only`: L_ind's gradients reach the decoder only, with the same loss value (also with
    the targets re-encoded from a subset of the samples)."""
    batch = collate(shapes4)
    uniform = batch["uniform"]
    subset = {"points": uniform.shape[1] // 2, "matched_targets": True} if matched else {}
    values = {}
    for mode in ("paper", "decoder_only"):
        torch.manual_seed(0)
        module = ae_module(handle_ckpt, ind={"strategy": mode, **subset})
        torch.manual_seed(1)  # the same random subset in both modes
        with torch.no_grad():
            handles = module.handle_encoder(uniform)
        style, _ = module.style_encoder(uniform)
        loss = module._independence(uniform, handles, style)
        loss.backward()
        values[mode] = loss.item()
        assert all(p.grad is not None and p.grad.abs().sum() > 0 for p in module.decoder.parameters())
        style_grads = [p.grad for p in module.style_encoder.parameters()]
        if mode == "paper":
            assert any(g is not None and g.abs().sum() > 0 for g in style_grads)
        else:
            assert all(g is None for g in style_grads)
    assert values["decoder_only"] == pytest.approx(values["paper"], rel=1e-6)
    with pytest.raises(ValueError, match="ind.strategy"):
        ae_module(handle_ckpt, ind={"strategy": "style"})


@pytest.mark.parametrize("matched", [False, True])
def test_ind_without_its_style_term_skips_the_style_half(shapes4, handle_ckpt, matched):
    """`losses.ind.style_weight=0` decodes and re-encodes the handle half alone: the same value and gradients
    (decoder and style encoder, which the handle term reaches through s_{i+1}) as the whole term with a style
    weight too small to count."""
    batch = collate(shapes4)
    uniform = batch["uniform"]
    subset = {"points": uniform.shape[1] // 2, "matched_targets": True} if matched else {}
    results = {}
    for weight in (0.0, 1e-30):
        torch.manual_seed(0)
        module = ae_module(handle_ckpt, ind={"style_weight": weight, **subset})
        torch.manual_seed(1)
        with torch.no_grad():
            handles = module.handle_encoder(uniform)
        style, _ = module.style_encoder(uniform)
        rows = []
        decode = module.decoder.forward
        module.decoder.forward = lambda lat, xyz, rows=rows, decode=decode: (
            rows.append(lat.shape[0]) or decode(lat, xyz)
        )
        loss = module._independence(uniform, handles, style)
        assert rows == [len(uniform) - 1 if weight == 0 else 2 * (len(uniform) - 1)]  # pairs decoded
        loss.backward()
        grads = [p.grad for p in [*module.decoder.parameters(), *module.style_encoder.parameters()]]
        results[weight] = (loss.item(), [torch.zeros(()) if g is None else g.clone() for g in grads])
    (v0, grads0), (v1, grads1) = results[0.0], results[1e-30]
    assert v0 == pytest.approx(v1, rel=1e-6) and v0 > 0
    assert sum(float(g.abs().sum()) for g in grads0) > 0
    for g0, g1 in zip(grads0, grads1):
        torch.testing.assert_close(g0, g1, rtol=1e-5, atol=1e-8)


def test_handle_encoder_checkpoint_errors(tmp_path, handle_ckpt):
    with pytest.raises(FileNotFoundError, match="not found"):
        ae_module(str(tmp_path / "missing.ckpt"))
    net = {**TINY["network"], "n_handles": 5}
    with pytest.raises(ValueError, match="do not fit"):
        StyleAutoencoderModule(net, TINY["losses"], tiny_optim("autoencoder"), handle_encoder_checkpoint=handle_ckpt)


# ---------------------------------------------------------------------------------------------- losses wiring


def test_total_is_weighted_sum_and_ablations(shapes4):
    batch = collate(shapes4[:3])
    lam = {"lambda_rec": 2.0, "lambda_d": 3.0, "lambda_ind": 5.0, "lambda_rpen": 7.0, "lambda_spen": 11.0}
    torch.manual_seed(0)
    module = ae_module(None, **lam)
    module.eval()  # fixed L_ind subset
    with torch.no_grad():
        total, terms, _ = module.compute_losses(batch)
    expected = sum(lam[f"lambda_{k}"] * terms[k] for k in ("rec", "d", "ind", "rpen", "spen"))
    assert total.item() == pytest.approx(expected.item(), rel=1e-5)

    no_res = ae_module(None, use_residual=False)
    code = no_res.encode(batch["uniform"])
    assert code["residual"].shape == (3, 0)
    _, terms, _ = no_res.compute_losses(batch)
    assert "rpen" not in terms
    for flag, key in (("use_d", "d"), ("use_ind", "ind")):
        _, terms, _ = ae_module(None, **{flag: False}).compute_losses(batch)
        assert key not in terms
    m = ae_module(None, use_spen=False, **lam)
    m.eval()
    with torch.no_grad():
        total, terms, _ = m.compute_losses(batch)
    assert total.item() == pytest.approx(
        sum(lam[f"lambda_{k}"] * terms[k] for k in ("rec", "d", "ind", "rpen")).item(), rel=1e-5
    )
    assert not ae_module(None, use_d=False).handle_weight_raw.requires_grad


def test_encode_decode_api_shapes(shapes4):
    module = ae_module(None)
    batch = collate(shapes4)
    code = module.encode(batch["uniform"])
    k, s = TINY["network"]["n_handles"], TINY["network"]["style_encoder"]["style_dim"]
    assert code["handles"].shape == (4, k, 3) and code["style"].shape == (4, s)
    xyz = torch.rand(4, 100, 3)
    out = module.decode(code["handles"], code["style"], xyz)
    assert out.shape == (4, 100)
    assert torch.equal(out, module.decode_cached(module.decoder_cache(code["handles"], code["style"]), xyz))
    with pytest.raises(ValueError):
        module.decode(code["handles"][:, :3], code["style"], xyz)


# ---------------------------------------------------------------------------------------------- optimiser


def test_lr_drop_and_weight_decay(shapes4):
    optim = tiny_optim("autoencoder", lr=1e-3, lr_after=2e-4, lr_drop_epoch=2, lr_drop_unit="step")
    module = StyleAutoencoderModule(TINY["network"], TINY["losses"], optim)
    trainer = fit(module, shapes4, max_steps=3, batch_size=2)
    opt = trainer.optimizers[0]
    assert isinstance(opt, torch.optim.AdamW) and opt.defaults["amsgrad"]
    assert opt.param_groups[0]["lr"] == pytest.approx(2e-4)
    assert opt.param_groups[0]["weight_decay"] == pytest.approx(0.005)
    canon = CanonicalizerModule(TINY["network"], TINY["canonicalizer"]["optim"]).configure_optimizers()
    canon = canon["optimizer"] if isinstance(canon, dict) else canon
    assert canon.param_groups[0]["weight_decay"] == 0.0 and canon.param_groups[0]["lr"] == pytest.approx(1e-3)
    sched = StyleAutoencoderModule(
        TINY["network"], TINY["losses"], tiny_optim("autoencoder", lr_drop_epoch=5)
    ).configure_optimizers()
    assert sched["lr_scheduler"]["interval"] == "epoch" and sched["lr_scheduler"]["scheduler"].milestones == {5: 1}


# ---------------------------------------------------------------------------------------------- checkpoints


def _roundtrip(module, items, path):
    trainer = fit(module, items, max_steps=2, batch_size=2)
    trainer.save_checkpoint(path)
    return type(module).load_from_checkpoint(path)


def test_checkpoints_reload_alone(tmp_path, shapes4, handle_ckpt):
    import shutil

    batch = collate(shapes4)
    items = with_corner_handles(shapes4)

    canon = _roundtrip(CanonicalizerModule(TINY["network"], tiny_optim("canonicalizer")), items, tmp_path / "c.ckpt")
    handle = _roundtrip(HandleEncoderModule(TINY["network"], tiny_optim("handle_encoder")), items, tmp_path / "h.ckpt")
    own = tmp_path / "copy_of_handles.ckpt"
    shutil.copy(handle_ckpt, own)
    ae = StyleAutoencoderModule(
        TINY["network"], TINY["losses"], tiny_optim("autoencoder"), handle_encoder_checkpoint=str(own)
    )
    ae_fit = fit(ae, items, max_steps=2, batch_size=2)
    ae_fit.save_checkpoint(tmp_path / "a.ckpt")
    own.unlink()  # the autoencoder checkpoint must not need the handle encoder file
    ae2 = StyleAutoencoderModule.load_from_checkpoint(tmp_path / "a.ckpt")
    assert ae2.hparams["handle_encoder_source"] == str(own)

    c1 = CanonicalizerModule.load_from_checkpoint(tmp_path / "c.ckpt")
    h1 = HandleEncoderModule.load_from_checkpoint(tmp_path / "h.ckpt")
    for m in (canon, handle, ae, ae2, c1, h1):
        m.eval()
    with torch.no_grad():
        assert torch.equal(canon(batch["surface"]), c1(batch["surface"]))
        assert torch.equal(handle(batch["uniform"]), h1(batch["uniform"]))
        xyz = batch["near"][..., :3]
        assert torch.equal(ae(batch["uniform"], xyz), ae2(batch["uniform"], xyz))
        assert torch.equal(ae.handle_weights, ae2.handle_weights)
    assert not any(p.requires_grad for p in ae2.handle_encoder.parameters())


def test_weight_average_of_the_autoencoder_is_its_checkpoint(tmp_path, shapes4, handle_ckpt):
    """The averaged module (a copy of the whole autoencoder, frozen handle encoder included) ends up in the
    module and its checkpoint; the frozen encoder is averaged into itself."""
    from callbacks.weight_average import WeightAverage

    items = with_corner_handles(shapes4)
    ae = ae_module(handle_ckpt)
    frozen = copy.deepcopy(ae.handle_encoder.state_dict())
    average = WeightAverage(decay=0.5)
    trainer = fit(ae, items, max_steps=3, batch_size=2, callbacks=[average])
    assert int(average._average_model.n_averaged) == 3
    for name, value in ae.handle_encoder.state_dict().items():
        assert torch.equal(value, frozen[name]), name
    trainer.save_checkpoint(tmp_path / "a.ckpt")
    reloaded = StyleAutoencoderModule.load_from_checkpoint(tmp_path / "a.ckpt")
    averaged = average._average_model.module
    for (name, p), q in zip(averaged.named_parameters(), reloaded.parameters()):
        assert torch.equal(p.detach(), q.detach()), name


# ---------------------------------------------------------------------------------------------- precision


def test_bf16_mixed_steps(shapes4):
    items = with_corner_handles(shapes4)
    for module in (
        CanonicalizerModule(TINY["network"], tiny_optim("canonicalizer")),
        HandleEncoderModule(TINY["network"], tiny_optim("handle_encoder")),
        StyleAutoencoderModule(TINY["network"], TINY["losses"], tiny_optim("autoencoder")),
    ):
        before = copy.deepcopy(module.state_dict())
        trainer = fit(module, items, max_steps=2, batch_size=2, precision="bf16-mixed")
        assert torch.isfinite(trainer.callback_metrics["train/loss"])
        changed = [
            k for k, v in module.state_dict().items() if v.dtype.is_floating_point and not torch.equal(before[k], v)
        ]
        assert changed, type(module).__name__
        assert all(v.dtype == torch.float32 for v in module.state_dict().values() if v.dtype.is_floating_point)


def test_uniform_positions_must_be_shared(shapes4):
    batch = collate(shapes4)
    batch["uniform"] = batch["uniform"].clone()
    batch["uniform"][1, 0, 0] += 0.01
    with pytest.raises(ValueError, match="SAME positions"):
        ae_module(None).compute_losses(batch)


def test_ind_matched_targets_cancel_the_count_bias(shapes4, handle_ckpt):
    """A decoder that returns each shape's true SDF, on a batch of one shape twice: the swapped decodes
    ARE the true shape, so L_ind is what the point count alone leaves; with matched targets it is 0."""
    batch = collate([shapes4[0], shapes4[0]])
    uniform = batch["uniform"]
    values = {}
    for matched in (False, True):
        module = ae_module(handle_ckpt, ind={"points": 64, "matched_targets": matched})
        module.eval()  # the first `points` samples, the same subset in both runs

        def true_sdf(latent, xyz, _u=uniform):
            return _u[:1, : xyz.shape[1], 3].expand(xyz.shape[0], -1)

        module.decoder.forward = true_sdf
        with torch.no_grad():
            handles = module.handle_encoder(uniform)
            style, _ = module.style_encoder(uniform)
            values[matched] = module._independence(uniform, handles, style).item()
    assert values[True] == pytest.approx(0.0, abs=1e-5)
    assert values[False] > 1e-3


def test_handle_fit_recovers_moved_handles_of_a_warp_only_decoder():
    """With handles acting only through the decoder's warp, a shape decoded at moved handles is the same
    shape moved: the editor's decoder fit (`editing.codec.fit_handles`, an inference-time option) finds the move
    the feed-forward encoder misses. The decoder's MLP is replaced by the exact SDF of balls at the reference
    handles."""
    from editing import codec

    torch.manual_seed(0)
    network = copy.deepcopy(TINY["network"])
    network["decoder"]["inputs"]["warp"] = {"sigma": 0.15, "handle_input": False}
    module = StyleAutoencoderModule(network, TINY["losses"], tiny_optim("autoencoder")).eval()
    k = module.n_handles
    grid = torch.tensor([[x, y, z] for x in (-0.5, 0.5) for y in (-0.5, 0.5) for z in (-0.5, 0.5)])
    reference = grid[:k]
    module.decoder.inputs["warp"].reference_handles.copy_(reference)

    def balls(_cache, xyz):
        return (torch.cdist(xyz, reference[None].expand(len(xyz), -1, -1)) - 0.25).amin(dim=-1)

    module.decoder._forward_plain = module.decoder._forward_fused = balls
    module.decoder._forward_inference = lambda cache, xyz: balls(
        cache, module.decoder.inputs["warp"](xyz, cache.handles)
    )
    xyz = torch.rand(1, 4096, 3) * 2.2 - 1.1
    with torch.no_grad():
        style, _ = module.style_encoder(torch.cat([xyz, torch.zeros(1, 4096, 1)], dim=-1))
        moved = reference[None] + (torch.rand(1, k, 3) * 2 - 1) * 0.05
        target = torch.cat([xyz, module.decode(moved, style, xyz)[..., None]], dim=-1)
        module.handle_encoder.forward = lambda _samples: reference[None].clone()  # reads no move at all
        assert torch.equal(module.encode(target)["handles"], reference[None])
    fitted = codec.fit_handles(module, xyz[0], target[..., 3], reference[None], style, steps=100, lr=0.01, points=1024)
    before = torch.linalg.norm(moved - reference, dim=-1).mean()
    after = torch.linalg.norm(moved - fitted, dim=-1).mean()
    assert after < 0.2 * before
    assert all(p.grad is None for p in module.parameters())
