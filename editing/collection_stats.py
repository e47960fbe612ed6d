"""What a run's training collection looks like to its model, kept once per run for the fit reports of
users' meshes (`editing.familiarity`).

- the training shapes' encoded handle sets (n, k, 3) and each one's distance to the nearest other one
  (the flattened 3k-vector's Euclidean distance: the units of the uniqueness protocol,
  `experiments.protocols.latent_properties.handle_uniqueness`);
- their normalised bounding-box extents (n, 3) (the collection's proportions);
- the reference reconstruction Chamfer x100: the held-out median of the run's evaluation
  (``evaluate/metrics.json``, ``recon_chamfer_x100_median``) when it has run, else the median over up to
  ``MAX_REFERENCE_SHAPES`` held-out shapes reconstructed here, at the resolution, level and point count that
  a user's mesh is then measured with.

They are kept in ``<run>/editing/collection_stats.npz`` (written atomically) and recomputed when the file is
missing or stale: made for another checkpoint, collection, encoder subset or evaluation. A run folder that
cannot be written keeps them in memory.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from datamodules.shape_datamodule import split_indices
from editing.run_folder import read_config_value, stage_file
from geometry.chamfer import unit_sphere_chamfer_x100
from geometry.io import atomic_save_npz
from geometry.sampling import sample_mesh_surface

__all__ = ["CollectionStats", "collection_stats", "nearest_distances", "STATS_FILE", "MAX_REFERENCE_SHAPES"]

#: Where a run keeps them, relative to the run folder.
STATS_FILE = Path("editing") / "collection_stats.npz"
#: Held-out shapes reconstructed for the reference Chamfer when the evaluation has not run.
MAX_REFERENCE_SHAPES = 16
#: Bump when what is stored changes: older files are then recomputed.
_FORMAT = 1
# The evaluation's own defaults (experiments/config.py), for runs whose config does not name them.
_DEFAULT_RESOLUTION = 128
_DEFAULT_POINTS = 30000


@dataclass
class CollectionStats:
    """The training collection as the model sees it (see the module docstring).

    train_ids: the training split's shape ids (n,); handles: their encodings' handles (n, k, 3);
    nn_distances: each one's handle distance to the nearest other training shape's (n,); extents: their
    normalised bounding-box sides (n, 3); recon_median: the reference reconstruction Chamfer x100 (nan when
    unknown) and recon_source where it comes from; resolution / level / surface_points: how a
    reconstruction is meshed and sampled to be compared with it.
    """

    train_ids: list[str]
    handles: np.ndarray
    nn_distances: np.ndarray
    extents: np.ndarray
    recon_median: float
    recon_source: str
    resolution: int
    level: float
    surface_points: int
    key: dict = field(default_factory=dict)

    @property
    def handle_limit(self) -> float:
        """The 99th percentile of the nearest-neighbour distances: beyond it a shape is as far from the
        collection as only 1% of the collection's own shapes are from one another."""
        return float(np.percentile(self.nn_distances, 99.0))

    def to_arrays(self) -> dict[str, np.ndarray]:
        return {
            "train_ids": np.array(self.train_ids, dtype=str),
            "handles": self.handles.astype(np.float32),
            "nn_distances": self.nn_distances.astype(np.float64),
            "extents": self.extents.astype(np.float64),
            "recon_median": np.float64(self.recon_median),
            "recon_source": np.array(self.recon_source),
            "resolution": np.int64(self.resolution),
            "level": np.float64(self.level),
            "surface_points": np.int64(self.surface_points),
            "key": np.array(json.dumps(self.key, sort_keys=True)),
        }

    @classmethod
    def from_arrays(cls, data: Any) -> CollectionStats:
        return cls(
            train_ids=[str(s) for s in data["train_ids"]],
            handles=np.asarray(data["handles"], dtype=np.float32),
            nn_distances=np.asarray(data["nn_distances"], dtype=np.float64),
            extents=np.asarray(data["extents"], dtype=np.float64),
            recon_median=float(data["recon_median"]),
            recon_source=str(data["recon_source"]),
            resolution=int(data["resolution"]),
            level=float(data["level"]),
            surface_points=int(data["surface_points"]),
            key=json.loads(str(data["key"])),
        )


def nearest_distances(query: np.ndarray, reference: np.ndarray, exclude_self: bool = False) -> np.ndarray:
    """Euclidean distance of each flattened handle set of query (m, k, 3) to the nearest of reference
    (n, k, 3) -> (m,); exclude_self (query is reference): the nearest other one."""
    from scipy.spatial import cKDTree

    q = np.asarray(query, dtype=np.float64).reshape(len(query), -1)
    r = np.asarray(reference, dtype=np.float64).reshape(len(reference), -1)
    if len(r) < (2 if exclude_self else 1):
        raise ValueError(
            f"nearest distances need {'2' if exclude_self else '1'} or more reference shapes, got {len(r)}"
        )
    dist, _ = cKDTree(r).query(q, k=2 if exclude_self else 1)
    return dist[:, 1] if exclude_self else dist


def _splits(editor: Any) -> tuple[list[str], list[str], list[str]]:
    """The run's seeded (train, val, test) split of the collection, as shape ids (the datamodule's split)."""
    run = editor.run_dir
    ids = [str(s) for s in editor.collection.shape_ids]
    fractions = [read_config_value(run, f"data.{k}", d) if run else d for k, d in _SPLIT_DEFAULTS]
    parts = split_indices(len(ids), float(fractions[0]), float(fractions[1]), int(fractions[2]))
    return tuple([ids[i] for i in part] for part in parts)  # type: ignore[return-value]


