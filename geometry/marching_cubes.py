"""Mesh extraction from an SDF callable: THE one function every caller uses.

Grid convention: ``resolution`` grid POINTS per axis spanning [-bound, bound], so point ``i`` along
an axis sits at ``-bound + i * h`` with ``h = 2 * bound / (resolution - 1)``.

``method="dense"`` evaluates every grid point (DeepSDF's ``create_mesh``). ``method="hierarchical"``
evaluates a coarse sub-grid (stride ``s0``, a power of two) and, level by level halving the stride,
evaluates the next level's points only inside cells that may hold the level set:

* a cell is refined when its corner values change sign, or when the corner values ``d_c`` of
  ``sdf - level`` pass a Lipschitz test with margin ``D = safety * sqrt(3) * cell_size`` (the cell
  diagonal): ``d_c**2 + d_c'**2 <= D**2`` for each pair of opposite corners and
  ``min_c |d_c| <= D / 2``. A 1-Lipschitz SDF that reaches the level at a point x of the cell has
  ``|d_c| <= |x - c|`` for every corner, which implies both, so thin parts that fall between the
  coarse points (wings, chair legs; a plate thinner than the coarse spacing) are still caught;
* at the coarsest level the refined set is dilated by one cell in every direction (26
  neighbours): that is where the spacing is far above the feature size and a learned SDF is least
  Lipschitz. ``dilate_all_levels=True`` dilates every level (about twice the evaluations).

Sub-grids of stride ``s`` are ``{0, s, 2 * s, ...} + {resolution - 1}``, so the finest level is exactly
the requested grid for any resolution (e.g. 200, not only powers of two plus one). Grid points that
were never evaluated lie in cells proven free of the level set; they are filled with a far value of
the sign of the finest evaluated cell containing them, and one marching-cubes pass runs on the
filled volume. Where the surface is, the volume holds exactly the dense values, so the mesh equals
the dense one.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import Any, Literal

import numpy as np
import trimesh
from scipy import ndimage
from skimage import measure

__all__ = ["extract_mesh", "coarse_stride", "grid_coordinates"]

SDFFunction = Callable[[np.ndarray], Any]

# Cells refined per chunk when enumerating next-level points; bounds the (cells, 27, 3) temporary.
_CELL_CHUNK = 65536
# Corner offsets of a cell and the 3x3x3 sub-points of a cell split in two along each axis.
_CORNERS = np.array([[i, j, k] for i in (0, 1) for j in (0, 1) for k in (0, 1)], dtype=np.int64)
_SUBPOINTS = np.array([[i, j, k] for i in range(3) for j in range(3) for k in range(3)], dtype=np.int64)
_NEIGHBOURS = np.ones((3, 3, 3), dtype=bool)


def grid_coordinates(resolution: int, bound: float) -> np.ndarray:
    """World coordinates of the grid points along one axis: (resolution,) float64 in [-bound, bound]."""
    return np.linspace(-bound, bound, resolution)


def coarse_stride(resolution: int, coarse_resolution: int | None = None) -> int:
    """Power-of-two stride of the coarsest hierarchical level.

    With ``coarse_resolution`` (points per axis of the coarse grid) the stride is the power of two
    closest (in log scale) to ``(resolution - 1) / (coarse_resolution - 1)``; by default it is the
    largest power of two leaving at least 24 coarse cells per axis (256 -> 8, 128 -> 4, 64 -> 2).
    """
    cells = resolution - 1
    if coarse_resolution is None:
        stride = 1
        while cells / (stride * 2) >= 24:
            stride *= 2
        return stride
    if coarse_resolution < 2:
        raise ValueError(f"coarse_resolution must be >= 2, got {coarse_resolution}")
    ratio = cells / (coarse_resolution - 1)
    if ratio <= 1:
        return 1
    return int(2 ** max(0, round(math.log2(ratio))))


def _level_grid(resolution: int, stride: int) -> np.ndarray:
    """Indices (n,) of the sub-grid of the given stride, always ending at ``resolution - 1``."""
    grid = np.arange(0, resolution, stride, dtype=np.int64)
    if grid[-1] != resolution - 1:
        grid = np.append(grid, resolution - 1)
    return grid


class _Evaluator:
    """Batched, counted calls of ``sdf_fn`` on grid indices."""

    def __init__(self, sdf_fn: SDFFunction, resolution: int, bound: float, batch_size: int) -> None:
        self.sdf_fn = sdf_fn
        self.resolution = resolution
        self.bound = bound
        self.step = 2.0 * bound / (resolution - 1)
        self.batch_size = batch_size
        self.evaluations = 0
        self.calls = 0

    def flat(self, flat_index: np.ndarray) -> np.ndarray:
        """SDF values (n,) float32 at flat grid indices (n,) (C order over (i, j, k))."""
        n = flat_index.shape[0]
        out = np.empty(n, dtype=np.float32)
        res = self.resolution
        for start in range(0, n, self.batch_size):
            chunk = flat_index[start : start + self.batch_size]
            ijk = np.stack((chunk // (res * res), (chunk // res) % res, chunk % res), axis=1)
            points = (ijk * self.step - self.bound).astype(np.float32)
            values = self.sdf_fn(points)
            if hasattr(values, "detach"):  # torch tensors from a decoder wrapper
                values = values.detach().cpu().numpy()
            values = np.asarray(values, dtype=np.float32).reshape(-1)
            if values.shape[0] != chunk.shape[0]:
                raise ValueError(
                    f"sdf_fn returned {values.shape[0]} values for {chunk.shape[0]} points; expected shape (N,)"
                )
            out[start : start + chunk.shape[0]] = values
            self.calls += 1
        if not np.all(np.isfinite(out)):
            bad = int(np.count_nonzero(~np.isfinite(out)))
            raise ValueError(f"sdf_fn returned {bad} non-finite values (NaN/inf) out of {n}")
        self.evaluations += n
        return out


def _validate(resolution: int, level: float, bound: float, method: str, batch_size: int) -> None:
    if isinstance(resolution, bool) or int(resolution) != resolution or resolution < 2:
        raise ValueError(f"resolution must be an integer >= 2 (grid points per axis), got {resolution!r}")
    if not np.isfinite(level):
        raise ValueError(f"level must be finite, got {level}")
    if not np.isfinite(bound) or bound <= 0:
        raise ValueError(f"bound must be a positive finite number, got {bound}")
    if method not in ("dense", "hierarchical"):
        raise ValueError(f"method must be 'dense' or 'hierarchical', got {method!r}")
    if isinstance(batch_size, bool) or int(batch_size) != batch_size or batch_size < 1:
        raise ValueError(f"batch_size must be a positive integer, got {batch_size!r}")


def _dense_volume(evaluator: _Evaluator) -> np.ndarray:
    res = evaluator.resolution
    return evaluator.flat(np.arange(res**3, dtype=np.int64)).reshape(res, res, res)


def _cell_features(values: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per-cell corner statistics of an (n, n, n) point array of ``sdf - level`` values.

    Returns (n-1, n-1, n-1) arrays: min and max over the 8 corners, and the largest
    ``d_c**2 + d_c'**2`` over the 4 pairs of opposite corners (c, c'). NaN (unevaluated) corners
    propagate, which marks the cell as not evaluated.
    """
    n0, n1, n2 = (size - 1 for size in values.shape)

    def corner(di: int, dj: int, dk: int) -> np.ndarray:
        return values[di : n0 + di, dj : n1 + dj, dk : n2 + dk]

    cmin: np.ndarray | None = None
    cmax: np.ndarray | None = None
    pair_max: np.ndarray | None = None
    for di, dj, dk in _CORNERS:
        c = corner(di, dj, dk)
        cmin = c.copy() if cmin is None else np.minimum(cmin, c)
        cmax = c.copy() if cmax is None else np.maximum(cmax, c)
        if di == 0:  # each opposite pair once
            pair = np.square(c) + np.square(corner(1, 1 - dj, 1 - dk))
            pair_max = pair if pair_max is None else np.maximum(pair_max, pair)
    assert cmin is not None and cmax is not None and pair_max is not None
    return cmin, cmax, pair_max


