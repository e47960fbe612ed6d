"""Exports of the browser editor: the current mesh (PLY / OBJ at the final resolution) and latent (.npz),
written atomically into the run's ``editor/downloads`` folder. An upload's mesh is written in the uploaded
file's own axes and scale (its FileFrame), so it overlays the original in the user's tool.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from editing.shape_inputs import in_file_frame
from editing.uploads import safe_name
from geometry.io import atomic_export_mesh, atomic_save_npz

__all__ = ["ExportMethods"]


class ExportMethods:
    """The export operations of :class:`editing.editor_session.EditorSession` (its lock, state, settings,
    downloads folder, ``render_final`` and ``upload``)."""

    def _export_stem(self) -> str:
        return f"{safe_name(self.shape_name or 'shape')}-v{self.mesh_version}"

    def export_mesh(self, fmt: str = "ply") -> Path:
        """Write the current mesh at the final resolution to downloads/<shape>-v<version>-r<res>.<fmt>
        (fmt 'ply' or 'obj', atomic) -> the path. An upload's mesh is written in the uploaded file's axes
        and scale, so it overlays the original."""
        fmt = str(fmt).lower().lstrip(".")
        if fmt not in ("ply", "obj"):
            raise ValueError(f"mesh export format must be 'ply' or 'obj', got {fmt!r}")
        with self.lock:
            mesh = self.render_final()
            if self.upload is not None:
                mesh = in_file_frame(mesh, self.upload.frame)
            path = self.downloads_dir / f"{self._export_stem()}-r{self.settings.final_resolution}.{fmt}"
            path.parent.mkdir(parents=True, exist_ok=True)
            return Path(atomic_export_mesh(mesh, path))

    def export_latent(self) -> Path:
        """Write the current latent to downloads/<shape>-v<version>-latent.npz (atomic) -> the path.

        Keys: handles (k, 3), style (S,), original_handles (k, 3), original_style (S,), shape (str),
        step / max_rounds / min_progress / level (the settings used); for an upload also file_rotation
        (3, 3), file_scale, file_offset (3,): its FileFrame (model = (file @ rotation.T) * scale + offset)."""
        with self.lock:
            current = self._require()
            path = self.downloads_dir / f"{self._export_stem()}-latent.npz"
            path.parent.mkdir(parents=True, exist_ok=True)
            s = self.settings
            atomic_save_npz(
                path,
                handles=current.latent.handles.numpy().astype(np.float32),
                style=current.latent.style.numpy().astype(np.float32),
                original_handles=self.original.latent.handles.numpy().astype(np.float32),
                original_style=self.original.latent.style.numpy().astype(np.float32),
                shape=np.array(self.shape_name or ""),
                step=np.float32(s.step),
                max_rounds=np.int64(s.max_rounds),
                min_progress=np.float32(s.min_progress),
                level=np.float32(s.level),
                fit_steps=np.int64(s.fit_steps),
                mirror=np.bool_(s.mirror),
                **self._frame_arrays(),
            )
            return path

    def _frame_arrays(self) -> dict[str, np.ndarray]:
        if self.upload is None or self.upload.frame is None:
            return {}
        frame = self.upload.frame
        norm = frame.normalization
        return {"file_rotation": frame.rotation, "file_scale": np.float64(norm.scale), "file_offset": norm.offset}
