"""Saved configs and checkpoints of the flat network layout load as the nested one (config_migration)."""

import copy
from dataclasses import asdict

import torch

from experiments.config import preset_config
from lightning_modules.config import loss_config, network_config
from lightning_modules.config_migration import migrate_config
from lightning_modules.style_autoencoder_module import StyleAutoencoderModule

#: The chairs config of the cpu preset as a run folder of the flat layout saved it (network and losses).
FLAT_CPU_CHAIRS = {
    "network": {
        "n_handles": 8,
        "embed_widths": [32, 64, 256],
        "handle_head_widths": [256, 128],
        "handle_encoder_frame": "surface_centroid",
        "handle_frame_temperature": 0.05,
        "handle_refine_rounds": 2,
        "handle_refine_widths": [64, 128],
        "handle_refine_radius": 0.4,
        "handle_refine_neighbours": 128,
        "style_head_widths": [256, 128],
        "shared_style_trunk": True,
        "style_dim": 64,
        "residual_dim": 32,
        "decoder_width": 160,
        "decoder_depth": 6,
        "decoder_skip_layers": [3],
        "decoder_handle_warp": True,
        "decoder_warp_sigma": 0.15,
        "decoder_handle_input": False,
        "decoder_fourier_bands": 4,
        "decoder_init": "geometric",
        "handle_prior_widths": [128, 128],
        "style_pool_batch_norm": True,
        "negative_slope": 0.01,
        "canonicalizer_points": 512,
        "canonicalizer_embed_widths": [32, 64, 256],
        "canonicalizer_encoder_widths": [256, 128, 128],
        "canonicalizer_decoder_widths": [128, 256],
    },
    "losses": {
        "lambda_rec": 100.0,
        "lambda_d": 10.0,
        "lambda_ind": 30.0,
        "lambda_rpen": 1.0,
        "lambda_spen": 0.1,
        "use_residual": True,
        "use_ind": True,
        "use_spen": True,
        "use_d": True,
        "clamp": 0.1,
        "ind_points": 512,
        "ind_matched_targets": True,
        "handle_weight_init": 0.1,
        "warmup_steps": 400,
        "ramp_steps": 200,
        "ind_trains": "decoder",
        "d_relative": True,
        "ind_style_weight": 0.0,
        "lambda_prior": 100.0,
        "prior_noise": 0.05,
    },
    "name": "chairs",
}


def test_a_flat_config_migrates_to_the_nested_one_of_the_same_preset():
    from experiments.config import load_config
    from tests.experiments.tiny_pipeline import ROOT

    nested = load_config(ROOT / "experiments" / "chairs.yaml")
    migrated = migrate_config(FLAT_CPU_CHAIRS)
    assert asdict(network_config(migrated["network"])) == asdict(network_config(dict(nested.network)))
    assert asdict(loss_config(migrated["losses"])) == asdict(loss_config(dict(nested.losses)))
    assert migrated["name"] == "chairs" and "ind_points" in FLAT_CPU_CHAIRS["losses"]  # a copy, the input untouched
    assert migrate_config(migrated) == migrated  # a nested config comes back equal


def test_switched_off_flat_components_are_null_sections():
    flat = copy.deepcopy(FLAT_CPU_CHAIRS)
    flat["network"].update(
        handle_encoder_frame="absolute",
        handle_refine_rounds=0,
        decoder_handle_warp=False,
        decoder_fourier_bands=0,
        handle_prior_widths=[],
    )
    flat["losses"]["ind_trains"] = "all"
    out = migrate_config(flat)
    net = network_config(out["network"])
    assert net.handle_encoder.wrappers.centroid_frame is None and net.handle_encoder.wrappers.refiner is None
    assert net.decoder.inputs.warp is None and net.decoder.inputs.fourier is None and net.prior is None
    assert loss_config(out["losses"]).ind.strategy == "paper"
    partial = migrate_config({"network": {"decoder_width": 96, "style_dim": 5}})["network"]  # only what it holds
    assert partial == {"decoder": {"width": 96}, "style_encoder": {"style_dim": 5}}


def test_a_checkpoint_of_the_flat_layout_loads(tmp_path):
    """Flat hyper-parameters and the warp's former state-dict names (`decoder.log_warp_sigma`,
    `decoder.reference_handles`) load into the same weights."""
    tiny = preset_config("tiny")
    network = copy.deepcopy(tiny["network"])
    network["decoder"]["inputs"]["warp"] = {"sigma": 0.15, "handle_input": False}
    torch.manual_seed(0)
    module = StyleAutoencoderModule(network, tiny["losses"], tiny["autoencoder"]["optim"])
    module.decoder.inputs["warp"].reference_handles.normal_()
    flat_net = {
        "n_handles": 8,
        "embed_widths": [16, 32, 64],
        "handle_head_widths": [64, 32],
        "style_head_widths": [64, 32],
        "style_dim": 16,
        "residual_dim": 8,
        "decoder_width": 96,
        "decoder_depth": 4,
        "decoder_skip_layers": [2],
        "decoder_handle_warp": True,
        "decoder_warp_sigma": 0.15,
        "decoder_handle_input": False,
        "canonicalizer_points": 128,
        "canonicalizer_embed_widths": [16, 32, 64],
        "canonicalizer_encoder_widths": [64, 32, 32],
        "canonicalizer_decoder_widths": [64, 128],
    }
    flat_losses = {k: v for k, v in tiny["losses"].items() if k != "ind"} | {"ind_points": 256, "ind_trains": "all"}
    renamed = {"decoder.inputs.warp.log_sigma": "decoder.log_warp_sigma"}
    renamed["decoder.inputs.warp.reference_handles"] = "decoder.reference_handles"
    state = {renamed.get(k, k): v for k, v in module.state_dict().items()}
    path = tmp_path / "flat.ckpt"
    hparams = {"network": flat_net, "losses": flat_losses, "optim": tiny["autoencoder"]["optim"]}
    torch.save({"state_dict": state, "hyper_parameters": hparams, "pytorch-lightning_version": "2.4.0"}, path)
    loaded = StyleAutoencoderModule.load_from_checkpoint(str(path))
    assert loaded.net_cfg == module.net_cfg and loaded.loss_cfg == module.loss_cfg
    mine, theirs = module.state_dict(), loaded.state_dict()
    assert mine.keys() == theirs.keys() and all(torch.equal(mine[k], theirs[k]) for k in mine)
    assert loaded.hparams["network"]["decoder"]["inputs"]["warp"]["sigma"] == 0.15  # saved again nested
