"""Exact signed distance functions of convex primitives, with analytic bounds and surface samplers.

All functions take ``points (N, 3)`` and return ``(N,)`` float64 signed distances, negative inside.
The formulas are the exact Euclidean distances (Inigo Quilez's derivations, vectorised), so the union
(min) of several primitives is exact outside the union and a valid lower bound of depth inside.

Besides the plain functions (``sphere_sdf``, ``box_sdf``, ...) the module exposes primitive objects
(``Sphere``, ``Box``, ``Capsule``, ``Cylinder``, ``RoundCone``, ``Prism``) that also know their exact axis-aligned
bounding box, their surface area, an area-uniform surface sampler with analytic normals and their
mirror image across the x = 0 plane; the procedural shape families are built from these.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections.abc import Sequence

import numpy as np

__all__ = [
    "Primitive",
    "Sphere",
    "Box",
    "Capsule",
    "Cylinder",
    "RoundCone",
    "Prism",
    "sphere_sdf",
    "box_sdf",
    "rounded_box_sdf",
    "oriented_box_sdf",
    "capsule_sdf",
    "cylinder_sdf",
    "round_cone_sdf",
    "prism_sdf",
    "union_sdf",
    "rotation_x",
    "rotation_y",
    "rotation_z",
]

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


def rotation_x(angle: float) -> np.ndarray:
    """``(3, 3)`` rotation by ``angle`` radians about +x (right-handed)."""
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rotation_y(angle: float) -> np.ndarray:
    """``(3, 3)`` rotation by ``angle`` radians about +y (right-handed)."""
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rotation_z(angle: float) -> np.ndarray:
    """``(3, 3)`` rotation by ``angle`` radians about +z (right-handed)."""
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def rotation_about(axis: Sequence[float], angle: float) -> np.ndarray:
    """``(3, 3)`` rotation by ``angle`` radians about ``axis`` (any length > 0; Rodrigues' formula)."""
    a = np.asarray(axis, dtype=np.float64)
    length = float(np.linalg.norm(a))
    if not (length > 0.0 and math.isfinite(length)):
        raise ValueError(f"rotation axis must be a finite non-zero 3-vector, got {axis!r}")
    a = a / length
    k = np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])
    return np.eye(3) + math.sin(angle) * k + (1.0 - math.cos(angle)) * k @ k


# -------------------------------------------------------------------------------------- primitives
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


class Sphere(Primitive):
    """Sphere of ``radius`` around ``center (3,)``."""

    def __init__(self, center: Sequence[float], radius: float) -> None:
        self.center = _vec3(center, "sphere center")
        self.radius = _positive(radius, "sphere radius")

    def sdf_columns(self, x, y, z):
        cx, cy, cz = self.center.tolist()
        dx, dy, dz = x - cx, y - cy, z - cz
        return np.sqrt(dx * dx + dy * dy + dz * dz) - self.radius

    def bounds(self):
        return self.center - self.radius, self.center + self.radius

    @property
    def area(self) -> float:
        return 4.0 * math.pi * self.radius**2

    @property
    def min_thickness(self) -> float:
        return 2.0 * self.radius

    def sample_surface(self, n, rng):
        normals = _unit_vectors(n, rng)
        return self.center + self.radius * normals, normals

    def mirrored_x(self):
        return Sphere(self.center * np.array([-1.0, 1.0, 1.0]), self.radius)


