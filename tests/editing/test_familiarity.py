"""The fit report of a user's mesh: how far it lies from the training collection, and the warning when it
lies outside what the model learned.

The thresholds are checked against synthetic statistics. End to end, a model that encodes poorly (the tiny
run) cannot tell a held-out shape from a rotated one, so the report runs on a stand-in whose behaviour is
known (tests/editing/retrieval_stub.py: handles read geometrically, decoding by retrieval of the nearest
training shape) over a small procedural airplane collection: a held-out airplane exported to a file must
stay quiet, the same file turned y-up, stretched, or with a stray part far away must warn with the right
cause, and a uniformly rescaled copy must read exactly as the original.
"""

from __future__ import annotations

import argparse
import types

import numpy as np
import pytest
import torch
import trimesh

from editing.api import MeshFile, ShapeEditor
from editing.collection_stats import STATS_FILE, CollectionStats, collection_stats
from editing.familiarity import RECON_FACTOR, assess
from geometry.axes import up_rotation
from tests.editing.retrieval_stub import RetrievalStub


def _stats(nn: np.ndarray, median: float = 10.0) -> CollectionStats:
    handles = np.zeros((len(nn), 2, 3), dtype=np.float32)
    handles[:, 0, 0] = np.arange(len(nn))  # training handle sets 1 apart along one coordinate
    extents = np.tile([2.0, 1.5, 0.5], (len(nn), 1)) + np.linspace(0, 0.2, len(nn))[:, None]
    return CollectionStats([str(i) for i in range(len(nn))], handles, nn, extents, median, "test", 40, 0.0, 100)


FIELDS = {"file": "f.obj", "orientation": ("z", None), "rotation": np.eye(3), "defaulted": True}


def test_assess_thresholds_are_the_99th_percentile_and_twice_the_median():
    stats = _stats(np.linspace(0.0, 1.0, 101))  # 99th percentile 0.99
    assert stats.handle_limit == pytest.approx(0.99)
    inside = np.zeros((2, 3), dtype=np.float32)
    inside[1, 0] = 0.5  # 0.5 from the first training set
    report = assess(stats, inside, 2 * 10.0, [2.0, 1.5, 0.5], **FIELDS)
    assert report.handle_distance == pytest.approx(0.5) and report.handle_percentile == pytest.approx(100 * 51 / 101)
    assert not report.warn and report.warning() == ""
    far = inside.copy()
    far[1, 0] = 1.0  # 1.0 away: beyond the 99th percentile
    assert assess(stats, far, 5.0, [2.0, 1.5, 0.5], **FIELDS).flags["handles_far"]
    poor = assess(stats, inside, RECON_FACTOR * 10.0 + 0.01, [2.0, 1.5, 0.5], **FIELDS)
    assert poor.warn and poor.flags == {"handles_far": False, "reconstruction_poor": True, "proportions_off": False}
    assert "much worse than the held-out median 10.00" in poor.warning()
    empty = assess(stats, inside, float("inf"), [2.0, 1.5, 0.5], **FIELDS)
    assert empty.flags["reconstruction_poor"] and "reconstruction empty" in empty.summary()
    unknown = assess(_stats(np.linspace(0, 1, 101), median=float("nan")), inside, 1e9, [2.0, 1.5, 0.5], **FIELDS)
    assert not unknown.flags["reconstruction_poor"]  # no reference: the reconstruction is not judged
    flat = assess(stats, far, 5.0, [2.0, 0.3, 0.5], **FIELDS)
    assert flat.flags["proportions_off"] and "its proportions or scale" in flat.warning()
    assert "a shape unlike the collection's" in assess(stats, far, 5.0, [2.0, 1.5, 0.5], **FIELDS).warning()
    assert set(flat.to_dict()) >= {"handle_distance", "handle_percentile", "recon_chamfer_x100", "warn"}


