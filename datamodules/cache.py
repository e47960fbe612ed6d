"""The sample cache: one folder per collection and settings, one compressed npz per shape, a manifest.

Layout::

    <cache_dir>/<name>-<settings-hash12>/
        manifest.json           settings, label names, shape_ids, per-shape file + sha256 + source,
                                uniform_sha256
        uniform_positions.npy   (n_uniform, 3) float32, shared by every shape
        shapes/<shape_id>.npz   uniform_sdf, near_points, near_sdf, surface_points, surface_normals, surface_labels
        failures.json           [{"file", "shape_id", "reason"}] of the last prepare, plus one entry
                                {"file": <folder>, "ignored": {suffix: [paths]}, "count", "reason"}
                                when a mesh folder holds files no reader takes
        .lock                   inter-process lock file (filelock) serialising manifest updates
        stacked/<key16>.npz     every shape's arrays stacked, uncompressed, with their sha256: written and read
                                by `datamodules.stacked.load_collection_arrays` (key: the shape ids and
                                file checksums it was made from); deleting it only costs the next setup time
        subsets/farthest-<n>-<seed>-<key16>.npz
                                the farthest-point encode subset of n uniform positions (key: their sha1),
                                kept by `datamodules.subsets.fixed_uniform_subset`; deleting it
                                only costs the next process its sampling (seconds)

npz bytes are deterministic (fixed zip timestamps), so two processes preparing the same shape write
identical files and the checksums recorded by either one stay valid.
"""

from __future__ import annotations

import contextlib
import hashlib
import io
import json
import os
import re
import time
import zipfile
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from filelock import FileLock

from geometry.io import atomic_write_bytes, atomic_write_json, sha256_file

__all__ = [
    "SAMPLES_VERSION",
    "MANIFEST_NAME",
    "FAILURES_NAME",
    "UNIFORM_NAME",
    "UNIFORM_SHA_KEY",
    "PreparedCollection",
    "settings_hash",
    "collection_dir",
    "shape_file_name",
    "encode_npz",
    "decode_npz",
    "cache_lock",
    "read_manifest",
    "update_manifest",
    "open_collection",
    "write_shape",
    "remove_stale_temp_files",
]

# Bump when the sampling code changes what ends up in a shape file: it changes every settings hash.
SAMPLES_VERSION = 1
MANIFEST_NAME = "manifest.json"
FAILURES_NAME = "failures.json"
UNIFORM_NAME = "uniform_positions.npy"
UNIFORM_SHA_KEY = "uniform_sha256"  # manifest key of the checksum of uniform_positions.npy
SHAPES_DIR = "shapes"
LOCK_NAME = ".lock"
_ZIP_DATE = (1980, 1, 1, 0, 0, 0)
_SAFE = re.compile(r"[^A-Za-z0-9._-]")


def settings_hash(identity: dict[str, Any]) -> str:
    """12 hex digits of the sha256 of the canonical JSON of everything that changes the samples."""
    payload = json.dumps({"samples_version": SAMPLES_VERSION, **identity}, sort_keys=True, default=str)
    return hashlib.sha256(payload.encode()).hexdigest()[:12]


def collection_dir(cache_dir: str | Path, name: str, identity: dict[str, Any]) -> Path:
    """``<cache_dir>/<name>-<settings_hash12>`` (not created)."""
    safe = _SAFE.sub("_", name) or "collection"
    return Path(cache_dir).expanduser() / f"{safe}-{settings_hash(identity)}"


def shape_file_name(shape_id: str) -> str:
    """File name of a shape inside ``shapes/``; ids with unsafe characters get a short hash suffix."""
    safe = _SAFE.sub("_", shape_id)
    if safe != shape_id or safe.startswith("."):
        safe = f"{safe.lstrip('.')}-{hashlib.sha1(shape_id.encode()).hexdigest()[:8]}"
    return f"{safe}.npz"


def encode_npz(arrays: dict[str, np.ndarray]) -> bytes:
    """Compressed npz bytes, identical for identical arrays (np.savez stamps the current time)."""
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w", compression=zipfile.ZIP_DEFLATED) as archive:
        for key in sorted(arrays):
            info = zipfile.ZipInfo(f"{key}.npy", date_time=_ZIP_DATE)
            info.compress_type = zipfile.ZIP_DEFLATED
            with archive.open(info, "w", force_zip64=True) as handle:
                np.lib.format.write_array(handle, np.ascontiguousarray(arrays[key]), allow_pickle=False)
    return buffer.getvalue()


