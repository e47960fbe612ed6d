"""Lightning DDP through the runner: two CPU processes train the tiny pipeline's stages."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.slow
def test_ddp_two_cpu_processes_train(tmp_path):
    overrides = [
        "preset=tiny",
        "name=ddp",
        f"runs_dir={tmp_path / 'runs'}",
        f"data.cache_dir={tmp_path / 'cache'}",
        "logger.mode=disabled",
        "trainer.strategy=ddp",
        "trainer.devices=2",
        "trainer.accelerator=cpu",
        "autoencoder.max_epochs=3",
    ]
    cmd = [sys.executable, "-m", "experiments.cli", "train", str(ROOT / "experiments" / "airplanes.yaml"), *overrides]
    env = {**os.environ, "WANDB_MODE": "disabled", "OMP_NUM_THREADS": "1"}
    proc = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    run = tmp_path / "runs" / "ddp"
    state = json.loads((run / "autoencoder" / "stage.json").read_text())
    assert state["status"] == "done"
    metrics = state["metrics"]
    assert metrics["steps"] > 0 and metrics["epochs"] == 3
    assert metrics["train/loss_rec"] == metrics["train/loss_rec"]  # finite, not NaN
    assert (
        "distributed_backend=gloo" in proc.stdout + proc.stderr
        or "Initializing distributed" in proc.stdout + proc.stderr
    )
    assert (run / "evaluate" / "metrics.json").is_file()
