"""The evaluation stage: held-out reconstruction against two references, latent-space checks, segmentation
and a demo edit and style transfer written as meshes.

Reconstruction Chamfer follows the paper's Appendix C definition (mean Euclidean nearest distance, both
directions summed, each cloud normalised to the unit sphere, x100) on `evaluation.surface_points` points per
shape (30,000 as DeepSDF evaluates). Beside it, the symmetric Hausdorff distance (MeshLab's sampling filter,
`geometry.meshlab`: the largest distance either way between the reconstructed mesh and the ground-truth
points, both in the ground truth's unit-sphere frame, x100) shows a missing or spurious part that the
Chamfer mean averages away. An empty reconstruction scores NaN Chamfer and inf Hausdorff, is flagged
`empty` in its row and counted in `recon_empty_meshes`; the means are over the other shapes. Two
references are computed on the same points:
- the sampling floor: two independent samplings of the same ground-truth surface;
- the retrieval baseline: the held-out shape against its nearest training shape (candidates pre-selected by
  the L1 distance of their SDF values at the collection's shared positions, then the best by Chamfer).

The paper's protocols (issue 6) live in `experiments/protocols/`: latent-space properties (noise
re-projection, uniqueness vs editability), COV/MMD of generated variations, segmentation with the paper's
part counts, and the ablation measures. Their sizes are `evaluation.*` fields (cpu-sized defaults); each
protocol's parameters are written beside its numbers in `metrics.json` (`protocols`) and logged to wandb.
`evaluate/details.json` holds the per-shape rows of every protocol (also kept in `evaluate/metrics.json`).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from omegaconf import DictConfig, OmegaConf

from datamodules.shape_datamodule import split_indices
from datamodules.sources import load_geometry, resolve_source
from editing.api import ShapeEditor, resolve_device
from editing.run_folder import stage_file
from experiments.environment import environment
from experiments.protocols.ablation_measures import ablation_measures
from experiments.protocols.cov_mmd import cov_mmd_protocol
from experiments.protocols.handle_geometry import collection_extent_metrics, handle_encoder_response
from experiments.protocols.latent_properties import (
    EDIT_OPTIONS,
    editability,
    noise_reprojection,
    uniqueness_editability,
)
from experiments.protocols.segmentation_protocol import segmentation_protocol
from geometry.chamfer import chamfer_distance, normalize_to_unit_sphere
from geometry.io import atomic_export_mesh, atomic_write_json
from geometry.marching_cubes import extract_mesh
from geometry.meshlab import hausdorff_distance, one_sided_hausdorff
from geometry.render import render_mesh, save_png
from geometry.sampling import sample_mesh_surface
from lightning_modules.losses import style_spread, vector_penalty

RETRIEVAL_CANDIDATES = 4


def _cloud(points: np.ndarray) -> np.ndarray:
    return normalize_to_unit_sphere(np.asarray(points, dtype=np.float64))


def _chamfer_x100(a: np.ndarray, b: np.ndarray) -> float:
    return 100.0 * chamfer_distance(_cloud(a), _cloud(b))


def unit_sphere_frame(points: np.ndarray) -> tuple[np.ndarray, float]:
    """(centre (3,), radius) of `normalize_to_unit_sphere` for (N, 3) points: the bounding-box centre and
    the largest distance from it."""
    pts = np.asarray(points, dtype=np.float64)
    centre = 0.5 * (pts.min(axis=0) + pts.max(axis=0))
    return centre, float(np.linalg.norm(pts - centre, axis=1).max())


def hausdorff_x100(mesh, truth: np.ndarray, n_samples: int, seed: int = 3):
    """Symmetric Hausdorff distance x100 of a reconstructed mesh to ground-truth points (N, 3), both moved
    into the truth's unit-sphere frame; returns (value, empty). An empty mesh gives (inf, True)."""
    centre, radius = unit_sphere_frame(truth)
    moved = mesh.copy()
    moved.apply_translation(-centre)
    moved.apply_scale(1.0 / radius)
    result = hausdorff_distance(moved, (np.asarray(truth, dtype=np.float64) - centre) / radius, n_samples, seed=seed)
    return 100.0 * result.distance, result.empty


def _hausdorff_floor_x100(a: np.ndarray, b: np.ndarray) -> float:
    """Hausdorff x100 between two samplings of the same surface (truth's frame): the floor of point samples."""
    centre, radius = unit_sphere_frame(b)
    pa, pb = (np.asarray(a, np.float64) - centre) / radius, (np.asarray(b, np.float64) - centre) / radius
    return 100.0 * max(one_sided_hausdorff(pa, pb)[0], one_sided_hausdorff(pb, pa)[0])


def _splits(cfg: DictConfig, collection) -> tuple[list[str], list[str], list[str]]:
    """The DataModule's seeded (train, val, test) split of the collection, as shape ids."""
    ids = list(collection.shape_ids)
    parts = split_indices(
        len(ids), float(cfg.data.val_fraction), float(cfg.data.test_fraction), int(cfg.data.split_seed)
    )
    return tuple([ids[i] for i in part] for part in parts)  # type: ignore[return-value]


def geometry_loader(cfg: DictConfig):
    """`geometry(shape_id) -> ShapeGeometry` (exact signed distance and surface sampler), cached per shape."""
    source = resolve_source(OmegaConf.to_object(cfg.data))
    items = {item.shape_id: item for item in source.items}
    geometries: dict = {}

    def geometry(shape_id: str):
        if shape_id not in geometries:
            geometries[shape_id] = load_geometry(items[shape_id], source.settings)
        return geometries[shape_id]

    return geometry


def surface_sampler(cfg: DictConfig, geometry=None):
    """`sample(shape_id, n, seed) -> (n, 3)` exact ground-truth surface points, from the shape's source
    (`geometry`: a `geometry_loader` to share, else a new one)."""
    geometry = geometry or geometry_loader(cfg)

    def sample(shape_id: str, n: int, seed: int) -> np.ndarray:
        return np.asarray(geometry(shape_id).sample_surface(n, seed)[0])

    return sample


