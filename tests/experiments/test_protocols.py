"""The evaluation protocols of issue 6: latent-space properties, COV/MMD, segmentation, ablation measures."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import torch
import trimesh

from editing.api import Latent
from editing.measures import score_segmentation
from experiments.protocols import cov_mmd
from experiments.protocols.ablation_measures import (
    ablation_measures,
    change_near_and_far,
    mesh_topology,
    step_locality,
    style_under_handle_warps,
    swap_consistency,
    topology_changes,
)
from experiments.protocols.latent_properties import (
    editability,
    handle_uniqueness,
    mean_gap,
    noise_reprojection,
    paired_difference,
    uniqueness_editability,
)
from experiments.protocols.segmentation_protocol import apply_remap, class_of, label_remap, segmentation_protocol
from geometry.chamfer import chamfer_distance, chamfer_matrix
from geometry.marching_cubes import extract_mesh


@pytest.fixture(scope="module")
def tiny(tiny_pipeline):
    """(run folder, its ShapeEditor) of the session's tiny pipeline."""
    from editing.api import ShapeEditor

    return tiny_pipeline.run, ShapeEditor.from_run(tiny_pipeline.run)


# ------------------------------------------------------------------------------------------------ COV/MMD
def _pair_cloud(x: float) -> np.ndarray:
    """Two points at (x, 0, 0) and (x, 0, 1): the Chamfer distance of two such clouds is 2 |x - x'|."""
    return np.array([[x, 0.0, 0.0], [x, 0.0, 1.0]])


def test_cov_mmd_hand_checked_3_plus_3():
    generated = [_pair_cloud(x) for x in (0.0, 1.0, 5.0)]
    reference = [_pair_cloud(x) for x in (0.5, 4.0, 10.0)]
    dist = chamfer_matrix(generated, reference, backend="kdtree")
    # By hand: D[g, r] = 2 |g - r|.
    expected = np.array([[1.0, 8.0, 20.0], [1.0, 6.0, 18.0], [9.0, 2.0, 10.0]])
    np.testing.assert_allclose(dist, expected, atol=1e-12)
    cov, mmd = cov_mmd.coverage_mmd(dist)
    # Nearest references: g0 -> r0, g1 -> r0, g5 -> r1: 2 of 3 references covered.
    assert cov == pytest.approx(2 / 3)
    # Per reference, the nearest generated: r0 1, r1 2, r2 10 -> mean 13/3.
    assert mmd == pytest.approx(13 / 3)


def test_chamfer_matrix_both_backends_match_geometry(rng):
    a = [rng.normal(size=(50, 3)) for _ in range(3)]
    b = [rng.normal(size=(40, 3)) + 0.3 for _ in range(4)]
    reference = np.array([[chamfer_distance(x, y) for y in b] for x in a])
    np.testing.assert_allclose(chamfer_matrix(a, b, backend="kdtree"), reference, rtol=1e-10)
    np.testing.assert_allclose(chamfer_matrix(a, b, backend="torch"), reference, rtol=1e-4)
    # One-sided asymmetry: {0, e_x} against {0}: 0.5 one way, 0 the other.
    d = chamfer_matrix([np.array([[0, 0, 0], [1.0, 0, 0]])], [np.zeros((1, 3))])
    assert d[0, 0] == pytest.approx(0.5)
    with pytest.raises(ValueError, match="backend"):
        chamfer_matrix(a, b, backend="gpu")


def test_prepare_cloud_unit_sphere_and_ground(rng):
    pts = rng.normal(size=(500, 3)) * [3.0, 1.0, 0.5] + [5.0, -2.0, 7.0]
    out = cov_mmd.prepare_cloud(pts)
    assert out[:, 2].min() == pytest.approx(0.0)
    centred = out.copy()
    centred[:, 2] -= 0.5 * (out[:, 2].max() + out[:, 2].min())
    assert np.linalg.norm(centred - 0.5 * (centred.max(0) + centred.min(0)), axis=1).max() == pytest.approx(1.0)


def test_split_a_b_is_seeded_and_disjoint():
    ids = [f"s{i}" for i in range(20)]
    a, b = cov_mmd.split_a_b(ids, 5, None, seed=3)
    assert len(a) == 5 and len(b) == 15 and not set(a) & set(b)
    assert cov_mmd.split_a_b(ids, 5, None, seed=3) == (a, b)
    assert len(cov_mmd.split_a_b(ids, 5, 4, seed=3)[1]) == 4
    with pytest.raises(ValueError, match="cov_a"):
        cov_mmd.split_a_b(ids, 20, None, seed=0)


_BOXES = {f"box{i}": (1.0, 0.25 + 0.25 * i, 0.15 + 0.1 * (i % 3)) for i in range(7)}


