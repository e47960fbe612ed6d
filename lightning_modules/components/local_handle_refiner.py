"""The handle encoder wrapper that corrects every handle from its own neighbourhood of samples (beyond the paper)."""

from collections.abc import Callable

import torch
import torch.nn.functional as F
from torch import nn

from lightning_modules.components.mlp import MLP


class LocalHandleRefiner(nn.Module):
    """Per-handle corrections read from each handle's own neighbourhood (an option beyond the paper).

    A global PointNet pools the whole cloud into one vector, which reports moves of the whole shape
    (translations, stretches) but hardly the move of one part. Here every handle h_k looks at its
    `neighbours` nearest samples, expressed relative to it and scaled by `radius`:
    (x_i - h_k, d_i) / radius. A per-point MLP (with a learned per-handle bias in its first layer, so
    each handle knows which part it tracks) embeds them, a Gaussian-weighted mean (width `radius`)
    pools them, and a linear-output MLP returns the correction delta_k (times `radius`). The output layer
    starts at zero, so an untrained refiner leaves the handles as they are. `rounds` refinements run in
    sequence, each from the previous handles, with the same weights.

    A handle encoder wrapper (`components.registry.HANDLE_ENCODER_WRAPPERS`): samples `(B, N, 4)` and the
    reading it wraps -> the reading's handles refined `(B, k, 3)`.
    """

    def __init__(
        self,
        n_handles: int,
        point_widths: list[int],
        head_widths: list[int],
        radius: float,
        neighbours: int,
        rounds: int = 1,
        negative_slope: float = 0.01,
    ) -> None:
        super().__init__()
        if not point_widths or radius <= 0 or neighbours < 1 or rounds < 1:
            raise ValueError(
                f"LocalHandleRefiner: need point widths, radius > 0, neighbours >= 1 and rounds >= 1, got "
                f"{point_widths}, {radius}, {neighbours}, {rounds}"
            )
        self.radius, self.neighbours, self.rounds = float(radius), int(neighbours), int(rounds)
        self.first = nn.Linear(4, int(point_widths[0]))
        self.handle_bias = nn.Parameter(torch.zeros(n_handles, int(point_widths[0])))
        self.point_mlp = (
            MLP(int(point_widths[0]), list(point_widths[1:-1]), int(point_widths[-1]), negative_slope)
            if len(point_widths) > 1
            else None
        )
        self.head = MLP(int(point_widths[-1]), list(head_widths), 3, negative_slope)
        last = self.head.net[-1]
        nn.init.zeros_(last.weight)
        nn.init.zeros_(last.bias)
        self.negative_slope = float(negative_slope)

    @classmethod
    def from_config(cls, section, cfg) -> "LocalHandleRefiner":
        """From `network.handle_encoder.wrappers.refiner` (a RefinerConfig) and the NetworkConfig around it (its
        head has one hidden layer of the last point width)."""
        widths = list(section.widths)
        return cls(
            cfg.n_handles, widths, [widths[-1]], section.radius, section.neighbours, section.rounds, cfg.negative_slope
        )

    def refine_once(self, samples: torch.Tensor, handles: torch.Tensor) -> torch.Tensor:
        """One round: samples `(B, N, 4)`, handles `(B, k, 3)` -> handles + corrections `(B, k, 3)`."""
        b, n = samples.shape[:2]
        m = min(self.neighbours, n)
        xyz = samples[..., :3]
        with torch.no_grad():  # which samples are near is a selection; the values below carry the gradient
            sq = (handles.detach().unsqueeze(2) - xyz.detach().unsqueeze(1)).pow(2).sum(-1)  # (B, k, N)
            index = sq.topk(m, dim=-1, largest=False).indices  # (B, k, m)
        k = handles.shape[1]
        near = torch.gather(samples.unsqueeze(1).expand(b, k, n, 4), 2, index.unsqueeze(-1).expand(b, k, m, 4))
        rel = torch.cat([near[..., :3] - handles.unsqueeze(2), near[..., 3:]], dim=-1) / self.radius  # (B, k, m, 4)
        feats = F.leaky_relu(self.first(rel) + self.handle_bias[None, :, None], self.negative_slope)
        if self.point_mlp is not None:
            feats = F.leaky_relu(self.point_mlp(feats), self.negative_slope)
        weights = torch.softmax(-0.5 * rel[..., :3].pow(2).sum(-1), dim=-1)  # (B, k, m), Gaussian of width radius
        pooled = (weights.unsqueeze(-1) * feats).sum(dim=2)  # (B, k, W)
        return handles + self.radius * self.head(pooled)

    def refine(self, samples: torch.Tensor, handles: torch.Tensor) -> torch.Tensor:
        """samples `(B, N, 4)`, handles `(B, k, 3)` -> the handles after `rounds` refinements `(B, k, 3)`."""
        for _ in range(self.rounds):
            handles = self.refine_once(samples, handles)
        return handles

    def forward(self, samples: torch.Tensor, inner: Callable[[torch.Tensor], torch.Tensor]) -> torch.Tensor:
        """samples `(B, N, 4)`, inner (samples -> handles `(B, k, 3)`) -> inner's handles refined `(B, k, 3)`."""
        return self.refine(samples, inner(samples))
