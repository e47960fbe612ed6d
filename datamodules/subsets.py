"""The fixed subset of the shared uniform positions that validation, evaluation and the editor encode from.

One subset for every shape of a collection and every reader of the trained encoders (the validation loaders,
the batch-norm refresh, `ShapeEditor`), drawn by farthest-point sampling (or at random, `data.encode_subset`)
and kept with the prepared collection in `<root>/subsets/`, so each process and each collection samples it once.
"""

from __future__ import annotations

import hashlib
import zipfile
from pathlib import Path

import numpy as np

from datamodules.config import ENCODE_SUBSETS
from geometry.io import atomic_save_arrays
from geometry.sampling import farthest_point_sampling

#: Sub-folder of a prepared collection keeping its farthest-point encode subsets (`fixed_uniform_subset`).
SUBSETS_DIR = "subsets"

_SUBSETS: dict[tuple, np.ndarray] = {}


def fixed_uniform_subset(
    positions: np.ndarray, n: int, seed: int = 0, method: str = "farthest", cache_root: str | Path | None = None
) -> np.ndarray:
    """Sorted row indices `(min(n, N),)` of the fixed subset of the shared uniform positions `(N, 3)` that
    validation, evaluation and `ShapeEditor` encode from.

    method "farthest": farthest-point sampling from row `seed mod N`. Evenly spread positions matter for
    every reading that moves with the shape: an encoder reads a translated shape through the distances at
    fixed positions, and the clumps and holes of a random subset make it misread the motion by an amount
    that depends on the draw. The shapes of a collection are aligned, so one draw's error is common to all
    of them instead of averaging out; evenly spread positions make it small (figures:
    docs/experiments/amd-no-bf16.md). method "random": drawn by a generator seeded with `seed`.

    One subset for all of them: a PointNet max pool over one set of positions carries an offset common to
    every shape, which a training batch's norm removes (one subset per batch) but running statistics do
    not; the batch-norm refresh (`fixed_train_dataloader`) computes the statistics at these positions.

    Farthest-point sampling is slow next to a stage's setup (docs/experiments/training-speed.md), so it is
    paid once per process (an in-memory memo) and, with `cache_root` (a prepared collection's folder), once per collection: the
    subset is kept in `<cache_root>/subsets/` and read back when it is a valid subset of this size."""
    n_total = len(positions)
    n = min(int(n), n_total)
    digest = hashlib.sha1(np.ascontiguousarray(positions, dtype=np.float32).tobytes()).hexdigest()
    key = (digest, n, int(seed), method)
    if key in _SUBSETS:  # every callback's editor asks again
        return _SUBSETS[key].copy()
    if method not in ENCODE_SUBSETS:
        raise ValueError(f"encode_subset must be one of {ENCODE_SUBSETS}, got {method!r}")
    stored = (
        None
        if cache_root is None or method != "farthest"
        else Path(cache_root) / SUBSETS_DIR / f"{method}-{n}-{int(seed)}-{digest[:16]}.npz"
    )
    chosen = _read_subset(stored, n, n_total) if stored is not None and stored.is_file() else None
    if chosen is None:
        if method == "farthest":
            chosen = farthest_point_sampling(
                np.asarray(positions, dtype=np.float64), n, start_index=int(seed) % n_total
            )
        else:
            chosen = np.random.default_rng(int(seed)).choice(n_total, size=n, replace=False)
        chosen = np.sort(chosen).astype(np.int64)
        if stored is not None:
            try:
                atomic_save_arrays(stored, {"indices": chosen}, compressed=False)
            except OSError as exc:
                print(f"note: could not keep the encode subset in {stored} ({exc}); the next process samples it again")
    _SUBSETS[key] = chosen
    return _SUBSETS[key].copy()


def _read_subset(path: Path, n: int, n_total: int) -> np.ndarray | None:
    """The sorted indices kept at `path`, or None when the file is unreadable or not n distinct sorted indices
    into range(n_total) (it is then sampled and written again)."""
    try:
        with np.load(path) as stored:
            indices = np.asarray(stored["indices"])
    except (OSError, ValueError, KeyError, zipfile.BadZipFile):
        return None
    valid = (
        indices.shape == (n,)
        and indices.dtype == np.int64
        and (n == 0 or (indices[0] >= 0 and indices[-1] < n_total))
        and bool(np.all(np.diff(indices) > 0))
    )
    return indices if valid else None