def _box(shape_id: str) -> trimesh.Trimesh:
    return trimesh.creation.box(extents=_BOXES[shape_id])


def _box_sampler(shape_id: str, n: int, seed: int) -> np.ndarray:
    points, _ = trimesh.sample.sample_surface(_box(shape_id), n, seed=seed)
    return np.asarray(points)


class _BoxEditor:
    """An editor whose every variation and reconstruction of a shape is that shape's own box."""

    def variations(self, shape_id, n, pool=None, rounds=4, seed=0):
        return [shape_id] * n

    def encode(self, shape_id):
        return shape_id

    def decode_mesh(self, latent, resolution=64, level=0.0):
        return _box(latent)


def test_cov_mmd_protocol_with_exact_variations_equals_ground_truth():
    ids = list(_BOXES)
    out = cov_mmd.cov_mmd_protocol(
        _BoxEditor(),
        ids,
        _box_sampler,
        n_a=3,
        n_variations=2,
        n_points=1024,
        rescale_points=4096,
        rescale_pairs=2,
        seed=0,
        backend="kdtree",
    )
    # Variations and reconstructions are A's own shapes: the same coverage as A's ground truth, and MMDs that
    # differ only by sampling (a fraction of the sampling floor).
    assert out["cov_percent"] == pytest.approx(out["gtA_cov_percent"])
    assert out["noedit_cov_percent"] == pytest.approx(out["gtA_cov_percent"])
    assert abs(out["mmd_x100"] - out["gtA_mmd_x100"]) < out["cov_floor_x100"]
    assert out["mmd_x100"] > out["cov_floor_x100"] > 0
    # More points, smaller Chamfer between distinct shapes: the coefficient is below 1.
    assert 0.5 < out["cov_rescale_coefficient"] < 1.0
    assert out["mmd_x100_rescaled"] == pytest.approx(out["mmd_x100"] * out["cov_rescale_coefficient"])
    assert out["cov_params"]["a"] == 3 and out["cov_params"]["b"] == 4 and out["cov_n_variations_scored"] == 6
    assert out["cov_empty_meshes"] == 0


def test_sampling_floor_falls_with_more_points():
    ids = list(_BOXES)[:2]
    assert cov_mmd.sampling_floor(_box_sampler, ids, 4096) < cov_mmd.sampling_floor(_box_sampler, ids, 256)


# ----------------------------------------------------------------------------------------- latent properties
def test_handle_uniqueness_analytic():
    handles = np.zeros((3, 1, 3))
    handles[1, 0, 0] = 1.0
    handles[2, 0, 0] = 4.0
    np.testing.assert_allclose(handle_uniqueness(handles), [1.0, 1.0, 3.0])


def test_noise_reprojection_on_tiny_run(tiny):
    _, editor = tiny
    ids = list(editor.collection.shape_ids)
    out = noise_reprojection(editor, ids, n_trials=3, seed=1)
    values = np.array(out["noise_left_values"])
    assert len(values) == 3 and np.all(values >= 0) and np.all(np.isfinite(values))
    assert out["noise_left_mean"] == pytest.approx(values.mean())
    assert out["noise_left_median"] == pytest.approx(np.median(values))
    assert out["noise_params"]["amplitude"] == 0.03
    assert noise_reprojection(editor, ids, n_trials=3, seed=1)["noise_left_values"] == out["noise_left_values"]


def test_uniqueness_editability_on_tiny_run(tiny):
    _, editor = tiny
    ids = list(editor.collection.shape_ids)
    out = uniqueness_editability(editor, ids, group=2, n_shifts=2, seed=0)
    assert out["uniqueness_group"] == 2 and len(out["uniqueness_rows"]) == 4
    assert out["unique_uniqueness_mean"] >= out["common_uniqueness_mean"]
    for key in ("unique_edit_lost_mean", "unique_edit_lost_median", "common_edit_lost_mean", "common_edit_lost_median"):
        assert math.isfinite(out[key]) and out[key] >= 0
    unique = {r["shape"] for r in out["uniqueness_rows"] if r["group"] == "unique"}
    common = {r["shape"] for r in out["uniqueness_rows"] if r["group"] == "common"}
    assert not unique & common
    kept = {g: [r["edit_kept"] for r in out["uniqueness_rows"] if r["group"] == g] for g in ("unique", "common")}
    assert out["uniqueness_kept_gap"] == pytest.approx(np.mean(kept["common"]) - np.mean(kept["unique"]))
    assert math.isfinite(out["uniqueness_kept_gap_se"]) and out["uniqueness_kept_gap_se"] >= 0
    # A group larger than half the pool is capped so the groups never overlap.
    assert uniqueness_editability(editor, ids[:4], group=10, n_shifts=1)["uniqueness_group"] == 2


