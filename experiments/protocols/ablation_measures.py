"""Measures of what each ablation is said to break (paper Section 4.2, "Structured analysis").

All SDF changes are mean absolute differences of the decoded SDF at the editor's fixed encoder positions.

- Output change per unit latent step (no Lipschitz loss: small steps, large changes): for every handle j,
  finite differences |SDF(h_j + eps d) - SDF(h)| / eps over `directions` random unit directions d; the mean
  over handles (`abl_handle_sensitivity`), its spread across handles (coefficient of variation
  `abl_handle_sensitivity_cv`, and max/min ratio), and the same for a style step of norm eps
  (`abl_style_sensitivity`).
- How much a handle edit changes the output (no style penalty: handle edits change nothing): a random
  handle is moved 0.1 in a random direction with `ShapeEditor.edit` (projection rounds, style fixed);
  `abl_edit_output_change` = mean |SDF change|, `abl_edit_output_per_unit` = that / the handle's achieved
  displacement, `abl_edit_shortfall` = 1 - achieved displacement along the request / 0.1.
- Fraction of an edit lost (no independence loss: edits snap back): `ShapeEditor.edit_lost` with shifts
  U[-0.1, 0.1] (`abl_edit_lost`).
- Handle/style swap consistency (no residual / no independence): for pairs (a, b) the swapped latent
  (h_a, s_b) is decoded and re-encoded to (h', s'); `abl_swap_handle_error` = mean_j ||h'_j - h_a,j|| /
  mean_j ||h_a,j - h_b,j|| (0: handles kept), `abl_swap_style_error` = ||s' - s_b|| / ||s_a - s_b|| (0: style
  kept). Both directions of every pair.
"""

from __future__ import annotations

import time
from typing import Sequence

import numpy as np
import torch

from editing.api import Latent

EDIT_DISTANCE = 0.1


def _unit(rng: np.random.Generator, n: int, dim: int) -> np.ndarray:
    v = rng.normal(size=(n, dim))
    return v / np.linalg.norm(v, axis=1, keepdims=True)


def latent_sensitivity(editor, ids: Sequence[str], step: float = 0.02, directions: int = 2, seed: int = 0) -> dict:
    """Finite-difference output change per unit latent step, per handle and for the style."""
    if step <= 0 or directions < 1:
        raise ValueError(f"step must be > 0 and directions >= 1, got {step}, {directions}")
    rng = np.random.default_rng(seed)
    pos = editor.encode_positions
    per_handle: list[list[float]] = []
    style_values = []
    for shape_id in ids:
        latent = editor.encode(shape_id)
        base = editor.decode_sdf(latent, pos)
        k = latent.handles.shape[0]
        row = []
        for j in range(k):
            vals = []
            for d in _unit(rng, directions, 3):
                h = latent.handles.clone()
                h[j] += torch.from_numpy(step * d).float()
                vals.append(np.abs(editor.decode_sdf(Latent(h, latent.style), pos) - base).mean() / step)
            row.append(float(np.mean(vals)))
        per_handle.append(row)
        for d in _unit(rng, directions, latent.style.shape[0]):
            s = latent.style + torch.from_numpy(step * d).float()
            style_values.append(np.abs(editor.decode_sdf(Latent(latent.handles, s), pos) - base).mean() / step)
    handle_means = np.asarray(per_handle).mean(axis=0)  # (k,)
    return {
        "abl_handle_sensitivity": float(handle_means.mean()),
        "abl_handle_sensitivity_cv": float(handle_means.std() / max(handle_means.mean(), 1e-12)),
        "abl_handle_sensitivity_max_min": float(handle_means.max() / max(handle_means.min(), 1e-12)),
        "abl_style_sensitivity": float(np.mean(style_values)),
        "abl_handle_sensitivity_per_handle": handle_means.tolist(),
    }


def edit_effect(editor, ids: Sequence[str], seed: int = 0) -> dict:
    """Output change of a 0.1 handle edit (with projection) and how much of the request is achieved."""
    rng = np.random.default_rng(seed + 1)
    pos = editor.encode_positions
    changes, per_unit, shortfall = [], [], []
    for shape_id in ids:
        latent = editor.encode(shape_id)
        h = latent.handles.numpy().astype(np.float64)
        j = int(rng.integers(len(h)))
        d = _unit(rng, 1, 3)[0]
        target = np.clip(h[j] + EDIT_DISTANCE * d, -1.1, 1.1)
        result = editor.edit(latent, {j: target})
        new = result.latent.handles.numpy().astype(np.float64)
        change = float(np.abs(editor.decode_sdf(result.latent, pos) - editor.decode_sdf(latent, pos)).mean())
        moved = float(np.linalg.norm(new[j] - h[j]))
        requested = float(np.linalg.norm(target - h[j]))
        changes.append(change)
        per_unit.append(change / moved if moved > 1e-9 else float("nan"))
        shortfall.append(1.0 - float(np.dot(new[j] - h[j], target - h[j])) / max(requested ** 2, 1e-12))
    return {
        "abl_edit_output_change": float(np.mean(changes)),
        "abl_edit_output_per_unit": float(np.nanmean(per_unit)) if np.isfinite(per_unit).any() else float("nan"),
        "abl_edit_shortfall": float(np.mean(shortfall)),
    }


