"""The editing commands' side of a user's mesh file: its axis options, the word on how far it lies from
the training collection, and the way back into the file's own axes and scale.

- ``--up-axis`` / ``--forward-axis`` (``geometry.axes.AXES``) name the file's axes; without them a file is
  read the way the run's collection was prepared (``data.up_axis``; a ShapeNet folder's y-up). The forward
  axis exists where the collection has a front (procedural airplanes' and cars' +y, chairs' -y).
- every encoding of a file prints its fit to the training collection (`editing.familiarity`) on stdout,
  and the warning with its likely cause and fix on stderr when it lies outside what the model learned.
- every mesh and point set written for a file goes through its `FileFrame` back into the file's axes and
  scale, so it overlays the original in the user's tool; handles printed to the console are given in the
  model's frame (what ``--move`` takes) and in the file's.
"""

from __future__ import annotations

import argparse
import sys
from typing import Any

import numpy as np

from editing.collection_stats import collection_stats
from editing.shape_inputs import in_file_frame
from geometry.axes import AXES

__all__ = ["add_axis_options", "resolve_shape", "shape_argument", "report_fit", "file_mesh", "handles_text"]


def add_axis_options(p: argparse.ArgumentParser) -> None:
    """Add --up-axis and --forward-axis to a command that takes mesh files."""
    p.add_argument(
        "--up-axis",
        choices=AXES,
        default=None,
        dest="up_axis",
        help="up axis of a mesh file (default: the run's collection's, z for procedural ones; ShapeNet and most "
        "CAD exports are y; a negative one as --up-axis=-y)",
    )
    p.add_argument(
        "--forward-axis",
        choices=AXES,
        default=None,
        dest="forward_axis",
        help="the file's axis its front points along (airplanes: the nose), turned onto the collection's "
        "forward direction; only where the collection has one",
    )


def resolve_shape(editor: Any, text: str) -> str | int:
    """A --shape value: a collection shape id, else an integer index, else a mesh file path."""
    coll = editor.collection
    if coll is not None and text in set(coll.shape_ids):
        return text
    stripped = text.strip()
    if stripped.lstrip("-").isdigit():
        return int(stripped)
    return text


def shape_argument(editor: Any, text: str, args: argparse.Namespace, axes_needed: bool = True) -> Any:
    """The shape a command-line value names; a mesh file becomes a MeshFile with the command's axis options
    (checked here, before any work). axes_needed: axis options given for a value that is no mesh file
    are an error (commands with several shape values check that at least one is a file)."""
    shape = resolve_shape(editor, text)
    up, forward = getattr(args, "up_axis", None), getattr(args, "forward_axis", None)
    if isinstance(shape, str) and editor.inputs.mesh_file(shape) is not None:
        return editor.mesh_file(shape, up, forward)
    if axes_needed and (up is not None or forward is not None):
        raise ValueError(f"--up-axis / --forward-axis apply to mesh files; {text!r} is a collection shape")
    return shape


def report_fit(editor: Any, shape: Any, latent: Any, args: argparse.Namespace, mesh: Any = None) -> dict | None:
    """For a mesh file: its fit report (the summary on stdout, the warning on stderr) as a plain dict;
    None for a collection shape. mesh: the latent's mesh as the command made it (at --resolution / --level),
    reused when that is how the report measures reconstructions."""
    if editor.inputs.mesh_file(shape) is None:
        return None
    stats = collection_stats(editor)
    reuse = getattr(args, "resolution", None) == stats.resolution and getattr(args, "level", None) == stats.level
    report = editor.fit_report(shape, latent=latent, mesh=mesh if reuse else None)
    print(report.summary())
    if report.warn:
        print(f"shape-edit {args.command}: warning: {report.warning()}", file=sys.stderr)
    return report.to_dict()


def file_mesh(editor: Any, shape: Any, mesh: Any) -> Any:
    """A model-frame mesh or point cloud moved into the axes and scale of the mesh file `shape` (unchanged
    for a collection shape)."""
    return in_file_frame(mesh, editor.frame(shape))


def handles_text(handles: Any, frame: Any = None) -> str:
    """One line per handle: index, the model's frame and, with a file's frame, the file's coordinates."""
    model = np.asarray(handles, dtype=np.float64)
    file = None if frame is None else frame.to_file(model)
    lines = []
    for i, (x, y, z) in enumerate(model.tolist()):
        line = f"{i:3d}: {x: .4f} {y: .4f} {z: .4f}"
        if file is not None:
            fx, fy, fz = file[i].tolist()
            line += f"   file: {fx: .6g} {fy: .6g} {fz: .6g}"
        lines.append(line)
    return "\n".join(lines)