class _FakeEditor:
    """An editor with known answers: a random shift's kept moves with its seed (0.4 - 0.01 (seed mod 3)); a
    plausible edit keeps 0.9, handle noise 0.25 is left; the full edit keeps 0.8 with the mirrored handle at 0.1,
    at 0.95 / 1.0 with the mirror option and 0.9 / 0.2 with the fit; shape i's handles are i^2 * ones, so the
    uniqueness order is known."""

    surface_follows_by_construction = True

    def edit_retention(self, shape, shift, seed, n_trials=1):
        from types import SimpleNamespace

        kept = 0.4 - 0.01 * (seed % 3)
        return SimpleNamespace(kept=kept, base_error=0.2, lost=1.0 - kept)

    def directed_kept(self, shape, shifts):
        return np.full(len(shifts), 0.4)

    def toward_shape_kept(self, shape, other, fraction):
        assert shape != other
        return 0.9

    def handle_noise_left(self, shape, amplitude, seed, n_trials):
        return 0.25

    def surface_follows_handle(self, shape, distance):
        return 1.0

    def outward_edit(self, shape, offset, pin=False, mirror=False, fit_steps=0):
        from types import SimpleNamespace

        kept, ratio = (0.95, 1.0) if mirror else (0.9, 0.2) if fit_steps else (1.0, 0.0) if pin else (0.8, 0.1)
        return SimpleNamespace(kept=kept, mirror_ratio=ratio)

    def encode_many(self, ids):
        from types import SimpleNamespace

        import torch

        return [SimpleNamespace(handles=torch.full((2, 3), float(i) ** 2)) for i in range(len(ids))]


def test_editability_reports_the_learned_measures_and_each_editor_option_apart():
    ids = [f"s{i}" for i in range(6)]
    out = editability(_FakeEditor(), ids, n_trials=5, seed=0)
    assert out["toward_shape_kept_mean"] == pytest.approx(0.9) and out["toward_shape_kept_se"] == pytest.approx(0.0)
    assert out["handle_noise_left_mean"] == pytest.approx(0.25)
    assert 0.37 <= out["edit_kept_median"] <= 0.4 and out["edit_base_error_median"] == pytest.approx(0.2)
    assert out["full_edit_kept_median"] == pytest.approx(0.8) and out["full_edit_mirror_ratio_median"] == pytest.approx(
        0.1
    )
    assert out["full_edit_with_mirror_mirror_ratio_median"] == pytest.approx(1.0)
    assert out["full_edit_with_fit_kept_median"] == pytest.approx(0.9)
    assert out["full_edit_pinned_kept_median"] == pytest.approx(1.0)
    assert out["surface_follows_by_construction"] is True
    towards = [r for r in out["editability_rows"] if "toward" in r]
    assert len(towards) == 6 and all(r["toward"] != r["shape"] and r["toward"] in ids for r in towards)


def test_uniqueness_draws_per_shape_or_paired_and_both_gaps():
    ids = [f"s{i}" for i in range(6)]
    editor = _FakeEditor()
    unique = uniqueness_editability(editor, ids, group=2, n_shifts=2, seed=0)
    rows = unique["uniqueness_rows"]
    # Each shape its own draws (this editor's kept moves with the seed), or every shape the same ones.
    assert len({r["edit_kept"] for r in rows}) > 1
    kept = {g: [r["edit_kept"] for r in rows if r["group"] == g] for g in ("unique", "common")}
    lost = {g: [r["edit_lost"] for r in rows if r["group"] == g] for g in ("unique", "common")}
    assert unique["uniqueness_kept_gap"] == pytest.approx(np.mean(kept["common"]) - np.mean(kept["unique"]))
    assert unique["uniqueness_lost_gap"] == pytest.approx(np.mean(lost["unique"]) - np.mean(lost["common"]))
    paired = uniqueness_editability(editor, ids, group=2, n_shifts=2, seed=0, paired_draws=True)
    assert len({r["edit_kept"] for r in paired["uniqueness_rows"]}) == 1
    assert paired["uniqueness_kept_gap"] == 0.0 and paired["uniqueness_params"]["paired_draws"] is True
    assert unique["uniqueness_params"]["paired_draws"] is False


