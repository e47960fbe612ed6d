"""The staged runner end to end on the tiny preset: artifacts, skipping, config changes, resume, wandb, DDP."""

import dataclasses
import json
import re
from pathlib import Path

import pytest

from experiments.config import load_config
from experiments.runner import STAGES, run_experiment
from tests.experiments.tiny_pipeline import AIRPLANES, ROOT, tiny_overrides

# The shared run of the tiny pipeline is the session's `tiny_pipeline` (tests/experiments/conftest.py).


def test_end_to_end_writes_every_artifact(tiny_pipeline):
    results, run = tiny_pipeline.results, tiny_pipeline.run
    assert [r.name for r in results] == list(STAGES)
    assert not any(r.skipped for r in results)
    for rel in [
        "config.yaml",
        "prepare/collection.json",
        "canonicalizer/canonicalizer.ckpt",
        "handles/handles.npz",
        "handle_encoder/handle_encoder.ckpt",
        "autoencoder/autoencoder.ckpt",
        "autoencoder/checkpoints/last.ckpt",
        "evaluate/metrics.json",
        "metrics.json",
    ]:
        assert (run / rel).is_file(), rel
    for stage in STAGES:
        state = json.loads((run / stage / "stage.json").read_text())
        assert state["status"] == "done"
    metrics = json.loads((run / "metrics.json").read_text())
    for key in [
        "recon_chamfer_x100",
        "floor_chamfer_x100",
        "retrieval_chamfer_x100",
        "noise_left_mean",
        "edit_lost_mean",
    ]:
        assert key in metrics


def test_callbacks_write_files_and_metrics(tiny_pipeline):
    cfg = tiny_pipeline.cfg
    stage = Path(cfg.runs_dir) / cfg.name / "autoencoder"
    exports = [json.loads(line) for line in (stage / "meshes" / "mesh_export.jsonl").read_text().splitlines()]
    final = [e for e in exports if e["final"]]
    assert final and final[-1]["mesh/exported"] + final[-1]["mesh/empty"] == cfg.callbacks.n_mesh_shapes
    assert len(list((stage / "meshes").rglob("*.ply"))) == sum(e["mesh/exported"] for e in exports)
    assert len(list((stage / "meshes").rglob("*.png"))) == sum(e["mesh/exported"] for e in exports)
    lines = [json.loads(line) for line in (stage / "edit_projection.jsonl").read_text().splitlines()]
    projection_keys = {"val/noise_left", "val/edit_lost", "val/edit_kept", "val/surface_follows"}
    assert any(projection_keys <= set(line) for line in lines)
    seg = [json.loads(line) for line in (stage / "segmentation.jsonl").read_text().splitlines()]
    assert any({"val/seg_present_accuracy", "val/seg_present_miou"} <= set(line) for line in seg)


def test_autoencoder_checkpoint_holds_the_refreshed_pool_statistics(tiny_pipeline):
    import torch

    from experiments.run_context import RunContext
    from experiments.stages import make_datamodule
    from lightning_modules.style_autoencoder_module import StyleAutoencoderModule

    cfg = tiny_pipeline.cfg
    run = Path(cfg.runs_dir) / cfg.name
    ckpt = run / "autoencoder" / "autoencoder.ckpt"
    module = StyleAutoencoderModule.load_from_checkpoint(str(ckpt), map_location="cpu")
    saved = module.style_encoder.pool_norm.running_mean.clone()
    datamodule = make_datamodule(RunContext(cfg, run, keys={}), "autoencoder")
    assert module.refresh_batch_norm(datamodule.fixed_train_dataloader()) > 0
    # The refresh reads fixed subsets: a second pass gives the statistics the stage saved.
    assert torch.allclose(module.style_encoder.pool_norm.running_mean, saved, atol=1e-6)
    # The running averages of the tiny stage's few steps, started from 0, lie ~65% short of the mean.
    assert saved.norm() > 0.1


def test_wandb_offline_runs_exist(tiny_pipeline):
    cfg = tiny_pipeline.cfg
    runs = list((Path(cfg.runs_dir) / cfg.name / "wandb").glob("offline-run-*"))
    assert len(runs) >= 3  # one per training stage (and the evaluation)
    assert all(any(r.glob("*.wandb")) for r in runs)


