"""Unsupervised part segmentation from handle perturbations (the paper's Appendix B).

A point's descriptor is how much the decoded SDF there changes when each handle alone is shifted at
random; points that the same handles move belong to the same part, found by spectral clustering of a
kNN graph in descriptor space. Both functions take a :class:`editing.api.ShapeEditor` (its encode,
decode and default points) and run inside its ``@inference`` methods (:class:`SegmentationMethods`).
"""

from __future__ import annotations

import warnings
from typing import Any

import numpy as np
import torch
from scipy import sparse

from editing.codec import inference
from editing.projection import check_integer


def segmentation_features(
    editor: Any, shape: Any, points: np.ndarray, n_shifts: int = 1024, seed: int = 0
) -> np.ndarray:
    """Appendix B descriptors: (M, k * n_shifts) float32, l1-normalised per handle block, then per row.

    Each handle separately gets n_shifts Gaussian 3D shifts with standard deviation = the minimum
    per-axis standard deviation of the points (M, 3); a feature is |SDF(shifted) - SDF(original)| at a point.
    """
    pts = np.asarray(points, dtype=np.float32)
    if pts.ndim != 2 or pts.shape[1] != 3 or len(pts) < 2:
        raise ValueError(f"points must have shape (M, 3) with M >= 2, got {pts.shape}")
    n_shifts = check_integer("n_shifts", n_shifts)
    latent = editor.encode(shape)
    k = int(latent.handles.shape[0])
    sigma = float(pts.std(axis=0).min())
    gen = torch.Generator().manual_seed(int(seed))
    shifts = torch.randn(k, n_shifts, 3, generator=gen) * sigma  # (k, n_shifts, 3)
    base = editor._decode_batch(latent.handles[None], latent.style[None], pts)[0]  # (M,)
    feats = torch.empty(len(pts), k, n_shifts)
    # One batch of latents per handle (n_shifts latents; _decode_batch chunks by memory).
    for h in range(k):
        hs = latent.handles[None].repeat(n_shifts, 1, 1)
        hs[:, h] += shifts[h]
        sdf = editor._decode_batch(hs, latent.style[None].expand(n_shifts, -1), pts)  # (n_shifts, M)
        feats[:, h, :] = (sdf - base[None]).abs().T.cpu()
    feats = feats.double()
    # Handles differ in how much they move the SDF; equalise each handle's block (joint l1 norm).
    feats /= feats.sum(dim=(0, 2), keepdim=True).clamp_min(1e-30)
    feats = feats.reshape(len(pts), k * n_shifts)
    # Then remove the gap between very active and almost inactive points (row l1 norm).
    feats /= feats.sum(dim=1, keepdim=True).clamp_min(1e-30)
    return feats.float().numpy()


def segment(
    editor: Any,
    shape: Any,
    n_parts: int,
    points: np.ndarray | None = None,
    n_shifts: int = 1024,
    knn_fraction: float = 0.05,
    seed: int = 0,
) -> np.ndarray:
    """Unsupervised part segmentation (Appendix B) -> (M,) int64 labels in 0..n_parts-1.

    points: (M, 3) where to measure; default the collection's surface points of the shape (or 2048
    points sampled on a mesh file's normalised surface).
    Affinity: a kNN graph (n_neighbors = knn_fraction * M) in descriptor space with
    s_ij = exp(-||f_i - f_j|| / (||f_i|| ||f_j||)), symmetrised, then sklearn SpectralClustering.
    """
    from sklearn.cluster import SpectralClustering  # sklearn is only needed here
    from sklearn.neighbors import NearestNeighbors

    check_integer("n_parts", n_parts)
    if not (0 < knn_fraction <= 1):
        raise ValueError(f"knn_fraction must be in (0, 1], got {knn_fraction}")
    pts = editor.default_points(shape, seed) if points is None else np.asarray(points, dtype=np.float32)
    m = len(pts)
    if m < max(2, int(n_parts)):
        raise ValueError(f"segment needs at least max(2, n_parts) = {max(2, int(n_parts))} points, got {m}")
    n_parts = int(n_parts)
    if n_parts == 1:
        return np.zeros(m, dtype=np.int64)
    feats = segmentation_features(editor, shape, pts, n_shifts=n_shifts, seed=seed).astype(np.float64)
    n_neighbors = int(min(m - 1, max(1, round(knn_fraction * m))))
    nn = NearestNeighbors(n_neighbors=n_neighbors + 1).fit(feats)
    dist, nbr = nn.kneighbors(feats)
    # Drop each point itself (the first neighbour at distance 0, unless duplicates reorder them).
    rows = np.repeat(np.arange(m), n_neighbors + 1).reshape(m, -1)
    keep = nbr != rows
    keep[keep.sum(axis=1) > n_neighbors, -1] = False  # a point not found as its own neighbour
    i_idx, j_idx, d = rows[keep], nbr[keep], dist[keep]
    norms = np.linalg.norm(feats, axis=1)
    ratio = d / np.maximum(norms[i_idx] * norms[j_idx], 1e-300)
    # exp(-ratio) underflows for long descriptors; a global factor exp(min ratio) leaves the spectral
    # embedding (normalised Laplacian) unchanged and keeps the weights representable.
    weights = np.exp(-(ratio - ratio.min()))
    affinity = sparse.csr_matrix((weights, (i_idx, j_idx)), shape=(m, m))
    affinity = 0.5 * (affinity + affinity.T)
    clustering = SpectralClustering(
        n_clusters=n_parts, affinity="precomputed", random_state=int(seed), assign_labels="kmeans"
    )
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=".*not fully connected.*")
        labels = clustering.fit_predict(affinity)
    return np.asarray(labels, dtype=np.int64)


class SegmentationMethods:
    """The segmentation as methods of :class:`editing.api.ShapeEditor`: the functions above, whose first
    argument is the editor, run in its inference mode."""

    segmentation_features = inference(segmentation_features)
    segment = inference(segment)
