"""Axis conventions: the rotation that takes a file's up (and forward) axis to the project's frame.

The project's frame is z up. A mesh file may be y-up (ShapeNet, glTF, most CAD exports), x-up or upside
down; its up axis is one of ``AXES`` ("x", "y", "z", "-x", "-y", "-z"). Where a collection has a forward
direction (procedural airplanes and cars point their nose toward +y, chairs face -y), a file's forward
axis can be mapped onto it too, which fixes the rotation about the vertical as well; the 6 up axes times
the 4 forward axes perpendicular to each are the 24 axis-aligned rotations.

Every rotation here is proper (determinant +1): faces keep their orientation, volumes their sign.
Points are rows: ``rotated = points @ R.T``.
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "AXES",
    "axis_vector",
    "up_rotation",
    "rotate_points",
    "orientations",
    "orientation_label",
    "simplest_orientation",
]

#: The axis names a file's up or forward axis may have.
AXES = ("x", "y", "z", "-x", "-y", "-z")

# Without a forward axis, the rotation of each up axis: y-up is (x, y, z) -> (x, -z, y), a +90 degree
# rotation about x (ShapeNet's convention as collections have always converted it); x-up is
# (x, y, z) -> (-z, y, x); the negative axes turn the other way round the same rotation axis; -z is a half
# turn about x.
_CANONICAL = {
    "z": ((1, 0, 0), (0, 1, 0), (0, 0, 1)),
    "y": ((1, 0, 0), (0, 0, -1), (0, 1, 0)),
    "x": ((0, 0, -1), (0, 1, 0), (1, 0, 0)),
    "-z": ((1, 0, 0), (0, -1, 0), (0, 0, -1)),
    "-y": ((1, 0, 0), (0, 0, 1), (0, -1, 0)),
    "-x": ((0, 0, 1), (0, 1, 0), (-1, 0, 0)),
}


def _check_axis(name: str, what: str) -> str:
    if name not in AXES:
        raise ValueError(f"{what} must be one of {', '.join(AXES)}, got {name!r}")
    return name


def axis_vector(name: str) -> np.ndarray:
    """The unit vector (3,) of an axis name ("x", ..., "-z")."""
    _check_axis(name, "axis")
    vector = np.zeros(3)
    vector["xyz".index(name[-1])] = -1.0 if name.startswith("-") else 1.0
    return vector


def up_rotation(up: str, forward: str | None = None, target_forward: str | None = None) -> np.ndarray:
    """The proper rotation R (3, 3) taking a file whose up axis is `up` to the z-up frame: R @ up = +z.

    forward / target_forward: with both, R also takes the file's `forward` axis (perpendicular to `up`)
    onto the frame's horizontal `target_forward` axis (e.g. "y" for airplanes), which fixes the rotation
    completely. Without `forward`, each up axis has one fixed rotation (y-up: (x, y, z) -> (x, -z, y),
    as collections convert ShapeNet). Raises ValueError naming a bad axis, a forward axis that is not
    perpendicular to up, or a forward axis without a target.
    """
    _check_axis(up, "up axis")
    if forward is None:
        return np.array(_CANONICAL[up], dtype=np.float64)
    _check_axis(forward, "forward axis")
    if target_forward is None:
        raise ValueError(f"forward axis {forward!r} given, but this collection defines no forward direction")
    _check_axis(target_forward, "target forward axis")
    u, f = axis_vector(up), axis_vector(forward)
    if abs(float(u @ f)) > 0.5:
        raise ValueError(f"forward axis {forward!r} must be perpendicular to the up axis {up!r}")
    t = axis_vector(target_forward)
    if abs(t[2]) > 0.5:
        raise ValueError(f"target forward axis must be horizontal (x or y), got {target_forward!r}")
    source = np.stack([u, f, np.cross(u, f)], axis=1)  # columns: the file's frame
    target = np.stack([np.array([0.0, 0.0, 1.0]), t, np.cross([0.0, 0.0, 1.0], t)], axis=1)
    return target @ source.T


def rotate_points(points: np.ndarray, rotation: np.ndarray) -> np.ndarray:
    """points (N, 3) rotated by R (3, 3): ``points @ R.T`` (N, 3), in the input's float dtype."""
    array = np.asarray(points)
    if array.ndim != 2 or array.shape[1] != 3:
        raise ValueError(f"points must have shape (N, 3), got {array.shape}")
    r = np.asarray(rotation, dtype=np.float64)
    if r.shape != (3, 3):
        raise ValueError(f"rotation must have shape (3, 3), got {r.shape}")
    dtype = array.dtype if np.issubdtype(array.dtype, np.floating) else np.dtype(np.float64)
    return (array.astype(np.float64) @ r.T).astype(dtype)


def orientations(target_forward: str | None = None) -> list[tuple[str, str | None]]:
    """The (up, forward) choices to try on a file of unknown orientation: the 6 up axes with their fixed
    rotations when the frame has no forward direction (the rotation about the vertical cannot be asked
    for then), else the 24 rotations (each up axis with its 4 perpendicular forward axes)."""
    if target_forward is None:
        return [(up, None) for up in AXES]
    out = []
    for up in AXES:
        for forward in AXES:
            if abs(float(axis_vector(up) @ axis_vector(forward))) < 0.5:
                out.append((up, forward))
    return out


def simplest_orientation(up: str, forward: str | None, target_forward: str | None) -> tuple[str, str | None]:
    """(up, forward) with the forward axis dropped when the up axis alone gives the same rotation (e.g. a
    y-up file whose front is -z, for a frame whose forward is +y: "--up-axis y" says it all)."""
    if forward is not None and np.array_equal(up_rotation(up, forward, target_forward), up_rotation(up)):
        return up, None
    return up, forward


def orientation_label(up: str, forward: str | None = None) -> str:
    """The command-line options of an orientation: "--up-axis y" or "--up-axis y --forward-axis -z"."""
    return f"--up-axis {up}" + (f" --forward-axis {forward}" if forward is not None else "")
