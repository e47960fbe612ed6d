"""Encoders of the main network: handles f_H, style f_S and residual f_R from 4D SDF samples."""

from collections.abc import Iterable
from functools import partial

import torch
import torch.nn.functional as F
from torch import nn

from lightning_modules.components.mlp import MLP, leaky_layers
from lightning_modules.components.pointnet import PointNetEmbedding
from lightning_modules.components.registry import HANDLE_ENCODER_WRAPPERS


class HandleEncoderNet(nn.Module):
    """f_H: its own PointNet embedding of the 4D samples (xyz + distance), an MLP, k handles (the MLP outputs
    their coordinates, the paper), through the wrappers added by `add_wrapper` in order.

    `from_config` adds the wrappers `network.handle_encoder.wrappers` names, picked by name from
    `components.registry.HANDLE_ENCODER_WRAPPERS` in its order (beyond the paper: `CentroidFrame` reads the
    samples relative to their near-surface centroid, `LocalHandleRefiner` corrects every handle from its
    neighbourhood). A wrapper is registered under its name, so its weights are `<name>.*` of the state dict.

    Input `(B, N, 4)`, output `(B, k, 3)`.
    """

    def __init__(
        self, n_handles: int, embed_widths: list[int], head_widths: list[int], negative_slope: float = 0.01
    ) -> None:
        super().__init__()
        if n_handles <= 0:
            raise ValueError(f"HandleEncoderNet: n_handles must be > 0, got {n_handles}")
        self.n_handles = int(n_handles)
        self.embedding = PointNetEmbedding(4, embed_widths, negative_slope)
        self.head = MLP(self.embedding.out_dim, list(head_widths), 3 * self.n_handles, negative_slope)
        self.wrapper_names: tuple[str, ...] = ()

    @classmethod
    def from_config(cls, cfg) -> "HandleEncoderNet":
        """Build from a NetworkConfig (`network.handle_encoder`), its wrappers after its own layers."""
        section = cfg.handle_encoder
        net = cls(cfg.n_handles, section.embed_widths, section.head_widths, cfg.negative_slope)
        for name, build in HANDLE_ENCODER_WRAPPERS.items():
            if getattr(section.wrappers, name) is not None:
                net.add_wrapper(name, build.from_config(getattr(section.wrappers, name), cfg))
        return net

    def add_wrapper(self, name: str, wrapper: nn.Module) -> "HandleEncoderNet":
        """Wrap the reading so far with `wrapper` (its `forward(samples, inner)`), registered as attribute `name`."""
        if name in self.wrapper_names or hasattr(self, name):
            raise ValueError(f"HandleEncoderNet: {name!r} is taken")
        self.add_module(name, wrapper)
        self.wrapper_names += (name,)
        return self

    def read(self, samples: torch.Tensor) -> torch.Tensor:
        """The unwrapped reading: samples `(B, N, 4)` -> the MLP's handles `(B, k, 3)`."""
        return self.head(self.embedding(samples)).view(samples.shape[0], self.n_handles, 3)

    def forward(self, samples: torch.Tensor) -> torch.Tensor:
        """samples `(B, N, 4)` -> handles `(B, k, 3)`."""
        reading = self.read
        for name in self.wrapper_names:
            reading = partial(getattr(self, name), inner=reading)
        return reading(samples)