class _ClippingEditor:
    """An editor whose collection fills the box [-1, 1]^3 and whose re-encoding clips handles to it, so a shift
    leaving the box is reverted: shape i's handles are values[i] * ones (2 handles), the two outermost alone
    at the box's corners (the most unique), the others clustered inside."""

    values = [-1.0, 1.0, 0.0, 0.02, 0.05, 0.09]

    def __init__(self):
        from types import SimpleNamespace

        self.module = SimpleNamespace()

    def encode_many(self, ids):
        from types import SimpleNamespace

        return [SimpleNamespace(handles=torch.full((2, 3), v)) for v in self.values[: len(ids)]]

    @staticmethod
    def _kept(h, u):
        hb, hs = torch.clamp(h, -1, 1), torch.clamp(h[None] + u, -1, 1)
        return ((hs - hb) * u).flatten(1).sum(1) / (u * u).flatten(1).sum(1)

    def directed_kept(self, latent, shifts):
        return self._kept(latent.handles, torch.as_tensor(shifts, dtype=torch.float32)).numpy()

    def edit_retention(self, latent, shift, seed, n_trials=1):
        from types import SimpleNamespace

        u = (torch.rand(n_trials, 2, 3, generator=torch.Generator().manual_seed(seed)) * 2 - 1) * shift
        kept = float(self._kept(latent.handles, u).mean())
        return SimpleNamespace(kept=kept, base_error=0.0, lost=1.0 - kept)


def test_boundary_shifts_find_the_collection_edge():
    """At the box's corners the outward shift (away from the mean handles) is clipped, so kept 0, the inward one
    1; inside the box both are kept, 1."""
    out = uniqueness_editability(_ClippingEditor(), [f"s{i}" for i in range(6)], group=2, n_shifts=4, seed=0)
    rows = {r["shape"]: r for r in out["uniqueness_rows"]}
    assert {r["group"] for s, r in rows.items() if s in ("s0", "s1")} == {"unique"}
    assert rows["s0"]["outward_kept"] == pytest.approx(0.0, abs=1e-6) and rows["s0"]["inward_kept"] == pytest.approx(
        1.0
    )
    assert out["unique_outward_kept_mean"] == pytest.approx(0.0, abs=1e-6)
    assert out["unique_inward_kept_mean"] == pytest.approx(1.0)
    assert out["unique_boundary_gap"] == pytest.approx(1.0) and out["unique_boundary_gap_se"] == pytest.approx(
        0.0, abs=1e-6
    )
    assert out["common_outward_kept_mean"] == pytest.approx(1.0) and out["common_inward_kept_mean"] == pytest.approx(
        1.0
    )
    assert out["common_boundary_gap"] == pytest.approx(0.0, abs=1e-6)
    # Random shifts at a corner are clipped in about half their coordinates: less kept than inside, but the
    # boundary gap reads the edge apart from that.
    assert out["uniqueness_kept_gap"] > 0


def test_paired_difference_against_hand_computed_values():
    a = [{"shape": "x", "seed": 1, "kept": 0.5}, {"shape": "y", "seed": 2, "kept": 0.9}]
    b = [{"shape": "x", "seed": 1, "kept": 0.7}, {"shape": "y", "seed": 2, "kept": 0.8}]
    mean, se = paired_difference(a, b)  # differences -0.2, +0.1: mean -0.05, sd 0.3 / sqrt(2), s.e. 0.15
    assert mean == pytest.approx(-0.05) and se == pytest.approx(0.15)
    # A draw without a value on either side (nan) is left out of the pairs.
    c = [*a, {"shape": "z", "seed": 3, "kept": float("nan")}]
    d = [*b, {"shape": "z", "seed": 3, "kept": 0.4}]
    assert paired_difference(c, d) == pytest.approx((-0.05, 0.15))
    with pytest.raises(ValueError, match="same non-empty"):
        paired_difference(a, b[::-1])


def test_editability_records_its_draws_for_pairing():
    editor = _FakeEditor()
    ids = [f"s{i}" for i in range(6)]
    out = editability(editor, ids, n_trials=5, seed=3)
    again = editability(editor, ids, n_trials=5, seed=3)
    assert len(out["edit_draws"]) == 5
    assert np.median([d["kept"] for d in out["edit_draws"]]) == pytest.approx(out["edit_kept_median"])
    assert paired_difference(out["edit_draws"], again["edit_draws"]) == pytest.approx((0.0, 0.0))


def test_mean_gap_against_hand_computed_values():
    # means 2 and 5; unbiased variances 1 and 4 over 3 values each -> se sqrt(1/3 + 4/3)
    gap, se = mean_gap([1.0, 2.0, 3.0], [3.0, 5.0, 7.0])
    assert gap == pytest.approx(-3.0) and se == pytest.approx(np.sqrt(5.0 / 3.0))
    assert math.isnan(mean_gap([1.0], [2.0, 3.0])[1])
    with pytest.raises(ValueError, match="non-empty"):
        mean_gap([], [1.0])