def part_iou(
    decoded_sdf,
    true_sdf,
    surface_points: np.ndarray,
    surface_labels: np.ndarray,
    label: int,
    n_points: int = 20000,
    margin: float = 0.05,
    seed: int = 0,
) -> float:
    """Volumetric IoU of {sdf < 0} between a reconstruction and the truth in one labelled part's region.

    The region: points drawn uniformly in the part's surface-point bounding box grown by `margin`, kept
    where the nearest labelled surface point carries `label` (so a chair's seat does not count for its
    legs). decoded_sdf, true_sdf: `(N, 3) -> (N,)`. NaN when the part is absent or the region is empty
    in both.
    """
    from scipy.spatial import cKDTree

    pts, labels = np.asarray(surface_points, dtype=np.float64), np.asarray(surface_labels)
    mine = pts[labels == label]
    if len(mine) == 0:
        return float("nan")
    lo, hi = mine.min(axis=0) - margin, mine.max(axis=0) + margin
    query = np.random.default_rng(seed).uniform(lo, hi, (int(n_points), 3))
    _, nearest = cKDTree(pts).query(query)
    query = query[labels[nearest] == label]
    truth = np.asarray(true_sdf(query)) < 0
    pred = np.asarray(decoded_sdf(query.astype(np.float32))) < 0
    union = np.sum(truth | pred)
    return float(np.sum(truth & pred) / union) if union else float("nan")


def reconstruction_metrics(
    editor,
    collection,
    cfg: DictConfig,
    test_ids: list[str],
    train_ids: list[str],
    mesh_dir: Path | None = None,
    geometry=None,
) -> dict:
    """Held-out reconstruction Chamfer and Hausdorff beside the sampling floor and the retrieval baseline
    (all x100); geometry: a `geometry_loader` to share (None: a new one).

    With mesh_dir, the first `evaluation.saved_reconstructions` reconstructions are written there as
    `recon_<id>.ply` (for the report's render grid). With `evaluation.refine_steps > 0` every shape is
    also reconstructed from its refined latent (`ShapeEditor.refine`), scored the same way under
    `recon_refined_*` keys.
    """
    ev = cfg.evaluation
    n_points = int(ev.surface_points)
    geometry = geometry or geometry_loader(cfg)
    label_names = list(collection.label_names or [])
    sampler = surface_sampler(cfg, geometry)
    train_sdf = np.stack([collection.load(i)["uniform_sdf"] for i in train_ids])
    rows = []
    n_saved = int(ev.get("saved_reconstructions", 0) or 0)
    refine_steps = int(ev.get("refine_steps", 0) or 0)
    refine_seconds = []

    def score(latent, shape_id: str, truth: np.ndarray, position: int, suffix: str, save: Path | None) -> dict:
        mesh = editor.decode_mesh(latent, resolution=int(ev.mesh_resolution), level=float(ev.mesh_level))
        if save is not None:
            save.parent.mkdir(parents=True, exist_ok=True)
            atomic_export_mesh(mesh, save)
        # The Hausdorff filter never sees an empty mesh (pymeshlab would end the process): it reports inf.
        hausdorff, empty = hausdorff_x100(mesh, truth, n_points)
        if empty:
            recon = float("nan")
        else:
            points, _, _ = sample_mesh_surface(mesh, n_points, seed=3)
            recon = _chamfer_x100(points, truth)
        out = {f"recon{suffix}": recon, f"hausdorff{suffix}": hausdorff, f"empty{suffix}": empty}
        if label_names:
            data = collection.load(shape_id)
            decoded = editor.sdf_function(latent)
            for label, name in enumerate(label_names):
                out[f"iou_{name}{suffix}"] = part_iou(
                    decoded,
                    geometry(shape_id).signed_distance,
                    data["surface_points"],
                    data["surface_labels"],
                    label,
                    seed=position,
                )
        return out

    for position, shape_id in enumerate(test_ids):
        truth = sampler(shape_id, n_points, 1)
        truth_again = sampler(shape_id, n_points, 2)
        latent = editor.encode(shape_id)
        save = mesh_dir / f"recon_{shape_id}.ply" if mesh_dir is not None and position < n_saved else None
        scored = score(latent, shape_id, truth, position, "", save)
        if refine_steps > 0:
            start = time.perf_counter()
            refined = editor.refine(
                shape_id, steps=refine_steps, lr=float(ev.refine_lr), points=int(ev.refine_points), latent=latent
            )
            refine_seconds.append(time.perf_counter() - start)
            scored.update(score(refined, shape_id, truth, position, "_refined", None))
        sdf = collection.load(shape_id)["uniform_sdf"]
        candidates = np.argsort(np.abs(train_sdf - sdf[None]).mean(axis=1))[:RETRIEVAL_CANDIDATES]
        retrieval = min(_chamfer_x100(sampler(train_ids[c], n_points, 1), truth) for c in candidates)
        rows.append(
            {
                "shape": shape_id,
                **scored,
                "floor": _chamfer_x100(truth_again, truth),
                "floor_hausdorff": _hausdorff_floor_x100(truth_again, truth),
                "retrieval": retrieval,
            }
        )
    recon = np.array([r["recon"] for r in rows])
    hausdorff = np.array([r["hausdorff"] for r in rows])
    retrieval = np.array([r["retrieval"] for r in rows])
    ok = ~np.array([r["empty"] for r in rows], dtype=bool)
    diff = recon[ok] - retrieval[ok]
    part_ious = {}
    for suffix in ("", "_refined") if refine_steps > 0 else ("",):
        for name in label_names:
            values = np.array([r[f"iou_{name}{suffix}"] for r in rows], dtype=np.float64)
            part_ious[f"recon{suffix}_iou_{name}"] = (
                float(np.nanmean(values)) if np.isfinite(values).any() else float("nan")
            )
    refined = {}
    if refine_steps > 0:
        values = np.array([r["recon_refined"] for r in rows], dtype=np.float64)
        fine = np.isfinite(values)
        refined = {
            "recon_refined_chamfer_x100": float(np.mean(values[fine])) if fine.any() else float("nan"),
            "recon_refined_chamfer_x100_median": float(np.median(values[fine])) if fine.any() else float("nan"),
            "recon_refined_minus_retrieval_x100": float(np.mean(values[fine] - retrieval[fine]))
            if fine.any()
            else float("nan"),
            "recon_refined_empty_meshes": int((~fine).sum()),
            "refine_steps": refine_steps,
            "refine_seconds_per_shape": float(np.mean(refine_seconds)),
        }
    return {
        **part_ious,
        **refined,
        "recon_chamfer_x100": float(np.mean(recon[ok])) if ok.any() else float("nan"),
        "recon_chamfer_x100_median": float(np.median(recon[ok])) if ok.any() else float("nan"),
        "recon_hausdorff_x100": float(np.mean(hausdorff[ok])) if ok.any() else float("inf"),
        "recon_hausdorff_x100_median": float(np.median(hausdorff[ok])) if ok.any() else float("inf"),
        "floor_chamfer_x100": float(np.mean([r["floor"] for r in rows])),
        "floor_hausdorff_x100": float(np.mean([r["floor_hausdorff"] for r in rows])),
        "retrieval_chamfer_x100": float(np.mean(retrieval)),
        "recon_minus_retrieval_x100": float(np.mean(diff)) if diff.size else float("nan"),
        "recon_better_than_retrieval_fraction": float(np.mean(diff < 0)) if diff.size else 0.0,
        "recon_empty_meshes": int((~ok).sum()),
        "recon_surface_points": n_points,
        "recon_shapes": len(rows),
        "per_shape": rows,
    }


