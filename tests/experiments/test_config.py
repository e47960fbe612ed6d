from pathlib import Path

import pytest
import yaml
from omegaconf import OmegaConf

from experiments.config import ConfigError, load_config, to_yaml

EXPERIMENTS = sorted(Path(__file__).resolve().parents[2].joinpath("experiments").glob("*.yaml"))


def test_there_are_experiments():
    names = {p.stem for p in EXPERIMENTS}
    assert {"airplanes", "chairs", "tables", "cars"} <= names
    assert any(OmegaConf.load(p).data.source == "mesh_folder" for p in EXPERIMENTS)


@pytest.mark.parametrize("path", EXPERIMENTS, ids=lambda p: p.stem)
def test_every_experiment_yaml_loads(path):
    cfg = load_config(path)
    assert cfg.name == path.stem
    # the resolved config round-trips as plain YAML
    again = OmegaConf.create(to_yaml(cfg))
    assert again.network.n_handles == cfg.network.n_handles


def test_preset_then_yaml_then_overrides(tmp_path):
    yaml = tmp_path / "e.yaml"
    yaml.write_text("name: e\npreset: tiny\nautoencoder:\n  batch_size: 3\n")
    cfg = load_config(yaml, ["autoencoder.max_epochs=7"])
    assert cfg.autoencoder.batch_size == 3  # yaml beats preset
    assert cfg.autoencoder.max_epochs == 7  # command line beats yaml
    from experiments.presets import preset_overrides

    tiny, cpu = (
        preset_overrides("tiny")["network"]["decoder"]["width"],
        preset_overrides("cpu")["network"]["decoder"]["width"],
    )
    assert tiny != cpu
    assert cfg.network.decoder.width == tiny  # the tiny preset's value
    assert load_config(yaml, ["preset=cpu"]).network.decoder.width == cpu


def test_unknown_key_names_nearest_valid(tmp_path):
    with pytest.raises(ConfigError) as err:
        load_config(EXPERIMENTS[0], ["autoencoder.batchsize=4"])
    assert "autoencoder.batchsize" in str(err.value) and "autoencoder.batch_size" in str(err.value)


def test_wrong_type_names_key_and_type():
    with pytest.raises(ConfigError) as err:
        load_config(EXPERIMENTS[0], ["autoencoder.batch_size=many"])
    assert "autoencoder.batch_size" in str(err.value) and "int" in str(err.value)


def test_bad_choice_and_bad_override_form():
    with pytest.raises(ConfigError, match="logger.mode"):
        load_config(EXPERIMENTS[0], ["logger.mode=cloud"])
    with pytest.raises(ConfigError, match="key=value"):
        load_config(EXPERIMENTS[0], ["autoencoder.batch_size"])
    with pytest.raises(ConfigError, match="unknown preset|preset"):
        load_config(EXPERIMENTS[0], ["preset=huge"])
    with pytest.raises(ConfigError, match=r"autoencoder\.ema_decay.*1\.5"):
        load_config(EXPERIMENTS[0], ["autoencoder.ema_decay=1.5"])
    with pytest.raises(ConfigError, match=r"canonicalizer\.ema_start_step.*-3"):
        load_config(EXPERIMENTS[0], ["canonicalizer.ema_start_step=-3"])
    with pytest.raises(ConfigError, match=r"autoencoder\.milestones_time_fraction.*1\.5"):
        load_config(EXPERIMENTS[0], ["autoencoder.milestones_time_fraction=1.5"])
    with pytest.raises(ConfigError, match=r"autoencoder\.milestones_time_fraction.*needs 'autoencoder\.max_minutes'"):
        load_config(EXPERIMENTS[0], ["autoencoder.milestones_time_fraction=0.5", "autoencoder.max_minutes=null"])


def test_config_command_prints_the_resolved_config(capsys):
    from omegaconf import OmegaConf

    from experiments.cli import main

    airplanes = Path(__file__).resolve().parents[2] / "experiments" / "airplanes.yaml"
    assert (
        main(["config", str(airplanes), "preset=tiny", "autoencoder.max_epochs=7", "callbacks.mesh_max_faces=123"]) == 0
    )
    printed = OmegaConf.create(capsys.readouterr().out)
    expected = load_config(airplanes, ["preset=tiny", "autoencoder.max_epochs=7", "callbacks.mesh_max_faces=123"])
    assert printed == expected
    assert printed.autoencoder.max_epochs == 7 and printed.data.n_shapes == 12 and printed.logger.log_model is None
    assert main(["config", str(airplanes), "autoencoder.max_epoch=7"]) == 2
    assert "unknown config key 'autoencoder.max_epoch'" in capsys.readouterr().err
    assert main(["config", str(airplanes), "callbacks.mesh_max_faces=-1"]) == 2


def test_a_run_config_of_the_flat_network_layout_loads(tmp_path):
    """A run's config.yaml written before the network had sections (flat `network` and L_ind keys) loads as the
    nested config of the same values, through `load_config` and `read_config_value` alike."""
    from editing.run_folder import read_config_value

    run = tmp_path / "run"
    run.mkdir()
    flat = {
        "name": "old",
        "preset": "tiny",
        "network": {
            "decoder_width": 64,
            "decoder_handle_warp": True,
            "decoder_warp_sigma": 0.2,
            "embed_widths": [8, 16],
        },
        "losses": {"ind_trains": "decoder", "ind_points": 128},
    }
    (run / "config.yaml").write_text(yaml.safe_dump(flat))
    cfg = load_config(run / "config.yaml")
    assert cfg.network.decoder.width == 64 and cfg.network.decoder.inputs.warp.sigma == 0.2
    assert cfg.network.handle_encoder.embed_widths == [8, 16] == cfg.network.style_encoder.embed_widths
    assert cfg.losses.ind.strategy == "decoder_only" and cfg.losses.ind.points == 128
    assert read_config_value(run, "network.decoder.width") == 64
