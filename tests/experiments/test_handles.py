"""Stage 3's canonical handles: farthest point sampling of the canonicalizer's mean shape."""

import numpy as np
import pytest

from experiments.handles import canonical_handles


def test_canonical_handles_fps_spread():
    pytest.importorskip("geometry.sampling")
    rng = np.random.default_rng(0)
    g = np.linspace(0.0, 1.0, 10)
    grid = np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3)  # (1000, 3), the mean shape
    decoded = grid[None] + rng.normal(scale=0.01, size=(5, 1000, 3))
    decoded -= decoded.mean(0, keepdims=True) - grid[None]  # make the mean exactly the grid
    idx, handles, mean_shape = canonical_handles(decoded, 8)
    assert idx.shape == (8,) and len(set(idx.tolist())) == 8
    assert np.allclose(mean_shape, grid, atol=1e-5)
    assert np.allclose(handles, decoded[:, idx], atol=1e-6) and handles.dtype == np.float32
    sel = grid[idx]
    dists = np.linalg.norm(sel[:, None] - sel[None], axis=-1)[~np.eye(8, dtype=bool)]
    # FPS: the selected points are at least as far apart as the covering radius of the whole set, and
    # on a unit-cube grid far more spread than random picks (nearest pair ~0.1 for 8 random points)
    cover = np.linalg.norm(grid[:, None] - sel[None], axis=-1).min(axis=1).max()
    assert dists.min() >= cover - 1e-9 and dists.min() > 0.5
    with pytest.raises(ValueError):
        canonical_handles(decoded, 0)
