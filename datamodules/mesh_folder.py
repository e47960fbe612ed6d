"""Mesh folders: discovery (any folder, ShapeNetCore v1/v2 layouts), loading, up-axis conversion, normalisation.

Layouts:
- ``shapenet_v2``: ``<synset>/<model_id>/models/model_normalized.obj`` (root = a synset folder or the
  ShapeNetCore.v2 folder holding several synsets);
- ``shapenet_v1``: ``<synset>/<model_id>/model.obj`` (likewise);
- ``generic``: every ``.obj/.off/.ply/.stl/.glb`` below root, recursively (files in other mesh
  formats such as ``.fbx`` are listed too, so that they are reported as unsupported). Every other file
  (materials, textures, point clouds, notes) is ignored, and ``ignored_files`` names them so that prepare
  says so in one line (``ignored 3 files: 2 .mtl, 1 .xyz``).
Shape ids are the model folder names for ShapeNet and the relative path without suffix otherwise;
clashes are resolved by prefixing the synset (ShapeNet) or keeping the suffix (generic).
"""

from __future__ import annotations

import io
import os
import re
import warnings
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import trimesh

from geometry.axes import AXES, rotate_points, up_rotation
from geometry.mesh_sdf import validate_mesh_arrays
from geometry.normalize import Normalization, normalize_vertices

__all__ = [
    "MESH_EXTENSIONS",
    "UNSUPPORTED_MESH_EXTENSIONS",
    "AIRPLANE_SYNSET",
    "MeshEntry",
    "detect_layout",
    "list_mesh_files",
    "ignored_files",
    "describe_ignored",
    "ignored_by_suffix",
    "is_supported",
    "default_ground_z",
    "convert_up_axis",
    "load_mesh",
    "load_normalized_mesh",
]

MESH_EXTENSIONS = (".obj", ".off", ".ply", ".stl", ".glb")
# Mesh formats we do not read: listed in generic folders so that prepare reports them as failures
# instead of silently leaving them out. Textures, materials and notes are not meshes and are ignored.
UNSUPPORTED_MESH_EXTENSIONS = (
    ".gltf", ".fbx", ".dae", ".3ds", ".blend", ".wrl", ".vrml", ".x3d", ".dxf", ".3mf", ".usd", ".usdz",
    ".abc", ".step", ".stp", ".iges", ".igs", ".ma", ".mb", ".max", ".c4d", ".lwo", ".ifc",
)  # fmt: skip
AIRPLANE_SYNSET = "02691156"
_LAYOUT_FILES = {"shapenet_v2": ("models", "model_normalized.obj"), "shapenet_v1": ("model.obj",)}
_SYNSET_RE = re.compile(r"^\d{8}$")
# Below this ratio of smallest to largest bounding-box side the mesh is treated as flat: it encloses
# no volume, so inside/outside (and the SDF) is meaningless.
_FLAT_RATIO = 1e-4


@dataclass(frozen=True)
class MeshEntry:
    """One mesh file of a folder: ``shape_id``, ``path`` (absolute), ``synset`` (ShapeNet only), ``layout``."""

    shape_id: str
    path: str
    synset: str | None
    layout: str


def _model_files(root: Path, layout: str) -> list[Path]:
    tail = _LAYOUT_FILES[layout]
    found: list[Path] = []
    for depth in ("*", "*/*"):  # root is a synset folder, or the core folder holding synsets
        found = sorted(p for p in root.glob("/".join((depth, *tail))) if p.is_file())
        if found:
            return found
    return found


def detect_layout(root: str | Path) -> str:
    """``"shapenet_v2"``, ``"shapenet_v1"`` or ``"generic"`` for an existing folder."""
    folder = _existing_folder(root)
    for layout in ("shapenet_v2", "shapenet_v1"):
        if _model_files(folder, layout):
            return layout
    return "generic"