class Box(Primitive):
    """Box with outer ``half_extents (3,)``, edges rounded by ``radius`` (0 = sharp), optionally rotated.

    ``rotation (3, 3)``: its columns are the box's local axes expressed in world coordinates, so a
    world point is ``rotation @ local + center``.
    """

    def __init__(
        self,
        center: Sequence[float],
        half_extents: Sequence[float],
        radius: float = 0.0,
        rotation: np.ndarray | None = None,
    ) -> None:
        self.center = _vec3(center, "box center")
        self.half_extents = _vec3(half_extents, "box half_extents")
        if np.any(self.half_extents <= 0.0):
            raise ValueError(f"box half_extents must be positive, got {self.half_extents}")
        self.radius = float(radius)
        if not (0.0 <= self.radius <= self.half_extents.min()):
            raise ValueError(
                f"box rounding radius must lie in [0, min half extent {self.half_extents.min():g}], got {radius!r}"
            )
        self.rotation = _rotation(rotation)
        self._core = self.half_extents - self.radius

    def _local(self, x, y, z):
        return _to_local(self.center, self.rotation, x, y, z)

    def sdf_columns(self, x, y, z):
        lx, ly, lz = self._local(x, y, z)
        bx, by, bz = self._core.tolist()
        qx = np.abs(lx) - bx
        qy = np.abs(ly) - by
        qz = np.abs(lz) - bz
        inside = np.minimum(np.maximum(np.maximum(qx, qy), qz), 0.0)
        np.maximum(qx, 0.0, out=qx)
        np.maximum(qy, 0.0, out=qy)
        np.maximum(qz, 0.0, out=qz)
        outside = np.sqrt(qx * qx + qy * qy + qz * qz)
        return outside + inside - self.radius

    def bounds(self):
        rot = np.eye(3) if self.rotation is None else self.rotation
        ext = np.abs(rot) @ self._core + self.radius
        return self.center - ext, self.center + ext

    @property
    def area(self) -> float:
        c0, c1, c2 = self._core
        r = self.radius
        faces = 8.0 * (c0 * c1 + c1 * c2 + c0 * c2)
        edges = 4.0 * math.pi * r * (c0 + c1 + c2)
        return faces + edges + 4.0 * math.pi * r * r

    @property
    def min_thickness(self) -> float:
        return 2.0 * float(self.half_extents.min())

    def sample_surface(self, n, rng):
        c, r = self._core, self.radius
        pair = [(1, 2), (0, 2), (0, 1)]
        areas = [8.0 * c[j] * c[k] for j, k in pair]  # flat faces, both signs, normal along axis i
        areas += [4.0 * math.pi * r * c[i] for i in range(3)]  # quarter-cylinder edges along axis i
        areas.append(4.0 * math.pi * r * r)  # eight sphere octants at the corners
        areas_arr = np.asarray(areas)
        counts = rng.multinomial(n, areas_arr / areas_arr.sum())
        pts, nrm = [], []
        for i in range(3):
            j, k = pair[i]
            m = counts[i]
            if m:
                p = np.empty((m, 3))
                s = rng.choice([-1.0, 1.0], size=m)
                p[:, i] = s * (c[i] + r)
                p[:, j] = rng.uniform(-c[j], c[j], m)
                p[:, k] = rng.uniform(-c[k], c[k], m)
                q = np.zeros((m, 3))
                q[:, i] = s
                pts.append(p)
                nrm.append(q)
            m = counts[3 + i]
            if m:
                theta = rng.uniform(0.0, 0.5 * math.pi, m)
                sj = rng.choice([-1.0, 1.0], size=m)
                sk = rng.choice([-1.0, 1.0], size=m)
                q = np.zeros((m, 3))
                q[:, j] = sj * np.cos(theta)
                q[:, k] = sk * np.sin(theta)
                p = np.empty((m, 3))
                p[:, i] = rng.uniform(-c[i], c[i], m)
                p[:, j] = sj * c[j] + r * q[:, j]
                p[:, k] = sk * c[k] + r * q[:, k]
                pts.append(p)
                nrm.append(q)
        m = counts[6]
        if m:
            q = _unit_vectors(m, rng)
            pts.append(np.where(q >= 0.0, 1.0, -1.0) * c + r * q)
            nrm.append(q)
        local = np.concatenate(pts) if pts else np.zeros((0, 3))
        normals = np.concatenate(nrm) if nrm else np.zeros((0, 3))
        if self.rotation is not None:
            local = local @ self.rotation.T
            normals = normals @ self.rotation.T
        return local + self.center, normals

    def mirrored_x(self):
        rot = None if self.rotation is None else _MIRROR_X @ self.rotation
        return Box(self.center * np.array([-1.0, 1.0, 1.0]), self.half_extents, self.radius, rot)


