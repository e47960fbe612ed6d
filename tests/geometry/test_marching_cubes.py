"""extract_mesh against analytic truth and dense-vs-hierarchical agreement."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
import trimesh
from scipy.spatial import cKDTree

from geometry.marching_cubes import coarse_stride, extract_mesh
from geometry.primitives import box_sdf, rotation_about

BOUND = 1.1


def voxel(resolution: int) -> float:
    return 2 * BOUND / (resolution - 1)


def sphere(center=(0.0, 0.0, 0.0), radius=0.8):
    c = np.asarray(center, dtype=np.float32)
    return lambda p: np.linalg.norm(p - c, axis=1) - radius


def box(center=(0.0, 0.0, 0.0), half=(0.5, 0.5, 0.5), rotation: np.ndarray | None = None):
    return lambda p: box_sdf(p, center, half, rotation=rotation)


def hausdorff(a: trimesh.Trimesh, b: trimesh.Trimesh) -> float:
    da, _ = cKDTree(b.vertices).query(a.vertices)
    db, _ = cKDTree(a.vertices).query(b.vertices)
    return float(max(da.max(), db.max()))


@pytest.mark.parametrize("method", ["dense", "hierarchical"])
def test_sphere_area_and_volume_match_analytic(method: str) -> None:
    r = 0.8
    mesh = extract_mesh(sphere((0.03, -0.02, 0.01), r), resolution=128, method=method)
    assert abs(mesh.area - 4 * math.pi * r**2) / (4 * math.pi * r**2) < 0.01
    assert abs(mesh.volume - 4 / 3 * math.pi * r**3) / (4 / 3 * math.pi * r**3) < 0.01
    radii = np.linalg.norm(mesh.vertices - np.array([0.03, -0.02, 0.01]), axis=1)
    assert np.abs(radii - r).max() < 0.5 * voxel(128)


@pytest.mark.parametrize("method", ["dense", "hierarchical"])
def test_faces_point_outward(method: str) -> None:
    mesh = extract_mesh(sphere(radius=0.6), resolution=48, method=method)
    assert mesh.volume > 0
    outward = np.einsum("ij,ij->i", mesh.face_normals, mesh.triangles_center)
    assert np.all(outward > 0)


@pytest.mark.parametrize("resolution", [64, 65])
@pytest.mark.parametrize(
    "sdf",
    [
        sphere((0.11, -0.07, 0.05), 0.7),
        box((0.05, 0.1, -0.1), (0.6, 0.35, 0.25), rotation_about((1, 2, 3), 0.6)),
    ],
    ids=["sphere", "rotated-box"],
)
def test_hierarchical_matches_dense(resolution: int, sdf) -> None:
    dense, dense_stats = extract_mesh(sdf, resolution, method="dense", return_stats=True)
    hier, hier_stats = extract_mesh(sdf, resolution, method="hierarchical", return_stats=True)
    assert len(dense.faces) > 0
    assert hausdorff(dense, hier) <= voxel(resolution)
    assert abs(hier.area - dense.area) / dense.area < 0.01
    assert dense_stats["evaluations"] == resolution**3
    assert hier_stats["evaluations"] < dense_stats["evaluations"] / 2


def test_hierarchical_needs_far_fewer_evaluations() -> None:
    sdf = sphere((0.02, 0.03, -0.01), 0.75)
    dense, dense_stats = extract_mesh(sdf, 128, method="dense", return_stats=True)
    hier, stats = extract_mesh(sdf, 128, return_stats=True)
    assert stats["evaluations"] * 6 < dense_stats["evaluations"]
    assert stats["evaluations"] == sum(level["evaluations"] for level in stats["levels"])
    assert stats["levels"][-1]["stride"] == 1
    # Exact SDF: every grid value near the surface is the dense one, so the meshes coincide.
    assert len(hier.faces) == len(dense.faces)
    assert hausdorff(dense, hier) < 1e-6


@pytest.mark.parametrize("resolution, strides", [(99, [4, 2, 1]), (200, [8, 4, 2, 1])])
def test_non_power_of_two_resolution_with_clipped_surface(resolution: int, strides: list[int]) -> None:
    # 98 and 199 cells: every sub-grid ends with a short last cell; the sphere leaves the cube
    # through those last cells, so the irregular cells hold surface.
    sdf = sphere((0.5, 0.5, 0.5), 0.65)
    dense = extract_mesh(sdf, resolution, method="dense")
    hier, stats = extract_mesh(sdf, resolution, return_stats=True)
    assert [level["stride"] for level in stats["levels"]] == strides
    assert dense.bounds[1].max() == pytest.approx(BOUND, abs=1e-6)
    assert len(hier.faces) == len(dense.faces)
    assert hausdorff(dense, hier) < 1e-6


@pytest.mark.parametrize("coarse_resolution", [None, 17])
@pytest.mark.parametrize("tilted", [False, True])
def test_thin_plate_is_fully_recovered(coarse_resolution, tilted: bool) -> None:
    resolution = 128
    h = voxel(resolution)
    assert coarse_stride(resolution, coarse_resolution) * h > 1.5 * h * 2  # coarse spacing > plate
    # 1.5 voxels thick, centred on fine grid plane 66, i.e. between the coarse planes 64 and 68
    # (and 64 and 72 for stride 8), so no coarse point lies inside the axis-aligned plate.
    rot = rotation_about((1, 1, 0), 0.35) if tilted else None
    sdf = box((0.013, -0.021, -BOUND + 66 * h), (0.6, 0.5, 0.75 * h), rot)
    if not tilted:
        stride = coarse_stride(resolution, coarse_resolution)
        index = np.append(np.arange(0, resolution, stride), resolution - 1)
        axis = -BOUND + index * h
        g = np.stack(np.meshgrid(axis, axis, axis, indexing="ij"), -1).reshape(-1, 3)
        assert np.all(sdf(g.astype(np.float32)) > 0), "the coarse grid alone must miss the plate"
    dense = extract_mesh(sdf, resolution, method="dense")
    hier, stats = extract_mesh(sdf, resolution, coarse_resolution=coarse_resolution, return_stats=True)
    expected_area = 2 * (1.2 * 1.0) + 2 * (1.2 + 1.0) * 1.5 * h
    assert abs(dense.area - expected_area) / expected_area < 0.05
    assert abs(hier.area - dense.area) / dense.area < 0.01
    np.testing.assert_allclose(hier.bounds, dense.bounds, atol=h)
    assert hausdorff(dense, hier) <= h
    assert stats["evaluations"] < resolution**3 / 4
    robust, robust_stats = extract_mesh(
        sdf, resolution, coarse_resolution=coarse_resolution, dilate_all_levels=True, return_stats=True
    )
    assert robust_stats["evaluations"] > stats["evaluations"]
    assert len(robust.faces) == len(hier.faces)


@pytest.mark.parametrize("method", ["dense", "hierarchical"])
@pytest.mark.parametrize("value", [-1.0, 1.0])
def test_empty_when_level_not_crossed(method: str, value: float) -> None:
    mesh, stats = extract_mesh(lambda p: np.full(len(p), value, dtype=np.float32), 40, method=method, return_stats=True)
    assert isinstance(mesh, trimesh.Trimesh)
    assert len(mesh.vertices) == 0 and len(mesh.faces) == 0
    assert stats["evaluations"] > 0


def test_empty_when_surface_outside_cube() -> None:
    assert len(extract_mesh(sphere(radius=5.0), 32).vertices) == 0


@pytest.mark.parametrize("method", ["dense", "hierarchical"])
def test_box_mesh_bounds(method: str) -> None:
    center, half = np.array([0.1, -0.2, 0.05]), np.array([0.5, 0.3, 0.2])
    mesh = extract_mesh(box(center, half), 80, method=method)
    np.testing.assert_allclose(mesh.bounds, np.stack([center - half, center + half]), atol=voxel(80))
    assert mesh.volume == pytest.approx(np.prod(2 * half), rel=0.03)


@pytest.mark.parametrize("method", ["dense", "hierarchical"])
def test_nonzero_level(method: str) -> None:
    # The 0.2 level set of a radius-0.5 sphere SDF is a sphere of radius 0.7.
    mesh = extract_mesh(sphere(radius=0.5), 96, level=0.2, method=method)
    assert mesh.area == pytest.approx(4 * math.pi * 0.7**2, rel=0.01)
    assert np.abs(np.linalg.norm(mesh.vertices, axis=1) - 0.7).max() < voxel(96)


def test_batches_dtype_and_bounds_of_queries() -> None:
    seen: list[np.ndarray] = []

    def sdf(p: np.ndarray) -> np.ndarray:
        seen.append(p)
        return np.linalg.norm(p, axis=1) - 0.5

    extract_mesh(sdf, 40, batch_size=1000)
    assert max(len(p) for p in seen) <= 1000
    assert all(p.dtype == np.float32 and p.shape[1] == 3 for p in seen)
    allp = np.concatenate(seen)
    assert allp.min() >= -BOUND - 1e-6 and allp.max() <= BOUND + 1e-6


def test_torch_output_is_accepted() -> None:
    mesh = extract_mesh(lambda p: torch.from_numpy(np.linalg.norm(p, axis=1) - 0.5), 32)
    assert len(mesh.faces) > 0


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"resolution": 1}, "resolution"),
        ({"method": "octree"}, "method"),
        ({"bound": -1.0}, "bound"),
        ({"batch_size": 0}, "batch_size"),
        ({"level": float("nan")}, "level"),
        ({"safety": 0.5}, "safety"),
    ],
)
def test_bad_arguments_raise(kwargs: dict, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        extract_mesh(sphere(), **{"resolution": 16, **kwargs})


def test_bad_sdf_output_raises() -> None:
    with pytest.raises(ValueError, match="returned 1 values"):
        extract_mesh(lambda p: np.zeros(1), 16)
    with pytest.raises(ValueError, match="non-finite"):
        extract_mesh(lambda p: np.full(len(p), np.nan), 16)