# ---------------------------------------------------------------------- end to end, on the stand-in
@pytest.fixture(scope="module")
def stand_in(tmp_path_factory):
    """A ShapeEditor on the retrieval stand-in over 40 procedural airplanes, its run folder (config only) and
    the held-out shapes exported as meshes (z-up, in the collection's frame)."""
    from datamodules.config import DataConfig
    from datamodules.prepare import prepare_collection
    from datamodules.sources import load_geometry, resolve_source
    from editing.collection_stats import _splits
    from geometry.marching_cubes import extract_mesh

    base = tmp_path_factory.mktemp("stand_in")
    cfg = DataConfig(
        source="procedural", family="airplanes", n_shapes=40, seed=0, cache_dir=str(base / "cache"),
        n_uniform=4096, n_near=256, n_surface=512, workers=0,
    )  # fmt: skip
    collection = prepare_collection(cfg, progress=False)
    run = base / "run"
    run.mkdir()
    (run / "config.yaml").write_text(
        "data: {val_fraction: 0.1, test_fraction: 0.2, split_seed: 0}\n"
        "evaluation: {mesh_resolution: 40, mesh_level: 0.0, surface_points: 512}\n"
    )
    source = resolve_source(cfg)
    items = {item.shape_id: item for item in source.items}

    def shape(sid):
        return load_geometry(items[sid], source.settings).signed_distance

    stub = RetrievalStub()
    editor = ShapeEditor(stub, collection.uniform_positions, collection=collection, n_encode_points=2048)
    editor.run_dir = run
    train, _, test = _splits(editor)
    positions = torch.from_numpy(editor.encode_positions)
    clouds = torch.stack([torch.cat([positions, editor.inputs.collection_sdf(s)[:, None]], 1) for s in train])
    stub.fit(clouds, [shape(s) for s in train])
    files = {}
    for sid in test:
        files[sid] = base / f"{sid}.obj"
        extract_mesh(shape(sid), resolution=64).export(files[sid])
    return types.SimpleNamespace(editor=editor, run=run, test=test, files=files, base=base)


def _variant(stand_in, name: str, vertices_of) -> str:
    mesh = trimesh.load(stand_in.files[stand_in.test[0]], process=False)
    path = stand_in.base / f"{name}.obj"
    trimesh.Trimesh(vertices_of(np.asarray(mesh.vertices)), mesh.faces, process=False).export(path)
    return str(path)


def test_held_out_collection_shapes_read_from_files_get_no_warning(stand_in):
    for sid in stand_in.test:
        report = stand_in.editor.fit_report(str(stand_in.files[sid]))
        assert not report.warn, (sid, report.summary())
        assert report.handle_percentile < 99 and report.chamfer_x100 < RECON_FACTOR * report.reference_median
    assert (stand_in.run / STATS_FILE).is_file()  # kept in the run folder


def test_a_y_up_file_warns_with_the_axis_and_reads_as_the_original_with_it(stand_in):
    editor = stand_in.editor
    original = editor.fit_report(str(stand_in.files[stand_in.test[0]]))
    # y-up as ShapeNet has it: the inverse of the collections' y-up conversion (the nose toward -z).
    path = _variant(stand_in, "y_up", lambda v: v @ up_rotation("y"))
    report = editor.fit_report(path)
    assert report.warn and report.flags["handles_far"] and report.handle_percentile == 100
    assert report.better_orientation is not None and report.better_orientation.label == "--up-axis y"
    text = report.warning()
    assert "read with --up-axis z, the run's default" in text
    assert "likely cause: the file's axes (read in the run's default ones): it fits best read with --up-axis y" in text
    assert "fix: give the file's axes (--up-axis / --forward-axis), fit the latent to the shape (--refine" in text
    given = editor.fit_report(MeshFile(path, "y"))
    assert not given.warn and given.guesses is None
    assert given.handle_distance == pytest.approx(original.handle_distance, abs=1e-4)
    assert given.chamfer_x100 == pytest.approx(original.chamfer_x100, rel=0.02)
    # Axes given, and wrong: the better ones are a note, not blamed on the default.
    wrong = editor.fit_report(MeshFile(str(stand_in.files[stand_in.test[0]]), "y"))
    assert wrong.warn and "in other axes it fits better: --up-axis" in wrong.warning()


