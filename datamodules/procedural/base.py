"""Procedural shapes: unions of labelled convex primitives with exact SDFs, normalised to the paper's frame.

A family builder places primitives in its own raw units; ``ProceduralShape`` then computes the union's
exact bounding box from the primitives' analytic bounds and applies the project's normalisation
(centred in x and y, largest bounding-box side 2, lowest point on the ground plane ``z = ground_z``):

    p_norm = scale * p_raw + offset,      sdf_norm(p) = scale * sdf_raw((p - offset) / scale).

Axis conventions shared by all families: z up; every shape is mirror-symmetric about the x = 0 plane
(x is the left/right axis: wing span, seat/table/car width); y is the front/back axis (airplanes fly
toward +y, cars drive toward +y, chairs face -y with their back at +y).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from geometry.marching_cubes import extract_mesh
from geometry.normalize import fit_normalization
from geometry.primitives import Primitive

__all__ = ["Part", "ProceduralShape", "Family", "PartList"]


@dataclass(frozen=True)
class Part:
    """One labelled primitive of a shape (raw coordinates)."""

    label: int
    primitive: Primitive

    @property
    def area(self) -> float:
        return self.primitive.area

    def sdf(self, points: np.ndarray) -> np.ndarray:
        """Raw-space SDF at ``points (N, 3)`` -> ``(N,)``."""
        return self.primitive.sdf(points)

    def sample_surface(self, n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        """``n`` raw-space surface points ``(n, 3)`` and normals ``(n, 3)`` of this primitive alone."""
        return self.primitive.sample_surface(n, rng)


class PartList:
    """Small builder used by the families: collects parts, adds mirror twins across x = 0."""

    def __init__(self, label_names: list[str]) -> None:
        self.label_names = label_names
        self.parts: list[Part] = []

    def add(self, label: str, primitive: Primitive) -> Primitive:
        self.parts.append(Part(self.label_names.index(label), primitive))
        return primitive

    def add_mirrored(self, label: str, primitive: Primitive) -> Primitive:
        """Add ``primitive`` (placed at x > 0) and its mirror image at x < 0."""
        self.add(label, primitive)
        self.add(label, primitive.mirrored_x())
        return primitive


class ProceduralShape:
    """An exact-SDF shape made of labelled primitives, in normalised coordinates.

    Attributes: ``family`` (str), ``label_names`` (list[str]), ``params`` (dict of the continuous and
    discrete parameters, JSON-serialisable), ``ground_z`` (float), ``normalization``
    (``geometry.normalize.Normalization``: ``p_norm = scale * p_raw + offset``, also as ``scale`` and
    ``offset (3,)``), ``parts`` (list[Part], raw coordinates).
    """

    def __init__(
        self,
        family: str,
        label_names: list[str],
        parts: list[Part],
        params: dict[str, Any],
        ground_z: float = -1.0,
    ) -> None:
        if not parts:
            raise ValueError(f"procedural shape of family {family!r} has no parts")
        for part in parts:
            if not 0 <= part.label < len(label_names):
                raise ValueError(f"part label {part.label} outside label_names {label_names} of family {family!r}")
        self.family = family
        self.label_names = list(label_names)
        self.parts = list(parts)
        self.params = dict(params)
        self.ground_z = float(ground_z)
        lows, highs = zip(*(p.primitive.bounds() for p in self.parts))
        self.raw_bbox_min = np.min(np.stack(lows), axis=0)
        self.raw_bbox_max = np.max(np.stack(highs), axis=0)
        size = self.raw_bbox_max - self.raw_bbox_min
        if not np.all(np.isfinite(size)) or size.max() <= 0.0:
            raise ValueError(f"procedural shape of family {family!r} has a degenerate bounding box {size}")
        self.normalization = fit_normalization(self.raw_bbox_min, self.raw_bbox_max, self.ground_z)
        self.scale = self.normalization.scale
        self.offset = self.normalization.offset
        self._labels = np.array([p.label for p in self.parts], dtype=np.int64)
        self._areas = np.array([p.area for p in self.parts])

    # ----------------------------------------------------------------------------- normalisation
    @property
    def bbox(self) -> tuple[np.ndarray, np.ndarray]:
        """Exact normalised bounding box ``(lo (3,), hi (3,))``."""
        return self.to_normalized(self.raw_bbox_min), self.to_normalized(self.raw_bbox_max)

    def to_normalized(self, raw_points: np.ndarray) -> np.ndarray:
        """Raw ``(..., 3)`` -> normalised ``(..., 3)``."""
        return np.asarray(raw_points) * self.scale + self.offset

    def to_raw(self, points: np.ndarray) -> np.ndarray:
        """Normalised ``(..., 3)`` -> raw ``(..., 3)``."""
        return (np.asarray(points) - self.offset) / self.scale

    @property
    def min_feature_size(self) -> float:
        """Thinnest primitive extent in normalised units (what a marching-cubes grid must resolve)."""
        return self.scale * min(p.primitive.min_thickness for p in self.parts)

    # ------------------------------------------------------------------------------------ queries
    def _raw_columns(self, points: np.ndarray, dtype: type) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        p = np.asarray(points)
        if p.ndim != 2 or p.shape[1] != 3:
            raise ValueError(f"points must have shape (N, 3), got {p.shape}")
        pt = np.ascontiguousarray(p.T, dtype=dtype)
        inv = 1.0 / self.scale
        ox, oy, oz = self.offset.tolist()
        return (pt[0] - ox) * inv, (pt[1] - oy) * inv, (pt[2] - oz) * inv

    def sdf(self, points: np.ndarray, dtype: type = np.float32) -> np.ndarray:
        """Exact union SDF at normalised ``points (N, 3)`` -> ``(N,)`` of ``dtype``.

        float32 (the default) runs several times faster than float64 (docs/experiments/benchmarks.md) and
        is accurate to ~1e-6, far below any sampling or meshing resolution; pass ``dtype=np.float64`` for exact checks.
        """
        x, y, z = self._raw_columns(points, dtype)
        out = self.parts[0].primitive.sdf_columns(x, y, z)
        for part in self.parts[1:]:
            np.minimum(out, part.primitive.sdf_columns(x, y, z), out=out)
        out *= self.scale
        return out.astype(dtype, copy=False)

    def part_sdfs(self, points: np.ndarray, dtype: type = np.float64) -> np.ndarray:
        """Per-primitive normalised SDFs at ``points (N, 3)`` -> ``(n_parts, N)``."""
        x, y, z = self._raw_columns(points, dtype)
        return np.stack([p.primitive.sdf_columns(x, y, z) for p in self.parts]) * self.scale

    def labels(self, points: np.ndarray) -> np.ndarray:
        """Label index (into ``label_names``) of the part with the smallest SDF at ``points (N, 3)`` -> ``(N,)`` int64."""
        x, y, z = self._raw_columns(points, np.float32)
        best = self.parts[0].primitive.sdf_columns(x, y, z)
        which = np.zeros(best.shape, dtype=np.int64)
        for i, part in enumerate(self.parts[1:], start=1):
            d = part.primitive.sdf_columns(x, y, z)
            closer = d < best
            which[closer] = i
            np.minimum(best, d, out=best)
        return self._labels[which]

    def sample_surface(self, n: int, seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Area-uniform exact points on the union's surface.

        Each primitive's own surface is sampled by area; a point is kept when no other primitive
        contains it (it then lies on the union's boundary and its primitive is the SDF argmin), and
        the kept points are thinned to exactly ``n`` at random, which keeps the distribution uniform.

        Returns ``points (n, 3)`` float32, unit ``normals (n, 3)`` float32 (analytic, outward) and
        ``labels (n,)`` int64.
        """
        if int(n) != n or n < 1:
            raise ValueError(f"number of surface samples must be a positive integer, got {n!r}")
        n = int(n)
        rng = np.random.default_rng(seed)
        probs = self._areas / self._areas.sum()
        kept_p, kept_n, kept_l = [], [], []
        total, acceptance = 0, 0.7
        for _ in range(50):
            m = int(math.ceil((n - total) / max(acceptance, 0.05) * 1.15)) + 64
            counts = rng.multinomial(m, probs)
            pts, nrm, owner = [], [], []
            for i, c in enumerate(counts):
                if c:
                    p, q = self.parts[i].primitive.sample_surface(int(c), rng)
                    pts.append(p)
                    nrm.append(q)
                    owner.append(np.full(int(c), i))
            p = np.concatenate(pts)
            q = np.concatenate(nrm)
            own = np.concatenate(owner)
            x, y, z = np.ascontiguousarray(p.T)
            ok = np.ones(len(p), dtype=bool)
            for j, part in enumerate(self.parts):
                others = own != j
                # strictly inside another primitive means hidden; touching (== 0) still lies on the union surface
                ok &= ~others | (part.primitive.sdf_columns(x, y, z) >= 0.0)
            acceptance = max(ok.mean(), 1e-3)
            kept_p.append(p[ok])
            kept_n.append(q[ok])
            kept_l.append(self._labels[own[ok]])
            total += int(ok.sum())
            if total >= n:
                break
        else:
            raise ValueError(f"could not sample {n} surface points of {self.family} shape {self.params}")
        p = np.concatenate(kept_p)
        q = np.concatenate(kept_n)
        lab = np.concatenate(kept_l)
        pick = rng.choice(len(p), size=n, replace=False)
        points = self.to_normalized(p[pick]).astype(np.float32)
        normals = q[pick]
        normals = (normals / np.linalg.norm(normals, axis=1, keepdims=True)).astype(np.float32)
        return points, normals, lab[pick]

    def mesh(self, resolution: int = 128):
        """Marching-cubes mesh (``trimesh.Trimesh``) of the normalised SDF over [-1.1, 1.1]^3."""
        return extract_mesh(self.sdf, resolution=resolution)

    def __repr__(self) -> str:
        return f"ProceduralShape(family={self.family!r}, parts={len(self.parts)}, params={self.params})"


