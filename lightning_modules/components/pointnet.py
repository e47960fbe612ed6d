"""Simplified PointNet embedding: shared per-point layers, then max-pool ++ average-pool."""

import torch
from torch import nn
from torch.autograd.function import once_differentiable


class _MaxOverPoints(torch.autograd.Function):
    """`x.amax(dim=1)` with the same gradient (shared evenly among tied maxima) in fewer passes over x:
    one comparison, one count and one select, where autograd's amax backward also materialises the
    scaled gradient and multiplies (measured 45 -> 28 ms forward + backward on a (16, 2048, 256) bf16
    array, 2 cores)."""

    @staticmethod
    def forward(ctx, x: torch.Tensor) -> torch.Tensor:
        top = x.amax(dim=1)
        ctx.save_for_backward(x, top)
        return top

    @staticmethod
    @once_differentiable
    def backward(ctx, grad: torch.Tensor) -> torch.Tensor:
        x, top = ctx.saved_tensors
        at_max = x == top.unsqueeze(1)
        count = at_max.sum(dim=1, keepdim=True, dtype=torch.int32)
        return torch.where(at_max, (grad.unsqueeze(1) / count).to(x.dtype), 0)


def max_over_points(x: torch.Tensor) -> torch.Tensor:
    """`(B, N, W)` -> `(B, W)`, the maximum over the points (gradients as `torch.amax`'s)."""
    return _MaxOverPoints.apply(x)


class PointNetEmbedding(nn.Module):
    """Per-point 1x1 convolutions `in_channels -> widths[0] -> ... -> widths[-1]` (LeakyReLU after each),
    then max and average pooling over the points, concatenated.

    A kernel-size-1 Conv1d is a Linear layer shared by all points; it is implemented as `nn.Linear` on
    the last axis, which keeps the points-last layout of the batches and runs as one GEMM.

    Input `(B, N, in_channels)`, output `(B, 2 * widths[-1])`.
    """

    #: The max pool through `max_over_points` (True) or autograd's `amax` (the reference; the two give
    #: equal values and gradients, a test checks; bench/bench_training.py measures both).
    fused_max_backward: bool = True

    def __init__(self, in_channels: int, widths: list[int], negative_slope: float = 0.01) -> None:
        super().__init__()
        if in_channels <= 0 or len(widths) == 0:
            raise ValueError(f"PointNetEmbedding: need in_channels > 0 and at least one width, got {in_channels}, {widths}")
        layers: list[nn.Module] = []
        prev = in_channels
        for w in widths:
            layers += [nn.Linear(prev, int(w)), nn.LeakyReLU(negative_slope)]
            prev = int(w)
        self.layers = nn.Sequential(*layers)
        self.in_channels = in_channels
        self.out_dim = 2 * prev

    def forward(self, points: torch.Tensor) -> torch.Tensor:
        """points `(B, N, in_channels)` -> embedding `(B, 2 * widths[-1])`."""
        return self.pool(self.point_features(points))

    def point_features(self, points: torch.Tensor) -> torch.Tensor:
        """points `(B, N, in_channels)` -> per-point features `(B, N, widths[-1])`, before pooling."""
        if points.dim() != 3 or points.shape[-1] != self.in_channels:
            raise ValueError(f"PointNetEmbedding: expected (B, N, {self.in_channels}), got {tuple(points.shape)}")
        return self.layers(points)

    @staticmethod
    def pool(feats: torch.Tensor) -> torch.Tensor:
        """per-point features `(B, N, W)` -> `(B, 2W)`: max ++ mean over the points."""
        # amax, not max(dim): on CPU max-with-indices over the point axis is ~10x slower forward, which
        # outweighs amax's heavier (mask-based) backward.
        top = max_over_points(feats) if PointNetEmbedding.fused_max_backward else feats.amax(dim=1)
        return torch.cat([top, feats.mean(dim=1)], dim=-1)
