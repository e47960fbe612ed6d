"""The function interface of the primitives: the signed distance of one solid at points, without an object,
and the union of several.

Each function builds the primitive and evaluates it, so it checks its parameters as the objects do; a shape
built from many primitives keeps the objects (`datamodules.procedural`) and evaluates them column-wise.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from geometry.primitives.box import Box
from geometry.primitives.prism import Prism
from geometry.primitives.round import Capsule, Cylinder, RoundCone, Sphere


def sphere_sdf(points: np.ndarray, center: Sequence[float], radius: float) -> np.ndarray:
    """Exact SDF of a sphere at ``points (N, 3)`` -> ``(N,)``."""
    return Sphere(center, radius).sdf(points)


def box_sdf(
    points: np.ndarray, center: Sequence[float], half_extents: Sequence[float], rotation: np.ndarray | None = None
) -> np.ndarray:
    """Exact SDF of a (optionally rotated) box at ``points (N, 3)`` -> ``(N,)``."""
    return Box(center, half_extents, 0.0, rotation).sdf(points)


def rounded_box_sdf(
    points: np.ndarray,
    center: Sequence[float],
    half_extents: Sequence[float],
    radius: float,
    rotation: np.ndarray | None = None,
) -> np.ndarray:
    """Exact SDF of a box with outer ``half_extents`` and edges rounded by ``radius`` -> ``(N,)``."""
    return Box(center, half_extents, radius, rotation).sdf(points)


def oriented_box_sdf(
    points: np.ndarray,
    center: Sequence[float],
    half_extents: Sequence[float],
    rotation: np.ndarray,
    radius: float = 0.0,
) -> np.ndarray:
    """Exact SDF of a box whose local axes are the columns of ``rotation (3, 3)`` -> ``(N,)``."""
    return Box(center, half_extents, radius, rotation).sdf(points)


def capsule_sdf(points: np.ndarray, a: Sequence[float], b: Sequence[float], radius: float) -> np.ndarray:
    """Exact SDF of the capsule around segment ``a``-``b`` at ``points (N, 3)`` -> ``(N,)``."""
    return Capsule(a, b, radius).sdf(points)


def cylinder_sdf(points: np.ndarray, a: Sequence[float], b: Sequence[float], radius: float) -> np.ndarray:
    """Exact SDF of the capped cylinder with axis ``a``-``b`` at ``points (N, 3)`` -> ``(N,)``."""
    return Cylinder(a, b, radius).sdf(points)


def round_cone_sdf(
    points: np.ndarray, a: Sequence[float], b: Sequence[float], radius_a: float, radius_b: float
) -> np.ndarray:
    """Exact SDF of the tapered capsule (round cone) from ``a``/``radius_a`` to ``b``/``radius_b`` -> ``(N,)``."""
    return RoundCone(a, b, radius_a, radius_b).sdf(points)


def prism_sdf(
    points: np.ndarray,
    polygon: np.ndarray,
    half_height: float,
    center: Sequence[float] = (0.0, 0.0, 0.0),
    rotation: np.ndarray | None = None,
    radius: float = 0.0,
) -> np.ndarray:
    """Exact SDF of a (rounded) extruded convex ``polygon (K, 2)`` at ``points (N, 3)`` -> ``(N,)``."""
    return Prism(polygon, half_height, center, rotation, radius).sdf(points)


def union_sdf(sdfs: Sequence[np.ndarray]) -> np.ndarray:
    """Union of solids: element-wise minimum of a list of ``(N,)`` SDF arrays -> ``(N,)``."""
    arrays = [np.asarray(s) for s in sdfs]
    if not arrays:
        raise ValueError("union_sdf needs at least one SDF array, got an empty list")
    shape = arrays[0].shape
    if len(shape) != 1 or any(a.shape != shape for a in arrays):
        raise ValueError(f"union_sdf needs (N,) arrays of one length, got shapes {[a.shape for a in arrays]}")
    out = arrays[0].astype(np.float64, copy=True)
    for a in arrays[1:]:
        np.minimum(out, a, out=out)
    return out