def latent_metrics(editor, cfg: DictConfig, ids: list[str], seed: int = 0) -> dict:
    """Noise re-projection (protocol 1a) and editability (1c) on held-out shapes."""
    ev = cfg.evaluation
    out = noise_reprojection(
        editor, ids, int(ev.n_noise_trials), noise=float(ev.get("noise_amplitude", 0.03)), seed=seed
    )
    out.update(
        editability(
            editor,
            ids,
            int(ev.n_edit_trials),
            shift=float(ev.uniqueness_shift),
            surface_distance=float(ev.surface_follow_distance),
            edit_offset=float(ev.edit_offset),
            seed=seed,
        )
    )
    return out


def style_spread_metrics(styles: np.ndarray) -> dict:
    """The encoded styles `(M, S)` of M >= 2 shapes -> `style_spread` (`lightning_modules.losses.style_spread`,
    the same figure training logs) and `style_norm`, the mean ||s||."""
    styles_t = torch.as_tensor(np.asarray(styles, dtype=np.float64))
    return {"style_spread": float(style_spread(styles_t)), "style_norm": float(vector_penalty(styles_t))}


def handle_metrics(editor, cfg: DictConfig, run_dir: Path, collection, ids: list[str], geometry=None) -> dict:
    """Do the handles follow the geometry (experiments/protocols/handle_geometry.py): the canonical handles
    of every shape and the encoded handles of the held-out shapes against the shapes' half extents, and
    the handle encoder's response to translated and stretched exact SDFs."""
    ev = cfg.evaluation
    handles_file = stage_file(run_dir, "handles", "handles.npz")
    out: dict = {}
    if handles_file.is_file():
        with np.load(handles_file) as z:
            canonical, shape_ids = z["handles"], [str(i) for i in z["shape_ids"]]
        out.update(collection_extent_metrics("canonical_extent", canonical, collection, shape_ids))
    if len(ids) >= 3:
        latents = editor.encode_many(ids)
        encoded = np.stack([lat.handles.numpy() for lat in latents])
        out.update(collection_extent_metrics("encoded_extent", encoded, collection, ids))
        out.update(style_spread_metrics(np.stack([lat.style.numpy() for lat in latents])))
    n = int(ev.encoder_response_shapes)
    if n > 0:
        geometry = geometry or geometry_loader(cfg)
        out.update(
            handle_encoder_response(
                editor, lambda i: geometry(i).signed_distance, ids[:n], mesh_resolution=int(ev.mesh_resolution)
            )
        )
    return out


def uniqueness_metrics(editor, collection, cfg: DictConfig, seed: int = 0) -> dict:
    """Protocol 1b on the whole collection (or `uniqueness_pool` shapes of it)."""
    ev = cfg.evaluation
    if int(ev.uniqueness_group) <= 0 or len(collection.shape_ids) < 2:
        return {}
    return uniqueness_editability(
        editor,
        list(collection.shape_ids),
        int(ev.uniqueness_group),
        n_shifts=int(ev.uniqueness_shifts),
        shift=float(ev.uniqueness_shift),
        seed=seed,
        pool=ev.uniqueness_pool,
        paired_draws=bool(ev.uniqueness_paired_draws),
    )


def cov_mmd_metrics(editor, collection, cfg: DictConfig, seed: int = 0, geometry=None) -> dict:
    """Protocol 2 (COV/MMD of variations, with the no-edit and ground-truth baselines on the same split)."""
    ev = cfg.evaluation
    ids = list(collection.shape_ids)
    n_a = min(int(ev.cov_a), len(ids) - 1)
    if n_a <= 0:
        return {}
    return cov_mmd_protocol(
        editor,
        ids,
        surface_sampler(cfg, geometry),
        n_a=n_a,
        n_variations=int(ev.cov_variations),
        n_b=ev.cov_b,
        n_points=int(ev.cov_points),
        rounds=int(ev.cov_rounds),
        mesh_resolution=int(ev.cov_mesh_resolution),
        mesh_level=float(ev.mesh_level),
        rescale_points=int(ev.cov_rescale_points),
        rescale_pairs=int(ev.cov_rescale_pairs),
        seed=seed,
    )


