"""The decoder input that warps query points into a reference frame of the handles (beyond the paper)."""

import math

import torch
from torch import nn

from geometry.warp import handle_warp


class QueryWarp(nn.Module):
    """Query points warped into the frame of fixed reference handles r: x' = x + sum_k w_k(x) (r_k - h_k),
    with w the softmax blend of `geometry.warp` (width sigma, learned, initialised to ``sigma``).

    r is a buffer (the collection's mean canonical handles, set before training, saved with the weights). A
    moved handle then moves the surface around it with it by construction, and the MLP models shapes in one
    common frame. ``handle_input=False`` tells the decoder to keep the handles out of the latent its MLP reads
    (`SDFDecoder`): they then act only through this warp, so a decoded shape is the style's shape in the
    reference frame moved with its handles, and an edit cannot be undone by the MLP reading the moved handles
    as another shape.

    A decoder input (`components.registry.DECODER_INPUTS`): xyz `(B, N, 3)`, handles `(B, k, 3)` -> `(B, N, 3)`.
    """

    #: Decoder inputs that read the handles get them from the latent's first 3k entries.
    needs_handles = True

    def __init__(self, n_handles: int, sigma: float = 0.3, handle_input: bool = True) -> None:
        super().__init__()
        if n_handles <= 0 or sigma <= 0:
            raise ValueError(f"QueryWarp: need n_handles > 0 and sigma > 0, got {n_handles}, {sigma}")
        self.n_handles, self.handle_input = int(n_handles), bool(handle_input)
        self.register_buffer("reference_handles", torch.zeros(self.n_handles, 3))
        self.log_sigma = nn.Parameter(torch.tensor(math.log(float(sigma))))

    @classmethod
    def from_config(cls, section, cfg) -> "QueryWarp":
        """From `network.decoder.inputs.warp` (a WarpConfig) and the NetworkConfig around it (n_handles)."""
        return cls(cfg.n_handles, section.sigma, section.handle_input)

    def out_dim(self, in_dim: int) -> int:
        """Width of what it returns for inputs of width `in_dim` (points only: 3)."""
        if in_dim != 3:
            raise ValueError(f"QueryWarp warps 3D points; it must come before inputs that change them, got {in_dim}")
        return 3

    def forward(self, xyz: torch.Tensor, handles: torch.Tensor) -> torch.Tensor:
        """xyz `(B, N, 3)`, handles `(B, k, 3)` -> the points in the reference handles' frame `(B, N, 3)`."""
        ref = self.reference_handles.to(handles.dtype).unsqueeze(0)
        return handle_warp(xyz, handles, ref - handles, self.log_sigma.exp().to(xyz.dtype))
