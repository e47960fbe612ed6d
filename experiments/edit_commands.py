"""The editing subcommands of `shape-edit`, all built on :class:`editing.api.ShapeEditor`.

    shape-edit handles    RUN --shape ID|INDEX|mesh.obj [--up-axis y] [--forward-axis z] [--out handles.ply]
    shape-edit edit       RUN --shape ... --move 3:0.1,0.0,0.05 [--move ...] --out edited.ply
    shape-edit transfer   RUN --handles-from A --style-from B --out mixed.ply
    shape-edit variations RUN --shape ... -n 20 --out DIR
    shape-edit segment    RUN --shape ... --parts 4 --out seg.ply

A mesh file is read in the axes --up-axis / --forward-axis name (default: as the run's collection was
prepared), its fit to the training collection is printed, with a warning when it lies outside what the
model learned, and every mesh written for it is in its own axes and scale (experiments/mesh_files.py).

Bad input (an index out of range, a NaN or out-of-box target, an unreadable mesh, a run folder without
checkpoints, a malformed --move) prints one error line naming the value and what is allowed, exits with
status 2 and writes nothing: every file is written atomically, and only after all computation succeeded.
"""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from editing.api import ShapeEditor, score_segmentation
from editing.editor_settings import PART_COLOURS
from experiments.mesh_files import add_axis_options, file_mesh, handles_text, report_fit, shape_argument
from experiments.mesh_files import resolve_shape as resolve_shape
from geometry.io import atomic_export_mesh, atomic_write_json

MESH_OUT_SUFFIXES = (".ply", ".obj", ".off", ".stl")


# ---------------------------------------------------------------------- parsing helpers
def parse_move(text: str) -> tuple[int, tuple[float, float, float]]:
    """'3:0.1,0.0,0.05' -> (3, (0.1, 0.0, 0.05)); ValueError naming the text and the expected form."""
    form = "expected INDEX:X,Y,Z, e.g. 3:0.1,0.0,0.05"
    if text.count(":") != 1:
        raise ValueError(f"malformed --move {text!r}: {form}")
    index_text, coords_text = text.split(":")
    try:
        index = int(index_text.strip())
    except ValueError:
        raise ValueError(f"malformed --move {text!r}: handle index {index_text!r} is not an integer; {form}") from None
    parts = coords_text.split(",")
    if len(parts) != 3:
        raise ValueError(f"malformed --move {text!r}: target needs 3 comma-separated numbers, got {len(parts)}; {form}")
    try:
        coords = tuple(float(p) for p in parts)
    except ValueError:
        raise ValueError(f"malformed --move {text!r}: target {coords_text!r} is not 3 numbers; {form}") from None
    return index, coords  # type: ignore[return-value]


def parse_moves(texts: list[str]) -> dict[int, tuple[float, float, float]]:
    moves: dict[int, tuple[float, float, float]] = {}
    for text in texts:
        index, coords = parse_move(text)
        if index in moves:
            raise ValueError(f"handle {index} is moved twice (--move {text!r}); give each handle at most one --move")
        moves[index] = coords
    return moves


def _mesh_out(path: str, flag: str = "--out") -> Path:
    out = Path(path)
    if out.suffix.lower() not in MESH_OUT_SUFFIXES:
        raise ValueError(f"{flag} {path!r}: unsupported mesh suffix; use one of {', '.join(MESH_OUT_SUFFIXES)}")
    return out


def _sibling(out: Path, tag: str, suffix: str | None = None) -> Path:
    """edited.ply + '_before' -> edited_before.ply (suffix replaced when given)."""
    return out.with_name(f"{out.stem}{tag}{suffix if suffix is not None else out.suffix}")


def _positive_int(name: str) -> Callable[[str], int]:
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name} must be an integer >= 1, got {text!r}") from None
        if value < 1:
            raise argparse.ArgumentTypeError(f"{name} must be an integer >= 1, got {value}")
        return value

    return parse


def _finite_float(name: str, positive: bool = False) -> Callable[[str], float]:
    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name} must be a number, got {text!r}") from None
        if not math.isfinite(value) or (positive and value <= 0):
            raise argparse.ArgumentTypeError(
                f"{name} must be a finite{' positive' if positive else ''} number, got {text!r}"
            )
        return value

    return parse


def _load_editor(args: argparse.Namespace) -> Any:
    return ShapeEditor.from_run(args.run, device=args.device)


def _mesh_or_error(editor: Any, latent: Any, args: argparse.Namespace, what: str) -> Any:
    mesh = editor.decode_mesh(latent, resolution=args.resolution, level=args.level)
    if len(mesh.vertices) == 0:
        print(
            f"shape-edit {args.command}: warning: the {what} never crosses level {args.level}; "
            "writing an empty mesh (try another --level)",
            file=sys.stderr,
        )
    return mesh


