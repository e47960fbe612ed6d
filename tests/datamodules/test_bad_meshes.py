"""`shape-edit prepare` on a folder of good and broken meshes: nothing crashes, good ones are prepared,
each bad one is reported with its file and a one-line reason, `--strict` fails the command.

What counts as good input (prepared): open, non-manifold, multi-body and self-touching meshes (the
winding-number SDF handles them), zero-area faces next to real ones, any scale (a box 1e30 wide),
quads, relative OBJ indices, UTF-16 text. Rejected: everything without a volume or without a
readable triangle mesh (listed in BAD below with the reason the report must give).
"""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path

import numpy as np
import pytest
import trimesh

from experiments.cli import main as cli_main
from geometry.mesh_sdf import MeshSignedDistance, validate_mesh_arrays

BOX = trimesh.creation.box(extents=(1.0, 0.6, 0.4))


def _obj(vertices, faces, extra: str = "") -> bytes:
    lines = [f"v {float(x)!r} {float(y)!r} {float(z)!r}" for x, y, z in np.asarray(vertices).tolist()]
    lines += ["f " + " ".join(str(int(i) + 1) for i in face) for face in np.asarray(faces).tolist()]
    return ("\n".join(lines) + "\n" + extra).encode()


def _shifted(mesh: trimesh.Trimesh, offset) -> trimesh.Trimesh:
    copy = mesh.copy()
    copy.apply_translation(offset)
    return copy


def _good_files() -> dict[str, bytes]:
    sphere = trimesh.creation.icosphere(subdivisions=2, radius=0.5)
    capsule = trimesh.creation.capsule(height=0.8, radius=0.3, count=(10, 10))
    two = trimesh.util.concatenate([BOX, _shifted(BOX, (3.0, 0.0, 0.0))])
    edge_pair = trimesh.util.concatenate([BOX, _shifted(BOX, (1.0, 0.6, 0.0))])  # share one edge only
    v, f = np.asarray(BOX.vertices), np.asarray(BOX.faces)
    fin_v = np.vstack([v, [[0.5, 0.3, 1.0]]])  # a sheet standing on one box edge: 3 faces on that edge
    fin_f = np.vstack([f, [[int(np.flatnonzero((v == [0.5, 0.3, 0.2]).all(1))[0]),
                            int(np.flatnonzero((v == [0.5, -0.3, 0.2]).all(1))[0]), len(v)]]])  # fmt: skip
    degenerate = np.vstack([f, [[0, 0, 1], [2, 2, 2]]])  # zero-area faces among real ones
    quads = "".join(f"v {x} {y} {z}\n" for x in (0, 1) for y in (0, 1) for z in (0, 1))
    quads += "f 1 3 4 2\nf 5 6 8 7\nf 1 2 6 5\nf 3 7 8 4\nf 1 5 7 3\nf 2 4 8 6\n"
    relative = "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nf -4 -2 -3\nf -4 -3 -1\nf -4 -1 -2\nf -3 -2 -1\n"
    scene = trimesh.Scene([BOX, _shifted(sphere, (2.0, 0.0, 0.0))])
    return {
        "box.ply": BOX.export(file_type="ply"),
        "sphere.obj": sphere.export(file_type="obj").encode(),
        "capsule.stl": capsule.export(file_type="stl"),
        "box.off": BOX.export(file_type="off").encode(),
        "scene_two_bodies.glb": scene.export(file_type="glb"),
        "two_bodies.obj": _obj(two.vertices, two.faces),
        "edge_sharing_boxes.obj": _obj(edge_pair.vertices, edge_pair.faces),
        "box_with_fin.obj": _obj(fin_v, fin_f),
        "open_box.obj": _obj(v, f[2:]),  # one side missing
        "with_zero_area_faces.obj": _obj(v, degenerate),
        "huge_1e30.obj": _obj(v * 1e30, f),
        "tiny_1e-30.obj": _obj(v * 1e-30, f),
        "quads.obj": quads.encode(),
        "relative_indices.obj": relative.encode(),
        "utf16.obj": _obj(v, f).decode().encode("utf-16"),
        "utf8_bom.obj": b"\xef\xbb\xbf" + _obj(v, f),
    }


