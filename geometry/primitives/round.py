"""The round primitives: sphere, capsule, capped cylinder and round cone (a tapered capsule).

Each is symmetric about a point or an axis segment `a`-`b`, so its SDF is a distance to that point or
segment in closed form and its surface is sampled as caps (sphere pieces or disks) and a lateral surface
around the segment. The capsule and the cylinder share the segment and its lateral surface (`_Segment`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from geometry.primitives.base import Primitive, _perpendicular_frame, _positive, _unit_vectors, _vec3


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


class _Segment(Primitive):
    """A solid of one ``radius`` around the segment ``a (3,)`` - ``b (3,)``: what the capsule and the cylinder
    share (the segment, its length, the tube of their lateral surface and the mirror image)."""

    kind = "segment"  # names the solid in the errors of its checks

    def __init__(self, a: Sequence[float], b: Sequence[float], radius: float) -> None:
        self.a = _vec3(a, f"{self.kind} a")
        self.b = _vec3(b, f"{self.kind} b")
        self.radius = _positive(radius, f"{self.kind} radius")
        self._ba = self.b - self.a
        self._baba = float(self._ba @ self._ba)

    @property
    def length(self) -> float:
        return math.sqrt(self._baba)

    def _lateral_points(self, m: int, e1: np.ndarray, e2: np.ndarray, rng: np.random.Generator):
        """``m`` area-uniform points ``(m, 3)`` on the tube of ``radius`` around the segment and their outward
        normals ``(m, 3)``; ``e1``, ``e2``: the unit vectors completing the segment's direction to a frame."""
        phi = rng.uniform(0.0, 2.0 * math.pi, m)
        q = np.cos(phi)[:, None] * e1 + np.sin(phi)[:, None] * e2
        t = rng.uniform(0.0, 1.0, m)[:, None]
        return self.a + t * self._ba + self.radius * q, q

    def mirrored_x(self):
        m = np.array([-1.0, 1.0, 1.0])
        return type(self)(self.a * m, self.b * m, self.radius)


class Capsule(_Segment):
    """All points within ``radius`` of the segment ``a (3,)`` - ``b (3,)``."""

    kind = "capsule"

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
            e1, e2 = _perpendicular_frame(self._ba / length)
            p, q = self._lateral_points(n_side, e1, e2, rng)
            pts.append(p)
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


class Cylinder(_Segment):
    """Capped (flat-ended) cylinder of ``radius`` whose axis runs from ``a (3,)`` to ``b (3,)``."""

    kind = "cylinder"

    def __init__(self, a: Sequence[float], b: Sequence[float], radius: float) -> None:
        super().__init__(a, b, radius)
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
            p, q = self._lateral_points(n_side, e1, e2, rng)
            pts.append(p)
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
