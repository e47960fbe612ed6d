"""The base of the primitives: the `Primitive` interface and the checks and frames every solid shares.

Every primitive validates its parameters the same way (finite 3-vectors, positive radii, orthonormal
rotations, with the parameter's name in the error), evaluates its SDF on three contiguous coordinate
columns (element-wise array operations on columns run faster than on an (N, 3) array's strided columns)
and samples its surface with the same uniform directions and perpendicular frames.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections.abc import Sequence

import numpy as np

_MIRROR_X = np.diag([-1.0, 1.0, 1.0])


# ----------------------------------------------------------------------------------------- helpers
def _points(points: np.ndarray) -> np.ndarray:
    """Validate ``points (N, 3)`` and return it as float64."""
    p = np.asarray(points, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 3:
        raise ValueError(f"points must have shape (N, 3), got {p.shape}")
    return p


def _columns(points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Split ``points (N, 3)`` into three contiguous ``(N,)`` columns (element-wise ops run faster)."""
    pt = np.ascontiguousarray(_points(points).T)
    return pt[0], pt[1], pt[2]


def _vec3(value: Sequence[float] | np.ndarray, name: str) -> np.ndarray:
    v = np.asarray(value, dtype=np.float64).reshape(-1)
    if v.shape != (3,) or not np.all(np.isfinite(v)):
        raise ValueError(f"{name} must be a finite 3-vector, got {value!r}")
    return v


def _positive(value: float, name: str) -> float:
    v = float(value)
    if not math.isfinite(v) or v <= 0.0:
        raise ValueError(f"{name} must be a finite positive number, got {value!r}")
    return v


def _rotation(rotation: np.ndarray | None) -> np.ndarray | None:
    if rotation is None:
        return None
    r = np.asarray(rotation, dtype=np.float64)
    if r.shape != (3, 3) or not np.allclose(r.T @ r, np.eye(3), atol=1e-9):
        raise ValueError(f"rotation must be an orthonormal (3, 3) matrix, got {rotation!r}")
    return r


def _to_local(center: np.ndarray, rotation: np.ndarray | None, x, y, z):
    """Point columns in a primitive's frame: local = R^T (p - c) (R None: translation only)."""
    cx, cy, cz = center.tolist()
    dx, dy, dz = x - cx, y - cy, z - cz
    if rotation is None:
        return dx, dy, dz
    r = rotation.tolist()
    lx = dx * r[0][0] + dy * r[1][0] + dz * r[2][0]
    ly = dx * r[0][1] + dy * r[1][1] + dz * r[2][1]
    lz = dx * r[0][2] + dy * r[1][2] + dz * r[2][2]
    return lx, ly, lz


def _perpendicular_frame(u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two unit vectors ``(3,)`` completing the unit vector ``u`` to an orthonormal frame."""
    helper = np.array([1.0, 0.0, 0.0]) if abs(u[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e1 = np.cross(u, helper)
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(u, e1)
    return e1, e2


def _unit_vectors(n: int, rng: np.random.Generator) -> np.ndarray:
    """``(n, 3)`` directions uniform on the unit sphere."""
    v = rng.standard_normal((n, 3))
    norm = np.linalg.norm(v, axis=1, keepdims=True)
    norm[norm == 0.0] = 1.0
    return v / norm


class Primitive(ABC):
    """A convex solid with an exact SDF, exact AABB, surface area and an area-uniform sampler."""

    @abstractmethod
    def sdf_columns(self, x: np.ndarray, y: np.ndarray, z: np.ndarray) -> np.ndarray:
        """Signed distance at points given as three ``(N,)`` float64 columns -> ``(N,)``."""

    def sdf(self, points: np.ndarray) -> np.ndarray:
        """Signed distance at ``points (N, 3)`` -> ``(N,)`` float64."""
        return self.sdf_columns(*_columns(points))

    @abstractmethod
    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Exact axis-aligned bounding box ``(lo (3,), hi (3,))``."""

    @property
    @abstractmethod
    def area(self) -> float:
        """Surface area."""

    @property
    @abstractmethod
    def min_thickness(self) -> float:
        """Smallest extent of the solid across any direction it is thin in (e.g. a box's 2*min half)."""

    @abstractmethod
    def sample_surface(self, n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        """``n`` area-uniform surface points ``(n, 3)`` and their outward unit normals ``(n, 3)``."""

    @abstractmethod
    def mirrored_x(self) -> Primitive:
        """The mirror image across the x = 0 plane (bit-exact: its SDF at (-x, y, z) equals ours at (x, y, z))."""
