"""The ablation study: five configs sharing stages 1-4, one ablation run on tiny, the table."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from experiments.ablations import ABLATIONS, ablation_configs, already_ablated, run_ablations, write_ablation_table
from experiments.runner import stage_keys
from tests.experiments.tiny_pipeline import AIRPLANES, tiny_overrides

SHARED = ("prepare", "canonicalizer", "handles", "handle_encoder")


def test_five_configs_are_built_correctly(tmp_path):
    # The cpu preset leaves L_d out (test below); with it on, all five runs are built.
    configs = ablation_configs(AIRPLANES, [f"runs_dir={tmp_path}", "logger.mode=disabled", "losses.use_d=true"])
    assert [n for n, _ in configs] == ["full", "no_residual", "no_ind", "no_spen", "no_d"]
    full = configs[0][1]
    assert full.name == "airplanes" and full.ablation == "full" and full.shared_run is None
    switches = {"no_residual": "use_residual", "no_ind": "use_ind", "no_spen": "use_spen", "no_d": "use_d"}
    full_keys = stage_keys(full)
    for name, cfg in configs[1:]:
        assert cfg.name == f"airplanes-{name}" and cfg.ablation == name
        assert Path(cfg.shared_run) == (tmp_path / "airplanes").resolve()
        assert "ablation-study:airplanes" in cfg.logger.tags
        flags = {f: cfg.losses[f] for f in switches.values()}
        assert flags == {f: f != switches[name] for f in switches.values()}, name
        keys = stage_keys(cfg)
        assert all(keys[s] == full_keys[s] for s in SHARED), f"{name} would retrain a shared stage"
        assert keys["autoencoder"] != full_keys["autoencoder"]
    for _, cfg in configs:  # the full model keeps every loss
        if cfg.ablation == "full":
            assert all(cfg.losses[f] for f in switches.values())


def test_an_ablation_the_full_run_already_is_is_not_run(tmp_path):
    configs = ablation_configs(AIRPLANES, [f"runs_dir={tmp_path}", "logger.mode=disabled"])
    assert [n for n, _ in configs] == ["full", "no_residual", "no_ind", "no_spen", "no_d"]  # every loss on
    configs = ablation_configs(AIRPLANES, [f"runs_dir={tmp_path}", "logger.mode=disabled", "losses.use_d=false"])
    assert [n for n, _ in configs] == ["full", "no_residual", "no_ind", "no_spen"]
    assert already_ablated(configs[0][1]) == {"no_d": "the full run already has losses.use_d=false"}
    assert all(not cfg.losses.use_d for _, cfg in configs)
    configs = ablation_configs(AIRPLANES, [f"runs_dir={tmp_path}", "losses.use_d=true", "losses.use_spen=false"])
    assert [n for n, _ in configs] == ["full", "no_residual", "no_ind", "no_d"]
    assert already_ablated(configs[0][1]) == {"no_spen": "the full run already has losses.use_spen=false"}


def test_only_and_unknown_ablations(tmp_path):
    names = [n for n, _ in ablation_configs(AIRPLANES, [f"runs_dir={tmp_path}"], only=["no_spen"])]
    assert names == ["full", "no_spen"]
    with pytest.raises(ValueError, match="unknown ablation"):
        ablation_configs(AIRPLANES, [], only=["no_everything"])
    assert set(ABLATIONS) == {"full", "no_residual", "no_ind", "no_spen", "no_d"}


def test_one_ablation_runs_on_tiny_sharing_stages(tiny_pipeline):
    root, full_run = tiny_pipeline.root, tiny_pipeline.run
    before = {s: json.loads((full_run / s / "stage.json").read_text())["finished"] for s in SHARED}
    overrides = tiny_overrides(root)
    table = run_ablations(AIRPLANES, overrides, only=["no_d"])
    ablated = full_run.parent / f"{full_run.name}-no_d"
    for stage in SHARED:
        assert not (ablated / stage).exists(), f"{stage} was retrained"
        assert json.loads((full_run / stage / "stage.json").read_text())["finished"] == before[stage]
    assert (ablated / "autoencoder" / "autoencoder.ckpt").is_file() and (ablated / "metrics.json").is_file()
    assert [r["ablation"] for r in table["rows"]] == ["full", "no_d"]
    md = Path(table["path"])
    assert md.is_file() and "no_d" in md.read_text() and md.with_suffix(".json").is_file()
    metrics = json.loads((ablated / "metrics.json").read_text())
    assert metrics["ablation"] == "no_d" and "abl_handle_sensitivity" in metrics
    # Both runs were evaluated with the same seed, so their edit draws pair up.
    paired = table["rows"][1]["edit_draws_kept_vs_full"]
    assert paired is not None and all(math.isfinite(v) for v in paired)


def test_ablation_table_names_the_missing_run(tmp_path):
    with pytest.raises(FileNotFoundError, match="metrics.json"):
        write_ablation_table([("full", tmp_path / "nope")], tmp_path / "out")


def test_ablation_table_lists_what_was_not_run(tmp_path):
    run = tmp_path / "full"
    run.mkdir()
    (run / "metrics.json").write_text(json.dumps({"abl_edit_lost": 0.5}))
    table = write_ablation_table(
        [("full", run)], tmp_path / "out", {"no_d": "the full run already has losses.use_d=false"}
    )
    text = Path(table["path"]).read_text()
    assert "Not run: no_d (the full run already has losses.use_d=false)." in text and "| full |" in text
    assert json.loads(Path(table["path"]).with_suffix(".json").read_text())["not_run"] == {
        "no_d": "the full run already has losses.use_d=false"
    }


def _run_with_draws(
    folder: Path, kept: list, seeds: list, changed: list | None = None, warps: list | None = None
) -> Path:
    (folder / "evaluate").mkdir(parents=True)
    (folder / "metrics.json").write_text(json.dumps({"edit_kept_median": float(np.median(kept))}))
    draws = [
        {"shape": f"s{i}", "seed": seed, "kept": k, "base_error": 0.0, "lost": 1 - k}
        for i, (k, seed) in enumerate(zip(kept, seeds))
    ]
    details = {"edit_draws": draws}
    if changed is not None:
        details["topology_draws"] = [{"shape": "s0", "seed": i, "changed": c} for i, c in enumerate(changed)]
    if warps is not None:  # (style shift, style share) per warp: one set of draws, two columns
        details["style_draws"] = [
            {"shape": "s0", "seed": i, "style_shift": a, "style_share": b} for i, (a, b) in enumerate(warps)
        ]
    (folder / "evaluate" / "details.json").write_text(json.dumps(details))
    return folder


def test_ablation_table_pairs_each_run_with_the_full_one_draw_by_draw(tmp_path):
    """Hand-computed: differences -0.1, -0.2, 0 -> mean -0.1, s.e. 0.1 / sqrt(3); other draws or none: n/a."""
    full = _run_with_draws(
        tmp_path / "full", [0.5, 0.7, 0.9], [1, 2, 3], changed=[0.0, 0.0, 1.0, 0.0], warps=[(0.4, 0.2), (0.4, 0.2)]
    )
    ablated = _run_with_draws(
        tmp_path / "no_ind", [0.4, 0.5, 0.9], [1, 2, 3], changed=[1.0, 0.0, 1.0, 1.0], warps=[(0.6, 0.1), (0.6, 0.1)]
    )
    other_draws = _run_with_draws(tmp_path / "no_spen", [0.4, 0.5, 0.9], [1, 2, 4])
    old = tmp_path / "no_residual"
    old.mkdir()
    (old / "metrics.json").write_text(json.dumps({"edit_kept_median": 0.6}))
    table = write_ablation_table(
        [("full", full), ("no_ind", ablated), ("no_spen", other_draws), ("no_residual", old)], tmp_path / "out"
    )
    rows = {r["ablation"]: r for r in table["rows"]}
    assert rows["no_ind"]["edit_draws_kept_vs_full"] == pytest.approx([-0.1, 0.1 / np.sqrt(3)])
    # Topology steps: differences 1, 0, 0, 1 -> mean 0.5, sd sqrt(1/3), s.e. sqrt(1/3) / 2.
    assert rows["no_ind"]["topology_draws_changed_vs_full"] == pytest.approx([0.5, np.sqrt(1 / 3) / 2])
    # The warps' two columns come from one set of draws, each its own difference: +0.2 and -0.1, s.e. 0.
    assert rows["no_ind"]["style_draws_style_shift_vs_full"] == pytest.approx([0.2, 0.0])
    assert rows["no_ind"]["style_draws_style_share_vs_full"] == pytest.approx([-0.1, 0.0])
    assert (
        rows["no_spen"]["topology_draws_changed_vs_full"] is None
        and rows["no_ind"]["swap_draws_handle_share_vs_full"] is None
    )
    assert rows["full"]["edit_draws_kept_vs_full"] is None and rows["no_spen"]["edit_draws_kept_vs_full"] is None
    assert rows["no_residual"]["edit_draws_kept_vs_full"] is None
    text = Path(table["path"]).read_text()
    assert "-0.1000 +- 0.0577" in text and "(reference)" in text and "n/a" in text
    assert "+0.2000 +- 0.0000 | -0.1000 +- 0.0000 |" in text
