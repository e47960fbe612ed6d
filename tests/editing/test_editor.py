"""Server-side tests of the browser editor: EditorSession on the tiny run, validation, uploads, the
viser app's job flow (no browser) and the `shape-edit editor` parser."""

from __future__ import annotations

import argparse
import types
import urllib.request
from pathlib import Path

import numpy as np
import pytest
import torch

from editing.editor_session import (
    MAX_UPLOAD_VERTICES,
    EditorSession,
    EditorSettings,
    check_setting,
    parse_upload,
    safe_name,
)
from editing.projection import validate_moves

# An untrained-ish tiny model rarely crosses level 0; mesh at the median decoded value instead.
PREVIEW = 25


@pytest.fixture(scope="module")
def level(tiny_editor) -> float:
    sdf = tiny_editor.decode_sdf(tiny_editor.encode(0), tiny_editor.uniform_positions)
    return float(np.median(sdf))


def make_session(editor, folder, level) -> EditorSession:
    settings = EditorSettings(
        level=level,
        preview_resolution=PREVIEW,
        final_resolution=33,
        max_rounds=3,
        n_shifts=4,
        segment_points=64,
        n_parts=3,
    )
    return EditorSession(editor, folder / "run", settings=settings, max_upload_mb=1.0)


@pytest.fixture
def session(tiny_editor, tmp_path, level) -> EditorSession:
    return make_session(tiny_editor, tmp_path, level)


@pytest.fixture
def loaded(session) -> EditorSession:
    session.select_shape(session.shape_ids[1])
    assert not session.mesh_is_empty()
    return session


@pytest.fixture(scope="module")
def shared(tiny_editor, tmp_path_factory, level) -> EditorSession:
    """One loaded session for the refusal tests (each checks that it stays unchanged)."""
    ses = make_session(tiny_editor, tmp_path_factory.mktemp("editor_shared"), level)
    ses.select_shape(ses.shape_ids[1])
    return ses


def box_obj(half: float = 0.5) -> bytes:
    import trimesh

    text = trimesh.creation.box(extents=(2 * half, half, half)).export(file_type="obj")
    return text.encode() if isinstance(text, str) else text


def snapshot(ses: EditorSession) -> tuple:
    lat = ses.latent
    return (
        ses.shape_name,
        ses.mesh_version,
        ses.mesh_hash,
        None if lat is None else lat.handles.clone(),
        None if lat is None else lat.style.clone(),
        len(ses.undo_stack),
        len(ses.redo_stack),
    )


def assert_unchanged(ses: EditorSession, before: tuple) -> None:
    after = snapshot(ses)
    assert after[:3] == before[:3] and after[5:] == before[5:]
    if before[3] is not None:
        assert torch.equal(after[3], before[3]) and torch.equal(after[4], before[4])


# ---------------------------------------------------------------------- selection and editing
def test_select_shape_encodes_and_meshes(session, tiny_editor):
    assert session.state is None and session.mesh_hash == ""
    with pytest.raises(ValueError, match="no shape selected"):
        session.apply_moves({0: (0.0, 0.0, 0.0)})
    sid = session.shape_ids[1]
    session.select_shape(sid)
    assert session.shape_name == sid and session.mesh_version == 1
    assert session.handles.shape == (tiny_editor.n_handles, 3)
    assert torch.equal(session.latent.handles, tiny_editor.encode(sid).handles)
    assert len(session.mesh.vertices) > 0 and not session.can_undo
    before = snapshot(session)
    with pytest.raises(ValueError, match="not in the run's collection"):
        session.select_shape("no_such_shape")
    assert_unchanged(session, before)


