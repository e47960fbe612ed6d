"""Atomic file writes and file hashing.

Every writer goes through a temporary file in the destination's own folder, which is flushed,
fsynced and then moved over the destination with ``os.replace``: a reader (or a crash) sees either
the old file or the complete new one, never a partial write. Temporary files are removed when the
write fails.
"""

from __future__ import annotations

import contextlib
import hashlib
import io
import json
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import IO, Any

import numpy as np

__all__ = [
    "atomic_write_bytes",
    "atomic_write_text",
    "atomic_save_npz",
    "atomic_write_json",
    "atomic_export_mesh",
    "sha256_file",
    "MESH_SUFFIXES",
]

MESH_SUFFIXES: tuple[str, ...] = (".ply", ".obj", ".stl", ".off", ".glb")


def _fsync_dir(folder: Path) -> None:
    # Makes the rename itself durable; not supported everywhere (e.g. Windows), hence best effort.
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


@contextlib.contextmanager
def _atomic_open(path: str | os.PathLike[str]) -> Iterator[IO[bytes]]:
    """Yield a binary file object whose content replaces ``path`` atomically on success."""
    target = Path(path)
    if target.name == "":
        raise ValueError(f"atomic write: path {str(path)!r} has no file name")
    if target.exists() and target.is_dir():
        raise ValueError(f"atomic write: path {str(target)!r} is a directory")
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp_name = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp", dir=target.parent)
    tmp = Path(tmp_name)
    try:
        with os.fdopen(fd, "wb") as handle:
            yield handle
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(tmp, target)
    except BaseException:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise
    _fsync_dir(target.parent)


def atomic_write_bytes(path: str | os.PathLike[str], data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically (parent folders are created). Returns the path."""
    if not isinstance(data, (bytes, bytearray, memoryview)):
        raise ValueError(f"atomic_write_bytes({str(path)!r}): data must be bytes, got {type(data).__name__}")
    with _atomic_open(path) as handle:
        handle.write(data)
    return Path(path)


def atomic_write_text(path: str | os.PathLike[str], text: str, encoding: str = "utf-8") -> Path:
    """Write the string ``text`` to ``path`` atomically. Returns the path."""
    return atomic_write_bytes(path, text.encode(encoding))


def atomic_save_npz(path: str | os.PathLike[str], **arrays: Any) -> Path:
    """Save ``arrays`` as a compressed ``.npz`` at exactly ``path`` (no suffix is appended), atomically.

    Object arrays are refused so that the file loads with ``np.load(path)`` (``allow_pickle=False``).
    """
    return atomic_save_arrays(path, arrays, compressed=True)


def atomic_save_arrays(path: str | os.PathLike[str], arrays: dict[str, Any], compressed: bool) -> Path:
    """`atomic_save_npz` with the choice of compression (an uncompressed ``.npz`` loads without inflating)."""
    if not arrays:
        raise ValueError(f"atomic_save_arrays({str(path)!r}): no arrays given")
    converted: dict[str, np.ndarray] = {}
    for key, value in arrays.items():
        array = np.asarray(value)
        if array.dtype == object:
            raise ValueError(f"atomic_save_arrays({str(path)!r}): array {key!r} has dtype object")
        converted[key] = array
    # Serialise in memory first so a failing array never produces a temp file at all.
    buffer = io.BytesIO()
    (np.savez_compressed if compressed else np.savez)(buffer, **converted)
    return atomic_write_bytes(path, buffer.getbuffer())


def _json_default(obj: Any) -> Any:
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, Path):
        return str(obj)
    raise TypeError(f"object of type {type(obj).__name__} is not JSON serialisable")


def atomic_write_json(path: str | os.PathLike[str], obj: Any, indent: int | None = 2) -> Path:
    """Write ``obj`` as JSON (numpy scalars/arrays and paths converted) to ``path`` atomically."""
    text = json.dumps(obj, indent=indent, default=_json_default, allow_nan=True)
    return atomic_write_bytes(path, (text + "\n").encode("utf-8"))


def atomic_export_mesh(mesh: Any, path: str | os.PathLike[str]) -> Path:
    """Export a ``trimesh.Trimesh`` to ``path`` atomically; the format follows the suffix.

    Supported suffixes: ``.ply`` (binary), ``.obj``, ``.stl``, ``.off``, ``.glb`` (binary glTF, for wandb).
    """
    target = Path(path)
    suffix = target.suffix.lower()
    if suffix not in MESH_SUFFIXES:
        raise ValueError(
            f"atomic_export_mesh: unsupported mesh suffix {target.suffix!r} in {str(target)!r}; "
            f"use one of {', '.join(MESH_SUFFIXES)}"
        )
    if not hasattr(mesh, "export"):
        raise ValueError(f"atomic_export_mesh({str(target)!r}): expected a trimesh.Trimesh, got {type(mesh).__name__}")
    data = mesh.export(file_type=suffix[1:])
    if isinstance(data, str):
        data = data.encode("utf-8")
    return atomic_write_bytes(target, data)


def sha256_file(path: str | os.PathLike[str], chunk_size: int = 1 << 20) -> str:
    """Hex SHA-256 of a file's content, read in chunks."""
    source = Path(path)
    if not source.is_file():
        raise FileNotFoundError(f"sha256_file: {str(source)!r} does not exist or is not a file")
    digest = hashlib.sha256()
    with source.open("rb") as handle:
        for block in iter(lambda: handle.read(chunk_size), b""):
            digest.update(block)
    return digest.hexdigest()