def segmentation_metrics(editor, collection, cfg: DictConfig, ids: list[str], seed: int = 0) -> dict:
    """Protocol 3: handle-perturbation segmentation (Appendix B) into the paper's part count per class
    (airplane 3 with engines merged, chair 4, table 2), Hungarian-mapped accuracy and BAE-Net mean IoU."""
    if not collection.label_names:
        return {}
    ev = cfg.evaluation
    return segmentation_protocol(
        editor,
        collection,
        ids,
        n_shapes=int(ev.segmentation_shapes),
        n_shifts=int(ev.segmentation_shifts),
        n_points=int(ev.segmentation_points),
        engine_to=str(ev.segmentation_engine_to),
        seed=seed,
    )


def ablation_metrics(editor, cfg: DictConfig, ids: list[str], seed: int = 0, geometry=None) -> dict:
    """The ablation measures (experiments/protocols/ablation_measures.py) on held-out shapes."""
    ev = cfg.evaluation
    if int(ev.ablation_shapes) <= 0:
        return {}
    geometry = geometry or geometry_loader(cfg)
    return ablation_measures(
        editor,
        ids,
        int(ev.ablation_shapes),
        step=float(ev.ablation_step),
        directions=int(ev.ablation_directions),
        seed=seed,
        topology_shapes=int(ev.ablation_topology_shapes),
        topology_steps=int(ev.ablation_topology_steps),
        swap_shapes=None if ev.ablation_swap_shapes is None else int(ev.ablation_swap_shapes),
        signed_distance_of=lambda shape_id: geometry(shape_id).signed_distance,
        style_shapes=None if ev.ablation_style_shapes is None else int(ev.ablation_style_shapes),
    )


def save_ground_truth_meshes(cfg: DictConfig, ids: list[str], out_dir: Path, resolution: int = 96) -> None:
    """`gt_<id>.ply` of the source surfaces (marching cubes of the exact SDF) beside the reconstructions."""
    source = resolve_source(OmegaConf.to_object(cfg.data))
    items = {item.shape_id: item for item in source.items}
    for shape_id in ids:
        if shape_id not in items:
            continue
        geometry = load_geometry(items[shape_id], source.settings)
        mesh = extract_mesh(
            lambda p, g=geometry: np.asarray(g.signed_distance(p), dtype=np.float32), resolution=resolution
        )
        atomic_export_mesh(mesh, out_dir / f"gt_{shape_id}.ply")


def near_surface_motion(
    before, after, handle_start: np.ndarray, handle_moved: float, fraction: float = 0.01
) -> tuple[float, float]:
    """How far the surface next to a moved handle followed it: (motion ratio, mean distance of that surface).

    The `fraction` of 20,000 before-surface samples closest to the handle's start stand for "the surface
    next to the handle" (a fixed radius finds nothing when a blobby reconstruction sits far from its
    handle); each one's motion is its distance to the nearest of 40,000 after-surface samples. Returns
    (mean motion / handle_moved, mean distance of those samples from the handle); NaNs when a mesh is
    empty or the handle did not move.
    """
    from scipy.spatial import cKDTree

    if len(before.faces) == 0 or len(after.faces) == 0 or handle_moved <= 0:
        return float("nan"), float("nan")
    pts_before, _, _ = sample_mesh_surface(before, 20000, seed=5)
    pts_after, _, _ = sample_mesh_surface(after, 40000, seed=6)
    to_handle = np.linalg.norm(pts_before - np.asarray(handle_start, dtype=np.float64), axis=1)
    nearest = np.argsort(to_handle)[: max(1, int(round(fraction * len(pts_before))))]
    dist, _ = cKDTree(pts_after).query(pts_before[nearest])
    return float(dist.mean() / handle_moved), float(to_handle[nearest].mean())


def support_motion(
    before, after, handle_start: np.ndarray, direction: np.ndarray, handle_moved: float, radius: float = 0.2
) -> float:
    """How far the surface reaches further along a handle's move (an extension, e.g. a longer wing):
    among 20,000 surface samples of each mesh, those within `radius` of the line through the handle's
    start along `direction` (unit), the largest projection on `direction`; returns (after - before) /
    handle_moved (1: the surface's extreme moved with the handle). NaN when a mesh is empty, the handle
    did not move or no sample lies near the line. :func:`near_surface_motion` measures the motion normal to
    the surface instead, which an extension along the surface hardly shows."""
    if len(before.faces) == 0 or len(after.faces) == 0 or handle_moved <= 0:
        return float("nan")
    d = np.asarray(direction, dtype=np.float64)
    d = d / max(float(np.linalg.norm(d)), 1e-12)
    start = np.asarray(handle_start, dtype=np.float64)
    reach = []
    for mesh, seed in ((before, 5), (after, 6)):
        pts, _, _ = sample_mesh_surface(mesh, 20000, seed=seed)
        rel = pts - start
        along = rel @ d
        off_line = np.linalg.norm(rel - along[:, None] * d, axis=1)
        near = off_line < radius
        if not near.any():
            return float("nan")
        reach.append(float(along[near].max()))
    return (reach[1] - reach[0]) / handle_moved


