"""Augmented handle-encoder batches: shapes sampled at the batch's own positions, handles moved alike."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from datamodules.augment import HandleAugmentation, invert_warp, principal_projection
from datamodules.config import AugmentConfig
from geometry.sdf_interp import ScatteredSDF
from geometry.warp import blend_weights, handle_warp

POSITIONS = torch.from_numpy(np.random.default_rng(0).uniform(-1.1, 1.1, (20000, 3)).astype(np.float32))
CENTRES = torch.tensor([[0.1, 0.0, 0.0], [-0.2, 0.1, 0.05], [0.0, -0.1, 0.2]])


def _sphere_sdf(points: torch.Tensor, centres: torch.Tensor, radius: float = 0.5) -> torch.Tensor:
    """points (B, N, 3) or (N, 3) shared, centres (B, 3) -> (B, N)."""
    pts = points if points.dim() == 3 else points.expand(len(centres), -1, -1)
    return torch.linalg.norm(pts - centres[:, None], dim=-1) - radius


def test_scattered_sdf_is_exact_for_linear_fields_and_close_for_a_sphere() -> None:
    interp = ScatteredSDF(POSITIONS.numpy())
    queries = torch.rand(2, 300, 3) * 1.8 - 0.9
    a = torch.tensor([[0.3, -0.5, 0.2], [1.0, 0.0, 0.0]])
    linear = POSITIONS @ a.T + torch.tensor([0.1, -0.2])  # (M, 2)
    err = (
        interp(linear.T.contiguous(), queries) - (queries * a[:, None]).sum(-1) - torch.tensor([[0.1], [-0.2]])
    ).abs()
    assert err.mean() < 2e-3 and err.max() < 0.02  # exact up to the ridge and float32 normal equations
    sphere = _sphere_sdf(POSITIONS, CENTRES[:2])
    assert (interp(sphere, queries) - _sphere_sdf(queries, CENTRES[:2])).abs().mean() < 0.01
    with pytest.raises(ValueError, match="ScatteredSDF"):
        interp(sphere[:, :10], queries)


def test_warp_inverse_undoes_the_warp_and_weights_sum_to_one() -> None:
    torch.manual_seed(0)
    pts, handles = torch.rand(2, 100, 3) * 2 - 1, torch.rand(2, 4, 3) * 2 - 1
    assert torch.allclose(blend_weights(pts, handles, 0.3).sum(-1), torch.ones(2, 100))
    offsets = (torch.rand(2, 4, 3) * 2 - 1) * 0.1
    back = invert_warp(handle_warp(pts, handles, offsets, 0.3), handles, offsets, 0.3, iterations=8)
    assert torch.allclose(back, pts, atol=1e-4)
    t = torch.tensor([0.1, -0.2, 0.05])
    assert torch.allclose(handle_warp(pts, handles, t.expand(2, 4, 3), 0.3), pts + t, atol=1e-6)


def _augmentation(**amounts) -> HandleAugmentation:
    return HandleAugmentation(AugmentConfig(**amounts), POSITIONS, _sphere_sdf(POSITIONS, CENTRES))


def test_translation_moves_the_shape_at_fixed_positions_and_the_handles_alike() -> None:
    aug = _augmentation(translation=0.1)
    subset = torch.arange(0, 20000, 7)
    handles = CENTRES[:, None] + torch.tensor([[0.5, 0.0, 0.0], [0.0, 0.5, 0.0]])  # points on each sphere
    torch.manual_seed(0)
    uniform, target, _ = aug(torch.arange(3), subset, handles)
    assert torch.equal(uniform[..., :3], POSITIONS[subset].expand(3, -1, -1))  # the layout is untouched
    shift = (target - handles)[:, :1]  # (3, 1, 3): the same for both handles of an item
    assert torch.allclose(target - handles, shift.expand(-1, 2, -1), atol=1e-6) and shift.abs().max() <= 0.1
    truth = _sphere_sdf(POSITIONS[subset], CENTRES + shift[:, 0])
    assert (uniform[..., 3] - truth).abs().mean() < 0.01


def test_stretch_keeps_the_transformed_zero_set() -> None:
    aug = _augmentation(scale=0.15)
    subset = torch.arange(0, 20000, 5)
    handles = torch.tensor([[[0.4, 0.3, 0.2]], [[-0.5, 0.2, 0.1]], [[0.3, -0.3, 0.4]]])
    torch.manual_seed(1)
    uniform, target, _ = aug(torch.arange(3), subset, handles)
    factors = target[:, 0] / handles[:, 0]  # per-axis factors about the origin
    assert (factors - 1).abs().max() <= 0.15 + 1e-5
    p = POSITIONS[subset]
    inside = torch.linalg.norm(p[None] / factors[:, None] - CENTRES[:, None], dim=-1) < 0.5  # the stretched sphere
    far = (torch.linalg.norm(p[None] / factors[:, None] - CENTRES[:, None], dim=-1) - 0.5).abs() > 0.03
    assert ((uniform[..., 3] < 0) == inside)[far].float().mean() > 0.999


def test_perturbation_target_keeps_the_subspace_part_and_a_share_of_the_rest() -> None:
    gen = torch.Generator().manual_seed(3)
    h0 = torch.rand(40, 3, generator=gen)
    sets = torch.stack([h0, h0 * torch.tensor([-1.0, 1.0, 1.0])], dim=1)  # handle 1 mirrors handle 0
    proj = principal_projection(sets, 0.999)
    assert torch.allclose(proj @ proj, proj, atol=1e-5) and int(round(float(proj.trace()))) == 3
    cfg = dict(perturb=0.1, perturb_fraction=1.0, sigma=0.1)
    handles = sets[:3]
    damped = HandleAugmentation(
        AugmentConfig(off_manifold_keep=0.25, **cfg), POSITIONS, _sphere_sdf(POSITIONS, CENTRES), proj
    )
    faithful = HandleAugmentation(AugmentConfig(**cfg), POSITIONS, _sphere_sdf(POSITIONS, CENTRES))
    torch.manual_seed(2)
    cloud_d, target, _ = damped(torch.arange(3), torch.arange(500), handles)
    torch.manual_seed(2)
    cloud_f, full, _ = faithful(torch.arange(3), torch.arange(500), handles)
    assert torch.equal(cloud_d, cloud_f)  # the same perturbed shapes, only the targets differ
    offsets = (full - handles).reshape(3, -1)
    inside = offsets @ proj.T
    assert torch.allclose((target - handles).reshape(3, -1), inside + 0.25 * (offsets - inside), atol=1e-5)
    assert offsets.abs().max() <= 0.1 + 1e-6 and offsets.abs().max() > 0.01


def test_noise_only_and_no_augmentation() -> None:
    subset = torch.arange(100)
    plain = _augmentation()
    assert not plain.active
    uniform, target, source = plain(torch.arange(3), subset, CENTRES[:, None])
    assert torch.allclose(uniform[..., 3], _sphere_sdf(POSITIONS[subset], CENTRES)) and torch.equal(
        target, CENTRES[:, None]
    )
    assert torch.equal(source, torch.arange(3))
    noisy, _, _ = _augmentation(sdf_noise=0.03)(torch.arange(3), subset, CENTRES[:, None])
    diff = (noisy[..., 3] - uniform[..., 3]).abs()
    assert diff.max() <= 0.03 + 1e-6 and diff.max() > 0.01
    with pytest.raises(ValueError, match=r"augment config: scale=1.5 \(must be in \[0, 1\)\)"):
        AugmentConfig(scale=1.5).validate()
    with pytest.raises(ValueError, match=r"sigma=0.0 .*perturb_fraction=2.0"):
        AugmentConfig(sigma=0.0, perturb_fraction=2.0).validate()
    AugmentConfig(scale=0.0, off_manifold_keep=1.0).validate()


def test_paired_batches_repeat_each_shape_unperturbed_with_the_same_other_transforms() -> None:
    aug = _augmentation(translation=0.1, scale=0.1, perturb=0.1, perturb_fraction=1.0, sigma=0.2, paired=True)
    handles = CENTRES[:, None] + torch.tensor([[0.5, 0.0, 0.0], [0.0, 0.5, 0.0]])
    index = torch.tensor([0, 1, 2, 0])
    batch = torch.stack([handles[0], handles[1], handles[2], handles[0]])
    torch.manual_seed(4)
    uniform, target, source = aug(index, torch.arange(0, 20000, 9), batch)
    assert source.tolist() == [0, 0, 2, 2]
    assert HandleAugmentation.pair_index(4).tolist() == [[0, 1], [2, 3]]
    for a, b in ((0, 1), (2, 3)):
        assert not torch.allclose(target[a], target[b], atol=1e-4)  # only the perturbation differs...
        assert (target[a] - target[b]).abs().max() <= 0.1 * 1.1 + 1e-5
        # ...the twin's target is one per-axis stretch and shift of its handles: the same map for both
        stretch = (target[b, 0] - target[b, 1]) / (batch[source[b], 0] - batch[source[b], 1])
        assert torch.allclose(stretch[:2], stretch[:2].clamp(0.9, 1.1))
    # Without a perturbation the twins are identical: every other random draw is shared.
    same = _augmentation(translation=0.1, scale=0.1, blend=0.5, perturb=0.1, perturb_fraction=0.0, paired=True)
    torch.manual_seed(5)
    uniform, target, _ = same(index, torch.arange(0, 20000, 9), batch)
    assert torch.equal(uniform[0], uniform[1]) and torch.equal(target[0], target[1])
    assert torch.equal(uniform[2], uniform[3]) and not torch.equal(uniform[0], uniform[2])
