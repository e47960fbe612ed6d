"""LightningDataModule over a prepared collection: seeded splits and batches of SDF / surface samples.

Every batch is a dict:

- ``index``: (B,) long, position in the collection's ``shape_ids``;
- ``surface``: (B, Ns, 3), ``surface_normals``: (B, Ns, 3), ``surface_labels``: (B, Ns) long (-1 unknown);
- ``uniform``: (B, Nu, 4) xyz + sdf at the SAME subset of the shared positions for all items of the
  batch (a fresh random subset per training batch, a fixed one for val/test/predict);
- ``near``: (B, Ng, 4) xyz + sdf, a per-item subset of the near-surface samples;
- ``handles``: (B, k, 3), only when ``handles_path`` was given.

The collection is loaded into memory at setup (a 64-shape collection is about 45 MB), verifying each
file against its manifest checksum.
"""

from __future__ import annotations

import hashlib
import json
import math
import zipfile
from pathlib import Path

import lightning as L
import numpy as np
import torch
from torch.utils.data import DataLoader, Dataset

from datamodules.augment import HandleAugmentation, principal_projection
from datamodules.cache import PreparedCollection, open_collection
from datamodules.config import ENCODE_SUBSETS, AugmentConfig, DataConfig
from datamodules.handles_file import load_handles
from geometry.io import atomic_save_arrays
from geometry.sampling import farthest_point_sampling

__all__ = [
    "ShapeDataModule",
    "ShapeDataset",
    "split_indices",
    "load_collection_arrays",
    "random_subsets",
    "gather_rows",
]

_MEMORY_LIMIT_BYTES = 2 * 1024**3


def split_indices(
    n: int, val_fraction: float, test_fraction: float, seed: int
) -> tuple[list[int], list[int], list[int]]:
    """Seeded disjoint (train, val, test) index lists covering range(n), each sorted.

    A split with a positive fraction gets at least one shape; train must keep at least one.

    Raises:
        ValueError: fractions outside [0, 1) or nothing left for training.
    """
    for name, value in (("val_fraction", val_fraction), ("test_fraction", test_fraction)):
        if not 0.0 <= float(value) < 1.0:
            raise ValueError(f"{name} must be in [0, 1), got {value}")
    n_val = max(1, round(val_fraction * n)) if val_fraction > 0 else 0
    n_test = max(1, round(test_fraction * n)) if test_fraction > 0 else 0
    if n - n_val - n_test < 1:
        raise ValueError(
            f"{n} shapes cannot be split into val_fraction={val_fraction}, test_fraction={test_fraction} "
            "and a non-empty training split"
        )
    order = np.random.default_rng(seed).permutation(n)
    val = sorted(int(i) for i in order[:n_val])
    test = sorted(int(i) for i in order[n_val : n_val + n_test])
    train = sorted(int(i) for i in order[n_val + n_test :])
    return train, val, test


#: Sub-folder of a prepared collection holding its shapes' arrays stacked, uncompressed (`load_collection_arrays`).
STACKED_DIR = "stacked"
_STACKED_CHECKSUM = "_sha256"
#: Sub-folder of a prepared collection keeping its farthest-point encode subsets (`fixed_uniform_subset`).
SUBSETS_DIR = "subsets"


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
    for the same shape files check their checksums and read it back (airplanes, 448 shapes: 7 s shape by
    shape, inflating each file).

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


