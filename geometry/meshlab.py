"""MeshLab filters (pymeshlab) as pure functions on `trimesh.Trimesh` meshes and point arrays.

- `decimate_mesh`: quadric edge collapse to a face budget, boundaries kept, for the copies of exported
  meshes that go to wandb and to the browser editor (the files on disk keep every face).
- `hausdorff_distance`: MeshLab's Hausdorff sampling filter in both directions between a reconstruction
  and a reference surface, for the evaluation beside Chamfer.

pymeshlab ends the whole process (a native crash, no Python exception) when a filter is handed a mesh
without vertices or faces. Every function here checks its input first, so an empty mesh is an answer
(returned as is, or a distance of inf with `empty=True`), never a call into MeshLab.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pymeshlab
import trimesh

from geometry.sampling import sample_mesh_surface

__all__ = ["HausdorffDistance", "decimate_mesh", "has_surface", "hausdorff_distance", "one_sided_hausdorff"]


def has_surface(mesh: trimesh.Trimesh) -> bool:
    """True when the mesh has at least one face of non-zero area (what MeshLab's filters can work on)."""
    if len(mesh.vertices) == 0 or len(mesh.faces) == 0:
        return False
    return bool(np.isfinite(np.asarray(mesh.vertices)).all() and float(mesh.area) > 0.0)


def _meshlab_mesh(vertices: np.ndarray, faces: np.ndarray | None = None, colours: np.ndarray | None = None):
    """A pymeshlab.Mesh from (V, 3) vertices, optional (F, 3) faces and (V, 4) RGBA colours in [0, 1]."""
    kwargs = {"vertex_matrix": np.ascontiguousarray(vertices, dtype=np.float64)}
    if faces is not None:
        kwargs["face_matrix"] = np.ascontiguousarray(faces, dtype=np.int32)
    if colours is not None:
        kwargs["v_color_matrix"] = np.ascontiguousarray(colours, dtype=np.float64)
    return pymeshlab.Mesh(**kwargs)


def _vertex_colours(mesh: trimesh.Trimesh) -> np.ndarray | None:
    """(V, 4) RGBA in [0, 1] when the mesh carries per-vertex colours, else None."""
    if getattr(mesh.visual, "kind", None) != "vertex":
        return None
    colours = np.asarray(mesh.visual.vertex_colors)
    if colours.shape != (len(mesh.vertices), 4):
        return None
    return colours.astype(np.float64) / 255.0


def _collapse(mesh: trimesh.Trimesh, target: int, preserve_boundary: bool) -> trimesh.Trimesh:
    colours = _vertex_colours(mesh)
    meshes = pymeshlab.MeshSet()
    meshes.add_mesh(_meshlab_mesh(mesh.vertices, mesh.faces, colours))
    meshes.meshing_decimation_quadric_edge_collapse(
        targetfacenum=int(target),
        preserveboundary=bool(preserve_boundary),
        boundaryweight=1.0,
        preservenormal=True,
        optimalplacement=True,
        autoclean=True,
    )
    out = meshes.current_mesh()
    result = trimesh.Trimesh(out.vertex_matrix(), out.face_matrix(), process=False)
    if colours is not None:
        rgba = np.clip(np.rint(out.vertex_color_matrix() * 255.0), 0, 255).astype(np.uint8)
        result.visual.vertex_colors = rgba
    return result


def decimate_mesh(mesh: trimesh.Trimesh, max_faces: int, preserve_boundary: bool = True) -> trimesh.Trimesh:
    """The mesh with at most `max_faces` faces, by MeshLab's quadric edge collapse.

    mesh: (V, 3) vertices, (F, 3) faces, optional per-vertex colours (kept through the collapse).
    A mesh within the budget, or without a surface, comes back unchanged (the same object). Boundary
    edges are kept where the budget allows; when it does not (an open mesh whose boundary alone needs more
    faces than the budget), the collapse runs again without that constraint, so the budget always holds.
    Returns a new trimesh.Trimesh (vertex normals recomputed by trimesh on demand).
    """
    if isinstance(max_faces, bool) or int(max_faces) != max_faces or int(max_faces) < 1:
        raise ValueError(f"max_faces must be a positive integer, got {max_faces!r}")
    if len(mesh.faces) <= int(max_faces) or not has_surface(mesh):
        return mesh
    result = _collapse(mesh, int(max_faces), preserve_boundary)
    if len(result.faces) > int(max_faces) and preserve_boundary:
        result = _collapse(mesh, int(max_faces), preserve_boundary=False)
    if len(result.faces) > int(max_faces):  # MeshLab stops short of a target it cannot reach in one pass
        result = _collapse(result, int(max_faces), preserve_boundary=False)
    if len(result.faces) > int(max_faces):
        raise RuntimeError(f"quadric edge collapse left {len(result.faces)} faces, above the budget of {max_faces}")
    return result


def _points(points: np.ndarray, name: str) -> np.ndarray:
    array = np.asarray(points, dtype=np.float64)
    if array.ndim != 2 or array.shape[1] != 3 or len(array) == 0:
        raise ValueError(f"{name} must have shape (N, 3) with N > 0, got {array.shape}")
    if not np.isfinite(array).all():
        raise ValueError(f"{name} contains NaN or inf coordinates")
    return array


def one_sided_hausdorff(points: np.ndarray, target: trimesh.Trimesh | np.ndarray) -> tuple[float, float]:
    """(max, mean) over `points` (N, 3) of the distance to `target`: a mesh (distance to its surface) or
    points (M, 3) (distance to the nearest one), by MeshLab's Hausdorff filter with every point sampled.

    Raises ValueError for empty or non-finite input (neither reaches pymeshlab).
    """
    query = _points(points, "points")
    if isinstance(target, trimesh.Trimesh):
        if not has_surface(target):
            raise ValueError("target mesh has no surface (no faces of non-zero area)")
        target_mesh = _meshlab_mesh(target.vertices, target.faces)
        extent = np.ptp(np.vstack([query, np.asarray(target.vertices)]), axis=0)
    else:
        cloud = _points(target, "target points")
        target_mesh = _meshlab_mesh(cloud)
        extent = np.ptp(np.vstack([query, cloud]), axis=0)
    meshes = pymeshlab.MeshSet()
    meshes.add_mesh(_meshlab_mesh(query))
    meshes.add_mesh(target_mesh)
    # Samples farther than maxdist are dropped by the filter: allow the whole joint bounding box.
    reach = 2.0 * float(np.linalg.norm(extent)) + 1.0
    result = meshes.get_hausdorff_distance(
        sampledmesh=0,
        targetmesh=1,
        samplevert=True,
        sampleedge=False,
        sampleface=False,
        samplenum=len(query),
        maxdist=pymeshlab.PureValue(reach),
    )
    if int(result["n_samples"]) != len(query):
        raise RuntimeError(f"Hausdorff filter measured {result['n_samples']} of {len(query)} points")
    return float(result["max"]), float(result["mean"])


@dataclass(frozen=True)
class HausdorffDistance:
    """Symmetric Hausdorff distance between a mesh and a reference surface, in the input's units.

    distance: max of the two one-sided maxima (inf when the mesh has no surface).
    mesh_to_reference / reference_to_mesh: the one-sided maxima; *_mean: the one-sided means.
    empty: the mesh had no surface, so there was nothing to measure (distances inf, means NaN).
    """

    distance: float
    mesh_to_reference: float
    reference_to_mesh: float
    mesh_to_reference_mean: float
    reference_to_mesh_mean: float
    empty: bool

    @classmethod
    def of_empty_mesh(cls) -> HausdorffDistance:
        inf, nan = float("inf"), float("nan")
        return cls(inf, inf, inf, nan, nan, True)


def hausdorff_distance(
    mesh: trimesh.Trimesh, reference: trimesh.Trimesh | np.ndarray, n_samples: int = 30000, seed: int = 0
) -> HausdorffDistance:
    """Symmetric Hausdorff distance of `mesh` to `reference` (a mesh or surface points (M, 3)).

    mesh -> reference: `n_samples` points sampled on the mesh (seeded, area-weighted) against the reference
    surface (or, for points, the nearest reference point: overestimates by at most the reference's spacing).
    reference -> mesh: the reference's points (a mesh: `n_samples` points sampled on it) against the mesh's
    surface (exact point-to-triangle distances). A mesh without a surface returns
    `HausdorffDistance.of_empty_mesh()` without calling MeshLab.
    """
    if isinstance(n_samples, bool) or int(n_samples) != n_samples or int(n_samples) < 1:
        raise ValueError(f"n_samples must be a positive integer, got {n_samples!r}")
    if isinstance(reference, trimesh.Trimesh):
        if not has_surface(reference):
            raise ValueError("reference mesh has no surface (no faces of non-zero area)")
        reference_points = sample_mesh_surface(reference, int(n_samples), seed=int(seed) + 1)[0]
    else:
        reference_points = _points(reference, "reference points")
    if not has_surface(mesh):
        return HausdorffDistance.of_empty_mesh()
    mesh_points = sample_mesh_surface(mesh, int(n_samples), seed=int(seed))[0]
    forward, forward_mean = one_sided_hausdorff(mesh_points, reference)
    backward, backward_mean = one_sided_hausdorff(reference_points, mesh)
    return HausdorffDistance(max(forward, backward), forward, backward, forward_mean, backward_mean, False)
