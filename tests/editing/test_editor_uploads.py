"""Uploads to the browser editor in their own axes: read as the page says, reported against the training
collection, read again when the axes change, and exported back in the uploaded file's axes and scale."""

from __future__ import annotations

import numpy as np
import pytest
import torch
import trimesh

from editing.editor_session import EditorSession, EditorSettings
from geometry.axes import up_rotation


@pytest.fixture
def session(tiny_editor, tmp_path) -> EditorSession:
    level = float(np.median(tiny_editor.decode_sdf(tiny_editor.encode(0), tiny_editor.uniform_positions)))
    settings = EditorSettings(level=level, preview_resolution=25, final_resolution=33, max_rounds=2)
    return EditorSession(tiny_editor, tmp_path / "run", settings=settings, max_upload_mb=1.0)


def _ply(vertices: np.ndarray, faces: np.ndarray) -> bytes:
    return trimesh.Trimesh(vertices, faces, process=False).export(file_type="ply")


def _saved(vertices: np.ndarray, faces: np.ndarray, folder, up: str, forward: str):
    from editing.api import MeshFile

    folder.mkdir(parents=True, exist_ok=True)
    path = folder / "copy.ply"
    path.write_bytes(_ply(vertices, faces))
    return MeshFile(str(path), up, forward)


def test_an_upload_is_read_in_its_axes_and_exported_in_them(session, sample_airplane):
    faces = np.asarray(sample_airplane.faces)
    y_up = np.asarray(sample_airplane.vertices) * 30.0 + np.array([1.0, 2.0, 3.0])  # as shipped: y up, nose +z
    z_up = np.asarray(sample_airplane.vertices) @ up_rotation("y", "z", "y").T
    session.load_upload("z_up.ply", _ply(z_up, faces))
    reference = session.latent
    assert session.upload.up_axis is None and session.upload.report is not None
    assert session.fit_text.count("fit to the training collection") == 1

    session.load_upload("plane.ply", _ply(y_up, faces), up_axis="y", forward_axis="z")
    assert session.shape_name == "upload:plane" and session.summary()["upload_axes"] == ("y", "z")
    assert torch.allclose(session.latent.handles, reference.handles, atol=1e-5)
    assert session.upload.report.orientation == ("y", "z") and not session.upload.report.defaulted

    # The exported mesh lies over the uploaded file: the final mesh moved by the upload's frame.
    final = session.render_final()
    exported = trimesh.load(session.export_mesh("ply"), process=False)
    np.testing.assert_allclose(
        np.asarray(exported.vertices), session.upload.frame.to_file(np.asarray(final.vertices)), atol=1e-3
    )
    # ... which maps the upload's own normalised mesh exactly back onto the uploaded vertices.
    normalised = session.editor.inputs.load_mesh(_saved(y_up, faces, session.run_dir, "y", "z"))
    np.testing.assert_allclose(session.upload.frame.to_file(np.asarray(normalised.vertices)), y_up, atol=1e-6)
    data = np.load(session.export_latent())
    np.testing.assert_array_equal(data["file_rotation"], up_rotation("y", "z", "y"))
    assert float(data["file_scale"]) == pytest.approx(session.upload.frame.normalization.scale)

    # Other axes: the same upload read again (a new start of the history), its frame with them.
    session.reorient_upload(None)
    assert session.upload.up_axis is None and not session.can_undo
    assert not torch.allclose(session.latent.handles, reference.handles, atol=1e-5)
    np.testing.assert_array_equal(session.upload.frame.rotation, np.eye(3))


def test_bad_upload_axes_leave_the_session_unchanged(session, sample_airplane):
    session.select_shape(session.shape_ids[0])
    version = session.mesh_version
    data = _ply(np.asarray(sample_airplane.vertices), np.asarray(sample_airplane.faces))
    with pytest.raises(ValueError, match="up axis must be one of"):
        session.load_upload("plane.ply", data, up_axis="up")
    with pytest.raises(ValueError, match="perpendicular"):
        session.load_upload("plane.ply", data, up_axis="y", forward_axis="-y")
    with pytest.raises(ValueError, match="no upload is shown"):
        session.reorient_upload("y")
    assert session.shape_name == session.shape_ids[0] and session.mesh_version == version and session.fit_text == ""