def _existing_folder(root: str | Path) -> Path:
    folder = Path(root).expanduser()
    if not folder.exists():
        raise FileNotFoundError(f"mesh folder {str(folder)!r} does not exist")
    if not folder.is_dir():
        raise FileNotFoundError(f"mesh folder {str(folder)!r} is not a folder")
    return folder.resolve()


def _is_listable(path: Path) -> bool:
    try:
        return path.is_file() or path.is_symlink() or path.is_dir()
    except OSError:  # e.g. a symlink loop or a permission problem: listed, reported when loading
        return True


def is_supported(entry: MeshEntry) -> bool:
    """True when the entry's file has a readable mesh extension."""
    return Path(entry.path).suffix.lower() in MESH_EXTENSIONS


def list_mesh_files(root: str | Path) -> list[MeshEntry]:
    """All meshes of a folder in a deterministic order (sorted relative paths), with unique shape ids.

    Raises:
        FileNotFoundError: root missing or not a folder.
    """
    folder = _existing_folder(root)
    layout = detect_layout(folder)
    entries: list[tuple[str, str, Path, str | None]] = []  # (id, fallback id, path, synset)
    if layout == "generic":
        listed = MESH_EXTENSIONS + UNSUPPORTED_MESH_EXTENSIONS
        # Broken links and folders named like meshes are listed too: they fail with a reason instead
        # of silently shrinking the collection.
        for path in sorted(p for p in folder.rglob("*") if p.suffix.lower() in listed and _is_listable(p)):
            rel = path.relative_to(folder)
            entries.append((rel.with_suffix("").as_posix(), rel.as_posix(), path, None))
    else:
        for path in _model_files(folder, layout):
            model_dir = path.parent.parent if layout == "shapenet_v2" else path.parent
            parent = model_dir.parent.name
            synset = parent if _SYNSET_RE.match(parent) else (folder.name if _SYNSET_RE.match(folder.name) else None)
            entries.append((model_dir.name, f"{model_dir.parent.name}_{model_dir.name}", path, synset))
    counts = Counter(e[0] for e in entries)
    return [
        MeshEntry(shape_id=sid if counts[sid] == 1 else fallback, path=str(path), synset=synset, layout=layout)
        for sid, fallback, path, synset in entries
    ]


def ignored_files(root: str | Path) -> list[str]:
    """Files of a generic mesh folder that are neither read nor reported as an unsupported mesh format:
    their paths relative to root, sorted. ShapeNet layouts name their model files, so the files beside
    them (materials, textures, voxels) are part of the layout, not ignored input: empty there.

    Raises:
        FileNotFoundError: root missing or not a folder.
    """
    folder = _existing_folder(root)
    if detect_layout(folder) != "generic":
        return []
    listed = MESH_EXTENSIONS + UNSUPPORTED_MESH_EXTENSIONS
    return sorted(
        p.relative_to(folder).as_posix() for p in folder.rglob("*") if p.suffix.lower() not in listed and p.is_file()
    )


def _suffix_label(path: str) -> str:
    return Path(path).suffix.lower() or "(no suffix)"


def describe_ignored(paths: list[str]) -> str:
    """One line: ``ignored 3 files: 2 .mtl, 1 .xyz`` (suffixes by count, then name); "" for none."""
    if not paths:
        return ""
    counts = Counter(_suffix_label(p) for p in paths)
    parts = ", ".join(f"{n} {suffix}" for suffix, n in sorted(counts.items(), key=lambda kv: (-kv[1], kv[0])))
    return f"ignored {len(paths)} file{'s' if len(paths) != 1 else ''}: {parts}"


def ignored_by_suffix(paths: list[str], max_names: int = 100) -> dict[str, list[str]]:
    """{suffix: the first max_names paths with it} (for failures.json; the count is in describe_ignored)."""
    out: dict[str, list[str]] = {}
    for path in paths:
        names = out.setdefault(_suffix_label(path), [])
        if len(names) < max_names:
            names.append(path)
    return out


