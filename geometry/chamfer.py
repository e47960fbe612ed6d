"""Chamfer distances between point clouds.

``chamfer_distance`` / ``chamfer_matrix`` are the evaluation metric on numpy clouds (Euclidean, not
squared, summed over both directions, as used for COV/MMD); ``chamfer_squared`` is the differentiable
squared variant for training and ``chamfer_euclidean`` the metric on torch batches.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch
from scipy.spatial import cKDTree

__all__ = [
    "chamfer_distance",
    "chamfer_matrix",
    "chamfer_squared",
    "chamfer_euclidean",
    "nearest_indices",
    "normalize_to_unit_sphere",
    "level_to_ground",
]


def _cloud(points: np.ndarray, name: str) -> np.ndarray:
    array = np.asarray(points, dtype=np.float64)
    if array.ndim != 2 or array.shape[1] != 3:
        raise ValueError(f"{name} must have shape (N, 3), got {array.shape}")
    if array.shape[0] == 0:
        raise ValueError(f"{name} is empty (shape (0, 3))")
    if not np.all(np.isfinite(array)):
        raise ValueError(f"{name} contains NaN or inf coordinates")
    return array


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


def chamfer_matrix(clouds_a: Sequence[np.ndarray], clouds_b: Sequence[np.ndarray]) -> np.ndarray:
    """All pairwise Chamfer distances, ``out[i, j] = chamfer_distance(clouds_a[i], clouds_b[j])``.

    Each cloud's KD-tree is built once. Clouds may have different sizes.

    Args:
        clouds_a: list of (N_i, 3) arrays.
        clouds_b: list of (M_j, 3) arrays.

    Returns:
        (len(clouds_a), len(clouds_b)) float64 matrix.
    """
    if len(clouds_a) == 0 or len(clouds_b) == 0:
        raise ValueError(f"chamfer_matrix needs non-empty lists, got {len(clouds_a)} and {len(clouds_b)} clouds")
    pa = [_cloud(c, f"clouds_a[{i}]") for i, c in enumerate(clouds_a)]
    pb = [_cloud(c, f"clouds_b[{j}]") for j, c in enumerate(clouds_b)]
    trees_a = [cKDTree(c) for c in pa]
    trees_b = [cKDTree(c) for c in pb]
    out = np.empty((len(pa), len(pb)), dtype=np.float64)
    for i, (cloud_a, tree_a) in enumerate(zip(pa, trees_a)):
        for j, (cloud_b, tree_b) in enumerate(zip(pb, trees_b)):
            out[i, j] = _one_way(tree_b, cloud_a) + _one_way(tree_a, cloud_b)
    return out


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
        d = _pairwise_sq(x[i:i + step], y[i:i + step])
        xy.append(d.min(dim=2).indices)  # min() with indices is ~2x faster than argmin() on CPU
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


def normalize_to_unit_sphere(points: np.ndarray) -> np.ndarray:
    """Move the bounding-box centre to the origin and scale so the largest norm is 1.

    Args:
        points: (N, 3).

    Returns:
        (N, 3) float array (float32 input stays float32).
    """
    array = _cloud(points, "points")
    centred = array - 0.5 * (array.min(axis=0) + array.max(axis=0))
    radius = float(np.linalg.norm(centred, axis=1).max())
    if radius <= 0.0:
        raise ValueError("points are all identical; cannot scale to the unit sphere")
    out_dtype = np.asarray(points).dtype if np.issubdtype(np.asarray(points).dtype, np.floating) else np.float64
    return (centred / radius).astype(out_dtype)


def level_to_ground(points: np.ndarray) -> np.ndarray:
    """Translate along z so the lowest point has z = 0.

    Args:
        points: (N, 3).

    Returns:
        (N, 3) float array (float32 input stays float32).
    """
    array = _cloud(points, "points")
    out = array.copy()
    out[:, 2] -= array[:, 2].min()
    out_dtype = np.asarray(points).dtype if np.issubdtype(np.asarray(points).dtype, np.floating) else np.float64
    return out.astype(out_dtype)
