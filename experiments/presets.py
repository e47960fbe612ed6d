"""Experiment presets: the network/optimiser presets of `lightning_modules.config` plus stage lengths,
data sizes, callback and evaluation budgets.

- `paper`: the paper's numbers, for GPUs (epochs as in Appendix A: lr drop at 500, ~1000+ epochs).
- `cpu`: the whole airplane pipeline in under 30 minutes on a 2-core CPU (stage caps in minutes).
- `tiny`: tests, seconds per stage.
"""

from __future__ import annotations

import copy

from lightning_modules.config import get_preset

_STAGES = {
    "paper": {
        "data": {"n_shapes": 2048, "uniform_per_item": 16384, "near_per_item": 16384, "surface_per_item": 2048},
        "canonicalizer": {"max_epochs": 1000, "batch_size": 16, "check_val_every_n_epoch": 20},
        "handle_encoder": {"max_epochs": 500, "batch_size": 16, "check_val_every_n_epoch": 20},
        "autoencoder": {"max_epochs": 1500, "batch_size": 16, "check_val_every_n_epoch": 20},
        "callbacks": {"mesh_every_n_epochs": 100, "mesh_resolution": 200, "projection_every_n_epochs": 50,
                      "segmentation_shifts": 1024},
        "evaluation": {"n_shapes": 100, "mesh_resolution": 200, "n_noise_trials": 1000, "n_edit_trials": 100,
                       "segmentation_shifts": 1024, "segmentation_shapes": 32, "uniqueness_group": 100, "cov_a": 500,
                       "cov_b": None, "cov_mesh_resolution": 200, "cov_rescale_points": 100000, "cov_rescale_pairs": 10,
                       "segmentation_points": 4096, "ablation_shapes": 32, "ablation_directions": 4,
                       "encoder_response_shapes": 32,
                       "saved_reconstructions": 8},
        "trainer": {"accelerator": "auto", "devices": "auto", "precision": "32-true"},
    },
    "cpu": {
        # 4096 decoder points per shape and step: on 2 cores steps per minute decide quality.
        "data": {"n_shapes": 448, "uniform_per_item": 2048, "near_per_item": 2048, "surface_per_item": 512},
        # Surface-placed handles only need the canonicalizer's correspondence, not its detail: 3 minutes.
        "canonicalizer": {"max_epochs": 400, "max_minutes": 3.0, "batch_size": 32, "check_val_every_n_epoch": 20},
        # Handles on each shape's surface, in mirror pairs: what lets them follow the geometry and an edit
        # reach the mirrored side (docs/experiments/editability-one-change-at-a-time.md).
        "handles": {"placement": "surface", "mirror_tolerance": 0.1},
        # An encoder that reads where the geometry is (translations, stretches, blends and per-handle
        # perturbations of the true SDF, resampled at the batch's positions), not just the mean shape;
        # perturbed items come with their unperturbed twin, so the perturbation is read as a difference.
        "handle_encoder": {"max_epochs": 200, "max_minutes": 5.0, "batch_size": 32, "check_val_every_n_epoch": 20,
                           "augment": {"translation": 0.1, "scale": 0.15, "blend": 0.5, "perturb": 0.1, "sigma": 0.15,
                                       "perturb_fraction": 1.0, "off_manifold_keep": 1.0, "sdf_noise": 0.02,
                                       "paired": True}},
        # The weights averaged over the steps after the lr drop (the last ~200 weigh most): one checkpoint's
        # Chamfer moved by up to 0.7 between steps 129 apart; the average's val L_rec is 4% lower.
        # A CPU without AMX (fp32, ~1/3 of the steps) reaches both at half the minutes instead.
        # The style pool's norm statistics recomputed for the averaged weights (the running averages belong to
        # past weights): held-out Chamfer x100 6.79 -> 5.88 on the same weights (docs/experiments/batch-norm-statistics.md).
        "autoencoder": {"max_epochs": 1000, "max_steps": 3000, "max_minutes": 13.0, "batch_size": 16,
                        "check_val_every_n_epoch": 25, "ema_decay": 0.995, "ema_start_step": 1000,
                        "milestones_time_fraction": 0.5, "refresh_batch_norm": True},
        "callbacks": {"mesh_every_n_epochs": 50, "mesh_resolution": 80, "projection_every_n_epochs": 25,
                      "segmentation_shifts": 64, "n_segmentation_shapes": 2},
        # Protocol 1b with 32 shapes per group (8 have a standard error as large as every gap measured), every
        # shape the same shifts, and the paper's projection beside ours (docs/experiments/rare-airplanes.md).
        "evaluation": {"n_shapes": 16, "mesh_resolution": 128, "n_noise_trials": 50, "n_edit_trials": 32,
                       "segmentation_shifts": 256, "segmentation_shapes": 4, "uniqueness_group": 32,
                       "uniqueness_paired_draws": True, "uniqueness_plain_projection": True},
        # bf16 where the CPU has it in hardware (AMX: ~1.7x the fp32 steps); an AVX2-only CPU emulates bf16
        # products 100-300x slower than fp32 and trains in fp32.
        "trainer": {"precision": "auto", "num_threads": 2},
    },
    "tiny": {
        "data": {"n_shapes": 12, "n_uniform": 2048, "n_near": 2048, "n_surface": 512, "uniform_per_item": 512,
                 "near_per_item": 512, "surface_per_item": 128, "workers": 0},
        "canonicalizer": {"max_epochs": 2, "batch_size": 4, "check_val_every_n_epoch": 1},
        "handle_encoder": {"max_epochs": 2, "batch_size": 4, "check_val_every_n_epoch": 1},
        "autoencoder": {"max_epochs": 2, "batch_size": 4, "check_val_every_n_epoch": 1},
        "callbacks": {"mesh_every_n_epochs": 1, "mesh_resolution": 24, "projection_every_n_epochs": 1,
                      "n_mesh_shapes": 1, "n_projection_shapes": 2, "n_segmentation_shapes": 1,
                      "segmentation_shifts": 8},
        "evaluation": {"n_shapes": 2, "surface_points": 2000, "mesh_resolution": 24, "n_noise_trials": 2,
                       "encoder_response_shapes": 1,
                       "n_edit_trials": 2, "segmentation_shapes": 1, "segmentation_shifts": 8, "cov_a": 2,
                       "cov_variations": 2, "cov_b": 3, "cov_mesh_resolution": 24, "cov_rescale_points": 2000,
                       "cov_rescale_pairs": 1, "uniqueness_group": 2, "uniqueness_shifts": 2,
                       "segmentation_points": 128, "ablation_shapes": 2, "ablation_directions": 1,
                       "ablation_topology_shapes": 1,
                       "saved_reconstructions": 2},
        "trainer": {"log_every_n_steps": 1, "enable_progress_bar": False},
        "logger": {"mode": "disabled"},
    },
}

PRESET_NAMES = tuple(_STAGES)


def preset_overrides(name: str) -> dict:
    """The nested dict a preset merges over the structured defaults."""
    if name not in _STAGES:
        raise ValueError(f"unknown preset '{name}'; available: {', '.join(PRESET_NAMES)}")
    merged = copy.deepcopy(_STAGES[name])
    for key, value in get_preset(name).items():
        if isinstance(value, dict) and isinstance(merged.get(key), dict):
            merged[key].update(value)
        else:
            merged[key] = value
    return merged

