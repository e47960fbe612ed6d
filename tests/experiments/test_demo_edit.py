"""The demo edit's surface-motion measures against analytic truth (a translated sphere, a longer capsule)."""

import math

import numpy as np
import pytest
import trimesh

from experiments.demo_edit import near_surface_motion, support_motion


def test_surface_next_to_a_handle_follows_a_translated_sphere():
    before = trimesh.creation.icosphere(subdivisions=5, radius=0.5)
    after = before.copy()
    after.apply_translation([0.1, 0.0, 0.0])
    # A handle 0.3 outside the sphere (a fixed 0.25 radius would find no surface); it moves with the sphere.
    ratio, distance = near_surface_motion(before, after, np.array([0.8, 0.0, 0.0]), 0.1)
    # The closest 1% of the surface is a cap around +x that moves straight out by 0.1: ratio ~1.
    assert 0.9 < ratio < 1.05
    assert 0.3 <= distance < 0.32
    # A handle facing the side of the motion: the cap slides along itself, its normal motion is small.
    side_ratio, _ = near_surface_motion(before, after, np.array([0.0, 0.8, 0.0]), 0.1)
    assert side_ratio < 0.2
    assert all(math.isnan(v) for v in near_surface_motion(before, trimesh.Trimesh(), np.zeros(3), 0.1))
    assert all(math.isnan(v) for v in near_surface_motion(before, after, np.zeros(3), 0.0))


def test_support_motion_reads_an_extension_along_the_surface():
    before = trimesh.creation.box(extents=[1.0, 0.2, 0.2])  # a "wing" from x = -0.5 to 0.5
    longer = before.copy()
    longer.apply_scale([1.4, 1.0, 1.0])  # its tips now at x = +-0.7: 0.2 further out
    x = np.array([1.0, 0.0, 0.0])
    assert support_motion(before, longer, np.array([0.55, 0.0, 0.0]), x, 0.2) == pytest.approx(1.0, abs=0.02)
    # The normal-motion measure hardly sees the same extension: the old tip's points lie on the longer box.
    ratio, _ = near_surface_motion(before, longer, np.array([0.55, 0.0, 0.0]), 0.2)
    assert ratio < 0.7
    assert support_motion(before, before.copy(), np.array([0.55, 0.0, 0.0]), x, 0.2) == pytest.approx(0.0, abs=1e-9)
    assert math.isnan(support_motion(before, longer, np.array([0.0, 5.0, 0.0]), x, 0.2))  # nothing near the line
    assert math.isnan(support_motion(before, trimesh.Trimesh(), np.zeros(3), x, 0.2))
