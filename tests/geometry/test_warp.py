"""The handle warp's blend weights: the product form against the difference-array form and a hand-computed
case, values and gradients, also under bf16 autocast."""

from __future__ import annotations

import math

import pytest
import torch

from geometry.warp import blend_weights, blend_weights_reference, handle_warp


def test_two_handles_by_hand():
    # x = 0 between handles at -0.5 and +1: squared distances 0.25 and 1, sigma 1 -> softmax(-0.125, -0.5).
    w = blend_weights(torch.zeros(1, 1, 3), torch.tensor([[[-0.5, 0, 0], [1.0, 0, 0]]]), 1.0)
    e = [math.exp(-0.125), math.exp(-0.5)]
    torch.testing.assert_close(w[0, 0], torch.tensor([e[0] / sum(e), e[1] / sum(e)]))


@pytest.mark.parametrize("autocast", [False, True])
def test_product_form_equals_the_difference_form_with_gradients(autocast):
    g = torch.Generator().manual_seed(0)
    points = (torch.rand(3, 500, 3, generator=g) * 2.2 - 1.1).requires_grad_()
    handles = (torch.randn(3, 8, 3, generator=g) * 0.5).requires_grad_()
    offsets = torch.randn(3, 8, 3, generator=g) * 0.1
    sigma = torch.tensor(0.15, requires_grad=True)
    results = []
    for fn in (blend_weights, blend_weights_reference):
        with torch.autocast("cpu", dtype=torch.bfloat16, enabled=autocast):
            w = fn(points, handles, sigma)
        assert w.dtype == torch.float32
        loss = (w.float() @ offsets).square().sum()
        results.append((w.detach(), *torch.autograd.grad(loss, (points, handles, sigma))))
    for fast, reference in zip(*results):
        torch.testing.assert_close(fast, reference, atol=2e-5, rtol=1e-4)


def test_equal_offsets_move_space_rigidly():
    points, handles = torch.rand(2, 50, 3), torch.randn(2, 4, 3)
    shift = torch.tensor([0.1, -0.2, 0.05])
    torch.testing.assert_close(handle_warp(points, handles, shift.expand(2, 4, 3), 0.3), points + shift)
