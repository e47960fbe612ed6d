"""Simplified PointNet embedding: shared per-point layers, then max-pool ++ average-pool."""

import torch
import torch.nn.functional as F
from torch import nn
from torch.autograd.function import once_differentiable

from lightning_modules.components.autocast import autocast_inputs
from lightning_modules.components.mlp import leaky_layers
from lightning_modules.components.products import row_reduction


class _MaxOverPoints(torch.autograd.Function):
    """`x.amax(dim=1)` with the same gradient (shared evenly among tied maxima) in fewer passes over x:
    one comparison, one count and one select, where autograd's amax backward also materialises the
    scaled gradient and multiplies (the training step's figures: docs/experiments/benchmarks.md)."""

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


class _LinearLeakyChain(torch.autograd.Function):
    """`leaky_relu(linear(...))` layer after layer with its backward written out: activations in place, only
    the post-activations kept (LeakyReLU with a positive slope keeps the sign, so each one tells its own
    derivative), each derivative written over the gradient it scales. Weight and bias gradients only where
    asked for (the frozen handle encoder's re-encoding of L_ind asks for the input's alone).

    Inputs: points `(..., C)`, the negative slope, then per layer its weight `(out, in)` and bias `(out,)`.
    Takes its inputs in one dtype (`autocast_inputs` casts them as autocast would cast `F.linear`'s).
    """

    @staticmethod
    def forward(ctx, points, slope, *params):
        lead = points.shape[:-1]
        h = points.reshape(-1, points.shape[-1])
        kept = [h]
        for weight, bias in zip(params[0::2], params[1::2]):
            h = F.leaky_relu_(torch.addmm(bias, h, weight.t()), slope)
            kept.append(h)
        ctx.save_for_backward(*kept, *params[0::2])
        ctx.slope, ctx.lead = slope, lead
        return h.view(*lead, h.shape[-1])

    @staticmethod
    @once_differentiable
    def backward(ctx, grad):
        n_layers = (len(ctx.saved_tensors) - 1) // 2
        kept, weights = ctx.saved_tensors[: n_layers + 1], ctx.saved_tensors[n_layers + 1 :]
        g = grad.reshape(-1, grad.shape[-1]).to(kept[-1].dtype)
        d_params: list = [None] * (2 * n_layers)
        d_points = None
        for i in range(n_layers - 1, -1, -1):
            if i == n_layers - 1:  # autograd's gradient is not ours to write over
                g = torch.ops.aten.leaky_relu_backward(g, kept[i + 1], ctx.slope, True)
            else:
                g = torch.ops.aten.leaky_relu_backward.grad_input(g, kept[i + 1], ctx.slope, True, grad_input=g)
            if ctx.needs_input_grad[2 + 2 * i]:
                d_params[2 * i] = row_reduction(g, kept[i])
            if ctx.needs_input_grad[3 + 2 * i]:
                d_params[2 * i + 1] = g.sum(0)
            if i > 0 or ctx.needs_input_grad[0]:
                g = torch.mm(g, weights[i])
        if ctx.needs_input_grad[0]:
            d_points = g.view(*ctx.lead, g.shape[-1])
        return (d_points, None, *d_params)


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
    #: The per-point layers through `_LinearLeakyChain` (True: activations in place, half the tensors kept for
    #: the backward pass) or as `nn.Sequential` (the reference; a test checks that both give the same values
    #: and gradients; bench/bench_training.py measures both).
    fused_layers: bool = True

    def __init__(self, in_channels: int, widths: list[int], negative_slope: float = 0.01) -> None:
        super().__init__()
        if in_channels <= 0 or len(widths) == 0:
            raise ValueError(
                f"PointNetEmbedding: need in_channels > 0 and at least one width, got {in_channels}, {widths}"
            )
        layers, prev = leaky_layers(in_channels, widths, negative_slope)
        self.layers = nn.Sequential(*layers)
        self.in_channels = in_channels
        self.negative_slope = float(negative_slope)
        self.out_dim = 2 * prev

    def forward(self, points: torch.Tensor) -> torch.Tensor:
        """points `(B, N, in_channels)` -> embedding `(B, 2 * widths[-1])`."""
        return self.pool(self.point_features(points))

    def point_features(self, points: torch.Tensor) -> torch.Tensor:
        """points `(B, N, in_channels)` -> per-point features `(B, N, widths[-1])`, before pooling."""
        if points.dim() != 3 or points.shape[-1] != self.in_channels:
            raise ValueError(f"PointNetEmbedding: expected (B, N, {self.in_channels}), got {tuple(points.shape)}")
        if not PointNetEmbedding.fused_layers:
            return self.layers(points)
        params = [t for layer in self.layers if isinstance(layer, nn.Linear) for t in (layer.weight, layer.bias)]
        points, *params = autocast_inputs(points, *params)
        with torch.autocast(points.device.type, enabled=False):
            return _LinearLeakyChain.apply(points, self.negative_slope, *params)

    @staticmethod
    def pool(feats: torch.Tensor) -> torch.Tensor:
        """per-point features `(B, N, W)` -> `(B, 2W)`: max ++ mean over the points."""
        # amax, not max(dim): on CPU max-with-indices over the point axis is much slower forward, which
        # outweighs amax's heavier (mask-based) backward (docs/experiments/benchmarks.md).
        top = max_over_points(feats) if PointNetEmbedding.fused_max_backward else feats.amax(dim=1)
        return torch.cat([top, feats.mean(dim=1)], dim=-1)
