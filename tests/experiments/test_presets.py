"""Presets, variants and studies as composed config files (experiments.presets)."""

from __future__ import annotations

import fnmatch

import pytest
import yaml

from experiments.config import ConfigError, flatten, load_config, preset_config
from experiments.presets import (
    CONFIG_ROOT,
    CompositionError,
    available,
    compose,
    compose_preset,
    ladder,
    preset_overrides,
)

#: The keys in which the faithful small preset may differ from `paper`: sizes only (widths, sample counts,
#: batches, stage lengths and their lr schedules as time caps, protocol and callback sizes, the trainer). A method
#: value (a loss weight, a switch, a frame, an init, a placement) set here fails the test below.
SIZE_KEYS = (
    "preset",
    "composed_from",
    "data.n_shapes",
    "data.uniform_per_item",
    "data.near_per_item",
    "data.surface_per_item",
    "network.handle_encoder.embed_widths",
    "network.handle_encoder.head_widths",
    "network.style_encoder.embed_widths",
    "network.style_encoder.head_widths",
    "network.style_encoder.style_dim",
    "network.style_encoder.residual_dim",
    "network.decoder.width",
    "network.decoder.depth",
    "network.decoder.skip_layers",
    "network.canonicalizer.points",
    "network.canonicalizer.embed_widths",
    "network.canonicalizer.encoder_widths",
    "network.canonicalizer.decoder_widths",
    "*.max_epochs",
    "*.max_steps",
    "*.max_minutes",
    "*.batch_size",
    "*.check_val_every_n_epoch",
    "*.optim.lr_drop_epoch",
    "*.optim.lr_drop_unit",
    "*.milestones_time_fraction",
    "trainer.*",
    "callbacks.*",
    "evaluation.*",
    "logger.*",
)


def _differences(a: dict, b: dict) -> dict:
    fa, fb = flatten(a), flatten(b)
    return {k: (fa.get(k), fb.get(k)) for k in sorted(set(fa) | set(fb)) if fa.get(k) != fb.get(k)}


def test_the_faithful_small_preset_differs_from_the_paper_in_sizes_only():
    diff = _differences(preset_config("paper"), preset_config("paper-small"))
    method = {k: v for k, v in diff.items() if not any(fnmatch.fnmatch(k, pattern) for pattern in SIZE_KEYS)}
    assert method == {}, f"paper-small changes method values: {method}"
    assert "network.decoder.width" in diff and "data.n_shapes" in diff  # it does shrink the sizes


def test_paper_small_keeps_every_method_choice_the_issue_names():
    cfg = load_config(None, ["preset=paper-small"])
    net, losses = cfg.network, cfg.losses
    assert net.decoder.inputs.warp is None and net.decoder.inputs.fourier is None and net.prior is None
    assert net.decoder.init == "default" and not net.style_encoder.pool_batch_norm
    assert net.handle_encoder.wrappers.centroid_frame is None and net.handle_encoder.wrappers.refiner is None
    assert cfg.handles.placement == "decoded" and cfg.handles.mirror_tolerance is None
    assert all(
        v == 0 for k, v in cfg.handle_encoder.augment.items() if k in ("translation", "scale", "blend", "perturb")
    )
    assert (losses.lambda_rec, losses.lambda_d, losses.lambda_ind, losses.lambda_rpen, losses.lambda_spen) == (
        100.0,
        100.0,
        100.0,
        1.0,
        0.1,
    )
    assert losses.use_d and losses.use_ind and losses.use_spen and losses.use_residual
    assert losses.ind.strategy == "paper" and losses.ind.style_weight == 1.0 and not losses.d_relative
    assert losses.ind.points is None and not losses.ind.matched_targets
    assert losses.clamp is None and losses.warmup_steps == 0 and cfg.autoencoder.ema_decay is None