class Capsule(Primitive):
    """All points within ``radius`` of the segment ``a (3,)`` - ``b (3,)``."""

    def __init__(self, a: Sequence[float], b: Sequence[float], radius: float) -> None:
        self.a = _vec3(a, "capsule a")
        self.b = _vec3(b, "capsule b")
        self.radius = _positive(radius, "capsule radius")
        self._ba = self.b - self.a
        self._baba = float(self._ba @ self._ba)

    def sdf_columns(self, x, y, z):
        ax, ay, az = self.a.tolist()
        bax, bay, baz = self._ba.tolist()
        px, py, pz = x - ax, y - ay, z - az
        if self._baba == 0.0:
            return np.sqrt(px * px + py * py + pz * pz) - self.radius
        h = np.clip((px * bax + py * bay + pz * baz) / self._baba, 0.0, 1.0)
        px -= h * bax
        py -= h * bay
        pz -= h * baz
        return np.sqrt(px * px + py * py + pz * pz) - self.radius

    def bounds(self):
        return np.minimum(self.a, self.b) - self.radius, np.maximum(self.a, self.b) + self.radius

    @property
    def length(self) -> float:
        return math.sqrt(self._baba)

    @property
    def area(self) -> float:
        return 2.0 * math.pi * self.radius * self.length + 4.0 * math.pi * self.radius**2

    @property
    def min_thickness(self) -> float:
        return 2.0 * self.radius

    def sample_surface(self, n, rng):
        r, length = self.radius, self.length
        side = 2.0 * math.pi * r * length
        n_side = rng.binomial(n, side / (side + 4.0 * math.pi * r * r)) if length > 0 else 0
        pts, nrm = [], []
        if n_side:
            u = self._ba / length
            e1, e2 = _perpendicular_frame(u)
            phi = rng.uniform(0.0, 2.0 * math.pi, n_side)
            q = np.cos(phi)[:, None] * e1 + np.sin(phi)[:, None] * e2
            t = rng.uniform(0.0, 1.0, n_side)[:, None]
            pts.append(self.a + t * self._ba + r * q)
            nrm.append(q)
        m = n - n_side
        if m:
            q = _unit_vectors(m, rng)
            # the hemisphere facing away from the segment belongs to the nearer end
            toward_b = (q @ self._ba) >= 0.0
            ends = np.where(toward_b[:, None], self.b, self.a)
            pts.append(ends + r * q)
            nrm.append(q)
        return np.concatenate(pts), np.concatenate(nrm)

    def mirrored_x(self):
        m = np.array([-1.0, 1.0, 1.0])
        return Capsule(self.a * m, self.b * m, self.radius)


