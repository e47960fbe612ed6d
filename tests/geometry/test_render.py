"""Headless rendering."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from PIL import Image

from geometry.render import _rasterise, render_mesh, save_png

WHITE = np.array([255, 255, 255], dtype=np.uint8)


@pytest.fixture(scope="module")
def sphere_mesh() -> trimesh.Trimesh:
    return trimesh.creation.icosphere(subdivisions=5, radius=0.8)  # 20480 faces


def test_render_shape_and_content(sphere_mesh) -> None:
    image = render_mesh(sphere_mesh, size=128)
    assert image.shape == (128, 128, 3) and image.dtype == np.uint8
    np.testing.assert_array_equal(image[0, 0], WHITE)  # corner is background
    covered = np.any(image != WHITE, axis=2)
    # A sphere framed to the image covers about pi/4 / 1.06^2 of it.
    assert 0.6 < covered.mean() < 0.75
    assert len(np.unique(image[covered].reshape(-1, 3), axis=0)) > 20  # shaded, not flat


def test_handles_change_pixels_and_are_red(sphere_mesh) -> None:
    handles = np.array([[0.0, 0.0, 0.8], [0.8, 0.0, 0.0], [-0.3, -0.7, 0.0]])
    plain = render_mesh(sphere_mesh, size=160, extent=1.2)
    marked = render_mesh(sphere_mesh, handles=handles, size=160, extent=1.2)
    changed = np.any(plain != marked, axis=2)
    assert changed.sum() > 3 * 20
    red = (marked[..., 0] > 180) & (marked[..., 1] < 80) & (marked[..., 2] < 80)
    assert red.sum() > 3 * 10
    assert not np.any((plain[..., 0] > 180) & (plain[..., 1] < 80))


def test_empty_mesh_renders_background_and_handles() -> None:
    blank = render_mesh(trimesh.Trimesh(), size=64)
    assert np.all(blank == WHITE)
    dots = render_mesh(None, handles=np.zeros((1, 3)), size=64)
    assert np.any(dots != WHITE)


def test_zbuffer_keeps_nearest_face() -> None:
    # Pixel-space triangles: face 0 far and large, face 1 near and small, both over the centre.
    screen = np.array([[0, 0], [64, 0], [0, 64], [20, 20], [44, 20], [20, 44]], dtype=float)
    depth = np.array([0.0, 0.0, 0.0, 1.0, 1.0, 1.0])
    faces = np.array([[0, 1, 2], [3, 4, 5]])
    fbuf = _rasterise(screen, depth, faces, 64).reshape(64, 64)
    assert fbuf[25, 25] == 1
    assert fbuf[5, 5] == 0
    assert fbuf[60, 60] == -1
    fbuf_swapped = _rasterise(screen, -depth, faces, 64).reshape(64, 64)
    assert fbuf_swapped[25, 25] == 0


def test_full_size_render_of_a_large_mesh_with_handles(sphere_mesh) -> None:
    """The default 512-pixel render of the 20k-face sphere with 8 handles (the size the callbacks write)."""
    image = render_mesh(sphere_mesh, handles=np.zeros((8, 3)), size=512)
    assert image.shape == (512, 512, 3) and image.dtype == np.uint8
    covered = np.any(image != WHITE, axis=2)
    assert 0.5 < covered.mean() < 0.75  # the sphere, framed with room for the handles' labels
    red = (image[..., 0] > 180) & (image[..., 1] < 80) & (image[..., 2] < 80)
    assert red.sum() > 10  # the handles' dots, drawn on top at the centre


def test_save_png_roundtrip(tmp_path, sphere_mesh) -> None:
    image = render_mesh(sphere_mesh, size=64)
    path = save_png(image, tmp_path / "sub" / "view.png")
    np.testing.assert_array_equal(np.asarray(Image.open(path)), image)
    with pytest.raises(ValueError, match="uint8"):
        save_png(image.astype(np.float32), tmp_path / "bad.png")


def test_render_bad_input(sphere_mesh) -> None:
    with pytest.raises(ValueError, match="handles"):
        render_mesh(sphere_mesh, handles=np.zeros((3, 2)))
    with pytest.raises(ValueError, match="size"):
        render_mesh(sphere_mesh, size=4)
