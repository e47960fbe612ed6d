"""MeshLab filters: decimation to a face budget, Hausdorff distance, empty meshes never reach pymeshlab."""

import numpy as np
import pytest
import trimesh

from geometry import meshlab
from geometry.meshlab import decimate_mesh, has_surface, hausdorff_distance, one_sided_hausdorff


def _hemisphere() -> trimesh.Trimesh:
    """An open mesh (unit hemisphere, z >= 0) with a boundary circle at z = 0."""
    sphere = trimesh.creation.icosphere(subdivisions=5)
    keep = sphere.triangles_center[:, 2] > 0
    mesh = trimesh.Trimesh(sphere.vertices, sphere.faces[keep], process=False)
    mesh.remove_unreferenced_vertices()
    return mesh


def _boundary_vertices(mesh: trimesh.Trimesh) -> np.ndarray:
    """(B, 3) vertices on edges used by one face only."""
    edges = mesh.edges_sorted[trimesh.grouping.group_rows(mesh.edges_sorted, require_count=1)]
    return np.asarray(mesh.vertices)[np.unique(edges)]


@pytest.mark.parametrize("budget", [5000, 1000, 300])
def test_decimated_sphere_keeps_its_shape_within_the_budget(budget):
    sphere = trimesh.creation.icosphere(subdivisions=5)  # 20480 faces, radius 1
    small = decimate_mesh(sphere, budget)
    assert len(small.faces) <= budget and len(small.faces) > budget // 2
    dist = hausdorff_distance(small, sphere, n_samples=20000, seed=0)
    assert not dist.empty
    # A triangle fan of N faces on the unit sphere sits at most ~1/N of the radius off it.
    assert dist.distance < 0.05 * (1000 / budget) ** 0.5, dist
    # Vertices stay on the sphere (quadric placement keeps them close to the original surface).
    radii = np.linalg.norm(small.vertices, axis=1)
    assert np.abs(radii - 1).max() < 0.02


def test_decimation_keeps_the_boundary_of_an_open_mesh():
    half = _hemisphere()
    small = decimate_mesh(half, 1000)
    assert len(small.faces) <= 1000
    boundary, original = _boundary_vertices(small), _boundary_vertices(half)
    assert len(boundary) > 50
    # Every boundary vertex left is one of the original boundary's vertices: the rim was not collapsed.
    gaps = np.linalg.norm(boundary[:, None] - original[None], axis=-1).min(axis=1)
    assert gaps.max() < 1e-9
    assert hausdorff_distance(small, half, n_samples=20000).distance < 0.03


def test_budget_below_what_the_boundary_needs_still_holds():
    half = _hemisphere()  # its boundary alone keeps ~190 faces when it is preserved
    small = decimate_mesh(half, 60)
    assert 0 < len(small.faces) <= 60


def test_decimation_leaves_small_and_empty_meshes_alone_and_keeps_colours():
    box = trimesh.creation.box()
    assert decimate_mesh(box, 100) is box
    empty = trimesh.Trimesh(np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int64))
    assert decimate_mesh(empty, 10) is empty
    sphere = trimesh.creation.icosphere(subdivisions=4)
    sphere.visual.vertex_colors = np.tile(np.array([200, 30, 40, 255], np.uint8), (len(sphere.vertices), 1))
    small = decimate_mesh(sphere, 500)
    assert small.visual.kind == "vertex"
    assert np.all(np.asarray(small.visual.vertex_colors)[:, :3] == [200, 30, 40])
    with pytest.raises(ValueError, match="max_faces"):
        decimate_mesh(sphere, 0)


def test_hausdorff_of_two_concentric_spheres_is_their_gap():
    inner = trimesh.creation.icosphere(subdivisions=5, radius=1.0)
    outer_points = trimesh.creation.icosphere(subdivisions=5, radius=1.2).vertices
    dist = hausdorff_distance(inner, outer_points, n_samples=5000, seed=1)
    assert dist.reference_to_mesh == pytest.approx(0.2, abs=2e-3)  # points to the inner surface: exact
    assert dist.mesh_to_reference == pytest.approx(0.2, abs=2e-2)  # to the nearest outer point: spacing
    assert dist.distance == max(dist.mesh_to_reference, dist.reference_to_mesh)
    assert dist.reference_to_mesh_mean == pytest.approx(0.2, abs=2e-3)


def test_hausdorff_sees_a_missing_part_that_chamfer_averages_away():
    """A mesh missing a small far part: the mean distance barely moves, the Hausdorff distance jumps."""
    body = trimesh.creation.box(extents=(1.0, 1.0, 1.0))
    spike = trimesh.creation.box(extents=(0.1, 0.1, 0.1))
    spike.apply_translation([1.5, 0, 0])
    whole = trimesh.util.concatenate([body, spike])
    reference = np.asarray(trimesh.sample.sample_surface(whole, 20000, seed=0)[0])
    dist = hausdorff_distance(body, reference, n_samples=5000)
    assert dist.reference_to_mesh == pytest.approx(1.05, abs=0.01)  # the spike's far face, x = 1.55, to x = 0.5
    assert dist.reference_to_mesh_mean < 0.05


def test_same_seed_same_distance():
    a = trimesh.creation.icosphere(subdivisions=3)
    b = trimesh.creation.box()
    assert hausdorff_distance(a, b, 3000, seed=4) == hausdorff_distance(a, b, 3000, seed=4)


def test_empty_reconstruction_is_a_result_not_a_crash(monkeypatch):
    """pymeshlab ends the process on an empty mesh: the guard answers before any MeshSet exists."""

    def no_meshlab(*args, **kwargs):
        raise AssertionError("pymeshlab was called with an empty mesh")

    monkeypatch.setattr(meshlab.pymeshlab, "MeshSet", no_meshlab)
    reference = np.random.default_rng(0).normal(size=(100, 3))
    for empty in (
        trimesh.Trimesh(np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int64)),
        trimesh.Trimesh(np.zeros((3, 3)), np.array([[0, 1, 2]])),  # one face of zero area
        trimesh.Trimesh(np.eye(3), np.zeros((0, 3), dtype=np.int64)),
    ):  # vertices only
        assert not has_surface(empty)
        result = hausdorff_distance(empty, reference)
        assert result.empty and result.distance == result.mesh_to_reference == result.reference_to_mesh == float("inf")
        assert np.isnan(result.mesh_to_reference_mean) and np.isnan(result.reference_to_mesh_mean)
        assert decimate_mesh(empty, 1) is empty
    with pytest.raises(ValueError, match="no surface"):
        one_sided_hausdorff(reference, trimesh.Trimesh(np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int64)))
    with pytest.raises(ValueError, match="points"):
        one_sided_hausdorff(np.zeros((0, 3)), reference)
    with pytest.raises(ValueError, match="reference"):
        hausdorff_distance(trimesh.creation.box(), np.zeros((0, 3)))