def demo_edit(editor, cfg: DictConfig, shape_id: str, out_dir: Path) -> dict:
    """The full edit (`ShapeEditor.outward_edit`: the outermost handle, a wing tip on airplanes, 0.2 outward)
    on one shape, written as meshes and a before/after render; how far its mirror and the surface next to it moved."""
    ev = cfg.evaluation
    latent = editor.encode(shape_id)
    handles = latent.handles.detach().cpu().numpy().astype(np.float64)
    t0 = time.perf_counter()
    outward = editor.outward_edit(latent, offset=float(ev.edit_offset))
    edit_seconds = time.perf_counter() - t0
    result, idx, mirror = outward.result, outward.handle, outward.mirror
    direction = np.sign(np.asarray(outward.target) - handles[idx])
    new = result.latent.handles.detach().cpu().numpy().astype(np.float64)
    moved = float(np.dot(new[idx] - handles[idx], direction))
    mirror_moved = float(np.dot(new[mirror] - handles[mirror], -direction))
    res = int(ev.mesh_resolution)
    before = editor.decode_mesh(latent, resolution=res, level=float(ev.mesh_level))
    after = editor.decode_mesh(result.latent, resolution=res, level=float(ev.mesh_level))
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = {"edit_before": out_dir / "edit_before.ply", "edit_after": out_dir / "edit_after.ply"}
    atomic_export_mesh(before, paths["edit_before"])
    atomic_export_mesh(after, paths["edit_after"])
    atomic_write_json(
        out_dir / "edit_trajectory.json",
        {
            "shape": shape_id,
            "handle": idx,
            "target": outward.target,
            "mirror_handle": mirror,
            "trajectory": result.trajectory,
        },
    )
    if len(before.faces) and len(after.faces):
        # One view for both, so the edit shows as a change of size, not a rescaled picture.
        extent = 1.05 * float(
            max(np.linalg.norm(np.concatenate([before.vertices, after.vertices, handles, new]), axis=1).max(), 1e-6)
        )
        save_png(
            np.concatenate(
                [render_mesh(before, handles, extent=extent), render_mesh(after, new, extent=extent)], axis=1
            ),
            out_dir / "edit.png",
        )
    surface_ratio, surface_distance = near_surface_motion(
        before, after, handles[idx], float(np.linalg.norm(new[idx] - handles[idx]))
    )
    extension = support_motion(before, after, handles[idx], direction, moved)
    return {
        "edit_shape": shape_id,
        "edit_handle": idx,
        "edit_rounds": result.rounds,
        "edit_seconds": edit_seconds,
        "edit_handle_moved": moved,
        "edit_mirror_handle": mirror,
        "edit_mirror_moved": mirror_moved,
        "edit_mirror_ratio": mirror_moved / moved if abs(moved) > 1e-9 else float("nan"),
        "edit_kept": outward.kept,
        "edit_reencoded_mirror_ratio": outward.mirror_ratio,
        "edit_surface_motion_ratio": surface_ratio,
        "edit_surface_distance": surface_distance,
        "edit_surface_extension_ratio": extension,
        "edit_before_mesh": str(paths["edit_before"]),
        "edit_after_mesh": str(paths["edit_after"]),
    }


def demo_transfer(editor, cfg: DictConfig, a: str, b: str, out_dir: Path) -> dict:
    """Style transfer both ways between two held-out shapes, written as meshes."""
    ev = cfg.evaluation
    ab, ba = editor.transfer_style(a, b)
    paths = {}
    for name, latent in (("transfer_handles_a_style_b", ab), ("transfer_handles_b_style_a", ba)):
        mesh = editor.decode_mesh(latent, resolution=int(ev.mesh_resolution), level=float(ev.mesh_level))
        paths[name] = out_dir / f"{name}.ply"
        atomic_export_mesh(mesh, paths[name])
    return {"transfer_a": a, "transfer_b": b, **{k: str(v) for k, v in paths.items()}}


@dataclass
class EvaluationContext:
    """What every evaluation protocol reads: the editor on the trained run, its collection and config, the
    run and output folders, the seeded splits (held: the first `evaluation.n_shapes` held-out shapes) and the
    seed."""

    editor: Any
    collection: Any
    cfg: DictConfig
    run_dir: Path
    out_dir: Path
    train_ids: list[str]
    held_out: list[str]
    held: list[str]
    seed: int
    geometry: Any  # `geometry_loader(cfg)`: each shape's exact geometry loaded once for every protocol


@dataclass(frozen=True)
class Protocol:
    """One entry of the evaluation registry.

    name: its key in `evaluation_timings`; run: EvaluationContext -> flat metrics; params: metrics keys of its
    parameter blocks -> their names under `protocols` in metrics.json; details: its per-shape / per-row
    lists (kept in evaluate/metrics.json and evaluate/details.json, not in the flat summary); when: whether
    it runs for a context (default: always).
    """

    name: str
    run: Callable[[EvaluationContext], dict]
    params: dict[str, str] = field(default_factory=dict)
    details: tuple[str, ...] = ()
    when: Callable[[EvaluationContext], bool] = lambda ctx: True


