"""The tiny pipeline's config: what the session's shared run (`tiny_pipeline`, tests/experiments/conftest.py) and
the tests that run stages beside it (ablations, sweeps, dry runs) put on the command line.

A test that passes `tiny_overrides(pipeline.root)` with changes of its own gets the shared run's stages up to
the first section it changes (the runner skips them), so only what it changes trains.
"""

from __future__ import annotations

from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
AIRPLANES = ROOT / "experiments" / "airplanes.yaml"

#: Protocol sizes for the tiny preset (seconds, not minutes).
TINY_EVALUATION = {
    "evaluation.cov_a": 2, "evaluation.cov_variations": 2, "evaluation.cov_b": 3, "evaluation.cov_mesh_resolution": 24,
    "evaluation.cov_rescale_points": 2000, "evaluation.cov_rescale_pairs": 1, "evaluation.uniqueness_group": 2,
    "evaluation.uniqueness_shifts": 2, "evaluation.segmentation_points": 128, "evaluation.ablation_shapes": 2,
    "evaluation.ablation_directions": 1, "evaluation.saved_reconstructions": 2, "evaluation.n_shapes": 2,
    "data.test_fraction": 0.2,
    # Callbacks do not change what a stage produces (not in its config hash): only the final export.
    "callbacks.mesh_every_n_epochs": 100, "callbacks.projection_every_n_epochs": 100,
    "callbacks.segmentation_shifts": 2,
}  # fmt: skip

#: A lighter evaluation for runs that only need to finish (sweep trials).
LIGHT_EVALUATION = {
    "evaluation.cov_a": 0, "evaluation.uniqueness_group": 0, "evaluation.ablation_shapes": 0,
    "evaluation.segmentation_shapes": 0, "evaluation.saved_reconstructions": 0, "evaluation.n_noise_trials": 1,
    "evaluation.n_edit_trials": 1, "evaluation.n_shapes": 1,
}  # fmt: skip

#: The shared run's name (its folder is `<root>/runs/tiny`).
NAME = "tiny"


def tiny_overrides(root: Path, name: str = NAME, **extra) -> list[str]:
    """Command-line overrides of the shared tiny run under `root`, with `extra` on top.

    The style pool's norm with its statistics refreshed (the cpu preset's), so the end-to-end run covers it.
    """
    items = {
        "preset": "tiny", "name": name, "runs_dir": str(root / "runs"), "data.cache_dir": str(root / "cache"),
        "logger.mode": "disabled", "network.style_encoder.pool_batch_norm": True, "autoencoder.refresh_batch_norm": True,
        **TINY_EVALUATION, **extra,
    }  # fmt: skip
    return [f"{k}={v}" for k, v in items.items()]
