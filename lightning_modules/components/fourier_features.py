"""The decoder input that adds sin/cos features of the query point (beyond the paper)."""

import math

import torch
from torch import nn


class FourierFeatures(nn.Module):
    """Points x -> [x, sin(2^f pi x), cos(2^f pi x) for f < F] (3 + 6F numbers for 3D points): a small MLP on
    raw coordinates is biased toward smooth functions and rounds thin parts away.

    The angles are computed in float32 whatever the input: a bf16 angle of 8 pi carries an error of ~0.1 rad.
    A decoder input (`components.registry.DECODER_INPUTS`): x `(..., D)` -> `(..., D (1 + 2F))`.
    """

    needs_handles = False

    def __init__(self, bands: int) -> None:
        super().__init__()
        if bands < 1:
            raise ValueError(f"FourierFeatures: bands must be >= 1, got {bands}")
        self.bands = int(bands)

    @classmethod
    def from_config(cls, section, cfg) -> "FourierFeatures":
        """From `network.decoder.inputs.fourier` (a FourierConfig)."""
        return cls(section.bands)

    def out_dim(self, in_dim: int) -> int:
        """Width of what it returns for inputs of width `in_dim`."""
        return in_dim * (1 + 2 * self.bands)

    def forward(self, xyz: torch.Tensor, handles: torch.Tensor | None = None) -> torch.Tensor:
        """x `(..., D)` (handles unused) -> `(..., D (1 + 2F))`: x, the F sines of every entry, then the cosines."""
        freqs = math.pi * 2.0 ** torch.arange(self.bands, device=xyz.device, dtype=torch.float32)
        angles = (xyz.float().unsqueeze(-1) * freqs).flatten(-2)  # (..., D F)
        return torch.cat([xyz, angles.sin().to(xyz.dtype), angles.cos().to(xyz.dtype)], dim=-1)