class Cylinder(Primitive):
    """Capped (flat-ended) cylinder of ``radius`` whose axis runs from ``a (3,)`` to ``b (3,)``."""

    def __init__(self, a: Sequence[float], b: Sequence[float], radius: float) -> None:
        self.a = _vec3(a, "cylinder a")
        self.b = _vec3(b, "cylinder b")
        self.radius = _positive(radius, "cylinder radius")
        self._ba = self.b - self.a
        self._baba = float(self._ba @ self._ba)
        if self._baba <= 0.0:
            raise ValueError(f"cylinder end points must differ, got a={self.a} b={self.b}")

    def sdf_columns(self, x, y, z):
        ax, ay, az = self.a.tolist()
        bax, bay, baz = self._ba.tolist()
        baba, r = self._baba, self.radius
        px, py, pz = x - ax, y - ay, z - az
        paba = px * bax + py * bay + pz * baz
        # radial distance scaled by baba (exact, avoids a division per point)
        rx = px * baba - bax * paba
        ry = py * baba - bay * paba
        rz = pz * baba - baz * paba
        dx = np.sqrt(rx * rx + ry * ry + rz * rz) - r * baba
        dy = np.abs(paba - 0.5 * baba) - 0.5 * baba
        x2 = dx * dx
        y2 = dy * dy * baba
        inside = np.maximum(dx, dy) < 0.0
        d = np.where(inside, -np.minimum(x2, y2), np.where(dx > 0.0, x2, 0.0) + np.where(dy > 0.0, y2, 0.0))
        return np.sign(d) * np.sqrt(np.abs(d)) / baba

    def bounds(self):
        u = self._ba / math.sqrt(self._baba)
        ext = self.radius * np.sqrt(np.clip(1.0 - u * u, 0.0, None))
        return np.minimum(self.a, self.b) - ext, np.maximum(self.a, self.b) + ext

    @property
    def length(self) -> float:
        return math.sqrt(self._baba)

    @property
    def area(self) -> float:
        return 2.0 * math.pi * self.radius * (self.length + self.radius)

    @property
    def min_thickness(self) -> float:
        return min(2.0 * self.radius, self.length)

    def sample_surface(self, n, rng):
        r, length = self.radius, self.length
        u = self._ba / length
        e1, e2 = _perpendicular_frame(u)
        n_side = rng.binomial(n, length / (length + r))
        pts, nrm = [], []
        if n_side:
            phi = rng.uniform(0.0, 2.0 * math.pi, n_side)
            q = np.cos(phi)[:, None] * e1 + np.sin(phi)[:, None] * e2
            t = rng.uniform(0.0, 1.0, n_side)[:, None]
            pts.append(self.a + t * self._ba + r * q)
            nrm.append(q)
        m = n - n_side
        if m:
            phi = rng.uniform(0.0, 2.0 * math.pi, m)
            rho = r * np.sqrt(rng.uniform(0.0, 1.0, m))
            disk = (rho * np.cos(phi))[:, None] * e1 + (rho * np.sin(phi))[:, None] * e2
            at_b = rng.uniform(0.0, 1.0, m) < 0.5
            pts.append(np.where(at_b[:, None], self.b, self.a) + disk)
            nrm.append(np.where(at_b[:, None], u, -u))
        return np.concatenate(pts), np.concatenate(nrm)

    def mirrored_x(self):
        m = np.array([-1.0, 1.0, 1.0])
        return Cylinder(self.a * m, self.b * m, self.radius)


