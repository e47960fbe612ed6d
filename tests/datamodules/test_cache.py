"""The sample cache: layout, re-runs, corrupt files, concurrent writers."""

from __future__ import annotations

import json
import multiprocessing
import os
from dataclasses import replace

import numpy as np
import pytest

from datamodules.cache import decode_npz, encode_npz, open_collection, settings_hash, shape_file_name
from datamodules.config import DataConfig
from datamodules.prepare import collection_root_for, prepare_collection
from datamodules.sources import SAMPLE_KEYS
from tests.datamodules.test_prepare import _cfg


def _shape_files(collection):
    return {s: collection.shape_path(s) for s in collection.shape_ids}


def test_npz_bytes_deterministic_and_roundtrip(rng):
    arrays = {"a": rng.normal(size=(50, 3)).astype(np.float32), "b": np.arange(7, dtype=np.int16)}
    data = encode_npz(arrays)
    assert data == encode_npz(dict(reversed(list(arrays.items()))))
    back = decode_npz(data)
    assert set(back) == {"a", "b"} and all(
        np.array_equal(back[k], arrays[k]) and back[k].dtype == arrays[k].dtype for k in arrays
    )
    with pytest.raises(ValueError, match="not a readable npz"):
        decode_npz(data[: len(data) // 2], "half.npz")


def test_settings_hash_covers_sample_settings(make_mesh_folder, tmp_path):
    folder = make_mesh_folder(2)
    base = _cfg(folder, tmp_path / "cache")
    roots = {collection_root_for(base)}
    other = make_mesh_folder(2, name="other")
    for change in (
        {"seed": 1},
        {"n_uniform": 2048},
        {"n_near": 2048},
        {"n_surface": 512},
        {"up_axis": "y"},
        {"ground_z": -0.5},
        {"root": str(other)},
        {"sign_type": "winding_number"},
    ):
        roots.add(collection_root_for(replace(base, **change)))
    assert len(roots) == 9
    # Batch-time settings do not change the samples and must not split the cache.
    assert collection_root_for(replace(base, uniform_per_item=8, workers=2, val_fraction=0.3)) == collection_root_for(
        base
    )
    assert settings_hash({"a": 1, "b": 2}) == settings_hash({"b": 2, "a": 1}) and len(settings_hash({})) == 12
    root = collection_root_for(base)
    assert root.parent == tmp_path / "cache" and root.name.startswith("meshes-")


def test_layout_and_rerun_does_no_work(make_mesh_folder, tmp_path):
    cfg = _cfg(make_mesh_folder(3), tmp_path / "cache")
    first = prepare_collection(cfg, progress=False)
    assert first.n_prepared_now == 3 and first.failures == []
    root = first.root
    manifest = json.loads((root / "manifest.json").read_text())
    assert manifest["shape_ids"] == first.shape_ids and manifest["settings"]["n_uniform"] == 1024
    assert np.load(root / "uniform_positions.npy").shape == (1024, 3)
    assert json.loads((root / "failures.json").read_text()) == []
    arrays = first.load(first.shape_ids[0])
    assert set(arrays) == set(SAMPLE_KEYS)
    assert arrays["uniform_sdf"].shape == (1024,) and arrays["near_points"].shape == (1024, 3)
    assert arrays["surface_labels"].dtype == np.int16 and np.all(arrays["surface_labels"] == -1)
    stamps = {s: os.stat(p).st_mtime_ns for s, p in _shape_files(first).items()}
    again = prepare_collection(cfg, progress=False)
    assert again.n_prepared_now == 0 and again.shape_ids == first.shape_ids
    assert {s: os.stat(p).st_mtime_ns for s, p in _shape_files(again).items()} == stamps
    opened = open_collection(root)
    assert opened.shape_ids == first.shape_ids and all(opened.verify(s) for s in opened.shape_ids)


@pytest.mark.parametrize("damage", ["garbage", "truncate", "delete"])
def test_corrupt_or_missing_file_is_rebuilt(make_mesh_folder, tmp_path, damage):
    cfg = _cfg(make_mesh_folder(3), tmp_path / "cache")
    first = prepare_collection(cfg, progress=False)
    victim = first.shape_ids[1]
    path = first.shape_path(victim)
    original = first.load(victim)
    data = path.read_bytes()
    if damage == "garbage":
        path.write_bytes(data[:100] + bytes(len(data) - 100))  # same size, zeroed body
    elif damage == "truncate":
        path.write_bytes(data[: len(data) // 3])
    else:
        path.unlink()
    if damage != "delete":
        with pytest.raises(ValueError, match="checksum mismatch"):
            open_collection(first.root).load(victim)
    again = prepare_collection(cfg, progress=False)
    assert again.n_prepared_now == 1
    rebuilt = again.load(victim)
    assert all(np.array_equal(rebuilt[k], original[k]) for k in SAMPLE_KEYS)
    assert path.read_bytes() == data  # deterministic bytes


def test_changed_source_file_is_rebuilt(make_mesh_folder, tmp_path):
    import trimesh

    folder = make_mesh_folder(2, suffixes=(".ply",))
    cfg = _cfg(folder, tmp_path / "cache")
    first = prepare_collection(cfg, progress=False)
    before = first.load("shape_00")["uniform_sdf"]
    trimesh.creation.icosphere(subdivisions=1).export(folder / "shape_00.ply")
    again = prepare_collection(cfg, progress=False)
    assert again.n_prepared_now == 1
    assert not np.array_equal(again.load("shape_00")["uniform_sdf"], before)
    assert again.manifest["shapes"]["shape_00"]["sha256"] != first.manifest["shapes"]["shape_00"]["sha256"]


def test_broken_manifest_is_rebuilt(make_mesh_folder, tmp_path):
    cfg = _cfg(make_mesh_folder(2), tmp_path / "cache")
    first = prepare_collection(cfg, progress=False)
    (first.root / "manifest.json").write_text("{not json")
    again = prepare_collection(cfg, progress=False)
    assert again.n_prepared_now == 2 and open_collection(first.root).shape_ids == first.shape_ids


def _prepare_in_child(cfg: DataConfig, queue) -> None:
    try:
        collection = prepare_collection(cfg, progress=False)
        queue.put(("ok", collection.n_prepared_now))
    except BaseException as exc:  # report everything to the parent
        queue.put(("error", repr(exc)))


def test_concurrent_prepares_do_not_corrupt(make_mesh_folder, tmp_path):
    cfg = _cfg(make_mesh_folder(6), tmp_path / "cache")
    context = multiprocessing.get_context("fork")
    queue = context.Queue()
    children = [context.Process(target=_prepare_in_child, args=(cfg, queue)) for _ in range(2)]
    for child in children:
        child.start()
    results = [queue.get(timeout=120) for _ in children]
    for child in children:
        child.join(timeout=60)
    assert all(status == "ok" for status, _ in results), results
    collection = open_collection(collection_root_for(cfg))
    assert len(collection.shape_ids) == 6
    assert all(collection.verify(s) for s in collection.shape_ids)
    for shape_id in collection.shape_ids:
        collection.load(shape_id)
    assert not list((collection.root / "shapes").glob(".*.tmp"))
    assert prepare_collection(cfg, progress=False).n_prepared_now == 0


def test_open_missing_collection(tmp_path):
    with pytest.raises(FileNotFoundError, match="manifest"):
        open_collection(tmp_path)


def test_shape_file_names_are_safe_and_unique():
    names = {shape_file_name(s) for s in ("a/b", "a_b", "a b", "..x", "plain")}
    assert len(names) == 5 and "plain.npz" in names
    assert all("/" not in n and not n.startswith(".") for n in names)


def _hold_lock(root: str, held, release) -> None:
    from datamodules.cache import cache_lock

    with cache_lock(root):
        held.set()
        release.wait(30)


def test_cache_lock_excludes_another_process(tmp_path):
    """The lock (filelock, no fcntl: portable) makes a second process wait until the first releases it."""
    import threading
    import time

    from datamodules.cache import cache_lock

    ctx = multiprocessing.get_context("spawn")
    held, release = ctx.Event(), ctx.Event()
    holder = ctx.Process(target=_hold_lock, args=(str(tmp_path), held, release))
    holder.start()
    try:
        assert held.wait(60)
        acquired = threading.Event()

        def take() -> None:
            with cache_lock(tmp_path):
                acquired.set()

        waiter = threading.Thread(target=take)
        waiter.start()
        time.sleep(0.5)
        assert not acquired.is_set()  # still held by the other process
        release.set()
        waiter.join(30)
        assert acquired.is_set()
    finally:
        release.set()
        holder.join(30)
    from pathlib import Path

    assert "fcntl" not in (Path(__file__).resolve().parents[2] / "datamodules" / "cache.py").read_text()