def decode_npz(data: bytes, name: str = "<bytes>") -> dict[str, np.ndarray]:
    """Arrays of npz bytes. Raises ValueError naming ``name`` when the bytes are not a valid npz."""
    try:
        with np.load(io.BytesIO(data), allow_pickle=False) as npz:
            return {key: npz[key] for key in npz.files}
    except Exception as exc:  # zipfile/format errors of many kinds: all mean "corrupt"
        raise ValueError(f"{name}: not a readable npz ({type(exc).__name__}: {exc})") from exc


@contextlib.contextmanager
def cache_lock(root: str | Path) -> Iterator[None]:
    """Exclusive inter-process lock on ``<root>/.lock``, released on exit or process death.

    filelock takes the operating system's lock (flock on Linux and macOS, msvcrt on Windows), so the cache
    is shared safely by concurrent prepares on any platform; it waits as long as another process holds it.
    """
    path = Path(root) / LOCK_NAME
    path.parent.mkdir(parents=True, exist_ok=True)
    with FileLock(str(path)):
        yield


def read_manifest(root: str | Path) -> dict[str, Any] | None:
    """The manifest dict, or None when there is none. Raises ValueError on an unreadable manifest."""
    path = Path(root) / MANIFEST_NAME
    if not path.is_file():
        return None
    try:
        manifest = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise ValueError(f"{path}: unreadable manifest ({exc})") from exc
    if not isinstance(manifest, dict) or not isinstance(manifest.get("shapes"), dict):
        raise ValueError(f"{path}: not a collection manifest (no 'shapes' mapping)")
    return manifest


