"""Point sampling: farthest-point sampling, mesh surface samples, SDF query positions."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import trimesh

__all__ = [
    "farthest_point_sampling",
    "sample_mesh_surface",
    "uniform_positions",
    "near_surface_positions",
]


def as_points(points: np.ndarray, name: str) -> np.ndarray:
    """(N, 3) finite, non-empty points as float64; ValueError naming `name` otherwise."""
    array = np.asarray(points)
    if array.ndim != 2 or array.shape[1] != 3:
        raise ValueError(f"{name} must have shape (N, 3), got {array.shape}")
    if array.shape[0] == 0:
        raise ValueError(f"{name} is empty (shape (0, 3))")
    if not np.all(np.isfinite(array)):
        raise ValueError(f"{name} contains NaN or inf coordinates")
    return array.astype(np.float64, copy=False)


def _count(n: int, name: str = "n") -> int:
    if isinstance(n, bool) or int(n) != n or int(n) < 1:
        raise ValueError(f"{name} must be a positive integer, got {n!r}")
    return int(n)


def farthest_point_sampling(points: np.ndarray, k: int, start_index: int = 0) -> np.ndarray:
    """Greedy farthest-point sampling.

    Starts at ``start_index``; each next index is the point whose distance to the already chosen set
    is largest (ties: lowest index), so the result is deterministic. Chosen points are excluded even
    when duplicates make every remaining distance zero, so the ``k`` indices are always distinct.

    Args:
        points: (N, 3).
        k: number of indices, 1 <= k <= N.
        start_index: first chosen index.

    Returns:
        (k,) int64 indices into ``points``.
    """
    pts = as_points(points, "points")
    n = pts.shape[0]
    k = _count(k, "k")
    if k > n:
        raise ValueError(f"k={k} exceeds the number of points N={n}")
    if not 0 <= int(start_index) < n:
        raise ValueError(f"start_index={start_index} is out of range for N={n} points")
    chosen = np.empty(k, dtype=np.int64)
    chosen[0] = int(start_index)
    # Squared distances order the same as distances; min-distance to the chosen set, -1 once chosen.
    nearest = np.sum((pts - pts[chosen[0]]) ** 2, axis=1)
    nearest[chosen[0]] = -1.0
    for i in range(1, k):
        nxt = int(np.argmax(nearest))
        chosen[i] = nxt
        # Already chosen entries hold -1, which the minimum keeps.
        np.minimum(nearest, np.sum((pts - pts[nxt]) ** 2, axis=1), out=nearest)
        nearest[nxt] = -1.0
    return chosen


def mirror_partners(points: np.ndarray, tolerance: float) -> np.ndarray | None:
    """For a cloud symmetric about the plane x = 0: each point's partner index (the point nearest to its
    mirror image; itself for points within ``tolerance`` of the plane), or None when some mirror image
    has no point within ``tolerance`` (the cloud is not symmetric). points (N, 3) -> (N,) int64 or None."""
    from scipy.spatial import cKDTree

    pts = as_points(points, "points")
    dist, partner = cKDTree(pts).query(pts * np.array([-1.0, 1.0, 1.0]))
    if float(dist.max()) > tolerance:
        return None
    partner = np.asarray(partner, dtype=np.int64)
    on_plane = np.abs(pts[:, 0]) <= tolerance
    partner[on_plane] = np.nonzero(on_plane)[0]
    return partner


def symmetric_farthest_point_sampling(
    points: np.ndarray, k: int, partners: np.ndarray, start_index: int = 0
) -> np.ndarray:
    """Farthest-point sampling that takes points together with their mirror partners.

    Like :func:`farthest_point_sampling`, but a chosen point whose partner (``partners``, from
    :func:`mirror_partners`) is another point brings the partner in too, so the k indices form mirror
    pairs and points on the mirror plane (their own partner). When one index is left and the farthest
    point is half of a pair, the farthest point on the plane is taken instead (or the pair is cut).
    Returns (k,) int64 indices.
    """
    pts = as_points(points, "points")
    n = pts.shape[0]
    k = _count(k, "k")
    partners = np.asarray(partners, dtype=np.int64)
    if k > n or partners.shape != (n,):
        raise ValueError(f"k={k} must not exceed N={n} and partners must have shape ({n},), got {partners.shape}")
    chosen: list[int] = []
    nearest = np.full(n, np.inf)

    def take(i: int) -> None:
        chosen.append(i)
        np.minimum(nearest, np.sum((pts - pts[i]) ** 2, axis=1), out=nearest)
        nearest[i] = -1.0

    nxt = int(start_index)
    while len(chosen) < k:
        if len(chosen):
            nxt = int(np.argmax(nearest))
            if partners[nxt] != nxt and len(chosen) == k - 1:
                on_plane = np.nonzero((partners == np.arange(n)) & (nearest >= 0))[0]
                if len(on_plane):
                    nxt = int(on_plane[np.argmax(nearest[on_plane])])
        take(nxt)
        if partners[nxt] != nxt and len(chosen) < k and nearest[partners[nxt]] >= 0:
            take(int(partners[nxt]))
    return np.asarray(chosen, dtype=np.int64)


def sample_mesh_surface(mesh: trimesh.Trimesh, n: int, seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Area-weighted uniform samples on a triangle mesh's surface.

    Args:
        mesh: triangle mesh with at least one face of positive area.
        n: number of samples.
        seed: RNG seed (same seed, same samples).

    Returns:
        points (n, 3) float32, normals (n, 3) float32 (the sampled faces' unit normals),
        face_index (n,) int64.
    """
    n = _count(n)
    if not isinstance(mesh, trimesh.Trimesh):
        raise ValueError(f"mesh must be a trimesh.Trimesh, got {type(mesh).__name__}")
    if len(mesh.faces) == 0:
        raise ValueError("mesh has no faces; cannot sample its surface")
    if not np.isfinite(mesh.area) or mesh.area <= 0.0:
        raise ValueError(f"mesh surface area is {mesh.area}; cannot sample its surface")
    points, face_index = trimesh.sample.sample_surface(mesh, n, seed=seed)
    face_index = np.asarray(face_index, dtype=np.int64)
    normals = np.asarray(mesh.face_normals, dtype=np.float64)[face_index]
    return points.astype(np.float32), normals.astype(np.float32), face_index


