"""Signed distance to triangle meshes that need not be watertight (ShapeNet's are not).

Sign: the generalised winding number of the whole mesh (libigl's fast winding number by default):
``|w| > 0.5`` is inside. It tolerates holes, self-intersections, overlapping parts and flipped
components, where ray parity and pseudonormals fail.

Distance: the unsigned distance to the mesh *after removing internal faces*. Meshes built from
overlapping closed parts (a wing pushed into a fuselage) carry faces that lie inside the solid; the
plain distance to them is a spurious zero deep inside the shape, which corrupts the SDF near every
junction. A face is internal when the winding number is above 0.5 with the same sign just in front of
it and just behind it. Open sheets (``w`` jumps from about +0.5 to -0.5 across them) and duplicated
opposite faces are kept, so removal is conservative.

On an open mesh of overlapping parts the fast winding number gets the same signs as the exact one in a
fraction of its time, so the fast variant is the default; internal-face removal is what brings the distance
error at such junctions down to the sampling's (figures: docs/experiments/benchmarks.md).
"""

from __future__ import annotations

from typing import Literal

import igl
import numpy as np

__all__ = ["MeshSignedDistance", "mesh_signed_distance", "internal_face_mask", "validate_mesh_arrays"]

SignType = Literal["fast_winding_number", "winding_number"]
_DEFAULT_CHUNK = 65536