def test_rerun_skips_every_stage(tiny_pipeline):
    results = run_experiment(tiny_pipeline.cfg)
    assert all(r.skipped for r in results)


def test_log_model_stages_every_checkpoint_as_an_artifact(tiny_pipeline):
    tmp, cfg = tiny_pipeline.root, tiny_pipeline.cfg
    run = Path(cfg.runs_dir) / cfg.name
    staged = [p.read_bytes() for p in (tmp / "wandb_data").rglob("*") if p.is_file()]
    for stage in ("canonicalizer", "handle_encoder", "autoencoder"):
        assert (run / stage / f"{stage}.ckpt").read_bytes() in staged, stage  # the artifact's copy, for `wandb sync`
        key = json.loads((run / stage / "stage.json").read_text())["key"]
        (offline,) = list((run / "wandb").glob(f"offline-run-*-{cfg.name}-{stage}-{key}"))
        record = next(offline.glob("*.wandb")).read_bytes()
        assert f"{cfg.name}-{stage}".encode() in record and f"key-{key}".encode() in record


def test_evaluation_metrics_go_to_a_wandb_table(tiny_pipeline):
    cfg = tiny_pipeline.cfg
    run = Path(cfg.runs_dir) / cfg.name
    metrics = json.loads((run / "metrics.json").read_text())
    # One table per evaluation of the run (a changed evaluation section evaluated it again): the latest one.
    tables = list((run / "wandb").glob("offline-run-*/files/media/table/eval/metrics_*.table.json"))
    table_file = max(tables, key=lambda p: p.stat().st_mtime_ns)
    table = json.loads(table_file.read_text())
    (row,) = table["data"]
    values = dict(zip(table["columns"], row))
    assert values["run"] == cfg.name and values["ablation"] == "full" and values["preset"] == "tiny"
    for key in ("recon_chamfer_x100", "recon_hausdorff_x100", "noise_left_mean"):
        assert values[key] == pytest.approx(metrics[key], nan_ok=True), key  # an untrained tiny run may be empty


def _dry_run(overrides, capsys, stages=None, notes=None) -> dict[str, tuple[str, str]]:
    """{stage: (action, reason)} of a dry run; its note lines go to `notes` (a list) where given."""
    from experiments.cli import main

    argv = ["train", str(AIRPLANES), *overrides, "--dry-run"] + (["--stages", stages] if stages else [])
    assert main(argv) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].startswith("dry run of ")
    rows = {}
    for line in lines[1:]:
        if notes is not None and line.startswith("  note: "):
            notes.append(line[len("  note: ") :])
            continue
        match = re.fullmatch(r"\s+(\S+)\s+(skip|reuse|resume|run|not selected)\s+(.*)", line)
        assert match, line
        rows[match[1]] = (match[2], match[3])
    return rows


def _tree(folder: Path) -> dict[str, float]:
    return {str(p): p.stat().st_mtime_ns for p in folder.rglob("*")}


def test_dry_run_of_a_finished_run_skips_everything_and_writes_nothing(tiny_pipeline, capsys):
    tmp, cfg = tiny_pipeline.root, tiny_pipeline.cfg
    run = Path(cfg.runs_dir) / cfg.name
    before = _tree(run)
    rows = _dry_run(tiny_overrides(tmp, **{"logger.mode": "offline"}), capsys)
    assert list(rows) == list(STAGES)
    assert all(action == "skip" and reason == "finished with this config" for action, reason in rows.values())
    assert _tree(run) == before


def test_dry_run_notes_a_shared_run_that_is_not_there(tiny_pipeline, tmp_path, capsys):
    tmp, cfg = tiny_pipeline.root, tiny_pipeline.cfg
    notes: list[str] = []
    absent = tmp_path / "not-trained-yet"
    rows = _dry_run(tiny_overrides(tmp, shared_run=str(absent)), capsys, notes=notes)
    assert all(action == "skip" for action, _ in rows.values())  # its own stages are there, the note stays
    assert notes == [f"shared_run {absent} is not a run folder: nothing is reused, this run makes its own stages"]
    notes.clear()
    _dry_run(tiny_overrides(tmp, shared_run=str(Path(cfg.runs_dir) / cfg.name)), capsys, notes=notes)
    assert notes == []


