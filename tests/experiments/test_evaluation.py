"""The demo edit's surface-motion measure against analytic truth (a translated sphere)."""

import math

import numpy as np
import trimesh

from experiments.evaluation import near_surface_motion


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
