"""Correspondence refinement and surface snapping on shapes with a known answer."""

from __future__ import annotations

import numpy as np
import pytest

from geometry.registration import knn_graph, refine_correspondences, snap_to_surface


def _ellipsoid_points(n: int, axes: np.ndarray, seed: int) -> np.ndarray:
    v = np.random.default_rng(seed).normal(size=(n, 3))
    return (v / np.linalg.norm(v, axis=1, keepdims=True)) * axes


def test_refinement_stretches_shrunken_clouds_onto_their_surfaces_keeping_the_correspondence() -> None:
    # Three ellipsoids of different widths; every "decoded" cloud is the same unit sphere sampling (the
    # mean shape, as an underfit canonicalizer would give). The tip point must reach each shape's tip, all
    # points the surface, and points stay near their own stretched position (they may slide a little
    # along the surface: Chamfer spreads them over it).
    base = _ellipsoid_points(128, np.ones(3), 0)
    widths = np.array([0.7, 1.0, 1.3])
    axes = np.stack([np.array([w, 1.0, 1.0]) for w in widths])
    surfaces = np.stack([_ellipsoid_points(1024, a, 1 + i) for i, a in enumerate(axes)])
    clouds = np.stack([base] * 3).astype(np.float32)
    refined = refine_correspondences(clouds, surfaces, steps=60, smoothness=3.0, lr=0.02)
    tip = int(np.argmax(base[:, 0]))
    assert refined[:, tip, 0] == pytest.approx(widths, abs=0.06)
    radial = np.abs(np.linalg.norm(refined / axes[:, None], axis=-1) - 1.0)
    assert radial.mean() < 0.03
    expected = base[None] * axes[:, None]
    assert np.linalg.norm(refined - expected, axis=-1).mean() < 0.12


def test_snap_to_surface_picks_the_nearest_surface_point() -> None:
    surfaces = np.random.default_rng(0).uniform(-1, 1, (2, 200, 3)).astype(np.float32)
    points = surfaces[:, [5, 17]] + 1e-3
    snapped = snap_to_surface(points, surfaces)
    assert np.array_equal(snapped, surfaces[:, [5, 17]])
    with pytest.raises(ValueError, match="snap_to_surface"):
        snap_to_surface(points[0], surfaces)


def test_knn_graph_excludes_the_point_itself() -> None:
    pts = np.array([[0.0, 0, 0], [1, 0, 0], [3, 0, 0], [7, 0, 0]])
    assert knn_graph(pts, 1).flatten().tolist() == [1, 0, 1, 2]
    with pytest.raises(ValueError, match="knn_graph"):
        knn_graph(pts, 4)