class ShapeDataset(Dataset):
    """Items of one split. ``__getitem__`` returns per-item tensors; the uniform subset is cut in collate.

    Args:
        data: the datamodule's in-memory tensors (the cache files' keys, with ``near (S, Ng, 4)`` in place of
            ``near_points`` and ``near_sdf``, plus ``uniform_positions``).
        indices: collection positions of this split.
        near_per_item, surface_per_item: per-item subset sizes.
        fixed_seed: None = fresh random subsets (torch RNG); an int = the same subsets every epoch.
    """

    def __init__(
        self,
        data: dict[str, torch.Tensor],
        indices: list[int],
        near_per_item: int,
        surface_per_item: int,
        fixed_seed: int | None = None,
        handles: torch.Tensor | None = None,
    ) -> None:
        self.data = data
        self.indices = list(indices)
        self.near_per_item = int(near_per_item)
        self.surface_per_item = int(surface_per_item)
        self.fixed_seed = fixed_seed
        self.handles = handles

    def __len__(self) -> int:
        return len(self.indices)

    def _subset(self, n_total: int, k: int, generator: torch.Generator | None) -> torch.Tensor:
        return torch.randperm(n_total, generator=generator)[:k]

    def __getitem__(self, i: int) -> dict[str, torch.Tensor]:
        index = self.indices[i]
        generator = None
        if self.fixed_seed is not None:
            generator = torch.Generator().manual_seed(int(self.fixed_seed) * 1_000_003 + index)
        d = self.data
        s = self._subset(d["surface_points"].shape[1], self.surface_per_item, generator)
        g = self._subset(d["near"].shape[1], self.near_per_item, generator)
        batch = self._gather(torch.tensor([index], dtype=torch.long), s[None], g[None])
        return {key: value[0] for key, value in batch.items()}

    def __getitems__(self, positions: list[int]) -> list[dict[str, torch.Tensor]] | dict[str, torch.Tensor]:
        """The items at `positions` (what the DataLoader asks for a batch). Fresh subsets are drawn for the
        whole batch at once (`random_subsets`) and returned already stacked, `(B, ...)` per key, which
        `UniformSubsetCollate` takes as they are; fixed subsets stay per item (a list of items), where they
        are a function of the seed and the shape."""
        if self.fixed_seed is not None:
            return [self[i] for i in positions]
        index = torch.tensor([self.indices[i] for i in positions], dtype=torch.long)
        d = self.data
        s = random_subsets(len(index), d["surface_points"].shape[1], self.surface_per_item)
        g = random_subsets(len(index), d["near"].shape[1], self.near_per_item)
        return self._gather(index, s, g)

    def _gather(self, index: torch.Tensor, s: torch.Tensor, g: torch.Tensor) -> dict[str, torch.Tensor]:
        """Collection positions `index (B,)`, surface and near subsets `s (B, ks)`, `g (B, kg)` -> the items'
        arrays stacked: surface `(B, ks, 3)`, near `(B, kg, 4)`, ..."""
        d = self.data
        batch = {
            "index": index,
            "surface": gather_rows(d["surface_points"], index, s),
            "surface_normals": gather_rows(d["surface_normals"], index, s),
            "surface_labels": gather_rows(d["surface_labels"], index, s),
            "near": gather_rows(d["near"], index, g),
        }
        if self.handles is not None:
            batch["handles"] = self.handles[index]
        return batch


def gather_rows(array: torch.Tensor, index: torch.Tensor, columns: torch.Tensor) -> torch.Tensor:
    """array `(S, N, ...)`, shapes `index (B,)`, per-shape sample indices `columns (B, k)` -> `(B, k, ...)`,
    `array[index[:, None], columns]` as one `index_select` over the flattened first two axes (advanced
    indexing with two index tensors ran 2x slower on a batch's 65,536 near samples)."""
    flat = (index[:, None] * array.shape[1] + columns).flatten()
    return array.flatten(0, 1).index_select(0, flat).view(*columns.shape, *array.shape[2:])


def random_subsets(rows: int, n_total: int, k: int) -> torch.Tensor:
    """`(rows, k)` long indices into range(n_total): each row a uniformly random k-subset in random order
    (sampling without replacement), from the torch RNG.

    Each row draws a little more than the expected number of uniform indices it takes to meet k distinct ones
    (n_total ln(n_total / (n_total - k))) and keeps its first k distinct ones in draw order: sequential
    sampling that skips repeats, which is sampling without replacement. A value's first draw is found by a
    scatter of draw positions (min) into an `(rows, n_total)` int32 table, a fill where a permutation or the
    top k of n_total random keys sorts or selects over n_total per row (2048 of 32,768 near samples for 32
    shapes: the top-k draw was 16.5-19 ms of a 28 ms canonicalizer batch). A row that met fewer than k
    distinct indices (improbable: the margin is 4 standard deviations and more) and every row of a large k
    (k > n_total / 8, where the table is no cheaper than the keys) take the top k of random keys instead."""
    if not 0 <= k <= n_total:
        raise ValueError(f"random_subsets: need 0 <= k <= n_total, got k={k}, n_total={n_total}")

    def top_k_keys(n_rows: int) -> torch.Tensor:  # sorted keys: the subset in random order
        return torch.rand(n_rows, n_total).topk(k, dim=1).indices

    if k > n_total // 8:
        return top_k_keys(rows)
    n_draws = int(math.ceil(n_total * math.log(n_total / (n_total - k)) + 4 * math.sqrt(k) + 16))
    draws = torch.randint(n_total, (rows, n_draws))
    position = torch.arange(n_draws, dtype=torch.int32).expand(rows, -1)
    first_draw = torch.full((rows, n_total), n_draws, dtype=torch.int32).scatter_reduce_(1, draws, position, "amin")
    kept = first_draw.gather(1, draws) == position  # (rows, n_draws): a value's first draw
    rank = kept.cumsum(dim=1)
    # The first k kept draws go to their columns; every other draw to a spare column k, then cut off.
    column = torch.where(kept & (rank <= k), rank - 1, k)
    subsets = torch.empty(rows, k + 1, dtype=torch.long).scatter_(1, column, draws)[:, :k]
    short = rank[:, -1] < k
    if bool(short.any()):
        subsets[short] = top_k_keys(int(short.sum()))
    return subsets