def test_dry_run_names_a_changed_early_section(tiny_pipeline, capsys):
    tmp = tiny_pipeline.root
    rows = _dry_run(tiny_overrides(tmp, **{"canonicalizer.optim.lr": 0.002}), capsys)
    assert rows["prepare"] == ("skip", "finished with this config")
    assert rows["canonicalizer"] == ("run", "changed section: canonicalizer.optim.lr: 0.001 -> 0.002")
    for stage in STAGES[2:]:
        assert rows[stage] == ("run", "follows the change in canonicalizer"), stage
    rows = _dry_run(tiny_overrides(tmp, **{"data.n_shapes": 13, "network.n_handles": 6}), capsys)
    assert rows["prepare"] == ("run", "changed section: data.n_shapes: 12 -> 13")
    assert rows["canonicalizer"] == ("run", "follows the change in prepare")
    assert rows["handles"][0] == "run" and "network.n_handles" in rows["handles"][1]
    rows = _dry_run(tiny_overrides(tmp, **{"evaluation.n_noise_trials": 5}), capsys, stages="handles,evaluate")
    assert rows["handles"] == ("skip", "finished with this config")
    assert rows["evaluate"][0] == "run" and "evaluation.n_noise_trials" in rows["evaluate"][1]
    assert rows["autoencoder"] == ("not selected", "not in --stages")


def test_dry_run_missing_artifact_and_interrupted_stage(tiny_pipeline, tmp_path, capsys):
    import shutil

    tmp, cfg = tiny_pipeline.root, tiny_pipeline.cfg
    copy = tmp_path / "runs" / cfg.name
    shutil.copytree(Path(cfg.runs_dir) / cfg.name, copy, ignore=shutil.ignore_patterns("wandb"))
    overrides = tiny_overrides(tmp, runs_dir=str(tmp_path / "runs"))
    (copy / "handles" / "handles.npz").unlink()
    rows = _dry_run(overrides, capsys)
    assert [rows[s][0] for s in STAGES] == ["skip", "skip", "run", "run", "run", "run"]
    assert rows["handles"][1] == "missing artifact handles/handles.npz"
    assert rows["handle_encoder"][1] == "follows handles, which runs again"
    # An interrupted autoencoder (state "running", its last checkpoint there) resumes.
    shutil.copy(Path(cfg.runs_dir) / cfg.name / "handles" / "handles.npz", copy / "handles" / "handles.npz")
    state = json.loads((copy / "autoencoder" / "stage.json").read_text())
    (copy / "autoencoder" / "stage.json").write_text(json.dumps({**state, "status": "running"}))
    rows = _dry_run(overrides, capsys)
    assert rows["handle_encoder"] == ("skip", "finished with this config")
    assert rows["autoencoder"][0] == "resume" and "resumes from checkpoints/last.ckpt (step" in rows["autoencoder"][1]
    assert rows["evaluate"] == ("run", "follows autoencoder, which runs again")