@dataclass(frozen=True)
class Family:
    """A procedural family: its part labels, its ground plane, a builder ``rng -> (parts, params)`` and the
    parts the segmentation protocol scores (``segmentation_parts``: the paper's part names of this class in
    its order, e.g. airplanes' body, wing, tail with the engines merged into one of them; empty: the
    family's own labels, as many parts as it has)."""

    name: str
    label_names: list[str]
    ground_z: float
    build: Callable[..., tuple[list[Part], dict[str, Any]]] = field(repr=False)
    segmentation_parts: tuple[str, ...] = ()
    #: Designs ``build(rng, design)`` also makes, each far from the common ones (`data.rare_share`).
    rare_designs: tuple[str, ...] = ()
    #: The generator's version: raise it with every change that changes the family's shapes, so the caches and
    #: the stage keys an older generator made go stale. Version 1 enters neither (they predate the field).
    version: int = 1
    #: The horizontal axis the shapes point along in the normalised frame ("y", "-y", ...; None: no front, as
    #: tables), so a user's mesh can be turned to face the same way (`geometry.axes.up_rotation`).
    forward: str | None = None

    def make(
        self, rng: np.random.Generator, extra_params: dict[str, Any] | None = None, design: str | None = None
    ) -> ProceduralShape:
        """One shape; ``design`` names one of ``rare_designs`` (None: the common design)."""
        if design is None:
            parts, params = self.build(rng)
        elif design in self.rare_designs:
            parts, params = self.build(rng, design)
        else:
            raise ValueError(f"{self.name} has no design {design!r}; its rare designs are {list(self.rare_designs)}")
        if extra_params:
            params = {**extra_params, **params}
        return ProceduralShape(self.name, self.label_names, parts, params, self.ground_z)
