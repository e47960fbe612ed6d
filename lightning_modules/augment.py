"""Geometric augmentation of the handle encoder's training batches (pure functions on tensors).

A shape moved, stretched or deformed must move its handles alike. Sample clouds (xyz + signed distance)
are transformed by moving their positions and keeping the distances: exact for translations (the SDF of
a translated shape at translated points), and a sample of a function whose zero set is exactly the
transformed surface for the stretches and warps. The handles go through the same map.
"""

from __future__ import annotations

import torch

from geometry.warp import handle_warp


def augment_handle_batch(samples: torch.Tensor, handles: torch.Tensor, translation: float = 0.0, scale: float = 0.0,
                         blend: float = 0.0, sigma: float = 0.3) -> tuple[torch.Tensor, torch.Tensor]:
    """samples `(B, N, 4)`, handles `(B, k, 3)` -> both transformed, per item, by (in this order)
    - a handle warp (`geometry.warp.handle_warp`, width `sigma`) moving the item's handles a fraction
      U[0, blend] of the way toward the next item's handles (a plausible deformation: toward another shape),
    - a per-axis scaling about the origin by factors U[1 - scale, 1 + scale],
    - a translation U[-translation, translation]^3.
    Zero amounts leave the batch as it is. Randomness from torch's global generator.
    """
    xyz, dist = samples[..., :3], samples[..., 3:]
    b = samples.shape[0]
    if blend > 0 and b > 1:
        amount = torch.rand(b, 1, 1, device=samples.device) * blend
        offsets = amount * (handles.roll(-1, dims=0) - handles)
        both = handle_warp(torch.cat([xyz, handles], dim=1), handles, offsets, sigma)
        xyz, handles = both[:, : xyz.shape[1]], both[:, xyz.shape[1]:]
    if scale > 0:
        factors = 1.0 + (torch.rand(b, 1, 3, device=samples.device) * 2 - 1) * scale
        xyz, handles = xyz * factors, handles * factors
    if translation > 0:
        shift = (torch.rand(b, 1, 3, device=samples.device) * 2 - 1) * translation
        xyz, handles = xyz + shift, handles + shift
    return torch.cat([xyz, dist], dim=-1), handles
