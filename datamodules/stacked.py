"""The stacked copy of a prepared collection: every shape's arrays in one uncompressed file, read at setup.

A prepared collection keeps one compressed npz per shape (with its checksum in the manifest), which suits
preparing and checking shapes one by one; a datamodule wants them all in memory, stacked along a shape axis.
Inflating every file at each setup is most of a stage's fixed cost on a large collection, so the first setup
writes the stack, uncompressed with its own checksum, to `<root>/stacked/` (named by the shape ids and their
checksums) and later setups read it back (figures: docs/experiments/training-speed.md).
"""

from __future__ import annotations

import hashlib
import json
import zipfile
from pathlib import Path

import numpy as np

from datamodules.cache import PreparedCollection
from geometry.io import atomic_save_arrays

#: Above this many bytes of samples the in-memory datamodule refuses a collection.
_MEMORY_LIMIT_BYTES = 2 * 1024**3
#: Sub-folder of a prepared collection holding its shapes' arrays stacked, uncompressed (`load_collection_arrays`).
STACKED_DIR = "stacked"
_STACKED_CHECKSUM = "_sha256"


def _stacked_path(collection: PreparedCollection) -> Path:
    """Where the stacked copy of exactly these shape files lives: named by their ids and checksums."""
    shapes = collection.manifest["shapes"]
    listing = json.dumps([[s, shapes[s].get("sha256")] for s in collection.shape_ids])
    return collection.root / STACKED_DIR / f"{hashlib.sha256(listing.encode()).hexdigest()[:16]}.npz"


def _arrays_digest(arrays: dict[str, np.ndarray]) -> np.ndarray:
    digest = hashlib.sha256()
    for key in sorted(arrays):
        digest.update(key.encode())
        digest.update(np.ascontiguousarray(arrays[key]).data)
    return np.frombuffer(digest.digest(), dtype=np.uint8)


def _read_stacked(path: Path) -> dict[str, np.ndarray] | None:
    """The stacked arrays at `path`, None when the file is missing, unreadable or fails its checksum."""
    try:
        with np.load(path, allow_pickle=False) as npz:
            arrays = {key: npz[key] for key in npz.files}
    except (OSError, ValueError, EOFError, zipfile.BadZipFile):
        return None
    expected = arrays.pop(_STACKED_CHECKSUM, None)
    return arrays if expected is not None and np.array_equal(expected, _arrays_digest(arrays)) else None


def _write_stacked(path: Path, arrays: dict[str, np.ndarray]) -> None:
    """Write the stacked copy (atomically) and drop copies of other shape files; a full disk only costs speed."""
    try:
        atomic_save_arrays(path, {**arrays, _STACKED_CHECKSUM: _arrays_digest(arrays)}, compressed=False)
        for other in path.parent.glob("*.npz"):
            if other != path:
                other.unlink(missing_ok=True)
    except OSError as exc:
        print(f"note: could not write the stacked copy {path} ({exc}); the collection loads shape by shape")


def load_collection_arrays(collection: PreparedCollection) -> dict[str, np.ndarray]:
    """Stack every shape of a collection: ``uniform_sdf (S, Nu)``, ``near_points (S, Ng, 3)``, ... (checksums verified).

    The first call writes the stack, uncompressed with its own checksum, to `<root>/stacked/`; later calls
    for the same shape files check their checksums and read it back instead of inflating every file again.

    Raises:
        ValueError: a file is corrupt (checksum) or shapes disagree in their sample counts.
    """
    if not collection.shape_ids:
        raise ValueError(f"{collection.root}: the collection has no prepared shapes")
    total = sum(
        (collection.root / collection.manifest["shapes"][s]["file"]).stat().st_size for s in collection.shape_ids
    )
    if total > _MEMORY_LIMIT_BYTES:
        raise ValueError(
            f"{collection.root}: {total / 1e9:.1f} GB of samples is more than this in-memory datamodule holds "
            f"({_MEMORY_LIMIT_BYTES / 1e9:.0f} GB); prepare fewer samples per shape or fewer shapes"
        )
    path = _stacked_path(collection)
    # The shape files are still checked (a hash, no inflating): a corrupt one fails as it would without the copy.
    if path.is_file() and all(collection.verify(s) for s in collection.shape_ids):
        stacked_copy = _read_stacked(path)
        if stacked_copy is not None:
            return stacked_copy
    first = collection.load(collection.shape_ids[0])
    stacked = {key: np.empty((len(collection.shape_ids), *value.shape), value.dtype) for key, value in first.items()}
    for i, shape_id in enumerate(collection.shape_ids):
        arrays = first if i == 0 else collection.load(shape_id)
        for key, out in stacked.items():
            if key not in arrays or arrays[key].shape != out.shape[1:]:
                raise ValueError(
                    f"{collection.shape_path(shape_id)}: array {key!r} has shape "
                    f"{None if key not in arrays else arrays[key].shape}, expected {out.shape[1:]}"
                )
            out[i] = arrays[key]
    _write_stacked(path, stacked)
    return stacked
