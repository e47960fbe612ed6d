"""Chamfer distances against hand-computed values."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from geometry.chamfer import (
    chamfer_distance,
    chamfer_matrix,
    chamfer_squared,
    level_to_ground,
    normalize_to_unit_sphere,
)

# a -> b nearest distances: 0, 1, 2 (mean 1); b -> a: 0, 2 (mean 1).
A = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 2.0, 0.0]])
B = np.array([[0.0, 0.0, 0.0], [3.0, 0.0, 0.0]])


def test_chamfer_distance_hand_example() -> None:
    assert chamfer_distance(A, B) == pytest.approx(2.0)
    assert chamfer_distance(B, A) == pytest.approx(2.0)


def test_chamfer_distance_is_euclidean_not_squared() -> None:
    assert chamfer_distance(np.zeros((1, 3)), np.array([[3.0, 4.0, 0.0]])) == pytest.approx(10.0)


def test_chamfer_distance_zero_for_identical_and_translation_scales() -> None:
    rng = np.random.default_rng(0)
    p = rng.normal(size=(200, 3))
    assert chamfer_distance(p, p) == 0.0
    # A rigid shift much larger than the cloud: every nearest neighbour is about |t| away.
    t = np.array([100.0, 0.0, 0.0])
    assert chamfer_distance(p, p + t) == pytest.approx(2 * 100.0, rel=0.05)


def test_chamfer_matrix_matches_pairwise() -> None:
    rng = np.random.default_rng(1)
    clouds_a = [rng.normal(size=(n, 3)) for n in (10, 25)]
    clouds_b = [A, B, rng.normal(size=(7, 3))]
    matrix = chamfer_matrix(clouds_a + [A], clouds_b)
    assert matrix.shape == (3, 3)
    for i, a in enumerate(clouds_a + [A]):
        for j, b in enumerate(clouds_b):
            assert matrix[i, j] == pytest.approx(chamfer_distance(a, b))
    assert matrix[2, 1] == pytest.approx(2.0)
    assert matrix[2, 0] == 0.0


def test_chamfer_squared_hand_value_and_batch() -> None:
    # Squared: a -> b 0, 1, 4 (mean 5/3); b -> a 0, 4 (mean 2).
    x = torch.tensor(np.stack([A, A[[2, 1, 0]]]), dtype=torch.float64)
    y = torch.tensor(np.stack([B, B + np.array([0.0, 0.0, 1.0])]), dtype=torch.float64)
    loss = chamfer_squared(x, y)
    assert loss.shape == (2,)
    assert loss[0].item() == pytest.approx(5 / 3 + 2)
    # Second item: b shifted by 1 in z adds 1 to every squared distance.
    assert loss[1].item() == pytest.approx(5 / 3 + 1 + 2 + 1)


def test_chamfer_squared_gradient_hand_value() -> None:
    # One point x against one point y: loss = 2 |x - y|^2, d/dx = 4 (x - y).
    x = torch.tensor([[[1.0, 2.0, 3.0]]], requires_grad=True)
    y = torch.tensor([[[0.0, 0.0, 1.0]]])
    chamfer_squared(x, y).sum().backward()
    torch.testing.assert_close(x.grad, 4 * (x.detach() - y))


def test_chamfer_squared_zero_distance_gradient_is_finite() -> None:
    x = torch.zeros(1, 3, 3, requires_grad=True)
    loss = chamfer_squared(x, x.detach().clone())
    loss.sum().backward()
    assert loss.item() == 0.0 and torch.isfinite(x.grad).all()


@pytest.mark.parametrize(
    "a, b, message",
    [
        (np.zeros((0, 3)), B, "empty"),
        (np.zeros((3, 2)), B, r"\(N, 3\)"),
        (np.array([[np.nan, 0, 0]]), B, "NaN"),
    ],
)
def test_chamfer_distance_bad_input(a, b, message) -> None:
    with pytest.raises(ValueError, match=message):
        chamfer_distance(a, b)


def test_chamfer_squared_bad_input() -> None:
    with pytest.raises(ValueError, match="batch sizes"):
        chamfer_squared(torch.zeros(2, 4, 3), torch.zeros(3, 4, 3))
    with pytest.raises(ValueError, match="expects"):
        chamfer_squared(torch.zeros(4, 3), torch.zeros(4, 3))


def test_normalize_to_unit_sphere() -> None:
    rng = np.random.default_rng(2)
    p = (rng.uniform(size=(100, 3)) * np.array([4.0, 1.0, 2.0]) + 7.0).astype(np.float32)
    q = normalize_to_unit_sphere(p)
    assert q.dtype == np.float32
    assert np.linalg.norm(q, axis=1).max() == pytest.approx(1.0, abs=1e-6)
    np.testing.assert_allclose(0.5 * (q.min(0) + q.max(0)), 0.0, atol=1e-6)
    with pytest.raises(ValueError, match="identical"):
        normalize_to_unit_sphere(np.ones((5, 3)))


def test_level_to_ground() -> None:
    p = np.array([[0.0, 0.0, -0.5], [1.0, 2.0, 1.5]])
    q = level_to_ground(p)
    np.testing.assert_allclose(q, [[0.0, 0.0, 0.0], [1.0, 2.0, 2.0]])
    np.testing.assert_allclose(p[:, 2], [-0.5, 1.5])  # input untouched
