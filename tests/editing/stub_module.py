"""A linear stand-in for StyleAutoencoderModule whose decode/encode round trip is known in closed form.

The decoder is linear in the latent z = (handles flattened, style): sdf(x) = phi(x) . z with fixed
features phi (L = 3k + S of them). The encoder solves the least-squares problem for z and then applies
a known linear "projection" z -> ref + P (z - ref), so the editor's manifold projection is analytic:
- P = I, ref anything: decode/encode is the identity (an edit moves exactly `step` per round);
- P = alpha I, ref = the shape's latent: re-encoding keeps only alpha of any change (snap-back);
- P = a symmetrisation of two handles: moving one moves its mirror (edit propagation);
- a constant `bias` added after the projection: a re-encoding that is off by the same amount everywhere.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import nn


class LinearStubModule(nn.Module):
    """Same inference API as StyleAutoencoderModule: encode / decoder_cache / decode_cached / decode.

    features: "cos" (random Fourier features of xyz) or "regions" (handle j's features live only where
    x falls into the j-th of k equal slabs of [-1.1, 1.1]; style features everywhere).
    """

    def __init__(self, k: int = 4, style_dim: int = 3, features: str = "cos", seed: int = 0) -> None:
        super().__init__()
        self.k, self.style_dim, self.kind = k, style_dim, features
        self.latent_dim = 3 * k + style_dim
        gen = torch.Generator().manual_seed(seed)
        self.register_buffer("freq", torch.randn(3, self.latent_dim, generator=gen) * 1.5)
        self.register_buffer("phase", torch.rand(self.latent_dim, generator=gen) * 2 * np.pi)
        self.register_buffer("proj", torch.eye(self.latent_dim))
        self.register_buffer("ref", torch.zeros(self.latent_dim))
        self.register_buffer("bias", torch.zeros(self.latent_dim))
        self.dummy = nn.Parameter(torch.zeros(1))  # gives the module a device
        self.decode_calls = 0
        self.modes_seen: set[tuple[bool, bool]] = set()  # (training, grad enabled) during encode

    # ---- the closed-form projection
    def set_projection(
        self, proj: torch.Tensor, ref: torch.Tensor | None = None, bias: torch.Tensor | None = None
    ) -> None:
        self.proj.copy_(proj)
        self.ref.copy_(torch.zeros(self.latent_dim) if ref is None else ref)
        self.bias.copy_(torch.zeros(self.latent_dim) if bias is None else bias)

    def latent(self, handles: torch.Tensor, style: torch.Tensor) -> torch.Tensor:
        return torch.cat([handles.flatten(1), style], dim=-1)

    def features(self, xyz: torch.Tensor) -> torch.Tensor:
        """xyz (B, N, 3) -> (B, N, L)."""
        phi = torch.cos(xyz @ self.freq + self.phase)
        if self.kind == "regions":
            slab = torch.clamp(((xyz[..., 0] + 1.1) / 2.2 * self.k).long(), 0, self.k - 1)  # (B, N)
            mask = torch.ones_like(phi)
            for j in range(self.k):
                mask[..., 3 * j : 3 * j + 3] = (slab == j).unsqueeze(-1).float()
            phi = phi * mask
        return phi

    def encode(self, uniform: torch.Tensor) -> dict[str, torch.Tensor]:
        self.modes_seen.add((self.training, torch.is_grad_enabled()))
        phi = self.features(uniform[..., :3]).double()
        z = torch.linalg.lstsq(phi, uniform[..., 3:].double()).solution[..., 0].float()  # (B, L)
        z = self.ref + (z - self.ref) @ self.proj.T + self.bias
        b = z.shape[0]
        return {
            "handles": z[:, : 3 * self.k].reshape(b, self.k, 3),
            "style": z[:, 3 * self.k :],
            "residual": torch.zeros(b, 1),
        }

    def decoder_cache(self, handles: torch.Tensor, style: torch.Tensor) -> torch.Tensor:
        return self.latent(handles, style)

    def decode_cached(self, cache: torch.Tensor, xyz: torch.Tensor) -> torch.Tensor:
        self.decode_calls += 1
        return (self.features(xyz) * cache[:, None, :]).sum(-1)

    def decode(self, handles: torch.Tensor, style: torch.Tensor, xyz: torch.Tensor) -> torch.Tensor:
        return self.decode_cached(self.decoder_cache(handles, style), xyz)


def mirror_projection(k: int, style_dim: int, a: int, b: int) -> torch.Tensor:
    """P (L, L) that replaces handles a and b by their symmetric average about the plane x = 0:
    h_a' = (h_a + M h_b) / 2, h_b' = M h_a' with M = diag(-1, 1, 1). Idempotent."""
    L = 3 * k + style_dim
    proj = torch.eye(L)
    m = torch.diag(torch.tensor([-1.0, 1.0, 1.0]))
    ia, ib = slice(3 * a, 3 * a + 3), slice(3 * b, 3 * b + 3)
    proj[ia, :] = 0
    proj[ib, :] = 0
    proj[ia, ia] = 0.5 * torch.eye(3)
    proj[ia, ib] = 0.5 * m
    proj[ib, ia] = 0.5 * m
    proj[ib, ib] = 0.5 * torch.eye(3)
    return proj


class SphereUnionModule(nn.Module):
    """Decoder-only stand-in: the surface is a union of spheres of radius r whose centres follow the handles
    by a known fraction, c_k = ref_k + follow * (h_k - ref_k), so sdf(x) = min_k |x - c_k| - r (style unused)."""

    def __init__(self, ref: torch.Tensor, radius: float = 0.1, follow: float = 1.0) -> None:
        super().__init__()
        self.register_buffer("ref", ref.clone().float())
        self.radius, self.follow = float(radius), float(follow)
        self.n_handles = int(ref.shape[0])
        self.dummy = nn.Parameter(torch.zeros(1))

    def decoder_cache(self, handles: torch.Tensor, style: torch.Tensor) -> torch.Tensor:
        return self.ref + self.follow * (handles - self.ref)  # (B, k, 3) sphere centres

    def decode_cached(self, cache: torch.Tensor, xyz: torch.Tensor) -> torch.Tensor:
        return torch.cdist(xyz, cache).min(dim=-1).values - self.radius
