"""State and logic of the interactive editor, independent of any GUI (the viser layer is editing/editor.py).

:class:`EditorSession` holds the current latent, its preview mesh, undo/redo stacks and the settings, and
does every operation through :class:`editing.api.ShapeEditor` (no editing or meshing of its own). Every
value that comes from a page (indices, targets, resolutions, counts, uploads) is validated here, so the
GUI layer can pass raw widget values through. All public methods take the session lock: the GUI runs them
on one worker thread, tests call them directly. The settings live in editing/editor_settings.py, the
checks, axes and encoding of uploads in editing/uploads.py, the exports in editing/editor_exports.py.
"""

from __future__ import annotations

import hashlib
import threading
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from editing.api import EditResult, Latent, ShapeEditor
from editing.editor_exports import ExportMethods
from editing.editor_settings import PART_COLOURS, SETTING_BOUNDS, EditorSettings, check_setting, finite_number
from editing.projection import validate_moves
from editing.uploads import (
    MAX_UPLOAD_FACES,
    MAX_UPLOAD_VERTICES,
    UPLOAD_SUFFIXES,
    Upload,
    UploadMethods,
    parse_upload,
    safe_name,
)

__all__ = [
    "MAX_UPLOAD_FACES",
    "MAX_UPLOAD_VERTICES",
    "PART_COLOURS",
    "SETTING_BOUNDS",
    "UPLOAD_SUFFIXES",
    "EditorSession",
    "EditorSettings",
    "EditorState",
    "check_setting",
    "parse_upload",
    "safe_name",
]

#: Stride of the coarsest marching-cubes level of preview meshes: the extractor's default keeps 24
#: coarse cells per axis, which below resolution 49 means a dense grid; stride 4 halves the decoder
#: evaluations of a 49^3 preview (the one-cell dilation still keeps thin parts).
PREVIEW_COARSE_STRIDE = 4
#: Undo history length (each entry holds a latent and its preview mesh).
MAX_HISTORY = 100


# ---------------------------------------------------------------------- session
@dataclass
class EditorState:
    """One point in the edit history: latent, its preview mesh and optional part labels (V,)."""

    latent: Latent
    mesh: Any
    description: str
    labels: np.ndarray | None = None


@dataclass
class Timings:
    """Seconds of the last operation's parts (edit = projection rounds, mesh = marching cubes)."""

    edit: float = 0.0
    mesh: float = 0.0
    other: float = 0.0

    @property
    def total(self) -> float:
        return self.edit + self.mesh + self.other


