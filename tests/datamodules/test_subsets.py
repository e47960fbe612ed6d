"""The fixed encode subset: farthest-point spread and its reading of a translation, kept with the collection."""

from __future__ import annotations

import numpy as np
import pytest

from datamodules.subsets import SUBSETS_DIR, fixed_uniform_subset
from geometry.sampling import uniform_positions


def test_farthest_encode_subset_spreads_evenly_and_reads_a_translation():
    positions = uniform_positions(8192, seed=3)
    far = fixed_uniform_subset(positions, 512, seed=0, method="farthest")
    rand = fixed_uniform_subset(positions, 512, seed=0, method="random")
    for idx in (far, rand):
        assert idx.shape == (512,) and np.all(np.diff(idx) > 0) and idx.dtype == np.int64
    assert np.array_equal(far, fixed_uniform_subset(positions, 512, seed=0, method="farthest"))
    assert np.array_equal(fixed_uniform_subset(positions, 9999, method="farthest"), np.arange(8192))

    def gaps(idx):  # (nearest-neighbour distance within the subset, the largest distance of any position to it)
        sub = positions[idx]
        d = np.linalg.norm(sub[:, None] - sub[None], axis=-1) + 1e9 * np.eye(len(sub))
        return d.min(), np.linalg.norm(positions[:, None] - sub[None], axis=-1).min(1).max()

    (far_min, far_cover), (rand_min, rand_cover) = gaps(far), gaps(rand)
    assert far_min > 2 * rand_min and far_cover < 0.8 * rand_cover

    # The exp(-|d| / 0.1)-weighted mean position of a sphere of radius 0.4 (an exact SDF) shifted by 0.03
    # and 0.06 along each axis from two centres: the evenly spread subset reads the shifts within 12%
    # (6% on average), where the random one of the same size errs by twice as much on average.
    dense = uniform_positions(16384, seed=3)

    def response_errors(idx):
        sub = dense[idx]

        def centre(c):
            w = np.exp(-np.abs(np.linalg.norm(sub - c, axis=1) - 0.4) / 0.1)
            return (w[:, None] * sub).sum(0) / w.sum()

        return np.array(
            [
                abs((centre(c + s * e) - centre(c)) @ e / s - 1)
                for c in (np.zeros(3), np.array([0.1, -0.2, 0.05]))
                for s in (0.03, 0.06)
                for e in np.eye(3)
            ]
        )

    far_err = response_errors(fixed_uniform_subset(dense, 2048, method="farthest"))
    rand_err = response_errors(fixed_uniform_subset(dense, 2048, method="random"))
    assert far_err.max() < 0.12 and far_err.mean() < 0.06 and rand_err.mean() > 2 * far_err.mean()
    with pytest.raises(ValueError, match="'grid'"):
        fixed_uniform_subset(positions, 8, method="grid")


def test_the_farthest_subset_is_kept_with_the_collection_and_resampled_when_damaged(tmp_path, monkeypatch, capsys):
    import datamodules.subsets as subsets

    positions = uniform_positions(4096, seed=5)
    sampled = fixed_uniform_subset(positions, 256, seed=1, method="farthest")
    monkeypatch.setattr(subsets, "_SUBSETS", {})  # a new process
    assert np.array_equal(fixed_uniform_subset(positions, 256, 1, "farthest", tmp_path), sampled)
    (kept,) = (tmp_path / SUBSETS_DIR).glob("farthest-256-1-*.npz")
    np.savez(kept, indices=np.arange(0, 512, 2, dtype=np.int64))  # another valid subset: read back as it is
    monkeypatch.setattr(subsets, "_SUBSETS", {})
    assert np.array_equal(fixed_uniform_subset(positions, 256, 1, "farthest", tmp_path), np.arange(0, 512, 2))
    for damage in (b"not an npz", None):
        if damage is None:
            np.savez(kept, indices=np.arange(255, dtype=np.int64))  # the wrong size
        else:
            kept.write_bytes(damage)
        monkeypatch.setattr(subsets, "_SUBSETS", {})
        assert np.array_equal(fixed_uniform_subset(positions, 256, 1, "farthest", tmp_path), sampled)
        with np.load(kept) as stored:
            assert np.array_equal(stored["indices"], sampled)  # written again
    blocked = tmp_path / "file"
    blocked.write_text("a file where the folder would go")
    monkeypatch.setattr(subsets, "_SUBSETS", {})
    assert np.array_equal(fixed_uniform_subset(positions, 256, 1, "farthest", blocked), sampled)
    assert "could not keep the encode subset" in capsys.readouterr().out
