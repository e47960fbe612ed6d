"""The prism: a convex polygon extruded along its normal and optionally rounded (wings, fins, tail planes).

Its SDF is exact: the exact 2-D distance to the convex polygon, extruded exactly along local z, then offset by
the rounding radius (the Minkowski sum of the core prism and a ball). Its surface splits into caps, side
faces, rounded vertical and cap edges and spherical corners, sampled in proportion to their areas.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from geometry.primitives.base import _MIRROR_X, Primitive, _rotation, _to_local, _unit_vectors, _vec3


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