#: The evaluation protocols in the order they run: a new protocol is a module in experiments/protocols/
#: with a function of an EvaluationContext (its sizes as `evaluation.*` fields) and one entry here.
PROTOCOLS: tuple[Protocol, ...] = (
    Protocol(
        "reconstruction",
        lambda c: reconstruction_metrics(
            c.editor, c.collection, c.cfg, c.held, c.train_ids, mesh_dir=c.out_dir / "meshes", geometry=c.geometry
        ),
        details=("per_shape",),
    ),
    Protocol(
        "latent",
        lambda c: latent_metrics(c.editor, c.cfg, c.held, seed=c.seed),
        params={"noise_params": "noise_reprojection", "editability_params": "editability"},
        details=("noise_left_values", "editability_rows", "edit_draws"),
    ),
    Protocol(
        "handles",
        lambda c: handle_metrics(c.editor, c.cfg, c.run_dir, c.collection, c.held, geometry=c.geometry),
        params={"encoder_response_params": "handle_encoder_response"},
    ),
    Protocol(
        "uniqueness",
        lambda c: uniqueness_metrics(c.editor, c.collection, c.cfg, seed=c.seed),
        params={"uniqueness_params": "uniqueness_editability"},
        details=("uniqueness_rows",),
    ),
    Protocol(
        "cov_mmd",
        lambda c: cov_mmd_metrics(c.editor, c.collection, c.cfg, seed=c.seed, geometry=c.geometry),
        params={"cov_params": "cov_mmd"},
        details=("cov_rescale_pairs_x100",),
    ),
    Protocol(
        "segmentation",
        lambda c: segmentation_metrics(c.editor, c.collection, c.cfg, c.held_out, seed=c.seed),
        params={"segmentation_params": "segmentation"},
        details=("segmentation_per_shape",),
    ),
    Protocol(
        "ablation_measures",
        lambda c: ablation_metrics(c.editor, c.cfg, c.held_out, seed=c.seed, geometry=c.geometry),
        params={"ablation_params": "ablation_measures"},
        details=("abl_handle_sensitivity_per_handle", "topology_draws", "locality_draws", "swap_draws", "style_draws"),
    ),
    Protocol("demo_edit", lambda c: demo_edit(c.editor, c.cfg, c.held[0], c.out_dir)),
    Protocol(
        "demo_transfer",
        lambda c: demo_transfer(c.editor, c.cfg, c.held[0], c.held[1], c.out_dir),
        when=lambda c: len(c.held) > 1,
    ),
)
#: Per-shape / per-row lists: kept in evaluate/metrics.json and evaluate/details.json, not in the flat summary.
DETAIL_KEYS = tuple(key for protocol in PROTOCOLS for key in protocol.details)
#: Each protocol's parameter block (moved under `protocols` in metrics.json).
PARAM_KEYS = {key: name for protocol in PROTOCOLS for key, name in protocol.params.items()}


def evaluate_run(run_dir: Path, cfg: DictConfig) -> dict[str, Any]:
    """Every evaluation of a trained run; writes `<run>/evaluate/metrics.json` (+ details.json) and
    `<run>/metrics.json`; returns the flat metrics (no per-shape rows)."""
    run_dir = Path(run_dir)
    out_dir = run_dir / "evaluate"
    # The trainer's accelerator decides where the evaluation's decoder and encoders run ("auto": CUDA when
    # available), so `trainer.accelerator=gpu` moves every protocol, not only the fits.
    device = resolve_device(OmegaConf.select(cfg, "trainer.accelerator", default="auto"))
    out_dir.mkdir(parents=True, exist_ok=True)
    editor = ShapeEditor.from_run(run_dir, device=device)
    collection = editor.collection
    train_ids, val_ids, test_ids = _splits(cfg, collection)
    held_out = test_ids or val_ids
    held = held_out[: int(cfg.evaluation.n_shapes)]
    ctx = EvaluationContext(
        editor=editor,
        collection=collection,
        cfg=cfg,
        run_dir=run_dir,
        out_dir=out_dir,
        train_ids=train_ids,
        held_out=held_out,
        held=held,
        seed=int(cfg.seed),
        geometry=geometry_loader(cfg),
    )
    t0 = time.perf_counter()
    metrics: dict[str, Any] = {}
    timings: dict[str, float] = {}
    for protocol in PROTOCOLS:
        if not protocol.when(ctx):
            continue
        t = time.perf_counter()
        metrics.update(protocol.run(ctx))
        timings[protocol.name] = time.perf_counter() - t
    n_saved = min(int(cfg.evaluation.saved_reconstructions), len(held))
    if n_saved:
        t = time.perf_counter()
        try:
            save_ground_truth_meshes(cfg, held[:n_saved], out_dir / "meshes")
        except (ValueError, FileNotFoundError, OSError) as exc:  # renders are a convenience, never fatal
            print(f"evaluate: ground-truth meshes not written: {exc}")
        timings["ground_truth_meshes"] = time.perf_counter() - t
    metrics["evaluation_seconds"] = time.perf_counter() - t0
    metrics["evaluation_device"] = str(editor.device)
    metrics["environment"] = environment()
    metrics["evaluation_timings"] = timings
    metrics["evaluation_config"] = OmegaConf.to_container(cfg.evaluation, resolve=True)
    metrics["protocols"] = {name: metrics.pop(key) for key, name in PARAM_KEYS.items() if key in metrics}
    metrics["ablation"] = str(cfg.ablation)
    atomic_write_json(out_dir / "metrics.json", metrics)
    atomic_write_json(out_dir / "details.json", {k: metrics[k] for k in DETAIL_KEYS if k in metrics})
    flat = {k: v for k, v in metrics.items() if k not in DETAIL_KEYS}
    atomic_write_json(run_dir / "metrics.json", flat)
    _log_to_wandb(run_dir, cfg, metrics)
    return flat


def wandb_group(cfg: DictConfig) -> str:
    """The wandb group of a run's stages: `logger.group` when set (sweeps), else the run name."""
    return str(OmegaConf.select(cfg, "logger.group", default=None) or cfg.name)


def _table(wandb, rows: list[dict]):
    columns = list(rows[0].keys())
    return wandb.Table(columns=columns, data=[[r.get(c) for c in columns] for r in rows])


def _collection_name(cfg: DictConfig) -> str:
    return cfg.data.family if cfg.data.source == "procedural" else Path(str(cfg.data.root)).name


def metrics_table_row(cfg: DictConfig, metrics: dict) -> dict:
    """The run's row of the `eval/metrics` wandb table: who it is (run, group, ablation, preset, collection),
    then every scalar metric by name. A dashboard concatenates these one-row tables of the runs it shows,
    so runs and ablations compare in one table."""
    row: dict[str, Any] = {
        "run": str(cfg.name),
        "group": wandb_group(cfg),
        "ablation": str(cfg.ablation),
        "preset": str(cfg.preset),
        "collection": _collection_name(cfg),
    }
    row.update(
        {k: float(v) for k, v in sorted(metrics.items()) if isinstance(v, (int, float)) and not isinstance(v, bool)}
    )
    return row


