"""Held-out reconstruction against two references, and the ground truth every evaluation protocol reads.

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

The ground truth (`geometry_loader`, `surface_sampler`) is the shapes' exact geometry from their source, not
the prepared samples, so every protocol that compares against it shares one loader per evaluation.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
from omegaconf import DictConfig, OmegaConf

from datamodules.sources import load_geometry, resolve_source
from geometry.chamfer import chamfer_distance, normalize_to_unit_sphere, unit_sphere_frame
from geometry.io import atomic_export_mesh
from geometry.meshlab import hausdorff_distance, one_sided_hausdorff
from geometry.sampling import sample_mesh_surface

RETRIEVAL_CANDIDATES = 4


def _cloud(points: np.ndarray) -> np.ndarray:
    return normalize_to_unit_sphere(np.asarray(points, dtype=np.float64))


def _chamfer_x100(a: np.ndarray, b: np.ndarray) -> float:
    return 100.0 * chamfer_distance(_cloud(a), _cloud(b))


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
