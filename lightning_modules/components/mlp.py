"""Plain multilayer perceptron, and the stack of linear layers with LeakyReLU every network here is built of."""

import torch
from torch import nn


def leaky_layers(in_dim: int, widths: list[int], negative_slope: float = 0.01) -> tuple[list[nn.Module], int]:
    """`[Linear(in_dim, widths[0]), LeakyReLU, Linear(widths[0], widths[1]), LeakyReLU, ...]` and the width they
    end with (`in_dim` for no widths): the hidden part of an MLP, PointNet's per-point layers, a shared trunk."""
    layers: list[nn.Module] = []
    prev = int(in_dim)
    for w in widths:
        layers += [nn.Linear(prev, int(w)), nn.LeakyReLU(negative_slope)]
        prev = int(w)
    return layers, prev


class MLP(nn.Module):
    """Linear layers `in_dim -> hidden[0] -> ... -> hidden[-1] -> out_dim`, LeakyReLU after every hidden
    layer and none after the output layer (the layers that produce latents or points stay linear).

    Input `(..., in_dim)`, output `(..., out_dim)`.
    """

    def __init__(self, in_dim: int, hidden: list[int], out_dim: int, negative_slope: float = 0.01) -> None:
        super().__init__()
        if in_dim <= 0 or out_dim <= 0:
            raise ValueError(f"MLP: in_dim and out_dim must be > 0, got {in_dim}, {out_dim}")
        layers, prev = leaky_layers(in_dim, hidden, negative_slope)
        layers.append(nn.Linear(prev, out_dim))
        self.net = nn.Sequential(*layers)
        self.in_dim, self.out_dim = in_dim, out_dim

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """x `(..., in_dim)` -> `(..., out_dim)`."""
        return self.net(x)