def test_runner_reruns_a_missing_artifact_and_clears_the_stages_after_it(tmp_path, monkeypatch):
    """With stand-in stage functions: the plan the dry run prints is what the runner does."""
    import shutil

    import experiments.runner as runner

    calls: list[str] = []

    def stand_in(stage):
        def run(ctx):
            calls.append(stage)
            folder = ctx.stage_dir(stage)
            (folder / runner.STAGE_SPECS[stage].artifact).write_text("{}" if stage == "prepare" else "x")
            (folder / "made_by_this_run.txt").write_text(str(len(calls)))
            return {}

        return run

    monkeypatch.setattr(
        runner, "STAGE_SPECS", {s: dataclasses.replace(spec, run=stand_in(s)) for s, spec in runner.STAGE_SPECS.items()}
    )
    cfg = load_config(AIRPLANES, tiny_overrides(tmp_path))
    run_experiment(cfg)
    assert calls == list(STAGES)
    calls.clear()
    (tmp_path / "runs" / "tiny" / "handles" / "handles.npz").unlink()
    plans = runner.plan_stages(cfg)
    assert [p.action for p in plans] == ["skip", "skip", "run", "run", "run", "run"]
    results = run_experiment(cfg)
    assert calls == ["handles", "handle_encoder", "autoencoder", "evaluate"]
    assert [r.skipped for r in results] == [True, True, False, False, False, False]
    # The later stages started from empty folders: each holds only what its new run wrote.
    for i, stage in enumerate(calls):
        assert (tmp_path / "runs" / "tiny" / stage / "made_by_this_run.txt").read_text() == str(i + 1)
    calls.clear()
    run_experiment(cfg)
    assert calls == []
    # Stage folders linked from another run (stages shared by hand) that must run: the links go, this run gets
    # its own folders, and the other run's stages stay as they were, whether they had finished (handle encoder,
    # after handles run again) or not (autoencoder: no stage.json).
    run = tmp_path / "runs" / "tiny"
    other = tmp_path / "other_run"
    shutil.copytree(run / "handle_encoder", other / "handle_encoder")
    (other / "autoencoder").mkdir()
    for stage in ("handle_encoder", "autoencoder"):
        (other / stage / "kept.txt").write_text("other run")
        shutil.rmtree(run / stage)
        (run / stage).symlink_to(other / stage, target_is_directory=True)
    before = {p.relative_to(other): p.read_bytes() for p in other.rglob("*") if p.is_file()}
    (run / "handles" / "handles.npz").unlink()
    rows = {p.stage: p for p in runner.plan_stages(cfg)}
    assert rows["handle_encoder"].fresh and rows["autoencoder"].fresh
    run_experiment(cfg)
    assert calls == ["handles", "handle_encoder", "autoencoder", "evaluate"]
    for i, stage in enumerate(["handle_encoder", "autoencoder"]):
        assert not (run / stage).is_symlink() and (run / stage / "made_by_this_run.txt").read_text() == str(i + 2)
    assert {p.relative_to(other): p.read_bytes() for p in other.rglob("*") if p.is_file()} == before


def test_changed_late_config_reruns_only_that_stage_and_later(tiny_pipeline, tmp_path):
    import shutil

    tmp, cfg = tiny_pipeline.root, tiny_pipeline.cfg
    # On a copy: the shared run stays evaluated with the config the other tests expect.
    shutil.copytree(tiny_pipeline.run, tmp_path / "runs" / cfg.name, ignore=shutil.ignore_patterns("wandb"))
    changed = load_config(
        AIRPLANES,
        tiny_overrides(
            tmp, runs_dir=str(tmp_path / "runs"), **{"logger.mode": "offline", "evaluation.n_noise_trials": 3}
        ),
    )
    results = {r.name: r.skipped for r in run_experiment(changed)}
    assert all(results[s] for s in STAGES[:-1]) and not results["evaluate"]
    before = json.loads((tiny_pipeline.run / "evaluate" / "stage.json").read_text())
    after = json.loads((tmp_path / "runs" / cfg.name / "evaluate" / "stage.json").read_text())
    assert after["key"] != before["key"]


def test_stage_keys_of_fixed_configs_are_unchanged():
    """The config hashes that name finished stages: a change here makes every existing run folder train again
    (an evaluate-only change: evaluate again). (Pinned values; the tiny and paper presets of airplanes.yaml without
    its tail of one-offs, and chairs under the paper preset with two switched options.)"""
    from experiments.runner import stage_keys

    pinned = {
        ("airplanes.yaml", "preset=tiny data.rare_share=0"): {
            "prepare": "3cee0927f1fa4a4e",
            "canonicalizer": "dab46ac9cb1ecf21",
            "handles": "7914cc8b6d5e16ea",
            "handle_encoder": "35376bbd57dad930",
            "autoencoder": "255df5b366424033",
            "evaluate": "371a703b05a8d884",
        },
        ("airplanes.yaml", "preset=paper data.rare_share=0"): {
            "prepare": "59bbc6361597606a",
            "canonicalizer": "a7a8a2bb5f3fd372",
            "handles": "f4c8e050ef384630",
            "handle_encoder": "1f7553396547655d",
            "autoencoder": "4386d5a6e0de1fa3",
            "evaluate": "d0063838ed574899",
        },
        (
            "chairs.yaml",
            "preset=paper network.handle_encoder.wrappers.centroid_frame.temperature=0.05 losses.use_d=false",
        ): {
            "prepare": "13f296a43895ea3f",
            "canonicalizer": "cbfe34f658e4dd33",
            "handles": "c0346def246cc2af",
            "handle_encoder": "a186b4f0c11fbe69",
            "autoencoder": "ab14b0c5babe839d",
            "evaluate": "9b85661f2c48796d",
        },
    }
    for (yaml, overrides), keys in pinned.items():
        got = stage_keys(load_config(ROOT / "experiments" / yaml, overrides.split()))
        assert {k: got[k] for k in keys} == keys, (yaml, overrides)


