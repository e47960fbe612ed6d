"""Encoders of the main network: handles f_H, style f_S and residual f_R from 4D SDF samples."""

from typing import Iterable

import torch
import torch.nn.functional as F
from torch import nn

from geometry.warp import grid_gaussians

from lightning_modules.components.mlp import MLP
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

    def __init__(self, n_handles: int, point_widths: list[int], head_widths: list[int], radius: float,
                 neighbours: int, rounds: int = 1, negative_slope: float = 0.01) -> None:
        super().__init__()
        if not point_widths or radius <= 0 or neighbours < 1 or rounds < 1:
            raise ValueError(f"LocalHandleRefiner: need point widths, radius > 0, neighbours >= 1 and rounds >= 1, got "
                             f"{point_widths}, {radius}, {neighbours}, {rounds}")
        self.radius, self.neighbours, self.rounds = float(radius), int(neighbours), int(rounds)
        self.first = nn.Linear(4, int(point_widths[0]))
        self.handle_bias = nn.Parameter(torch.zeros(n_handles, int(point_widths[0])))
        self.point_mlp = MLP(int(point_widths[0]), list(point_widths[1:-1]), int(point_widths[-1]), negative_slope) \
            if len(point_widths) > 1 else None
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
    With `mirror_keep` set, the reading then goes through `mirror_filter` (see there): `forward` returns
    the filtered handles, `read` the unfiltered ones (what the training loss compares with its targets).
    `mirror_keep_first` (None: `mirror_keep`) is the share of the asymmetric part a shape's first encoding
    keeps; `mirror_keep` applies to re-encodings of decoded latents (`forward(..., reencoding=True)`).

    Input `(B, N, 4)`, output `(B, k, 3)`.
    """

    def __init__(self, n_handles: int, embed_widths: list[int], head_widths: list[int], negative_slope: float = 0.01,
                 frame: str = "absolute", frame_temperature: float = 0.05, refine_rounds: int = 0,
                 refine_widths: tuple[int, ...] = (32, 64), refine_radius: float = 0.4, refine_neighbours: int = 128,
                 mirror_keep: float | None = None, mirror_keep_first: float | None = None) -> None:
        super().__init__()
        if n_handles <= 0:
            raise ValueError(f"HandleEncoderNet: n_handles must be > 0, got {n_handles}")
        if frame not in FRAMES or frame_temperature <= 0:
            raise ValueError(f"HandleEncoderNet: frame must be one of {FRAMES} and frame_temperature > 0, got {frame!r}, {frame_temperature}")
        self.n_handles = int(n_handles)
        self.frame, self.frame_temperature = frame, float(frame_temperature)
        self.embedding = PointNetEmbedding(4, embed_widths, negative_slope)
        self.head = MLP(self.embedding.out_dim, list(head_widths), 3 * self.n_handles, negative_slope)
        self.refiner = LocalHandleRefiner(self.n_handles, list(refine_widths), [int(refine_widths[-1])], refine_radius,
                                          refine_neighbours, refine_rounds, negative_slope) if refine_rounds > 0 else None
        if mirror_keep is not None and not 0.0 <= mirror_keep <= 1.0:
            raise ValueError(f"HandleEncoderNet: mirror_keep must lie in [0, 1] or be None, got {mirror_keep}")
        self.mirror_keep = None if mirror_keep is None else float(mirror_keep)
        if mirror_keep_first is not None and (mirror_keep is None or not 0.0 <= mirror_keep_first <= 1.0):
            raise ValueError(f"HandleEncoderNet: mirror_keep_first must lie in [0, 1] and needs mirror_keep, got "
                             f"{mirror_keep_first} with mirror_keep {mirror_keep}")
        self.mirror_keep_first = None if mirror_keep_first is None else float(mirror_keep_first)
        if self.mirror_keep is not None:
            # Every handle's mirror partner (itself on the mirror plane); set from reference handles by
            # `set_mirror_pairs` before training, saved with the weights.
            self.register_buffer("mirror_partner", torch.arange(self.n_handles))

    @classmethod
    def from_config(cls, cfg) -> "HandleEncoderNet":
        """Build from a NetworkConfig."""
        return cls(cfg.n_handles, cfg.embed_widths, cfg.handle_head_widths, cfg.negative_slope,
                   cfg.handle_encoder_frame, cfg.handle_frame_temperature, cfg.handle_refine_rounds,
                   cfg.handle_refine_widths, cfg.handle_refine_radius, cfg.handle_refine_neighbours,
                   cfg.handle_mirror_keep, cfg.handle_mirror_keep_first)

    def surface_centroid(self, samples: torch.Tensor) -> torch.Tensor:
        """samples `(B, N, 4)` -> c `(B, 3)`, the positions' mean weighted by softmax(-|d| / temperature)."""
        weights = torch.softmax(-samples[..., 3].float().abs() / self.frame_temperature, dim=1)
        return (weights.unsqueeze(-1) * samples[..., :3].float()).sum(dim=1).to(samples.dtype)

    def set_mirror_pairs(self, reference: torch.Tensor) -> None:
        """Pair the handles from reference handles `(k, 3)` (e.g. the collection's mean canonical ones):
        j's partner is the handle nearest to j mirrored about the plane x = mean x; pairs that are not
        mutual fall back to each handle being its own partner. A no-op without `mirror_keep`."""
        if self.mirror_keep is None:
            return
        ref = torch.as_tensor(reference, dtype=torch.float64).reshape(self.n_handles, 3)
        mirrored = ref.clone()
        mirrored[:, 0] = 2 * ref[:, 0].mean() - ref[:, 0]
        partner = torch.cdist(mirrored, ref).argmin(dim=1)
        own = torch.arange(self.n_handles)
        self.mirror_partner.copy_(torch.where(partner[partner] == own, partner, own))

    def mirror_filter(self, handles: torch.Tensor, reencoding: bool = True) -> torch.Tensor:
        """handles `(B, k, 3)` -> their mirror-symmetric part plus `mirror_keep` of the rest (an option beyond
        the paper; the identity when mirror_keep is None); with reencoding False, `mirror_keep_first` of the
        rest where that is set.

        About the plane x = c, with M the reflection x -> -x and m(j) the partner of handle j: c is the
        median over the handles of their midpoint with their partner, (x_j + x_m(j)) / 2, so translations
        pass unchanged and a one-sided edit (which moves one midpoint) does not move the plane, as the mean
        of the handles' x would. With d_j = h_j - c e_x,
        sym_j = (d_j + M d_m(j)) / 2, out_j = c e_x + sym_j + mirror_keep (d_j - sym_j). Collections
        that are mirror symmetric then re-encode a one-sided edit as part symmetric (the mirrored handle
        follows) and part kept, which a gradual edit propagates round by round; a symmetric shape reads
        as before. sym + a (d - sym) is idempotent only for a in {0, 1}: a re-encoding of a latent whose
        handles kept a of their asymmetry removes a further 1 - a of it, which a symmetric first encoding
        (`mirror_keep_first` 0) does not leave to remove."""
        if self.mirror_keep is None:
            return handles
        keep = self.mirror_keep if reencoding or self.mirror_keep_first is None else self.mirror_keep_first
        x = handles[..., 0]
        centre = torch.zeros_like(handles[:, :1])
        centre[..., 0] = (0.5 * (x + x[:, self.mirror_partner])).median(dim=1, keepdim=True).values
        d = handles - centre
        mirror = torch.tensor([-1.0, 1.0, 1.0], dtype=handles.dtype, device=handles.device)
        sym = 0.5 * (d + d[:, self.mirror_partner] * mirror)
        return centre + sym + keep * (d - sym)

    def forward(self, samples: torch.Tensor, reencoding: bool = False) -> torch.Tensor:
        """samples `(B, N, 4)` -> handles `(B, k, 3)` (through `mirror_filter`; reencoding: the samples are a
        decoded latent's, not a shape's own)."""
        return self.mirror_filter(self.read(samples), reencoding)

    def read(self, samples: torch.Tensor) -> torch.Tensor:
        """samples `(B, N, 4)` -> the handles as read, before `mirror_filter`, `(B, k, 3)`."""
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

    With ``local_grid = n > 0`` (beyond the paper) the style's last n^3 * local_dim entries are local
    codes, one per anchor of `geometry.warp.anchor_grid(n)`: the embedding's per-point features pooled
    by a softmax over the points of -|x - anchor|^2 / (2 local_sigma^2) (`geometry.warp.grid_gaussians`;
    a Gaussian-weighted mean of the samples near the anchor), then a small MLP with a learned per-anchor
    bias. The decoder reads
    them where they are (`SDFDecoder(local_grid=...)`), so a part is described by the codes around it
    instead of by the one global vector alone.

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
        local_grid: int = 0,
        local_dim: int = 8,
        local_sigma: float = 0.25,
        pool_batch_norm: bool = False,
    ) -> None:
        super().__init__()
        local_size = int(local_grid) ** 3 * int(local_dim) if local_grid else 0
        if style_dim <= 0 or residual_dim < 0 or local_grid < 0 or (local_grid and (local_dim <= 0 or local_sigma <= 0)):
            raise ValueError(f"StyleResidualEncoderNet: need style_dim > 0, residual_dim >= 0, local_grid >= 0 (with "
                             f"local_dim > 0, local_sigma > 0), got {style_dim}, {residual_dim}, {local_grid}, "
                             f"{local_dim}, {local_sigma}")
        if local_size >= style_dim:
            raise ValueError(f"StyleResidualEncoderNet: style_dim {style_dim} must exceed the local codes' "
                             f"{local_grid}^3 x {local_dim} = {local_size} entries (the rest is the global style)")
        self.style_dim, self.residual_dim, self.shared_trunk = int(style_dim), int(residual_dim), bool(shared_trunk)
        self.local_size, self.local_dim, self.local_sigma = local_size, int(local_dim), float(local_sigma)
        self.embedding = PointNetEmbedding(4, embed_widths, negative_slope)
        in_dim = self.embedding.out_dim
        # What the pools share across shapes (the distance field of the average shape at the positions,
        # ~97% of every pooled value) removed, what differs scaled to unit variance: otherwise the style
        # starts almost the same for every shape and the decoder learns to do without it.
        self.pool_norm = nn.BatchNorm1d(in_dim) if pool_batch_norm else None
        global_dim = self.style_dim - local_size
        self.local_grid = int(local_grid)
        if local_size:
            point_width = in_dim // 2
            self.local_in = nn.Linear(point_width, point_width // 4)
            self.local_bias = nn.Parameter(torch.zeros(local_grid ** 3, point_width // 4))
            self.local_out = nn.Linear(point_width // 4, self.local_dim)
            self.negative_slope = float(negative_slope)
        if self.shared_trunk:
            layers: list[nn.Module] = []
            prev = in_dim
            for w in head_widths:
                layers += [nn.Linear(prev, int(w)), nn.LeakyReLU(negative_slope)]
                prev = int(w)
            self.trunk = nn.Sequential(*layers)
            self.style_out = nn.Linear(prev, global_dim)
            self.residual_out = nn.Linear(prev, self.residual_dim) if self.residual_dim > 0 else None
        else:
            self.style_head = MLP(in_dim, list(head_widths), global_dim, negative_slope)
            self.residual_head = MLP(in_dim, list(head_widths), self.residual_dim, negative_slope) if self.residual_dim > 0 else None

    @classmethod
    def from_config(cls, cfg, residual_dim: int | None = None, shared_trunk: bool | None = None) -> "StyleResidualEncoderNet":
        """Build from a NetworkConfig; `residual_dim` / `shared_trunk` override the config's values."""
        return cls(cfg.embed_widths, cfg.style_head_widths, cfg.style_dim,
                   cfg.residual_dim if residual_dim is None else residual_dim,
                   cfg.shared_style_trunk if shared_trunk is None else shared_trunk, cfg.negative_slope,
                   cfg.style_local_grid, cfg.style_local_dim, cfg.style_local_sigma, cfg.style_pool_batch_norm)

    def forward(self, samples: torch.Tensor, track_stats: bool = True) -> tuple[torch.Tensor, torch.Tensor]:
        """samples `(B, N, 4)` -> (style `(B, S)`, residual `(B, R)`).

        track_stats: with `pool_batch_norm`, whether a training-mode call updates the running statistics
        (False for L_ind's re-encodings: other point counts, decoded shapes)."""
        feats = self.embedding.point_features(samples)
        pooled = self.embedding.pool(feats)
        if self.pool_norm is not None:
            norm = self.pool_norm
            pooled = F.batch_norm(pooled, norm.running_mean, norm.running_var, norm.weight, norm.bias,
                                  self.training and samples.shape[0] > 1, norm.momentum if track_stats else 0.0, norm.eps)
        style, residual = self._global(pooled)
        if not self.local_size:
            return style, residual
        near = grid_gaussians(samples[..., :3], self.local_grid, self.local_sigma, normalize=False)  # (B, N, A)
        weights = near / near.sum(1, keepdim=True).clamp_min(1e-30)  # a softmax over the points, per anchor
        pooled = weights.transpose(1, 2).to(feats.dtype) @ feats  # (B, A, W)
        hidden = F.leaky_relu(self.local_in(pooled) + self.local_bias.to(pooled.dtype), self.negative_slope)
        return torch.cat([style, self.local_out(hidden).flatten(1).to(style.dtype)], dim=-1), residual

    @torch.no_grad()
    def recompute_pool_statistics(self, sample_batches: Iterable[torch.Tensor]) -> int:
        """Set the pool norm's running mean and variance to those of the pooled embeddings of every shape in
        `sample_batches` (each `(B, N, 4)`) under the current weights; returns the number of shapes (0
        without `pool_batch_norm`).

        The running averages training leaves mix the statistics of past weights and of other sample positions
        (a max pool over one set of positions adds an offset common to every shape, which a training batch's
        own mean removes); the pooled values differ between shapes by ~1e-3 (variance ~3e-6, below the
        norm's eps), so an offset of a few 1e-4 moves every style in eval mode. For averaged weights this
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

    def _global(self, emb: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """pooled embedding `(B, E)` -> (global style `(B, S - local entries)`, residual `(B, R)`)."""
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
