"""A stand-in for a model that has learned its training collection and nothing else, so what a fit report
must say about a shape is known.

- encode: the handles read the SDF samples geometrically: handle j is the centroid of the inside of the
  j-th of k slabs along x (a soft inside weight), so a shape laid or stood otherwise than the collection
  (its parts elsewhere) gets handles far from every training shape's, and a shape like the collection's
  gets handles among theirs; the style is a single 0.
- decode: the exact signed distance of the training shape whose handles are nearest (retrieval): it
  reconstructs a shape like the training ones about as well as a held-out one, and anything else badly.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np
import torch
from torch import nn

#: Width of the soft inside weight sigmoid(-sdf / INSIDE_WIDTH) (normalised units).
INSIDE_WIDTH = 0.01


class RetrievalStub(nn.Module):
    """Same inference API as StyleAutoencoderModule (encode / decoder_cache / decode_cached); `fit` gives it
    the training shapes: their SDF clouds (T, n, 4) and exact signed distances ((N, 3) -> (N,))."""

    def __init__(self, k: int = 4) -> None:
        super().__init__()
        self.n_handles = int(k)
        self.dummy = nn.Parameter(torch.zeros(1))  # gives the module a device
        self.train_handles = torch.zeros(0, k, 3)
        self.shapes: list[Callable[[np.ndarray], np.ndarray]] = []

    def fit(self, clouds: torch.Tensor, shapes: Sequence[Callable[[np.ndarray], np.ndarray]]) -> RetrievalStub:
        self.train_handles = self.encode(clouds)["handles"]
        self.shapes = list(shapes)
        return self

    def encode(self, uniform: torch.Tensor) -> dict[str, torch.Tensor]:
        xyz, sdf = uniform[..., :3].double(), uniform[..., 3].double()  # (B, N, 3), (B, N)
        inside = torch.sigmoid(-sdf / INSIDE_WIDTH)
        slab = torch.clamp(((xyz[..., 0] + 1.1) / 2.2 * self.n_handles).long(), 0, self.n_handles - 1)
        handles = []
        for j in range(self.n_handles):
            w = inside * (slab == j)  # (B, N)
            centre = torch.tensor([-1.1 + (j + 0.5) * 2.2 / self.n_handles, 0.0, 0.0], dtype=torch.float64)
            mass = w.sum(dim=1, keepdim=True)
            centroid = (w[..., None] * xyz).sum(dim=1) / mass.clamp_min(1e-9)
            handles.append(torch.where(mass > 1e-6, centroid, centre))
        b = uniform.shape[0]
        return {
            "handles": torch.stack(handles, dim=1).float(),
            "style": torch.zeros(b, 1),
            "residual": torch.zeros(b, 1),
        }

    def decoder_cache(self, handles: torch.Tensor, style: torch.Tensor) -> torch.Tensor:
        """(B,) index of the training shape with the nearest handles."""
        d = torch.cdist(handles.flatten(1), self.train_handles.flatten(1).to(handles))
        return d.argmin(dim=1)

    def decode_cached(self, cache: torch.Tensor, xyz: torch.Tensor) -> torch.Tensor:
        rows = [self.shapes[int(i)](xyz[b].double().cpu().numpy()) for b, i in enumerate(cache)]
        return torch.as_tensor(np.stack(rows), dtype=torch.float32)