class RoundCone(Primitive):
    """Tapered capsule: convex hull of a sphere ``radius_a`` at ``a (3,)`` and ``radius_b`` at ``b (3,)``."""

    def __init__(self, a: Sequence[float], b: Sequence[float], radius_a: float, radius_b: float) -> None:
        self.a = _vec3(a, "round cone a")
        self.b = _vec3(b, "round cone b")
        self.radius_a = _positive(radius_a, "round cone radius_a")
        self.radius_b = _positive(radius_b, "round cone radius_b")
        self._ba = self.b - self.a
        self._l2 = float(self._ba @ self._ba)
        if math.sqrt(self._l2) <= abs(self.radius_a - self.radius_b):
            raise ValueError(
                "round cone: one end sphere contains the other "
                f"(|b-a|={math.sqrt(self._l2):g}, radii {self.radius_a:g}, {self.radius_b:g})"
            )

    def sdf_columns(self, x, y, z):
        ax, ay, az = self.a.tolist()
        bax, bay, baz = self._ba.tolist()
        l2, r1, r2 = self._l2, self.radius_a, self.radius_b
        rr = r1 - r2
        a2 = l2 - rr * rr
        il2 = 1.0 / l2
        px, py, pz = x - ax, y - ay, z - az
        yy = px * bax + py * bay + pz * baz
        zz = yy - l2
        qx = px * l2 - bax * yy
        qy = py * l2 - bay * yy
        qz = pz * l2 - baz * yy
        x2 = qx * qx + qy * qy + qz * qz
        y2 = yy * yy * l2
        z2 = zz * zz * l2
        k = math.copysign(1.0, rr) * rr * rr * x2 if rr != 0.0 else np.zeros_like(x2)
        cone = (np.sqrt(x2 * a2 * il2) + yy * rr) * il2 - r1
        near_b = np.sign(zz) * a2 * z2 > k
        near_a = np.sign(yy) * a2 * y2 < k
        out = np.where(near_a, np.sqrt(x2 + y2) * il2 - r1, cone)
        return np.where(near_b, np.sqrt(x2 + z2) * il2 - r2, out)

    def bounds(self):
        lo = np.minimum(self.a - self.radius_a, self.b - self.radius_b)
        hi = np.maximum(self.a + self.radius_a, self.b + self.radius_b)
        return lo, hi

    def _frame(self) -> tuple[float, float, float, np.ndarray]:
        d = math.sqrt(self._l2)
        s = (self.radius_a - self.radius_b) / d  # sine of the half-opening angle
        c = math.sqrt(1.0 - s * s)
        return d, s, c, self._ba / d

    @property
    def area(self) -> float:
        d, s, c, _ = self._frame()
        ra, rb = self.radius_a, self.radius_b
        cap_a = 2.0 * math.pi * ra * ra * (1.0 + s)
        cap_b = 2.0 * math.pi * rb * rb * (1.0 - s)
        return cap_a + cap_b + math.pi * c * c * d * (ra + rb)

    @property
    def min_thickness(self) -> float:
        return 2.0 * min(self.radius_a, self.radius_b)

    def sample_surface(self, n, rng):
        d, s, c, u = self._frame()
        ra, rb = self.radius_a, self.radius_b
        e1, e2 = _perpendicular_frame(u)
        areas = np.array(
            [2.0 * math.pi * ra * ra * (1.0 + s), 2.0 * math.pi * rb * rb * (1.0 - s), math.pi * c * c * d * (ra + rb)]
        )
        n_a, n_b, n_side = rng.multinomial(n, areas / areas.sum())
        pts, nrm = [], []
        for m, center, radius, lo, hi in ((n_a, self.a, ra, -1.0, s), (n_b, self.b, rb, s, 1.0)):
            if m:
                # Archimedes: the axial coordinate of a uniform sphere point is uniform
                w = rng.uniform(lo, hi, m)
                phi = rng.uniform(0.0, 2.0 * math.pi, m)
                rho = np.sqrt(np.clip(1.0 - w * w, 0.0, None))
                q = w[:, None] * u + (rho * np.cos(phi))[:, None] * e1 + (rho * np.sin(phi))[:, None] * e2
                pts.append(center + radius * q)
                nrm.append(q)
        if n_side:
            r1, r2 = ra * c, rb * c  # radii of the two tangent circles
            uu = rng.uniform(0.0, 1.0, n_side)
            # inverse CDF of a density proportional to the ring radius, in the cancellation-free form
            t = uu * (r1 + r2) / (r1 + np.sqrt(r1 * r1 + uu * (r2 * r2 - r1 * r1)))
            phi = rng.uniform(0.0, 2.0 * math.pi, n_side)
            q = c * (np.cos(phi)[:, None] * e1 + np.sin(phi)[:, None] * e2) + s * u
            start = self.a + ra * q
            end = self.b + rb * q
            pts.append(start + t[:, None] * (end - start))
            nrm.append(q)
        return np.concatenate(pts), np.concatenate(nrm)

    def mirrored_x(self):
        m = np.array([-1.0, 1.0, 1.0])
        return RoundCone(self.a * m, self.b * m, self.radius_a, self.radius_b)


