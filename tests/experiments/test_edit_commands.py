"""The editing subcommands of `shape-edit` on a tiny run folder: outputs, and bad input -> exit 2, nothing written."""

from __future__ import annotations

import argparse
import json

import numpy as np
import pytest
import trimesh

from experiments import edit_commands


@pytest.fixture(scope="module")
def level(tiny_run) -> str:
    """An iso level the barely trained decoder crosses (median decoded value of shape 0)."""
    from editing.api import ShapeEditor

    editor = ShapeEditor.from_run(tiny_run)
    values = editor.decode_sdf(editor.encode(0), editor.encode_positions)
    return f"{float(np.median(values)):.5f}"


def cli(argv: list[str]) -> int:
    """Run through the real `shape-edit` entry point when the lead's cli exists, else our register()."""
    try:
        from experiments.cli import main
    except ImportError:
        main = None
    if main is not None:
        return main(argv)
    return local_cli(argv)


def mesh_out(out, resolution: int, level: str) -> list[str]:
    """The options every mesh-writing command takes: where to write, the marching-cubes resolution and level."""
    return ["--out", str(out), "--resolution", str(resolution), "--level", level]


def local_cli(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="shape-edit")
    sub = parser.add_subparsers(dest="command", required=True)
    edit_commands.register(sub)
    args = parser.parse_args(argv)
    return args.func(args)


def test_register_adds_every_command() -> None:
    parser = argparse.ArgumentParser()
    sub = parser.add_subparsers(dest="command")
    edit_commands.register(sub)
    for argv in (
        ["handles", "R", "--shape", "0"],
        ["edit", "R", "--shape", "0", "--move", "1:0,0,0", "--out", "e.ply"],
        ["transfer", "R", "--handles-from", "0", "--style-from", "1", "--out", "m.ply"],
        ["variations", "R", "--shape", "0", "-n", "2", "--out", "d"],
        ["segment", "R", "--shape", "0", "--parts", "3", "--out", "s.ply"],
    ):
        args = parser.parse_args(argv)
        assert callable(args.func) and args.command == argv[0]


def test_parse_move() -> None:
    assert edit_commands.parse_move("3:0.1,0.0,-0.05") == (3, (0.1, 0.0, -0.05))
    for bad in ("3", "3:0.1,0.2", "a:1,2,3", "3:1,x,2", "1:2:3,4,5"):
        with pytest.raises(ValueError, match="malformed --move"):
            edit_commands.parse_move(bad)
    with pytest.raises(ValueError, match="moved twice"):
        edit_commands.parse_moves(["1:0,0,0", "1:0.1,0,0"])


