"""Encoders of the main network: handles f_H, style f_S and residual f_R from 4D SDF samples."""

import torch
from torch import nn

from lightning_modules.components.mlp import MLP
from lightning_modules.components.pointnet import PointNetEmbedding


FRAMES = ("absolute", "surface_centroid")


class HandleEncoderNet(nn.Module):
    """f_H: its own PointNet embedding of the 4D samples (xyz + distance), an MLP, k handles.

    frame "absolute" (the paper): the MLP outputs the handles' coordinates. "surface_centroid": the
    samples are first expressed relative to c, the mean of their positions weighted by
    softmax(-|d| / frame_temperature) (the samples nearest the surface count), and the MLP's output is
    added to c: a translated shape moves c, hence every handle, by the translation without the network
    having to learn it. c is a smooth function of the distances, so gradients pass through it.

    Input `(B, N, 4)`, output `(B, k, 3)`.
    """

    def __init__(self, n_handles: int, embed_widths: list[int], head_widths: list[int], negative_slope: float = 0.01,
                 frame: str = "absolute", frame_temperature: float = 0.05) -> None:
        super().__init__()
        if n_handles <= 0:
            raise ValueError(f"HandleEncoderNet: n_handles must be > 0, got {n_handles}")
        if frame not in FRAMES or frame_temperature <= 0:
            raise ValueError(f"HandleEncoderNet: frame must be one of {FRAMES} and frame_temperature > 0, got {frame!r}, {frame_temperature}")
        self.n_handles = int(n_handles)
        self.frame, self.frame_temperature = frame, float(frame_temperature)
        self.embedding = PointNetEmbedding(4, embed_widths, negative_slope)
        self.head = MLP(self.embedding.out_dim, list(head_widths), 3 * self.n_handles, negative_slope)

    @classmethod
    def from_config(cls, cfg) -> "HandleEncoderNet":
        """Build from a NetworkConfig."""
        return cls(cfg.n_handles, cfg.embed_widths, cfg.handle_head_widths, cfg.negative_slope,
                   cfg.handle_encoder_frame, cfg.handle_frame_temperature)

    def surface_centroid(self, samples: torch.Tensor) -> torch.Tensor:
        """samples `(B, N, 4)` -> c `(B, 3)`, the positions' mean weighted by softmax(-|d| / temperature)."""
        weights = torch.softmax(-samples[..., 3].float().abs() / self.frame_temperature, dim=1)
        return (weights.unsqueeze(-1) * samples[..., :3].float()).sum(dim=1).to(samples.dtype)

    def forward(self, samples: torch.Tensor) -> torch.Tensor:
        """samples `(B, N, 4)` -> handles `(B, k, 3)`."""
        if self.frame == "absolute":
            return self.head(self.embedding(samples)).view(samples.shape[0], self.n_handles, 3)
        centre = self.surface_centroid(samples)  # (B, 3)
        local = torch.cat([samples[..., :3] - centre.unsqueeze(1), samples[..., 3:]], dim=-1)
        return centre.unsqueeze(1) + self.head(self.embedding(local)).view(samples.shape[0], self.n_handles, 3)


class StyleResidualEncoderNet(nn.Module):
    """f_S and f_R: one shared 4D PointNet embedding, then either one shared hidden MLP with two linear
    output layers (`shared_trunk=True`, the paper's "one joint encoder for style and residual", which also
    matches its 4.5M parameter count) or two separate MLPs.

    Input `(B, N, 4)`, output `(style (B, S), residual (B, R))`; with `residual_dim=0` there is no
    residual layer and the residual is an empty `(B, 0)` tensor.
    """

    def __init__(
        self,
        embed_widths: list[int],
        head_widths: list[int],
        style_dim: int,
        residual_dim: int,
        shared_trunk: bool = True,
        negative_slope: float = 0.01,
    ) -> None:
        super().__init__()
        if style_dim <= 0 or residual_dim < 0:
            raise ValueError(f"StyleResidualEncoderNet: need style_dim > 0, residual_dim >= 0, got {style_dim}, {residual_dim}")
        self.style_dim, self.residual_dim, self.shared_trunk = int(style_dim), int(residual_dim), bool(shared_trunk)
        self.embedding = PointNetEmbedding(4, embed_widths, negative_slope)
        in_dim = self.embedding.out_dim
        if self.shared_trunk:
            layers: list[nn.Module] = []
            prev = in_dim
            for w in head_widths:
                layers += [nn.Linear(prev, int(w)), nn.LeakyReLU(negative_slope)]
                prev = int(w)
            self.trunk = nn.Sequential(*layers)
            self.style_out = nn.Linear(prev, self.style_dim)
            self.residual_out = nn.Linear(prev, self.residual_dim) if self.residual_dim > 0 else None
        else:
            self.style_head = MLP(in_dim, list(head_widths), self.style_dim, negative_slope)
            self.residual_head = MLP(in_dim, list(head_widths), self.residual_dim, negative_slope) if self.residual_dim > 0 else None

    @classmethod
    def from_config(cls, cfg, residual_dim: int | None = None, shared_trunk: bool | None = None) -> "StyleResidualEncoderNet":
        """Build from a NetworkConfig; `residual_dim` / `shared_trunk` override the config's values."""
        return cls(cfg.embed_widths, cfg.style_head_widths, cfg.style_dim,
                   cfg.residual_dim if residual_dim is None else residual_dim,
                   cfg.shared_style_trunk if shared_trunk is None else shared_trunk, cfg.negative_slope)

    def forward(self, samples: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """samples `(B, N, 4)` -> (style `(B, S)`, residual `(B, R)`)."""
        emb = self.embedding(samples)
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
