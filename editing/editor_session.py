"""State and logic of the interactive editor, independent of any GUI (the viser layer is editing/editor.py).

:class:`EditorSession` holds the current latent, its preview mesh, undo/redo stacks and the settings, and
does every operation through :class:`editing.api.ShapeEditor` (no editing or meshing of its own). Every
value that comes from a page (indices, targets, resolutions, counts, uploads) is validated here, so the
GUI layer can pass raw widget values through. All public methods take the session lock: the GUI runs them
on one worker thread, tests call them directly.
"""

from __future__ import annotations

import hashlib
import io
import math
import re
import tempfile
import threading
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, fields, replace
from pathlib import Path
from typing import Any

import numpy as np

from editing.api import EditResult, Latent, ShapeEditor
from editing.projection import validate_moves
from geometry.io import atomic_export_mesh, atomic_save_npz

#: Mesh formats an upload may have (by suffix; the content is also parsed). glTF/GLB are refused on
#: purpose: they can reference external files.
UPLOAD_SUFFIXES = (".obj", ".ply", ".off", ".stl")
#: Largest uploaded mesh accepted (faces / vertices); the signed distance of bigger ones takes too long.
MAX_UPLOAD_FACES = 500_000
MAX_UPLOAD_VERTICES = 500_000
#: Stride of the coarsest marching-cubes level of preview meshes: the extractor's default keeps 24
#: coarse cells per axis, which below resolution 49 means a dense grid; stride 4 halves the decoder
#: evaluations of a 49^3 preview (the one-cell dilation still keeps thin parts).
PREVIEW_COARSE_STRIDE = 4
#: Undo history length (each entry holds a latent and its preview mesh).
MAX_HISTORY = 100
#: Colours of segmentation parts (RGB, uint8), repeated when there are more parts.
PART_COLOURS = np.array(
    [
        [230, 85, 80],
        [80, 160, 230],
        [110, 200, 100],
        [240, 180, 60],
        [170, 110, 220],
        [60, 200, 200],
        [240, 120, 180],
        [150, 150, 150],
        [200, 140, 90],
        [100, 120, 200],
        [190, 210, 80],
        [90, 90, 90],
    ],
    dtype=np.uint8,
)


# ---------------------------------------------------------------------- settings and validation
#: (min, max) allowed for each setting; the page's widgets use the same bounds.
SETTING_BOUNDS: dict[str, tuple[float, float]] = {
    "step": (0.001, 0.5),
    "max_rounds": (1, 50),
    "min_progress": (0.0, 0.5),
    "preview_resolution": (17, 129),
    "final_resolution": (33, 257),
    "level": (-0.5, 0.5),
    "n_parts": (2, 12),
    "n_shifts": (1, 1024),
    "segment_points": (64, 4096),
    "fit_steps": (0, 100),
    "mirror": (0, 1),
}
_INT_SETTINGS = {
    "max_rounds",
    "preview_resolution",
    "final_resolution",
    "n_parts",
    "n_shifts",
    "segment_points",
    "fit_steps",
}
#: Settings that are switches (given as booleans, or 0 / 1 from the page).
_BOOL_SETTINGS = {"mirror"}


@dataclass
class EditorSettings:
    """Editor settings (all validated against SETTING_BOUNDS).

    step / max_rounds / min_progress: the gradual projection (paper: 0.075, 10, 0.03).
    preview_resolution: marching-cubes grid points per axis after every edit (fast);
    final_resolution: for "render final" and exports. level: the iso-level meshed.
    n_parts: segmentation part count; n_shifts: handle shifts per handle (paper 1024; fewer is faster);
    segment_points: mesh vertices the segmentation measures (labels spread to all vertices by nearest one).
    fit_steps / mirror: the editor's inference-time options beyond the paper's projection (ShapeEditor.edit):
    each round's handles fitted through the decoder, made mirror symmetric (symmetric editing). Off: what the
    model learned.
    """

    step: float = 0.075
    max_rounds: int = 10
    min_progress: float = 0.03
    preview_resolution: int = 49
    final_resolution: int = 129
    level: float = 0.0
    n_parts: int = 4
    n_shifts: int = 128
    segment_points: int = 1024
    fit_steps: int = 0
    mirror: bool = False

    def validated(self) -> EditorSettings:
        """A copy with every field checked (ValueError naming the field and its allowed range)."""
        return replace(self, **{f.name: check_setting(f.name, getattr(self, f.name)) for f in fields(self)})