def default_ground_z(entries: list[MeshEntry]) -> float:
    """-0.5 when every entry is a ShapeNet airplane (synset 02691156), else -1.0."""
    if entries and all(e.synset == AIRPLANE_SYNSET for e in entries):
        return -0.5
    return -1.0


def convert_up_axis(vertices: np.ndarray, up_axis: str) -> np.ndarray:
    """Rotate vertices (V, 3) whose up axis is ``up_axis`` (one of ``geometry.axes.AXES``) so that up is +z.

    y-up (ShapeNet): (x, y, z) -> (x, -z, y), a +90 degree rotation about x; x-up: (x, y, z) -> (-z, y, x)
    (``geometry.axes.up_rotation``). Rotations keep face orientation.
    """
    if up_axis not in AXES:
        raise ValueError(f"up_axis must be one of {', '.join(AXES)}, got {up_axis!r}")
    v = np.asarray(vertices)
    return v if up_axis == "z" else rotate_points(v, up_rotation(up_axis))


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    return f"{type(exc).__name__}: {text[0][:200]}" if text else type(exc).__name__


def _check_readable(file: Path) -> None:
    """Raise FileNotFoundError/ValueError naming the file when it is missing, not a file, unreadable or empty."""
    if file.is_symlink() and not file.exists():
        raise FileNotFoundError(f"{file}: broken symbolic link (target {os.readlink(file)!r} does not exist)")
    if file.is_dir():
        raise ValueError(f"{file}: is a folder, not a mesh file")
    if not file.exists():
        raise FileNotFoundError(f"{file}: no such file")
    if not file.is_file():
        raise ValueError(f"{file}: not a regular file (a device, socket or pipe)")
    try:
        size = file.stat().st_size
        with open(file, "rb") as handle:
            handle.read(1)
    except OSError as exc:
        raise ValueError(f"{file}: unreadable ({_first_line(exc)})") from exc
    if size == 0:
        raise ValueError(f"{file}: empty file (0 bytes)")


_BOMS = ((b"\xef\xbb\xbf", "utf-8-sig"), (b"\xff\xfe", "utf-16"), (b"\xfe\xff", "utf-16"))


def _text_without_bom(file: Path) -> bytes | None:
    """UTF-8 bytes of an .obj/.off text file that starts with a byte-order mark, else None.

    Text loaders would read the mark as part of the first keyword and drop that line (a vertex, so
    every face index shifts). Binary formats (PLY, STL, GLB) are left alone: their first bytes are data.
    """
    if file.suffix.lower() not in (".obj", ".off"):
        return None
    with open(file, "rb") as handle:
        head = handle.read(3)
    for bom, encoding in _BOMS:
        if head.startswith(bom):
            try:
                return file.read_bytes().decode(encoding).encode("utf-8")
            except UnicodeDecodeError as exc:
                raise ValueError(f"starts with a {encoding} byte-order mark but is not {encoding} text") from exc
    return None


def _describe_faceless(file: Path) -> str:
    """What a file without faces holds, for the failure message (loads it again, without forcing a mesh)."""
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            with np.errstate(all="ignore"):
                loaded = trimesh.load(file, process=False, skip_materials=True)
        parts = list(loaded.geometry.values()) if isinstance(loaded, trimesh.Scene) else [loaded]
        n_vertices = sum(len(getattr(g, "vertices", ())) for g in parts)
    except Exception:  # the forced load worked, so this one should too; the reason is only a hint
        return "no mesh data found"
    if n_vertices == 0:
        return f"no mesh data found: truncated, or not a {file.suffix} file"
    return f"{n_vertices} vertices but no triangles: points or lines only"


