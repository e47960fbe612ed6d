"""The handle encoder wrapper that reads handles relative to the samples' near-surface centroid (beyond the paper)."""

from collections.abc import Callable

import torch
from torch import nn


class CentroidFrame(nn.Module):
    """The samples expressed relative to c, the mean of their positions weighted by softmax(-|d| / temperature)
    (the samples nearest the surface count), the wrapped reading's output added to c: a translated shape moves
    c, hence every handle, by the translation without the network having to learn it. c is a smooth function
    of the distances, so gradients pass through it. No weights.

    A handle encoder wrapper (`components.registry.HANDLE_ENCODER_WRAPPERS`): samples `(B, N, 4)` and the
    reading it wraps -> handles `(B, k, 3)`.
    """

    def __init__(self, temperature: float = 0.05) -> None:
        super().__init__()
        if temperature <= 0:
            raise ValueError(f"CentroidFrame: temperature must be > 0, got {temperature}")
        self.temperature = float(temperature)

    @classmethod
    def from_config(cls, section, cfg) -> "CentroidFrame":
        """From `network.handle_encoder.wrappers.centroid_frame` (a CentroidFrameConfig)."""
        return cls(section.temperature)

    def centroid(self, samples: torch.Tensor) -> torch.Tensor:
        """samples `(B, N, 4)` -> c `(B, 3)`, the positions' mean weighted by softmax(-|d| / temperature)."""
        weights = torch.softmax(-samples[..., 3].float().abs() / self.temperature, dim=1)
        return (weights.unsqueeze(-1) * samples[..., :3].float()).sum(dim=1).to(samples.dtype)

    def forward(self, samples: torch.Tensor, inner: Callable[[torch.Tensor], torch.Tensor]) -> torch.Tensor:
        """samples `(B, N, 4)`, inner (samples -> handles `(B, k, 3)`) -> c + inner(samples - c) `(B, k, 3)`."""
        centre = self.centroid(samples)  # (B, 3)
        local = torch.cat([samples[..., :3] - centre.unsqueeze(1), samples[..., 3:]], dim=-1)
        return centre.unsqueeze(1) + inner(local)