def _finite_number(name: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ValueError(f"{name} must be a number, got {value!r}")
    v = float(value)
    if not math.isfinite(v):
        raise ValueError(f"{name} must be finite, got {value!r}")
    return v


def check_setting(name: str, value: Any) -> float | int | bool:
    """Validate one setting value -> int, float or bool; ValueError naming the setting and the allowed range."""
    if name not in SETTING_BOUNDS:
        raise ValueError(f"unknown setting {name!r}; settings are {sorted(SETTING_BOUNDS)}")
    if name in _BOOL_SETTINGS:
        if isinstance(value, (bool, np.bool_)) or (isinstance(value, (int, float)) and value in (0, 1)):
            return bool(value)
        raise ValueError(f"{name} must be true or false, got {value!r}")
    lo, hi = SETTING_BOUNDS[name]
    v = _finite_number(name, value)
    if name in _INT_SETTINGS:
        if v != int(v):
            raise ValueError(f"{name} must be an integer in {int(lo)}..{int(hi)}, got {value!r}")
        if not lo <= v <= hi:
            raise ValueError(f"{name} must be an integer in {int(lo)}..{int(hi)}, got {int(v)}")
        return int(v)
    if name == "step" and v <= 0:
        raise ValueError(f"step must be > 0, got {v}")
    if not lo <= v <= hi:
        raise ValueError(f"{name} must be in [{lo}, {hi}], got {v}")
    return v


def safe_name(name: str, default: str = "upload") -> str:
    """A file-name stem safe to write anywhere: the base name's [A-Za-z0-9._-] characters, at most 48."""
    base = re.split(r"[\\/]", str(name))[-1]
    stem = base.rsplit(".", 1)[0] if "." in base else base
    clean = re.sub(r"[^A-Za-z0-9._-]+", "_", stem).strip("._")[:48]
    return clean or default


# ---------------------------------------------------------------------- uploads
def _ply_header_counts(data: bytes) -> list[tuple[str, int]]:
    """(element name, count) pairs of a PLY header; ValueError when the header is malformed."""
    end = data.find(b"end_header")
    if not data.startswith(b"ply") or end < 0 or end > 65536:
        raise ValueError("not a PLY file (no 'ply' magic or no end_header in the first 64 KiB)")
    counts = []
    for line in data[:end].decode("ascii", errors="replace").splitlines():
        parts = line.split()
        if len(parts) == 3 and parts[0] == "element":
            if not parts[2].isdigit():
                raise ValueError(f"bad PLY element count {parts[2]!r}")
            counts.append((parts[1], int(parts[2])))
    return counts


def parse_upload(name: str, data: bytes, max_bytes: int) -> Any:
    """Check and parse an uploaded mesh file -> trimesh.Trimesh (not yet normalised).

    Checks, in order: a bytes payload of 1..max_bytes bytes, a suffix in UPLOAD_SUFFIXES, a PLY header
    whose element counts are within limits (checked before parsing so a hostile header cannot make the
    parser allocate), a parse that yields one triangle mesh with 1..MAX_UPLOAD_FACES faces, finite
    vertices and a bounding box of non-zero size. Raises ValueError naming the file and the problem.
    The file is parsed from memory without a resolver, so references to other files (OBJ mtllib) are
    never followed.
    """
    import trimesh

    label = repr(str(name)[:80])
    if not isinstance(data, (bytes, bytearray, memoryview)):
        raise ValueError(f"upload {label}: expected file bytes, got {type(data).__name__}")
    data = bytes(data)
    if len(data) == 0:
        raise ValueError(f"upload {label} is empty")
    if len(data) > max_bytes:
        raise ValueError(
            f"upload {label} is {len(data) / 2**20:.1f} MB, over the limit of {max_bytes / 2**20:.1f} MB (--max-upload-mb)"
        )
    suffix = ("." + str(name).rsplit(".", 1)[-1].lower()) if "." in str(name) else ""
    if suffix not in UPLOAD_SUFFIXES:
        raise ValueError(
            f"upload {label}: unsupported file type {suffix or '(none)'!r}; allowed: {', '.join(UPLOAD_SUFFIXES)}"
        )
    if suffix == ".ply":
        for element, count in _ply_header_counts(data):
            limit = MAX_UPLOAD_FACES if element == "face" else MAX_UPLOAD_VERTICES
            if count > limit:
                raise ValueError(f"upload {label}: PLY declares {count} {element} elements, over the limit of {limit}")
    try:
        loaded = trimesh.load(io.BytesIO(data), file_type=suffix[1:], force="mesh", process=False)
    except Exception as exc:  # noqa: BLE001 - any parser failure is a bad upload
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise ValueError(f"upload {label} could not be read as {suffix[1:].upper()}: {first[:200]}") from None
    if not isinstance(loaded, trimesh.Trimesh):
        raise ValueError(f"upload {label} does not contain a triangle mesh (got {type(loaded).__name__})")
    vertices = np.asarray(loaded.vertices, dtype=np.float64)
    faces = np.asarray(loaded.faces)
    if len(faces) == 0 or len(vertices) == 0:
        raise ValueError(f"upload {label} contains no triangles")
    if len(faces) > MAX_UPLOAD_FACES or len(vertices) > MAX_UPLOAD_VERTICES:
        raise ValueError(
            f"upload {label} has {len(vertices)} vertices / {len(faces)} faces, over the limit of "
            f"{MAX_UPLOAD_VERTICES} / {MAX_UPLOAD_FACES}"
        )
    if not np.all(np.isfinite(vertices)):
        raise ValueError(f"upload {label} has NaN or infinite vertex coordinates")
    if faces.min() < 0 or faces.max() >= len(vertices):
        raise ValueError(f"upload {label} has face indices outside 0..{len(vertices) - 1}")
    used = vertices[np.unique(faces)]
    if np.all(used.max(axis=0) - used.min(axis=0) <= 0):
        raise ValueError(f"upload {label} has a bounding box of zero size")
    return trimesh.Trimesh(vertices=vertices, faces=faces, process=False)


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


class EditorSession:
    """The editor's state and operations on one ShapeEditor.

    editor: the editing API (its collection supplies the shape ids).
    run_dir: the run folder; exports go to ``run_dir/editor/downloads``.
    settings: initial settings (validated).
    max_upload_mb: upload size limit in MiB.

    State: ``shape_name`` (a collection id or ``"upload:<name>"``), ``state`` (current EditorState),
    ``mesh_version`` (increments on every change of the displayed mesh), undo/redo stacks.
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
        max_upload_mb = _finite_number("max_upload_mb", max_upload_mb)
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
            return state

    def load_upload(self, name: str, data: bytes) -> EditorState:
        """Validate, normalise and encode an uploaded mesh file and make it current.

        Raises ValueError (see parse_upload) with the session unchanged when the file is refused.
        The validated mesh is re-written as PLY in a private temporary folder and encoded from there
        (the API normalises it like the collection), so the original bytes never reach a file path.
        """
        with self.lock:
            mesh = parse_upload(name, data, self.max_upload_bytes)
            stem = safe_name(name)
            t = time.perf_counter()
            with tempfile.TemporaryDirectory(prefix="editor-upload-") as tmp:
                path = Path(tmp) / f"{stem}.ply"
                mesh.export(path)
                try:
                    latent = self.editor.encode(str(path))
                except (ValueError, FileNotFoundError) as exc:
                    raise ValueError(f"upload {str(name)[:80]!r} could not be encoded: {exc}") from None
            self.timings = Timings(other=time.perf_counter() - t)
            state = EditorState(latent, self._mesh_of(latent), f"upload {stem}")
            self._start(f"upload:{stem}", state)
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

    def undo(self) -> EditorState:
        """Go back one step (ValueError when there is nothing to undo)."""
        with self.lock:
            if not self.undo_stack:
                raise ValueError("nothing to undo")
            self.redo_stack.append(self.state)
            self._commit(self.undo_stack.pop(), record=False)
            return self.state

    def redo(self) -> EditorState:
        """Re-apply the last undone step (ValueError when there is nothing to redo)."""
        with self.lock:
            if not self.redo_stack:
                raise ValueError("nothing to redo")
            self.undo_stack.append(self.state)
            self._commit(self.redo_stack.pop(), record=False)
            return self.state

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

    def _export_stem(self) -> str:
        return f"{safe_name(self.shape_name or 'shape')}-v{self.mesh_version}"

    def export_mesh(self, fmt: str = "ply") -> Path:
        """Write the current mesh at the final resolution to downloads/<shape>-v<version>-r<res>.<fmt>
        (fmt 'ply' or 'obj', atomic) -> the path."""
        fmt = str(fmt).lower().lstrip(".")
        if fmt not in ("ply", "obj"):
            raise ValueError(f"mesh export format must be 'ply' or 'obj', got {fmt!r}")
        with self.lock:
            mesh = self.render_final()
            path = self.downloads_dir / f"{self._export_stem()}-r{self.settings.final_resolution}.{fmt}"
            path.parent.mkdir(parents=True, exist_ok=True)
            return Path(atomic_export_mesh(mesh, path))

    def export_latent(self) -> Path:
        """Write the current latent to downloads/<shape>-v<version>-latent.npz (atomic) -> the path.

        Keys: handles (k, 3), style (S,), original_handles (k, 3), original_style (S,), shape (str),
        step / max_rounds / min_progress / level (the settings used)."""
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
            )
            return path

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
            }