def _log_to_wandb(run_dir: Path, cfg: DictConfig, metrics: dict) -> None:
    if cfg.logger.mode == "disabled":
        return
    import wandb

    collection = _collection_name(cfg)
    run = wandb.init(
        project=cfg.logger.project,
        entity=cfg.logger.entity,
        group=wandb_group(cfg),
        job_type="evaluate",
        name=f"{cfg.name}-evaluate",
        dir=str(run_dir),
        mode=cfg.logger.mode,
        reinit="finish_previous",
        tags=[
            f"collection:{collection}",
            f"preset:{cfg.preset}",
            f"ablation:{cfg.ablation}",
            "stage:evaluate",
            *list(cfg.logger.tags),
        ],
        config={**OmegaConf.to_container(cfg, resolve=True), "protocols": metrics.get("protocols", {})},
    )
    flat = {f"eval/{k}": v for k, v in metrics.items() if isinstance(v, (int, float)) and not isinstance(v, bool)}
    run.log(flat)
    for k, v in flat.items():
        run.summary[k] = v
    run.summary["eval/protocols"] = metrics.get("protocols", {})
    run.log({"eval/metrics": _table(wandb, [metrics_table_row(cfg, metrics)])})
    tables = {
        "eval/reconstruction": metrics.get("per_shape"),
        "eval/segmentation": metrics.get("segmentation_per_shape"),
        "eval/uniqueness": metrics.get("uniqueness_rows"),
        "eval/cov_rescale_pairs": metrics.get("cov_rescale_pairs_x100"),
    }
    if "cov_percent" in metrics:
        tables["eval/cov_mmd"] = [
            {
                "generated": name,
                "cov_percent": metrics.get(f"{p}cov_percent"),
                "mmd_x100": metrics.get(f"{p}mmd_x100"),
                "mmd_x100_rescaled": metrics.get(f"{p}mmd_x100_rescaled"),
                "floor_x100": metrics.get("cov_floor_x100"),
            }
            for name, p in (("variations", ""), ("no edit (A reconstructed)", "noedit_"), ("A ground truth", "gtA_"))
        ]
    for key, rows in tables.items():
        if rows:
            run.log({key: _table(wandb, rows)})
    for name in ("edit.png",):
        path = run_dir / "evaluate" / name
        if path.is_file():
            run.log({f"eval/{path.stem}": wandb.Image(str(path))})
    run.finish()


