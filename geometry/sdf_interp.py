"""Signed distances known at scattered positions, evaluated anywhere (local weighted linear fits).

A collection's uniform samples sit at the same positions for every shape, so one neighbour table serves
every shape: space is cut into a grid of about one position per cell, and each cell lists the k
positions nearest to its centre (computed once). A query takes its cell's list and fits
d(x) ~ a + g . (x - q) to those values, weighted by inverse squared distance to the query (with a small
ridge on g), and returns a (and g). The fit is exact for linear fields and, unlike inverse-distance
averaging, not biased toward the neighbours' mean, which matters near the surface where the SDF is
steepest; the grid lookup replaces a KD-tree search per query (the augmentation queries ~65k points
per batch).
"""

from __future__ import annotations

import numpy as np
import torch
from scipy.spatial import cKDTree

__all__ = ["ScatteredSDF"]


class ScatteredSDF:
    """positions `(M, 3)` shared by every shape; `self(values (B, M), queries (B, Q, 3)) -> (B, Q)`.

    k: neighbours per fit (those nearest to the query's grid cell centre); ridge: regularisation of the
    gradient terms in squared distance units (keeps degenerate neighbourhoods stable).
    """

    def __init__(self, positions: np.ndarray, k: int = 10, ridge: float = 1e-5) -> None:
        pos = np.asarray(positions, dtype=np.float32)
        if pos.ndim != 2 or pos.shape[1] != 3 or len(pos) < 4:
            raise ValueError(f"ScatteredSDF: expected positions (M, 3) with M >= 4, got {pos.shape}")
        self.k = int(min(k, len(pos)))
        if self.k < 4:
            raise ValueError(f"ScatteredSDF: need k >= 4 neighbours for a linear fit, got {k}")
        self.ridge = float(ridge)
        self.positions = torch.from_numpy(pos)
        self.columns = [self.positions[:, c].contiguous() for c in range(3)]
        self.low = torch.from_numpy(pos.min(axis=0))
        span = pos.max(axis=0) - pos.min(axis=0)
        self.cells = int(max(1, round(len(pos) ** (1.0 / 3.0))))
        self.cell_size = torch.from_numpy(np.maximum(span, 1e-6) / self.cells)
        g = np.arange(self.cells) + 0.5
        centres = np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3) * self.cell_size.numpy() + pos.min(
            axis=0
        )
        _, table = cKDTree(pos).query(centres, k=self.k)
        self.table = torch.from_numpy(np.asarray(table, dtype=np.int64).reshape(-1, self.k))  # (cells^3, k)

    def __call__(self, values: torch.Tensor, queries: torch.Tensor) -> torch.Tensor:
        """values `(B, M)`, queries `(B, Q, 3)` -> interpolated values `(B, Q)`."""
        return self.fit(values, queries)[0]

    def fit(self, values: torch.Tensor, queries: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """values `(B, M)`, queries `(B, Q, 3)` -> (values `(B, Q)`, fitted gradients `(B, Q, 3)`)."""
        if (
            values.dim() != 2
            or values.shape[1] != len(self.positions)
            or queries.dim() != 3
            or queries.shape[0] != values.shape[0]
        ):
            raise ValueError(
                f"ScatteredSDF: expected values (B, {len(self.positions)}) and queries (B, Q, 3), got "
                f"{tuple(values.shape)}, {tuple(queries.shape)}"
            )
        b, q = queries.shape[:2]
        query = queries.detach().float().reshape(-1, 3)  # (P, 3), P = B * Q
        cell = ((query - self.low) / self.cell_size).long().clamp_(0, self.cells - 1)
        idx = self.table[(cell[:, 0] * self.cells + cell[:, 1]) * self.cells + cell[:, 2]]  # (P, k)
        # Component-wise (P, k) arrays: contiguous, no size-3 trailing axis for the elementwise passes.
        rx, ry, rz = (self.columns[c][idx] - query[:, c : c + 1] for c in range(3))
        rows = torch.arange(b).repeat_interleave(q).unsqueeze(1)
        near = values.float()[rows, idx]  # (P, k)
        w = (rx * rx + ry * ry + rz * rz + 1e-6).reciprocal_()
        w /= w.sum(1, keepdim=True)
        # Weighted least squares for d ~ a + g . rel via the Schur complement of the constant term:
        # g = Cov_w(rel)^-1 Cov_w(rel, d), a = mean_w(d) - g . mean_w(rel).
        mx, my, mz, md = ((w * t).sum(1, keepdim=True) for t in (rx, ry, rz, near))
        cx, cy, cz, cd = rx - mx, ry - my, rz - mz, near - md
        wx, wy, wz = w * cx, w * cy, w * cz
        r = self.ridge
        sxx, syy, szz = (wx * cx).sum(1) + r, (wy * cy).sum(1) + r, (wz * cz).sum(1) + r
        sxy, sxz, syz = (wx * cy).sum(1), (wx * cz).sum(1), (wy * cz).sum(1)
        tx, ty, tz = (wx * cd).sum(1), (wy * cd).sum(1), (wz * cd).sum(1)
        # The symmetric 3x3 solve by its adjugate (cheaper than a batched LU for millions of systems).
        axx, ayy, azz = syy * szz - syz * syz, sxx * szz - sxz * sxz, sxx * syy - sxy * sxy
        axy, axz, ayz = sxz * syz - sxy * szz, sxy * syz - sxz * syy, sxy * sxz - sxx * syz
        det = (sxx * axx + sxy * axy + sxz * axz).clamp_min(1e-30)
        gx, gy, gz = (
            (axx * tx + axy * ty + axz * tz) / det,
            (axy * tx + ayy * ty + ayz * tz) / det,
            (axz * tx + ayz * ty + azz * tz) / det,
        )
        value = md[:, 0] - (gx * mx[:, 0] + gy * my[:, 0] + gz * mz[:, 0])
        grad = torch.stack([gx, gy, gz], dim=-1)
        return value.view(b, q).to(values.dtype), grad.view(b, q, 3).to(values.dtype)
