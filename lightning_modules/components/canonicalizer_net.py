"""Point-cloud autoencoder whose output neurons localise (the canonicalizer, paper Section 3.4)."""

import torch
from torch import nn

from lightning_modules.components.mlp import MLP
from lightning_modules.components.pointnet import PointNetEmbedding


class CanonicalizerNet(nn.Module):
    """PointNet embedding (3D input) -> linear layers to a code -> linear layers to P points.

    Paper: embedding 64-128-1024 (max ++ avg = 2048), encoder 512-256-256, decoder 256-512-6144 (2048
    points). The code layer and the output layer are linear; every other layer has a LeakyReLU.

    Input `(B, N, 3)`, output `(B, P, 3)`.
    """

    def __init__(
        self,
        n_points: int,
        embed_widths: list[int],
        encoder_widths: list[int],
        decoder_widths: list[int],
        negative_slope: float = 0.01,
    ) -> None:
        super().__init__()
        if n_points <= 0 or len(encoder_widths) == 0:
            raise ValueError(
                f"CanonicalizerNet: need n_points > 0 and encoder widths, got {n_points}, {encoder_widths}"
            )
        self.n_points = int(n_points)
        self.embedding = PointNetEmbedding(3, embed_widths, negative_slope)
        self.encoder = MLP(self.embedding.out_dim, list(encoder_widths[:-1]), int(encoder_widths[-1]), negative_slope)
        self.decoder = MLP(int(encoder_widths[-1]), list(decoder_widths), 3 * self.n_points, negative_slope)
        self.act = nn.LeakyReLU(negative_slope)

    @classmethod
    def from_config(cls, cfg) -> "CanonicalizerNet":
        """Build from a NetworkConfig (`network.canonicalizer`)."""
        section = cfg.canonicalizer
        return cls(
            section.points, section.embed_widths, section.encoder_widths, section.decoder_widths, cfg.negative_slope
        )

    def encode(self, points: torch.Tensor) -> torch.Tensor:
        """points `(B, N, 3)` -> code `(B, encoder_widths[-1])`."""
        return self.encoder(self.embedding(points))

    def decode(self, code: torch.Tensor) -> torch.Tensor:
        """code `(B, C)` -> points `(B, P, 3)`."""
        # The decoder's first layer follows the (linear) code layer, so it gets the activation here.
        return self.decoder(self.act(code)).view(code.shape[0], self.n_points, 3)

    def forward(self, points: torch.Tensor) -> torch.Tensor:
        """points `(B, N, 3)` -> reconstructed points `(B, P, 3)`."""
        return self.decode(self.encode(points))