def update_manifest(
    root: str | Path,
    base: dict[str, Any],
    shapes: dict[str, dict[str, Any]] | None = None,
    shape_ids: list[str] | None = None,
    extra: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """Merge into the manifest on disk under the lock, write it atomically, return the merged dict.

    ``base`` supplies the collection-level keys when no manifest exists yet; ``shapes`` entries are
    added or replaced; ``shape_ids`` (when given) replaces the ordered list of prepared shapes;
    ``extra`` sets collection-level keys (e.g. the uniform positions' checksum).
    """
    with cache_lock(root):
        try:
            manifest = read_manifest(root) or dict(base)
        except ValueError:
            manifest = dict(base)  # a broken manifest is rebuilt; shape files are re-verified anyway
        manifest.setdefault("shapes", {})
        manifest["shapes"].update(shapes or {})
        if shape_ids is not None:
            manifest["shape_ids"] = list(shape_ids)
        manifest.update(extra or {})
        manifest["updated"] = time.strftime("%Y-%m-%dT%H:%M:%S")
        atomic_write_json(Path(root) / MANIFEST_NAME, manifest)
    return manifest


@dataclass
class PreparedCollection:
    """A prepared collection in the cache.

    Attributes:
        root: the collection folder.
        shape_ids: prepared shapes in collection order (failures excluded).
        label_names: part label names, None when the source has no labels.
        failures: (file or id, reason) of shapes that could not be prepared.
        n_prepared_now: shapes computed by the call that returned this object (0 = all were cached).
        ignored: one line naming the files of a mesh folder that no reader takes (e.g.
            ``ignored 3 files: 2 .mtl, 1 .xyz``), "" when there are none.
    """

    root: Path
    shape_ids: list[str]
    label_names: list[str] | None
    failures: list[tuple[str, str]] = field(default_factory=list)
    n_prepared_now: int = 0
    manifest: dict[str, Any] = field(default_factory=dict, repr=False)
    ignored: str = ""
    _uniform: np.ndarray | None = field(default=None, repr=False)

    def __len__(self) -> int:
        return len(self.shape_ids)

    @property
    def uniform_positions(self) -> np.ndarray:
        """(n_uniform, 3) float32 positions shared by all shapes, checked against the manifest's checksum.

        Raises:
            FileNotFoundError: the file is missing.
            ValueError: checksum mismatch, undecodable, or not (n_uniform, 3) finite values.
        """
        if self._uniform is None:
            path = self.root / UNIFORM_NAME
            if not path.is_file():
                raise FileNotFoundError(f"{path}: missing; re-run prepare to rebuild it")
            data = path.read_bytes()
            expected = self.manifest.get(UNIFORM_SHA_KEY)
            if expected is not None and hashlib.sha256(data).hexdigest() != expected:
                raise ValueError(f"{path}: checksum mismatch (corrupt cache file); re-run prepare to rebuild it")
            try:
                positions = np.load(io.BytesIO(data), allow_pickle=False)
            except Exception as exc:  # format errors of many kinds: all mean "corrupt"
                raise ValueError(f"{path}: not a readable .npy ({type(exc).__name__}); re-run prepare") from exc
            n = self.manifest.get("n_uniform")
            if positions.ndim != 2 or positions.shape[1] != 3 or (n is not None and positions.shape[0] != int(n)):
                raise ValueError(f"{path}: shape {positions.shape}, expected ({n}, 3); re-run prepare")
            if not np.all(np.isfinite(positions)):
                raise ValueError(f"{path}: contains NaN or inf; re-run prepare to rebuild it")
            self._uniform = positions
        return self._uniform

    def find_corrupt(self) -> list[str]:
        """Shape ids whose file is missing or fails its checksum, plus ``UNIFORM_NAME`` when the shared
        positions do; empty when the whole collection is intact (reads every file once)."""
        bad = [s for s in self.shape_ids if not self.verify(s)]
        path = self.root / UNIFORM_NAME
        expected = self.manifest.get(UNIFORM_SHA_KEY)
        if not path.is_file() or (expected is not None and sha256_file(path) != expected):
            bad.append(UNIFORM_NAME)
        return bad

    def shape_path(self, shape_id: str) -> Path:
        """Path of the npz of a shape listed in the manifest."""
        entry = self.manifest.get("shapes", {}).get(shape_id)
        if entry is None:
            raise KeyError(f"shape {shape_id!r} is not in {self.root / MANIFEST_NAME}")
        return self.root / entry["file"]

    def load(self, shape_id: str, verify: bool = True) -> dict[str, np.ndarray]:
        """Arrays of one shape (keys as in the module docstring).

        Raises:
            KeyError: unknown shape id.
            ValueError: the file's checksum differs from the manifest or it does not decode.
        """
        path = self.shape_path(shape_id)
        if not path.is_file():
            raise FileNotFoundError(f"{path}: shape file missing; re-run prepare")
        data = path.read_bytes()
        if verify:
            expected = self.manifest["shapes"][shape_id].get("sha256")
            actual = hashlib.sha256(data).hexdigest()
            if actual != expected:
                raise ValueError(f"{path}: checksum mismatch (corrupt cache file); re-run prepare to rebuild it")
        return decode_npz(data, str(path))

    def verify(self, shape_id: str) -> bool:
        """True when the shape's file exists and matches its manifest checksum."""
        try:
            path = self.shape_path(shape_id)
            return path.is_file() and sha256_file(path) == self.manifest["shapes"][shape_id].get("sha256")
        except (KeyError, FileNotFoundError):
            return False


def _read_failures(root: Path) -> tuple[list[tuple[str, str]], str]:
    """(file or id, reason) of the failed shapes in failures.json, and the line about ignored files."""
    path = root / FAILURES_NAME
    if not path.is_file():
        return [], ""
    try:
        data = json.loads(path.read_text())
        failed = [(str(f.get("file") or f.get("shape_id")), str(f["reason"])) for f in data if "ignored" not in f]
        ignored = next((str(f["reason"]) for f in data if "ignored" in f), "")
        return failed, ignored
    except (OSError, ValueError, KeyError, TypeError, AttributeError):
        return [], ""


def open_collection(root: str | Path) -> PreparedCollection:
    """Open a prepared collection folder (as returned in ``PreparedCollection.root``).

    Raises:
        FileNotFoundError: no such folder or no manifest in it.
        ValueError: unreadable manifest.
    """
    folder = Path(root).expanduser()
    manifest = read_manifest(folder)
    if manifest is None:
        raise FileNotFoundError(f"{folder}: no {MANIFEST_NAME}; run prepare first")
    ids = list(manifest.get("shape_ids") or [])
    missing = [s for s in ids if s not in manifest["shapes"]]
    if missing:
        raise ValueError(f"{folder / MANIFEST_NAME}: shape_ids without entries: {missing[:5]}")
    failures, ignored = _read_failures(folder)
    return PreparedCollection(
        root=folder,
        shape_ids=ids,
        label_names=manifest.get("label_names"),
        failures=failures,
        n_prepared_now=0,
        manifest=manifest,
        ignored=ignored,
    )


def remove_stale_temp_files(folder: Path, older_than_s: float = 3600.0) -> int:
    """Delete leftovers of interrupted atomic writes (``.<name>.*.tmp``) older than the given age."""
    removed = 0
    now = time.time()
    for tmp in folder.glob(".*.tmp"):
        with contextlib.suppress(OSError):
            if now - tmp.stat().st_mtime > older_than_s:
                os.unlink(tmp)
                removed += 1
    return removed


def write_shape(root: Path, shape_id: str, arrays: dict[str, np.ndarray]) -> tuple[str, str]:
    """Write one shape atomically; returns (file relative to root, sha256 of its bytes)."""
    data = encode_npz(arrays)
    rel = f"{SHAPES_DIR}/{shape_file_name(shape_id)}"
    atomic_write_bytes(root / rel, data)
    return rel, hashlib.sha256(data).hexdigest()