_SUBSETS: dict[tuple, np.ndarray] = {}


def fixed_uniform_subset(
    positions: np.ndarray, n: int, seed: int = 0, method: str = "farthest", cache_root: str | Path | None = None
) -> np.ndarray:
    """Sorted row indices `(min(n, N),)` of the fixed subset of the shared uniform positions `(N, 3)` that
    validation, evaluation and `ShapeEditor` encode from.

    method "farthest": farthest-point sampling from row `seed mod N`. Evenly spread positions matter for
    every reading that moves with the shape: an encoder reads a translated shape through the distances at
    fixed positions, and the clumps and holes of a random subset make it misread the motion by an amount
    that depends on the draw (a near-surface centroid of an airplane following a 0.08 shift: standard
    deviation 0.2-0.3 of the shift over random draws of 2048 positions). The shapes of a collection are
    aligned, so one draw's error is common to all of them instead of averaging out (held-out airplanes,
    median over 24 shapes x 3 axes: 0.865 of the shift at the random subset of seed 0, 0.984 at this one).
    method "random": drawn by a generator seeded with `seed`.

    One subset for all of them: a PointNet max pool over one set of positions carries an offset common to
    every shape, which a training batch's norm removes (one subset per batch) but running statistics do
    not; the batch-norm refresh (`fixed_train_dataloader`) computes the statistics at these positions.

    Farthest-point sampling takes seconds (2048 of 32,768 positions: 2.6 s), paid once per process (an
    in-memory memo) and, with `cache_root` (a prepared collection's folder), once per collection: the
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


class UniformSubsetCollate:
    """Stacks items and adds ``uniform`` (B, Nu, 4): one subset of the shared positions for the whole batch.

    ``fixed`` (Nu,) indices give the same subset for every batch (val/test); None draws a fresh one.
    ``augment`` (training batches with handles): replaces every item by an augmented shape sampled at the
    same subset, and its handles by the augmented targets; a paired augmentation also adds
    ``pair_index`` (P, 2) (perturbed item, the same shape unperturbed) and copies the other keys alike.
    """

    def __init__(
        self,
        uniform_positions: torch.Tensor,
        uniform_sdf: torch.Tensor,
        per_item: int,
        fixed: torch.Tensor | None = None,
        augment: HandleAugmentation | None = None,
    ) -> None:
        self.positions = uniform_positions
        self.sdf = uniform_sdf
        self.per_item = int(per_item)
        self.fixed = fixed
        self.augment = augment

    def __call__(self, items: list[dict[str, torch.Tensor]] | dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        """items: a list of per-item dicts, or one dict of them stacked (`ShapeDataset.__getitems__`)."""
        batch = (
            dict(items)
            if isinstance(items, dict)
            else {key: torch.stack([item[key] for item in items]) for key in items[0]}
        )
        n_items = len(batch["index"])
        subset = self.fixed if self.fixed is not None else random_subsets(1, self.positions.shape[0], self.per_item)[0]
        xyz = self.positions[subset]  # (Nu, 3)
        sdf = gather_rows(self.sdf, batch["index"], subset.expand(n_items, -1))  # (B, Nu)
        batch["uniform"] = torch.cat([xyz.expand(n_items, -1, -1), sdf[..., None]], dim=-1)
        if self.augment is not None and "handles" in batch:
            batch["uniform"], batch["handles"], source = self.augment(batch["index"], subset, batch["handles"])
            if self.augment.cfg.paired:
                batch = {key: value if key in ("uniform", "handles") else value[source] for key, value in batch.items()}
                batch["pair_index"] = self.augment.pair_index(n_items)
        return batch


class ShapeDataModule(L.LightningDataModule):
    """Batches of a prepared collection (see the module docstring for the batch dict).

    Args:
        collection_root: folder of a prepared collection (``PreparedCollection.root``).
        batch_size: shapes per batch.
        uniform_per_item, near_per_item, surface_per_item: samples per shape in a batch.
        val_fraction, test_fraction, split_seed: the seeded split.
        num_workers: DataLoader workers.
        handles_path: npz with ``handles (n_shapes, k, 3)`` aligned with the collection's shape_ids.
        eval_seed: seeds the fixed val/test/predict subsets.
        encode_subset: how they are drawn (`fixed_uniform_subset`'s method).
        drop_last: drop the last incomplete training batch; None = when the split has at least one full batch
            (pairwise losses need batches of 2 or more).
        augment: AugmentConfig fields (plain dict) of the handle encoder's geometric augmentation of training
            batches (needs handles_path; `datamodules.augment`); None: none.
    """

    def __init__(
        self,
        collection_root: str,
        batch_size: int = 16,
        uniform_per_item: int = 4096,
        near_per_item: int = 4096,
        surface_per_item: int = 2048,
        val_fraction: float = 0.1,
        test_fraction: float = 0.1,
        split_seed: int = 0,
        num_workers: int = 0,
        handles_path: str | None = None,
        eval_seed: int = 0,
        drop_last: bool | None = None,
        augment: dict | None = None,
        encode_subset: str = "farthest",
    ) -> None:
        super().__init__()
        self.save_hyperparameters()  # plain values only: logged with the run, stored in checkpoints
        if int(batch_size) < 1:
            raise ValueError(f"batch_size must be >= 1, got {batch_size}")
        self.collection_root = str(collection_root)
        self.batch_size = int(batch_size)
        self.uniform_per_item = int(uniform_per_item)
        self.near_per_item = int(near_per_item)
        self.surface_per_item = int(surface_per_item)
        self.val_fraction = float(val_fraction)
        self.test_fraction = float(test_fraction)
        self.split_seed = int(split_seed)
        self.num_workers = int(num_workers)
        self.handles_path = handles_path
        self.eval_seed = int(eval_seed)
        self.encode_subset = encode_subset  # checked by fixed_uniform_subset at setup
        self.drop_last = drop_last
        self.augment_cfg = AugmentConfig(**augment).validate() if augment else None
        self.augmentation: HandleAugmentation | None = None
        self.collection: PreparedCollection | None = None
        self.data: dict[str, torch.Tensor] = {}
        self.handles: torch.Tensor | None = None
        self.train_ids: list[str] = []
        self.val_ids: list[str] = []
        self.test_ids: list[str] = []
        self.train_indices: list[int] = []
        self.val_indices: list[int] = []
        self.test_indices: list[int] = []

    @classmethod
    def from_config(
        cls,
        cfg: DataConfig,
        collection_root: str,
        batch_size: int,
        handles_path: str | None = None,
        num_workers: int = 0,
        augment: dict | None = None,
    ) -> ShapeDataModule:
        """A datamodule with the split and per-item sizes of a DataConfig."""
        return cls(
            collection_root=str(collection_root),
            batch_size=batch_size,
            uniform_per_item=cfg.uniform_per_item,
            near_per_item=cfg.near_per_item,
            surface_per_item=cfg.surface_per_item,
            val_fraction=cfg.val_fraction,
            test_fraction=cfg.test_fraction,
            split_seed=cfg.split_seed,
            num_workers=num_workers,
            handles_path=handles_path,
            augment=augment,
            encode_subset=cfg.encode_subset,
        )

    @property
    def shape_ids(self) -> list[str]:
        """All prepared shape ids in collection order (what ``index`` refers to)."""
        self.setup()
        assert self.collection is not None
        return list(self.collection.shape_ids)

    @property
    def label_names(self) -> list[str] | None:
        self.setup()
        assert self.collection is not None
        return self.collection.label_names

    def setup(self, stage: str | None = None) -> None:
        """Load the collection into memory and compute the splits (idempotent)."""
        if self.collection is not None:
            return
        collection = open_collection(self.collection_root)
        arrays = load_collection_arrays(collection)
        n_uniform = collection.uniform_positions.shape[0]
        for name, want, have in (
            ("uniform_per_item", self.uniform_per_item, n_uniform),
            ("near_per_item", self.near_per_item, arrays["near_points"].shape[1]),
            ("surface_per_item", self.surface_per_item, arrays["surface_points"].shape[1]),
        ):
            if not 1 <= want <= have:
                raise ValueError(
                    f"{name}={want} must be between 1 and the {have} samples per shape in {collection.root}"
                )
        self.data = {key: torch.from_numpy(np.ascontiguousarray(value)) for key, value in arrays.items()}
        self.data["surface_labels"] = self.data["surface_labels"].long()
        # One (S, Ng, 4) array: a batch gathers each near sample's position and distance in one read.
        self.data["near"] = torch.cat([self.data.pop("near_points"), self.data.pop("near_sdf")[..., None]], dim=-1)
        self.data["uniform_positions"] = torch.from_numpy(
            np.ascontiguousarray(collection.uniform_positions, dtype=np.float32)
        )
        if self.handles_path is not None:
            self.handles = torch.from_numpy(load_handles(self.handles_path, collection.shape_ids))
        train, val, test = split_indices(
            len(collection.shape_ids), self.val_fraction, self.test_fraction, self.split_seed
        )
        self.train_indices, self.val_indices, self.test_indices = train, val, test
        self.train_ids = [collection.shape_ids[i] for i in train]
        self.val_ids = [collection.shape_ids[i] for i in val]
        self.test_ids = [collection.shape_ids[i] for i in test]
        self._fixed_uniform = torch.from_numpy(
            fixed_uniform_subset(
                collection.uniform_positions, self.uniform_per_item, self.eval_seed, self.encode_subset, collection.root
            )
        )
        if self.augment_cfg is not None and self.handles is not None:
            projection = principal_projection(self.handles[train], self.augment_cfg.subspace_variance)
            augmentation = HandleAugmentation(
                self.augment_cfg, self.data["uniform_positions"], self.data["uniform_sdf"], projection
            )
            self.augmentation = augmentation if augmentation.active else None
        self.collection = collection

    def _loader(self, split: str, train: bool) -> DataLoader:
        """A loader over `<split>_indices`, read after `setup` (which computes them)."""
        self.setup()
        indices = getattr(self, f"{split}_indices")
        dataset = ShapeDataset(
            self.data,
            indices,
            self.near_per_item,
            self.surface_per_item,
            fixed_seed=None if train else self.eval_seed,
            handles=self.handles,
        )
        collate = UniformSubsetCollate(
            self.data["uniform_positions"],
            self.data["uniform_sdf"],
            self.uniform_per_item,
            fixed=None if train else self._fixed_uniform,
            augment=self.augmentation if train else None,
        )
        drop_last = self.drop_last if self.drop_last is not None else len(indices) >= self.batch_size
        return DataLoader(
            dataset,
            batch_size=self.batch_size,
            shuffle=train,
            drop_last=drop_last if train else False,
            num_workers=self.num_workers,
            collate_fn=collate,
            persistent_workers=self.num_workers > 0,
        )

    def train_dataloader(self) -> DataLoader:
        return self._loader("train", train=True)

    def fixed_train_dataloader(self) -> DataLoader:
        """The training shapes in order at the fixed subsets of validation (no shuffle, no augmentation): the
        batches the batch-norm refresh (`callbacks.BatchNormRefresh`) computes its statistics from."""
        return self._loader("train", train=False)

    def val_dataloader(self) -> DataLoader:
        return self._loader("val", train=False)

    def test_dataloader(self) -> DataLoader:
        return self._loader("test", train=False)

    def predict_dataloader(self) -> DataLoader:
        """Every shape in collection order with fixed subsets (e.g. to compute handles for all shapes)."""
        return self._loader("predict", train=False)

    @property
    def predict_indices(self) -> list[int]:
        """Every shape of the collection, in order (after `setup`)."""
        return list(range(len(self.shape_ids)))
