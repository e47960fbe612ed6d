"""The tiny pipeline end to end on a CUDA device, bf16 included: every stage, the evaluation and an edit on the GPU.

Run with `make test-gpu` (or `pytest -m gpu -rs`); on a machine without CUDA the test is skipped with its reason.
"""

from __future__ import annotations

import json
import math
import time
from pathlib import Path

import numpy as np
import pytest
import torch

from experiments.config import load_config
from experiments.runner import STAGES, TRAINING_STAGES, run_experiment

ROOT = Path(__file__).resolve().parents[2]
AIRPLANES = ROOT / "experiments" / "airplanes.yaml"

pytestmark = [
    pytest.mark.gpu,
    pytest.mark.skipif(
        not torch.cuda.is_available(),
        reason=f"no CUDA device (torch {torch.__version__} sees none): the tiny pipeline on the GPU in bf16 needs one",
    ),
]


def test_tiny_pipeline_on_cuda_in_bf16(tmp_path, capsys):
    overrides = [
        "preset=tiny",
        "name=gpu",
        f"runs_dir={tmp_path / 'runs'}",
        f"data.cache_dir={tmp_path / 'cache'}",
        "logger.mode=disabled",
        "trainer.accelerator=gpu",
        "trainer.devices=1",
        "trainer.precision=bf16-mixed",
    ]
    cfg = load_config(AIRPLANES, overrides)
    t0 = time.perf_counter()
    results = run_experiment(cfg)
    seconds = time.perf_counter() - t0
    assert [r.name for r in results] == list(STAGES) and not any(r.skipped for r in results)
    run = tmp_path / "runs" / "gpu"
    for stage in TRAINING_STAGES:
        state = json.loads((run / stage / "stage.json").read_text())
        assert state["status"] == "done" and state["metrics"]["steps"] > 0, stage
        assert all(math.isfinite(v) for k, v in state["metrics"].items() if k.startswith(("train/", "val/"))), stage
    metrics = json.loads((run / "metrics.json").read_text())
    assert metrics["evaluation_device"].startswith("cuda")
    assert metrics["protocols"]["cov_mmd"]["device"].startswith("cuda")
    for key in (
        "recon_chamfer_x100",
        "recon_hausdorff_x100",
        "floor_chamfer_x100",
        "noise_left_mean",
        "edit_lost_mean",
    ):
        assert key in metrics, key
    assert np.isfinite(metrics["floor_chamfer_x100"]) and np.isfinite(metrics["noise_left_mean"])
    # The edit command on the same run, on the GPU (its default device when CUDA is there).
    from experiments.cli import main

    out = tmp_path / "edited.ply"
    assert (
        main(
            [
                "edit",
                str(run),
                "--shape",
                "0",
                "--move",
                "0:0.1,0.0,0.0",
                "--out",
                str(out),
                "--resolution",
                "32",
                "--level",
                "0.0",
            ]
        )
        == 0
    )
    assert out.is_file()
    from editing.api import ShapeEditor

    assert ShapeEditor.from_run(run).device.type == "cuda"
    with capsys.disabled():
        timings = ", ".join(f"{r.name} {r.seconds:.1f} s" for r in results)
        print(f"\n{torch.cuda.get_device_name(0)}: tiny pipeline {seconds:.1f} s ({timings})")
