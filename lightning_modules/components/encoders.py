"""Encoders of the main network: handles f_H, style f_S and residual f_R from 4D SDF samples."""

from collections.abc import Iterable

import torch
import torch.nn.functional as F
from torch import nn

from lightning_modules.components.mlp import MLP, leaky_layers
from lightning_modules.components.pointnet import PointNetEmbedding

FRAMES = ("absolute", "surface_centroid")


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

    samples `(B, N, 4)`, handles `(B, k, 3)` -> handles `(B, k, 3)`.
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

    def forward(self, samples: torch.Tensor, handles: torch.Tensor) -> torch.Tensor:
        """samples `(B, N, 4)`, handles `(B, k, 3)` -> the handles after `rounds` refinements `(B, k, 3)`."""
        for _ in range(self.rounds):
            handles = self.refine_once(samples, handles)
        return handles


class HandleEncoderNet(nn.Module):
    """f_H: its own PointNet embedding of the 4D samples (xyz + distance), an MLP, k handles.

    frame "absolute" (the paper): the MLP outputs the handles' coordinates. "surface_centroid": the
    samples are first expressed relative to c, the mean of their positions weighted by
    softmax(-|d| / frame_temperature) (the samples nearest the surface count), and the MLP's output is
    added to c: a translated shape moves c, hence every handle, by the translation without the network
    having to learn it. c is a smooth function of the distances, so gradients pass through it.
    With `refine_rounds > 0` a `LocalHandleRefiner` then corrects every handle from its neighbourhood.

    Input `(B, N, 4)`, output `(B, k, 3)`.
    """

    def __init__(
        self,
        n_handles: int,
        embed_widths: list[int],
        head_widths: list[int],
        negative_slope: float = 0.01,
        frame: str = "absolute",
        frame_temperature: float = 0.05,
        refine_rounds: int = 0,
        refine_widths: tuple[int, ...] = (32, 64),
        refine_radius: float = 0.4,
        refine_neighbours: int = 128,
    ) -> None:
        super().__init__()
        if n_handles <= 0:
            raise ValueError(f"HandleEncoderNet: n_handles must be > 0, got {n_handles}")
        if frame not in FRAMES or frame_temperature <= 0:
            raise ValueError(
                f"HandleEncoderNet: frame must be one of {FRAMES} and frame_temperature > 0, got {frame!r}, {frame_temperature}"
            )
        self.n_handles = int(n_handles)
        self.frame, self.frame_temperature = frame, float(frame_temperature)
        self.embedding = PointNetEmbedding(4, embed_widths, negative_slope)
        self.head = MLP(self.embedding.out_dim, list(head_widths), 3 * self.n_handles, negative_slope)
        self.refiner = (
            LocalHandleRefiner(
                self.n_handles,
                list(refine_widths),
                [int(refine_widths[-1])],
                refine_radius,
                refine_neighbours,
                refine_rounds,
                negative_slope,
            )
            if refine_rounds > 0
            else None
        )

    @classmethod
    def from_config(cls, cfg) -> "HandleEncoderNet":
        """Build from a NetworkConfig."""
        return cls(
            cfg.n_handles,
            cfg.embed_widths,
            cfg.handle_head_widths,
            cfg.negative_slope,
            cfg.handle_encoder_frame,
            cfg.handle_frame_temperature,
            cfg.handle_refine_rounds,
            cfg.handle_refine_widths,
            cfg.handle_refine_radius,
            cfg.handle_refine_neighbours,
        )

    def surface_centroid(self, samples: torch.Tensor) -> torch.Tensor:
        """samples `(B, N, 4)` -> c `(B, 3)`, the positions' mean weighted by softmax(-|d| / temperature)."""
        weights = torch.softmax(-samples[..., 3].float().abs() / self.frame_temperature, dim=1)
        return (weights.unsqueeze(-1) * samples[..., :3].float()).sum(dim=1).to(samples.dtype)

    def forward(self, samples: torch.Tensor) -> torch.Tensor:
        """samples `(B, N, 4)` -> handles `(B, k, 3)`."""
        if self.frame == "absolute":
            handles = self.head(self.embedding(samples)).view(samples.shape[0], self.n_handles, 3)
        else:
            centre = self.surface_centroid(samples)  # (B, 3)
            local = torch.cat([samples[..., :3] - centre.unsqueeze(1), samples[..., 3:]], dim=-1)
            handles = centre.unsqueeze(1) + self.head(self.embedding(local)).view(samples.shape[0], self.n_handles, 3)
        return handles if self.refiner is None else self.refiner(samples, handles)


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
        """Build from a NetworkConfig; `residual_dim` / `shared_trunk` override the config's values."""
        return cls(
            cfg.embed_widths,
            cfg.style_head_widths,
            cfg.style_dim,
            cfg.residual_dim if residual_dim is None else residual_dim,
            cfg.shared_style_trunk if shared_trunk is None else shared_trunk,
            cfg.negative_slope,
            cfg.style_pool_batch_norm,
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
