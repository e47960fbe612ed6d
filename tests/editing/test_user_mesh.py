"""A user's mesh file through the editing API: its axes converted the way named, exactly, and mapped back.

The mesh is a real one shipped by an installed package (pymeshlab's sample airplane, y-up with its nose
toward +z), turned by every one of the 24 axis-aligned rotations, scaled and moved: read with the axes that
undo the turn, each copy must encode exactly as the z-up, nose-forward copy does, and its frame must map the
normalised mesh back onto the file's own vertices.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch
import trimesh

from editing.api import MeshFile
from editing.shape_inputs import ShapeInputs, in_file_frame
from geometry.axes import orientations, up_rotation


def _write(mesh: trimesh.Trimesh, vertices: np.ndarray, path) -> str:
    trimesh.Trimesh(vertices, mesh.faces, process=False).export(path)
    return str(path)


@pytest.fixture
def z_up(sample_airplane, tmp_path) -> tuple[np.ndarray, str]:
    """The package airplane turned to the collection's frame by hand (z up, nose toward +y) and its file."""
    vertices = np.asarray(sample_airplane.vertices) @ up_rotation("y", "z", "y").T
    return vertices, _write(sample_airplane, vertices, tmp_path / "z_up.obj")


def test_every_rotation_read_with_its_axes_encodes_as_the_z_up_file(tiny_editor, sample_airplane, z_up, tmp_path):
    assert tiny_editor.inputs.forward == "y"  # procedural airplanes point their nose toward +y
    vertices, z_path = z_up
    reference = tiny_editor.encode(z_path)
    normalised_ref = np.asarray(tiny_editor.inputs.load_mesh(z_path).vertices)
    for i, (up, forward) in enumerate(orientations("y")):
        rotation = up_rotation(up, forward, "y")
        # The file a user has: the z-up airplane turned so that its up is `up` and its nose `forward`,
        # 250 times larger and moved away from the origin.
        file_vertices = (vertices @ rotation) * 250.0 + np.array([3.0, -7.0, 11.0])
        path = _write(sample_airplane, file_vertices, tmp_path / f"turned_{i}.obj")
        file = MeshFile(path, up, forward)
        latent = tiny_editor.encode(file)
        assert torch.allclose(latent.handles, reference.handles, atol=1e-5), (up, forward)
        assert torch.allclose(latent.style, reference.style, atol=1e-5), (up, forward)
        normalised, frame = tiny_editor.inputs.load_file(file)
        np.testing.assert_allclose(np.asarray(normalised.vertices), normalised_ref, atol=1e-7)
        back = in_file_frame(normalised, frame)
        np.testing.assert_allclose(np.asarray(back.vertices), file_vertices, rtol=0, atol=1e-6)
        np.testing.assert_array_equal(back.faces, sample_airplane.faces)


def test_encode_takes_the_axes_of_a_path_and_checks_them(tiny_editor, sample_airplane, tmp_path):
    path = _write(sample_airplane, np.asarray(sample_airplane.vertices), tmp_path / "y_up.obj")
    by_kwarg = tiny_editor.encode(path, up_axis="y", forward_axis="z")
    by_file = tiny_editor.encode(MeshFile(path, "y", "z"))
    assert torch.equal(by_kwarg.handles, by_file.handles) and torch.equal(by_kwarg.style, by_file.style)
    assert not torch.equal(tiny_editor.encode(path).handles, by_kwarg.handles)  # read z-up: another shape
    with pytest.raises(ValueError, match="up axis must be one of x, y, z, -x, -y, -z, got 'w'"):
        tiny_editor.encode(path, up_axis="w")
    with pytest.raises(ValueError, match="forward axis 'y' must be perpendicular to the up axis 'y'"):
        tiny_editor.encode(path, up_axis="y", forward_axis="y")
    with pytest.raises(ValueError, match="mesh files only"):
        tiny_editor.encode(0, up_axis="y")
    assert tiny_editor.frame(0) is None and tiny_editor.frame(path) is not None


class _Collection:
    """A stand-in collection whose manifest says how its meshes were prepared."""

    def __init__(self, settings: dict) -> None:
        self.manifest = {"settings": settings}
        self.shape_ids: list[str] = []


def test_a_file_is_read_the_way_the_collection_was_prepared(sample_airplane, tmp_path):
    path = _write(sample_airplane, np.asarray(sample_airplane.vertices), tmp_path / "y_up.obj")
    positions = np.zeros((1, 3), dtype=np.float32)
    shapenet = ShapeInputs(_Collection({"source": "mesh_folder", "up_axis": "y", "ground_z": -0.5}), positions, [0])
    assert shapenet.default_up_axis == "y" and shapenet.forward is None
    mesh, frame = shapenet.load_file(path)
    np.testing.assert_array_equal(frame.rotation, up_rotation("y"))
    assert mesh.bounds[0, 2] == pytest.approx(-0.5) and np.ptp(mesh.vertices, axis=0).max() == pytest.approx(2.0)
    with pytest.raises(ValueError, match="defines no forward direction"):
        shapenet.load_file(MeshFile(path, "y", "z"))
    procedural = ShapeInputs(_Collection({"source": "procedural", "family": "chairs", "up_axis": "z"}), positions, [0])
    assert procedural.default_up_axis == "z" and procedural.forward == "-y"
    assert ShapeInputs(None, positions, [0]).default_up_axis == "z"