def test_a_uniformly_rescaled_file_reads_exactly_as_the_original(stand_in):
    editor = stand_in.editor
    original = editor.fit_report(str(stand_in.files[stand_in.test[0]]))
    big = editor.fit_report(_variant(stand_in, "big", lambda v: v * 1000.0 + np.array([40.0, -3.0, 7.0])))
    assert not big.warn
    assert big.handle_distance == pytest.approx(original.handle_distance, abs=1e-5)
    np.testing.assert_allclose(big.extents, original.extents, atol=1e-9)


@pytest.mark.parametrize("kind", ["stretched", "stray part"])
def test_a_stretched_file_or_one_with_a_stray_part_warns_with_its_proportions(stand_in, kind):
    if kind == "stretched":
        path = _variant(stand_in, "tall", lambda v: v * np.array([1.0, 1.0, 5.0]))
    else:  # a small box far away, as a stray part of a CAD export: the airplane shrinks in the normalisation
        mesh = trimesh.load(stand_in.files[stand_in.test[0]], process=False)
        stray = trimesh.creation.box(extents=(0.1, 0.1, 0.1))
        stray.apply_translation([6.0, 0.0, 0.0])
        path = str(stand_in.base / "stray.obj")
        trimesh.util.concatenate([mesh, stray]).export(path)
    report = stand_in.editor.fit_report(path)
    assert report.warn and report.flags["proportions_off"], report.summary()
    assert "likely cause: its proportions or scale" in report.warning()


def test_the_collection_statistics_are_kept_and_recomputed_when_stale(stand_in):
    editor = stand_in.editor
    first = collection_stats(editor)
    assert first.recon_source.startswith("median over") and first.resolution == 40 and first.surface_points == 512
    assert np.isfinite(first.recon_median) and len(first.nn_distances) == len(first.train_ids)
    editor._collection_stats = None
    stamp = (stand_in.run / STATS_FILE).stat().st_mtime_ns
    again = collection_stats(editor)  # read back, not recomputed
    assert (stand_in.run / STATS_FILE).stat().st_mtime_ns == stamp and again.key == first.key
    np.testing.assert_array_equal(again.nn_distances, first.nn_distances)
    metrics = stand_in.run / "evaluate" / "metrics.json"
    metrics.parent.mkdir()
    metrics.write_text('{"recon_chamfer_x100_median": 7.5}')
    try:
        fresh = collection_stats(editor)  # the evaluation ran since: stale
        assert fresh.recon_median == 7.5 and "evaluation" in fresh.recon_source and fresh.surface_points == 512
    finally:
        metrics.unlink()
        editor._collection_stats = None
    (stand_in.run / STATS_FILE).write_bytes(b"torn")
    assert collection_stats(editor).recon_median == pytest.approx(first.recon_median)  # recomputed


def test_the_commands_print_the_fit_and_the_warning(stand_in, capsys):
    from experiments.mesh_files import report_fit

    editor = stand_in.editor
    args = argparse.Namespace(command="edit", resolution=40, level=0.0, up_axis=None, forward_axis=None)
    quiet = str(stand_in.files[stand_in.test[0]])
    record = report_fit(editor, quiet, editor.encode(quiet), args)
    out = capsys.readouterr()
    assert out.out.startswith("fit to the training collection: handles ") and out.err == ""
    assert record["warn"] is False and record["up_axis"] == "z" and record["axes_defaulted"] is True
    turned = _variant(stand_in, "y_up_cli", lambda v: v @ up_rotation("y"))
    assert report_fit(editor, turned, editor.encode(turned), args)["warn"] is True
    err = capsys.readouterr().err
    assert err.startswith(f"shape-edit edit: warning: {turned} lies outside what this model learned")
    assert "--up-axis y" in err
    assert report_fit(editor, 0, editor.encode(0), args) is None  # a collection shape: nothing to report
