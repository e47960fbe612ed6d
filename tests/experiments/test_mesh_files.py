"""A user's mesh file through every editing command: --up-axis / --forward-axis, its fit printed, and every
mesh written back in the file's own axes and scale.

The file is a real mesh shipped by an installed package (pymeshlab's sample airplane: y-up, nose +z), once
turned by hand into the collection's frame (z up, nose +y) and once as shipped, 40 times larger and moved.
The tiny run encodes poorly, but the same shape read in two frames must give the same model-frame results,
so every file written for the y-up copy must be the z-up copy's output moved by the known transform.
"""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
import trimesh

from geometry.axes import up_rotation
from tests.experiments.test_edit_commands import cli

SCALE, SHIFT = 40.0, np.array([5.0, -2.0, 30.0])
#: z-up (nose +y) -> the shipped y-up (nose +z) frame, then scaled and moved: the y-up file's own coordinates.
TURN = up_rotation("y", "z", "y")


def to_y_up_file(points: np.ndarray) -> np.ndarray:
    return (np.asarray(points, dtype=np.float64) @ TURN) * SCALE + SHIFT


@pytest.fixture
def run(tiny_run, tmp_path):
    """A copy of the tiny run (the collection statistics of fit reports are written into it) whose config
    measures reconstructions coarsely, for speed."""
    copy = tmp_path / "run"
    shutil.copytree(tiny_run, copy)
    (copy / "config.yaml").write_text("evaluation: {mesh_resolution: 20, surface_points: 256}\n")
    return copy


@pytest.fixture
def files(sample_airplane, tmp_path):
    z_up = np.asarray(sample_airplane.vertices) @ TURN.T
    paths = {"z": tmp_path / "plane_z_up.obj", "y": tmp_path / "plane_y_up.obj"}
    trimesh.Trimesh(z_up, sample_airplane.faces, process=False).export(paths["z"])
    trimesh.Trimesh(to_y_up_file(z_up), sample_airplane.faces, process=False).export(paths["y"])
    return paths


@pytest.fixture(scope="module")
def level(tiny_run) -> str:
    """An iso level the barely trained decoder crosses (median decoded value of shape 0)."""
    from editing.api import ShapeEditor

    editor = ShapeEditor.from_run(tiny_run)
    return f"{float(np.median(editor.decode_sdf(editor.encode(0), editor.encode_positions))):.5f}"


def _both(run, files, tmp_path, argv, capsys) -> tuple[str, str]:
    """Run a command on the z-up file (into tmp/z) and on the y-up one with its axes (into tmp/y)."""
    outs = []
    for key, axes in (("z", []), ("y", ["--up-axis", "y", "--forward-axis", "z"])):
        (tmp_path / key).mkdir()
        args = [a.format(run=run, shape=files[key], out=tmp_path / key) for a in argv] + axes
        assert cli(args) == 0, capsys.readouterr().err
        outs.append(capsys.readouterr().out)
    return outs[0], outs[1]


def _assert_overlays(z_file, y_file) -> None:
    z, y = trimesh.load(z_file, process=False), trimesh.load(y_file, process=False)
    assert len(z.vertices) > 0 and len(y.vertices) == len(z.vertices)
    np.testing.assert_allclose(np.asarray(y.vertices), to_y_up_file(z.vertices), atol=1e-4 * SCALE)


def test_edit_of_a_y_up_file_comes_back_in_its_axes_and_scale(run, files, level, tmp_path, capsys):
    argv = ["edit", "{run}", "--shape", "{shape}", "--move", "1:0.3,0.1,-0.2", "--out", "{out}/e.ply",
            "--resolution", "24", "--level", level, "--rounds", "2"]  # fmt: skip
    out_z, out_y = _both(run, files, tmp_path, argv, capsys)
    for name in ("e.ply", "e_before.ply"):
        _assert_overlays(tmp_path / "z" / name, tmp_path / "y" / name)
    rz = json.loads((tmp_path / "z" / "e_trajectory.json").read_text())
    ry = json.loads((tmp_path / "y" / "e_trajectory.json").read_text())
    np.testing.assert_allclose(ry["handles_before"], rz["handles_before"], atol=1e-5)  # the model's frame
    assert ry["fit"]["up_axis"] == "y" and ry["fit"]["forward_axis"] == "z" and not ry["fit"]["axes_defaulted"]
    assert ry["file_frame"]["scale"] == pytest.approx(rz["file_frame"]["scale"] / SCALE)
    assert ry["fit"]["handle_distance"] == pytest.approx(rz["fit"]["handle_distance"], abs=1e-5)
    assert "fit to the training collection: handles" in out_y and "meshes in the file's axes and scale" in out_y
    assert (run / "editing" / "collection_stats.npz").is_file()