def _upsample_cells(cell_values: np.ndarray, grid: np.ndarray, resolution: int) -> np.ndarray:
    """Give every fine grid point (resolution,)*3 the value of the level cell containing it.

    Cell ``a`` along an axis covers fine indices ``[grid[a], grid[a+1])``; the last cell also takes
    the final index.
    """
    counts = np.diff(grid)
    counts[-1] += 1
    out = cell_values
    for axis in range(3):
        out = np.repeat(out, counts, axis=axis)
    assert out.shape == (resolution,) * 3
    return out


def _hierarchical_volume(
    evaluator: _Evaluator,
    level: float,
    stride0: int,
    safety: float,
    dilate_all_levels: bool,
    level_stats: list[dict[str, int]],
) -> tuple[np.ndarray, np.ndarray]:
    """Sparse-evaluated, far-filled (res, res, res) volume and its (res, res, res) evaluated mask."""
    res = evaluator.resolution
    step = evaluator.step
    volume = np.full((res, res, res), np.nan, dtype=np.float32)
    flat_volume = volume.reshape(-1)
    strides = np.array([res * res, res, 1], dtype=np.int64)

    grid = _level_grid(res, stride0)
    ii, jj, kk = np.meshgrid(grid, grid, grid, indexing="ij")
    coarse_flat = (ii * strides[0] + jj * strides[1] + kk).reshape(-1)
    flat_volume[coarse_flat] = evaluator.flat(coarse_flat)
    level_stats.append({"stride": stride0, "evaluations": int(coarse_flat.size), "refined_cells": 0})

    # Sign of each evaluated, unrefined cell per level (coarse to fine) for filling the rest.
    cell_signs: list[tuple[np.ndarray, np.ndarray]] = []
    needed = np.zeros(res**3, dtype=bool)
    stride = stride0
    while stride > 1:
        grid = _level_grid(res, stride)
        rel = volume[np.ix_(grid, grid, grid)] - np.float32(level)
        cmin, cmax, pair_max = _cell_features(rel)
        diagonal = safety * math.sqrt(3.0) * stride * step
        with np.errstate(invalid="ignore"):
            crossing = (cmin <= 0) & (cmax >= 0)
            # Lipschitz test: a crossing at x inside the cell needs |d_c| <= |x - c| for every
            # corner c. For opposite corners |x - c|^2 + |x - c'|^2 <= diagonal^2, and some corner
            # is within half a diagonal of x.
            nearest = np.where(cmin > 0, cmin, -cmax)
            near = (pair_max <= diagonal**2) & (nearest <= 0.5 * diagonal)
            sign = np.where(cmin > 0, 1, np.where(cmax < 0, -1, 0)).astype(np.int8)
        cell_signs.append((sign, grid))
        refine = crossing | near
        if stride == stride0 or dilate_all_levels:
            refine = ndimage.binary_dilation(refine, structure=_NEIGHBOURS)
        cells = np.argwhere(refine)
        half = stride // 2
        needed[:] = False
        for start in range(0, cells.shape[0], _CELL_CHUNK):
            chunk = cells[start : start + _CELL_CHUNK]
            flat = np.zeros((chunk.shape[0], _SUBPOINTS.shape[0]), dtype=np.int64)
            for axis in range(3):
                lo = grid[chunk[:, axis]][:, None]
                hi = grid[chunk[:, axis] + 1][:, None]
                # Clamping to the upper corner handles the short last cell of non-power-of-two grids.
                flat += np.minimum(lo + _SUBPOINTS[None, :, axis] * half, hi) * strides[axis]
            needed[flat.reshape(-1)] = True
        new_flat = np.flatnonzero(needed & np.isnan(flat_volume))
        flat_volume[new_flat] = evaluator.flat(new_flat)
        stride = half
        level_stats.append({"stride": stride, "evaluations": int(new_flat.size), "refined_cells": int(cells.shape[0])})

    unknown = np.isnan(flat_volume)
    if np.any(unknown):
        # +1 (outside) only remains where no level proved a sign, which a 1-Lipschitz SDF never leaves.
        fill_sign = np.ones(res**3, dtype=np.int8)
        for sign, grid in cell_signs:
            up = _upsample_cells(sign, grid, res).reshape(-1)
            np.copyto(fill_sign, up, where=up != 0)
        # Unevaluated points sit in cells proven away from the level set; a value one coarse cell
        # diagonal away keeps marching-cubes interpolation on edges to evaluated points sane.
        # In place with ``where`` so no second full-size float array is allocated.
        np.copyto(flat_volume, fill_sign, where=unknown, casting="unsafe")
        np.multiply(flat_volume, np.float32(math.sqrt(3.0) * stride0 * step), out=flat_volume, where=unknown)
        np.add(flat_volume, np.float32(level), out=flat_volume, where=unknown)
    return volume, ~unknown.reshape(volume.shape)