def validate_mesh_arrays(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Check and convert a triangle mesh: returns vertices (V, 3) float64 and faces (F, 3) int64.

    Native code must never see bad input (libigl segfaults on out-of-range indices and on
    coordinates around 1e100, and loops or returns garbage on NaN), hence the checks. Vertices that no
    face uses are kept (indices stay valid) but non-finite ones are replaced by a used vertex, so no
    NaN reaches libigl. The zero-area test runs in bounding-box units, so it does not depend on the
    file's scale (1e-30 or 1e30 wide meshes are fine).

    Raises:
        ValueError: wrong shapes, no faces, face indices out of range, NaN/inf coordinates in
            vertices used by a face, coordinates so large that their differences overflow, or only
            zero-area faces.
    """
    v = np.asarray(vertices)
    f = np.asarray(faces)
    if v.ndim != 2 or v.shape[1] != 3:
        raise ValueError(f"vertices must have shape (V, 3), got {v.shape}")
    if f.ndim != 2 or f.shape[1] != 3:
        raise ValueError(f"faces must have shape (F, 3) (triangles), got {f.shape}")
    if v.shape[0] == 0:
        raise ValueError("mesh has no vertices")
    if f.shape[0] == 0:
        raise ValueError("mesh has no faces")
    if not np.issubdtype(f.dtype, np.integer):
        raise ValueError(f"faces must be integer indices, got dtype {f.dtype}")
    if not np.issubdtype(v.dtype, np.number) or np.issubdtype(v.dtype, np.complexfloating):
        raise ValueError(f"vertices must be real numbers, got dtype {v.dtype}")
    if f.min() < 0 or f.max() >= v.shape[0]:
        raise ValueError(f"face indices out of range [0, {v.shape[0]}): min {f.min()}, max {f.max()}")
    v = np.array(v, dtype=np.float64)  # a copy: unused non-finite rows are overwritten below
    f = np.ascontiguousarray(f, dtype=np.int64)
    used = np.unique(f)
    finite = np.isfinite(v).all(axis=1)
    if not np.all(finite[used]):
        bad = int(np.count_nonzero(~finite[used]))
        raise ValueError(f"mesh has NaN or inf coordinates in {bad} of {used.size} used vertices")
    if not np.all(finite):
        v[~finite] = v[used[0]]
    lo, hi = v[used].min(axis=0), v[used].max(axis=0)
    with np.errstate(over="ignore", invalid="ignore"):
        extent = float(np.max(hi - lo))
    if not np.isfinite(extent):
        raise ValueError(f"coordinates too large: the bounding box ({lo.tolist()} to {hi.tolist()}) overflows float64")
    if extent <= 0.0:
        raise ValueError(f"all {f.shape[0]} faces have zero area (every used vertex is the same point)")
    tri = (v[f] - lo) / extent
    area2 = np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    if not np.any(area2 > 0):
        raise ValueError(f"all {f.shape[0]} faces have zero area")
    return v, f


# libigl's fast winding number returns 0 everywhere for meshes about 1e20 wide or 1e-30 small and
# segfaults near 1e100; inside this box the library is exact, outside it meshes are moved into a
# local frame (centre 0, largest side 1) first. Normalised shapes (2 wide) never leave it, so their
# results are bit-identical to calling libigl directly.
_SAFE_MAGNITUDE = 1e4
_SAFE_MIN_EXTENT = 1e-4
# Query points this far from the mesh (in local units, mesh <= _SAFE_MAGNITUDE) are outside: their
# winding number is 0 to machine precision and libigl turns it into NaN.
_FAR = 1e8


def _local_frame(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, float]:
    """(centre (3,), scale) such that (v - centre) / scale is safe for libigl; (0, 1) when v already is."""
    used = vertices[np.unique(faces)]
    lo, hi = used.min(axis=0), used.max(axis=0)
    extent = float(np.max(hi - lo))
    if float(np.abs(used).max()) <= _SAFE_MAGNITUDE and extent >= _SAFE_MIN_EXTENT:
        return np.zeros(3), 1.0
    return 0.5 * (lo + hi), extent


def _to_local(points: np.ndarray, centre: np.ndarray, scale: float) -> np.ndarray:
    if scale == 1.0 and not np.any(centre):
        return points
    return np.ascontiguousarray((points - centre) / scale)


def _as_query(points: np.ndarray) -> np.ndarray:
    p = np.asarray(points)
    if p.ndim != 2 or p.shape[1] != 3:
        raise ValueError(f"points must have shape (N, 3), got {p.shape}")
    if not np.all(np.isfinite(p)):
        raise ValueError("points contain NaN or inf")
    return np.ascontiguousarray(p, dtype=np.float64)


def _winding_number(v: np.ndarray, f: np.ndarray, q: np.ndarray, sign_type: SignType, chunk: int) -> np.ndarray:
    """Winding number (N,) of local-frame queries q (N, 3) for a local-frame mesh (see _local_frame)."""
    fn = igl.fast_winding_number if sign_type == "fast_winding_number" else igl.winding_number
    out = np.zeros(q.shape[0], dtype=np.float64)
    near = np.flatnonzero(np.abs(q).max(axis=1) < _FAR) if q.shape[0] else np.zeros(0, dtype=np.int64)
    q = q if near.size == q.shape[0] else np.ascontiguousarray(q[near])
    for start in range(0, q.shape[0], chunk):
        out[near[start : start + chunk]] = fn(v, f, q[start : start + chunk])
    return out


def internal_face_mask(
    vertices: np.ndarray,
    faces: np.ndarray,
    eps: float | None = None,
    sign_type: SignType = "fast_winding_number",
    chunk_size: int = _DEFAULT_CHUNK,
) -> np.ndarray:
    """Faces lying inside the solid: (F,) bool.

    Tests the winding number at the face centroid pushed by ``eps`` (default 1e-4 x bbox diagonal)
    along +normal and -normal; internal when both exceed 0.5 with the same sign. Zero-area faces
    (no normal) count as internal when their centroid is inside, since they cannot be boundary.
    """
    v, f = validate_mesh_arrays(vertices, faces)
    centre, scale = _local_frame(v, f)
    v = _to_local(v, centre, scale)
    tri = v[f]
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    length = np.linalg.norm(n, axis=1, keepdims=True)
    n = np.divide(n, length, out=np.zeros_like(n), where=length > 0)
    if eps is None:
        eps = 1e-4 * float(np.linalg.norm(np.ptp(v[np.unique(f)], axis=0)))
    centre = tri.mean(axis=1)
    front = _winding_number(v, f, centre + eps * n, sign_type, chunk_size)
    # Only faces whose front is inside can be internal; on a consistently oriented mesh that is just
    # the internal ones, so the back probe runs on few faces (the near-surface probes dominate the cost).
    internal = np.zeros(f.shape[0], dtype=bool)
    candidates = np.flatnonzero(np.abs(front) > 0.5)
    if candidates.size:
        back = _winding_number(v, f, centre[candidates] - eps * n[candidates], sign_type, chunk_size)
        same_side = np.sign(back) == np.sign(front[candidates])
        internal[candidates] = same_side & (np.abs(back) > 0.5)
    return internal


class MeshSignedDistance:
    """Callable signed distance of one mesh; the preprocessing (internal faces, AABB tree) is done once.

    ``MeshSignedDistance(V (V,3), F (F,3))(points (N,3)) -> (N,) float32``, negative inside.
    """

    def __init__(
        self,
        vertices: np.ndarray,
        faces: np.ndarray,
        sign_type: SignType = "fast_winding_number",
        remove_internal: bool = True,
        chunk_size: int = _DEFAULT_CHUNK,
    ) -> None:
        if sign_type not in ("fast_winding_number", "winding_number"):
            raise ValueError(f"sign_type must be 'fast_winding_number' or 'winding_number', got {sign_type!r}")
        if chunk_size < 1:
            raise ValueError(f"chunk_size must be >= 1, got {chunk_size}")
        self.vertices, self.faces = validate_mesh_arrays(vertices, faces)
        self.sign_type: SignType = sign_type
        self.chunk_size = int(chunk_size)
        self._centre, self._scale = _local_frame(self.vertices, self.faces)
        self._local = _to_local(self.vertices, self._centre, self._scale)
        tri = self._local[self.faces]
        nonzero = np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1) > 0
        keep = nonzero.copy()
        if remove_internal:
            internal = internal_face_mask(self.vertices, self.faces, sign_type=sign_type, chunk_size=chunk_size)
            # Keeping everything beats an empty distance mesh (e.g. fully duplicated shells).
            if np.any(keep & ~internal):
                keep &= ~internal
        self.n_internal_faces = int(np.count_nonzero(nonzero & ~keep))
        self.distance_faces = np.ascontiguousarray(self.faces[keep])
        self._tree = igl.AABB()
        self._tree.init(self._local, self.distance_faces)

    def unsigned_distance(self, points: np.ndarray) -> np.ndarray:
        """Distance (N,) float64 of points (N, 3) to the boundary faces."""
        q = _to_local(_as_query(points), self._centre, self._scale)
        out = np.empty(q.shape[0], dtype=np.float64)
        for start in range(0, q.shape[0], self.chunk_size):
            sqrd = self._tree.squared_distance(self._local, self.distance_faces, q[start : start + self.chunk_size])[0]
            out[start : start + self.chunk_size] = np.sqrt(np.maximum(sqrd, 0.0))
        return out if self._scale == 1.0 else out * self._scale

    def winding_number(self, points: np.ndarray) -> np.ndarray:
        """Generalised winding number (N,) float64 of the full mesh at points (N, 3)."""
        q = _to_local(_as_query(points), self._centre, self._scale)
        return _winding_number(self._local, self.faces, q, self.sign_type, self.chunk_size)

    def __call__(self, points: np.ndarray) -> np.ndarray:
        """Signed distance (N,) float32 at points (N, 3); negative inside."""
        q = _as_query(points)
        if q.shape[0] == 0:
            return np.zeros(0, dtype=np.float32)
        d = self.unsigned_distance(q)
        inside = np.abs(self.winding_number(q)) > 0.5
        return np.where(inside, -d, d).astype(np.float32)


def mesh_signed_distance(
    vertices: np.ndarray,
    faces: np.ndarray,
    points: np.ndarray,
    sign_type: SignType = "fast_winding_number",
    remove_internal: bool = True,
    chunk_size: int = _DEFAULT_CHUNK,
) -> np.ndarray:
    """Signed distance (N,) float32 of points (N, 3) to the mesh (V, 3) / (F, 3), robust to open meshes.

    For many queries against one mesh build :class:`MeshSignedDistance` once instead.
    """
    return MeshSignedDistance(vertices, faces, sign_type, remove_internal, chunk_size)(points)