def test_handles_are_printed_in_both_frames_and_written_in_the_files(run, files, tmp_path, capsys):
    out_z, out_y = _both(
        run, files, tmp_path, ["handles", "{run}", "--shape", "{shape}", "--out", "{out}/h.ply"], capsys
    )
    assert "what --move takes; then the file's coordinates" in out_y

    def first_handle(out: str) -> tuple[np.ndarray, np.ndarray]:
        line = next(line for line in out.splitlines() if line.strip().startswith("0:"))
        model, file = line.split("file:")
        return np.array([float(v) for v in model.split(":")[1].split()]), np.array([float(v) for v in file.split()])

    (model_z, file_z), (model_y, file_y) = first_handle(out_z), first_handle(out_y)
    np.testing.assert_allclose(model_y, model_z, atol=2e-4)  # one shape, one model frame
    np.testing.assert_allclose(file_y, to_y_up_file(file_z[None])[0], rtol=1e-4, atol=1e-3 * SCALE)
    _assert_overlays(tmp_path / "z" / "h.ply", tmp_path / "y" / "h.ply")


@pytest.mark.parametrize(
    "argv,written",
    [
        (["segment", "{run}", "--shape", "{shape}", "--parts", "2", "--shifts", "4", "--out", "{out}/s.ply",
          "--resolution", "20"], ["s.ply", "s_points.ply"]),
        (["variations", "{run}", "--shape", "{shape}", "-n", "2", "--rounds", "1", "--out", "{out}/v",
          "--resolution", "20"], ["v/variation_000.ply", "v/variation_001.ply"]),
        (["transfer", "{run}", "--handles-from", "{shape}", "--style-from", "1", "--out", "{out}/m.ply",
          "--resolution", "20"], ["m.ply"]),
    ],
    ids=["segment", "variations", "transfer"],
)  # fmt: skip
def test_every_command_writes_a_files_results_in_its_axes(run, files, level, tmp_path, capsys, argv, written):
    _both(run, files, tmp_path, argv + ["--level", level], capsys)
    for name in written:
        _assert_overlays(tmp_path / "z" / name, tmp_path / "y" / name)


@pytest.mark.parametrize(
    "extra,fragment",
    [
        (["--shape", "0", "--up-axis", "y"], "--up-axis / --forward-axis apply to mesh files; '0' is a collection"),
        (["--shape", "{y}", "--up-axis", "y", "--forward-axis=-y"], "must be perpendicular to the up axis 'y'"),
    ],
)
def test_bad_axes_exit_2_with_one_line_and_write_nothing(run, files, tmp_path, capsys, extra, fragment):
    out = tmp_path / "out"
    out.mkdir()
    argv = ["edit", str(run), "--move", "0:0,0,0", "--out", str(out / "e.ply")] + [
        a.format(y=files["y"]) for a in extra
    ]
    assert cli(argv) == 2
    err = capsys.readouterr().err
    error_lines = [line for line in err.splitlines() if "error:" in line]
    assert len(error_lines) == 1 and error_lines[0].startswith("shape-edit edit: error: ") and "Traceback" not in err
    assert fragment in error_lines[0] and list(out.iterdir()) == []
    with pytest.raises(SystemExit) as exit_info:  # argparse names the allowed axes
        cli(["handles", str(run), "--shape", str(files["y"]), "--up-axis", "w"])
    assert exit_info.value.code == 2 and "invalid choice: 'w'" in capsys.readouterr().err
