"""Reading a handles file: the handles stage's output (`handles.npz`) or a user-given `handles_file`."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np


def load_handles(path: str | Path, shape_ids: Sequence[str], k: int | None = None) -> np.ndarray:
    """Handles (n_shapes, k, 3) float32 in the order of `shape_ids`.

    path: an .npz with an array `handles` (n, k, 3) and optionally `shape_ids` (n,) (then rows are matched by
    id), or an .npy of the array (rows in collection order). k: the expected handle count (None: any).
    Raises FileNotFoundError for a missing file, ValueError naming the file and what is wrong otherwise.
    """
    file = Path(path)
    if not file.is_file():
        raise FileNotFoundError(f"handles file {str(file)!r} does not exist")
    ids = None
    if file.suffix == ".npy":
        handles = np.asarray(np.load(file, allow_pickle=False), dtype=np.float32)
    else:
        with np.load(file, allow_pickle=False) as npz:
            if "handles" not in npz.files:
                raise ValueError(f"{file}: no 'handles' array of shape (n_shapes, k, 3) (has {npz.files})")
            handles = np.asarray(npz["handles"], dtype=np.float32)
            ids = [str(s) for s in npz["shape_ids"]] if "shape_ids" in npz.files else None
    if handles.ndim != 3 or handles.shape[2] != 3:
        raise ValueError(f"{file}: handles must have shape (n_shapes, k, 3), got {handles.shape}")
    if ids is not None:
        position = {s: i for i, s in enumerate(ids)}
        missing = [s for s in shape_ids if s not in position]
        if missing:
            raise ValueError(f"{file}: no handles for shapes {missing[:5]}")
        handles = handles[[position[s] for s in shape_ids]]
    elif handles.shape[0] != len(shape_ids):
        raise ValueError(
            f"{file}: {handles.shape[0]} handle sets for {len(shape_ids)} shapes "
            "(one row of k points per shape of the collection)"
        )
    if k is not None and handles.shape[1] != k:
        raise ValueError(f"{file}: {handles.shape[1]} handles per shape, expected k={k} (network.n_handles)")
    if not np.isfinite(handles).all():
        raise ValueError(f"{file}: handles contain NaN or infinite values")
    return np.ascontiguousarray(handles)