# ------------------------------------------------------------------------------------------- segmentation
def test_airplane_label_remap_merges_engines():
    names = ["body", "wing", "tail", "engine"]
    mapping, parts = label_remap(names)
    assert mapping.tolist() == [0, 1, 2, 1] and parts == ["body", "wing", "tail"]
    mapping, parts = label_remap(names, engine_to="body")
    assert mapping.tolist() == [0, 1, 2, 0] and parts == ["body", "wing", "tail"]
    np.testing.assert_array_equal(apply_remap(np.array([3, -1, 2, 0, 1]), np.array([0, 1, 2, 1])), [1, -1, 2, 0, 1])
    with pytest.raises(ValueError, match="engine"):
        label_remap(names, engine_to="tail")


def test_part_counts_match_the_paper():
    assert len(label_remap(["body", "wing", "tail", "engine"])[1]) == 3
    assert label_remap(["back", "seat", "leg", "arm"])[1] == ["back", "seat", "leg", "arm"]
    assert label_remap(["top", "leg"])[1] == ["top", "leg"]
    assert class_of("airplanes") == "airplane" and class_of(["top", "leg"]) == "table" and class_of("cars") is None


def test_permuted_labelling_maps_back_to_100_percent(rng):
    truth = rng.integers(0, 4, size=300)
    perm = np.array([2, 0, 3, 1])
    score = score_segmentation(perm[truth], truth, 4)
    assert score["accuracy"] == 1.0 and score["mean_iou"] == 1.0
    # A part missing from both prediction and truth scores IoU 1 (BAE-Net): 3 present labels of 4.
    truth3 = np.where(truth == 3, 0, truth)
    score = score_segmentation(perm[truth3], truth3, 4)
    assert score["accuracy"] == 1.0 and score["per_part_iou"][3] == 1.0


class _OracleSegmenter:
    """segment() returns the true (remapped) labels of the points under a fixed permutation."""

    def __init__(self, collection, mapping, perm):
        self.collection, self.mapping, self.perm = collection, mapping, perm

    def segment(self, shape_id, n_parts, points=None, n_shifts=0, seed=0):
        from scipy.spatial import cKDTree

        data = self.collection.load(shape_id)
        _, idx = cKDTree(data["surface_points"]).query(points)
        return self.perm[apply_remap(data["surface_labels"], self.mapping)[idx]]


def test_segmentation_protocol_oracle_scores_100_percent(tiny):
    _, editor = tiny
    collection = editor.collection
    mapping, parts = label_remap(collection.label_names)
    oracle = _OracleSegmenter(collection, mapping, np.array([1, 2, 0]))
    out = segmentation_protocol(oracle, collection, list(collection.shape_ids)[:2], n_shapes=2, n_shifts=1, n_points=64)
    assert out["segmentation_accuracy"] == 1.0 and out["segmentation_miou"] == 1.0
    assert out["segmentation_parts"] == 3 and out["segmentation_class"] == "airplane"
    assert out["segmentation_params"]["remap"] == [0, 1, 2, 1]


def test_segmentation_protocol_on_tiny_run(tiny):
    _, editor = tiny
    collection = editor.collection
    out = segmentation_protocol(editor, collection, list(collection.shape_ids)[:1], n_shapes=1, n_shifts=4, n_points=64)
    assert 0.0 <= out["segmentation_accuracy"] <= 1.0 and 0.0 <= out["segmentation_miou"] <= 1.0
    assert out["segmentation_shapes"] == 1 and {
        "segmentation_iou_body",
        "segmentation_iou_wing",
        "segmentation_iou_tail",
    } <= set(out)


# --------------------------------------------------------------------------------------- ablation measures
def test_ablation_measures_on_tiny_run(tiny):
    _, editor = tiny
    ids = list(editor.collection.shape_ids)[:2]
    # Each count on its own: the costlier measures on 1 shape, the swaps and the topology steps on both.
    out = ablation_measures(
        editor, ids, n_shapes=1, directions=1, edit_trials=1, topology_shapes=2, topology_steps=2, swap_shapes=2
    )
    for key in (
        "abl_handle_sensitivity",
        "abl_handle_sensitivity_cv",
        "abl_style_sensitivity",
        "abl_edit_output_change",
        "abl_edit_shortfall",
        "abl_edit_lost",
        "abl_swap_handle_error",
        "abl_swap_style_error",
        "abl_handle_sensitivity_p95_median",
        "abl_topology_changes",
        "abl_swap_handle_share",
    ):
        assert math.isfinite(out[key]), key
    assert out["abl_handle_sensitivity_p95_median"] >= 1.0 and 0.0 <= out["abl_swap_handle_share"] <= 1.0
    assert out["abl_topology_steps"] == 4 and [(d["shape"], d["seed"]) for d in out["topology_draws"]] == [
        (ids[0], 0),
        (ids[0], 1),
        (ids[1], 0),
        (ids[1], 1),
    ]
    assert out["ablation_params"]["shapes"] == 1 and out["ablation_params"]["swap_shapes"] == 2
    assert len(out["locality_draws"]) == 4 and 0.0 <= out["abl_step_far_share"] <= 1.0
    assert out["abl_handle_sensitivity"] > 0
    assert len(out["abl_handle_sensitivity_per_handle"]) == editor.n_handles
    assert out["abl_swap_pairs"] == 1


