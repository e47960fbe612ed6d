"""What the browser editor draws in its 3D scene: the shape's mesh (decimated for the page), one
translation gizmo per handle, the targets of an edit in progress and the propagation of the last one.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import trimesh
from scipy.spatial import cKDTree

from editing.api import BOX_BOUND
from geometry.meshlab import decimate_mesh

__all__ = ["DEFAULT_MAX_FACES", "SceneDrawing", "box_tuple", "display_mesh"]

#: Colours (RGB) of the plain mesh, of handle dots and of staged (not yet applied) handles.
MESH_COLOUR = (170, 190, 215)
HANDLE_COLOUR = (240, 90, 60)
STAGED_COLOUR = (250, 200, 40)


def box_tuple(xyz: Any) -> tuple[float, float, float]:
    """A position as a 3-tuple clipped into the target box (encoded handles may lie just outside it)."""
    x, y, z = np.clip(np.asarray(xyz, dtype=np.float64), -BOX_BOUND, BOX_BOUND).tolist()
    return (x, y, z)


#: Faces drawn in the page at most (exports keep every face).
DEFAULT_MAX_FACES = 50_000


def display_mesh(
    mesh: trimesh.Trimesh, colours: np.ndarray | None, max_faces: int
) -> tuple[trimesh.Trimesh, np.ndarray | None]:
    """The mesh the page draws: `mesh` decimated to at most `max_faces` faces (MeshLab quadric edge
    collapse, boundaries kept; 0: every face) and its (V', 3) uint8 part colours, each new vertex taking
    the colour of the nearest original vertex (so part colours stay discrete, never blended)."""
    if max_faces <= 0 or len(mesh.faces) <= max_faces:
        return mesh, colours
    small = decimate_mesh(trimesh.Trimesh(mesh.vertices, mesh.faces, process=False), int(max_faces))
    if colours is None or len(small.vertices) == 0:
        return small, None
    _, nearest = cKDTree(np.asarray(mesh.vertices)).query(np.asarray(small.vertices))
    return small, np.asarray(colours)[nearest]


class SceneDrawing:
    """The drawing methods of :class:`editing.editor.EditorApp` (its viser server, gizmo and marker handles,
    ``max_faces`` and ``_on_gizmo``)."""

    def _draw_mesh(self, mesh: Any, colours: np.ndarray | None = None) -> None:
        scene = self.server.scene
        if len(mesh.vertices) == 0:
            if self._mesh_handle is not None:
                self._mesh_handle.remove()
                self._mesh_handle = None
            return
        mesh, colours = display_mesh(mesh, colours, self.max_faces)
        self.shown_faces = int(len(mesh.faces))
        if colours is None:
            self._mesh_handle = scene.add_mesh_simple(
                "/shape",
                np.asarray(mesh.vertices, np.float32),
                np.asarray(mesh.faces, np.uint32),
                color=MESH_COLOUR,
                flat_shading=False,
                side="double",
            )
        else:
            coloured = trimesh.Trimesh(mesh.vertices, mesh.faces, process=False)
            coloured.visual.vertex_colors = np.concatenate([colours, np.full((len(colours), 1), 255, np.uint8)], axis=1)
            self._mesh_handle = scene.add_mesh_trimesh("/shape", coloured)

    def _draw_handles(self, handles: np.ndarray, staged: dict[int, tuple[float, float, float]]) -> None:
        scene = self.server.scene
        k = len(handles)
        while len(self._gizmos) < k:
            i = len(self._gizmos)
            g = scene.add_transform_controls(
                f"/handles/{i}",
                scale=0.18,
                line_width=2.0,
                disable_rotations=True,
                depth_test=False,
                translation_limits=((-BOX_BOUND, BOX_BOUND),) * 3,
                position=tuple(handles[i]),
            )
            g.on_update(lambda event, i=i: self._on_gizmo(i, event))
            self._dots.append(scene.add_icosphere(f"/handles/{i}/dot", radius=0.025, color=HANDLE_COLOUR))
            scene.add_label(f"/handles/{i}/label", str(i), position=(0.03, 0.03, 0.03))
            self._gizmos.append(g)
        for i, g in enumerate(self._gizmos):
            pos = staged.get(i, tuple(float(v) for v in handles[i]))
            g.position = tuple(float(v) for v in pos)
            self._dots[i].color = STAGED_COLOUR if i in staged else HANDLE_COLOUR

    def _draw_targets(self, targets: dict[int, tuple[float, float, float]]) -> None:
        """Small markers at the targets of the edit in progress (none when targets is empty)."""
        for handle in self._target_markers:
            handle.remove()
        self._target_markers = [
            self.server.scene.add_icosphere(
                f"/targets/{i}", radius=0.02, color=STAGED_COLOUR, position=tuple(t), opacity=0.8
            )
            for i, t in sorted(targets.items())
        ]

    def _draw_propagation(self, before: np.ndarray | None, after: np.ndarray) -> None:
        """Segments from each handle's previous position to its new one (how an edit propagated)."""
        if self._propagation is not None:
            self._propagation.remove()
            self._propagation = None
        if before is None or before.shape != after.shape or np.allclose(before, after, atol=1e-6):
            return
        segs = np.stack([before, after], axis=1).astype(np.float32)
        self._propagation = self.server.scene.add_line_segments(
            "/propagation", segs, colors=(40, 60, 220), thickness=0.012
        )
