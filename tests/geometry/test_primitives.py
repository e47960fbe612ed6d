"""Exact primitive SDFs against analytic values; samplers, bounds, areas and mirroring."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial import cKDTree
from skimage.measure import marching_cubes

from geometry.primitives import (
    Box,
    Capsule,
    Cylinder,
    Prism,
    RoundCone,
    Sphere,
    box_sdf,
    capsule_sdf,
    cylinder_sdf,
    oriented_box_sdf,
    prism_sdf,
    rotation_x,
    rotation_y,
    rotation_z,
    round_cone_sdf,
    rounded_box_sdf,
    sphere_sdf,
    union_sdf,
)

ROT = rotation_z(0.4) @ rotation_y(-0.3) @ rotation_x(0.2)
QUAD = np.array([[0.0, 0.3], [0.0, -0.3], [0.8, -0.5], [0.8, -0.2]])  # a swept, tapered wing planform
HEXAGON = np.array([[-0.5, -0.2], [0.5, -0.2], [0.6, 0.0], [0.3, 0.25], [-0.3, 0.25], [-0.55, 0.0]])

PRIMITIVES = {
    "sphere": Sphere([0.1, 0.2, -0.1], 0.5),
    "box": Box([0.1, 0.0, 0.05], [0.5, 0.3, 0.2], 0.0, ROT),
    "rounded_box": Box([0.1, 0.0, 0.05], [0.5, 0.3, 0.2], 0.1, ROT),
    "capsule": Capsule([-0.4, 0.1, 0.0], [0.3, -0.2, 0.3], 0.2),
    "cylinder": Cylinder([-0.4, 0.1, 0.0], [0.3, -0.2, 0.3], 0.25),
    "round_cone": RoundCone([-0.4, 0.1, 0.0], [0.3, -0.2, 0.3], 0.35, 0.12),
    "prism": Prism(QUAD, 0.1, [-0.3, 0.0, 0.0], ROT, 0.0),
    "rounded_prism": Prism(HEXAGON, 0.05, [0.0, 0.1, 0.0], ROT, 0.06),
}
ROUNDED = ["sphere", "rounded_box", "capsule", "round_cone", "rounded_prism"]  # smooth: MC area is accurate


def test_sphere_analytic():
    p = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 3.0, 0.0], [0.0, 0.0, -0.25]])
    np.testing.assert_allclose(sphere_sdf(p, [0.0, 0.0, 0.0], 1.0), [-1.0, 0.0, 2.0, -0.75], atol=1e-12)


def test_box_analytic_face_edge_corner_inside():
    c, h = [0.0, 0.0, 0.0], [1.0, 2.0, 3.0]
    p = np.array(
        [
            [1.5, 0.0, 0.0],  # off a face
            [2.0, 3.0, 0.0],  # off an edge
            [2.0, 3.0, 5.0],  # off a corner
            [0.0, 0.0, 0.0],  # centre: nearest face is x = +-1
            [0.5, 1.9, 0.0],  # inside, nearest face y = 2
        ]
    )
    expected = [0.5, math.sqrt(2.0), math.sqrt(1.0 + 1.0 + 4.0), -1.0, -0.1]
    np.testing.assert_allclose(box_sdf(p, c, h), expected, atol=1e-12)


def test_rounded_box_keeps_outer_extents_and_rounds_corners():
    h, r = [1.0, 1.0, 1.0], 0.25
    p = np.array([[1.3, 0.0, 0.0], [2.0, 2.0, 2.0], [0.0, 0.0, 0.0]])
    corner_centre = 0.75
    expected = [0.3, math.sqrt(3.0) * (2.0 - corner_centre) - r, -1.0]
    np.testing.assert_allclose(rounded_box_sdf(p, [0.0, 0.0, 0.0], h, r), expected, atol=1e-12)


def test_oriented_box_matches_rotated_query():
    rng = np.random.default_rng(0)
    p = rng.uniform(-1, 1, (500, 3))
    local = (p - [0.1, 0.2, 0.3]) @ ROT  # R^T (p - c)
    np.testing.assert_allclose(
        oriented_box_sdf(p, [0.1, 0.2, 0.3], [0.4, 0.2, 0.1], ROT, radius=0.05),
        rounded_box_sdf(local, [0.0, 0.0, 0.0], [0.4, 0.2, 0.1], 0.05),
        atol=1e-12,
    )


def test_capsule_analytic():
    p = np.array([[0.0, 0.5, 1.0], [0.0, 0.0, -1.0], [0.0, 0.0, 3.0], [0.0, 0.0, 0.5]])
    np.testing.assert_allclose(capsule_sdf(p, [0, 0, 0], [0, 0, 1], 0.25), [0.25, 0.75, 1.75, -0.25], atol=1e-12)


def test_cylinder_analytic_side_cap_rim_inside():
    a, b, r = [0.0, 0.0, -1.0], [0.0, 0.0, 1.0], 0.5
    p = np.array(
        [
            [2.0, 0.0, 0.0],  # beside the side
            [0.0, 0.2, 3.0],  # above the cap
            [1.5, 0.0, 2.0],  # off the rim
            [0.0, 0.0, 0.0],  # centre: nearest is the side at 0.5
            [0.0, 0.0, 0.9],  # inside near the cap
        ]
    )
    np.testing.assert_allclose(cylinder_sdf(p, a, b, r), [1.5, 2.0, math.sqrt(2.0), -0.5, -0.1], atol=1e-12)


def test_round_cone_analytic_and_capsule_limit():
    rng = np.random.default_rng(1)
    p = rng.uniform(-1, 1, (1000, 3))
    np.testing.assert_allclose(
        round_cone_sdf(p, [0, 0, 0], [0.3, 0.2, 0.5], 0.2, 0.2),
        capsule_sdf(p, [0, 0, 0], [0.3, 0.2, 0.5], 0.2),
        atol=1e-12,
    )
    # on the axis beyond either end the nearest point is on that end's sphere
    q = np.array([[0.0, 0.0, -1.0], [0.0, 0.0, 2.0]])
    np.testing.assert_allclose(round_cone_sdf(q, [0, 0, 0], [0, 0, 1], 0.4, 0.1), [0.6, 0.9], atol=1e-12)
    # the lateral surface: tangent line of the two circles; point straight out from the tangent point
    ra, rb, d = 0.4, 0.1, 1.0
    s = (ra - rb) / d
    n = np.array([math.sqrt(1 - s * s), 0.0, s])
    tangent_a = ra * n
    np.testing.assert_allclose(
        round_cone_sdf((tangent_a + 0.3 * n)[None], [0, 0, 0], [0, 0, d], ra, rb), [0.3], atol=1e-12
    )


def test_square_prism_equals_box():
    rng = np.random.default_rng(2)
    p = rng.uniform(-1, 1, (2000, 3))
    square = [[-0.3, -0.2], [0.3, -0.2], [0.3, 0.2], [-0.3, 0.2]]
    np.testing.assert_allclose(
        prism_sdf(p, square, 0.1, [0.1, 0, 0], ROT, radius=0.05),
        rounded_box_sdf(p, [0.1, 0, 0], [0.35, 0.25, 0.15], 0.05, ROT),
        atol=1e-12,
    )


@pytest.mark.parametrize("name", sorted(PRIMITIVES))
def test_sdf_is_exact_distance_to_sampled_surface(name):
    """|sdf| equals the distance to a dense surface sample up to its spacing; signs match a depth probe."""
    prim = PRIMITIVES[name]
    rng = np.random.default_rng(3)
    surface, normals = prim.sample_surface(120_000, rng)
    q = rng.uniform(-1, 1, (1000, 3))
    d, _ = cKDTree(surface).query(q)
    sdf = prim.sdf(q)
    np.testing.assert_allclose(np.abs(sdf), d, atol=5e-3)
    # sign: the solid is convex, so a point is outside iff it lies beyond some tangent plane
    pick = rng.choice(len(surface), 5000, replace=False)  # samplers emit one surface piece after another
    s, n = surface[pick], normals[pick]
    beyond = (q @ n.T - np.einsum("ij,ij->i", s, n)[None, :]).max(axis=1)
    far = d > 1e-2
    assert np.array_equal(sdf[far] > 0, beyond[far] > 0)


@pytest.mark.parametrize("name", sorted(PRIMITIVES))
def test_surface_samples_lie_on_surface_with_unit_gradient_normals(name):
    prim = PRIMITIVES[name]
    p, n = prim.sample_surface(5000, np.random.default_rng(4))
    assert p.shape == (5000, 3) and n.shape == (5000, 3)
    assert np.abs(prim.sdf(p)).max() < 1e-12
    np.testing.assert_allclose(np.linalg.norm(n, axis=1), 1.0, atol=1e-12)
    eps = 1e-6
    grad = np.stack([(prim.sdf(p + eps * e) - prim.sdf(p - eps * e)) / (2 * eps) for e in np.eye(3)], axis=1)
    agree = np.einsum("ij,ij->i", grad, n) > 1 - 1e-4
    # sharp edges have no unique gradient; everywhere else the analytic normal is the SDF gradient
    assert agree.mean() > 0.98


@pytest.mark.parametrize("name", sorted(PRIMITIVES))
def test_bounds_are_tight(name):
    prim = PRIMITIVES[name]
    lo, hi = prim.bounds()
    p, _ = prim.sample_surface(50_000, np.random.default_rng(5))
    assert np.all(p >= lo - 1e-9) and np.all(p <= hi + 1e-9)
    np.testing.assert_allclose(p.min(axis=0), lo, atol=2e-2)
    np.testing.assert_allclose(p.max(axis=0), hi, atol=2e-2)


@pytest.mark.parametrize("name", ROUNDED)
def test_area_matches_marching_cubes(name):
    prim = PRIMITIVES[name]
    n = 120
    g = np.linspace(-1.2, 1.2, n)
    grid = np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3)
    verts, faces, _, _ = marching_cubes(prim.sdf(grid).reshape(n, n, n), 0.0, spacing=(g[1] - g[0],) * 3)
    tri = verts[faces]
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1).sum()
    assert area == pytest.approx(prim.area, rel=5e-3)


def test_sphere_and_box_area_analytic():
    assert Sphere([0, 0, 0], 2.0).area == pytest.approx(16 * math.pi)
    assert Box([0, 0, 0], [1.0, 2.0, 3.0]).area == pytest.approx(2 * (2 * 4 + 4 * 6 + 2 * 6))
    assert Prism([[0, 0], [2, 0], [2, 4], [0, 4]], 3.0).area == pytest.approx(2 * (2 * 4 + 4 * 6 + 2 * 6))


@pytest.mark.parametrize("name", sorted(PRIMITIVES))
def test_mirror_is_bit_exact(name):
    prim = PRIMITIVES[name]
    mirror = prim.mirrored_x()
    p = np.random.default_rng(6).uniform(-1, 1, (1000, 3))
    assert np.array_equal(prim.sdf(p), mirror.sdf(p * [-1.0, 1.0, 1.0]))


def test_float32_input_stays_float32_and_close():
    p = np.random.default_rng(7).uniform(-1, 1, (1000, 3))
    for prim in PRIMITIVES.values():
        d32 = prim.sdf_columns(*np.ascontiguousarray(p.T.astype(np.float32)))
        assert d32.dtype == np.float32
        np.testing.assert_allclose(d32, prim.sdf(p), atol=2e-6)


def test_union_is_min_and_validates():
    a, b = np.array([0.5, -1.0, 2.0]), np.array([1.0, 0.0, -3.0])
    np.testing.assert_array_equal(union_sdf([a, b]), [0.5, -1.0, -3.0])
    with pytest.raises(ValueError, match="at least one"):
        union_sdf([])
    with pytest.raises(ValueError, match="one length"):
        union_sdf([a, b[:2]])


def test_bad_input_raises_value_error():
    with pytest.raises(ValueError, match=r"\(N, 3\)"):
        sphere_sdf(np.zeros((4, 2)), [0, 0, 0], 1.0)
    with pytest.raises(ValueError, match="radius"):
        Sphere([0, 0, 0], -1.0)
    with pytest.raises(ValueError, match="rounding radius"):
        Box([0, 0, 0], [0.1, 0.2, 0.3], radius=0.2)
    with pytest.raises(ValueError, match="convex"):
        Prism([[0, 0], [1, 0], [0.2, 0.2], [0, 1]], 0.1)
    with pytest.raises(ValueError, match="contains the other"):
        RoundCone([0, 0, 0], [0, 0, 0.1], 0.5, 0.1)
    with pytest.raises(ValueError, match="must differ"):
        Cylinder([0, 0, 0], [0, 0, 0], 0.5)
    with pytest.raises(ValueError, match="orthonormal"):
        Box([0, 0, 0], [1, 1, 1], rotation=np.ones((3, 3)))


def test_rotation_about_matches_axis_rotations_and_rejects_zero_axis():
    from geometry.primitives import rotation_about, rotation_x, rotation_z

    assert np.allclose(rotation_about((0, 0, 2), 0.7), rotation_z(0.7))
    assert np.allclose(rotation_about((1, 0, 0), -1.1), rotation_x(-1.1))
    r = rotation_about((1, 2, 3), 0.6)
    assert np.allclose(r.T @ r, np.eye(3)) and np.isclose(np.linalg.det(r), 1.0)
    with pytest.raises(ValueError, match="axis"):
        rotation_about((0, 0, 0), 0.3)