def _spheres(centres, radii):
    centres, radii = np.asarray(centres, dtype=float), np.broadcast_to(np.asarray(radii, dtype=float), (len(centres),))
    return lambda p: np.min(np.linalg.norm(p[:, None] - centres[None], axis=-1) - radii[None], axis=1)


def test_mesh_topology_of_sphere_torus_and_two_spheres():
    torus = lambda p: np.sqrt((np.linalg.norm(p[:, :2], axis=1) - 0.5) ** 2 + p[:, 2] ** 2) - 0.2  # noqa: E731
    assert mesh_topology(extract_mesh(_spheres([[0, 0, 0]], 0.5), resolution=40, bound=1.0)) == (1, 2)
    assert mesh_topology(extract_mesh(torus, resolution=40, bound=1.0)) == (1, 0)
    assert mesh_topology(extract_mesh(_spheres([[0.5, 0, 0], [-0.5, 0, 0]], 0.3), resolution=40, bound=1.0)) == (2, 4)
    assert mesh_topology(trimesh.Trimesh()) == (0, 0)
    # A speck beside the shape (0.64% of the area) is not a piece of it.
    speck = extract_mesh(_spheres([[0, 0, 0], [0.7, 0.7, 0.7]], [0.5, 0.04]), resolution=80, bound=1.0)
    assert len(speck.split(only_watertight=False)) == 2 and mesh_topology(speck) == (1, 2)
    assert mesh_topology(speck, min_area_share=0.0) == (2, 4)


class _SplittingEditor:
    """Decodes one sphere while handle 0 stays within `reach` of the origin, two once it leaves."""

    def __init__(self, reach):
        self.reach = reach

    def encode(self, shape_id):
        return Latent(torch.zeros(3, 3), torch.zeros(4))

    def decode_mesh(self, latent, resolution=64):
        apart = float(torch.linalg.norm(latent.handles[0])) > self.reach
        sdf = _spheres([[0.5, 0, 0], [-0.5, 0, 0]], 0.3) if apart else _spheres([[0, 0, 0]], 0.5)
        return extract_mesh(sdf, resolution=24, bound=1.0)


def test_topology_changes_count_the_steps_that_split_the_shape():
    # A step of 0.02 on a random one of 3 handles: only steps on handle 0 leave a reach of 0.01.
    out = topology_changes(_SplittingEditor(0.01), ["a", "b", "c"], step=0.02, steps=8, seed=3)
    rng = np.random.default_rng(3 + 2)
    on_handle_0 = []
    for _ in range(3):
        for _ in range(8):
            on_handle_0.append(int(rng.integers(3)) == 0)
            rng.normal(size=(1, 3))
    assert out["abl_topology_steps"] == 24 and out["abl_topology_changes"] == pytest.approx(np.mean(on_handle_0))
    assert [d["changed"] for d in out["topology_draws"]] == [float(x) for x in on_handle_0]
    assert [(d["shape"], d["seed"]) for d in out["topology_draws"][7:9]] == [("a", 7), ("b", 0)]
    assert 0 < out["abl_topology_changes"] < 1
    assert topology_changes(_SplittingEditor(1.0), ["a"], step=0.02, steps=4)["abl_topology_changes"] == 0.0
    with pytest.raises(ValueError, match="step"):
        topology_changes(_SplittingEditor(1.0), ["a"], step=0.0)


class _CellDecoderEditor:
    """Two handles at x = -0.5 and 0.5; decode_sdf = 0.01 + the summed coordinates of a handle's offset from
    its start, in that handle's cell only (local) or everywhere (not local)."""

    start = torch.tensor([[-0.5, 0.0, 0.0], [0.5, 0.0, 0.0]])
    encode_positions = np.random.default_rng(0).uniform(-1, 1, size=(200, 3))

    def __init__(self, local):
        self.local = local

    def encode(self, shape_id):
        return Latent(self.start.clone(), torch.zeros(4))

    def decode_sdf(self, latent, pos):
        offsets = (latent.handles - self.start).sum(dim=1).numpy().astype(np.float64)  # (2,)
        cell = np.argmin(np.linalg.norm(pos[:, None] - self.start.numpy()[None], axis=-1), axis=1)
        return 0.01 + (offsets[cell] if self.local else np.full(len(pos), offsets.sum()))


