"""The handle-geometry checks against shapes whose answer is known."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from editing.api import Latent
from experiments.protocols.handle_geometry import (
    extent_fit,
    extent_metrics,
    handle_encoder_response,
    handle_parts,
    part_extent_metrics,
)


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


def test_part_extent_fit_follows_each_part_not_the_widest() -> None:
    # A "seat" whose half width grows 0.4 -> 0.6 and "legs" whose spread shrinks 0.7 -> 0.5: the bounding box is
    # the legs' in most shapes, so the box fit of the seat handle has the wrong sign; the part fit reads each part.
    n = 10
    seat_w, leg_w = np.linspace(0.4, 0.6, n), np.linspace(0.7, 0.5, n)
    rng = np.random.default_rng(1)
    clouds, labels, handles = [], [], np.zeros((n, 3, 3))
    for i in range(n):
        seat = np.c_[rng.uniform(-seat_w[i], seat_w[i], 300), rng.uniform(-0.3, 0.3, 300), np.zeros(300)]
        seat[0, 0] = seat_w[i]
        legs = np.c_[rng.choice([-leg_w[i], leg_w[i]], 100), rng.uniform(-0.3, 0.3, 100), rng.uniform(-1, -0.1, 100)]
        clouds.append(np.concatenate([seat, legs]))
        labels.append(np.r_[np.zeros(300, int), np.ones(100, int)])
        handles[i] = [[seat_w[i], 0.0, 0.0], [-leg_w[i], 0.0, -0.9], [0.0, 0.0, 0.0]]
    assert handle_parts(handles, clouds, labels).tolist() == [0, 1, 0]
    box = extent_fit(handles[:, :1], clouds, axis=0)
    assert box["correlation"] < -0.5
    out = part_extent_metrics("c", handles, clouds, labels, ["seat", "leg", "arm"], axes="x")
    assert out["c_seat_x_handle"] == 0 and out["c_leg_x_handle"] == 1
    for part in ("seat", "leg"):
        assert out[f"c_{part}_x_correlation"] == pytest.approx(1.0) and out[f"c_{part}_x_slope"] == pytest.approx(1.0)
    assert not any(k.startswith("c_arm") for k in out)  # no shape has arms
    with pytest.raises(ValueError, match="labels"):
        handle_parts(handles, clouds, [lab[:-1] for lab in labels])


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
    # Only the x > 0 ball stretched: its handle reads the whole stretch, the other nothing.
    assert out["asymmetric_stretched_tip"] == pytest.approx(1.0, abs=0.1)
    assert out["asymmetric_other_tip"] == pytest.approx(0.0, abs=0.05)


def test_asymmetric_input_reads_half_and_half_for_an_encoder_that_writes_symmetry() -> None:
    """A stand-in that reads both halves exactly, then makes its reading mirror symmetric (the pair's average):
    a one-sided stretch is reported as half of it on each side."""

    class Symmetric(HalfCentroidEditor):
        def encode_many(self, clouds):
            out = []
            for lat in super().encode_many(clouds):
                h = lat.handles.double()
                mirrored = h.flip(0) * torch.tensor([-1.0, 1.0, 1.0], dtype=torch.float64)
                out.append(Latent(0.5 * (h + mirrored), lat.style))
            return out

    out = handle_encoder_response(Symmetric(), lambda _: _two_spheres, ["a"], mesh_resolution=64, warp_trials=0)
    assert out["asymmetric_stretched_tip"] == pytest.approx(0.5, abs=0.1)
    assert out["asymmetric_other_tip"] == pytest.approx(0.5, abs=0.1)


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