# ---------------------------------------------------------------------- commands
def cmd_handles(args: argparse.Namespace) -> int:
    import trimesh

    out = Path(args.out) if args.out else None
    if out is not None and out.suffix.lower() != ".ply":
        raise ValueError(f"--out {args.out!r}: handles are written as a PLY point set; use a .ply file")
    editor = _load_editor(args)
    shape = shape_argument(editor, args.shape, args)
    latent = editor.encode(shape)
    handles = latent.handles.numpy()
    frame = editor.frame(shape)
    where = "the model's normalised frame, z up: what --move takes" + ("; then the file's coordinates" if frame else "")
    print(f"{len(handles)} handles of {args.shape} (index: x y z, {where})")
    print(handles_text(handles, frame))
    report_fit(editor, shape, latent, args)
    if out is not None:
        atomic_export_mesh(file_mesh(editor, shape, trimesh.PointCloud(handles)), out)
        print(f"wrote {out}" + (" (in the file's axes and scale)" if frame else ""))
    return 0


def cmd_edit(args: argparse.Namespace) -> int:
    out = _mesh_out(args.out)
    moves = parse_moves(args.move)
    editor = _load_editor(args)
    shape = shape_argument(editor, args.shape, args)
    before = editor.refine(shape, steps=args.refine) if args.refine else editor.encode(shape)
    result = editor.edit(
        before,
        moves,
        step=args.step,
        max_rounds=args.rounds,
        min_progress=args.min_progress,
        fit_steps=args.fit_steps or 0,
        mirror=args.mirror,
    )
    mesh_before = _mesh_or_error(editor, before, args, "shape before the edit")
    mesh_after = _mesh_or_error(editor, result.latent, args, "edited shape")
    fit = report_fit(editor, shape, before, args, mesh=mesh_before)
    frame = editor.frame(shape)
    record = {
        "shape": args.shape,
        "moves": {str(i): list(t) for i, t in moves.items()},
        "step": args.step,
        "max_rounds": args.rounds,
        "min_progress": args.min_progress,
        "refine_steps": args.refine or 0,
        "fit_steps": args.fit_steps or 0,
        "mirror": bool(args.mirror),
        "rounds": result.rounds,
        "stopped_because": result.stopped_because,
        "handles_before": before.handles.tolist(),
        "handles_after": result.latent.handles.tolist(),
        "trajectory": result.trajectory,
        "resolution": args.resolution,
        "level": args.level,
    }
    if frame is not None:  # handles and moves above are in the model's frame; the meshes in the file's
        record.update(file_frame=frame.to_dict(), fit=fit)
    # All computation is done; only now touch the disk.
    atomic_export_mesh(file_mesh(editor, shape, mesh_before), _sibling(out, "_before"))
    atomic_write_json(_sibling(out, "_trajectory", ".json"), record)
    atomic_export_mesh(file_mesh(editor, shape, mesh_after), out)
    last = result.trajectory[-1]["distance_to_target"]
    dist = ", ".join(f"handle {i}: {d:.4f}" for i, d in last.items())
    print(f"{result.rounds} rounds, stopped because {result.stopped_because}; distance to target {dist}")
    axes = " (meshes in the file's axes and scale)" if frame is not None else ""
    print(f"wrote {out}, {_sibling(out, '_before')}, {_sibling(out, '_trajectory', '.json')}{axes}")
    return 0


def cmd_transfer(args: argparse.Namespace) -> int:
    out = _mesh_out(args.out)
    editor = _load_editor(args)
    a = shape_argument(editor, args.handles_from, args, axes_needed=False)
    b = shape_argument(editor, args.style_from, args, axes_needed=False)
    if (args.up_axis or args.forward_axis) and editor.frame(a) is None and editor.frame(b) is None:
        raise ValueError("--up-axis / --forward-axis apply to mesh files; neither shape is one")
    mixed, swapped = editor.transfer_style(a, b)
    mesh_mixed = _mesh_or_error(editor, mixed, args, "mixed shape")
    mesh_swapped = _mesh_or_error(editor, swapped, args, "swapped shape")
    for shape in (a, b):
        report_fit(editor, shape, None, args)
    # Each result keeps the handles (the layout) of one shape: it is written in that shape's file frame.
    atomic_export_mesh(file_mesh(editor, b, mesh_swapped), _sibling(out, "_swapped"))
    atomic_export_mesh(file_mesh(editor, a, mesh_mixed), out)
    print(f"wrote {out} (handles of {args.handles_from}, style of {args.style_from})")
    print(f"wrote {_sibling(out, '_swapped')} (handles of {args.style_from}, style of {args.handles_from})")
    return 0