_SPLIT_DEFAULTS = (("val_fraction", 0.1), ("test_fraction", 0.1), ("split_seed", 0))


def _metrics(run: Path | None) -> tuple[dict, Path | None]:
    """The run's evaluation metrics ({} when it has not run) and their file."""
    if run is None:
        return {}, None
    path = stage_file(run, "evaluate", "metrics.json")
    try:
        return json.loads(path.read_text()), path
    except (OSError, json.JSONDecodeError):
        return {}, None


def _file_id(path: Path | None) -> list | None:
    if path is None or not path.is_file():
        return None
    st = path.stat()
    return [str(path.resolve()), st.st_size, st.st_mtime_ns]


def _key(editor: Any, metrics_path: Path | None) -> dict:
    run = editor.run_dir
    ckpt = stage_file(run, "autoencoder", "autoencoder.ckpt") if run is not None else None
    return {
        "format": _FORMAT,
        "checkpoint": _file_id(ckpt),
        "metrics": _file_id(metrics_path),
        "collection": str(getattr(editor.collection, "root", "")),
        "n_shapes": len(editor.collection.shape_ids),
        "encode_points": len(editor.encode_positions),
        "encode_positions": hashlib.sha1(np.ascontiguousarray(editor.encode_positions, np.float32)).hexdigest()[:16],
    }


def recon_chamfer(editor: Any, latent: Any, truth: np.ndarray, resolution: int, level: float, n_points: int) -> float:
    """Chamfer x100 of a latent's reconstruction (meshed at resolution / level, n_points sampled, seed 3)
    to truth points (N, 3), as the evaluation measures it; inf when the reconstruction is empty."""
    mesh = editor.decode_mesh(latent, resolution=resolution, level=level)
    return mesh_chamfer(mesh, truth, n_points)


def mesh_chamfer(mesh: Any, truth: np.ndarray, n_points: int) -> float:
    """Chamfer x100 of a mesh's n_points surface samples (seed 3) to truth points (N, 3); inf for an empty mesh."""
    if len(mesh.faces) == 0:
        return float("inf")
    points, _, _ = sample_mesh_surface(mesh, int(n_points), seed=3)
    return unit_sphere_chamfer_x100(points, truth)


def _compute(editor: Any, key: dict, metrics: dict) -> CollectionStats:
    run = editor.run_dir
    train, val, test = _splits(editor)
    if len(train) < 2:
        train = [str(s) for s in editor.collection.shape_ids]
    latents = editor.encode_many(train)
    handles = np.stack([lat.handles.cpu().numpy() for lat in latents]).astype(np.float32)
    extents = np.stack([np.ptp(np.asarray(editor.collection.load(i)["surface_points"]), axis=0) for i in train])
    resolution = int(
        read_config_value(run, "evaluation.mesh_resolution", _DEFAULT_RESOLUTION) if run else _DEFAULT_RESOLUTION
    )
    level = float(read_config_value(run, "evaluation.mesh_level", 0.0) if run else 0.0)
    median = metrics.get("recon_chamfer_x100_median")
    if median is not None and np.isfinite(float(median)):
        points = int(read_config_value(run, "evaluation.surface_points", _DEFAULT_POINTS))
        source = f"held-out median of the run's evaluation ({key['metrics'][0]})"
        median = float(median)
    else:
        held = (test or val or train)[:MAX_REFERENCE_SHAPES]
        truths = [np.asarray(editor.collection.load(i)["surface_points"], dtype=np.float64) for i in held]
        points = int(min(len(t) for t in truths))
        values = [
            recon_chamfer(editor, lat, t, resolution, level, points) for lat, t in zip(editor.encode_many(held), truths)
        ]
        finite = [v for v in values if np.isfinite(v)]
        median = float(np.median(finite)) if finite else float("nan")
        split = "held-out" if (test or val) else "training"
        source = f"median over {len(finite)} of {len(held)} {split} shapes reconstructed at resolution {resolution}"
    return CollectionStats(
        train_ids=train,
        handles=handles,
        nn_distances=nearest_distances(handles, handles, exclude_self=True),
        extents=extents,
        recon_median=median,
        recon_source=source,
        resolution=resolution,
        level=level,
        surface_points=points,
        key=key,
    )


def collection_stats(editor: Any) -> CollectionStats:
    """The statistics of the editor's run (kept on the editor, and in the run folder when it has one):
    read back when fresh, else computed (a batch encode of the training split; without an evaluation, a
    few held-out reconstructions) and written atomically. Raises ValueError for an editor without a
    collection."""
    if editor.collection is None:
        raise ValueError("a fit report needs the run's training collection; this editor has none")
    metrics, metrics_path = _metrics(editor.run_dir)
    key = _key(editor, metrics_path)
    cached = getattr(editor, "_collection_stats", None)
    if cached is not None and cached.key == key:
        return cached
    path = None if editor.run_dir is None else Path(editor.run_dir) / STATS_FILE
    stats = None
    if path is not None and path.is_file():
        try:
            with np.load(path, allow_pickle=False) as data:
                stats = CollectionStats.from_arrays(data)
        except (OSError, ValueError, KeyError, json.JSONDecodeError):
            stats = None  # torn or from another format: recomputed
        if stats is not None and stats.key != key:
            stats = None
    if stats is None:
        stats = _compute(editor, key, metrics)
        if path is not None:
            try:
                path.parent.mkdir(parents=True, exist_ok=True)
                atomic_save_npz(path, **stats.to_arrays())
            except OSError:  # a read-only run folder: kept in memory only
                pass
    editor._collection_stats = stats
    return stats
