"""ShapeDataModule: splits, batch layout, shared uniform subsets, fixed evaluation subsets, handles."""

from __future__ import annotations

import shutil

import numpy as np
import pytest
import torch
import trimesh

from datamodules.cache import open_collection
from datamodules.config import DataConfig
from datamodules.prepare import prepare_collection
from datamodules.shape_datamodule import ShapeDataModule, split_indices
from datamodules.stacked import STACKED_DIR, load_collection_arrays
from datamodules.subsets import fixed_uniform_subset

N_SHAPES = 10
KEYS = {"index", "surface", "surface_normals", "surface_labels", "uniform", "near"}


@pytest.fixture(scope="module")
def collection(tmp_path_factory):
    """A prepared collection of N_SHAPES small meshes, shared by the module's tests (they only read it)."""
    base = tmp_path_factory.mktemp("dm")
    (base / "meshes").mkdir()
    for i in range(N_SHAPES):
        mesh = (
            trimesh.creation.icosphere(subdivisions=2)
            if i % 2
            else trimesh.creation.box(extents=(1, 0.5 + 0.1 * i, 0.4))
        )
        mesh.export(base / "meshes" / f"shape_{i:02d}.ply")
    cfg = DataConfig(
        source="mesh_folder",
        root=str(base / "meshes"),
        cache_dir=str(base / "cache"),
        n_uniform=1024,
        n_near=512,
        n_surface=256,
        workers=0,
    )
    return prepare_collection(cfg, progress=False)


def _dm(collection, **kw) -> ShapeDataModule:
    args = dict(
        batch_size=4, uniform_per_item=128, near_per_item=64, surface_per_item=32, val_fraction=0.2, test_fraction=0.2
    )
    args.update(kw)
    dm = ShapeDataModule(str(collection.root), **args)
    dm.setup("fit")
    return dm


def test_split_indices_deterministic_disjoint():
    a = split_indices(50, 0.1, 0.2, seed=3)
    assert a == split_indices(50, 0.1, 0.2, seed=3)
    assert a != split_indices(50, 0.1, 0.2, seed=4)
    train, val, test = a
    assert (len(train), len(val), len(test)) == (35, 5, 10)
    assert sorted(train + val + test) == list(range(50))
    assert [len(s) for s in split_indices(3, 0.1, 0.1, 0)] == [1, 1, 1]  # a positive fraction gets a shape
    assert split_indices(5, 0.0, 0.0, 0) == ([0, 1, 2, 3, 4], [], [])
    with pytest.raises(ValueError, match="non-empty training"):
        split_indices(2, 0.5, 0.4, 0)


def test_datamodule_splits(collection):
    dm = _dm(collection, split_seed=7)
    again = _dm(collection, split_seed=7)
    assert (dm.train_ids, dm.val_ids, dm.test_ids) == (again.train_ids, again.val_ids, again.test_ids)
    assert len(dm.val_ids) == 2 and len(dm.test_ids) == 2 and len(dm.train_ids) == 6
    assert not (
        set(dm.train_ids) & set(dm.val_ids)
        or set(dm.train_ids) & set(dm.test_ids)
        or set(dm.val_ids) & set(dm.test_ids)
    )
    assert sorted(dm.train_ids + dm.val_ids + dm.test_ids) == sorted(collection.shape_ids)
    assert dm.shape_ids == collection.shape_ids


def test_batch_layout_and_shared_uniform_subset(collection):
    dm = _dm(collection)
    batch = next(iter(dm.train_dataloader()))
    assert set(batch) == KEYS
    assert batch["index"].shape == (4,) and batch["index"].dtype == torch.long
    assert batch["surface"].shape == (4, 32, 3) and batch["surface_normals"].shape == (4, 32, 3)
    assert batch["surface_labels"].shape == (4, 32) and batch["surface_labels"].dtype == torch.long
    assert torch.all(batch["surface_labels"] == -1)
    assert batch["uniform"].shape == (4, 128, 4) and batch["near"].shape == (4, 64, 4)
    assert batch["uniform"].dtype == torch.float32 and batch["near"].dtype == torch.float32
    xyz = batch["uniform"][..., :3]
    assert torch.equal(xyz, xyz[:1].expand_as(xyz))  # the same positions for every item
    positions = collection.uniform_positions
    subset = [int(np.flatnonzero(np.all(positions == p, axis=1))[0]) for p in xyz[0].numpy()]
    assert len(set(subset)) == 128  # without replacement
    for row, index in enumerate(batch["index"].tolist()):
        stored = collection.load(collection.shape_ids[index])
        np.testing.assert_array_equal(batch["uniform"][row, :, 3].numpy(), stored["uniform_sdf"][subset])
        near_rows = np.concatenate([stored["near_points"], stored["near_sdf"][:, None]], axis=1)
        for sample in batch["near"][row].numpy()[:8]:
            assert np.any(np.all(near_rows == sample, axis=1))
        assert index in dm.train_indices


