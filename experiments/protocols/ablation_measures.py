"""Measures of what each ablation is said to break (paper Section 4.2, "Structured analysis").

All SDF changes are mean absolute differences of the decoded SDF at the editor's fixed encoder positions.

- Output change per unit latent step (no Lipschitz loss: small steps, large changes): for every handle j,
  finite differences |SDF(h_j + eps d) - SDF(h)| / eps over `directions` random unit directions d; the mean
  over handles (`abl_handle_sensitivity`), its spread across handles (coefficient of variation
  `abl_handle_sensitivity_cv`, and max/min ratio), and the same for a style step of norm eps
  (`abl_style_sensitivity`). How unevenly small steps change the output: the 95th percentile of the single
  steps' dSDF/step over their median (`abl_handle_sensitivity_p95_median`; 1: every small step changes the
  output alike).
- Topology changes from small handle steps (no Lipschitz loss: "small handle shifts causing genus changes"):
  the share of single-handle steps of eps whose marching-cubes mesh differs from the unstepped one in its
  number of connected pieces or their Euler number, pieces of under `MIN_PIECE_SHARE` of the area left out
  (`abl_topology_changes`; `topology_shapes` shapes x `topology_steps` steps at `TOPOLOGY_RESOLUTION`^3; each
  step's outcome in `topology_draws`, the same steps in every run evaluated with the same seed).
- Where a small handle step changes the surface (no residual: "a handle change may force unwanted change in
  the output"): the same steps as the topology measure, decoded without projection; the share of the surface
  change that lands in the other handles' cells (`abl_step_far_share`, per step in `locality_draws`).
- How much a handle edit changes the output (no style penalty: handle edits change nothing): a random
  handle is moved 0.1 in a random direction with `ShapeEditor.edit` (projection rounds, style fixed);
  `abl_edit_output_change` = mean |SDF change|, `abl_edit_output_per_unit` = that / the handle's achieved
  displacement, `abl_edit_shortfall` = 1 - achieved displacement along the request / 0.1. Where the edit
  changes the surface (no residual: "a handle change may force unwanted change in the output"): the
  positions within `NEAR_SURFACE` of the unedited surface are split by their nearest unedited handle into
  the cells of the handles the edit moved (by at least `MOVED_SHARE` of the edited handle's motion: the
  edited one and whatever followed it, e.g. its mirror) and the others; `abl_edit_change_near` /
  `abl_edit_change_far` = mean |SDF change| in each, per unit of the edited handle's motion, and
  `abl_edit_collateral` = far / near of their means over the shapes (0: the edit changes only the moved
  handles' parts; 1: every part alike).
- Does the style stay when only the handles change (no residual: "the residual absorbs these differences in
  a way that does not harm the generalisation of the style vector", where the paper's example is a chair
  scaled wider): each shape's exact SDF is encoded, warped with its own encoded handles (every handle moved
  by u ~ U[-0.1, 0.1]^3, `handle_geometry.warped_clouds`) and encoded again, `STYLE_WARPS` times.
  `abl_warp_style_shift` = mean ||s_warped - s|| / the median style distance between the probed shapes (0:
  the style ignores a change the handles explain; 1: it moves as far as to another shape's style);
  `abl_warp_style_share` = the style's share of the re-encoded warped shape's decoded change on the warped
  surface, |D(h_w, s_w) - D(h_w, s)| against |D(h_w, s) - D(h, s)| (0: the handles make all of it; what the
  style's shift costs the output, "unwanted change in the output"). Each warp in `style_draws` (shape,
  seed = the warp's index).
- Fraction of an edit lost (no independence loss: edits snap back): `ShapeEditor.edit_lost` with shifts
  U[-0.1, 0.1] (`abl_edit_lost`).
- Handle/style swap consistency (no residual / no independence): for pairs (a, b) the swapped latent
  (h_a, s_b) is decoded and re-encoded to (h', s'); `abl_swap_handle_error` = mean_j ||h'_j - h_a,j|| /
  mean_j ||h_a,j - h_b,j|| (0: handles kept), `abl_swap_style_error` = ||s' - s_b|| / ||s_a - s_b|| (0: style
  kept). Both directions of every pair. How much of a pair's difference the handles carry (no style
  penalty: "encoding everything in the style vector"): `abl_swap_handle_share` = mean |D(h_b, s_a) - D(h_a,
  s_a)| / (that + mean |D(h_a, s_b) - D(h_a, s_a)|), swapping the handles against swapping the style (1: the
  handles carry the whole difference, 0: the style does). Each direction of each pair in `swap_draws` (shape,
  seed = its partner), over the first `swap_shapes` held-out shapes.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence

import numpy as np
import torch

from editing.api import Latent
from experiments.protocols.handle_geometry import WARP_SIGMA, sdf_cloud, warped_clouds

EDIT_DISTANCE = 0.1
NEAR_SURFACE = 0.05  # |SDF| of the unedited shape below which a position counts as on its surface
MOVED_SHARE = 0.25  # a handle an edit moved at least this share of the edited handle's motion counts as moved
TOPOLOGY_RESOLUTION = 64  # marching-cubes grid points per axis for the topology measure
MIN_PIECE_SHARE = 0.01  # share of a mesh's area below which a connected piece is a speck, not part of the shape
STYLE_WARPS = 4  # handle warps per shape of the style-invariance measure


def _finite_mean(values) -> float:
    """Mean of the finite values; nan when there are none (no warning)."""
    values = np.asarray(values, dtype=np.float64)
    return float(np.nanmean(values)) if np.isfinite(values).any() else float("nan")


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
    style_values, single_steps = [], []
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
            single_steps.extend(vals)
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
        "abl_handle_sensitivity_p95_median": float(
            np.percentile(single_steps, 95) / max(np.median(single_steps), 1e-12)
        ),
        "abl_handle_sensitivity_per_handle": handle_means.tolist(),
    }


def mesh_topology(mesh, min_area_share: float = MIN_PIECE_SHARE) -> tuple[int, int]:
    """(connected pieces, their summed Euler number) of a trimesh.Trimesh, counting only the pieces with at
    least `min_area_share` of the mesh's area: marching cubes leaves specks of a few triangles that come and
    go with any change of the grid values, and would otherwise count as topology changes. (0, 0) for an
    empty mesh."""
    if len(mesh.faces) == 0:
        return 0, 0
    pieces = mesh.split(only_watertight=False)
    total = sum(piece.area for piece in pieces)
    kept = [piece for piece in pieces if piece.area >= min_area_share * total]
    return len(kept), sum(int(piece.euler_number) for piece in kept)


def _single_handle_steps(editor, ids: Sequence[str], step: float, steps: int, seed: int):
    """Per shape of `ids`: (id, its encoding, [(index, moved handle, stepped latent)] of `steps` steps), each
    step the encoding with one random handle moved `step` in a random direction; the same steps for the same
    seed, so every measure over them sees the same draws."""
    if step <= 0 or steps < 1:
        raise ValueError(f"step must be > 0 and steps >= 1, got {step}, {steps}")
    rng = np.random.default_rng(seed + 2)
    for shape_id in ids:
        latent = editor.encode(shape_id)
        stepped = []
        for i in range(int(steps)):
            h = latent.handles.clone()
            j = int(rng.integers(len(h)))
            h[j] += torch.from_numpy(step * _unit(rng, 1, 3)[0]).float()
            stepped.append((i, j, Latent(h, latent.style)))
        yield shape_id, latent, stepped


def topology_changes(
    editor, ids: Sequence[str], step: float = 0.02, steps: int = 4, resolution: int = TOPOLOGY_RESOLUTION, seed: int = 0
) -> dict:
    """Share of single-handle latent steps of norm `step` (random handle, random direction) that change the
    decoded mesh's topology (`mesh_topology`), over `steps` steps on each shape of `ids`; `topology_draws`:
    one row per step (shape, seed = the step's index on it, changed 0/1)."""
    draws = []
    for shape_id, latent, stepped_latents in _single_handle_steps(editor, ids, step, steps, seed):
        base = mesh_topology(editor.decode_mesh(latent, resolution=resolution))
        for i, _, stepped in stepped_latents:
            changed = mesh_topology(editor.decode_mesh(stepped, resolution=resolution)) != base
            draws.append({"shape": shape_id, "seed": i, "changed": float(changed)})
    return {
        "abl_topology_changes": float(np.mean([d["changed"] for d in draws])) if draws else float("nan"),
        "abl_topology_steps": len(draws),
        "topology_draws": draws,
    }


def step_locality(editor, ids: Sequence[str], step: float = 0.02, steps: int = 4, seed: int = 0) -> dict:
    """Where the same single-handle steps as `topology_changes` (same seed: the same steps) change the decoded
    surface, without any projection: the positions within `NEAR_SURFACE` of the unstepped surface are split
    into the moved handle's cell and the other handles' (`change_near_and_far`); per step the share of the
    change that lands in the other cells, far / (near + far) per position (0: only next to the moved handle;
    (k - 1) / k: everywhere alike; nan where either set of positions is empty or nothing changed).
    `abl_step_far_share` is its mean; `locality_draws` one row per step."""
    pos = editor.encode_positions
    draws = []
    for shape_id, latent, stepped_latents in _single_handle_steps(editor, ids, step, steps, seed):
        base = editor.decode_sdf(latent, pos)
        handles = latent.handles.numpy().astype(np.float64)
        for i, j, stepped in stepped_latents:
            near, far = change_near_and_far(
                pos, base, editor.decode_sdf(stepped, pos), handles, np.arange(len(handles)) == j
            )
            defined = np.isfinite(near) and np.isfinite(far) and near + far > 0
            draws.append(
                {"shape": shape_id, "seed": i, "far_share": float(far / (near + far)) if defined else float("nan")}
            )
    return {"abl_step_far_share": _finite_mean([d["far_share"] for d in draws]), "locality_draws": draws}


def change_near_and_far(
    positions: np.ndarray,
    base_sdf: np.ndarray,
    edited_sdf: np.ndarray,
    handles: np.ndarray,
    moved: np.ndarray,
    band: float = NEAR_SURFACE,
) -> tuple[float, float]:
    """Mean |SDF change| of an edit on the surface in the moved handles' cells and in the others'.

    positions (N, 3), base_sdf / edited_sdf (N,) before and after the edit, handles (k, 3) before it, moved
    (k,) bool: which handles the edit moved. The positions with |base_sdf| < band belong to the cell of their
    nearest handle. Returns (near, far); nan for a set without positions.
    """
    on_surface = np.abs(base_sdf) < band
    nearest = np.argmin(np.linalg.norm(positions[:, None, :] - handles[None], axis=-1), axis=1)
    in_moved = on_surface & np.asarray(moved, dtype=bool)[nearest]
    in_other = on_surface & ~in_moved
    change = np.abs(edited_sdf - base_sdf)
    near = float(change[in_moved].mean()) if in_moved.any() else float("nan")
    far = float(change[in_other].mean()) if in_other.any() else float("nan")
    return near, far


def edit_effect(editor, ids: Sequence[str], seed: int = 0) -> dict:
    """Output change of a 0.1 handle edit (with projection) and how much of the request is achieved."""
    rng = np.random.default_rng(seed + 1)
    pos = editor.encode_positions
    changes, per_unit, shortfall, near_per_unit, far_per_unit = [], [], [], [], []
    for shape_id in ids:
        latent = editor.encode(shape_id)
        h = latent.handles.numpy().astype(np.float64)
        j = int(rng.integers(len(h)))
        d = _unit(rng, 1, 3)[0]
        target = np.clip(h[j] + EDIT_DISTANCE * d, -1.1, 1.1)
        result = editor.edit(latent, {j: target})
        new = result.latent.handles.numpy().astype(np.float64)
        base_sdf, edited_sdf = editor.decode_sdf(latent, pos), editor.decode_sdf(result.latent, pos)
        change = float(np.abs(edited_sdf - base_sdf).mean())
        moved = float(np.linalg.norm(new[j] - h[j]))
        if moved > 1e-9:
            near, far = change_near_and_far(
                pos, base_sdf, edited_sdf, h, np.linalg.norm(new - h, axis=1) >= MOVED_SHARE * moved
            )
            near_per_unit.append(near / moved)
            far_per_unit.append(far / moved)
        requested = float(np.linalg.norm(target - h[j]))
        changes.append(change)
        per_unit.append(change / moved if moved > 1e-9 else float("nan"))
        shortfall.append(1.0 - float(np.dot(new[j] - h[j], target - h[j])) / max(requested**2, 1e-12))
    near_mean, far_mean = _finite_mean(near_per_unit), _finite_mean(far_per_unit)
    return {
        "abl_edit_output_change": float(np.mean(changes)),
        "abl_edit_output_per_unit": _finite_mean(per_unit),
        "abl_edit_shortfall": float(np.mean(shortfall)),
        "abl_edit_change_near": near_mean,
        "abl_edit_change_far": far_mean,
        "abl_edit_collateral": far_mean / near_mean if near_mean > 0 else float("nan"),
    }


def swap_consistency(editor, ids: Sequence[str]) -> dict:
    """Re-encode style-swapped pairs: are the handles and the style kept?"""
    ids = list(ids)
    handle_err, style_err, handle_abs, style_abs, handle_share, draws = [], [], [], [], [], []
    pos = editor.encode_positions
    for a, b in zip(ids[:-1:2], ids[1::2]):
        la, lb = editor.encode(a), editor.encode(b)
        for (x, y), (x_id, y_id) in zip(((la, lb), (lb, la)), ((a, b), (b, a))):
            own = editor.decode_sdf(x, pos)
            by_handles = float(np.abs(editor.decode_sdf(Latent(y.handles, x.style), pos) - own).mean())
            by_style = float(np.abs(editor.decode_sdf(Latent(x.handles, y.style), pos) - own).mean())
            handle_share.append(by_handles / max(by_handles + by_style, 1e-12))
            re = editor.reencode(Latent(x.handles, y.style))
            gap_h = float(torch.linalg.norm(x.handles - y.handles, dim=-1).mean())
            gap_s = float(torch.linalg.norm(x.style - y.style))
            handle_abs.append(float(torch.linalg.norm(re.handles - x.handles, dim=-1).mean()))
            style_abs.append(float(torch.linalg.norm(re.style - y.style)))
            handle_err.append(handle_abs[-1] / max(gap_h, 1e-12))
            style_err.append(style_abs[-1] / max(gap_s, 1e-12))
            draws.append(
                {
                    "shape": x_id,
                    "seed": y_id,
                    "handle_share": handle_share[-1],
                    "handle_error": handle_err[-1],
                    "style_error": style_err[-1],
                }
            )
    if not handle_err:
        return {}
    # The relative errors are ill-conditioned for near-identical pairs: the absolute ones are kept beside.
    return {
        "abl_swap_handle_error": float(np.mean(handle_err)),
        "abl_swap_style_error": float(np.mean(style_err)),
        "abl_swap_handle_error_abs": float(np.mean(handle_abs)),
        "abl_swap_style_error_abs": float(np.mean(style_abs)),
        "abl_swap_handle_share": float(np.mean(handle_share)),
        "abl_swap_pairs": len(handle_err) // 2,
        "swap_draws": draws,
    }


def style_under_handle_warps(
    editor,
    signed_distance_of: Callable[[str], Callable[[np.ndarray], np.ndarray]],
    ids: Sequence[str],
    shift: float = EDIT_DISTANCE,
    warps: int = STYLE_WARPS,
    sigma: float = WARP_SIGMA,
    seed: int = 0,
) -> dict:
    """The style's shift and its share of the output change when a shape is warped with its handles (module
    docstring); signed_distance_of(shape_id) -> the exact SDF `(N, 3) -> (N,)`. {} for fewer than 2 shapes
    (no style distance to scale by)."""
    ids = list(ids)
    if shift <= 0 or warps < 1:
        raise ValueError(f"shift must be > 0 and warps >= 1, got {shift}, {warps}")
    if len(ids) < 2:
        return {}
    rng = np.random.default_rng(seed + 3)
    pos = np.asarray(editor.encode_positions, dtype=np.float64)
    sdfs = [signed_distance_of(shape_id) for shape_id in ids]
    latents = editor.encode_many([sdf_cloud(pos, sdf(pos)) for sdf in sdfs])
    styles = np.stack([lat.style.numpy().astype(np.float64) for lat in latents])
    gaps = np.linalg.norm(styles[:, None] - styles[None], axis=-1)[np.triu_indices(len(ids), 1)]
    scale = float(np.median(gaps))
    draws = []
    for shape_id, sdf, latent, style in zip(ids, sdfs, latents, styles):
        h = latent.handles.numpy().astype(np.float64)
        clouds = warped_clouds(sdf, pos, h, rng.uniform(-shift, shift, size=(int(warps), *h.shape)), sigma)
        own = editor.decode_sdf(latent, pos)
        for i, (cloud, warped) in enumerate(zip(clouds, editor.encode_many(clouds))):
            on_surface = np.abs(cloud[:, 3]) < NEAR_SURFACE
            kept_style = editor.decode_sdf(Latent(warped.handles, latent.style), pos)
            by_style = np.abs(editor.decode_sdf(warped, pos) - kept_style)[on_surface].sum()
            by_handles = np.abs(kept_style - own)[on_surface].sum()
            shifted = float(np.linalg.norm(warped.style.numpy().astype(np.float64) - style))
            draws.append(
                {
                    "shape": shape_id,
                    "seed": i,
                    "style_shift": shifted / scale if scale > 0 else float("nan"),
                    "style_share": float(by_style / (by_style + by_handles))
                    if by_style + by_handles > 0
                    else float("nan"),
                }
            )
    return {
        "abl_warp_style_shift": _finite_mean([d["style_shift"] for d in draws]),
        "abl_warp_style_share": _finite_mean([d["style_share"] for d in draws]),
        "abl_style_distance": scale,
        "style_draws": draws,
    }


def ablation_measures(
    editor,
    ids: Sequence[str],
    n_shapes: int,
    step: float = 0.02,
    directions: int = 2,
    edit_trials: int = 4,
    seed: int = 0,
    topology_shapes: int = 8,
    topology_steps: int = 4,
    swap_shapes: int | None = None,
    signed_distance_of: Callable[[str], Callable[[np.ndarray], np.ndarray]] | None = None,
    style_shapes: int | None = None,
) -> dict:
    """Every measure above on held-out `ids`: the sensitivity, edit and edit-lost measures on the first n_shapes,
    the topology measure on the first topology_shapes (x topology_steps steps each; 0: off), the swaps on the
    first swap_shapes (None: n_shapes), the style under handle warps on the first style_shapes (None: n_shapes;
    0 or no `signed_distance_of`, the exact SDF of a shape id: off), each count on its own so the two tests of a
    named failure can take more shapes than the costlier measures; returns flat `abl_*` metrics (with the
    per-draw lists)."""
    ids = list(ids)
    probed = ids[: int(n_shapes)]
    if not probed:
        return {}
    swap_ids = ids[: int(n_shapes if swap_shapes is None else swap_shapes)]
    t0 = time.perf_counter()
    out: dict = {}
    out.update(latent_sensitivity(editor, probed, step=step, directions=directions, seed=seed))
    out.update(edit_effect(editor, probed, seed=seed))
    lost = [
        editor.edit_lost(s, shift=EDIT_DISTANCE, seed=seed + i, n_trials=int(edit_trials)) for i, s in enumerate(probed)
    ]
    out["abl_edit_lost"] = float(np.mean(lost))
    out.update(swap_consistency(editor, swap_ids))
    if topology_shapes > 0:
        out.update(
            topology_changes(editor, ids[: int(topology_shapes)], step=step, steps=int(topology_steps), seed=seed)
        )
        out.update(step_locality(editor, ids[: int(topology_shapes)], step=step, steps=int(topology_steps), seed=seed))
    style_ids = ids[: int(n_shapes if style_shapes is None else style_shapes)]
    if signed_distance_of is not None and style_ids:
        out.update(style_under_handle_warps(editor, signed_distance_of, style_ids, seed=seed))
    out["ablation_seconds"] = time.perf_counter() - t0
    out["ablation_params"] = {
        "shapes": len(probed),
        "step": float(step),
        "directions": int(directions),
        "edit_distance": EDIT_DISTANCE,
        "edit_trials": int(edit_trials),
        "seed": int(seed),
        "swap_shapes": len(swap_ids),
        "style_shapes": len(style_ids) if signed_distance_of is not None else 0,
        "style_warps": STYLE_WARPS,
        "warp_sigma": WARP_SIGMA,
        "topology_shapes": min(int(topology_shapes), len(ids)),
        "topology_steps": int(topology_steps),
        "topology_resolution": TOPOLOGY_RESOLUTION,
        "min_piece_share": MIN_PIECE_SHARE,
        "near_surface": NEAR_SURFACE,
        "moved_share": MOVED_SHARE,
    }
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
    ("abl_handle_sensitivity_p95_median", "dSDF/step p95 / median", "lower"),
    ("abl_topology_changes", "topology changes per small step", "lower"),
    ("abl_step_far_share", "small step's change away from its handle", "lower"),
    ("abl_edit_output_change", "edit output change", "higher"),
    ("abl_edit_output_per_unit", "edit change / handle move", "-"),
    ("abl_edit_shortfall", "edit shortfall", "lower"),
    ("abl_edit_collateral", "edit change away / at the moved handles", "lower"),
    ("abl_edit_lost", "edit lost (0.1 shifts)", "lower"),
    ("abl_warp_style_shift", "style shift under a handle warp (of the shapes' style distance)", "lower"),
    ("abl_warp_style_share", "warped shape: style's share of the change", "lower"),
    ("abl_swap_handle_error", "swap: handle error", "lower"),
    ("abl_swap_style_error", "swap: style error", "lower"),
    ("abl_swap_handle_share", "swap: handles' share of the change", "higher"),
    ("cov_percent", "COV %", "higher"),
    ("mmd_x100", "MMD x100 (4096)", "lower"),
    ("segmentation_accuracy", "seg. accuracy", "higher"),
]
