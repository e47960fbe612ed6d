"""Point sampling utilities."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from scipy.spatial.distance import pdist

from geometry.sampling import (
    farthest_point_sampling,
    near_surface_positions,
    sample_mesh_surface,
    uniform_positions,
)


def fibonacci_sphere(n: int) -> np.ndarray:
    i = np.arange(n) + 0.5
    phi = np.arccos(1 - 2 * i / n)
    theta = np.pi * (1 + 5**0.5) * i
    return np.stack([np.cos(theta) * np.sin(phi), np.sin(theta) * np.sin(phi), np.cos(phi)], axis=1)


def test_fps_known_greedy_answer_on_a_line() -> None:
    points = np.array([[0.0, 0, 0], [1, 0, 0], [2, 0, 0], [3, 0, 0], [10, 0, 0]])
    # 0 -> farthest 10 (index 4) -> 3 (distance 3) -> tie between 1 and 2 (distance 1): lowest index.
    np.testing.assert_array_equal(farthest_point_sampling(points, 4), [0, 4, 3, 1])
    np.testing.assert_array_equal(farthest_point_sampling(points, 2, start_index=4), [4, 0])


def test_fps_spread_on_sphere() -> None:
    points = fibonacci_sphere(2000)
    k = 32
    idx = farthest_point_sampling(points, k)
    assert idx.dtype == np.int64 and idx.shape == (k,)
    assert len(np.unique(idx)) == k
    chosen = points[idx]
    min_pairwise = pdist(chosen).min()
    covering = np.sqrt(((points[:, None, :] - chosen[None]) ** 2).sum(-1)).min(1).max()
    # Greedy FPS invariant: chosen points are at least the final covering radius apart.
    assert min_pairwise >= covering - 1e-12
    # k points on the unit sphere: area per point 4*pi/k, so spacing is of order sqrt(4*pi/k) = 0.63.
    assert min_pairwise > 0.4
    rng = np.random.default_rng(0)
    random_min = np.median([pdist(points[rng.choice(2000, k, replace=False)]).min() for _ in range(20)])
    assert min_pairwise > 3 * random_min
    np.testing.assert_array_equal(idx, farthest_point_sampling(points, k))


def test_fps_distinct_with_duplicates() -> None:
    points = np.repeat(np.eye(3), 10, axis=0)  # 3 distinct positions, 30 rows
    idx = farthest_point_sampling(points, 7)
    assert len(np.unique(idx)) == 7
    assert len({tuple(p) for p in points[idx[:3]]}) == 3


def test_fps_errors() -> None:
    points = np.zeros((5, 3))
    with pytest.raises(ValueError, match="k=6 exceeds"):
        farthest_point_sampling(points, 6)
    with pytest.raises(ValueError, match="k must be"):
        farthest_point_sampling(points, 0)
    with pytest.raises(ValueError, match="start_index=5"):
        farthest_point_sampling(points, 2, start_index=5)


def test_sample_mesh_surface_box() -> None:
    mesh = trimesh.creation.box(extents=(2.0, 1.0, 1.0))
    points, normals, faces = sample_mesh_surface(mesh, 20000, seed=3)
    assert points.shape == (20000, 3) and points.dtype == np.float32
    assert normals.shape == (20000, 3) and normals.dtype == np.float32
    assert faces.shape == (20000,) and faces.dtype == np.int64
    # On the surface: some coordinate is at the half extent.
    gap = np.abs(np.abs(points) - np.array([1.0, 0.5, 0.5])).min(axis=1)
    assert gap.max() < 1e-5
    np.testing.assert_allclose(normals, mesh.face_normals[faces], atol=1e-6)
    # Area weighting: the two x faces hold 2 of the total area 10.
    on_x = np.isclose(np.abs(normals[:, 0]), 1.0)
    assert on_x.mean() == pytest.approx(0.2, abs=0.015)
    again, _, _ = sample_mesh_surface(mesh, 20000, seed=3)
    np.testing.assert_array_equal(points, again)
    other, _, _ = sample_mesh_surface(mesh, 20000, seed=4)
    assert not np.array_equal(points, other)


def test_sample_mesh_surface_errors() -> None:
    with pytest.raises(ValueError, match="no faces"):
        sample_mesh_surface(trimesh.Trimesh(), 10, seed=0)
    with pytest.raises(ValueError, match="positive integer"):
        sample_mesh_surface(trimesh.creation.box(), 0, seed=0)


def test_uniform_positions() -> None:
    p = uniform_positions(50000, seed=1, bound=1.1)
    assert p.shape == (50000, 3) and p.dtype == np.float32
    assert p.min() >= -1.1 and p.max() <= 1.1
    np.testing.assert_allclose(p.mean(0), 0.0, atol=0.02)
    assert p.std() == pytest.approx(2.2 / np.sqrt(12), rel=0.02)
    np.testing.assert_array_equal(p, uniform_positions(50000, seed=1))
    with pytest.raises(ValueError, match="bound"):
        uniform_positions(3, seed=0, bound=0.0)


def test_near_surface_positions_scales() -> None:
    surface = np.zeros((10, 3))
    p = near_surface_positions(surface, 40001, seed=0)
    assert p.shape == (40001, 3) and p.dtype == np.float32
    first, second = p[:20001], p[20001:]
    assert first.std() == pytest.approx(0.05, rel=0.03)
    assert second.std() == pytest.approx(0.0158, rel=0.03)
    np.testing.assert_array_equal(p, near_surface_positions(surface, 40001, seed=0))


def test_near_surface_positions_follow_surface() -> None:
    surface = np.array([[5.0, 0.0, 0.0], [-5.0, 0.0, 0.0]])
    p = near_surface_positions(surface, 1000, seed=2, sigmas=(0.01,))
    nearest = np.abs(np.abs(p[:, 0]) - 5.0)
    assert nearest.max() < 0.06
    assert 0.35 < (p[:, 0] > 0).mean() < 0.65
    with pytest.raises(ValueError, match="sigmas"):
        near_surface_positions(surface, 10, seed=0, sigmas=())


def test_symmetric_farthest_point_sampling_takes_mirror_pairs() -> None:
    from geometry.sampling import mirror_partners, symmetric_farthest_point_sampling

    rng = np.random.default_rng(0)
    half = rng.uniform([0.1, -1, -1], [1, 1, 1], (60, 3))
    plane = np.c_[np.zeros(10), rng.uniform(-1, 1, (10, 2))]
    cloud = np.concatenate([half, half * [-1, 1, 1], plane])
    partners = mirror_partners(cloud, tolerance=1e-6)
    assert partners is not None and np.array_equal(partners[partners], np.arange(len(cloud)))
    for k in (4, 7):
        chosen = symmetric_farthest_point_sampling(cloud, k, partners)
        assert len(set(chosen.tolist())) == k
        pairs = [i for i in chosen if partners[i] != i]
        assert all(partners[i] in chosen for i in pairs[: len(pairs) - len(pairs) % 2])
    assert mirror_partners(cloud + np.array([0.3, 0.0, 0.0]), tolerance=0.01) is None