class Prism(Primitive):
    """Convex polygon extruded along its normal, optionally rounded: ``(core prism) + ball(radius)``.

    ``polygon (K, 2)``: the convex core polygon in the local x-y plane (any orientation, K >= 3);
    ``half_height``: half the core extrusion along local z (0 allowed when ``radius`` > 0);
    ``radius``: Minkowski rounding, so the solid is ``radius`` larger than the core everywhere;
    ``rotation (3, 3)``: columns are the local axes in world coordinates (world = R @ local + center).
    The SDF is exact: exact 2-D polygon distance, exact extrusion, exact offset of a convex solid.
    """

    def __init__(
        self,
        polygon: np.ndarray,
        half_height: float,
        center: Sequence[float] = (0.0, 0.0, 0.0),
        rotation: np.ndarray | None = None,
        radius: float = 0.0,
    ) -> None:
        poly = np.asarray(polygon, dtype=np.float64)
        if poly.ndim != 2 or poly.shape[1] != 2 or len(poly) < 3 or not np.all(np.isfinite(poly)):
            raise ValueError(f"prism polygon must be a finite (K >= 3, 2) array, got shape {poly.shape}")
        x, y = poly[:, 0], poly[:, 1]
        signed_area = 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))
        if signed_area < 0.0:
            poly = poly[::-1].copy()
        edges = np.roll(poly, -1, axis=0) - poly
        lengths = np.linalg.norm(edges, axis=1)
        if abs(signed_area) <= 0.0 or np.any(lengths <= 0.0):
            raise ValueError("prism polygon is degenerate (zero area or repeated vertices)")
        cross = edges[:, 0] * np.roll(edges, -1, axis=0)[:, 1] - edges[:, 1] * np.roll(edges, -1, axis=0)[:, 0]
        if np.any(cross < -1e-12 * lengths * np.roll(lengths, -1)):
            raise ValueError(f"prism polygon must be convex, got {poly.tolist()}")
        self.polygon = poly
        self.half_height = float(half_height)
        self.radius = float(radius)
        if self.half_height < 0.0 or self.radius < 0.0 or (self.half_height == 0.0 and self.radius == 0.0):
            raise ValueError(
                f"prism needs half_height >= 0 and radius >= 0, not both 0 (got {half_height!r}, {radius!r})"
            )
        self.center = _vec3(center, "prism center")
        self.rotation = _rotation(rotation)
        self._edges = edges
        self._lengths = lengths
        # outward unit normals of the CCW polygon's edges
        self._normals = np.column_stack([edges[:, 1], -edges[:, 0]]) / lengths[:, None]
        self._area2d = abs(signed_area)

    def _local(self, x, y, z):
        return _to_local(self.center, self.rotation, x, y, z)

    def sdf_columns(self, x, y, z):
        lx, ly, lz = self._local(x, y, z)
        plane = None
        seg2 = None
        for (vx, vy), (ex, ey), length, (nx, ny) in zip(
            self.polygon.tolist(), self._edges.tolist(), self._lengths.tolist(), self._normals.tolist()
        ):
            wx = lx - vx
            wy = ly - vy
            d = wx * nx + wy * ny  # signed distance to the edge's line, positive outside
            plane = d if plane is None else np.maximum(plane, d)
            t = np.clip((wx * ex + wy * ey) * (1.0 / (length * length)), 0.0, 1.0)
            wx -= t * ex
            wy -= t * ey
            dd = wx * wx + wy * wy
            seg2 = dd if seg2 is None else np.minimum(seg2, dd)
        # inside a convex polygon the nearest edge line is the nearest boundary point
        d2 = np.where(plane > 0.0, np.sqrt(seg2), plane)
        dz = np.abs(lz) - self.half_height
        inside = np.minimum(np.maximum(d2, dz), 0.0)
        np.maximum(d2, 0.0, out=d2)
        np.maximum(dz, 0.0, out=dz)
        return inside + np.sqrt(d2 * d2 + dz * dz) - self.radius

    def _core_vertices(self) -> np.ndarray:
        """``(2K, 3)`` local vertices of the core prism."""
        k = len(self.polygon)
        top = np.column_stack([self.polygon, np.full(k, self.half_height)])
        bottom = np.column_stack([self.polygon, np.full(k, -self.half_height)])
        return np.concatenate([top, bottom])

    def _to_world(self, local: np.ndarray) -> np.ndarray:
        if self.rotation is not None:
            local = local @ self.rotation.T
        return local + self.center

    def bounds(self):
        world = self._to_world(self._core_vertices())
        return world.min(axis=0) - self.radius, world.max(axis=0) + self.radius

    def _vertex_angles(self) -> np.ndarray:
        """Exterior angle at each vertex (between the normals of the edges meeting there), ``(K,)``."""
        prev = np.roll(self._normals, 1, axis=0)
        cross = prev[:, 0] * self._normals[:, 1] - prev[:, 1] * self._normals[:, 0]
        dot = np.sum(prev * self._normals, axis=1)
        return np.arctan2(cross, dot)

    @property
    def area(self) -> float:
        h, r = self.half_height, self.radius
        perimeter = float(self._lengths.sum())
        return (
            2.0 * self._area2d
            + 2.0 * h * perimeter
            + 4.0 * math.pi * r * h
            + math.pi * r * perimeter
            + 4.0 * math.pi * r * r
        )

    @property
    def min_thickness(self) -> float:
        # polygon width: the smallest over edges of the farthest vertex from the edge's line
        rel = self.polygon[None, :, :] - self.polygon[:, None, :]
        widths = np.max(-np.einsum("ekd,ed->ek", rel, self._normals), axis=1)
        return float(min(2.0 * self.half_height, widths.min())) + 2.0 * self.radius

    def sample_surface(self, n, rng):
        poly, h, r = self.polygon, self.half_height, self.radius
        lengths, normals = self._lengths, self._normals
        angles = self._vertex_angles()
        k = len(poly)
        # fan triangulation for uniform points on the flat caps
        tri_a = np.array([0.5 * abs(np.cross(poly[i] - poly[0], poly[i + 1] - poly[0])) for i in range(1, k - 1)])
        areas = np.concatenate(
            [
                [2.0 * self._area2d],  # top + bottom caps
                2.0 * h * lengths,  # side faces
                2.0 * h * r * angles,  # rounded vertical edges
                0.5 * math.pi * r * lengths * 2.0,  # rounded cap edges, top + bottom
                [4.0 * math.pi * r * r],  # spherical corners
            ]
        )
        counts = rng.multinomial(n, areas / areas.sum())
        pts, nrm = [], []
        m = counts[0]
        if m:
            which = rng.choice(k - 2, size=m, p=tri_a / tri_a.sum())
            u, v = rng.uniform(size=(2, m))
            flip = u + v > 1.0
            u[flip], v[flip] = 1.0 - u[flip], 1.0 - v[flip]
            p2 = poly[0] + u[:, None] * (poly[which + 1] - poly[0]) + v[:, None] * (poly[which + 2] - poly[0])
            s = rng.choice([-1.0, 1.0], size=m)
            pts.append(np.column_stack([p2, s * (h + r)]))
            nrm.append(np.column_stack([np.zeros((m, 2)), s]))
        for i in range(k):
            m = counts[1 + i]
            if m:
                t = rng.uniform(size=m)[:, None]
                p2 = poly[i] + t * self._edges[i] + r * normals[i]
                pts.append(np.column_stack([p2, rng.uniform(-h, h, m)]))
                nrm.append(np.column_stack([np.repeat(normals[i][None], m, axis=0), np.zeros(m)]))
            m = counts[1 + k + i]
            if m:
                prev = normals[i - 1]
                base = math.atan2(prev[1], prev[0])
                phi = base + rng.uniform(0.0, angles[i], m)
                q2 = np.column_stack([np.cos(phi), np.sin(phi)])
                pts.append(np.column_stack([poly[i] + r * q2, rng.uniform(-h, h, m)]))
                nrm.append(np.column_stack([q2, np.zeros(m)]))
            m = counts[1 + 2 * k + i]
            if m:
                t = rng.uniform(size=m)[:, None]
                theta = rng.uniform(0.0, 0.5 * math.pi, m)
                s = rng.choice([-1.0, 1.0], size=m)
                q = np.column_stack([np.cos(theta)[:, None] * normals[i], s * np.sin(theta)])
                base = np.column_stack([poly[i] + t * self._edges[i], s * h])
                pts.append(base + r * q)
                nrm.append(q)
        m = counts[-1]
        if m:
            # a uniform direction's support point is a core vertex: the corner sphere pieces partition S^2
            q = _unit_vectors(m, rng)
            verts = self._core_vertices()
            support = verts[np.argmax(q @ verts.T, axis=1)]
            pts.append(support + r * q)
            nrm.append(q)
        local = np.concatenate(pts)
        normals_out = np.concatenate(nrm)
        if self.rotation is not None:
            normals_out = normals_out @ self.rotation.T
        return self._to_world(local), normals_out

    def mirrored_x(self):
        rot = _MIRROR_X if self.rotation is None else _MIRROR_X @ self.rotation
        return Prism(self.polygon, self.half_height, self.center * np.array([-1.0, 1.0, 1.0]), rot, self.radius)


# ------------------------------------------------------------------------------ function interface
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
