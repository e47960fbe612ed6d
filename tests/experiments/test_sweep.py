"""Sweeps: W&B spec parsing, grid/random trials, run_cap, a 2-trial local sweep sharing stages 1-4."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import pytest
import yaml

from experiments import analysis_commands
from experiments.sweep import BASE_STAGES, parse_trial_args, run_sweep, trial_config
from experiments.sweep_spec import generate_trials, load_sweep_spec, trial_name
from tests.experiments.tiny_pipeline import AIRPLANES, LIGHT_EVALUATION, ROOT, tiny_overrides

DEFAULT_SPEC = ROOT / "experiments" / "sweeps" / "airplanes_lambdas.yaml"


def _spec(tmp_path: Path, name: str = "s", **fields) -> Path:
    body = {
        "name": name,
        "method": "grid",
        "metric": {"name": "eval/recon_chamfer_x100", "goal": "minimize"},
        "parameters": {"losses.lambda_d": {"values": [10.0, 100.0]}},
        "command": [
            "${env}",
            "${interpreter}",
            "-m",
            "experiments.cli",
            "sweep",
            "--trial",
            f"{tmp_path}/{name}.yaml",
            str(AIRPLANES),
            "${args_no_hyphens}",
        ],
        **fields,
    }
    path = tmp_path / f"{name}.yaml"
    path.write_text(yaml.safe_dump(body))
    return path


def test_default_spec_parses_as_a_wandb_sweep():
    spec = load_sweep_spec(DEFAULT_SPEC)
    raw = yaml.safe_load(DEFAULT_SPEC.read_text())
    assert {"method", "metric", "parameters", "command", "run_cap"} <= set(raw)
    assert "${args_no_hyphens}" in raw["command"]
    assert spec.method == "grid" and spec.goal == "maximize" and spec.metric_key == "toward_shape_kept_mean"
    assert spec.experiment.resolve() == AIRPLANES.resolve()
    assert set(spec.swept) == {"losses"} and spec.fixed["autoencoder.max_steps"] == 1200
    trials = generate_trials(spec)
    assert len(trials) == 11 and len({trial_name(spec, t) for t in trials}) == 11
    # The preset first, then each of the five lambdas alone at 0.3x and 3x its cpu-preset value.
    from experiments.config import load_config

    base = load_config(AIRPLANES).losses
    assert trials[0] == {"losses": {}}
    changed = [next(iter(t["losses"].items())) for t in trials[1:]]
    assert [k for k, _ in changed] == [
        f"lambda_{n}" for n in ("rec", "rec", "d", "d", "ind", "ind", "rpen", "rpen", "spen", "spen")
    ]
    assert all(v == pytest.approx(f * base[k]) for (k, v), f in zip(changed, [0.3, 3.0] * 5))
    cfg = trial_config(spec, trials[3], [], Path("base"))  # the dict value reaches the config as one key
    assert cfg.losses.lambda_d == pytest.approx(0.3 * base.lambda_d) and cfg.losses.lambda_ind == base.lambda_ind


def test_grid_order_and_run_cap(tmp_path):
    spec = load_sweep_spec(
        _spec(
            tmp_path,
            parameters={"losses.lambda_d": {"values": [1, 2, 3]}, "losses.lambda_ind": {"values": [5, 6]}},
            run_cap=4,
        )
    )
    assert generate_trials(spec) == [
        {"losses.lambda_d": 1, "losses.lambda_ind": 5},
        {"losses.lambda_d": 1, "losses.lambda_ind": 6},
        {"losses.lambda_d": 2, "losses.lambda_ind": 5},
        {"losses.lambda_d": 2, "losses.lambda_ind": 6},
    ]
    assert len(generate_trials(spec, max_trials=2)) == 2


def test_random_trials_are_seeded_and_in_range(tmp_path):
    params = {
        "losses.lambda_d": {"distribution": "log_uniform_values", "min": 1.0, "max": 1000.0},
        "losses.lambda_ind": {"values": [10, 100]},
        "autoencoder.max_steps": {"distribution": "int_uniform", "min": 5, "max": 9},
        "losses.lambda_spen": {"min": 0.01, "max": 0.5},
    }
    spec = load_sweep_spec(_spec(tmp_path, method="random", parameters=params, run_cap=6))
    trials = generate_trials(spec, seed=4)
    assert len(trials) == 6 and trials == generate_trials(spec, seed=4) and trials != generate_trials(spec, seed=5)
    for t in trials:
        assert 1.0 <= t["losses.lambda_d"] <= 1000.0 and t["losses.lambda_ind"] in (10, 100)
        assert isinstance(t["autoencoder.max_steps"], int) and 5 <= t["autoencoder.max_steps"] <= 9
        assert 0.01 <= t["losses.lambda_spen"] <= 0.5


def test_bad_specs_are_named(tmp_path):
    with pytest.raises(ValueError, match="run_cap"):
        load_sweep_spec(_spec(tmp_path, "r", method="random"))
    with pytest.raises(ValueError, match="method"):
        load_sweep_spec(_spec(tmp_path, "b", method="bayes"))
    with pytest.raises(ValueError, match="values"):
        load_sweep_spec(_spec(tmp_path, "g", parameters={"losses.lambda_d": {"min": 1, "max": 2}}))
    with pytest.raises(ValueError, match="experiment YAML"):
        load_sweep_spec(_spec(tmp_path, "c", command=["shape-edit", "train"]))
    with pytest.raises(FileNotFoundError):
        load_sweep_spec(tmp_path / "missing.yaml")


def test_trial_config_groups_tags_and_shares(tmp_path):
    spec = load_sweep_spec(_spec(tmp_path))
    cfg = trial_config(spec, {"losses.lambda_d": 10.0}, [f"runs_dir={tmp_path}"], tmp_path / "base")
    assert cfg.logger.group == "s" and "sweep:s" in cfg.logger.tags
    assert cfg.losses.lambda_d == 10.0 and Path(cfg.shared_run) == (tmp_path / "base").resolve()
    assert cfg.name == trial_name(spec, {"losses.lambda_d": 10.0})


def test_trial_arguments_as_wandb_agent_passes_them():
    assert parse_trial_args(["experiments/airplanes.yaml", "losses.lambda_d=10", "--preset=tiny"]) == (
        "experiments/airplanes.yaml",
        ["losses.lambda_d=10", "preset=tiny"],
    )
    parser = argparse.ArgumentParser()
    analysis_commands.register(parser.add_subparsers(dest="command"))
    args = parser.parse_args(["sweep", "--trial", "spec.yaml", "exp.yaml", "losses.lambda_d=10"])
    assert args.trial and args.spec == "spec.yaml" and args.overrides == ["exp.yaml", "losses.lambda_d=10"]
    args = parser.parse_args(["report", "runs/a", "runs/b", "--out", "r.md"])
    assert args.runs == ["runs/a", "runs/b"] and args.func is not None


def test_two_trial_sweep_shares_stages_1_to_4(tiny_pipeline, tmp_path):
    root, base = tiny_pipeline.root, tiny_pipeline.run
    before = {s: json.loads((base / s / "stage.json").read_text())["finished"] for s in BASE_STAGES}
    spec_path = _spec(
        tmp_path,
        "tinysweep",
        parameters={"losses.lambda_d": {"values": [10.0, 100.0]}, "autoencoder.max_epochs": {"value": 1}},
    )
    result = run_sweep(spec_path, tiny_overrides(root, **LIGHT_EVALUATION), base_run=str(base))
    rows = result["rows"]
    assert len(rows) == 2 and {r["losses.lambda_d"] for r in rows} == {10.0, 100.0}
    for row in rows:
        run = Path(row["run"])
        assert row["shared_stages"] == BASE_STAGES
        assert not any((run / s).exists() for s in BASE_STAGES)
        assert (run / "autoencoder" / "autoencoder.ckpt").is_file()
        assert isinstance(row["recon_chamfer_x100"], float)
        cfg = yaml.safe_load((run / "config.yaml").read_text())
        assert cfg["logger"]["group"] == "tinysweep" and "sweep:tinysweep" in cfg["logger"]["tags"]
    # Stages 1-4 ran once, in the base run, before the sweep.
    assert {s: json.loads((base / s / "stage.json").read_text())["finished"] for s in BASE_STAGES} == before
    md = Path(result["path"])
    text = md.read_text()
    assert md.is_file() and "tinysweep" in text and md.with_suffix(".json").is_file()
    assert "toward a shape" in text and "Paired effects against trial 0" in text