def test_edit_moves_handle_updates_mesh_and_history(loaded):
    ses = loaded
    h0 = ses.handles.copy()
    hash0, v0 = ses.mesh_hash, ses.mesh_version
    target = np.clip(h0[2] + np.array([0.3, 0.0, 0.1]), -1.0, 1.0)
    result = ses.apply_moves({2: target.tolist()})
    assert result.rounds >= 1
    h1 = ses.handles
    # Every handle took its re-encoded (propagated) position from the API's last round. (Whether the
    # handle gets closer is the API's business, tested there; the tiny model is barely trained.)
    assert not np.array_equal(h1, h0)
    np.testing.assert_allclose(h1, np.asarray(result.trajectory[-1]["handles"]), atol=1e-6)
    np.testing.assert_array_equal(ses.previous_handles, h0)
    assert ses.mesh_version == v0 + 1 and ses.mesh_hash != hash0
    assert ses.can_undo and not ses.can_redo
    # Style is held fixed by a handle edit.
    assert torch.equal(ses.latent.style, ses.original.latent.style)

    hash1 = ses.mesh_hash
    ses.undo()
    np.testing.assert_array_equal(ses.handles, h0)
    assert ses.mesh_hash == hash0 and ses.can_redo
    ses.redo()
    np.testing.assert_array_equal(ses.handles, h1)
    assert ses.mesh_hash == hash1
    ses.reset()
    np.testing.assert_array_equal(ses.handles, h0)
    assert ses.mesh_hash == hash0
    ses.undo()  # a reset is undoable
    np.testing.assert_array_equal(ses.handles, h1)
    ses.undo()
    with pytest.raises(ValueError, match="nothing to undo"):
        ses.undo()


def test_round_by_round_edit_equals_one_edit_call(loaded, tiny_editor):
    loaded.update_settings(max_rounds=4, min_progress=0.0)
    start = loaded.latent
    target = np.clip(loaded.handles[5] + np.array([0.0, 0.0, 0.3]), -1, 1).tolist()
    seen = []
    result = loaded.apply_moves({5: target}, on_round=lambda r, h: seen.append((r, h)))
    direct = tiny_editor.edit(start, {5: target}, step=0.075, max_rounds=4, min_progress=0.0)
    assert result.rounds == direct.rounds >= 1 and result.stopped_because == direct.stopped_because
    assert [r for r, _ in seen] == list(range(1, direct.rounds + 1))
    np.testing.assert_allclose(seen[-1][1], direct.latent.handles.numpy(), atol=1e-6)
    np.testing.assert_allclose(loaded.handles, direct.latent.handles.numpy(), atol=1e-6)
    assert torch.equal(loaded.latent.style, start.style)
    assert [t["round"] for t in result.trajectory] == list(range(direct.rounds + 1))
    for mine, theirs in zip(result.trajectory, direct.trajectory):
        assert mine["distance_to_target"][5] == pytest.approx(theirs["distance_to_target"][5], abs=1e-6)


@pytest.mark.parametrize(
    "moves, match",
    [
        ({99: (0.0, 0.0, 0.0)}, "out of range"),
        ({-1: (0.0, 0.0, 0.0)}, "out of range"),
        ({1.5: (0.0, 0.0, 0.0)}, "out of range"),
        ({"x": (0.0, 0.0, 0.0)}, "must be an integer"),
        ({0: (float("nan"), 0.0, 0.0)}, "finite"),
        ({0: (0.0, 0.0, float("inf"))}, "finite"),
        ({0: (1.2, 0.0, 0.0)}, "outside the allowed box"),
        ({0: (0.0, 0.0)}, "3 numbers"),
        ({0: "abc"}, "number"),
        ({}, "no handle moves"),
    ],
)
def test_bad_moves_are_refused_and_state_kept(shared, moves, match):
    before = snapshot(shared)
    with pytest.raises(ValueError, match=match):
        shared.apply_moves(moves)
    assert_unchanged(shared, before)


def test_validate_moves_accepts_page_numbers():
    assert validate_moves({2.0: [0.1, -0.2, 1.1], "3": (0, 0, 0)}, 8, page_numbers=True) == {
        2: (0.1, -0.2, 1.1),
        3: (0.0, 0.0, 0.0),
    }


@pytest.mark.parametrize(
    "name, value",
    [
        ("preview_resolution", 8),
        ("preview_resolution", 1000),
        ("final_resolution", 64.5),
        ("level", float("nan")),
        ("max_rounds", 0),
        ("step", 0.0),
        ("step", -0.1),
        ("n_parts", 1),
        ("n_shifts", 5000),
        ("bogus", 1),
        ("level", True),
    ],
)
def test_bad_settings_are_refused(shared, name, value):
    settings_before = shared.settings
    before = snapshot(shared)
    with pytest.raises(ValueError):
        shared.update_settings(**{name: value})
    assert shared.settings == settings_before
    assert_unchanged(shared, before)