def test_train_subsets_fresh_eval_subsets_fixed(collection):
    dm = _dm(collection, batch_size=2, val_fraction=0.4, test_fraction=0.0)
    train = iter(dm.train_dataloader())
    b1, b2 = next(train), next(train)
    assert not torch.equal(b1["uniform"][0, :, :3], b2["uniform"][0, :, :3])
    first = list(dm.val_dataloader())
    second = list(dm.val_dataloader())
    assert len(first) == 2 and torch.cat([b["index"] for b in first]).tolist() == dm.val_indices
    for a, b in zip(first, second):
        for key in KEYS:
            assert torch.equal(a[key], b[key])
    assert torch.equal(first[0]["uniform"][0, :, :3], first[1]["uniform"][0, :, :3])  # one fixed subset
    assert len(list(dm.test_dataloader())) == 0
    predict = list(dm.predict_dataloader())
    assert torch.cat([b["index"] for b in predict]).tolist() == list(range(N_SHAPES))


def test_encode_subset_reaches_the_fixed_loaders(collection):
    positions = collection.uniform_positions
    for method in ("farthest", "random"):
        dm = _dm(collection, encode_subset=method)
        expected = positions[fixed_uniform_subset(positions, 128, 0, method)]
        assert np.allclose(next(iter(dm.val_dataloader()))["uniform"][0, :, :3].numpy(), expected)
    with pytest.raises(ValueError, match="encode_subset"):
        _dm(collection, encode_subset="grid")
    with pytest.raises(ValueError, match="data.encode_subset"):
        DataConfig(encode_subset="grid").validate()
    assert (
        ShapeDataModule.from_config(DataConfig(encode_subset="random"), str(collection.root), 2).encode_subset
        == "random"
    )


def test_drop_last_keeps_pairs(collection):
    dm = _dm(collection, batch_size=4)  # 6 training shapes: one full batch, the rest dropped
    assert [len(b["index"]) for b in dm.train_dataloader()] == [4]
    dm = _dm(collection, batch_size=8)  # fewer shapes than a batch: keep the partial batch
    assert [len(b["index"]) for b in dm.train_dataloader()] == [6]


def test_handles(collection, tmp_path):
    handles = np.random.default_rng(0).normal(size=(N_SHAPES, 5, 3)).astype(np.float32)
    np.savez(tmp_path / "handles.npz", handles=handles)
    dm = _dm(collection, handles_path=str(tmp_path / "handles.npz"))
    batch = next(iter(dm.val_dataloader()))
    assert set(batch) == KEYS | {"handles"}
    np.testing.assert_array_equal(batch["handles"].numpy(), handles[batch["index"].numpy()])
    # With shape_ids in the file, rows are matched by id, not position.
    ids = np.array(collection.shape_ids[::-1])
    np.savez(tmp_path / "by_id.npz", handles=handles[::-1], shape_ids=ids)
    by_id = _dm(collection, handles_path=str(tmp_path / "by_id.npz"))
    np.testing.assert_array_equal(
        next(iter(by_id.val_dataloader()))["handles"].numpy(), handles[batch["index"].numpy()]
    )
    np.savez(tmp_path / "short.npz", handles=handles[:3])
    with pytest.raises(ValueError, match="3 handle sets for 10 shapes"):
        _dm(collection, handles_path=str(tmp_path / "short.npz"))


def test_bad_sizes(collection):
    with pytest.raises(ValueError, match="uniform_per_item"):
        _dm(collection, uniform_per_item=5000)
    with pytest.raises(ValueError, match="batch_size"):
        ShapeDataModule(str(collection.root), batch_size=0)