def uniform_positions(n: int, seed: int, bound: float = 1.1) -> np.ndarray:
    """Uniform random positions in the cube [-bound, bound]^3; returns (n, 3) float32."""
    n = _count(n)
    if not np.isfinite(bound) or bound <= 0:
        raise ValueError(f"bound must be a positive finite number, got {bound}")
    rng = np.random.default_rng(seed)
    return rng.uniform(-bound, bound, size=(n, 3)).astype(np.float32)


def near_surface_positions(
    surface_points: np.ndarray,
    n: int,
    seed: int,
    sigmas: Sequence[float] = (0.05, 0.0158),
) -> np.ndarray:
    """Surface points perturbed by isotropic Gaussian noise (DeepSDF-style near-surface samples).

    The ``n`` outputs are split as evenly as possible over the scales in ``sigmas`` (standard
    deviations; the defaults are DeepSDF's variances 0.0025 and 0.00025). Each output picks a random
    surface point (with replacement).

    Args:
        surface_points: (M, 3).
        n: number of positions.
        seed: RNG seed.
        sigmas: noise standard deviations, one group per entry.

    Returns:
        (n, 3) float32 positions, grouped by sigma in the order given.
    """
    surface = as_points(surface_points, "surface_points")
    n = _count(n)
    sigma_arr = np.asarray(list(sigmas), dtype=np.float64)
    if sigma_arr.ndim != 1 or sigma_arr.size == 0 or np.any(~np.isfinite(sigma_arr)) or np.any(sigma_arr < 0):
        raise ValueError(f"sigmas must be a non-empty list of non-negative numbers, got {sigmas!r}")
    rng = np.random.default_rng(seed)
    counts = np.full(sigma_arr.size, n // sigma_arr.size)
    counts[: n % sigma_arr.size] += 1
    per_point_sigma = np.repeat(sigma_arr, counts)[:, None]
    picks = rng.integers(0, surface.shape[0], size=n)
    noise = rng.standard_normal((n, 3)) * per_point_sigma
    return (surface[picks] + noise).astype(np.float32)
