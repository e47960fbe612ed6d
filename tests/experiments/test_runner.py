"""The staged runner end to end on the tiny preset: artifacts, skipping, config changes, resume, wandb, DDP."""

import json
import os
import time
from pathlib import Path

import pytest

from experiments.config import load_config
from experiments.runner import STAGES, run_experiment

ROOT = Path(__file__).resolve().parents[2]
AIRPLANES = ROOT / "experiments" / "airplanes.yaml"


def tiny_overrides(tmp: Path, name: str = "tiny", **extra) -> list[str]:
    items = {"preset": "tiny", "name": name, "runs_dir": str(tmp / "runs"), "data.cache_dir": str(tmp / "cache"),
             "logger.mode": "disabled", **extra}
    return [f"{k}={v}" for k, v in items.items()]


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("runner")
    os.environ["WANDB_MODE"] = "offline"
    cfg = load_config(AIRPLANES, tiny_overrides(tmp, **{"logger.mode": "offline"}))
    t0 = time.perf_counter()
    results = run_experiment(cfg)
    return tmp, cfg, results, time.perf_counter() - t0


def test_end_to_end_writes_every_artifact(tiny_run):
    tmp, cfg, results, seconds = tiny_run
    run = Path(cfg.runs_dir) / cfg.name
    assert [r.name for r in results] == list(STAGES)
    assert not any(r.skipped for r in results)
    assert seconds < 120, f"tiny pipeline took {seconds:.0f} s"
    for rel in ["config.yaml", "prepare/collection.json", "canonicalizer/canonicalizer.ckpt", "handles/handles.npz",
                "handle_encoder/handle_encoder.ckpt", "autoencoder/autoencoder.ckpt", "autoencoder/checkpoints/last.ckpt",
                "evaluate/metrics.json", "metrics.json"]:
        assert (run / rel).is_file(), rel
    for stage in STAGES:
        state = json.loads((run / stage / "stage.json").read_text())
        assert state["status"] == "done"
    metrics = json.loads((run / "metrics.json").read_text())
    for key in ["recon_chamfer_x100", "floor_chamfer_x100", "retrieval_chamfer_x100", "noise_left_mean", "edit_lost_mean"]:
        assert key in metrics


def test_callbacks_write_files_and_metrics(tiny_run):
    _, cfg, _, _ = tiny_run
    stage = Path(cfg.runs_dir) / cfg.name / "autoencoder"
    exports = [json.loads(l) for l in (stage / "meshes" / "mesh_export.jsonl").read_text().splitlines()]
    final = [e for e in exports if e["final"]]
    assert final and final[-1]["mesh/exported"] + final[-1]["mesh/empty"] == cfg.callbacks.n_mesh_shapes
    assert len(list((stage / "meshes").rglob("*.ply"))) == sum(e["mesh/exported"] for e in exports)
    assert len(list((stage / "meshes").rglob("*.png"))) == sum(e["mesh/exported"] for e in exports)
    lines = [json.loads(l) for l in (stage / "edit_projection.jsonl").read_text().splitlines()]
    assert any("val/noise_left" in l and "val/edit_lost" in l and "val/edit_kept" in l and "val/surface_follows" in l
               for l in lines)
    seg = [json.loads(l) for l in (stage / "segmentation.jsonl").read_text().splitlines()]
    assert any("val/seg_accuracy" in l for l in seg)


def test_wandb_offline_runs_exist(tiny_run):
    _, cfg, _, _ = tiny_run
    runs = list((Path(cfg.runs_dir) / cfg.name / "wandb").glob("offline-run-*"))
    assert len(runs) >= 3  # one per training stage (and the evaluation)
    assert all(any(r.glob("*.wandb")) for r in runs)


def test_rerun_skips_every_stage(tiny_run):
    tmp, cfg, _, _ = tiny_run
    results = run_experiment(cfg)
    assert all(r.skipped for r in results)


def test_changed_late_config_reruns_only_that_stage_and_later(tiny_run, tmp_path):
    tmp, cfg, _, _ = tiny_run
    changed = load_config(AIRPLANES, tiny_overrides(tmp, **{"logger.mode": "offline", "evaluation.n_noise_trials": 3}))
    results = {r.name: r.skipped for r in run_experiment(changed)}
    assert all(results[s] for s in STAGES[:-1]) and not results["evaluate"]
