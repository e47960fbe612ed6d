"""Every loss against numbers worked out by hand on 2-3 shapes with 3-4 samples."""

import math

import pytest
import torch

from geometry.chamfer import chamfer_euclidean, chamfer_squared, nearest_indices
from lightning_modules import losses as L


def t(x):
    return torch.tensor(x, dtype=torch.float32)


def test_sample_weights_by_hand():
    d = t([[0.5, -0.2, 0.1, -1.0], [0.3, -0.3, 0.0, 0.1]])
    # w = max|d| - |d| per row
    expected = t([[1.0 - 0.5, 1.0 - 0.2, 1.0 - 0.1, 1.0 - 1.0], [0.3 - 0.3, 0.3 - 0.3, 0.3 - 0.0, 0.3 - 0.1]])
    assert torch.allclose(L.sample_weights(d), expected, atol=1e-7)


def test_weighted_l1_by_hand_and_degenerate_set():
    d, pred = t([[0.5, -0.2, 0.1, -1.0]]), t([[0.4, -0.2, 0.3, 0.0]])
    w = [0.5, 0.8, 0.9, 0.0]
    err = [0.1, 0.0, 0.2, 1.0]
    expected = sum(a * b for a, b in zip(err, w)) / sum(w)  # 0.23 / 2.2
    assert L.weighted_l1(pred, d).item() == pytest.approx(expected, abs=1e-6)
    # all |d| equal: every weight is 0 -> plain mean instead of 0/0
    d2, p2 = t([[0.1, -0.1, 0.1]]), t([[0.0, 0.0, 0.4]])
    assert L.weighted_l1(p2, d2).item() == pytest.approx((0.1 + 0.1 + 0.3) / 3, abs=1e-6)


def test_reconstruction_loss_two_shapes_by_hand():
    du, pu = t([[0.3, -0.1, 0.6], [-0.4, 0.2, 0.0]]), t([[0.2, 0.0, 0.6], [-0.4, 0.5, 0.1]])
    dn, pn = t([[0.05, -0.02, 0.01], [0.1, -0.05, 0.0]]), t([[0.0, 0.0, 0.0], [0.1, 0.05, 0.02]])
    # shape A uniform: w = (.6-.3, .6-.1, .6-.6) = (.3, .5, 0), err = (.1, .1, 0)
    ua = (0.1 * 0.3 + 0.1 * 0.5 + 0.0) / (0.3 + 0.5 + 0.0)
    # shape B uniform: w = (0, .2, .4), err = (0, .3, .1)
    ub = (0.0 + 0.3 * 0.2 + 0.1 * 0.4) / (0.0 + 0.2 + 0.4)
    # shape A near: w = (0, .03, .04), err = (.05, .02, .01)
    na = (0.0 + 0.02 * 0.03 + 0.01 * 0.04) / (0.03 + 0.04)
    # shape B near: w = (0, .05, .1), err = (0, .1, .02)
    nb = (0.0 + 0.1 * 0.05 + 0.02 * 0.1) / (0.05 + 0.1)
    expected = ((ua + na) + (ub + nb)) / 2
    assert L.reconstruction_loss(pu, du, pn, dn).item() == pytest.approx(expected, abs=1e-6)
    assert L.reconstruction_loss(pu, du).item() == pytest.approx((ua + ub) / 2, abs=1e-6)


def test_one_sided_clamp_by_hand():
    target, pred = t([[0.5, -0.3, 0.05, 0.5, -0.5]]), t([[0.3, 0.2, 0.0, -0.2, -0.6]])
    # beyond +c and pred past c: 0; beyond -c: relu(pred + c); inside the band: |pred - d|;
    # beyond +c with pred below c: relu(c - pred); beyond -c and pred past -c: 0
    expected = t([[0.0, 0.2 + 0.1, 0.05, 0.1 + 0.2, 0.0]])
    assert torch.allclose(L.clamped_error(pred, target, 0.1), expected, atol=1e-6)
    assert torch.allclose(L.clamped_error(pred, target, None), (pred - target).abs())
    # the gradient survives where the target is inside the band even if the prediction is far out
    p = t([[0.9]]).requires_grad_()
    L.clamped_error(p, t([[0.05]]), 0.1).sum().backward()
    assert p.grad.item() == pytest.approx(1.0)