def test_every_network_section_keys_the_stage_of_its_network():
    """Each field of NetworkConfig (a section or a shared value) is a config section of exactly one stage: a change
    in the handle encoder's section changes the handle encoder's key and the keys after it, not the earlier ones."""
    from dataclasses import fields

    from experiments.runner import stage_keys
    from experiments.stages import STAGE_REGISTRY
    from lightning_modules.config import NetworkConfig

    owners = {key: stage.name for stage in STAGE_REGISTRY for key in stage.sections if key.startswith("network.")}
    assert sorted(owners) == sorted(f"network.{f.name}" for f in fields(NetworkConfig))
    assert owners["network.handle_encoder"] == "handle_encoder" and owners["network.decoder"] == "autoencoder"
    base = stage_keys(load_config(AIRPLANES, ["preset=tiny"]))
    changed = stage_keys(load_config(AIRPLANES, ["preset=tiny", "network.handle_encoder.head_widths=[64,16]"]))
    assert [s for s in STAGES if base[s] == changed[s]] == ["prepare", "canonicalizer", "handles"]
    wrapped = stage_keys(load_config(AIRPLANES, ["preset=tiny", "network.handle_encoder.wrappers.refiner.rounds=1"]))
    assert [s for s in STAGES if base[s] == wrapped[s]] == ["prepare", "canonicalizer", "handles"]


def test_sections_recorded_in_the_flat_network_layout_read_as_the_nested_ones():
    """A stage.json of a run before the network's sections ("network.<part>": flat fields) compares with today's
    sections on the keys it holds: an unchanged record shows no change, a changed width shows as such."""
    from experiments.runner import _changed_keys, _recorded_sections, stage_sections

    cfg = load_config(AIRPLANES, ["preset=tiny"])
    flat_decoder = {"style_head_widths": [64, 32], "shared_style_trunk": True, "style_dim": 16, "residual_dim": 8}
    flat_decoder |= {"decoder_width": 80, "decoder_depth": 4, "decoder_skip_layers": [2], "decoder_init": "default"}
    flat_decoder |= {"decoder_handle_warp": False, "decoder_fourier_bands": 0, "handle_prior_widths": []}
    flat_decoder |= {"decoder_warp_sigma": 0.3, "decoder_handle_input": True, "style_pool_batch_norm": False}
    now = stage_sections(cfg, "autoencoder")
    old = {
        "network.decoder": flat_decoder,
        "losses": {**now["losses"], "ind_points": 256},
        "autoencoder": now["autoencoder"],
    }
    old["losses"].pop("ind")
    recorded, complete = _recorded_sections(old, "autoencoder")
    assert not complete and recorded["network.prior"] is None and recorded["losses"]["ind"] == {"points": 256}
    changes = _changed_keys(recorded, now, complete)
    assert changes == ["network.decoder.width: 80 -> 96"]
    for stage in ("canonicalizer", "handle_encoder", "autoencoder"):  # today's records as they are
        assert _recorded_sections(stage_sections(cfg, stage), stage) == (stage_sections(cfg, stage), True), stage


def test_every_trained_stage_writes_where_its_time_went(tiny_pipeline):
    cfg = tiny_pipeline.cfg
    run = Path(cfg.runs_dir) / cfg.name
    for stage in ("canonicalizer", "handle_encoder", "autoencoder"):
        times = json.loads((run / stage / "stage_times.json").read_text())
        state = json.loads((run / stage / "stage.json").read_text())
        parts = times["parts"]
        assert parts["training steps"]["calls"] == times["steps"] > 0, stage
        assert times["steps"] == state["metrics"]["steps"], stage
        assert sum(p["seconds"] for p in parts.values()) == pytest.approx(times["wall_seconds"], abs=0.01), stage
        assert parts["final validation"]["calls"] == 1 and parts["checkpoint writes"]["calls"] >= 1, stage
        assert 0 < times["fixed_share"] < 1 and state["metrics"]["fixed_share"] == times["fixed_share"], stage
    assert json.loads((run / "autoencoder" / "stage_times.json").read_text())["parts"]["MeshExport"]["calls"] >= 1