def _marching_cubes(volume: np.ndarray, level: float, bound: float, mask: np.ndarray | None = None) -> trimesh.Trimesh:
    """Marching cubes of a (res, res, res) volume; ``mask`` limits the work to evaluated points."""
    res = volume.shape[0]
    step = 2.0 * bound / (res - 1)
    vmin, vmax = float(volume.min()), float(volume.max())
    if not (vmin < level < vmax):
        return trimesh.Trimesh()
    # With this grid orientation "descent" yields faces whose normals point toward increasing values,
    # i.e. outward for an SDF that is negative inside.
    verts, faces, _, _ = measure.marching_cubes(
        volume,
        level=level,
        spacing=(step, step, step),
        gradient_direction="descent",
        allow_degenerate=False,
        mask=mask,
    )
    if faces.shape[0] == 0:
        return trimesh.Trimesh()
    verts = verts - bound
    return trimesh.Trimesh(vertices=verts.astype(np.float64), faces=faces.astype(np.int64), process=False)


def extract_mesh(
    sdf_fn: SDFFunction,
    resolution: int = 128,
    level: float = 0.0,
    bound: float = 1.1,
    method: Literal["dense", "hierarchical"] = "hierarchical",
    coarse_resolution: int | None = None,
    batch_size: int = 65536,
    *,
    safety: float = 1.05,
    dilate_all_levels: bool = False,
    return_stats: bool = False,
) -> trimesh.Trimesh | tuple[trimesh.Trimesh, dict[str, Any]]:
    """Extract the ``level`` iso-surface of an SDF as a triangle mesh.

    Args:
        sdf_fn: maps points (N, 3) float32 to values (N,) (numpy or torch); negative inside.
        resolution: grid POINTS per axis over [-bound, bound] (any integer >= 2).
        level: iso-value to extract.
        bound: half side of the cube that is sampled.
        method: ``"dense"`` (every grid point) or ``"hierarchical"`` (coarse-to-fine, see module doc).
        coarse_resolution: points per axis of the coarsest hierarchical level (rounded to a
            power-of-two stride); default: see :func:`coarse_stride`.
        batch_size: maximum points per ``sdf_fn`` call.
        safety: multiplier (>= 1) on the cell-diagonal margin of the refinement test; 1 is exact
            for a true (1-Lipschitz) SDF, larger values tolerate steeper learned SDFs.
        dilate_all_levels: dilate the refined cells by one cell at every level, not only the
            coarsest (more robust, about twice the evaluations).
        return_stats: also return a dict with ``evaluations`` (SDF points evaluated),
            ``dense_evaluations`` (resolution**3), ``calls``, ``seconds``, ``method``,
            ``coarse_stride`` and per-level ``levels``.

    Returns:
        A ``trimesh.Trimesh`` with vertices (V, 3) in world coordinates and faces (F, 3) whose
        normals point outward (toward increasing SDF); an empty mesh (0 vertices) when the level is
        never crossed on the grid. With ``return_stats`` a ``(mesh, stats)`` tuple.
    """
    _validate(resolution, level, bound, method, batch_size)
    if not np.isfinite(safety) or safety < 1.0:
        raise ValueError(f"safety must be >= 1, got {safety}")
    resolution, batch_size, level, bound = int(resolution), int(batch_size), float(level), float(bound)
    started = time.perf_counter()
    evaluator = _Evaluator(sdf_fn, resolution, bound, batch_size)
    level_stats: list[dict[str, int]] = []
    stride0 = coarse_stride(resolution, coarse_resolution) if method == "hierarchical" else 1
    mask: np.ndarray | None = None
    if stride0 == 1:
        volume = _dense_volume(evaluator)
        level_stats.append({"stride": 1, "evaluations": evaluator.evaluations, "refined_cells": 0})
    else:
        volume, mask = _hierarchical_volume(
            evaluator, level, stride0, float(safety), bool(dilate_all_levels), level_stats
        )
    mesh = _marching_cubes(volume, level, bound, mask)
    if not return_stats:
        return mesh
    stats: dict[str, Any] = {
        "method": method,
        "evaluations": evaluator.evaluations,
        "dense_evaluations": resolution**3,
        "calls": evaluator.calls,
        "coarse_stride": stride0,
        "levels": level_stats,
        "seconds": time.perf_counter() - started,
    }
    return mesh, stats