def test_corrupt_file_fails_setup(collection, tmp_path):
    copy = open_collection(shutil.copytree(collection.root, tmp_path / "copy"))
    path = copy.shape_path(copy.shape_ids[0])
    path.write_bytes(path.read_bytes()[:-10])
    with pytest.raises(ValueError, match="checksum mismatch"):
        _dm(copy)


def test_stacked_copy_loads_the_same_arrays_and_is_rebuilt_when_damaged_or_stale(collection, tmp_path):
    copy = open_collection(shutil.copytree(collection.root, tmp_path / "copy"))
    shutil.rmtree(copy.root / STACKED_DIR, ignore_errors=True)
    first = load_collection_arrays(copy)  # shape by shape; writes the copy
    (stacked,) = (copy.root / STACKED_DIR).glob("*.npz")
    assert set(first) >= {"uniform_sdf", "near_points", "surface_points", "surface_labels"}
    again = load_collection_arrays(copy)
    assert all(np.array_equal(first[k], again[k]) and first[k].dtype == again[k].dtype for k in first)
    assert set(again) == set(first)
    # A damaged copy (a flipped byte past the zip header) fails its checksum: read shape by shape, rewritten.
    data = bytearray(stacked.read_bytes())
    data[len(data) // 2] ^= 0xFF
    stacked.write_bytes(bytes(data))
    repaired = load_collection_arrays(copy)
    assert all(np.array_equal(first[k], repaired[k]) for k in first)
    assert load_collection_arrays(copy).keys() == first.keys() and stacked.read_bytes() != bytes(data)
    # Fewer shapes: a copy of its own; the stale one goes.
    fewer = open_collection(copy.root)
    fewer.shape_ids = fewer.shape_ids[:-1]
    arrays = load_collection_arrays(fewer)
    assert arrays["uniform_sdf"].shape[0] == len(first["uniform_sdf"]) - 1
    assert [p.name for p in (copy.root / STACKED_DIR).glob("*.npz")] != [stacked.name]
    assert len(list((copy.root / STACKED_DIR).glob("*.npz"))) == 1


def test_a_corrupt_shape_file_fails_even_with_a_stacked_copy(collection, tmp_path):
    copy = open_collection(shutil.copytree(collection.root, tmp_path / "copy"))
    load_collection_arrays(copy)
    assert list((copy.root / STACKED_DIR).glob("*.npz"))
    path = copy.shape_path(copy.shape_ids[0])
    path.write_bytes(path.read_bytes()[:-10])
    with pytest.raises(ValueError, match="checksum mismatch"):
        load_collection_arrays(copy)


def test_a_training_batch_draws_each_items_subsets_without_replacement_from_its_own_shape(collection):
    dm = _dm(collection, batch_size=4, near_per_item=200, surface_per_item=100)
    dataset = dm.train_dataloader().dataset
    stacked = dataset.__getitems__([0, 1, 2, 3])
    assert stacked["near"].shape == (4, 200, 4) and stacked["surface"].shape == (4, 100, 3)
    items = [{key: value[j] for key, value in stacked.items()} for j in range(4)]
    assert [int(item["index"]) for item in items] == dm.train_indices[:4]
    for item in items:
        stored = collection.load(collection.shape_ids[int(item["index"])])
        near_rows = {tuple(r) for r in np.concatenate([stored["near_points"], stored["near_sdf"][:, None]], axis=1)}
        near = [tuple(r) for r in item["near"].numpy()]
        assert len(set(near)) == 200 and set(near) <= near_rows  # distinct samples of this shape
        surface = {tuple(r) for r in stored["surface_points"]}
        drawn = [tuple(r) for r in item["surface"].numpy()]
        assert len(set(drawn)) == 100 and set(drawn) <= surface
        normal_of = {tuple(p): tuple(n) for p, n in zip(stored["surface_points"], stored["surface_normals"])}
        assert all(normal_of[p] == tuple(n) for p, n in zip(drawn, item["surface_normals"].numpy()))
    again = dataset.__getitems__([0, 1, 2, 3])
    assert not torch.equal(stacked["near"], again["near"])  # fresh draws
    batch = dm.train_dataloader().collate_fn(again)  # the collate takes the stacked items as they are
    assert set(batch) == KEYS and torch.equal(batch["near"], again["near"])
