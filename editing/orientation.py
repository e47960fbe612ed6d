"""Guess a mesh file's orientation: encode it in every axis choice and see which reconstruction fits best.

A file carries no word on its axes (OBJ, PLY, STL, OFF), so each choice of ``geometry.axes.orientations``
is tried: the 6 up axes, or the 24 rotations where the collection has a forward direction (the rotation
about the vertical can then be asked for with ``--forward-axis``). Every choice is normalised like the
collection, its signed distance taken at the encoder's fixed positions (one winding-number query for all
of them, on the file's own mesh), encoded in one batch and decoded back. A choice's error is how far its
decoded SDF is from the input's: the mean |decoded SDF| at the input's surface points (the surface the
reconstruction misses) plus the mean difference of the two SDFs at the encoder positions, both truncated
at ``TRUNCATION`` (far from the surface the decoder is not trained to be exact). A suggestion only: the
caller prints it, nothing is applied.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from datamodules.mesh_folder import load_mesh
from geometry.axes import orientation_label, orientations, simplest_orientation, up_rotation
from geometry.mesh_sdf import MeshSignedDistance
from geometry.normalize import FileFrame, normalize_vertices
from geometry.sampling import sample_mesh_surface

__all__ = ["OrientationFit", "guess_orientation", "TRUNCATION"]

#: SDF values are clamped to [-TRUNCATION, TRUNCATION] before they are compared (normalised units).
TRUNCATION = 0.1
#: Input surface points each choice's reconstruction is read at.
SURFACE_POINTS = 1024


@dataclass
class OrientationFit:
    """One axis choice: up / forward (None: the up axis's fixed rotation; the forward axis is left out when
    the up axis alone gives the same rotation), its rotation (3, 3), its error (see the module docstring;
    lower fits better) and, where measured (`editing.familiarity.fit_report` measures the best one), its
    reconstruction Chamfer x100, its handle distance to the training collection and whether both are
    inside the collection's (``inside``)."""

    up: str
    forward: str | None
    rotation: np.ndarray
    error: float
    chamfer_x100: float | None = None
    handle_distance: float | None = None
    inside: bool | None = None

    @property
    def label(self) -> str:
        """The command-line options that choose it, e.g. "--up-axis y --forward-axis z"."""
        return orientation_label(self.up, self.forward)

    def to_dict(self) -> dict:
        return {
            "up_axis": self.up,
            "forward_axis": self.forward,
            "error": self.error,
            "chamfer_x100": self.chamfer_x100,
            "handle_distance": self.handle_distance,
            "inside": self.inside,
        }


def guess_orientation(editor: Any, path: Any) -> list[OrientationFit]:
    """Every axis choice of the mesh file at `path` with its error, best first (see the module docstring).

    editor: a ShapeEditor (its fixed encoder positions, ground plane and collection's forward direction).
    Raises the file's FileNotFoundError / ValueError as reading it for an encoding would.
    """
    raw = load_mesh(path)  # the file's own axes
    vertices, faces = np.asarray(raw.vertices, dtype=np.float64), np.asarray(raw.faces)
    target = editor.inputs.forward
    positions = np.asarray(editor.encode_positions, dtype=np.float64)  # (n, 3)
    surface, _, _ = sample_mesh_surface(raw, SURFACE_POINTS, seed=0)  # (m, 3), file frame
    choices = [simplest_orientation(up, forward, target) for up, forward in orientations(target)]
    frames = []
    for up, forward in choices:
        rotation = up_rotation(up, forward, target)
        _, norm = normalize_vertices(vertices @ rotation.T, ground_z=editor.ground_z)
        frames.append(FileFrame(rotation, norm))
    # The SDF of a choice at model-frame positions is the file's SDF at their file-frame preimages, scaled.
    queries = np.concatenate([frame.to_file(positions) for frame in frames])  # (C * n, 3)
    sdf_file = MeshSignedDistance(vertices, faces)(queries).reshape(len(frames), -1)
    true_sdf = sdf_file * np.array([frame.normalization.scale for frame in frames])[:, None]  # (C, n)
    with editor._inference_mode():
        handles, style = editor._encode_sdf(torch.from_numpy(true_sdf.astype(np.float32)).to(editor.device))
        decoded = editor._decode_batch(handles, style, editor._positions_t()).cpu().numpy()  # (C, n)
        on_surface = np.stack(
            [
                editor._decode_batch(handles[i : i + 1], style[i : i + 1], frame.to_model(surface))[0].cpu().numpy()
                for i, frame in enumerate(frames)
            ]
        )  # (C, m)
    t = TRUNCATION
    field = np.abs(np.clip(decoded, -t, t) - np.clip(true_sdf, -t, t)).mean(axis=1)
    missed = np.minimum(np.abs(on_surface), t).mean(axis=1)
    fits = [
        OrientationFit(up, forward, frame.rotation, float(e))
        for (up, forward), frame, e in zip(choices, frames, field + missed)
    ]
    return sorted(fits, key=lambda fit: fit.error)