def test_step_locality_of_a_local_and_a_global_decoder():
    local = step_locality(_CellDecoderEditor(local=True), ["a", "b"], step=0.02, steps=5, seed=1)
    spread = step_locality(_CellDecoderEditor(local=False), ["a", "b"], step=0.02, steps=5, seed=1)
    assert local["abl_step_far_share"] == pytest.approx(0.0)  # the change stays in the moved handle's cell
    assert spread["abl_step_far_share"] == pytest.approx(0.5)  # the same change in both cells
    assert [(d["shape"], d["seed"]) for d in local["locality_draws"]] == [(s, i) for s in "ab" for i in range(5)]
    with pytest.raises(ValueError, match="steps"):
        step_locality(_CellDecoderEditor(local=True), ["a"], steps=0)


def test_edit_change_near_and_far_against_hand_computed_values():
    # Handles at x = -1 and x = +1; four positions, the one at x = 0.1 off the surface (|sdf| >= band).
    positions = np.array([[-0.9, 0, 0], [-0.5, 0, 0], [0.5, 0, 0], [0.1, 0, 0]])
    base = np.array([0.0, 0.01, -0.02, 0.2])
    edited = base + np.array([0.3, 0.1, 0.04, 5.0])
    handles = np.array([[-1.0, 0, 0], [1.0, 0, 0]])
    near, far = change_near_and_far(positions, base, edited, handles, np.array([True, False]), band=0.05)
    assert near == pytest.approx(0.2) and far == pytest.approx(0.04)
    near, far = change_near_and_far(positions, base, edited, handles, np.array([True, True]), band=0.05)
    assert near == pytest.approx((0.3 + 0.1 + 0.04) / 3) and math.isnan(far)


class _LinearDecoderEditor:
    """decode_sdf = a sum(h) + b sum(s) everywhere; re-encoding is the identity."""

    encode_positions = np.zeros((5, 3))

    def __init__(self, latents, a, b):
        self.latents, self.a, self.b = latents, a, b

    def encode(self, shape_id):
        return self.latents[shape_id]

    def decode_sdf(self, latent, pos):
        return np.full(len(pos), self.a * float(latent.handles.sum()) + self.b * float(latent.style.sum()))

    def reencode(self, latent):
        return latent


def test_swap_handle_share_against_hand_computed_values():
    latents = {
        "a": Latent(torch.zeros(2, 3), torch.zeros(4)),
        "b": Latent(torch.full((2, 3), 0.5), torch.ones(4)),
    }  # sum(h) differs by 3, sum(s) by 4
    out = swap_consistency(_LinearDecoderEditor(latents, a=2.0, b=0.5), ["a", "b"])
    assert out["abl_swap_handle_share"] == pytest.approx(6.0 / (6.0 + 2.0))  # |2 x 3| against |0.5 x 4|
    assert out["abl_swap_handle_error"] == 0.0 and out["abl_swap_style_error"] == 0.0
    assert [(d["shape"], d["seed"]) for d in out["swap_draws"]] == [("a", "b"), ("b", "a")]
    assert [d["handle_share"] for d in out["swap_draws"]] == pytest.approx([0.75, 0.75])
    assert swap_consistency(_LinearDecoderEditor(latents, a=0.0, b=0.5), ["a", "b"])["abl_swap_handle_share"] == 0.0


def _balls(radius: float, centre: float):
    """SDF (N, 3) -> (N,) of two balls of `radius` at x = +-centre."""

    def sdf(points):
        p = np.asarray(points, dtype=np.float64)
        return (
            np.minimum(np.linalg.norm(p - [centre, 0, 0], axis=1), np.linalg.norm(p + [centre, 0, 0], axis=1)) - radius
        )

    return sdf


