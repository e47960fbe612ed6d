"""Fit corresponding point clouds to shapes' surfaces, keeping the correspondence (pure functions on arrays).

The canonicalizer's decoded clouds correspond across shapes (point j lies in the same part of every
shape) but stay near the collection's mean shape where the network underfits: a wide airplane's
wing-tip point falls short of its tip. `refine_correspondences` deforms every cloud toward its own
surface by minimising the squared Chamfer distance to the surface plus a smoothness term on the
displacement (the same kNN graph of the mean cloud for every shape), so points slide along with their
neighbours instead of swapping roles. `snap_to_surface` then puts chosen points exactly on the surface.
"""

from __future__ import annotations

import numpy as np
import torch

from geometry.chamfer import chamfer_squared, nearest_indices

__all__ = ["refine_correspondences", "snap_to_surface", "knn_graph"]


def knn_graph(points: np.ndarray | torch.Tensor, k: int) -> torch.Tensor:
    """Indices `(P, k)` of each point's k nearest other points in a `(P, 3)` cloud."""
    p = torch.as_tensor(np.asarray(points), dtype=torch.float32)
    if p.ndim != 2 or p.shape[1] != 3 or not 1 <= k < p.shape[0]:
        raise ValueError(f"knn_graph: expected points (P, 3) with 1 <= k < P, got {tuple(p.shape)} and k={k}")
    d = torch.cdist(p, p)
    d.fill_diagonal_(float("inf"))
    return d.topk(k, largest=False).indices


def refine_correspondences(
    clouds: np.ndarray,
    surfaces: np.ndarray,
    steps: int = 60,
    smoothness: float = 1.0,
    neighbours: int = 8,
    lr: float = 0.02,
    batch: int = 64,
    device: torch.device | str = "cpu",
) -> np.ndarray:
    """Deform corresponding clouds onto their surfaces (the optimisation runs on `device`).

    clouds `(n, P, 3)` (point j corresponds across the n shapes), surfaces `(n, M, 3)` points on each shape
    -> `(n, P, 3)` float32. Minimises, per shape, chamfer_squared(C, S) + smoothness * mean_j ||L(C - C0)_j||^2,
    with L the graph Laplacian (a point's displacement minus the mean of its neighbours') on the kNN graph
    of the mean cloud, by `steps` Adam steps of size `lr`, `batch` shapes at a time.
    """
    c0 = np.asarray(clouds, dtype=np.float32)
    s = np.asarray(surfaces, dtype=np.float32)
    if c0.ndim != 3 or c0.shape[2] != 3 or s.ndim != 3 or s.shape[2] != 3 or len(c0) != len(s):
        raise ValueError(
            f"refine_correspondences: expected clouds (n, P, 3) and surfaces (n, M, 3), got {c0.shape}, {s.shape}"
        )
    if steps < 0 or smoothness < 0:
        raise ValueError(f"refine_correspondences: steps and smoothness must be >= 0, got {steps}, {smoothness}")
    device = torch.device(device)
    graph = knn_graph(c0.mean(axis=0), min(int(neighbours), c0.shape[1] - 1)).to(device)
    out = np.empty_like(c0)
    for start in range(0, len(c0), int(batch)):
        start_cloud = torch.from_numpy(c0[start : start + batch]).to(device)
        surface = torch.from_numpy(s[start : start + batch]).to(device)
        cloud = start_cloud.clone().requires_grad_(True)
        opt = torch.optim.Adam([cloud], lr=float(lr))
        for _ in range(int(steps)):
            disp = cloud - start_cloud
            laplacian = disp - disp[:, graph].mean(dim=2)
            loss = chamfer_squared(cloud, surface).sum() + smoothness * (laplacian**2).sum(-1).mean(-1).sum()
            opt.zero_grad()
            loss.backward()
            opt.step()
        out[start : start + batch] = cloud.detach().cpu().numpy()
    return out


def snap_to_surface(points: np.ndarray, surfaces: np.ndarray) -> np.ndarray:
    """The nearest surface point of each point: points `(n, k, 3)`, surfaces `(n, M, 3)` -> `(n, k, 3)` float32."""
    p = torch.as_tensor(np.asarray(points, dtype=np.float32))
    s = torch.as_tensor(np.asarray(surfaces, dtype=np.float32))
    if p.ndim != 3 or s.ndim != 3 or len(p) != len(s):
        raise ValueError(
            f"snap_to_surface: expected points (n, k, 3) and surfaces (n, M, 3), got {tuple(p.shape)}, {tuple(s.shape)}"
        )
    idx, _ = nearest_indices(p, s)
    return torch.gather(s, 1, idx.unsqueeze(-1).expand(-1, -1, 3)).numpy()