def _bad_files() -> dict[str, tuple[bytes | None, str]]:
    """name -> (content or None for special entries, what the reason must contain)."""
    rng = np.random.default_rng(7)
    v, f = np.asarray(BOX.vertices), np.asarray(BOX.faces)
    ply, stl = BOX.export(file_type="ply"), BOX.export(file_type="stl")
    off, obj = BOX.export(file_type="off").encode(), _obj(v, f)
    nan_v = v.copy()
    nan_v[3] = np.nan
    outlier = v.copy()
    outlier[0] = [1e30, 0.0, 0.0]
    return {
        "empty.obj": (b"", "empty file"),
        "empty.stl": (b"", "empty file"),
        "truncated.ply": (ply[: len(ply) // 2], "cannot be read"),
        "truncated.stl": (stl[: len(stl) // 2], "no faces"),
        "truncated.off": (off[: len(off) // 2], "cannot be read"),
        "truncated.obj": (obj[: obj.index(b"f ")], "no faces"),
        "malformed.obj": (
            b"v 0 0 0\nv 1 x 0\nv 0 1 0\nv 0 0 1\nf 1 2 3\nf 1 2 4\nf 1 3 4\nf 2 3 4\n",
            "cannot be read",
        ),
        "malformed.off": (b"OFF\n4 4 0\n0 0 0\n1 zero 0\n0 1 0\n0 0 1\n3 0 1 2\n", "cannot be read"),
        "bad_face_index.obj": (b"v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nf 1 2 3\nf 1 2 99\n", "cannot be read"),
        "points_only.obj": (b"v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\n", "no faces"),
        "lines_only.obj": (b"v 0 0 0\nv 1 0 0\nv 0 1 0\nl 1 2\nl 2 3\n", "no faces"),
        "point_cloud.ply": (trimesh.PointCloud(rng.random((20, 3))).export(file_type="ply"), "no faces"),
        "single_triangle.obj": (b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n", "flat mesh"),
        "nan_coordinates.obj": (_obj(nan_v, f), "NaN or inf"),
        "inf_coordinates.off": (
            b"OFF\n4 4 0\n0 0 0\n1 0 0\n0 inf 0\n0 0 1\n3 0 1 2\n3 0 1 3\n3 0 2 3\n3 1 2 3\n",
            "NaN or inf",
        ),  # fmt: skip
        "only_zero_area.obj": (b"v 0 0 0\nv 1 0 0\nv 2 0 0\nv 3 0 0\nf 1 2 3\nf 2 3 4\n", "zero area"),
        "outlier_vertex_1e30.obj": (_obj(outlier, f), "degenerate proportions"),
        "garbage.obj": (rng.bytes(600), ""),
        "garbage.off": (rng.bytes(600), ""),
        "garbage.ply": (rng.bytes(600), ""),
        "garbage.stl": (rng.bytes(600), ""),
        "garbage.glb": (b"glTF" + rng.bytes(600), ""),
        "model.fbx": (b"Kaydara FBX Binary  \x00" + rng.bytes(50), "unsupported extension"),
        "folder.obj": (None, "is a folder"),
        "dangling_link.ply": (None, "broken symbolic link"),
    }


@pytest.fixture
def corpus(tmp_path) -> tuple[Path, set[str], dict[str, str]]:
    folder = tmp_path / "meshes"
    folder.mkdir()
    good = _good_files()
    for name, data in good.items():
        (folder / name).write_bytes(data)
    bad = {}
    for name, (data, reason) in _bad_files().items():
        bad[name] = reason
        if name == "folder.obj":
            (folder / name).mkdir()
        elif name == "dangling_link.ply":
            os.symlink(folder / "deleted.ply", folder / name)
        else:
            (folder / name).write_bytes(data)
    if os.geteuid() != 0:  # root reads through chmod 000, so the folder and the dangling link stand in
        (folder / "no_permission.obj").write_bytes(_good_files()["sphere.obj"])
        (folder / "no_permission.obj").chmod(0)
        bad["no_permission.obj"] = "unreadable"
    (folder / "notes.txt").write_text("not a mesh format: ignored, and the prepare output says so")
    return folder, set(good), bad


def _config(tmp_path: Path, folder: Path, workers: int) -> Path:
    path = tmp_path / "prepare.yaml"
    path.write_text(
        "name: bad_meshes\npreset: tiny\n"
        f"data:\n  source: mesh_folder\n  root: {folder}\n  cache_dir: {tmp_path / 'cache'}\n"
        f"  n_uniform: 512\n  n_near: 512\n  n_surface: 128\n  workers: {workers}\n"
    )
    return path


def _cli(argv: list, capsys) -> tuple[int, str, str]:
    """`shape-edit ARGV` in-process as the console script ends: uncaught errors exit with status 1."""
    try:
        rc = cli_main([str(a) for a in argv])
    except SystemExit as exc:
        rc = exc.code if isinstance(exc.code, int) else 1
    except Exception as exc:
        print(f"{type(exc).__name__}: {exc}", file=sys.stderr)
        rc = 1
    captured = capsys.readouterr()
    return rc, captured.out, captured.err


@pytest.mark.parametrize("workers", [0, 2], ids=["in-process", "worker-pool"])
def test_prepare_mixed_folder_reports_every_bad_mesh(corpus, tmp_path, capsys, workers):
    folder, good, bad = corpus
    config = _config(tmp_path, folder, workers)
    rc, out, err = _cli(["prepare", config], capsys)
    assert rc == 0, err[-3000:]

    root = Path(out.split("prepared collection: ", 1)[1].splitlines()[0].strip())
    manifest = json.loads((root / "manifest.json").read_text())
    prepared = {Path(manifest["shapes"][s]["source"]).name for s in manifest["shape_ids"]}
    assert prepared == good  # every good mesh, nothing else
    failures = json.loads((root / "failures.json").read_text())
    reasons = {Path(f["file"]).name: f["reason"] for f in failures if "ignored" not in f}
    assert set(reasons) == set(bad)
    assert [f["reason"] for f in failures if "ignored" in f] == ["ignored 1 file: 1 .txt"]
    assert "ignored 1 file: 1 .txt" in out
    for name, reason in reasons.items():
        assert reason and "\n" not in reason and len(reason) < 400, (name, reason)
        assert bad[name] in reason, (name, reason)
        assert f"{name}: " in out and f"skipped {folder / name}: " in err  # console summary, both streams
    assert f"shapes ready: {len(good)}" in out and f"failed: {len(bad)}" in out
    assert "Traceback" not in err

    for shape_id in manifest["shape_ids"]:  # what was prepared is usable
        with np.load(root / manifest["shapes"][shape_id]["file"]) as arrays:
            assert np.all(np.isfinite(arrays["uniform_sdf"])) and np.any(arrays["uniform_sdf"] < 0)
            assert np.all(np.abs(arrays["surface_points"]) <= 1.0 + 1e-5)


def test_strict_fails_the_command_after_preparing_the_rest(corpus, tmp_path, capsys):
    folder, good, bad = corpus
    config = _config(tmp_path, folder, workers=0)
    rc, out, _ = _cli(["prepare", config, "--strict"], capsys)
    assert rc == 1 and f"shapes ready: {len(good)}" in out and f"failed: {len(bad)}" in out
    rc, out, err = _cli(["prepare", config, "--strict"], capsys)  # a re-run reads nothing again ...
    assert rc == 1 and "prepared now: 0" in out and "failed before, file unchanged" in err
    rc, out, _ = _cli(["prepare", config], capsys)  # ... and without --strict the same state is a success
    assert rc == 0 and f"failed: {len(bad)}" in out


def test_folder_where_every_mesh_is_bad_fails(tmp_path, capsys):
    folder = tmp_path / "all_bad"
    folder.mkdir()
    (folder / "empty.obj").write_bytes(b"")
    (folder / "triangle.obj").write_bytes(b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")
    rc, _, err = _cli(["prepare", _config(tmp_path, folder, workers=0)], capsys)
    assert rc == 1 and "no shape of 'all_bad' could be prepared" in err and "failures.json" in err


# ------------------------------------------------------------------------ guards in front of libigl
def test_libigl_never_sees_inputs_that_crash_it():
    """libigl segfaults on out-of-range indices and on meshes ~1e100 wide; such input raises or is
    moved into a safe frame first (a crash here would kill the test process, not fail politely)."""
    v, f = np.asarray(BOX.vertices), np.asarray(BOX.faces)
    with pytest.raises(ValueError, match="out of range"):
        MeshSignedDistance(v, np.vstack([f, [[0, 1, 10**6]]]))
    with pytest.raises(ValueError, match="out of range"):
        MeshSignedDistance(v, np.vstack([f, [[0, 1, -1]]]))
    with pytest.raises(ValueError, match="overflows"):
        validate_mesh_arrays(np.vstack([v, [[1.7e308, 0, 0], [-1.7e308, 0, 0]]]), np.vstack([f, [[8, 9, 0]]]))
    probe = np.array([[0.1, 0.1, 0.1], [0.45, 0.0, 0.0], [0.6, 0.0, 0.0], [2.0, 2.0, 2.0]])
    expected_sign = np.array([-1, -1, 1, 1])
    for scale in (1e-30, 1e30, 1e100, 1e150):
        sdf = MeshSignedDistance(v * scale, f)
        d = sdf.unsigned_distance(probe * scale) / scale
        np.testing.assert_allclose(d, [0.1, 0.05, 0.1, np.linalg.norm([1.5, 1.7, 1.8])], rtol=1e-6)
        assert np.array_equal(np.sign(sdf.winding_number(probe * scale) - 0.5) * -1, expected_sign), scale
    # NaN in a vertex no face uses is harmless; far-away queries are outside.
    sdf = MeshSignedDistance(np.vstack([v, [[np.nan, np.nan, np.nan]]]), f)
    assert np.all(np.isfinite(sdf.vertices))
    far = sdf(np.array([[1e200, 0.0, 0.0], [0.0, 0.0, 0.0]]).astype(np.float64))
    assert far[0] > 0 and far[1] == pytest.approx(-0.2, abs=1e-6)


def test_no_pymeshlab_in_the_data_path():
    """pymeshlab crashes the process on empty meshes: the data pipeline does not use it at all, and in
    geometry only geometry/meshlab.py (which checks every mesh before a filter sees it) imports it."""
    root = Path(__file__).resolve().parents[2]
    for source in (root / "datamodules").rglob("*.py"):
        assert "pymeshlab" not in source.read_text(), source
    for source in (root / "geometry").rglob("*.py"):
        assert source.name == "meshlab.py" or "pymeshlab" not in source.read_text(), source


def test_files_no_reader_takes_are_counted_and_named(make_mesh_folder, tmp_path, capsys):
    """Materials and point clouds dropped into a mesh folder: one line in the output, named in failures.json."""
    folder = make_mesh_folder(3)
    (folder / "shape_00.mtl").write_text("newmtl a\n")
    (folder / "sub").mkdir()
    (folder / "sub" / "shape_01.mtl").write_text("newmtl b\n")
    (folder / "scan.xyz").write_text("0 0 0\n1 0 0\n")
    rc, out, err = _cli(["prepare", _config(tmp_path, folder, workers=0)], capsys)
    assert rc == 0 and "shapes ready: 3" in out
    line = "ignored 3 files: 2 .mtl, 1 .xyz"
    assert out.count(line) == 1 and line in err
    (root,) = list((tmp_path / "cache").iterdir())
    listed = json.loads((root / "failures.json").read_text())
    (entry,) = [f for f in listed if "ignored" in f]
    assert entry["reason"] == line and entry["count"] == 3
    assert entry["ignored"] == {".mtl": ["shape_00.mtl", "sub/shape_01.mtl"], ".xyz": ["scan.xyz"]}
    from datamodules.prepare import open_collection

    reopened = open_collection(root)
    assert reopened.failures == [] and reopened.ignored == line  # not a failed shape
    rc, out, _ = _cli(["prepare", _config(tmp_path, folder, workers=0)], capsys)  # a re-run says it again
    assert rc == 0 and "prepared now: 0" in out and line in out


def test_describe_ignored():
    from datamodules.mesh_folder import describe_ignored

    assert describe_ignored([]) == ""
    assert describe_ignored(["a/README"]) == "ignored 1 file: 1 (no suffix)"
    assert describe_ignored(["x.PNG", "y.png", "z.jpg"]) == "ignored 3 files: 2 .png, 1 .jpg"
