"""The box, optionally rounded and rotated: the planks, seats, table tops and car bodies of the collections.

Its SDF is the exact distance to a box of `half_extents - radius` minus `radius` (Inigo Quilez's rounded box),
and its surface splits into flat faces, quarter-cylinder edges and sphere-octant corners, sampled in
proportion to their areas.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from geometry.primitives.base import _MIRROR_X, Primitive, _rotation, _to_local, _unit_vectors, _vec3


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