def test_the_ladder_composes_the_cpu_preset_one_variant_per_row():
    rows = ladder("cpu")
    assert rows[0] == "presets/paper-small" and len(rows) > 5
    merged: dict = {}
    for row in rows:
        from experiments.presets import deep_merge

        deep_merge(merged, compose(row).merged())
    own = compose("presets/cpu").layers[-1].values
    from experiments.presets import deep_merge

    assert deep_merge(merged, own) == preset_overrides("cpu")
    for row in rows[1:]:  # each variant is one named switch with a comment saying what and where its study is
        path = CONFIG_ROOT / f"{row}.yaml"
        text = path.read_text()
        assert text.startswith("# ") and "docs/experiments/" in text, path
        assert "defaults" not in yaml.safe_load(text), path


def test_the_default_preset_trains_all_five_losses_with_nothing_hand_written_in_the_encoder():
    cfg = load_config(None, ["preset=cpu"])
    assert cfg.losses.use_d and cfg.losses.use_ind and cfg.losses.use_spen and cfg.losses.use_residual
    assert all(getattr(cfg.losses, f"lambda_{n}") > 0 for n in ("rec", "d", "ind", "rpen", "spen"))
    assert not any("mirror_keep" in k or "encode_fit" in k for k in flatten(preset_config("cpu")))


def test_an_experiment_yaml_changes_no_method_value_under_the_paper_preset():
    """chairs' departures belong to the cpu preset's chairs variant (applied by data.family), not chairs.yaml."""
    chairs = load_config(CONFIG_ROOT.parent / "chairs.yaml", ["preset=paper"])
    planes = load_config(CONFIG_ROOT.parent / "airplanes.yaml", ["preset=paper"])
    assert chairs.losses == planes.losses and chairs.network == planes.network
    cpu_chairs = load_config(CONFIG_ROOT.parent / "chairs.yaml")
    assert "variants/collections/chairs-cpu" in cpu_chairs.composed_from and cpu_chairs.losses.lambda_ind == 30.0


def test_composition_records_its_files_and_extra_files_come_after_the_yaml(tmp_path):
    cfg = load_config(CONFIG_ROOT.parent / "airplanes.yaml", ["+studies/ladder", "autoencoder.max_steps=7"])
    assert cfg.composed_from[0] == "presets/paper" and cfg.composed_from[-1] == "studies/ladder"
    assert cfg.composed_from.index("presets/cpu") < cfg.composed_from.index(str(CONFIG_ROOT.parent / "airplanes.yaml"))
    assert cfg.autoencoder.max_steps == 7  # key=value beats every file
    own = tmp_path / "e.yaml"
    own.write_text("defaults:\n  - variants/decoder/fourier\nname: e\npreset: paper-small\n")
    cfg = load_config(own)
    assert cfg.network.decoder.inputs.fourier.bands == 4 and "variants/decoder/fourier" in cfg.composed_from


def test_bad_references_name_the_file_and_what_exists(tmp_path):
    with pytest.raises(CompositionError, match="nearest: variants/decoder/fourier"):
        compose("variants/decoder/fourir")
    with pytest.raises(ConfigError, match="unknown preset 'huge'"):
        load_config(None, ["preset=huge"])
    loop = tmp_path / "a.yaml"
    loop.write_text(f"defaults:\n  - {loop}\n")
    with pytest.raises(CompositionError, match="include each other"):
        compose(str(loop))
    bad = tmp_path / "b.yaml"
    bad.write_text("defaults:\n  - variants/decoder/fourier\nnetwork:\n  decoder:\n    widht: 3\n")
    with pytest.raises(ConfigError, match="widht"):
        load_config(bad)
    with pytest.raises(ConfigError, match="not of the form key=value"):
        load_config(None, ["studies/ladder"])


def test_every_config_file_composes_over_the_schema():
    for reference in available():
        if reference.startswith("presets/"):
            load_config(None, [f"preset={reference.split('/', 1)[1]}"])
        else:
            load_config(None, ["preset=paper-small", f"+{reference}"])
    assert [layer.name for layer in compose_preset("tiny").layers] == ["presets/paper", "presets/tiny"]