def swap_consistency(editor, ids: Sequence[str]) -> dict:
    """Re-encode style-swapped pairs: are the handles and the style kept?"""
    ids = list(ids)
    handle_err, style_err, handle_abs, style_abs = [], [], [], []
    for a, b in zip(ids[:-1:2], ids[1::2]):
        la, lb = editor.encode(a), editor.encode(b)
        for x, y in ((la, lb), (lb, la)):
            re = editor.reencode(Latent(x.handles, y.style))
            gap_h = float(torch.linalg.norm(x.handles - y.handles, dim=-1).mean())
            gap_s = float(torch.linalg.norm(x.style - y.style))
            handle_abs.append(float(torch.linalg.norm(re.handles - x.handles, dim=-1).mean()))
            style_abs.append(float(torch.linalg.norm(re.style - y.style)))
            handle_err.append(handle_abs[-1] / max(gap_h, 1e-12))
            style_err.append(style_abs[-1] / max(gap_s, 1e-12))
    if not handle_err:
        return {}
    # The relative errors are ill-conditioned for near-identical pairs: the absolute ones are kept beside.
    return {"abl_swap_handle_error": float(np.mean(handle_err)), "abl_swap_style_error": float(np.mean(style_err)),
            "abl_swap_handle_error_abs": float(np.mean(handle_abs)), "abl_swap_style_error_abs": float(np.mean(style_abs)),
            "abl_swap_pairs": len(handle_err) // 2}


def ablation_measures(editor, ids: Sequence[str], n_shapes: int, step: float = 0.02, directions: int = 2,
                      edit_trials: int = 4, seed: int = 0) -> dict:
    """Every measure above on the first n_shapes ids (held-out shapes); returns flat `abl_*` metrics."""
    ids = list(ids)[: int(n_shapes)]
    if not ids:
        return {}
    t0 = time.perf_counter()
    out: dict = {}
    out.update(latent_sensitivity(editor, ids, step=step, directions=directions, seed=seed))
    out.update(edit_effect(editor, ids, seed=seed))
    lost = [editor.edit_lost(s, shift=EDIT_DISTANCE, seed=seed + i, n_trials=int(edit_trials)) for i, s in enumerate(ids)]
    out["abl_edit_lost"] = float(np.mean(lost))
    out.update(swap_consistency(editor, ids))
    out["ablation_seconds"] = time.perf_counter() - t0
    out["ablation_params"] = {"shapes": len(ids), "step": float(step), "directions": int(directions),
                              "edit_distance": EDIT_DISTANCE, "edit_trials": int(edit_trials), "seed": int(seed)}
    return out


#: The columns of the ablation table: (metric key, header, better direction).
ABLATION_COLUMNS = [
    ("recon_chamfer_x100", "recon CD x100", "lower"),
    ("noise_left_mean", "noise left", "lower"),
    ("edit_kept_median", "edit kept", "higher"),
    ("edit_base_error_median", "base error / shift", "lower"),
    ("edit_lost_mean", "edit lost (paper)", "lower"),
    ("surface_follows_median", "surface follows", "higher"),
    ("full_edit_kept_median", "full edit kept", "higher"),
    ("full_edit_mirror_ratio_median", "mirror ratio", "higher"),
    ("abl_handle_sensitivity", "dSDF/step (handles)", "-"),
    ("abl_handle_sensitivity_cv", "spread across handles (CV)", "lower"),
    ("abl_style_sensitivity", "dSDF/step (style)", "-"),
    ("abl_edit_output_change", "edit output change", "higher"),
    ("abl_edit_output_per_unit", "edit change / handle move", "-"),
    ("abl_edit_shortfall", "edit shortfall", "lower"),
    ("abl_edit_lost", "edit lost (0.1 shifts)", "lower"),
    ("abl_swap_handle_error", "swap: handle error", "lower"),
    ("abl_swap_style_error", "swap: style error", "lower"),
    ("cov_percent", "COV %", "higher"),
    ("mmd_x100", "MMD x100 (4096)", "lower"),
    ("segmentation_accuracy", "seg. accuracy", "higher"),
]