class _BallsEditor:
    """Reads a two-ball cloud exactly: per side of x = 0, the ball through its near-surface samples (|p - c| =
    sdf + r is linear in (r, c, r^2 - |c|^2) once squared). Handles: the two centres; style: the two radii
    (invariant: a warp about the handles moves each ball rigidly), or the radii plus the centres' x (follows
    the handles). decode_sdf: balls at the handles with radii style - (that x, when the style follows)."""

    def __init__(self, style_follows_handles: bool):
        g = np.linspace(-1.1, 1.1, 32)
        self.encode_positions = np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3)
        self.follows = style_follows_handles

    def encode_many(self, clouds):
        out = []
        for c in clouds:
            centres, radii = [], []
            for side in (1.0, -1.0):
                rows = c[(side * c[:, 0] > 0) & (np.abs(c[:, 3]) < 0.1)].astype(np.float64)
                p, d = rows[:, :3], rows[:, 3]
                solution = np.linalg.lstsq(
                    np.column_stack([2 * d, 2 * p, np.ones(len(p))]), (p**2).sum(1) - d**2, rcond=None
                )[0]
                radii.append(solution[0])
                centres.append(solution[1:4])
            h = np.stack(centres)
            style = np.array(radii) + (h[:, 0] if self.follows else 0.0)
            out.append(Latent(torch.tensor(h, dtype=torch.float32), torch.tensor(style, dtype=torch.float32)))
        return out

    def decode_sdf(self, latent, pos):
        h, style = latent.handles.numpy().astype(np.float64), latent.style.numpy().astype(np.float64)
        radii = style - (h[:, 0] if self.follows else 0.0)
        return (np.linalg.norm(np.asarray(pos)[:, None] - h[None], axis=-1) - radii[None]).min(axis=1)


def test_style_under_handle_warps_of_an_invariant_and_a_handle_reading_style():
    shapes = {"small": _balls(0.2, 0.6), "large": _balls(0.3, 0.65)}
    still = style_under_handle_warps(_BallsEditor(False), shapes.get, list(shapes), warps=3, seed=1)
    # Balls 1.2 apart, warps of width 0.15: each ball moves rigidly with its handle and keeps its radius.
    assert still["abl_warp_style_shift"] == pytest.approx(0.0, abs=1e-3)
    assert still["abl_warp_style_share"] == pytest.approx(0.0, abs=1e-3)  # the style adds nothing to the change
    assert [(d["shape"], d["seed"]) for d in still["style_draws"]] == [(s, i) for s in shapes for i in range(3)]
    moving = style_under_handle_warps(_BallsEditor(True), shapes.get, list(shapes), warps=3, seed=1)
    assert moving["abl_warp_style_shift"] > 0.2 and 0.0 < moving["abl_warp_style_share"] < 1.0
    assert style_under_handle_warps(_BallsEditor(False), shapes.get, ["small"]) == {}  # no style distance to scale by
    with pytest.raises(ValueError, match="warps"):
        style_under_handle_warps(_BallsEditor(False), shapes.get, list(shapes), warps=0)


# ------------------------------------------------------------------------------------------ evaluate stage
def test_evaluate_stage_writes_every_protocol(tiny):
    run, _ = tiny
    metrics = json.loads((run / "metrics.json").read_text())
    for key in (
        "recon_chamfer_x100",
        "floor_chamfer_x100",
        "retrieval_chamfer_x100",
        "noise_left_mean",
        "noise_left_median",
        "edit_lost_mean",
        "unique_edit_lost_mean",
        "common_edit_lost_mean",
        "cov_percent",
        "mmd_x100",
        "mmd_x100_rescaled",
        "cov_floor_x100",
        "noedit_cov_percent",
        "noedit_mmd_x100",
        "segmentation_accuracy",
        "segmentation_miou",
        "abl_handle_sensitivity",
        "edit_before_mesh",
        "transfer_handles_a_style_b",
        "edit_kept_median",
        "edit_base_error_median",
        "unique_edit_kept_median",
        "common_edit_kept_median",
        "full_edit_kept_median",
        "full_edit_pinned_kept_median",
        "toward_shape_kept_mean",
        "handle_noise_left_mean",
        "full_edit_with_fit_kept_median",
        "full_edit_with_mirror_mirror_ratio_median",
        "asymmetric_stretched_tip",
        "canonical_extent_x_correlation",
        "encoder_translation_response",
        "recon_iou_body",
    ):
        assert key in metrics, key
    for key in (
        "edit_kept_median",
        "full_edit_kept_median",
        "full_edit_pinned_kept_median",
        "encoder_translation_response",
        "toward_shape_kept_mean",
        "handle_noise_left_mean",
        "canonical_extent_x_slope",
    ):
        assert math.isfinite(metrics[key]), key
    assert set(metrics["protocols"]) == {
        "noise_reprojection",
        "uniqueness_editability",
        "cov_mmd",
        "segmentation",
        "ablation_measures",
        "editability",
        "handle_encoder_response",
    }
    assert metrics["protocols"]["cov_mmd"]["a"] == 2 and metrics["protocols"]["cov_mmd"]["points"] == 4096
    assert "per_shape" not in metrics
    details = json.loads((run / "evaluate" / "details.json").read_text())
    assert details["per_shape"] and details["uniqueness_rows"]
    assert list((run / "evaluate" / "meshes").glob("recon_*.ply")) and list(
        (run / "evaluate" / "meshes").glob("gt_*.ply")
    )
