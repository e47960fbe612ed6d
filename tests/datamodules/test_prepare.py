"""prepare_collection: bad files, strict mode, worker crashes, early errors, sample contents."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest
import trimesh

import datamodules.prepare as prepare_module
from datamodules.config import DataConfig
from datamodules.prepare import PrepareError, prepare_collection
from datamodules.sources import ShapeGeometry, compute_samples, load_geometry, resolve_source

BAD_FILES = {
    "garbage.obj": b"garbage\x00\x01\nf 1 2 3\nnot an obj at all\n",
    "empty.ply": b"",
    "points_only.obj": b"v 0 0 0\nv 1 0 0\nv 0 1 0\n",
    "scene.fbx": b"Kaydara FBX Binary  \x00",
    "nan.off": b"OFF\n4 4 0\n0 0 0\n1 0 0\nnan 1 0\n0 0 1\n3 0 1 2\n3 0 1 3\n3 0 2 3\n3 1 2 3\n",
}


def _cfg(root, cache, workers=0, **kw) -> DataConfig:
    return DataConfig(
        source="mesh_folder",
        root=str(root),
        cache_dir=str(cache),
        n_uniform=1024,
        n_near=1024,
        n_surface=256,
        workers=workers,
        **kw,
    )


@pytest.fixture
def mixed_folder(make_mesh_folder):
    folder = make_mesh_folder(4)
    for name, content in BAD_FILES.items():
        (folder / name).write_bytes(content)
    return folder


def test_malformed_files_reported_rest_prepared(mixed_folder, tmp_path, capsys):
    collection = prepare_collection(_cfg(mixed_folder, tmp_path / "cache", workers=2), progress=True)
    assert collection.shape_ids == [f"shape_{i:02d}" for i in range(4)]
    failed = {os.path.basename(f): reason for f, reason in collection.failures}
    assert set(failed) == set(BAD_FILES)
    assert "empty file" in failed["empty.ply"] and "no faces" in failed["points_only.obj"]
    assert "NaN" in failed["nan.off"] and "unsupported extension" in failed["scene.fbx"]
    assert all("\n" not in r and r for r in failed.values())
    listed = json.loads((collection.root / "failures.json").read_text())
    assert {os.path.basename(f["file"]) for f in listed} == set(BAD_FILES)
    err = capsys.readouterr().err
    for name in BAD_FILES:
        assert f"{name}:" in err
    # Known failures of unchanged files are reported again, not re-read; retry_failed re-reads them.
    again = prepare_collection(_cfg(mixed_folder, tmp_path / "cache"), progress=False)
    assert again.n_prepared_now == 0 and len(again.failures) == len(BAD_FILES)
    (mixed_folder / "empty.ply").unlink()
    trimesh.creation.icosphere(subdivisions=1).export(mixed_folder / "empty.ply")
    fixed = prepare_collection(_cfg(mixed_folder, tmp_path / "cache"), progress=False)
    assert fixed.n_prepared_now == 1 and "empty" in fixed.shape_ids and len(fixed.failures) == len(BAD_FILES) - 1


def test_strict_raises_after_preparing_the_rest(mixed_folder, tmp_path):
    cfg = _cfg(mixed_folder, tmp_path / "cache", strict=True)
    with pytest.raises(PrepareError, match="strict") as info:
        prepare_collection(cfg, progress=False)
    assert len(info.value.failures) == len(BAD_FILES)
    relaxed = prepare_collection(_cfg(mixed_folder, tmp_path / "cache"), progress=False)
    assert relaxed.n_prepared_now == 0 and len(relaxed.shape_ids) == 4


def test_worker_crash_is_isolated(make_mesh_folder, tmp_path, monkeypatch):
    folder = make_mesh_folder(4)
    trimesh.creation.icosphere(subdivisions=1).export(folder / "crash.ply")
    real = prepare_module.load_geometry

    def crashing(item, settings):
        if item.path.endswith("crash.ply"):
            os._exit(11)  # what a segfault in native code looks like to the pool
        return real(item, settings)

    monkeypatch.setattr(prepare_module, "load_geometry", crashing)
    collection = prepare_collection(_cfg(folder, tmp_path / "cache", workers=2), progress=False)
    assert len(collection.shape_ids) == 4 and "crash" not in collection.shape_ids
    assert [os.path.basename(f) for f, _ in collection.failures] == ["crash.ply"]
    assert "crashed" in collection.failures[0][1]


def test_early_errors(tmp_path):
    with pytest.raises(FileNotFoundError, match="does not exist"):
        prepare_collection(_cfg(tmp_path / "missing", tmp_path / "cache"), progress=False)
    (tmp_path / "empty").mkdir()
    (tmp_path / "empty" / "readme.txt").write_text("no meshes here")
    (tmp_path / "empty" / "scene.fbx").write_bytes(b"unsupported format only")
    with pytest.raises(ValueError, match="no mesh files"):
        prepare_collection(_cfg(tmp_path / "empty", tmp_path / "cache"), progress=False)
    assert not (tmp_path / "cache").exists()
    with pytest.raises(ValueError, match="source"):
        prepare_collection(DataConfig(source="nope"), progress=False)
    with pytest.raises(ValueError, match="root"):
        prepare_collection(DataConfig(source="mesh_folder"), progress=False)


def test_all_failed_is_an_error(tmp_path):
    folder = tmp_path / "bad"
    folder.mkdir()
    (folder / "empty.ply").write_bytes(b"")
    with pytest.raises(PrepareError, match="no shape"):
        prepare_collection(_cfg(folder, tmp_path / "cache"), progress=False)


def _sphere_geometry(radius: float, labels: bool) -> ShapeGeometry:
    def sdf(points):
        return np.linalg.norm(points, axis=1) - radius

    def surface(n, seed):
        rng = np.random.default_rng(seed)
        d = rng.normal(size=(n, 3))
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        lab = (d[:, 2] > 0).astype(np.int64) if labels else None
        return radius * d, d, lab

    return ShapeGeometry(sdf, surface)


def test_compute_samples_against_analytic_sphere(rng):
    uniform = rng.uniform(-1.1, 1.1, (3000, 3)).astype(np.float32)
    out = compute_samples(_sphere_geometry(0.6, labels=True), uniform, n_near=2000, n_surface=500, seed=5)
    assert out["uniform_sdf"].dtype == np.float32 and out["surface_labels"].dtype == np.int16
    np.testing.assert_allclose(out["uniform_sdf"], np.linalg.norm(uniform, axis=1) - 0.6, atol=1e-6)
    np.testing.assert_allclose(np.linalg.norm(out["surface_points"], axis=1), 0.6, atol=1e-5)
    np.testing.assert_allclose(out["near_sdf"], np.linalg.norm(out["near_points"], axis=1) - 0.6, atol=1e-5)
    # Two Gaussian scales (0.05 and 0.0158): the typical offset lies between them.
    assert 0.01 < np.median(np.abs(out["near_sdf"])) < 0.05
    assert set(np.unique(out["surface_labels"])) == {0, 1}
    again = compute_samples(_sphere_geometry(0.6, labels=False), uniform, n_near=2000, n_surface=500, seed=5)
    assert np.all(again["surface_labels"] == -1)
    np.testing.assert_array_equal(again["near_points"], out["near_points"])  # seeded


def test_compute_samples_rejects_shape_without_interior(rng):
    geometry = _sphere_geometry(0.5, labels=False)
    outside = ShapeGeometry(lambda p: np.abs(geometry.signed_distance(p)) + 1e-3, geometry.sample_surface)
    with pytest.raises(ValueError, match="no volume"):
        compute_samples(outside, rng.uniform(-1, 1, (500, 3)), 500, 100, 0)
    nan = ShapeGeometry(lambda p: np.full(len(p), np.nan), geometry.sample_surface)
    with pytest.raises(ValueError, match="NaN"):
        compute_samples(nan, rng.uniform(-1, 1, (500, 3)), 500, 100, 0)


def test_mesh_geometry_normals_face_outwards_for_flipped_file(tmp_path):
    sphere = trimesh.creation.icosphere(subdivisions=3, radius=1.0)
    flipped = trimesh.Trimesh(sphere.vertices, sphere.faces[:, ::-1], process=False)
    flipped.export(tmp_path / "flipped.ply")
    source = resolve_source(_cfg(tmp_path, tmp_path / "cache"))
    geometry = load_geometry(source.items[0], source.settings)
    points, normals, labels = geometry.sample_surface(500, 0)
    centre = np.array([0.0, 0.0, 0.0])  # normalised sphere: centred in x/y, z from -1 to 1
    assert labels is None and np.all(np.sum((points - centre) * normals, axis=1) > 0)
    probe = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 1.5]])
    sdf = geometry.signed_distance(probe)
    assert sdf[0] == pytest.approx(-1.0, abs=0.01) and sdf[1] == pytest.approx(0.5, abs=0.01)


def test_procedural_collection_labels_ground_and_determinism(tmp_path):
    cfg = DataConfig(
        family="airplanes",
        n_shapes=3,
        cache_dir=str(tmp_path / "a"),
        n_uniform=2048,
        n_near=1024,
        n_surface=512,
        workers=0,
    )
    collection = prepare_collection(cfg, progress=False)
    assert collection.label_names == ["body", "wing", "tail", "engine"]
    assert len(collection.shape_ids) == 3 and collection.root.name.startswith("airplanes-")
    arrays = collection.load(collection.shape_ids[0])
    labels = arrays["surface_labels"]
    assert labels.min() >= 0 and labels.max() < 4 and len(np.unique(labels)) >= 2
    assert arrays["surface_points"][:, 2].min() == pytest.approx(-0.5, abs=0.02)  # airplanes stand on z = -0.5
    assert np.any(arrays["uniform_sdf"] < 0) and np.any(arrays["near_sdf"] < 0)
    twin = prepare_collection(DataConfig(**{**cfg.__dict__, "cache_dir": str(tmp_path / "b")}), progress=False)
    for shape_id in collection.shape_ids:
        assert collection.shape_path(shape_id).read_bytes() == twin.shape_path(shape_id).read_bytes()
    lowered = prepare_collection(DataConfig(**{**cfg.__dict__, "ground_z": -1.0}), progress=False)
    assert lowered.root != collection.root
    assert lowered.load(lowered.shape_ids[0])["surface_points"][:, 2].min() == pytest.approx(-1.0, abs=0.02)
    with pytest.raises(ValueError, match="unknown procedural family"):
        prepare_collection(DataConfig(family="spaceships"), progress=False)


def test_rare_share_gets_its_own_cache():
    base = DataConfig(family="airplanes", n_shapes=40, seed=7)
    identity = resolve_source(base).identity
    assert identity["rare_share"] == 0.0
    tail = resolve_source(DataConfig(**{**base.__dict__, "rare_share": 0.25}))
    assert tail.identity == {**identity, "rare_share": 0.25}
    assert tail.settings.rare_share == 0.25
    designs = [load_geometry(item, tail.settings).info["params"]["design"] for item in tail.items[:12]]
    assert set(designs) - {"common"} and "common" in designs
    with pytest.raises(ValueError, match="'chairs' has no rare designs"):
        resolve_source(DataConfig(family="chairs", rare_share=0.1))
    with pytest.raises(ValueError, match=r"data.rare_share must be in \[0, 1\], got 1.2"):
        DataConfig(rare_share=1.2).validate()
    with pytest.raises(ValueError, match="rare_share is for procedural shapes"):
        DataConfig(source="mesh_folder", root="x", rare_share=0.1).validate()


def test_data_config_is_an_omegaconf_structured_config():
    from omegaconf import OmegaConf
    from omegaconf.errors import ValidationError

    cfg = OmegaConf.merge(OmegaConf.structured(DataConfig), OmegaConf.from_dotlist(["n_shapes=8", "ground_z=-0.5"]))
    data = DataConfig(**OmegaConf.to_container(cfg))
    assert data.n_shapes == 8 and data.ground_z == -0.5 and data.family == "airplanes" and data.n_uniform == 32768
    with pytest.raises(ValidationError):
        OmegaConf.merge(OmegaConf.structured(DataConfig), OmegaConf.from_dotlist(["n_shapes=many"]))
    with pytest.raises(ValueError, match="val_fraction"):
        DataConfig(val_fraction=0.6, test_fraction=0.5).validate()


def test_a_new_generator_version_gets_its_own_cache_and_stage_keys(monkeypatch):
    """A generator past version 1 changes the cache's folder and the prepare stage's key (so every later
    stage's); version 1 leaves both as they were before versions existed."""
    import dataclasses

    import datamodules.procedural as procedural
    from experiments.config import load_config
    from experiments.runner import stage_keys

    chairs_yaml = Path(__file__).resolve().parents[2] / "experiments" / "chairs.yaml"
    cfg = DataConfig(family="chairs", n_shapes=40, seed=7)
    before, keys_before = resolve_source(cfg).identity, stage_keys(load_config(chairs_yaml, []))
    assert "generator_version" not in before
    monkeypatch.setitem(procedural.FAMILIES, "chairs", dataclasses.replace(procedural.FAMILIES["chairs"], version=2))
    after = resolve_source(cfg).identity
    assert after == {**before, "generator_version": 2}
    keys_after = stage_keys(load_config(chairs_yaml, []))
    assert all(keys_after[stage] != keys_before[stage] for stage in keys_before)
    assert resolve_source(DataConfig(family="airplanes", n_shapes=40, seed=7)).identity.get("generator_version") is None