def test_settings_change_remeshes(loaded):
    assert check_setting("preview_resolution", 32.0) == 32
    v, n = loaded.mesh_version, len(loaded.mesh.vertices)
    assert loaded.update_settings(preview_resolution=40) is True
    assert loaded.mesh_version == v + 1 and len(loaded.mesh.vertices) > n
    assert loaded.update_settings(max_rounds=5) is False and loaded.settings.max_rounds == 5


def test_transfer_keeps_handles_takes_style(loaded, tiny_editor):
    other = loaded.shape_ids[4]
    h = loaded.handles.copy()
    loaded.transfer_from(other)
    np.testing.assert_array_equal(loaded.handles, h)
    assert torch.equal(loaded.latent.style, tiny_editor.encode(other).style)
    with pytest.raises(ValueError, match="not in the run's collection"):
        loaded.transfer_from("nope")


def test_segment_colours_label_every_vertex(loaded):
    labels = loaded.segment_colours(3)
    assert labels.shape == (len(loaded.mesh.vertices),)
    assert set(np.unique(labels)) <= {0, 1, 2} and len(np.unique(labels)) >= 2
    assert loaded.vertex_colours.shape == (len(labels), 3)
    with pytest.raises(ValueError, match="n_parts"):
        loaded.segment_colours(0)


def test_exports(loaded):
    import trimesh

    for fmt in ("ply", "obj"):
        path = loaded.export_mesh(fmt)
        assert path.parent == loaded.downloads_dir and path.suffix == f".{fmt}"
        back = trimesh.load(path, force="mesh")
        assert len(back.vertices) > 0
    with pytest.raises(ValueError, match="'ply' or 'obj'"):
        loaded.export_mesh("exe")
    path = loaded.export_latent()
    data = np.load(path)
    np.testing.assert_array_equal(data["handles"], loaded.handles)
    assert data["style"].shape == tuple(loaded.latent.style.shape) and str(data["shape"]) == loaded.shape_name


# ---------------------------------------------------------------------- uploads
HOSTILE_PLY = b"ply\nformat binary_little_endian 1.0\nelement vertex 4000000000\nproperty float x\nend_header\n\x00\x00"


