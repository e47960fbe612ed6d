"""The handle-geometry checks against shapes whose answer is known."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from editing.api import Latent
from experiments.protocols.handle_geometry import extent_fit, extent_metrics, handle_encoder_response


def _clouds(extents: np.ndarray) -> list[np.ndarray]:
    rng = np.random.default_rng(0)
    return [rng.uniform(-1, 1, (200, 3)) * np.array([e, 0.5, 0.3]) for e in extents]


def test_extent_fit_of_handles_at_the_tips_and_of_constant_handles() -> None:
    extents = np.linspace(0.6, 1.0, 12)
    clouds = _clouds(extents)
    tips = np.array([np.abs(c[:, 0]).max() for c in clouds])
    handles = np.zeros((12, 3, 3))
    handles[:, 1, 0] = -tips  # the outermost handle in |x| sits exactly at each shape's tip
    handles[:, 0, 0] = 0.2
    fit = extent_fit(handles, clouds, axis=0)
    assert fit["handle"] == 1 and fit["correlation"] == pytest.approx(1.0) and fit["slope"] == pytest.approx(1.0)
    handles[:, 1, 0] = -0.9  # the same point for every shape: no geometry in the handle
    handles[::2, 1, 0] = -0.91
    assert extent_fit(handles, clouds, axis=0)["slope"] == pytest.approx(0.0, abs=0.05)
    out = extent_metrics("canonical", handles, clouds, axes="x")
    assert set(out) == {"canonical_x_correlation", "canonical_x_slope", "canonical_x_handle"}
    with pytest.raises(ValueError, match="at least 3"):
        extent_fit(handles[:2], clouds[:2])


def _two_spheres(points: np.ndarray) -> np.ndarray:
    p = np.asarray(points, dtype=np.float64)
    a = np.linalg.norm(p - np.array([0.5, 0.0, 0.0]), axis=1)
    b = np.linalg.norm(p + np.array([0.5, 0.0, 0.0]), axis=1)
    return np.minimum(a, b) - 0.25


class HalfCentroidEditor:
    """Reads two handles from a cloud: the centroids of the inside samples with x > 0 and with x < 0."""

    def __init__(self) -> None:
        g = np.linspace(-1.1, 1.1, 48)
        self.encode_positions = np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3).astype(np.float32)

    def encode_many(self, clouds):
        out = []
        for c in clouds:
            inside = c[c[:, 3] < 0, :3]
            h = np.stack([inside[inside[:, 0] > 0].mean(0), inside[inside[:, 0] < 0].mean(0)])
            out.append(Latent(torch.tensor(h), torch.zeros(1)))
        return out


def test_encoder_response_is_one_for_an_encoder_that_follows_the_geometry() -> None:
    out = handle_encoder_response(HalfCentroidEditor(), lambda _: _two_spheres, ["a"], mesh_resolution=64)
    assert out["encoder_translation_response"] == pytest.approx(1.0, abs=0.1)
    assert out["encoder_stretch_response"] == pytest.approx(1.0, abs=0.1)
    assert out["encoder_stretch_skipped"] == 0
    # Each ball moves with its own handle (they lie 1.0 apart, the warp's width is 0.15): both moves read.
    assert out["encoder_warp_read"] == pytest.approx(1.0, abs=0.1)


def test_encoder_warp_read_is_zero_for_an_encoder_that_sees_no_part_move() -> None:
    class Fixed(HalfCentroidEditor):
        def encode_many(self, clouds):
            return [Latent(torch.tensor([[0.5, 0.0, 0.0], [-0.5, 0.0, 0.0]]), torch.zeros(1)) for _ in clouds]

    out = handle_encoder_response(Fixed(), lambda _: _two_spheres, ["a"], mesh_resolution=32)
    assert out["encoder_warp_read"] == pytest.approx(0.0, abs=1e-9)


def test_encoder_response_skips_a_stretch_that_leaves_the_box() -> None:
    def wide(points):
        return _two_spheres(np.asarray(points) * np.array([0.5, 1.0, 1.0]))  # reaches |x| = 1.5: cut by the box

    out = handle_encoder_response(HalfCentroidEditor(), lambda _: wide, ["a"], mesh_resolution=48)
    assert out["encoder_stretch_skipped"] == 1 and math.isnan(out["encoder_stretch_response"])