def cmd_variations(args: argparse.Namespace) -> int:
    out_dir = Path(args.out)
    if out_dir.exists() and not out_dir.is_dir():
        raise ValueError(f"--out {args.out!r} exists and is not a folder; variations are written into a folder")
    editor = _load_editor(args)
    shape = shape_argument(editor, args.shape, args)
    latents = editor.variations(shape, args.n, rounds=args.rounds, step=args.step, seed=args.seed)
    meshes = [_mesh_or_error(editor, lat, args, f"variation {i}") for i, lat in enumerate(latents)]
    fit = report_fit(editor, shape, None, args)
    out_dir.mkdir(parents=True, exist_ok=True)
    for i, mesh in enumerate(meshes):
        atomic_export_mesh(file_mesh(editor, shape, mesh), out_dir / f"variation_{i:03d}.ply")
    record = {
        "shape": args.shape,
        "n": args.n,
        "rounds": args.rounds,
        "step": args.step,
        "seed": args.seed,
        "latents": [{"handles": lat.handles.tolist(), "style": lat.style.tolist()} for lat in latents],
    }
    if fit is not None:
        record.update(file_frame=editor.frame(shape).to_dict(), fit=fit)
    atomic_write_json(out_dir / "variations.json", record)
    print(f"wrote {len(meshes)} variations to {out_dir}")
    return 0


def cmd_segment(args: argparse.Namespace) -> int:
    import trimesh
    from scipy.spatial import cKDTree

    out = _mesh_out(args.out)
    editor = _load_editor(args)
    shape = shape_argument(editor, args.shape, args)
    latent = editor.encode(shape)
    points = editor.default_points(shape, args.seed)
    labels = editor.segment(latent, args.parts, points=points, n_shifts=args.shifts, seed=args.seed)
    mesh = _mesh_or_error(editor, latent, args, "shape")
    colours = np.concatenate([PART_COLOURS, np.full((len(PART_COLOURS), 1), 255, np.uint8)], axis=1)
    if len(mesh.vertices):
        # Each mesh vertex takes the label of its nearest segmented point.
        _, nearest = cKDTree(points).query(np.asarray(mesh.vertices))
        mesh.visual.vertex_colors = colours[labels[nearest] % len(colours)]
    cloud = trimesh.PointCloud(points, colors=colours[labels % len(colours)])
    record: dict[str, Any] = {"shape": args.shape, "parts": args.parts, "labels": labels.tolist()}
    truth = None
    if isinstance(shape, int) or editor.inputs.is_collection_id(shape):
        data = editor.collection.load(editor.inputs.collection_id(shape))
        if "surface_labels" in data and np.any(np.asarray(data["surface_labels"]) >= 0):
            truth = np.asarray(data["surface_labels"]).astype(np.int64)
    if truth is not None and len(truth) == len(labels) and truth.max() < args.parts:
        record["score"] = score_segmentation(labels, truth, args.parts)
    fit = report_fit(editor, shape, latent, args, mesh=mesh)
    if fit is not None:
        record.update(file_frame=editor.frame(shape).to_dict(), fit=fit)
    atomic_export_mesh(file_mesh(editor, shape, cloud), _sibling(out, "_points"))
    atomic_write_json(_sibling(out, "_labels", ".json"), record)
    atomic_export_mesh(file_mesh(editor, shape, mesh), out)
    counts = np.bincount(labels, minlength=args.parts).tolist()
    print(f"segmented {len(labels)} points into {args.parts} parts (points per part: {counts})")
    if "score" in record:
        print(
            f"against the part labels: accuracy {record['score']['accuracy']:.3f}, mean IoU {record['score']['mean_iou']:.3f}"
        )
    print(f"wrote {out}, {_sibling(out, '_points')}, {_sibling(out, '_labels', '.json')}")
    return 0


# ---------------------------------------------------------------------- registration
def _guarded(command: Callable[[argparse.Namespace], int]) -> Callable[[argparse.Namespace], int]:
    """Turn bad input into one stderr line and exit status 2 (also when called without cli.main)."""

    def run(args: argparse.Namespace) -> int:
        try:
            return int(command(args) or 0)
        except (ValueError, FileNotFoundError) as exc:
            print(f"shape-edit {getattr(args, 'command', command.__name__)}: error: {exc}", file=sys.stderr)
            return 2

    run.__name__ = command.__name__
    run.__doc__ = command.__doc__
    return run


