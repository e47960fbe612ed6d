"""The measures' shared settings and draws: EditProbe's plain numbers, labelled_points' seeded draw."""

from __future__ import annotations

import numpy as np

from editing.measures import EditProbe, labelled_points, labelled_subset


def test_edit_probe_holds_plain_numbers_of_the_declared_kinds() -> None:
    probe = EditProbe(shift=np.float32(0.25), trials=np.int64(2), edit_offset=1)
    assert (probe.shift, probe.trials, probe.edit_offset) == (0.25, 2, 1.0)
    assert type(probe.shift) is float and type(probe.trials) is int and type(probe.edit_offset) is float
    assert EditProbe() == EditProbe(shift=0.1, noise=0.03, trials=4, toward_fraction=0.3)


def test_labelled_points_are_the_labelled_subset_of_the_surface_points() -> None:
    labels = np.array([0, -1, 1, 2, -1, 1, 0, 2])
    data = {"surface_points": np.arange(24, dtype=np.float64).reshape(8, 3)}
    points, truth = labelled_points(data, labels, 4, np.random.default_rng(3))
    pick = labelled_subset(labels, 4, np.random.default_rng(3))
    assert points.dtype == np.float32 and points.shape == (4, 3)
    np.testing.assert_array_equal(points, data["surface_points"][pick])
    np.testing.assert_array_equal(truth, labels[pick])
    assert (truth >= 0).all()
    every, every_truth = labelled_points(data, labels, 0, np.random.default_rng(0))
    assert len(every) == 6 and (every_truth >= 0).all()