class StyleResidualEncoderNet(nn.Module):
    """f_S and f_R: one shared 4D PointNet embedding, then either one shared hidden MLP with two linear
    output layers (`shared_trunk=True`, the paper's "one joint encoder for style and residual", which also
    matches its 4.5M parameter count) or two separate MLPs.

    Input `(B, N, 4)`, output `(style (B, S), residual (B, R))`; with `residual_dim=0` there is no
    residual layer and the residual is an empty `(B, 0)` tensor.

    With ``pool_batch_norm`` (beyond the paper) the pooled embedding is batch-normalised before the
    heads (running statistics in eval mode).
    """

    def __init__(
        self,
        embed_widths: list[int],
        head_widths: list[int],
        style_dim: int,
        residual_dim: int,
        shared_trunk: bool = True,
        negative_slope: float = 0.01,
        pool_batch_norm: bool = False,
    ) -> None:
        super().__init__()
        if style_dim <= 0 or residual_dim < 0:
            raise ValueError(
                f"StyleResidualEncoderNet: need style_dim > 0 and residual_dim >= 0, got {style_dim}, {residual_dim}"
            )
        self.style_dim, self.residual_dim, self.shared_trunk = int(style_dim), int(residual_dim), bool(shared_trunk)
        self.embedding = PointNetEmbedding(4, embed_widths, negative_slope)
        in_dim = self.embedding.out_dim
        # What the pools share across shapes (the distance field of the average shape at the positions, most
        # of every pooled value) removed, what differs scaled to unit variance: otherwise the style starts
        # almost the same for every shape and the decoder learns to do without it.
        self.pool_norm = nn.BatchNorm1d(in_dim) if pool_batch_norm else None
        if self.shared_trunk:
            layers, prev = leaky_layers(in_dim, head_widths, negative_slope)
            self.trunk = nn.Sequential(*layers)
            self.style_out = nn.Linear(prev, self.style_dim)
            self.residual_out = nn.Linear(prev, self.residual_dim) if self.residual_dim > 0 else None
        else:
            self.style_head = MLP(in_dim, list(head_widths), self.style_dim, negative_slope)
            self.residual_head = (
                MLP(in_dim, list(head_widths), self.residual_dim, negative_slope) if self.residual_dim > 0 else None
            )

    @classmethod
    def from_config(
        cls, cfg, residual_dim: int | None = None, shared_trunk: bool | None = None
    ) -> "StyleResidualEncoderNet":
        """Build from a NetworkConfig (`network.style_encoder`); `residual_dim` / `shared_trunk` override its values."""
        section = cfg.style_encoder
        return cls(
            section.embed_widths,
            section.head_widths,
            section.style_dim,
            section.residual_dim if residual_dim is None else residual_dim,
            section.shared_trunk if shared_trunk is None else shared_trunk,
            cfg.negative_slope,
            section.pool_batch_norm,
        )

    def forward(self, samples: torch.Tensor, track_stats: bool = True) -> tuple[torch.Tensor, torch.Tensor]:
        """samples `(B, N, 4)` -> (style `(B, S)`, residual `(B, R)`).

        track_stats: with `pool_batch_norm`, whether a training-mode call updates the running statistics
        (False for L_ind's re-encodings: other point counts, decoded shapes)."""
        pooled = self.embedding.pool(self.embedding.point_features(samples))
        if self.pool_norm is not None:
            norm = self.pool_norm
            pooled = F.batch_norm(
                pooled,
                norm.running_mean,
                norm.running_var,
                norm.weight,
                norm.bias,
                self.training and samples.shape[0] > 1,
                norm.momentum if track_stats else 0.0,
                norm.eps,
            )
        return self._heads(pooled)

    @torch.no_grad()
    def recompute_pool_statistics(self, sample_batches: Iterable[torch.Tensor]) -> int:
        """Set the pool norm's running mean and variance to those of the pooled embeddings of every shape in
        `sample_batches` (each `(B, N, 4)`) under the current weights; returns the number of shapes (0
        without `pool_batch_norm`).

        The running averages training leaves mix the statistics of past weights and of other sample positions
        (a max pool over one set of positions adds an offset common to every shape, which a training batch's
        own mean removes); the pooled values differ between shapes by far less than their common part
        (their variance can lie below the norm's eps), so a small offset moves every style in eval mode. For averaged weights this
        is SWA's `update_bn`; `sample_batches` should hold the positions the encoder will read."""
        if self.pool_norm is None:
            return 0
        pooled = torch.cat([self.embedding.pool(self.embedding.point_features(s)).float() for s in sample_batches])
        if len(pooled) < 2:
            raise ValueError(f"recompute_pool_statistics needs at least 2 shapes, got {len(pooled)}")
        norm = self.pool_norm
        norm.running_mean.copy_(pooled.mean(0))
        norm.running_var.copy_(pooled.var(0))  # unbiased, as BatchNorm's running variance
        return len(pooled)

    def _heads(self, emb: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """pooled embedding `(B, E)` -> (style `(B, S)`, residual `(B, R)`)."""
        if self.shared_trunk:
            h = self.trunk(emb)
            style = self.style_out(h)
            residual = self.residual_out(h) if self.residual_out is not None else h.new_zeros(h.shape[0], 0)
        else:
            style = self.style_head(emb)
            residual = self.residual_head(emb) if self.residual_head is not None else emb.new_zeros(emb.shape[0], 0)
        return style, residual

    def style(self, samples: torch.Tensor) -> torch.Tensor:
        """samples `(B, N, 4)` -> style `(B, S)`."""
        return self.forward(samples)[0]
