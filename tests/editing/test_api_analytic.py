"""ShapeEditor against a linear stand-in module whose decode/encode round trip is known exactly."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

import editing.codec as codec
from editing.api import Latent, ShapeEditor
from editing.measures import score_segmentation
from tests.editing.stub_module import LinearStubModule, SphereUnionModule, mirror_projection

K, S = 4, 3


def make_editor(
    features: str = "cos", n_positions: int = 3000, n_encode: int = 2048
) -> tuple[ShapeEditor, LinearStubModule]:
    module = LinearStubModule(k=K, style_dim=S, features=features)
    positions = np.random.default_rng(0).uniform(-1.1, 1.1, (n_positions, 3)).astype(np.float32)
    return ShapeEditor(module, positions, n_encode_points=n_encode), module


def make_latent(seed: int = 1, symmetric: bool = False) -> Latent:
    rng = np.random.default_rng(seed)
    h = rng.uniform(-0.5, 0.5, (K, 3))
    if symmetric:  # handle 1 mirrors handle 0 about x = 0
        h[0, 0] = -abs(h[0, 0]) - 0.1
        h[1] = h[0] * np.array([-1.0, 1.0, 1.0])
    return Latent(torch.tensor(h, dtype=torch.float32), torch.tensor(rng.normal(size=S), dtype=torch.float32))


def latent_vector(lat: Latent) -> torch.Tensor:
    return torch.cat([lat.handles.flatten(), lat.style])


def cloud_of(editor: ShapeEditor, lat: Latent) -> np.ndarray:
    sdf = editor.decode_sdf(lat, editor.encode_positions)
    return np.concatenate([editor.encode_positions, sdf[:, None]], axis=1)


def distances(result) -> list[float]:
    return [list(r["distance_to_target"].values())[0] for r in result.trajectory]


UNIT = np.array([1.0, 1.0, 0.0]) / math.sqrt(2.0)


def test_identity_projection_moves_exactly_step_per_round_until_target() -> None:
    editor, _ = make_editor()
    lat = make_latent()
    target = lat.handles[1].numpy() + 0.3 * UNIT
    result = editor.edit(lat, {1: target}, step=0.075, max_rounds=10, min_progress=0.03)
    assert distances(result) == pytest.approx([0.3, 0.225, 0.15, 0.075, 0.0], abs=1e-4)
    assert result.rounds == 4 and result.stopped_because == "target_reached"
    assert len(result.trajectory) == 5 and [r["round"] for r in result.trajectory] == [0, 1, 2, 3, 4]
    assert torch.allclose(result.latent.handles[1], torch.tensor(target, dtype=torch.float32), atol=1e-4)
    others = [0, 2, 3]
    assert torch.allclose(result.latent.handles[others], lat.handles[others], atol=1e-4)
    assert torch.equal(result.latent.style, lat.style)


def test_snap_back_stops_when_a_round_brings_less_than_min_progress() -> None:
    editor, module = make_editor()
    lat = make_latent()
    # Re-encoding keeps half of any change: positions along the edit go 0.0375, 0.05625, ...
    module.set_projection(0.5 * torch.eye(3 * K + S), ref=latent_vector(lat))
    target = lat.handles[2].numpy() + 0.3 * UNIT
    result = editor.edit(lat, {2: target}, step=0.075, max_rounds=10, min_progress=0.03)
    assert distances(result) == pytest.approx([0.3, 0.2625, 0.24375], abs=1e-4)
    assert result.rounds == 2 and result.stopped_because == "min_progress"
    progress = [r["progress"] for r in result.trajectory[1:]]
    assert progress[0] >= 0.03 > progress[1]


@pytest.mark.parametrize("step,max_rounds", [(0.05, 2), (0.1, 3)])
def test_max_rounds_and_step_respected(step: float, max_rounds: int) -> None:
    editor, _ = make_editor()
    lat = make_latent()
    target = lat.handles[0].numpy() + 0.9 * UNIT
    result = editor.edit(lat, {0: target}, step=step, max_rounds=max_rounds, min_progress=0.03)
    assert result.rounds == max_rounds and result.stopped_because == "max_rounds"
    assert len(result.trajectory) == max_rounds + 1
    assert distances(result)[-1] == pytest.approx(0.9 - max_rounds * step, abs=1e-4)
    for before, now in zip(result.trajectory, result.trajectory[1:]):
        requested = np.array(now["requested"][0])
        assert np.linalg.norm(requested - np.array(before["handles"][0])) == pytest.approx(step, abs=1e-5)


def test_edit_propagates_to_the_mirrored_handle_through_reencoding() -> None:
    editor, module = make_editor()
    module.set_projection(mirror_projection(K, S, 0, 1))
    lat = make_latent(symmetric=True)
    start = lat.handles.clone()
    target = start[0].numpy() - np.array([0.3, 0.0, 0.0])  # handle 0 sits at x < 0: move it outward
    result = editor.edit(lat, {0: target}, step=0.075, max_rounds=10, min_progress=0.03)
    # Each round the edited handle keeps half of its move and hands the other half to its mirror; the
    # last move is clipped to the remaining 0.0375, half of which is below min_progress.
    assert [r["progress"] for r in result.trajectory[1:]] == pytest.approx([0.0375] * 7 + [0.01875], abs=1e-4)
    assert result.rounds == 8 and result.stopped_because == "min_progress"
    moved_edited = result.latent.handles[0] - start[0]
    moved_mirror = result.latent.handles[1] - start[1]
    assert moved_edited.numpy() == pytest.approx([-0.28125, 0.0, 0.0], abs=1e-3)
    assert moved_mirror.numpy() == pytest.approx([0.28125, 0.0, 0.0], abs=1e-3)


def test_two_handles_edited_together() -> None:
    editor, _ = make_editor()
    lat = make_latent()
    targets = {0: lat.handles[0].numpy() + 0.15 * UNIT, 2: lat.handles[2].numpy() - 0.3 * UNIT}
    result = editor.edit(lat, targets, step=0.075, max_rounds=10, min_progress=0.03)
    d = [r["distance_to_target"] for r in result.trajectory]
    assert [x[0] for x in d] == pytest.approx([0.15, 0.075, 0.0, 0.0, 0.0], abs=1e-4)
    assert [x[2] for x in d] == pytest.approx([0.3, 0.225, 0.15, 0.075, 0.0], abs=1e-4)
    assert result.rounds == 4 and result.stopped_because == "target_reached"


def test_style_held_fixed_by_edit_but_free_in_variations() -> None:
    editor, module = make_editor()
    lat = make_latent()
    proj = torch.eye(3 * K + S)
    proj[3 * K :, 3 * K :] *= 0.5  # re-encoding halves the style
    module.set_projection(proj)
    result = editor.edit(lat, {1: lat.handles[1].numpy() + 0.2 * UNIT}, max_rounds=3, min_progress=0.0)
    assert torch.equal(result.latent.style, lat.style)
    variations = editor.variations(lat, 3, pool=[make_latent(5)], rounds=4, seed=0)
    for v in variations:
        assert torch.allclose(v.style, lat.style * 0.5**4, atol=1e-5)


def test_variations_move_one_handle_toward_a_pool_shape_batched() -> None:
    editor, module = make_editor()
    base, pool = make_latent(1), [make_latent(2), make_latent(3)]
    module.decode_calls = 0
    variations = editor.variations(base, 6, pool=pool, rounds=4, step=0.075, seed=7)
    assert len(variations) == 6
    assert module.decode_calls == 4  # one batched decode per round for all 6 variations
    for v in variations:
        changed = torch.linalg.norm(v.handles - base.handles, dim=-1) > 1e-4
        assert int(changed.sum()) == 1
        j = int(torch.nonzero(changed)[0])
        ok = False
        for p in pool:
            d = float(torch.linalg.norm(p.handles[j] - base.handles[j]))
            expected = base.handles[j] + (p.handles[j] - base.handles[j]) * min(1.0, 0.3 / d)
            ok |= bool(torch.allclose(v.handles[j], expected, atol=1e-4))
        assert ok


def test_transfer_keeps_handles_and_swaps_style() -> None:
    editor, _ = make_editor()
    a, b = make_latent(1), make_latent(2)
    mixed, swapped = editor.transfer_style(cloud_of(editor, a), cloud_of(editor, b))
    assert torch.allclose(mixed.handles, a.handles, atol=1e-4) and torch.allclose(mixed.style, b.style, atol=1e-4)
    assert torch.allclose(swapped.handles, b.handles, atol=1e-4) and torch.allclose(swapped.style, a.style, atol=1e-4)


def test_encode_decode_reencode_round_trip_and_chunking(monkeypatch: pytest.MonkeyPatch) -> None:
    editor, module = make_editor()
    lat = make_latent()
    enc = editor.encode(cloud_of(editor, lat))
    assert torch.allclose(enc.handles, lat.handles, atol=1e-4) and torch.allclose(enc.style, lat.style, atol=1e-4)
    assert torch.allclose(latent_vector(editor.reencode(lat)), latent_vector(lat), atol=1e-4)
    points = np.random.default_rng(4).uniform(-1, 1, (1000, 3)).astype(np.float32)
    direct = module.decode(lat.handles[None], lat.style[None], torch.from_numpy(points)[None])[0].numpy()
    monkeypatch.setattr(codec, "MAX_POINTS_PER_PASS", 128)
    assert editor.decode_sdf(lat, points) == pytest.approx(direct, abs=1e-5)
    hs = torch.stack([make_latent(i).handles for i in range(5)])
    ss = torch.stack([make_latent(i).style for i in range(5)])
    chunked = editor._decode_batch(hs, ss, points)
    full = module.decode(hs, ss, torch.from_numpy(points)[None].expand(5, -1, -1))
    assert torch.allclose(chunked, full, atol=1e-5)


def test_noise_left_scales_with_what_the_projection_keeps() -> None:
    editor, module = make_editor()
    lat = make_latent()
    cloud = cloud_of(editor, lat)
    left_identity = editor.noise_left(cloud, noise=0.03, seed=3, n_trials=4)
    # A linear autoencoder keeps exactly the noise's projection onto its L-dim feature span: some, not all.
    assert 0.0 < left_identity < 0.5
    module.set_projection(0.5 * torch.eye(3 * K + S), ref=latent_vector(lat))
    assert editor.noise_left(cloud, noise=0.03, seed=3, n_trials=4) == pytest.approx(0.5 * left_identity, rel=1e-3)
    module.set_projection(torch.zeros(3 * K + S, 3 * K + S), ref=latent_vector(lat))
    assert editor.noise_left(cloud, noise=0.03, seed=3) == pytest.approx(0.0, abs=1e-5)


@pytest.mark.parametrize("alpha", [1.0, 0.25, 0.0])
def test_edit_lost_is_the_fraction_reencoding_drops(alpha: float) -> None:
    editor, module = make_editor()
    lat = make_latent()
    module.set_projection(alpha * torch.eye(3 * K + S), ref=latent_vector(lat))
    assert editor.edit_lost(lat, shift=0.1, seed=0, n_trials=3) == pytest.approx(1.0 - alpha, abs=1e-3)


@pytest.mark.parametrize("alpha", [1.0, 0.5, 0.0])
def test_edit_kept_is_what_the_projection_keeps_whatever_the_base_bias(alpha: float) -> None:
    editor, module = make_editor()
    lat = make_latent()
    ref = latent_vector(lat)
    module.set_projection(alpha * torch.eye(3 * K + S), ref=ref)
    unbiased = editor.edit_retention(lat, shift=0.1, seed=0, n_trials=3)
    assert unbiased.kept == pytest.approx(alpha, abs=1e-3)
    assert unbiased.base_error == pytest.approx(0.0, abs=1e-3)
    assert unbiased.lost == pytest.approx(1.0 - alpha, abs=1e-3)
    # The same projection, re-encoding every latent 0.05 off along x: kept does not change, the bias is
    # reported apart, and the paper's edit lost mixes the two.
    bias = torch.zeros(3 * K + S)
    bias[0 : 3 * K : 3] = 0.05
    module.set_projection(alpha * torch.eye(3 * K + S), ref=ref, bias=bias)
    biased = editor.edit_retention(lat, shift=0.1, seed=0, n_trials=3)
    assert biased.kept == pytest.approx(alpha, abs=1e-3)
    u = (torch.rand(3, K, 3, generator=torch.Generator().manual_seed(0)) * 2 - 1) * 0.1
    assert biased.base_error == pytest.approx(0.05 / float(torch.linalg.norm(u, dim=-1).mean()), rel=1e-3)
    assert biased.lost > unbiased.lost
    assert editor.edit_lost(lat, shift=0.1, seed=0, n_trials=3) == pytest.approx(biased.lost)


def test_directed_kept_is_each_shifts_share_the_projection_keeps() -> None:
    """A projection that reverts every handle's x and keeps the rest: a shift along x is kept 0, along y 1, and
    one with equal parts of both 1/2 (kept_t = <hs_t - hb, u_t> / ||u_t||^2), whatever the base bias."""
    editor, module = make_editor()
    lat = make_latent()
    proj = torch.eye(3 * K + S)
    proj[0 : 3 * K : 3, 0 : 3 * K : 3] = 0.0
    bias = torch.zeros(3 * K + S)
    bias[1 : 3 * K : 3] = 0.03
    module.set_projection(proj, ref=latent_vector(lat), bias=bias)
    along_x, along_y = torch.zeros(K, 3), torch.zeros(K, 3)
    along_x[:, 0], along_y[:, 1] = 0.05, -0.08
    kept = editor.directed_kept(lat, torch.stack([along_x, along_y, along_x + 0.625 * along_y]))
    assert kept.shape == (3,)
    assert kept == pytest.approx([0.0, 1.0, 0.5], abs=1e-3)
    with pytest.raises(ValueError, match=r"shifts must have shape \(T, 4, 3\)"):
        editor.directed_kept(lat, np.zeros((2, K, 2)))
    with pytest.raises(ValueError, match="non-zero"):
        editor.directed_kept(lat, np.stack([along_x.numpy(), np.zeros((K, 3))]))


@pytest.mark.parametrize("alpha", [1.0, 0.5, 0.0])
def test_toward_shape_kept_is_the_share_of_a_plausible_edit_the_projection_keeps(alpha: float) -> None:
    """1 for the identity, 0 for a constant projection (every latent re-encoded as the shape's own), alpha for a
    projection keeping alpha of any change."""
    editor, module = make_editor()
    lat, other = make_latent(1), make_latent(2)
    module.set_projection(alpha * torch.eye(3 * K + S), ref=latent_vector(lat))
    assert editor.toward_shape_kept(lat, other, fraction=0.3) == pytest.approx(alpha, abs=1e-3)
    with pytest.raises(ValueError, match="same handles"):
        editor.toward_shape_kept(lat, lat)


@pytest.mark.parametrize("rank", [0, 3, 8, 12])
def test_handle_noise_left_is_the_projection_rank_over_the_dimension(rank: int) -> None:
    """An orthogonal projection onto a random rank-r subspace of the 3k handle coordinates (style kept) leaves
    r / 3k of isotropic handle noise, in expectation."""
    editor, module = make_editor()
    lat = make_latent()
    n = 3 * K
    basis, _ = torch.linalg.qr(torch.randn(n, n, generator=torch.Generator().manual_seed(rank)))
    proj = torch.eye(n + S)
    proj[:n, :n] = basis[:, :rank] @ basis[:, :rank].T
    module.set_projection(proj, ref=latent_vector(lat))
    left = editor.handle_noise_left(lat, amplitude=0.03, seed=0, n_trials=600)
    assert left == pytest.approx(rank / n, abs=0.03)


def test_mirror_option_makes_a_one_sided_edit_symmetric() -> None:
    """With the identity projection nothing propagates by itself; `mirror=True` (symmetric editing) carries a
    one-sided move of handle 0 to its mirror partner, handle 1, and converges to both targets."""
    editor, _ = make_editor()
    lat = make_latent(symmetric=True)
    lat.handles[2:, 0] = 0.0  # the unpaired handles on the mirror plane x = 0
    target = lat.handles[0].numpy() - np.array([0.2, 0.0, 0.0])
    plain = editor.edit(lat, {0: target}, max_rounds=20, min_progress=0.0)
    assert torch.allclose(plain.latent.handles[1], lat.handles[1], atol=1e-4)
    sym = editor.edit(lat, {0: target}, max_rounds=20, min_progress=0.0, mirror=True)
    reflect = torch.tensor([-1.0, 1.0, 1.0])
    assert torch.allclose(sym.latent.handles[0], torch.tensor(target, dtype=torch.float32), atol=2e-3)
    assert torch.allclose(sym.latent.handles[1], sym.latent.handles[0] * reflect, atol=2e-3)
    with pytest.raises(ValueError, match="fit_steps"):
        editor.edit(lat, {0: target}, fit_steps=-1)


def test_mirror_symmetric_keeps_symmetric_handles_and_translations() -> None:
    from editing.projection import mirror_plane_of, mirror_symmetric

    reference = torch.tensor([[-0.8, 0.0, 0.0], [0.8, 0.1, 0.0], [0.05, 0.9, 0.2], [-0.02, -0.9, 0.1]])
    mirror = mirror_plane_of(reference)
    assert mirror.partner.tolist() == [1, 0, 2, 3]
    assert mirror.x == pytest.approx(0.0, abs=1e-9)  # the midpoints 0, 0, 0.05, -0.02: their median
    h = reference[None].clone()
    h[0, 1] = torch.tensor([0.8, 0.0, 0.0])
    h[0, 2:, 0] = 0.0
    assert torch.allclose(mirror_symmetric(h, mirror), h, atol=1e-6)  # symmetric: unchanged
    one_sided = h.clone()
    one_sided[0, 1, 0] += 0.2  # half of a one-sided move goes to the partner
    out = mirror_symmetric(one_sided, mirror)
    assert out[0, 1, 0].item() == pytest.approx(0.9, abs=1e-6) and out[0, 0, 0].item() == pytest.approx(-0.9, abs=1e-6)
    shifted = mirror_plane_of(reference + torch.tensor([0.3, 0.0, 0.0]))
    assert shifted.x == pytest.approx(0.3, abs=1e-6)  # the plane of a translated shape moves with it


@pytest.mark.parametrize("follow", [1.0, 0.5, 0.0])
def test_surface_follows_handle_measures_how_far_the_surface_moves(follow: float) -> None:
    lat = make_latent()
    editor = ShapeEditor(
        SphereUnionModule(lat.handles, radius=0.1, follow=follow), np.zeros((8, 3), dtype=np.float32), n_encode_points=8
    )
    assert editor.surface_follows_handle(lat, distance=0.15, samples=4096) == pytest.approx(follow, abs=0.01)


def test_surface_follows_handle_finds_a_surface_moved_beyond_the_box() -> None:
    """The outermost sphere's surface lies at x = 1.05, inside the box (1.1); moved 0.15 it lies outside."""
    lat = Latent(torch.tensor([[0.95, 0.0, 0.0], [-0.3, 0.0, 0.0], [0.0, 0.2, 0.0], [0.0, -0.2, 0.1]]), torch.zeros(S))
    editor = ShapeEditor(
        SphereUnionModule(lat.handles, radius=0.1, follow=1.0), np.zeros((8, 3), dtype=np.float32), n_encode_points=8
    )
    assert editor.surface_follows_handle(lat, distance=0.15, samples=4096) == pytest.approx(1.0, abs=0.01)


def test_surface_follows_handle_is_nan_without_a_surface_on_the_ray() -> None:
    lat = make_latent()
    editor = ShapeEditor(
        SphereUnionModule(lat.handles, radius=-0.5), np.zeros((8, 3), dtype=np.float32), n_encode_points=8
    )
    assert math.isnan(editor.surface_follows_handle(lat))


def _outer_pair_latent() -> Latent:
    """Handles 0 and 1 mirror each other about x = 0 and are the outermost in |x|."""
    h = torch.tensor([[-0.8, 0.1, 0.0], [0.8, 0.1, 0.0], [0.1, -0.4, 0.2], [-0.2, 0.3, -0.3]])
    return Latent(h, torch.tensor([0.3, -0.2, 0.5]))


def test_outward_edit_kept_and_mirror_ratio() -> None:
    editor, module = make_editor()
    lat = _outer_pair_latent()
    plain = editor.outward_edit(lat, offset=0.2)
    assert (plain.handle, plain.mirror) == (0, 1)
    assert plain.target == pytest.approx([-1.0, 0.1, 0.0])
    assert plain.kept == pytest.approx(1.0, abs=1e-3) and plain.mirror_ratio == pytest.approx(0.0, abs=1e-3)
    # Symmetrising projection: each round hands half of the move to the mirror (0.0375 per round) until
    # the fifth, clipped to the remaining 0.05, brings 0.025 < min_progress: 0.175 of 0.2 kept, the mirror alike.
    module.set_projection(mirror_projection(K, S, 0, 1))
    symmetric = editor.outward_edit(lat, offset=0.2)
    assert symmetric.result.rounds == 5
    assert symmetric.kept == pytest.approx(0.875, abs=1e-3)
    assert symmetric.mirror_ratio == pytest.approx(1.0, abs=1e-3)


def test_pinned_edit_reaches_the_target_when_reencoding_snaps_back() -> None:
    editor, module = make_editor()
    lat = make_latent()
    module.set_projection(torch.zeros(3 * K + S, 3 * K + S), ref=latent_vector(lat))
    target = lat.handles[1].numpy() + 0.2 * UNIT
    snapped = editor.edit(lat, {1: target})
    assert snapped.rounds == 1 and snapped.stopped_because == "min_progress"
    assert torch.allclose(snapped.latent.handles, lat.handles, atol=1e-4)
    pinned = editor.edit(lat, {1: target}, pin=True)
    assert pinned.stopped_because == "target_reached" and pinned.rounds == 3
    assert pinned.latent.handles[1].numpy() == pytest.approx(target, abs=1e-5)
    assert torch.allclose(pinned.latent.handles[[0, 2, 3]], lat.handles[[0, 2, 3]], atol=1e-4)


def test_segment_recovers_the_regions_each_handle_controls() -> None:
    editor, module = make_editor(features="regions")
    lat = make_latent()
    points = np.random.default_rng(2).uniform(-1.05, 1.05, (400, 3)).astype(np.float32)
    truth = np.clip(((points[:, 0] + 1.1) / 2.2 * K).astype(int), 0, K - 1)
    module.decode_calls = 0
    labels = editor.segment(lat, K, points=points, n_shifts=32, seed=0)
    assert module.decode_calls == 1 + K  # the base decode, then one batch of 32 shifted latents per handle
    assert labels.shape == (400,) and set(labels.tolist()) == set(range(K))
    score = score_segmentation(labels, truth, K)
    assert score["accuracy"] == 1.0 and score["mean_iou"] == 1.0
    feats = editor.segmentation_features(lat, points, n_shifts=32, seed=0)
    assert feats.shape == (400, K * 32)
    assert feats.sum(axis=1) == pytest.approx(np.ones(400), abs=1e-5)


def test_module_mode_restored_and_no_grad() -> None:
    editor, module = make_editor()
    lat = make_latent()
    module.train()
    editor.edit(lat, {0: lat.handles[0].numpy() + 0.1 * UNIT}, max_rounds=2)
    editor.noise_left(cloud_of(editor, lat))
    assert module.training is True
    assert module.modes_seen == {(False, False)}
    module.eval()
    editor.reencode(lat)
    assert module.training is False


def _target(value) -> dict:
    return {0: value}


@pytest.mark.parametrize(
    "moves,fragments",
    [
        ({4: (0.0, 0.0, 0.0)}, ["handle index 4", "0..3"]),
        ({-1: (0.0, 0.0, 0.0)}, ["handle index -1", "0..3"]),
        (_target((float("nan"), 0.0, 0.0)), ["nan", "NaN and infinite"]),
        (_target((0.0, float("inf"), 0.0)), ["inf", "NaN and infinite"]),
        (_target((1.2, 0.0, 0.0)), ["1.2", "[-1.1, 1.1]^3"]),
        (_target((0.0, 0.0, -1.5)), ["-1.5", "[-1.1, 1.1]^3"]),
        (_target((0.0, 0.0)), ["3 numbers"]),
        ({}, ["non-empty"]),
        ({"a": (0.0, 0.0, 0.0)}, ["'a'", "integer"]),
    ],
)
def test_bad_moves_raise_naming_value_and_allowed(moves: dict, fragments: list[str]) -> None:
    editor, _ = make_editor()
    with pytest.raises(ValueError) as info:
        editor.edit(make_latent(), moves)
    for fragment in fragments:
        assert fragment in str(info.value)


@pytest.mark.parametrize(
    "kwargs,fragment",
    [
        ({"step": 0.0}, "step"),
        ({"step": float("nan")}, "step"),
        ({"max_rounds": 0}, "max_rounds"),
        ({"min_progress": -0.1}, "min_progress"),
    ],
)
def test_bad_edit_parameters(kwargs: dict, fragment: str) -> None:
    editor, _ = make_editor()
    with pytest.raises(ValueError, match=fragment):
        editor.edit(make_latent(), {0: (0.0, 0.0, 0.0)}, **kwargs)


@pytest.mark.parametrize(
    "shape,fragment",
    [
        (np.zeros((10, 3)), "(N, 4)"),
        (np.full((10, 4), np.nan), "NaN"),
        (3, "no collection"),
        ("wing-7", "no collection"),
        (object(), "cannot use"),
    ],
)
def test_bad_shapes_without_collection(shape, fragment: str) -> None:
    editor, _ = make_editor()
    with pytest.raises(ValueError) as info:
        editor.encode(shape)
    assert fragment in str(info.value)


def test_score_segmentation_hungarian_and_bae_iou() -> None:
    rng = np.random.default_rng(0)
    truth = rng.integers(0, 4, 200)
    permuted = np.array([2, 0, 3, 1])[truth]
    score = score_segmentation(permuted, truth, 4)
    assert score["accuracy"] == 1.0 and score["mean_iou"] == 1.0 and score["per_part_iou"] == [1.0] * 4
    assert score["mapping"] == [1, 3, 0, 2]
    # Hand-computed: pred {0,0,1,1} vs truth {0,1,1,1}; part 2 is absent from both and scores 1.
    score = score_segmentation(np.array([0, 0, 1, 1, 1]), np.array([0, 1, 1, 1, -1]), 3)
    assert score["accuracy"] == pytest.approx(0.75)
    assert score["per_part_iou"] == pytest.approx([0.5, 2 / 3, 1.0])
    assert score["mean_iou"] == pytest.approx((0.5 + 2 / 3 + 1.0) / 3)
    with pytest.raises(ValueError, match="same shape"):
        score_segmentation(np.zeros(3, int), np.zeros(4, int), 2)
    with pytest.raises(ValueError, match="0..1"):
        score_segmentation(np.array([0, 2]), np.array([0, 1]), 2)
