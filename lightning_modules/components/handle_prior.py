"""A learned prior over the collection's handle sets: the decoder draws the nearest plausible shape of a handle set."""

import torch
from torch import nn

from lightning_modules.components.mlp import MLP


class HandlePrior(nn.Module):
    """g(h) = h + MLP(h - r), a denoiser of whole handle sets (an option beyond the paper, learned).

    Trained to map a collection's handle set with small independent noise back to the set itself (`denoising_loss`),
    it keeps a move along the collection's handle sets (toward another shape's) and removes most of a move across
    them (one handle alone, independent noise). The decoder reads g(h) instead of h, so an implausible handle set
    is drawn as the nearest plausible shape, and a re-encoding of it (the paper's projection) reports what the
    collection makes of the edit: a one-sided move of a wing tip, drawn as the wing pair moved, propagates to the
    mirrored handle because the collection is symmetric, not because a symmetry was written in.
    r is a buffer (the collection's mean canonical handles, set before training, saved with the weights); the
    MLP's output layer starts at zero, so an untrained prior is the identity.

    handles `(B, k, 3)` -> `(B, k, 3)`.
    """

    def __init__(self, n_handles: int, widths: list[int], negative_slope: float = 0.01) -> None:
        super().__init__()
        if n_handles <= 0 or not widths:
            raise ValueError(f"HandlePrior: need n_handles > 0 and hidden widths, got {n_handles}, {widths}")
        self.n_handles = int(n_handles)
        self.mlp = MLP(3 * self.n_handles, list(widths), 3 * self.n_handles, negative_slope)
        last = self.mlp.net[-1]
        nn.init.zeros_(last.weight)
        nn.init.zeros_(last.bias)
        self.register_buffer("reference", torch.zeros(self.n_handles, 3))

    def forward(self, handles: torch.Tensor) -> torch.Tensor:
        """handles `(B, k, 3)` -> g(handles) `(B, k, 3)`."""
        rel = (handles - self.reference.to(handles.dtype)).flatten(1)
        return handles + self.mlp(rel).view_as(handles).to(handles.dtype)

    def denoising_loss(self, handles: torch.Tensor, noise: float) -> torch.Tensor:
        """Mean over the batch of ||g(h + e) - h||^2 summed over the handles, e ~ N(0, noise^2) per coordinate,
        for handle sets `(B, k, 3)` of the collection (targets, no gradient) -> scalar."""
        clean = handles.detach()
        noisy = clean + noise * torch.randn_like(clean)
        return (self(noisy) - clean).pow(2).sum(dim=(1, 2)).mean()
