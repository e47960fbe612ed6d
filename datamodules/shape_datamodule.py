"""LightningDataModule over a prepared collection: seeded splits and batches of SDF / surface samples.

Every batch is a dict:

- ``index``: (B,) long, position in the collection's ``shape_ids``;
- ``surface``: (B, Ns, 3), ``surface_normals``: (B, Ns, 3), ``surface_labels``: (B, Ns) long (-1 unknown);
- ``uniform``: (B, Nu, 4) xyz + sdf at the SAME subset of the shared positions for all items of the
  batch (a fresh random subset per training batch, a fixed one for val/test/predict);
- ``near``: (B, Ng, 4) xyz + sdf, a per-item subset of the near-surface samples;
- ``handles``: (B, k, 3), only when ``handles_path`` was given.

The collection is loaded into memory at setup (`datamodules.stacked`: at most 2 GiB of samples), verifying
each file against its manifest checksum. The batch draws are `datamodules.sampling`'s kernels; validation,
test and predict batches encode from the fixed subset of `datamodules.subsets`.
"""

from __future__ import annotations

import lightning as L
import numpy as np
import torch
from torch.utils.data import DataLoader, Dataset

from datamodules.augment import HandleAugmentation, principal_projection
from datamodules.cache import PreparedCollection, open_collection
from datamodules.config import AugmentConfig, DataConfig
from datamodules.handles_file import load_handles
from datamodules.sampling import gather_rows, random_subsets
from datamodules.stacked import load_collection_arrays
from datamodules.subsets import fixed_uniform_subset

__all__ = ["ShapeDataModule", "ShapeDataset", "UniformSubsetCollate", "split_indices"]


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