@pytest.mark.parametrize(
    "name, data, match",
    [
        ("bad.obj", b"this is not a mesh\n\x00\xff", "no triangles|could not be read"),
        ("empty.obj", b"", "empty"),
        ("model.exe", b"MZ\x90\x00", "unsupported file type"),
        ("noext", b"v 0 0 0\n", "unsupported file type"),
        ("huge.ply", HOSTILE_PLY, "over the limit"),
        ("junk.ply", b"ply\nformat ascii 1.0\nelement vertex 3\nend_header\n1 2", "could not be read|no triangles"),
        ("nan.obj", b"v nan 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n", "NaN|could not be read"),
        ("flat.obj", b"v 0 0 0\nv 0 0 0\nv 0 0 0\nf 1 2 3\n", "zero size"),
        ("big.stl", b"x" * ((1 << 20) + 1), "1.0 MB, over the limit of 1.0 MB"),
        ("huge.off", b"OFF\n4000000000 4000000000 0\n0 0 0\n", "could not be read"),
        (
            "huge.stl",
            b"\x00" * 80 + (4_000_000_000).to_bytes(4, "little") + b"\x00" * 50,
            "no triangles|could not be read",
        ),
        ("badindex.obj", b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 9\n", "face indices|could not be read|no triangles"),
    ],
)
def test_invalid_upload_errors_and_keeps_state(shared, name, data, match):
    before = snapshot(shared)
    with pytest.raises(ValueError, match=match):
        shared.load_upload(name, data)
    assert_unchanged(shared, before)


def test_valid_upload_is_encoded_with_safe_name(loaded, tmp_path):
    data = box_obj()
    loaded.load_upload("../../etc/evil name.obj", data)
    assert loaded.shape_name == "upload:evil_name"
    assert loaded.mesh_version >= 1 and not loaded.can_undo
    assert loaded.handles.shape[1] == 3 and np.all(np.abs(loaded.handles) <= 1.5)
    assert not (tmp_path.parent / "etc").exists()
    assert safe_name("..") == "upload" and safe_name("a/b\\c.d.ply") == "c.d"


def test_parse_upload_limits():
    assert MAX_UPLOAD_VERTICES >= 100_000
    mesh = parse_upload("box.obj", box_obj(), max_bytes=1 << 20)
    assert len(mesh.faces) == 12
    with pytest.raises(ValueError, match="expected file bytes"):
        parse_upload("box.obj", "text", max_bytes=1 << 20)


# ---------------------------------------------------------------------- the viser app, no browser
def test_app_jobs_edit_and_bad_upload_keep_server_running(loaded, capsys):
    pytest.importorskip("viser")
    from editing.editor import EditorApp, is_loopback

    assert is_loopback("127.0.0.1") and is_loopback("localhost") and is_loopback("::1")
    assert not is_loopback("0.0.0.0") and not is_loopback("192.168.1.4")
    app = EditorApp(loaded, port=0, initial_shape=None, verbose=True)
    try:
        assert app.url.startswith("http://127.0.0.1:") and app.url in capsys.readouterr().out
        page = urllib.request.urlopen(app.url, timeout=10).read()
        assert b"<html" in page.lower()
        app._refresh()
        assert len(app._gizmos) == loaded.n_handles
        v0, hash0 = loaded.mesh_version, loaded.mesh_hash
        # A page's numeric edit: index + target, then Apply.
        app.handle_index.value = 1
        target = np.clip(loaded.handles[1] + np.array([0.0, 0.25, 0.0]), -1, 1)
        app.target.value = tuple(float(v) for v in target)
        assert app._stage_from_gui(None, only_if_moved=True)
        app._queue_apply(None)
        assert app.wait_idle(60)
        assert loaded.mesh_version == v0 + 1 and loaded.mesh_hash != hash0
        assert app.status.value.startswith("edited:") and f"Mesh v{v0 + 1}" in app.info.content
        np.testing.assert_allclose(np.asarray(app._gizmos[3].position), loaded.handles[3], atol=1e-6)
        # Out-of-range values from a page are refused with a message, nothing queued.
        app.handle_index.value = 42
        assert not app._stage_from_gui(None)
        assert "out of range" in app.message.content
        # An invalid upload through the job queue: error shown, state kept, server still serving.
        before = snapshot(loaded)
        app._submit("reading upload", lambda: loaded.load_upload("bad.obj", b"\x00garbage"))
        assert app.wait_idle(30)
        assert app.message.content.startswith("**Error:**") and "bad.obj" in app.message.content
        assert_unchanged(loaded, before)
        assert b"<html" in urllib.request.urlopen(app.url, timeout=10).read().lower()

        # Gizmo drags: with "Apply on release" off, two released drags stage; Apply runs one edit.
        client = types.SimpleNamespace(add_notification=lambda *a, **k: None, send_file_download=lambda *a: None)

        def release(i: int, xyz) -> None:
            pos = types.SimpleNamespace(position=np.asarray(xyz, dtype=np.float64))
            app._on_gizmo(i, types.SimpleNamespace(phase="end", client=client, target=pos))

        app.apply_on_release.value = False
        v1, h1 = loaded.mesh_version, loaded.handles.copy()
        release(0, h1[0] + [0.0, 0.0, 0.2])
        release(6, h1[6] + [0.2, 0.0, 0.0])
        app._on_gizmo(2, types.SimpleNamespace(phase="update", client=client, target=None))  # ignored mid-drag
        assert sorted(app._staged) == [0, 6] and "h0" in app.staged_text.content and "h6" in app.staged_text.content
        assert loaded.mesh_version == v1
        app._queue_apply(client)
        assert app.wait_idle(60)
        assert loaded.mesh_version == v1 + 1 and app._staged == {}
        assert sorted(loaded.last_edit.trajectory[0]["distance_to_target"]) == [0, 6]
        # With it on, a release edits at once.
        app.apply_on_release.value = True
        release(4, loaded.handles[4] + [0.0, 0.15, 0.0])
        assert app.wait_idle(60)
        assert loaded.mesh_version == v1 + 2 and list(loaded.last_edit.trajectory[0]["distance_to_target"]) == [4]

        # An upload declared over the size limit is dropped before its parts are buffered.
        from viser import _messages

        states = app.server.gui._current_file_upload_states
        states["t1"] = {"client_id": 0}
        guard = app.server.gui._websock_interface._incoming_handlers[_messages.FileTransferStartUpload][-1]
        guard(
            0,
            _messages.FileTransferStartUpload(
                source_component_uuid="u",
                transfer_uuid="t1",
                filename="big.obj",
                mime_type="",
                part_count=1000,
                size_bytes=10**9,
            ),
        )
        assert "t1" not in states and "over the limit" in app.message.content
    finally:
        app.stop()


def test_editor_command_parser(capsys):
    from experiments.editor_command import register

    parser = argparse.ArgumentParser(prog="shape-edit")
    register(parser.add_subparsers(dest="command", required=True))
    args = parser.parse_args(["editor", "runs/x"])
    assert (args.run, args.host, args.port, args.max_upload_mb) == ("runs/x", "127.0.0.1", 8080, 20.0)
    assert callable(args.func)
    args = parser.parse_args(["editor", "runs/x", "--host", "0.0.0.0", "--port", "0", "--max-upload-mb", "5"])
    assert (args.host, args.port, args.max_upload_mb) == ("0.0.0.0", 0, 5.0)
    with pytest.raises(FileNotFoundError, match="does not exist"):
        args.func(parser.parse_args(["editor", "/nonexistent/run"]))
    with pytest.raises(ValueError, match="max-upload-mb"):
        args.func(parser.parse_args(["editor", "runs/x", "--max-upload-mb", "0"]))
    with pytest.raises(ValueError, match="threads"):
        args.func(parser.parse_args(["editor", "runs/x", "--threads", "-1"]))
    args = parser.parse_args(["editor", "runs/x"])
    assert (args.device, args.max_faces) == ("auto", 50000)
    with pytest.raises(ValueError, match="max-faces"):
        args.func(parser.parse_args(["editor", "runs/x", "--max-faces", "-1"]))
    with pytest.raises(ValueError, match="unknown device"):
        args.func(parser.parse_args(["editor", str(Path(__file__).parent), "--device", "abacus"]))


def test_display_mesh_is_decimated_to_the_budget_with_discrete_colours():
    import trimesh

    from editing.editor import display_mesh
    from geometry.meshlab import hausdorff_distance

    sphere = trimesh.creation.icosphere(subdivisions=5)  # 20480 faces
    colours = np.where(sphere.vertices[:, :1] > 0, [[228, 26, 28]], [[55, 126, 184]]).astype(np.uint8)
    shown, shown_colours = display_mesh(sphere, colours, 2000)
    assert len(shown.faces) <= 2000 and shown_colours.shape == (len(shown.vertices), 3)
    assert hausdorff_distance(shown, sphere, n_samples=10000).distance < 0.05
    # Part colours stay the parts' colours (nearest original vertex), and follow the side of x = 0.
    assert {tuple(c) for c in shown_colours} == {(228, 26, 28), (55, 126, 184)}
    far = np.abs(shown.vertices[:, 0]) > 0.1
    assert np.all((shown_colours[far, 0] == 228) == (shown.vertices[far, 0] > 0))
    assert display_mesh(sphere, None, 0)[0] is sphere and display_mesh(sphere, colours, 30000)[1] is colours


def test_app_draws_at_most_max_faces(loaded):
    pytest.importorskip("viser")
    from editing.editor import EditorApp

    faces = len(loaded.state.mesh.faces)
    budget = max(4, faces // 3)
    app = EditorApp(loaded, port=0, initial_shape=None, verbose=False, max_faces=budget)
    try:
        app._refresh(force=True)
        assert 0 < app.shown_faces <= budget < faces
        assert len(loaded.state.mesh.faces) == faces  # the session (and exports) keep every face
    finally:
        app.stop()
