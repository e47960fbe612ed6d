"""Chamfer distances between point clouds.

``chamfer_distance`` / ``chamfer_matrix`` are the evaluation metric on numpy clouds (Euclidean, not
squared, summed over both directions, as used for COV/MMD; the matrix on KD-trees or, on a GPU, batched
torch.cdist); ``chamfer_squared`` is the differentiable
squared variant for training and ``chamfer_euclidean`` the metric on torch batches.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch
from scipy.spatial import cKDTree

from geometry.sampling import as_points as _cloud

__all__ = [
    "chamfer_distance",
    "unit_sphere_chamfer_x100",
    "chamfer_matrix",
    "chamfer_squared",
    "chamfer_euclidean",
    "nearest_indices",
    "unit_sphere_frame",
    "normalize_to_unit_sphere",
    "level_to_ground",
]


def _one_way(tree: cKDTree, query: np.ndarray) -> float:
    distances, _ = tree.query(query, k=1, workers=-1)
    return float(np.mean(distances))


def chamfer_distance(a: np.ndarray, b: np.ndarray) -> float:
    """Symmetric Euclidean Chamfer distance.

    ``mean_{p in a} min_{q in b} |p - q| + mean_{q in b} min_{p in a} |q - p|``.

    Args:
        a: (N, 3) points.
        b: (M, 3) points.
    """
    pa, pb = _cloud(a, "a"), _cloud(b, "b")
    return _one_way(cKDTree(pb), pa) + _one_way(cKDTree(pa), pb)


def unit_sphere_chamfer_x100(a: np.ndarray, b: np.ndarray) -> float:
    """100 x :func:`chamfer_distance` of two clouds (N, 3), (M, 3), each first moved into its own unit
    sphere (:func:`normalize_to_unit_sphere`): the reconstruction Chamfer the evaluation reports."""
    pa = normalize_to_unit_sphere(np.asarray(a, dtype=np.float64))
    pb = normalize_to_unit_sphere(np.asarray(b, dtype=np.float64))
    return 100.0 * chamfer_distance(pa, pb)


#: Distances one torch block of the GPU backend holds (pairs x N x M).
_TORCH_PAIR_POINTS = 1 << 27


def _matrix_kdtree(pa: list[np.ndarray], pb: list[np.ndarray]) -> np.ndarray:
    """One KD-tree per cloud, each queried once with ALL clouds of the other side stacked, so the Python
    loop runs len(pa) + len(pb) times, not len(pa) * len(pb). Clouds may have different sizes."""
    out = np.zeros((len(pa), len(pb)), dtype=np.float64)
    flat_a, flat_b = np.concatenate(pa), np.concatenate(pb)
    starts_a = np.cumsum([0] + [len(c) for c in pa[:-1]])
    starts_b = np.cumsum([0] + [len(c) for c in pb[:-1]])
    sizes_a = np.array([len(c) for c in pa], dtype=np.float64)
    sizes_b = np.array([len(c) for c in pb], dtype=np.float64)
    for j, cloud in enumerate(pb):  # every a -> b_j at once
        d, _ = cKDTree(cloud).query(flat_a, k=1, workers=-1)
        out[:, j] += np.add.reduceat(d, starts_a) / sizes_a
    for i, cloud in enumerate(pa):  # every b -> a_i at once
        d, _ = cKDTree(cloud).query(flat_b, k=1, workers=-1)
        out[i, :] += np.add.reduceat(d, starts_b) / sizes_b
    return out


def _matrix_torch(pa: list[np.ndarray], pb: list[np.ndarray], device: torch.device) -> np.ndarray:
    """Batched torch.cdist over blocks of (a_i, b_j) pairs (for GPUs); equal sizes within each list."""
    for name, clouds in (("clouds_a", pa), ("clouds_b", pb)):
        if len({len(c) for c in clouds}) != 1:
            raise ValueError(
                f"{name}: the torch backend needs clouds of one size, got {sorted({len(c) for c in clouds})}"
            )
    ta = torch.as_tensor(np.stack(pa), dtype=torch.float32, device=device)
    tb = torch.as_tensor(np.stack(pb), dtype=torch.float32, device=device)
    na, n = ta.shape[:2]
    nb, m = tb.shape[:2]
    out = torch.zeros(na, nb, dtype=torch.float64, device=device)
    per_block = max(1, _TORCH_PAIR_POINTS // (n * m))
    rows = max(1, per_block // nb) if per_block >= nb else 1
    cols = nb if per_block >= nb else per_block
    for i0 in range(0, na, rows):
        for j0 in range(0, nb, cols):
            xa = ta[i0 : i0 + rows]
            xb = tb[j0 : j0 + cols]
            d = torch.cdist(
                xa[:, None].expand(-1, xb.shape[0], -1, -1).reshape(-1, n, 3),
                xb[None].expand(xa.shape[0], -1, -1, -1).reshape(-1, m, 3),
            )  # (pairs, n, m)
            value = d.min(dim=2).values.mean(dim=1) + d.min(dim=1).values.mean(dim=1)
            out[i0 : i0 + xa.shape[0], j0 : j0 + xb.shape[0]] = value.reshape(xa.shape[0], xb.shape[0]).double()
    return out.cpu().numpy()


def chamfer_matrix(
    clouds_a: Sequence[np.ndarray],
    clouds_b: Sequence[np.ndarray],
    backend: str = "auto",
    device: torch.device | str | None = None,
) -> np.ndarray:
    """All pairwise Chamfer distances, ``out[i, j] = chamfer_distance(clouds_a[i], clouds_b[j])``.

    Args:
        clouds_a: list of (N_i, 3) arrays.
        clouds_b: list of (M_j, 3) arrays.
        backend: "kdtree" (CPU, any sizes), "torch" (batched cdist on `device`, equal sizes within each
            list) or "auto" (torch when `device` is a CUDA device, KD-trees otherwise).
        device: where the torch backend runs (None: CUDA if available, else the CPU).

    Returns:
        (len(clouds_a), len(clouds_b)) float64 matrix.
    """
    if len(clouds_a) == 0 or len(clouds_b) == 0:
        raise ValueError(f"chamfer_matrix needs non-empty lists, got {len(clouds_a)} and {len(clouds_b)} clouds")
    if backend not in ("auto", "kdtree", "torch"):
        raise ValueError(f"backend must be 'auto', 'kdtree' or 'torch', got {backend!r}")
    pa = [_cloud(c, f"clouds_a[{i}]") for i, c in enumerate(clouds_a)]
    pb = [_cloud(c, f"clouds_b[{j}]") for j, c in enumerate(clouds_b)]
    target = (
        torch.device(device) if device is not None else torch.device("cuda" if torch.cuda.is_available() else "cpu")
    )
    if backend == "auto":
        backend = "torch" if target.type == "cuda" else "kdtree"
    if backend == "kdtree":
        return _matrix_kdtree(pa, pb)
    return _matrix_torch(pa, pb, target)


def _check_batches(x: torch.Tensor, y: torch.Tensor) -> None:
    if x.ndim != 3 or y.ndim != 3 or x.shape[-1] != 3 or y.shape[-1] != 3:
        raise ValueError(f"Chamfer expects x (B, N, 3) and y (B, M, 3), got {tuple(x.shape)} and {tuple(y.shape)}")
    if x.shape[0] != y.shape[0]:
        raise ValueError(f"Chamfer: batch sizes differ: x has {x.shape[0]}, y has {y.shape[0]}")
    if x.shape[1] == 0 or y.shape[1] == 0:
        raise ValueError(f"Chamfer: empty point sets: x {tuple(x.shape)}, y {tuple(y.shape)}")


def _pairwise_sq(x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
    """Squared distances `(B, N, M)` between x `(B, N, 3)` and y `(B, M, 3)` in float32."""
    x, y = x.float(), y.float()
    d = (x * x).sum(-1, keepdim=True) - 2 * x @ y.transpose(1, 2) + (y * y).sum(-1).unsqueeze(1)
    return d.clamp_min(0.0)


@torch.no_grad()
def nearest_indices(x: torch.Tensor, y: torch.Tensor, max_elements: int = 1 << 24) -> tuple[torch.Tensor, torch.Tensor]:
    """For x `(B, N, 3)`, y `(B, M, 3)`: index of each x's nearest y `(B, N)` and each y's nearest x
    `(B, M)`, computed without autograd in batch chunks of at most `max_elements` distances."""
    b, n, m = x.shape[0], x.shape[1], y.shape[1]
    step = max(1, max_elements // max(1, n * m))
    xy, yx = [], []
    for i in range(0, b, step):
        d = _pairwise_sq(x[i : i + step], y[i : i + step])
        xy.append(
            d.min(dim=2).indices
        )  # min() with indices: faster than argmin() on CPU (docs/experiments/benchmarks.md)
        yx.append(d.min(dim=1).indices)
    return torch.cat(xy), torch.cat(yx)


def _gather_sq(a: torch.Tensor, b: torch.Tensor, idx: torch.Tensor) -> torch.Tensor:
    """|a_i - b_idx(i)|^2 `(B, N)` for a `(B, N, 3)`, b `(B, M, 3)`, idx `(B, N)`."""
    nn = torch.gather(b.float(), 1, idx.unsqueeze(-1).expand(-1, -1, 3))
    return ((a.float() - nn) ** 2).sum(-1)


def chamfer_squared(x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
    """Training Chamfer: mean_x min_y |x-y|^2 + mean_y min_x |y-x|^2. x `(B, N, 3)`, y `(B, M, 3)` -> `(B,)`.

    The nearest neighbours are found without autograd; the loss is then recomputed on the matched pairs,
    which has the same value and gradient as differentiating through the min, without the `(B, N, M)`
    backward (the expensive part on a CPU).
    """
    _check_batches(x, y)
    i_xy, i_yx = nearest_indices(x, y)
    return _gather_sq(x, y, i_xy).mean(dim=1) + _gather_sq(y, x, i_yx).mean(dim=1)


def chamfer_euclidean(x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
    """The paper's evaluation Chamfer: mean Euclidean nearest distance both ways (not squared).

    x `(B, N, 3)`, y `(B, M, 3)` -> `(B,)`.
    """
    _check_batches(x, y)
    i_xy, i_yx = nearest_indices(x, y)
    return _gather_sq(x, y, i_xy).sqrt().mean(dim=1) + _gather_sq(y, x, i_yx).sqrt().mean(dim=1)


def unit_sphere_frame(points: np.ndarray) -> tuple[np.ndarray, float]:
    """The frame `normalize_to_unit_sphere` moves `points (N, 3)` into: (centre (3,), radius), the bounding-box
    centre and the largest distance from it (float64), so other geometry can be moved into the same frame."""
    array = _cloud(points, "points")
    centre = 0.5 * (array.min(axis=0) + array.max(axis=0))
    return centre, float(np.linalg.norm(array - centre, axis=1).max())


def normalize_to_unit_sphere(points: np.ndarray) -> np.ndarray:
    """`points (N, 3)` with the bounding-box centre moved to the origin and scaled so the largest norm is 1,
    as a float array of the input's float dtype (float32 stays float32); `unit_sphere_frame` is the frame."""
    centre, radius = unit_sphere_frame(points)
    if radius <= 0.0:
        raise ValueError("points are all identical; cannot scale to the unit sphere")
    return _like(points, (_cloud(points, "points") - centre) / radius)


def _like(points: np.ndarray, out: np.ndarray) -> np.ndarray:
    """`out` in the float dtype of the input `points` (float64 for integer input)."""
    dtype = np.asarray(points).dtype
    return out.astype(dtype if np.issubdtype(dtype, np.floating) else np.float64)


def level_to_ground(points: np.ndarray) -> np.ndarray:
    """Translate along z so the lowest point has z = 0.

    Args:
        points: (N, 3).

    Returns:
        (N, 3) float array (float32 input stays float32).
    """
    array = _cloud(points, "points")
    return _like(points, array - np.array([0.0, 0.0, array[:, 2].min()]))
