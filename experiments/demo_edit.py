"""The evaluation's demo edit and style transfer, written as meshes, and how far the surface followed the edit.

The demo edit is the full outward edit of `ShapeEditor.outward_edit` on one held-out shape: its meshes, a
before/after render and the trajectory go to `evaluate/` for the report, and its figures (how far the edited
handle, its mirror and the surface next to it moved) to `metrics.json`. The two surface measures read the
decoded meshes, not the handles: `near_surface_motion` the motion normal to the surface next to the handle,
`support_motion` an extension of the surface along the move.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
from omegaconf import DictConfig

from geometry.io import atomic_export_mesh, atomic_write_json
from geometry.render import render_mesh, save_png
from geometry.sampling import sample_mesh_surface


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