def load_mesh(path: str | Path, up_axis: str = "z", rotation: np.ndarray | None = None) -> trimesh.Trimesh:
    """Load a mesh file as one triangle mesh (scenes concatenated), converted to z-up: rotated by
    :func:`convert_up_axis` for ``up_axis``, or by ``rotation`` (3, 3) when given (a proper rotation from
    ``geometry.axes.up_rotation``, e.g. one that also turns a forward axis).

    Only vertices used by faces are kept. Returns ``trimesh.Trimesh`` (process=False: vertices exact).
    What is accepted: open, non-manifold, self-intersecting and multi-body meshes (the winding-number
    SDF handles them), zero-area faces next to real ones, any coordinate scale (1e-30 to 1e30 wide),
    UTF-8 (with or without BOM) and UTF-16 text files.

    Raises:
        FileNotFoundError: the file does not exist (or is a broken symbolic link).
        ValueError: the file is empty, unreadable, a folder, not a mesh, has no faces (points or lines
            only), NaN/inf coordinates, coordinates that overflow, only zero-area faces, or is flat or
            degenerate (zero volume, e.g. a single triangle or one outlier vertex far away). The
            message names the file.
    """
    file = Path(path)
    _check_readable(file)
    if file.suffix.lower() not in MESH_EXTENSIONS:
        raise ValueError(f"{file}: unsupported extension {file.suffix!r} (use {', '.join(MESH_EXTENSIONS)})")
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            with np.errstate(all="ignore"):
                text = _text_without_bom(file)
                if text is not None:
                    loaded = trimesh.load(io.BytesIO(text), file_type=file.suffix.lower()[1:], force="mesh",
                                          process=False, skip_materials=True)  # fmt: skip
                else:
                    loaded = trimesh.load(file, force="mesh", process=False, skip_materials=True)
    except Exception as exc:  # loaders raise anything on malformed input; all of it means "unreadable"
        raise ValueError(f"{file}: cannot be read as a mesh ({_first_line(exc)})") from exc
    if not isinstance(loaded, trimesh.Trimesh):
        raise ValueError(f"{file}: contains no triangle mesh (got {type(loaded).__name__})")
    vertices = np.asarray(loaded.vertices)
    faces = np.asarray(loaded.faces)
    if faces.ndim != 2 or faces.shape[0] == 0:
        raise ValueError(f"{file}: mesh has no faces ({_describe_faceless(file)})")
    try:
        with np.errstate(all="ignore"):
            vertices, faces = validate_mesh_arrays(vertices, faces)
    except ValueError as exc:
        raise ValueError(f"{file}: {exc}") from exc
    used, faces = np.unique(faces, return_inverse=True)
    vertices = convert_up_axis(vertices[used], up_axis) if rotation is None else rotate_points(vertices[used], rotation)
    faces = faces.reshape(-1, 3).astype(np.int64)
    extent = np.ptp(vertices, axis=0)
    if not np.all(np.isfinite(extent)):  # validate_mesh_arrays checks this too; kept for the message
        raise ValueError(f"{file}: coordinates too large (bounding box extent {extent})")
    if extent.min() <= 0:
        raise ValueError(f"{file}: flat mesh, encloses no volume (bounding box extents {extent.tolist()})")
    if extent.min() < _FLAT_RATIO * extent.max():
        raise ValueError(
            f"{file}: degenerate proportions, encloses no volume: bounding box extents {extent.tolist()} "
            f"(smallest side below {_FLAT_RATIO:g} of the largest: a flat sheet or an outlier vertex)"
        )
    return trimesh.Trimesh(vertices, faces, process=False)


def load_normalized_mesh(
    path: str | Path, up_axis: str = "z", ground_z: float = -1.0, rotation: np.ndarray | None = None
) -> tuple[trimesh.Trimesh, Normalization]:
    """:func:`load_mesh`, then the paper's normalisation (centred in x/y, largest side 2, lowest point at ground_z).

    Returns the normalised mesh and the transform from the rotated (z-up) file coordinates.
    """
    mesh = load_mesh(path, up_axis, rotation)
    try:
        vertices, norm = normalize_vertices(np.asarray(mesh.vertices), ground_z=ground_z)
    except ValueError as exc:
        raise ValueError(f"{path}: {exc}") from exc
    return trimesh.Trimesh(vertices, np.asarray(mesh.faces), process=False), norm
