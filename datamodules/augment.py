"""Geometric augmentation of the handle encoder's training batches: new shapes made from the collection's,
sampled exactly where the real ones are.

A transformed shape T(X) (moved, stretched, warped with its handles) is sampled at the batch's own
uniform positions p: its signed distance there is X's at T^{-1}(p), read off X's samples at the
collection's shared positions by `geometry.sdf_interp.ScatteredSDF`. The positions stay those of every
other batch, so an encoder cannot tell an augmented cloud from a real one by its layout (moving the
sample positions instead lets it read a stretch off the stretched sampling box and ignore the shape).
The distances are those of X at the preimage: exact for translations, with the exact zero set (the
transformed surface) for stretches and warps; for stretches they are then divided by the norm of their
gradient through the stretch (first order: the distance to the stretched surface, not the stretched
distance, which an encoder would otherwise learn to read as "not stretched"). The target handles are T(h).

Handle perturbations are the denoising part (paper Section 3.4: re-encoding projects back toward the
manifold of plausible shapes): every handle of an item moves on its own, the shape is warped with it,
and the target keeps the part of the perturbation that lies in the collection's principal handle
subspace (symmetric changes of a symmetric collection) and only `off_manifold_keep` of the rest. An
encoder trained so reads plausible edits faithfully and pulls implausible ones (one wing longer than the
other) part of the way back, which a gradual edit then propagates round by round.
"""

from __future__ import annotations

import torch

from datamodules.config import AugmentConfig
from geometry.sdf_interp import ScatteredSDF
from geometry.warp import handle_warp

__all__ = ["HandleAugmentation", "principal_projection", "invert_warp"]


def principal_projection(handles: torch.Tensor, variance: float = 0.99) -> torch.Tensor:
    """Projection `(3k, 3k)` onto the principal subspace holding `variance` of the variance of the
    handle sets `(n, k, 3)` about their mean (the identity for variance >= 1 or fewer than 2 sets)."""
    flat = torch.as_tensor(handles).reshape(len(handles), -1).double()
    if variance >= 1.0 or flat.shape[0] < 2:
        return torch.eye(flat.shape[1])
    _, s, vh = torch.linalg.svd(flat - flat.mean(dim=0), full_matrices=False)
    share = (s**2).cumsum(0) / (s**2).sum().clamp_min(1e-30)
    basis = vh[: int((share < variance).sum()) + 1].T  # (3k, r)
    return (basis @ basis.T).float()


def invert_warp(
    points: torch.Tensor, handles: torch.Tensor, offsets: torch.Tensor, sigma: float, iterations: int = 4
) -> torch.Tensor:
    """x with handle_warp(x, handles, offsets, sigma) = points, by fixed-point iteration (the warp is a
    small smooth displacement). points `(B, N, 3)` -> `(B, N, 3)`."""
    x = points
    for _ in range(int(iterations)):
        x = points - (handle_warp(x, handles, offsets, sigma) - x)
    return x


class HandleAugmentation:
    """Makes augmented handle-encoder batches (see the module docstring).

    positions `(M, 3)`: the collection's shared uniform positions; uniform_sdf `(S, M)` every shape's
    distances there; handles `(S, k, 3)` every shape's canonical handles; projection `(3k, 3k)` from
    `principal_projection` of the training shapes' handles (None: the identity).
    Call with the batch's `index (B,)`, subset `(Nu,)` of the positions and `handles (B, k, 3)`
    -> (uniform `(B, Nu, 4)`, target handles `(B, k, 3)`, source `(B,)`: the batch item each new one is
    made from), randomness from torch's global generator. With `cfg.paired`, item 2i + 1 becomes item
    2i's shape with the same transforms but no perturbation (source[2i + 1] = 2i; see `pair_index`).
    """

    def __init__(
        self,
        cfg: AugmentConfig,
        positions: torch.Tensor,
        uniform_sdf: torch.Tensor,
        projection: torch.Tensor | None = None,
    ) -> None:
        self.cfg = cfg.validate()
        self.positions = torch.as_tensor(positions, dtype=torch.float32)
        self.uniform_sdf = uniform_sdf
        self.interpolate = ScatteredSDF(self.positions.numpy())
        self.projection = projection

    @property
    def active(self) -> bool:
        c = self.cfg
        return max(c.translation, c.scale, c.blend, c.perturb, c.sdf_noise) > 0

    def __call__(
        self, index: torch.Tensor, subset: torch.Tensor, handles: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        c = self.cfg
        b, k = handles.shape[:2]
        pairs = self.pair_index(b) if c.paired else None
        source = torch.arange(b)
        if pairs is not None:  # odd items repeat the even ones; every random draw below is copied alike
            source[pairs[:, 1]] = pairs[:, 0]
            index, handles = index[source], handles[source]
        p = self.positions[subset].expand(b, -1, -1)  # where the new shapes are sampled
        # Forward maps, applied to the handles now and inverted on the positions below (last one first).
        steps: list[tuple[str, tuple]] = []
        target = handles.float()

        def draw(*shape: int) -> torch.Tensor:
            values = torch.rand(b, *shape)
            if pairs is not None:
                values[pairs[:, 1]] = values[pairs[:, 0]]
            return values

        if c.blend > 0 and b > 1:
            offsets = draw(1, 1) * c.blend * (target.roll(-2 if pairs is not None else -1, dims=0) - target)
            steps.append(("warp", (target, offsets)))
            target = target + offsets
        if c.perturb > 0:
            chosen = (draw(1, 1) < c.perturb_fraction).float()
            if pairs is not None:
                chosen[pairs[:, 1]] = 0.0
            offsets = chosen * (draw(k, 3) * 2 - 1) * c.perturb
            steps.append(("warp", (target, offsets)))
            flat = offsets.reshape(b, -1)
            inside = flat if self.projection is None else flat @ self.projection.T
            target = target + (inside + c.off_manifold_keep * (flat - inside)).reshape(b, k, 3)
        if c.scale > 0:
            factors = 1.0 + (draw(1, 3) * 2 - 1) * c.scale
            steps.append(("scale", (factors,)))
            target = target * factors
        if c.translation > 0:
            shift = (draw(1, 3) * 2 - 1) * c.translation
            steps.append(("shift", (shift,)))
            target = target + shift
        q = p
        inverse_scale = torch.ones(b, 1, 3)  # the diagonal Jacobian of T^-1's stretch
        for kind, args in reversed(steps):
            if kind == "shift":
                q = q - args[0]
            elif kind == "scale":
                q = q / args[0]
                inverse_scale = inverse_scale / args[0]
            else:
                q = invert_warp(q, args[0], args[1], c.sigma)
        if steps:
            dist, grad = self.interpolate.fit(self.uniform_sdf[index], q)
            if c.scale > 0:  # eikonal renormalisation through the stretch (first order)
                dist = dist * grad.norm(dim=-1) / (grad * inverse_scale).norm(dim=-1).clamp_min(1e-6)
        else:
            dist = self.uniform_sdf[index][:, subset].float()
        if c.sdf_noise > 0:
            dist = dist + (torch.rand_like(dist) * 2 - 1) * c.sdf_noise
        return torch.cat([p, dist.unsqueeze(-1)], dim=-1), target.to(handles.dtype), source

    @staticmethod
    def pair_index(batch_size: int) -> torch.Tensor:
        """`(P, 2)` item indices (2i, 2i + 1) of the perturbed/unperturbed pairs of a paired batch."""
        even = torch.arange(0, batch_size - 1, 2)
        return torch.stack([even, even + 1], dim=1)
