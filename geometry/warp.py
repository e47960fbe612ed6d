"""A smooth space warp driven by handle points (pure functions on tensors).

Every point x moves by a blend of the handles' offsets, weighted by a softmax over the handles of
-|x - h_k|^2 / (2 sigma^2) (a partition of unity: near a handle the point moves with that handle, between
handles it blends them, and equal offsets move all of space rigidly):

    warp(x) = x + sum_k w_k(x) offset_k,      w(x) = softmax_k(-|x - h_k|^2 / (2 sigma^2)).

The decoder's handle warp (`lightning_modules.components.query_warp.QueryWarp`) maps query points into the
frame of the reference handles, and the handle encoder's augmentation moves sample clouds with their handles.
"""

from __future__ import annotations

import torch

__all__ = ["blend_weights", "blend_weights_reference", "handle_warp"]


def blend_weights(points: torch.Tensor, handles: torch.Tensor, sigma: float | torch.Tensor) -> torch.Tensor:
    """points `(B, N, 3)`, handles `(B, k, 3)`, sigma (scalar) -> weights `(B, N, k)` summing to 1 over k.

    softmax_k(-|x - h_k|^2 / 2 sigma^2) = softmax_k((x . h_k - |h_k|^2 / 2) / sigma^2), since |x|^2 is the
    same for every k: one `(N, 3) @ (3, k)` product instead of an `(N, k, 3)` difference array. In float32 even under autocast: bf16 would put errors of ~0.2 into logits of scale 1 / sigma^2."""
    dtype = torch.result_type(points, handles)
    with torch.autocast(points.device.type, enabled=False):
        p, h = points.float(), handles.float()
        logits = torch.baddbmm(-0.5 * h.square().sum(-1).unsqueeze(1), p, h.transpose(1, 2))  # (B, N, k)
        return torch.softmax(logits / (sigma * sigma), dim=-1).to(dtype)


def blend_weights_reference(points: torch.Tensor, handles: torch.Tensor, sigma: float | torch.Tensor) -> torch.Tensor:
    """`blend_weights` as written in the module docstring, from the difference array (tests and benchmarks)."""
    sq = (points.unsqueeze(2) - handles.unsqueeze(1)).pow(2).sum(-1)  # (B, N, k)
    return torch.softmax(-sq / (2 * sigma * sigma), dim=-1)


def handle_warp(
    points: torch.Tensor, handles: torch.Tensor, offsets: torch.Tensor, sigma: float | torch.Tensor
) -> torch.Tensor:
    """points `(B, N, 3)` moved by the blend of offsets `(B, k, 3)` attached to handles `(B, k, 3)` -> `(B, N, 3)`."""
    if points.dim() != 3 or handles.dim() != 3 or handles.shape != offsets.shape or points.shape[0] != handles.shape[0]:
        raise ValueError(
            f"handle_warp: expected points (B, N, 3), handles and offsets (B, k, 3), got "
            f"{tuple(points.shape)}, {tuple(handles.shape)}, {tuple(offsets.shape)}"
        )
    return points + blend_weights(points, handles, sigma) @ offsets
