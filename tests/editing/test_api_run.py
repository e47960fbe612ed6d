"""ShapeEditor on a real (tiny, briefly trained) run folder: loading, every input kind, invariants."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
import trimesh

from editing.api import EditResult, Latent, ShapeEditor
from editing.measures import score_segmentation
from editing.run_folder import SharedStageMismatch, shared_runs, shared_stage_dir, stage_file, write_run_record


def test_from_run_loads_module_and_collection(tiny_editor) -> None:
    assert tiny_editor.collection is not None and len(tiny_editor.collection.shape_ids) == 6
    assert tiny_editor.encode_positions.shape == (1024, 3)
    assert tiny_editor.module.training is False


@pytest.mark.parametrize("missing", ["autoencoder/autoencoder.ckpt", "prepare/collection.json"])
def test_from_run_names_the_missing_file(tiny_run, tmp_path, missing: str) -> None:
    run = tmp_path / "run"
    for rel in ("autoencoder/autoencoder.ckpt", "prepare/collection.json"):
        if rel != missing:
            (run / rel).parent.mkdir(parents=True, exist_ok=True)
            (run / rel).write_bytes((tiny_run / rel).read_bytes())
    run.mkdir(exist_ok=True)
    with pytest.raises(FileNotFoundError, match=missing.split("/")[-1]):
        ShapeEditor.from_run(run)


def test_from_run_reads_stages_reused_from_the_shared_run(tiny_run, tmp_path) -> None:
    # An ablation run trains its own autoencoder; prepare (the collection) lives in the shared run.
    run = tmp_path / "ablation"
    (run / "autoencoder").mkdir(parents=True)
    (run / "autoencoder" / "autoencoder.ckpt").write_bytes((tiny_run / "autoencoder" / "autoencoder.ckpt").read_bytes())
    with pytest.raises(FileNotFoundError, match="collection.json"):
        ShapeEditor.from_run(run)
    (run / "config.yaml").write_text(f"shared_run: {tiny_run}\n")
    editor = ShapeEditor.from_run(run)
    assert list(editor.collection.shape_ids) == list(ShapeEditor.from_run(tiny_run).collection.shape_ids)


def test_from_run_missing_folder(tmp_path) -> None:
    with pytest.raises(FileNotFoundError, match="does not exist"):
        ShapeEditor.from_run(tmp_path / "nope")


def test_encode_every_input_kind(tiny_editor, tmp_path) -> None:
    ids = tiny_editor.collection.shape_ids
    by_index, by_id = tiny_editor.encode(2), tiny_editor.encode(ids[2])
    assert by_index.handles.shape == (8, 3) and by_index.style.shape == (16,)
    assert torch.equal(by_index.handles, by_id.handles) and torch.equal(by_index.style, by_id.style)
    sdf = tiny_editor.collection.load(ids[2])["uniform_sdf"][tiny_editor.encode_index]
    cloud = np.concatenate([tiny_editor.encode_positions, sdf[:, None]], axis=1)
    assert torch.allclose(tiny_editor.encode(cloud).handles, by_index.handles, atol=1e-6)
    box = trimesh.creation.box(extents=(1.0, 0.6, 0.3))
    path = tmp_path / "box.obj"
    box.export(path)
    from_mesh = tiny_editor.encode(str(path))
    assert from_mesh.handles.shape == (8, 3) and torch.all(torch.isfinite(from_mesh.handles))


@pytest.mark.parametrize(
    "shape,error,fragment",
    [
        (6, ValueError, "0..5"),
        (-1, ValueError, "out of range"),
        ("no-such-id", ValueError, "neither a collection shape id"),
        ("missing.obj", FileNotFoundError, "missing.obj"),
    ],
)
def test_encode_bad_shapes(tiny_editor, shape, error, fragment: str) -> None:
    with pytest.raises(error, match=fragment):
        tiny_editor.encode(shape)


def test_unreadable_mesh_file(tiny_editor, tmp_path) -> None:
    bad = tmp_path / "broken.obj"
    bad.write_text("this is not a mesh\nf 1 2 3\n")
    with pytest.raises(ValueError, match="broken.obj"):
        tiny_editor.encode(str(bad))


def test_edit_trajectory_invariants_and_fixed_style(tiny_editor) -> None:
    start = tiny_editor.encode(0)
    target = np.clip(start.handles[3].numpy() + np.array([0.2, 0.0, 0.1]), -1.1, 1.1)
    result = tiny_editor.edit(0, {3: target}, step=0.05, max_rounds=4, min_progress=0.01)
    assert isinstance(result, EditResult) and 1 <= result.rounds <= 4
    assert result.stopped_because in {"max_rounds", "min_progress", "target_reached"}
    assert len(result.trajectory) == result.rounds + 1
    assert torch.equal(result.latent.style, start.style)
    for before, now in zip(result.trajectory, result.trajectory[1:]):
        moved = np.linalg.norm(np.array(now["requested"][3]) - np.array(before["handles"][3]))
        assert moved <= 0.05 + 1e-6
        d_before, d_now = before["distance_to_target"][3], now["distance_to_target"][3]
        assert now["progress"] == pytest.approx(d_before - d_now, abs=1e-6)
    # Every round but the last made at least min_progress, else it would have stopped there.
    assert all(r["progress"] >= 0.01 for r in result.trajectory[1:-1])
    if result.stopped_because == "min_progress":
        assert result.trajectory[-1]["progress"] < 0.01
    json.dumps(result.trajectory)  # plain JSON-able


def test_transfer_and_variations_on_run(tiny_editor) -> None:
    a, b = tiny_editor.encode(0), tiny_editor.encode(1)
    mixed, swapped = tiny_editor.transfer_style(0, 1)
    assert torch.equal(mixed.handles, a.handles) and torch.equal(mixed.style, b.style)
    assert torch.equal(swapped.handles, b.handles) and torch.equal(swapped.style, a.style)
    variations = tiny_editor.variations(0, 3, seed=1)
    assert len(variations) == 3 and all(isinstance(v, Latent) and v.handles.shape == (8, 3) for v in variations)


def test_decode_sdf_and_mesh(tiny_editor) -> None:
    latent = tiny_editor.encode(0)
    values = tiny_editor.decode_sdf(latent, tiny_editor.encode_positions)
    assert values.shape == (1024,) and values.dtype == np.float32
    level = float(np.median(values))  # a level the (barely trained) decoder certainly crosses
    mesh = tiny_editor.decode_mesh(latent, resolution=24, level=level)
    assert isinstance(mesh, trimesh.Trimesh) and len(mesh.vertices) > 0 and len(mesh.faces) > 0
    assert np.all(np.abs(mesh.vertices) <= 1.1 + 1e-4)
    # The surface lies on the requested level of the same decoder.
    on_surface = tiny_editor.decode_sdf(latent, np.asarray(mesh.vertices, dtype=np.float32))
    assert np.median(np.abs(on_surface - level)) < 0.05


def test_segment_returns_n_parts_labels_for_every_point(tiny_editor) -> None:
    points = tiny_editor.default_points(0)
    labels = tiny_editor.segment(0, 4, n_shifts=16, seed=0)
    assert labels.shape == (len(points),) and labels.dtype == np.int64
    assert set(labels.tolist()) == set(range(4))
    truth = tiny_editor.collection.load(tiny_editor.collection.shape_ids[0])["surface_labels"]
    score = score_segmentation(labels, truth, 4)
    assert 0.0 <= score["accuracy"] <= 1.0 and len(score["per_part_iou"]) == 4


def test_latent_measurements_and_mode_restored(tiny_editor) -> None:
    module = tiny_editor.module
    module.train()
    try:
        left = tiny_editor.noise_left(0, seed=0)
        lost = tiny_editor.edit_lost(0, seed=0)
        assert module.training is True
    finally:
        module.eval()
    assert np.isfinite(left) and left >= 0.0
    assert np.isfinite(lost) and lost >= 0.0


def test_resolve_device_names_and_errors() -> None:
    from editing.api import resolve_device

    cuda = torch.cuda.is_available()
    assert resolve_device("auto").type == ("cuda" if cuda else "cpu") and resolve_device(None) == resolve_device("auto")
    assert (
        resolve_device("cpu") == torch.device("cpu") == resolve_device(torch.device("cpu")) == resolve_device(" CPU ")
    )
    with pytest.raises(ValueError, match="unknown device 'abacus'"):
        resolve_device("abacus")
    with pytest.raises(ValueError, match="not supported"):
        resolve_device("meta")
    if cuda:
        assert resolve_device("gpu") == resolve_device("cuda") == torch.device("cuda")
        with pytest.raises(ValueError, match="CUDA device"):
            resolve_device(f"cuda:{torch.cuda.device_count()}")
    else:
        for name in ("gpu", "cuda", "cuda:0"):
            with pytest.raises(ValueError, match="no CUDA device"):
                resolve_device(name)


def test_from_run_defaults_to_the_best_device(tiny_run) -> None:
    editor = ShapeEditor.from_run(tiny_run)
    assert editor.device.type == ("cuda" if torch.cuda.is_available() else "cpu")
    with pytest.raises(ValueError, match="unknown device"):
        ShapeEditor.from_run(tiny_run, device="abacus")


def _shared_layout(tiny_run, tmp_path, recorded_key: str):
    """A shared run whose prepare stage finished with hash "k-shared", and a run that trains its own
    autoencoder, reuses prepare from it and records `recorded_key` as its own prepare hash."""
    shared = tmp_path / "shared"
    (shared / "prepare").mkdir(parents=True)
    (shared / "prepare" / "collection.json").write_bytes((tiny_run / "prepare" / "collection.json").read_bytes())
    (shared / "prepare" / "stage.json").write_text(json.dumps({"key": "k-shared", "status": "done"}))
    run = tmp_path / "ablation"
    (run / "autoencoder").mkdir(parents=True)
    (run / "autoencoder" / "autoencoder.ckpt").write_bytes((tiny_run / "autoencoder" / "autoencoder.ckpt").read_bytes())
    write_run_record(run, f"shared_run: {shared}\n", {"prepare": recorded_key, "autoencoder": "k-own"})
    return shared, run


def test_from_run_refuses_a_shared_stage_made_with_another_config(tiny_run, tmp_path) -> None:
    # The runner does not reuse a shared stage whose config hash differs from the run's; the editor must not
    # read it either (e.g. the shared run was trained again with another config after this run reused it).
    shared, run = _shared_layout(tiny_run, tmp_path, recorded_key="k-mine")
    assert shared_stage_dir(shared, "prepare", "k-mine", "collection.json") is None  # the runner's lookup
    with pytest.raises(SharedStageMismatch, match=r"k-mine.*k-shared"):
        ShapeEditor.from_run(run)
    with pytest.raises(ValueError, match="made with another config"):
        stage_file(run, "prepare", "collection.json")


def test_from_run_reads_a_shared_stage_with_the_same_config_hash(tiny_run, tmp_path) -> None:
    shared, run = _shared_layout(tiny_run, tmp_path, recorded_key="k-shared")
    assert shared_stage_dir(shared, "prepare", "k-shared", "collection.json") == shared / "prepare"
    assert stage_file(run, "prepare", "collection.json") == shared / "prepare" / "collection.json"
    assert len(ShapeEditor.from_run(run).collection.shape_ids) == 6


def test_shared_stages_are_found_along_the_chain_of_shared_runs(tiny_run, tmp_path) -> None:
    # An ablation run shares the full run's stages, which the full run itself reused from another run.
    shared, full = _shared_layout(tiny_run, tmp_path, recorded_key="k-shared")
    ablation = tmp_path / "ablation-no_x"
    (ablation / "autoencoder").mkdir(parents=True)
    (ablation / "autoencoder" / "autoencoder.ckpt").write_bytes(
        (full / "autoencoder" / "autoencoder.ckpt").read_bytes()
    )
    write_run_record(ablation, f"shared_run: {full}\n", {"prepare": "k-shared", "autoencoder": "k-ablation"})
    assert shared_runs(ablation) == [ablation, full, shared]
    assert shared_stage_dir(ablation, "prepare", "k-shared", "collection.json") == shared / "prepare"
    assert shared_stage_dir(ablation, "prepare", "k-other", "collection.json") is None
    assert stage_file(ablation, "prepare", "collection.json") == shared / "prepare" / "collection.json"
    assert len(ShapeEditor.from_run(ablation).collection.shape_ids) == 6
    # A nearer run holding the stage made with another config gives way to the farther one made with this one.
    (full / "prepare").mkdir()
    (full / "prepare" / "collection.json").write_bytes((shared / "prepare" / "collection.json").read_bytes())
    (full / "prepare" / "stage.json").write_text(json.dumps({"key": "k-full-own", "status": "done"}))
    assert shared_stage_dir(ablation, "prepare", "k-shared", "collection.json") == shared / "prepare"
    assert stage_file(ablation, "prepare", "collection.json") == shared / "prepare" / "collection.json"
    write_run_record(ablation, f"shared_run: {full}\n", {"prepare": "k-neither", "autoencoder": "k-ablation"})
    with pytest.raises(SharedStageMismatch, match=r"k-neither.*k-full-own"):
        stage_file(ablation, "prepare", "collection.json")
    # Two runs naming each other end the chain instead of looping.
    write_run_record(shared, f"shared_run: {ablation}\n", {"prepare": "k-shared"})
    assert shared_runs(ablation) == [ablation, full, shared]


def test_refine_fits_the_latent_to_the_shapes_samples(tiny_editor) -> None:
    from lightning_modules.losses import weighted_l1

    sid = tiny_editor.collection.shape_ids[1]
    start = tiny_editor.encode(sid)
    samples = tiny_editor.inputs.fit_samples(sid, 512, seed=0)
    assert samples.shape == (1024, 4)

    def error(latent: Latent) -> float:
        pred = torch.from_numpy(tiny_editor.decode_sdf(latent, samples[:, :3]))
        return float(weighted_l1(pred[None], torch.from_numpy(samples[None, :, 3])))

    # The tiny run's decoder (5 training steps) responds little to its latent: a small but real decrease.
    refined = tiny_editor.refine(sid, steps=60, lr=0.05, points=512)
    assert error(refined) < 0.97 * error(start)
    assert torch.equal(tiny_editor.refine(sid, steps=0).style, start.style)
    assert all(p.grad is None for p in tiny_editor.module.parameters())
    with pytest.raises(ValueError, match="a Latent has none"):
        tiny_editor.refine(start)
    with pytest.raises(ValueError, match="lr"):
        tiny_editor.refine(sid, lr=0.0)
    with pytest.raises(ValueError, match="neither a collection shape id"):
        tiny_editor.inputs.fit_samples("no-such-id", 64)
    with pytest.raises(ValueError, match=r"\(N, 4\)"):
        tiny_editor.inputs.fit_samples(np.zeros((5, 3), dtype=np.float32), 64)


def test_fit_samples_of_a_mesh_file_carry_its_exact_signed_distance(tiny_editor, tmp_path) -> None:
    path = tmp_path / "box.obj"
    trimesh.creation.box(extents=(1.0, 0.6, 0.3)).export(path)
    samples = tiny_editor.inputs.fit_samples(str(path), 400, seed=1)
    assert samples.shape == (800, 4) and samples.dtype == np.float32
    lo, hi = tiny_editor.inputs.load_mesh(str(path)).bounds  # the box as normalised: largest side 2
    centre, half = (lo + hi) / 2, (hi - lo) / 2
    q = np.abs(samples[:, :3] - centre) - half
    box_sdf = np.linalg.norm(np.maximum(q, 0), axis=1) + np.minimum(q.max(axis=1), 0)
    assert np.allclose(samples[:, 3], box_sdf, atol=1e-4)
    assert np.median(np.abs(samples[:400, 3])) < 0.05 < np.median(np.abs(samples[400:, 3]))  # near, then uniform


def test_from_run_encodes_at_the_runs_subset(tiny_run, tmp_path) -> None:
    """The run's data.encode_subset picks the fixed positions; a config from before the option means "random"."""
    from datamodules.subsets import fixed_uniform_subset

    run = tmp_path / "run"
    for rel in ("autoencoder/autoencoder.ckpt", "prepare/collection.json"):
        (run / rel).parent.mkdir(parents=True, exist_ok=True)
        (run / rel).write_bytes((tiny_run / rel).read_bytes())
    for config, method in (
        ("data:\n  uniform_per_item: 512\n", "random"),
        ("data:\n  uniform_per_item: 512\n  encode_subset: farthest\n", "farthest"),
    ):
        (run / "config.yaml").write_text(config)
        editor = ShapeEditor.from_run(run, device="cpu")
        assert np.array_equal(editor.encode_index, fixed_uniform_subset(editor.uniform_positions, 512, 0, method))
        assert np.array_equal(editor.encode_positions, editor.uniform_positions[editor.encode_index])
