"""Axis conventions: every rotation is proper, takes the named axes where it says, and a FileFrame maps back exactly."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from geometry.axes import (
    AXES,
    axis_vector,
    orientation_label,
    orientations,
    rotate_points,
    simplest_orientation,
    up_rotation,
)
from geometry.normalize import FileFrame, normalize_vertices

Z = np.array([0.0, 0.0, 1.0])


@pytest.mark.parametrize("up", AXES)
def test_up_rotation_is_proper_and_takes_up_to_z(up: str) -> None:
    r = up_rotation(up)
    np.testing.assert_array_equal(r @ r.T, np.eye(3))
    assert np.linalg.det(r) == pytest.approx(1.0)
    np.testing.assert_array_equal(r @ axis_vector(up), Z)


def test_y_up_is_the_collections_conversion() -> None:
    # ShapeNet's y-up as collections have always converted it: (x, y, z) -> (x, -z, y).
    p = np.array([[1.0, 2.0, 3.0]])
    np.testing.assert_array_equal(rotate_points(p, up_rotation("y")), [[1.0, -3.0, 2.0]])
    np.testing.assert_array_equal(rotate_points(p, up_rotation("x")), [[-3.0, 2.0, 1.0]])


def test_the_24_rotations_are_distinct_and_take_up_and_forward_where_asked() -> None:
    choices = orientations("y")
    assert len(choices) == 24 and len(orientations(None)) == 6
    seen = set()
    for up, forward in choices:
        r = up_rotation(up, forward, "y")
        np.testing.assert_array_equal(r @ axis_vector(up), Z)
        np.testing.assert_array_equal(r @ axis_vector(forward), axis_vector("y"))
        assert np.linalg.det(r) == pytest.approx(1.0)
        seen.add(r.astype(int).tobytes())
    assert len(seen) == 24  # every axis-aligned proper rotation once


def test_forward_axis_checks() -> None:
    with pytest.raises(ValueError, match="perpendicular"):
        up_rotation("y", "-y", "y")
    with pytest.raises(ValueError, match="defines no forward"):
        up_rotation("y", "z", None)
    with pytest.raises(ValueError, match="up axis must be one of"):
        up_rotation("w")
    with pytest.raises(ValueError, match="horizontal"):
        up_rotation("y", "x", "z")


def test_simplest_orientation_drops_a_forward_axis_the_up_axis_implies() -> None:
    # y-up with the front at -z is what "--up-axis y" alone does for a frame facing +y.
    assert simplest_orientation("y", "-z", "y") == ("y", None)
    assert simplest_orientation("y", "z", "y") == ("y", "z")
    assert orientation_label("y", "z") == "--up-axis y --forward-axis z" and orientation_label("x") == "--up-axis x"


@pytest.mark.parametrize(("up", "forward"), list(itertools.islice(orientations("y"), 0, 24, 5)))
def test_file_frame_maps_back_exactly(rng: np.random.Generator, up: str, forward: str) -> None:
    points = rng.normal(size=(200, 3)) * np.array([30.0, 5.0, 12.0]) + np.array([100.0, -40.0, 7.0])
    rotation = up_rotation(up, forward, "y")
    model, norm = normalize_vertices(rotate_points(points, rotation), ground_z=-0.5)
    frame = FileFrame(rotation, norm)
    np.testing.assert_allclose(frame.to_model(points), model, atol=1e-12)
    np.testing.assert_allclose(frame.to_file(model), points, rtol=1e-12, atol=1e-10)
    again = FileFrame.from_dict(frame.to_dict())
    np.testing.assert_allclose(again.to_file(model), points, rtol=1e-12, atol=1e-10)
    assert np.ptp(model, axis=0).max() == pytest.approx(2.0) and model[:, 2].min() == pytest.approx(-0.5)


def test_file_frame_refuses_a_reflection() -> None:
    norm = normalize_vertices(np.eye(3) + 1.0)[1]
    with pytest.raises(ValueError, match="proper"):
        FileFrame(np.diag([1.0, 1.0, -1.0]), norm)