SHAPES = [[0.2, -0.1, 0.5, 0.0], [0.1, 0.3, 0.5, -0.2], [0.4, -0.4, 0.0, 0.1]]


def test_input_distance_shared_positions_by_hand():
    d = t(SHAPES)
    a, b = L.successive_pairs(d)
    got = L.input_distance(a, b)
    # w(a) = (.3, .4, 0, .5), w(b) = (.4, .2, 0, .3), w(c) = (0, 0, .4, .3)
    ab = (0.1 * (0.3 + 0.4) + 0.4 * (0.4 + 0.2) + 0.0 * 0.0 + 0.2 * (0.5 + 0.3)) / (2 * 4)
    bc = (0.3 * (0.4 + 0.0) + 0.7 * (0.2 + 0.0) + 0.5 * (0.0 + 0.4) + 0.3 * (0.3 + 0.3)) / (2 * 4)
    assert got.tolist() == pytest.approx([ab, bc], abs=1e-6)
    assert ab == pytest.approx(0.05875) and bc == pytest.approx(0.08)


def _latents():
    style = t([[0.0, 0.0], [3.0, 4.0], [3.0, 0.0]])
    residual = t([[1.0], [-1.0], [-1.0]])
    handles = t([[[0, 0, 0], [1, 1, 1]], [[0, 0, 1], [1, 1, 1]], [[0, 0, 1], [1, 3, 1]]])
    return style, residual, handles


def test_output_distance_by_hand():
    style, residual, handles = _latents()
    w = t([0.5, 2.0])
    sa, sb = L.successive_pairs(style)
    ra, rb = L.successive_pairs(residual)
    ha, hb = L.successive_pairs(handles)
    # ab: ||s|| = 5, ||r|| = 2, handles: 0.5 * 1 + 2 * 0;  bc: 4, 0, 0.5 * 0 + 2 * 2
    assert L.output_distance(sa, sb, ha, hb, w, ra, rb).tolist() == pytest.approx([5 + 2 + 0.5, 4 + 0 + 4])
    assert L.output_distance(sa, sb, ha, hb, w).tolist() == pytest.approx([5 + 0.5, 4 + 4])


def test_distance_loss_by_hand():
    style, residual, handles = _latents()
    w = t([0.5, 2.0])
    d_in = L.input_distance(*L.successive_pairs(t(SHAPES)))
    d_out = L.output_distance(
        *L.successive_pairs(style), *L.successive_pairs(handles), w, *L.successive_pairs(residual)
    )
    expected = (0.05875 - 7.5) ** 2 + (0.08 - 8.0) ** 2  # a sum over the pairs, not a mean
    assert L.distance_loss(d_in, d_out).item() == pytest.approx(expected, rel=1e-6)


def test_relative_distance_loss_by_hand_and_scale_free():
    d_in, d_out = t([1.0, 3.0]), t([2.0, 2.0])
    # relative: [0.5, 1.5] against [1, 1]
    assert L.distance_loss(d_in, d_out, relative=True).item() == pytest.approx(0.25 + 0.25)
    assert L.distance_loss(0.01 * d_in, 40 * d_out, relative=True).item() == pytest.approx(0.5)
    assert L.distance_loss(d_in, d_out).item() == pytest.approx(1 + 1)  # the paper's form is not scale-free
    d_out = t([2.0, 1.0]).requires_grad_()
    L.distance_loss(d_in, 5 * d_out, relative=True).backward()
    # scale-free: the gradient never pushes along d_out itself (growing or shrinking every distance alike)
    assert float((d_out.grad * d_out).sum()) == pytest.approx(0.0, abs=1e-6)
    assert float(d_out.grad.abs().sum()) > 0