def _common(p: argparse.ArgumentParser, mesh_defaults: bool = True, shape: bool = True) -> None:
    """The options every subcommand takes: the run, the device, the meshing (mesh_defaults) and, with shape,
    the one shape it works on (--shape and the axes a mesh file is read in)."""
    p.add_argument("run", help="run folder (made by `shape-edit train`)")
    p.add_argument(
        "--device",
        default="auto",
        help="torch device: auto (default: CUDA when available, else cpu), cpu, cuda, cuda:N or mps",
    )
    if mesh_defaults:
        p.add_argument(
            "--resolution", type=_positive_int("--resolution"), default=128, help="marching-cubes grid points per axis"
        )
        p.add_argument("--level", type=_finite_float("--level"), default=0.0, help="iso level (paper: 0 to 0.05)")
    if shape:
        p.add_argument("--shape", required=True, help="collection shape id, index, or mesh file")
        add_axis_options(p)


def _step_option(p: argparse.ArgumentParser) -> None:
    """--step: the gradual projection's largest handle move per round (edit and variations)."""
    p.add_argument(
        "--step", type=_finite_float("--step", positive=True), default=0.075, help="max handle move per round"
    )


def _fit_steps_option(p: argparse.ArgumentParser, flag: str, text: str) -> None:
    """An optional count of decoder-fit steps (STEPS >= 1; unset: no fit), stored under the flag's name."""
    p.add_argument(flag, type=_positive_int(flag), default=None, metavar="STEPS", help=text)


def register(subparsers: Any) -> None:
    """Add handles/edit/transfer/variations/segment to the `shape-edit` subparsers; each sets ``func``."""
    p = subparsers.add_parser("handles", help="print a shape's handles and write them as a PLY point set")
    _common(p, mesh_defaults=False)
    p.add_argument("--out", default=None, help="PLY point set of the handles (a mesh file's: in its axes and scale)")
    p.set_defaults(func=_guarded(cmd_handles), command="handles")

    p = subparsers.add_parser("edit", help="move handles with the paper's gradual projection")
    _common(p)
    p.add_argument(
        "--move",
        action="append",
        required=True,
        metavar="INDEX:X,Y,Z",
        help="move handle INDEX toward (X,Y,Z) in [-1.1,1.1]^3, the model's frame (as `handles` prints); repeatable",
    )
    p.add_argument(
        "--out",
        required=True,
        help="edited mesh (.ply/.obj/.off/.stl); also writes <stem>_before and <stem>_trajectory.json",
    )
    _step_option(p)
    p.add_argument("--rounds", type=_positive_int("--rounds"), default=10, help="max projection rounds")
    p.add_argument(
        "--min-progress",
        type=_finite_float("--min-progress"),
        default=0.03,
        dest="min_progress",
        help="stop when a round brings the handle less than this closer",
    )
    _fit_steps_option(
        p,
        "--refine",
        "start from the encoding fitted to the shape's SDF samples for STEPS steps (ShapeEditor.refine)",
    )
    _fit_steps_option(
        p,
        "--fit-steps",
        "an option beyond the paper's projection: fit each round's re-encoded handles through the "
        "decoder for STEPS steps, so the edit keeps what the decoder draws",
    )
    p.add_argument(
        "--mirror",
        action="store_true",
        help="symmetric editing (beyond the paper): make each round's handles mirror symmetric about x",
    )
    p.set_defaults(func=_guarded(cmd_edit), command="edit")

    p = subparsers.add_parser("transfer", help="combine one shape's handles with another's style")
    _common(p, shape=False)
    p.add_argument("--handles-from", required=True, dest="handles_from", help="shape giving the handles")
    p.add_argument("--style-from", required=True, dest="style_from", help="shape giving the style")
    add_axis_options(p)
    p.add_argument("--out", required=True, help="mixed mesh; also writes <stem>_swapped (the other pairing)")
    p.set_defaults(func=_guarded(cmd_transfer), command="transfer")

    p = subparsers.add_parser("variations", help="generate plausible variations of a shape")
    _common(p)
    p.add_argument("-n", type=_positive_int("-n"), default=20, help="number of variations")
    p.add_argument("--rounds", type=_positive_int("--rounds"), default=4, help="projection rounds per variation")
    _step_option(p)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", required=True, help="folder for variation_NNN.ply and variations.json")
    p.set_defaults(func=_guarded(cmd_variations), command="variations")

    p = subparsers.add_parser("segment", help="unsupervised part segmentation from handle perturbations")
    _common(p)
    p.add_argument("--parts", type=_positive_int("--parts"), required=True, help="number of parts")
    p.add_argument(
        "--shifts", type=_positive_int("--shifts"), default=1024, help="random shifts per handle (paper: 1024)"
    )
    p.add_argument("--seed", type=int, default=0)
    p.add_argument(
        "--out", required=True, help="mesh with vertex colours per part; also <stem>_points.ply, <stem>_labels.json"
    )
    p.set_defaults(func=_guarded(cmd_segment), command="segment")
