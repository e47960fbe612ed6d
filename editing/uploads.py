"""Meshes uploaded to the browser editor: the checks before anything is parsed, the parse, and the
encoding in the axes the page names, with the file's frame kept so exports overlay the upload.

A page's bytes never reach a file path as they came: :func:`parse_upload` checks and parses them from
memory (no resolver, so an OBJ's ``mtllib`` is never followed), and :func:`encode_upload` re-writes the
parsed mesh as PLY in a private temporary folder and encodes it from there through the editing API, read
with the chosen up / forward axis (default: the run's convention), with its fit to the training
collection (`editing.familiarity`).
"""

from __future__ import annotations

import io
import re
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from editing.codec import Latent
from geometry.axes import AXES

__all__ = [
    "UploadMethods",
    "MAX_UPLOAD_FACES",
    "MAX_UPLOAD_VERTICES",
    "UPLOAD_SUFFIXES",
    "Upload",
    "encode_upload",
    "parse_upload",
    "safe_name",
]

#: Mesh formats an upload may have (by suffix; the content is also parsed). glTF/GLB are refused on
#: purpose: they can reference external files.
UPLOAD_SUFFIXES = (".obj", ".ply", ".off", ".stl")
#: Largest uploaded mesh accepted (faces / vertices); the signed distance of bigger ones takes too long.
MAX_UPLOAD_FACES = 500_000
MAX_UPLOAD_VERTICES = 500_000


def safe_name(name: str, default: str = "upload") -> str:
    """A file-name stem safe to write anywhere: the base name's [A-Za-z0-9._-] characters, at most 48."""
    base = re.split(r"[\\/]", str(name))[-1]
    stem = base.rsplit(".", 1)[0] if "." in base else base
    clean = re.sub(r"[^A-Za-z0-9._-]+", "_", stem).strip("._")[:48]
    return clean or default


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


@dataclass
class Upload:
    """An upload as the editor holds it: the page's file name, its safe stem, the parsed mesh (in the
    file's own coordinates), the axes it was read with (None: the run's convention), its FileFrame and
    its fit report (`editing.familiarity.FitReport`)."""

    name: str
    stem: str
    mesh: Any
    up_axis: str | None = None
    forward_axis: str | None = None
    frame: Any = None
    report: Any = None


def encode_upload(editor: Any, upload: Upload) -> Latent:
    """Encode an upload in its axes (the editor's MeshFile), filling in its frame and fit report -> its Latent.

    Raises ValueError naming the upload when an axis is not allowed or the mesh cannot be encoded.
    """
    label = repr(str(upload.name)[:80])
    with tempfile.TemporaryDirectory(prefix="editor-upload-") as tmp:
        path = Path(tmp) / f"{upload.stem}.ply"
        upload.mesh.export(path)
        try:
            file = editor.mesh_file(str(path), upload.up_axis, upload.forward_axis)
            latent = editor.encode(file)
            upload.frame = editor.frame(file)
            upload.report = editor.fit_report(file, latent=latent)
        except (ValueError, FileNotFoundError) as exc:
            raise ValueError(f"upload {label} could not be encoded: {exc}") from None
    upload.report.file = upload.name
    return latent


class UploadMethods:
    """The upload operations of :class:`editing.editor_session.EditorSession` (its lock, editor, upload
    limit and `_start_upload`); the current upload is ``self.upload``."""

    def load_upload(self, name: str, data: bytes, up_axis: str | None = None, forward_axis: str | None = None) -> Any:
        """Validate, normalise and encode an uploaded mesh file and make it current.

        up_axis / forward_axis: the file's axes (`geometry.axes.AXES`; None: the run's convention).
        Raises ValueError (see parse_upload, encode_upload) with the session unchanged when the file or an
        axis is refused. The fit to the training collection is in ``upload.report``.
        """
        with self.lock:
            for label, axis in (("up axis", up_axis), ("forward axis", forward_axis)):
                if axis is not None and axis not in AXES:
                    raise ValueError(f"{label} must be one of {', '.join(AXES)}, got {axis!r}")
            mesh = parse_upload(name, data, self.max_upload_bytes)
            return self._encode_upload(Upload(str(name), safe_name(name), mesh, up_axis, forward_axis))

    def reorient_upload(self, up_axis: str | None, forward_axis: str | None = None) -> Any:
        """Read the current upload again with other axes (history cleared, as a new upload).
        ValueError when no upload is shown or an axis is refused (the session unchanged)."""
        with self.lock:
            if self.upload is None:
                raise ValueError("no upload is shown: the axes apply to an uploaded mesh")
            up = self.upload
            return self._encode_upload(Upload(up.name, up.stem, up.mesh, up_axis, forward_axis))

    def _encode_upload(self, upload: Upload) -> Any:
        t = time.perf_counter()
        latent = encode_upload(self.editor, upload)
        return self._start_upload(upload, latent, time.perf_counter() - t)

    @property
    def fit_text(self) -> str:
        """The current upload's fit to the training collection (markdown; the warning first when it lies
        outside what the model learned), "" for a collection shape."""
        if self.upload is None or self.upload.report is None:
            return ""
        report = self.upload.report
        text = report.summary()
        if report.warn:
            text = "**Warning:** " + report.warning(cli=False).replace("\n", "  \n") + "\n\n" + text
        return text