def format_summary(metrics: dict, run_dir: Path) -> str:
    """The end-of-run summary lines."""

    def f(key: str, fmt: str = "{:.3f}") -> str:
        v = metrics.get(key)
        return fmt.format(v) if isinstance(v, (int, float)) and not math.isnan(v) else "n/a"

    lines = [
        f"run folder: {run_dir}",
        f"held-out reconstruction x100 ({metrics.get('recon_surface_points', '?')} pts, {metrics.get('recon_shapes', '?')} shapes): "
        f"Chamfer {f('recon_chamfer_x100')}, Hausdorff {f('recon_hausdorff_x100')}  | sampling floor: Chamfer "
        f"{f('floor_chamfer_x100')}, Hausdorff {f('floor_hausdorff_x100')}  | retrieval baseline Chamfer "
        f"{f('retrieval_chamfer_x100')}  | mean paired difference {f('recon_minus_retrieval_x100')}"
        + (
            f"  | {metrics['recon_empty_meshes']} empty reconstruction(s): Hausdorff inf, left out of the means"
            if metrics.get("recon_empty_meshes")
            else ""
        ),
        "through the paper's projection (decode, encode; the trained encoders only):",
        f"  toward a shape (every handle 0.3 of the way to another's): kept {f('toward_shape_kept_mean')} +- "
        f"{f('toward_shape_kept_se')} | handle noise U[-0.03, 0.03] left {f('handle_noise_left_mean')} +- "
        f"{f('handle_noise_left_se')} | SDF noise left: mean {f('noise_left_mean', '{:.1%}')}, median "
        f"{f('noise_left_median', '{:.1%}')} ({metrics.get('noise_trials', '?')} trials)",
        f"  random handle shifts: edit kept median {f('edit_kept_median')} (mean {f('edit_kept_mean')}), base re-encoding "
        f"error / shift {f('edit_base_error_median')}, paper edit lost {f('edit_lost_mean', '{:.1%}')}",
        f"  learned propagation (full 0.2 edit, gradual rounds): kept {f('full_edit_kept_median')}, mirrored handle "
        f"{f('full_edit_mirror_ratio_median')} x | asymmetric input (x > 0 half stretched): stretched tip "
        f"{f('asymmetric_stretched_tip')}, other tip {f('asymmetric_other_tip')}",
        "editor options (inference time, not learned): "
        + " | ".join(
            f"{name.replace('_', ' ')}: kept {f(f'full_edit_{name}_kept_median')}, mirrored "
            f"{f(f'full_edit_{name}_mirror_ratio_median')} x"
            for name in EDIT_OPTIONS
        ),
        f"surface follows a moved handle: {f('surface_follows_median')} x"
        + (
            " (by construction: the decoder reads the handles only through its warp)"
            if metrics.get("surface_follows_by_construction")
            else ""
        ),
    ]
    if "canonical_extent_x_correlation" in metrics or "encoder_translation_response" in metrics:
        lines.append(
            f"handles vs half extent x: canonical corr {f('canonical_extent_x_correlation')} slope "
            f"{f('canonical_extent_x_slope')}, encoded corr {f('encoded_extent_x_correlation')} slope "
            f"{f('encoded_extent_x_slope')} | encoder response: translation {f('encoder_translation_response')}, "
            f"stretch {f('encoder_stretch_response')}, per-handle warps read {f('encoder_warp_read')}"
        )
    part_fits = sorted(
        {
            k[len("canonical_extent_part_") : -len("_correlation")]
            for k in metrics
            if k.startswith("canonical_extent_part_") and k.endswith("_correlation")
        }
    )
    if part_fits:
        lines.append(
            "canonical handles vs part half extents (corr / slope): "
            + ", ".join(
                f"{fit.replace('_', ' ')} {f(f'canonical_extent_part_{fit}_correlation')} / "
                f"{f(f'canonical_extent_part_{fit}_slope')}"
                for fit in part_fits
            )
        )
    if "style_spread" in metrics:
        lines.append(
            f"style of the held-out shapes: spread {f('style_spread', '{:.4f}')} (std over shapes, mean over "
            f"entries; near 0: every shape gets the same style), mean norm {f('style_norm', '{:.4f}')}"
        )
    if "recon_refined_chamfer_x100" in metrics:
        lines.append(
            f"refined latents ({metrics.get('refine_steps')} fit steps, {f('refine_seconds_per_shape', '{:.1f}')} s "
            f"per shape): Chamfer {f('recon_refined_chamfer_x100')} (median {f('recon_refined_chamfer_x100_median')}), "
            f"mean paired difference to retrieval {f('recon_refined_minus_retrieval_x100')}"
        )
    for prefix in ("recon_iou_", "recon_refined_iou_"):
        ious = [k for k in metrics if k.startswith(prefix)]
        if ious:
            lines.append(
                ("refined " if "refined" in prefix else "")
                + "reconstruction part IoU: "
                + ", ".join(f"{k[len(prefix) :]} {f(k, '{:.2f}')}" for k in ious)
            )
    if "unique_edit_lost_mean" in metrics:
        lines.append(
            f"uniqueness vs editability ({metrics.get('uniqueness_group')} shapes per group): edit kept "
            f"most unique {f('unique_edit_kept_median')}, least unique {f('common_edit_kept_median')} (medians), gap of the "
            f"means {f('uniqueness_kept_gap', '{:+.3f}')} +- {f('uniqueness_kept_gap_se', '{:.3f}')} (s.e.); "
            f"edit lost most unique {f('unique_edit_lost_mean', '{:.1%}')}, least unique "
            f"{f('common_edit_lost_mean', '{:.1%}')}, gap {f('uniqueness_lost_gap', '{:+.3f}')} +- "
            f"{f('uniqueness_lost_gap_se', '{:.3f}')} (paper, chairs: 75% / 58%)"
        )
    if "unique_boundary_gap" in metrics:
        lines.append(
            f"collection boundary: a shift away from / toward the mean handles kept {f('unique_outward_kept_mean')} / "
            f"{f('unique_inward_kept_mean')} by the most unique shapes (paired gap {f('unique_boundary_gap', '{:+.3f}')} +- "
            f"{f('unique_boundary_gap_se', '{:.3f}')}), {f('common_outward_kept_mean')} / {f('common_inward_kept_mean')} by "
            f"the least unique ({f('common_boundary_gap', '{:+.3f}')} +- {f('common_boundary_gap_se', '{:.3f}')})"
        )
    if "cov_percent" in metrics:
        lines.append(
            f"COV/MMD (4096 pts): variations COV {f('cov_percent', '{:.1f}')}%, MMD x100 {f('mmd_x100')} "
            f"(rescaled {f('mmd_x100_rescaled')}, coef {f('cov_rescale_coefficient')}) | sampling floor {f('cov_floor_x100')}"
            f" | no edit: COV {f('noedit_cov_percent', '{:.1f}')}%, MMD {f('noedit_mmd_x100')}"
            f" | ground-truth A: COV {f('gtA_cov_percent', '{:.1f}')}%, MMD {f('gtA_mmd_x100')}"
        )
    lines += [
        f"segmentation ({metrics.get('segmentation_class', '?')}, {metrics.get('segmentation_parts', '?')} parts): "
        f"accuracy {f('segmentation_accuracy', '{:.1%}')}, mean IoU {f('segmentation_miou', '{:.3f}')}",
    ]
    if "abl_handle_sensitivity" in metrics:
        lines.append(
            f"latent probes: dSDF/step handles {f('abl_handle_sensitivity')} (CV {f('abl_handle_sensitivity_cv')}), "
            f"style {f('abl_style_sensitivity')} | edit output change {f('abl_edit_output_change', '{:.4f}')}, "
            f"shortfall {f('abl_edit_shortfall', '{:.1%}')}, change away / at the moved handles "
            f"{f('abl_edit_collateral')} | swap errors: handles {f('abl_swap_handle_error')}, "
            f"style {f('abl_swap_style_error')}, handles' share of the change {f('abl_swap_handle_share')} | "
            f"single steps: dSDF/step p95 / median {f('abl_handle_sensitivity_p95_median')}, "
            f"topology changed {f('abl_topology_changes', '{:.1%}')}, away from its handle "
            f"{f('abl_step_far_share')} | handle warps: style shift {f('abl_warp_style_shift')} of the shapes' "
            f"style distance, the style's share of the change {f('abl_warp_style_share')}"
        )
    lines += [
        f"demo edit: handle {metrics.get('edit_handle')} moved {f('edit_handle_moved')}, mirrored handle ratio "
        f"{f('edit_mirror_ratio')}, surface next to it (mean {f('edit_surface_distance')} away) moved "
        f"{f('edit_surface_motion_ratio')} x as far (normal to it), its extreme along the move {f('edit_surface_extension_ratio')} x",
        f"edited meshes: {metrics.get('edit_before_mesh')} -> {metrics.get('edit_after_mesh')}",
        f"style transfer: {metrics.get('transfer_handles_a_style_b')} , {metrics.get('transfer_handles_b_style_a')}",
        f"evaluation time: {f('evaluation_seconds', '{:.0f}')} s",
    ]
    return "\n".join(lines)