def test_handle_weights_positive_and_invertible():
    raw = t([-30.0, 0.0, 5.0])
    w = L.handle_weights_from_raw(raw)
    assert (w > 0).all()
    assert w[1].item() == pytest.approx(math.log(2.0))
    assert L.handle_weights_from_raw(t([L.raw_from_handle_weight(1.0)])).item() == pytest.approx(1.0, abs=1e-6)
    with pytest.raises(ValueError):
        L.raw_from_handle_weight(0.0)


def test_independence_loss_by_hand():
    h_re, h_t = t([[[1, 2, 2]], [[0, 0, 0]]]), t([[[0, 0, 0]], [[0, 0, 1]]])
    s_re, s_t = t([[0, 3], [1, 1]]), t([[4, 3], [1, 1]])
    # pair 0: ||(1,2,2)|| = 3 and ||(-4,0)|| = 4; pair 1: 1 and 0; averaged over the pairs
    assert L.independence_loss(h_re, h_t, s_re, s_t).item() == pytest.approx(((3 + 4) + (1 + 0)) / 2)
    assert L.independence_loss(h_re, h_t, s_re, s_t, style_weight=0.5).item() == pytest.approx(((3 + 2) + (1 + 0)) / 2)
    empty = L.independence_loss(h_re[:0], h_t[:0], s_re[:0], s_t[:0])
    assert empty.item() == 0.0


def test_penalties_by_hand():
    v = t([[3, 4], [0, 1], [1, 0]])
    assert L.vector_penalty(v).item() == pytest.approx((5 + 1 + 1) / 3)
    assert L.vector_penalty(torch.zeros(3, 0)).item() == 0.0


def test_chamfer_by_hand():
    x, y = t([[[0, 0, 0], [1, 0, 0]]]), t([[[0, 0, 0.5]]])
    # x->y: 0.25, 1.25 (squared); y->x: 0.25
    assert chamfer_squared(x, y).item() == pytest.approx((0.25 + 1.25) / 2 + 0.25)
    assert chamfer_euclidean(x, y).item() == pytest.approx((0.5 + math.sqrt(1.25)) / 2 + 0.5, abs=1e-6)
    assert chamfer_squared(x, x).item() == pytest.approx(0.0, abs=1e-7)


def test_handle_l2_by_hand():
    pred, target = t([[[0, 0, 0], [1, 1, 1]]]), t([[[0, 0, 2], [1, 1, 1]]])
    loss, dist = L.handle_l2(pred, target)
    assert loss.item() == pytest.approx((4 + 0) / 2)
    assert dist.item() == pytest.approx((2 + 0) / 2)


def test_input_distance_rejects_mismatched_shapes():
    with pytest.raises(ValueError, match="shapes differ"):
        L.input_distance(torch.zeros(2, 3), torch.zeros(2, 4))


def test_chamfer_gradient_matches_dense_min():
    torch.manual_seed(0)
    x, y = torch.randn(2, 30, 3, requires_grad=True), torch.randn(2, 20, 3)
    chamfer_squared(x, y).sum().backward()
    g_fast = x.grad.clone()
    x.grad = None
    d = ((x[:, :, None] - y[:, None]) ** 2).sum(-1)
    dense = d.amin(2).mean(1) + d.amin(1).mean(1)
    dense.sum().backward()
    assert torch.allclose(chamfer_squared(x, y), dense.detach(), atol=1e-5)
    assert torch.allclose(g_fast, x.grad, atol=1e-5)
    # chunking over the batch gives the same matches
    a = nearest_indices(x, y, max_elements=1)
    b = nearest_indices(x, y)
    assert all(torch.equal(p, q) for p, q in zip(a, b))
