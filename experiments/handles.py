"""Stage 3: the canonical handles (paper Section 3.4) from the canonicalizer's decoded clouds."""

from __future__ import annotations

import numpy as np
import torch

from geometry.sampling import farthest_point_sampling, mirror_partners, symmetric_farthest_point_sampling


def canonical_handles(
    decoded: np.ndarray | torch.Tensor, k: int, start_index: int = 0, mirror_tolerance: float | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Canonical handles from the canonicalizer's decoded clouds (paper Section 3.4).

    decoded `(n, P, 3)`: every shape's decoded points (point j is the same output neuron triplet for
    all shapes). The mean shape is the mean of each output point over the shapes; farthest point
    sampling of k of its points gives indices that every shape's handles share. With
    ``mirror_tolerance`` and a mean shape symmetric about x = 0 to within it, the sampling takes mirror
    pairs together (`geometry.sampling.symmetric_farthest_point_sampling`): a wing tip's handle then has
    its mirror handle, which is what lets an edit propagate to the other side (the sampling then starts at
    the point farthest from the mean shape's centroid instead of `start_index`).
    Returns (indices `(k,)` int64, handles `(n, k, 3)` float32, mean_shape `(P, 3)` float32).
    """
    arr = decoded.detach().cpu().numpy() if isinstance(decoded, torch.Tensor) else np.asarray(decoded)
    if arr.ndim != 3 or arr.shape[-1] != 3 or arr.shape[0] == 0:
        raise ValueError(f"canonical_handles: expected decoded clouds (n, P, 3) with n > 0, got {arr.shape}")
    if not 0 < k <= arr.shape[1]:
        raise ValueError(f"canonical_handles: k={k} must lie in [1, P={arr.shape[1]}]")
    arr = arr.astype(np.float32)
    mean_shape = arr.mean(axis=0)
    partners = mirror_partners(mean_shape, mirror_tolerance) if mirror_tolerance else None
    if partners is not None:  # start at the extremity farthest from the centre, a pair's worth of reach
        start = int(np.argmax(np.linalg.norm(mean_shape - mean_shape.mean(axis=0), axis=1)))
        indices = symmetric_farthest_point_sampling(mean_shape, k, partners, start_index=start)
    else:
        indices = np.asarray(farthest_point_sampling(mean_shape, k, start_index=start_index), dtype=np.int64)
    return indices, arr[:, indices].astype(np.float32), mean_shape.astype(np.float32)