def test_handles_prints_and_writes_point_set(tiny_run, tmp_path, capsys) -> None:
    out = tmp_path / "handles.ply"
    assert cli(["handles", str(tiny_run), "--shape", "0", "--out", str(out)]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert lines[0].startswith("8 handles") and len(lines) >= 9
    assert lines[4].strip().startswith("3:")
    cloud = trimesh.load(out)
    assert len(cloud.vertices) == 8


def test_edit_writes_mesh_before_and_trajectory(tiny_run, level, tmp_path, capsys) -> None:
    out = tmp_path / "edited.ply"
    moves = ["--move", "3:0.1,0.0,0.05", "--move", "1:-0.2,0.1,0.0"]
    rc = cli(
        ["edit", str(tiny_run), "--shape", "0", *moves, *mesh_out(out, 20, level), "--rounds", "3", "--step", "0.05"]
    )
    assert rc == 0, capsys.readouterr().err
    assert len(trimesh.load(out).vertices) > 0
    assert len(trimesh.load(tmp_path / "edited_before.ply").vertices) > 0
    record = json.loads((tmp_path / "edited_trajectory.json").read_text())
    assert 1 <= record["rounds"] <= 3 and len(record["trajectory"]) == record["rounds"] + 1
    assert set(record["trajectory"][0]["distance_to_target"]) == {"1", "3"}
    assert record["moves"] == {"3": [0.1, 0.0, 0.05], "1": [-0.2, 0.1, 0.0]} and record["refine_steps"] == 0
    # --refine: the edit starts from the latent fitted to the shape's samples.
    move = ["--move", "3:0.1,0.0,0.05"]
    rc = cli(
        ["edit", str(tiny_run), "--shape", "0", *move, *mesh_out(out, 20, level), "--rounds", "1", "--refine", "5"]
    )
    assert rc == 0, capsys.readouterr().err
    refined = json.loads((tmp_path / "edited_trajectory.json").read_text())
    assert refined["refine_steps"] == 5 and refined["handles_before"] != record["handles_before"]


def test_transfer_writes_mixed_and_swapped(tiny_run, level, tmp_path) -> None:
    out = tmp_path / "mixed.obj"
    assert cli(["transfer", str(tiny_run), "--handles-from", "0", "--style-from", "1", *mesh_out(out, 16, level)]) == 0
    assert out.is_file() and (tmp_path / "mixed_swapped.obj").is_file()


def test_variations_writes_n_meshes(tiny_run, level, tmp_path) -> None:
    out = tmp_path / "variations"
    assert cli(["variations", str(tiny_run), "--shape", "0", "-n", "3", *mesh_out(out, 16, level)]) == 0
    assert sorted(p.name for p in out.iterdir()) == [
        "variation_000.ply",
        "variation_001.ply",
        "variation_002.ply",
        "variations.json",
    ]
    assert len(json.loads((out / "variations.json").read_text())["latents"]) == 3


def test_segment_colours_vertices_per_part(tiny_run, level, tmp_path) -> None:
    out = tmp_path / "seg.ply"
    argv = ["segment", str(tiny_run), "--shape", "0", "--parts", "4", "--shifts", "8", *mesh_out(out, 20, level)]
    assert cli(argv) == 0
    mesh = trimesh.load(out)
    colours = np.unique(np.asarray(mesh.visual.vertex_colors)[:, :3], axis=0)
    assert len(mesh.vertices) > 0 and 1 <= len(colours) <= 4
    record = json.loads((tmp_path / "seg_labels.json").read_text())
    assert len(record["labels"]) == 256 and set(record["labels"]) == {0, 1, 2, 3}
    assert 0.0 <= record["score"]["accuracy"] <= 1.0
    assert len(trimesh.load(tmp_path / "seg_points.ply").vertices) == 256


BAD_INPUTS = [
    (["edit", "{run}", "--shape", "0", "--move", "99:0,0,0", "--out", "{out}/e.ply"], ["handle index 99", "0..7"]),
    (["edit", "{run}", "--shape", "0", "--move", "0:nan,0,0", "--out", "{out}/e.ply"], ["nan", "NaN"]),
    (["edit", "{run}", "--shape", "0", "--move", "0:0,inf,0", "--out", "{out}/e.ply"], ["inf", "infinite"]),
    (["edit", "{run}", "--shape", "0", "--move", "0:1.5,0,0", "--out", "{out}/e.ply"], ["1.5", "[-1.1, 1.1]^3"]),
    (
        ["edit", "{run}", "--shape", "0", "--move", "0:0.1,0.2", "--out", "{out}/e.ply"],
        ["malformed --move", "INDEX:X,Y,Z"],
    ),
    (["edit", "{run}", "--shape", "0", "--move", "x:0,0,0", "--out", "{out}/e.ply"], ["malformed --move", "'x'"]),
    (["edit", "{run}", "--shape", "6", "--move", "0:0,0,0", "--out", "{out}/e.ply"], ["shape index 6", "0..5"]),
    (["edit", "{run}", "--shape", "{out}/../broken.obj", "--move", "0:0,0,0", "--out", "{out}/e.ply"], ["broken.obj"]),
    (["edit", "{run}", "--shape", "{out}/../absent.obj", "--move", "0:0,0,0", "--out", "{out}/e.ply"], ["absent.obj"]),
    (["edit", "{empty}", "--shape", "0", "--move", "0:0,0,0", "--out", "{out}/e.ply"], ["autoencoder.ckpt"]),
    (["edit", "{run}", "--shape", "0", "--move", "0:0,0,0", "--out", "{out}/e.png"], ["e.png", ".ply"]),
    (["handles", "{run}", "--shape", "17", "--out", "{out}/h.ply"], ["shape index 17"]),
    (["handles", "{empty}", "--shape", "0", "--out", "{out}/h.ply"], ["autoencoder.ckpt"]),
    (["transfer", "{run}", "--handles-from", "0", "--style-from", "9", "--out", "{out}/m.ply"], ["shape index 9"]),
    (["variations", "{run}", "--shape", "{out}/../broken.obj", "-n", "2", "--out", "{out}/v"], ["broken.obj"]),
    (["segment", "{run}", "--shape", "-3", "--parts", "2", "--out", "{out}/s.ply"], ["shape index -3"]),
]


@pytest.mark.parametrize("argv,fragments", BAD_INPUTS, ids=[" ".join(a[:1] + a[2:6]) for a, _ in BAD_INPUTS])
def test_bad_input_one_error_line_exit_2_nothing_written(tiny_run, tmp_path, capsys, argv, fragments) -> None:
    out = tmp_path / "out"
    out.mkdir()
    (tmp_path / "broken.obj").write_text("v 0 0 0\nthis is no mesh\n")
    empty = tmp_path / "empty_run"
    empty.mkdir()
    argv = [a.format(run=tiny_run, out=out, empty=empty) for a in argv]
    rc = cli(argv)
    err = capsys.readouterr().err
    assert rc == 2
    error_lines = [line for line in err.splitlines() if "error:" in line]
    assert len(error_lines) == 1 and "Traceback" not in err, err
    for fragment in fragments:
        assert fragment in error_lines[0]
    assert list(out.iterdir()) == []


def test_local_parser_path_also_exits_2(tiny_run, tmp_path, capsys) -> None:
    """register() alone (without the lead's main) turns bad input into status 2 as well."""
    out = tmp_path / "e.ply"
    assert local_cli(["edit", str(tiny_run), "--shape", "0", "--move", "0:2,0,0", "--out", str(out)]) == 2
    assert "outside the allowed box" in capsys.readouterr().err and not out.exists()