class EditorSession(UploadMethods, ExportMethods):
    """The editor's state and operations on one ShapeEditor.

    editor: the editing API (its collection supplies the shape ids).
    run_dir: the run folder; exports go to ``run_dir/editor/downloads``.
    settings: initial settings (validated).
    max_upload_mb: upload size limit in MiB.

    State: ``shape_name`` (a collection id or ``"upload:<name>"``), ``state`` (current EditorState),
    ``mesh_version`` (increments on every change of the displayed mesh), undo/redo stacks, ``upload`` (the
    current upload with its axes, frame and fit report; None while a collection shape is shown).
    """

    def __init__(
        self,
        editor: ShapeEditor,
        run_dir: str | Path,
        settings: EditorSettings | None = None,
        max_upload_mb: float = 20.0,
    ) -> None:
        if editor.collection is None:
            raise ValueError("the editor needs a ShapeEditor with a collection (load it with ShapeEditor.from_run)")
        max_upload_mb = finite_number("max_upload_mb", max_upload_mb)
        if max_upload_mb <= 0:
            raise ValueError(f"max_upload_mb must be > 0, got {max_upload_mb}")
        self.editor = editor
        self.run_dir = Path(run_dir)
        self.downloads_dir = self.run_dir / "editor" / "downloads"
        self.settings = (settings or EditorSettings()).validated()
        self.max_upload_bytes = int(max_upload_mb * 2**20)
        self.shape_ids: list[str] = [str(s) for s in editor.collection.shape_ids]
        if not self.shape_ids:
            raise ValueError(f"the run's collection {getattr(editor.collection, 'root', '')} has no shapes")
        self.n_handles = int(editor.n_handles)
        self.shape_name: str | None = None
        self.state: EditorState | None = None
        self.original: EditorState | None = None
        self.undo_stack: list[EditorState] = []
        self.redo_stack: list[EditorState] = []
        self.mesh_version = 0
        self.timings = Timings()
        self.last_edit: EditResult | None = None
        self.previous_handles: np.ndarray | None = None
        self.upload: Upload | None = None
        self.lock = threading.RLock()

    @classmethod
    def from_run(
        cls,
        run_dir: str | Path,
        settings: EditorSettings | None = None,
        max_upload_mb: float = 20.0,
        **editor_kwargs: Any,
    ) -> EditorSession:
        """Load the run's ShapeEditor (FileNotFoundError naming a missing checkpoint) and make a session."""
        return cls(
            ShapeEditor.from_run(run_dir, **editor_kwargs), run_dir, settings=settings, max_upload_mb=max_upload_mb
        )

    # ------------------------------------------------------------------ read-only views
    @property
    def latent(self) -> Latent | None:
        return None if self.state is None else self.state.latent

    @property
    def mesh(self) -> Any:
        return None if self.state is None else self.state.mesh

    @property
    def handles(self) -> np.ndarray:
        """(k, 3) float32 current handle positions; ValueError before a shape is selected."""
        return self._require().latent.handles.numpy().astype(np.float32)

    @property
    def labels(self) -> np.ndarray | None:
        """(V,) part labels of the preview mesh's vertices, or None when not segmented."""
        return None if self.state is None else self.state.labels

    @property
    def vertex_colours(self) -> np.ndarray | None:
        """(V, 3) uint8 part colours of the preview mesh, or None when not segmented."""
        labels = self.labels
        return None if labels is None else PART_COLOURS[labels % len(PART_COLOURS)]

    @property
    def mesh_hash(self) -> str:
        """sha1 of the preview mesh's vertex and face bytes ('' before a shape is selected)."""
        if self.state is None:
            return ""
        h = hashlib.sha1(np.ascontiguousarray(self.state.mesh.vertices, dtype=np.float32).tobytes())
        h.update(np.ascontiguousarray(self.state.mesh.faces, dtype=np.int64).tobytes())
        return h.hexdigest()

    @property
    def can_undo(self) -> bool:
        return bool(self.undo_stack)

    @property
    def can_redo(self) -> bool:
        return bool(self.redo_stack)

    def mesh_is_empty(self) -> bool:
        return self.state is None or len(self.state.mesh.vertices) == 0

    def empty_mesh_hint(self) -> str:
        """Why the mesh is empty: the decoded SDF range at the encoder positions vs the level."""
        latent = self._require().latent
        sdf = self.editor.decode_sdf(latent, self.editor.encode_positions)
        return (
            f"the decoded SDF never crosses level {self.settings.level:+.3f} (values {float(sdf.min()):+.3f}.."
            f"{float(sdf.max()):+.3f}); move the level into that range"
        )

    # ------------------------------------------------------------------ internals
    def _require(self) -> EditorState:
        if self.state is None:
            raise ValueError("no shape selected: pick a shape from the collection or upload a mesh first")
        return self.state

    def _mesh_of(self, latent: Latent, resolution: int | None = None) -> Any:
        """Preview mesh (resolution None: preview_resolution, coarsest hierarchical level at stride
        PREVIEW_COARSE_STRIDE) or a mesh at the given resolution with the extractor's default levels."""
        t = time.perf_counter()
        if resolution is None:
            res = self.settings.preview_resolution
            coarse = max(5, (res - 1) // PREVIEW_COARSE_STRIDE + 1)
            mesh = self.editor.decode_mesh(latent, resolution=res, level=self.settings.level, coarse_resolution=coarse)
        else:
            mesh = self.editor.decode_mesh(latent, resolution=resolution, level=self.settings.level)
        self.timings.mesh = time.perf_counter() - t
        return mesh

    def _commit(self, new: EditorState, record: bool = True) -> None:
        """Make `new` current (pushing the old state to undo when record) and bump the mesh version."""
        old = self.state
        self.previous_handles = None if old is None else old.latent.handles.numpy().copy()
        if record and old is not None:
            self.undo_stack.append(old)
            del self.undo_stack[:-MAX_HISTORY]
            self.redo_stack.clear()
        self.state = new
        self.mesh_version += 1

    def _start(self, name: str, state: EditorState) -> None:
        self.shape_name = name
        self.original = state
        self.undo_stack.clear()
        self.redo_stack.clear()
        self.last_edit = None
        self._commit(state, record=False)
        self.previous_handles = None

    def _start_upload(self, upload: Upload, latent: Latent, seconds: float) -> EditorState:
        """Make an encoded upload current (history cleared)."""
        self.timings = Timings(other=seconds)
        state = EditorState(latent, self._mesh_of(latent), f"upload {upload.stem}")
        self._start(f"upload:{upload.stem}", state)
        self.upload = upload
        return state

    # ------------------------------------------------------------------ operations
    def update_settings(self, **values: Any) -> bool:
        """Set settings (validated; nothing changes when one is invalid). Returns True when the preview
        mesh depends on a changed value (preview_resolution, level) and was rebuilt."""
        with self.lock:
            checked = {k: check_setting(k, v) for k, v in values.items()}
            before = self.settings
            self.settings = replace(self.settings, **checked)
            remesh = self.state is not None and (
                before.preview_resolution != self.settings.preview_resolution or before.level != self.settings.level
            )
            if remesh:
                try:
                    mesh = self._mesh_of(self.state.latent)
                except Exception:
                    self.settings = before
                    raise
                self.state = replace(self.state, mesh=mesh, labels=None)
                self.mesh_version += 1
            return remesh

    def select_shape(self, shape_id: str) -> EditorState:
        """Encode a collection shape and make it current (history cleared). ValueError for an unknown id."""
        with self.lock:
            if not isinstance(shape_id, str) or shape_id not in self.shape_ids:
                raise ValueError(f"shape {shape_id!r} is not in the run's collection (e.g. {self.shape_ids[:3]})")
            t = time.perf_counter()
            latent = self.editor.encode(shape_id)
            self.timings = Timings(other=time.perf_counter() - t)
            state = EditorState(latent, self._mesh_of(latent), f"shape {shape_id}")
            self._start(shape_id, state)
            self.upload = None
            return state

    def apply_moves(
        self, moves: Mapping[Any, Any], on_round: Callable[[int, np.ndarray], None] | None = None
    ) -> EditResult:
        """Edit the current shape: move handles toward targets with the paper's gradual projection
        (ShapeEditor.edit with the session's step / max_rounds / min_progress), then rebuild the preview
        mesh. The other handles take their re-encoded (propagated) positions. ValueError for bad input.

        on_round(round, handles (k, 3)): called after every projection round, for live feedback
        (ShapeEditor.edit's ``on_round``).
        """
        with self.lock:
            current = self._require()
            clean = validate_moves(moves, self.n_handles, page_numbers=True)
            s = self.settings
            t = time.perf_counter()
            result = self.editor.edit(
                current.latent,
                clean,
                step=s.step,
                max_rounds=s.max_rounds,
                min_progress=s.min_progress,
                on_round=on_round,
                fit_steps=s.fit_steps,
                mirror=s.mirror,
            )
            t_edit = time.perf_counter() - t
            mesh = self._mesh_of(result.latent)
            self.timings = Timings(edit=t_edit, mesh=self.timings.mesh)
            self.last_edit = result
            desc = (
                "move "
                + ", ".join(f"h{i}" for i in sorted(clean))
                + f" ({result.rounds} round{'' if result.rounds == 1 else 's'}, {result.stopped_because})"
            )
            self._commit(EditorState(result.latent, mesh, desc))
            return result

    def transfer_from(self, other_id: str) -> EditorState:
        """Keep the current handles, take the style of collection shape `other_id` (ShapeEditor.transfer_style)."""
        with self.lock:
            current = self._require()
            if not isinstance(other_id, str) or other_id not in self.shape_ids:
                raise ValueError(
                    f"style source {other_id!r} is not in the run's collection (e.g. {self.shape_ids[:3]})"
                )
            t = time.perf_counter()
            mixed, _ = self.editor.transfer_style(current.latent, other_id)
            self.timings = Timings(other=time.perf_counter() - t)
            self._commit(EditorState(mixed, self._mesh_of(mixed), f"style of {other_id}"))
            return self.state

    def segment_colours(self, n_parts: int | None = None) -> np.ndarray:
        """Segment the current shape (ShapeEditor.segment, Appendix B) at up to `segment_points` preview
        mesh vertices; every vertex gets its nearest measured vertex's label -> (V,) int64 labels (also
        stored on the current state and shown as colours)."""
        from scipy.spatial import cKDTree

        with self.lock:
            current = self._require()
            n = self.settings.n_parts if n_parts is None else check_setting("n_parts", n_parts)
            verts = np.asarray(current.mesh.vertices, dtype=np.float32)
            if len(verts) < n:
                raise ValueError(
                    f"the mesh has {len(verts)} vertices, too few to segment into {n} parts (adjust the level)"
                )
            rng = np.random.default_rng(0)
            m = min(len(verts), self.settings.segment_points)
            pick = np.sort(rng.choice(len(verts), size=m, replace=False))
            t = time.perf_counter()
            sample_labels = self.editor.segment(current.latent, n, points=verts[pick], n_shifts=self.settings.n_shifts)
            _, nearest = cKDTree(verts[pick]).query(verts)
            labels = np.asarray(sample_labels, dtype=np.int64)[nearest]
            self.timings = Timings(other=time.perf_counter() - t)
            self.state = replace(current, labels=labels)
            self.mesh_version += 1
            return labels

    def clear_colours(self) -> None:
        with self.lock:
            if self.state is not None and self.state.labels is not None:
                self.state = replace(self.state, labels=None)
                self.mesh_version += 1

    def _step_history(self, source: list[EditorState], target: list[EditorState], what: str) -> EditorState:
        """Make the last state of `source` current, the current one going onto `target` (undo: from the undo
        stack to the redo stack, redo: back); ValueError naming `what` when `source` is empty."""
        with self.lock:
            if not source:
                raise ValueError(f"nothing to {what}")
            target.append(self.state)
            self._commit(source.pop(), record=False)
            return self.state

    def undo(self) -> EditorState:
        """Go back one step (ValueError when there is nothing to undo)."""
        return self._step_history(self.undo_stack, self.redo_stack, "undo")

    def redo(self) -> EditorState:
        """Re-apply the last undone step (ValueError when there is nothing to redo)."""
        return self._step_history(self.redo_stack, self.undo_stack, "redo")

    def reset(self) -> EditorState:
        """Back to the shape as first encoded (recorded, so it can be undone)."""
        with self.lock:
            self._require()
            original = self.original
            cur = self.state.latent
            same = bool((cur.handles == original.latent.handles).all() and (cur.style == original.latent.style).all())
            if not same or self.state.labels is not None:
                # The preview settings may have changed since the shape was loaded: remesh.
                self._commit(EditorState(original.latent, self._mesh_of(original.latent), "reset"))
            return self.state

    def render_final(self) -> Any:
        """The current latent's mesh at the final resolution (trimesh.Trimesh), with part colours when
        segmented (nearest preview vertex)."""
        from scipy.spatial import cKDTree

        with self.lock:
            current = self._require()
            mesh = self._mesh_of(current.latent, self.settings.final_resolution)
            if len(mesh.vertices) == 0:
                raise ValueError(f"the mesh is empty: {self.empty_mesh_hint()}")
            if current.labels is not None and len(current.mesh.vertices):
                _, nearest = cKDTree(np.asarray(current.mesh.vertices)).query(np.asarray(mesh.vertices))
                colours = PART_COLOURS[current.labels[nearest] % len(PART_COLOURS)]
                mesh.visual.vertex_colors = np.concatenate([colours, np.full((len(colours), 1), 255, np.uint8)], axis=1)
            return mesh

    def summary(self) -> dict[str, Any]:
        """Plain description of the state for the page and for tests."""
        with self.lock:
            mesh = self.mesh
            return {
                "shape": self.shape_name,
                "mesh_version": self.mesh_version,
                "vertices": 0 if mesh is None else int(len(mesh.vertices)),
                "faces": 0 if mesh is None else int(len(mesh.faces)),
                "history": None if self.state is None else self.state.description,
                "can_undo": self.can_undo,
                "can_redo": self.can_redo,
                "timings": {"edit": self.timings.edit, "mesh": self.timings.mesh, "other": self.timings.other},
                "upload_axes": None if self.upload is None else (self.upload.up_axis, self.upload.forward_axis),
                "fit_warning": bool(
                    self.upload is not None and self.upload.report is not None and self.upload.report.warn
                ),
            }
