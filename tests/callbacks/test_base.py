"""The editor callbacks as dataclasses of PeriodicEditorCallback: keyword options, each one's schedule
defaults, plain numbers."""

from __future__ import annotations

import numpy as np
import pytest

from callbacks.edit_projection import EditProjectionCheck
from callbacks.mesh_export import MeshExport
from callbacks.segmentation_metrics import SegmentationMetrics
from editing.measures import EditProbe


def test_each_callback_keeps_its_own_schedule_defaults(tmp_path) -> None:
    root = str(tmp_path)
    check = EditProjectionCheck(collection_root=root)
    seg = SegmentationMetrics(collection_root=root)
    export = MeshExport(out_dir=root, collection_root=root)
    assert (check.every_n_epochs, check.n_shapes, check.probe, check.seed) == (50, 4, EditProbe(), 0)
    assert (seg.every_n_epochs, seg.n_shapes, seg.n_shifts, seg.n_points, seg.seed) == (0, 3, 128, 1024, 0)
    assert (export.every_n_epochs, export.n_shapes, export.resolution, export.level) == (50, 3, 96, 0.0)
    assert check.out_dir is None and seg.last_metrics == {} and export.max_faces == 20000


def test_numeric_options_become_plain_numbers(tmp_path) -> None:
    seg = SegmentationMetrics(collection_root=str(tmp_path), every_n_epochs=np.int64(2), n_shifts=np.int32(8))
    export = MeshExport(out_dir=str(tmp_path), collection_root=str(tmp_path), level=np.float32(0.5), resolution=16.0)
    assert (
        type(seg.every_n_epochs) is int and type(seg.n_shifts) is int and (seg.every_n_epochs, seg.n_shifts) == (2, 8)
    )
    assert type(export.level) is float and type(export.resolution) is int and export.resolution == 16


def test_options_are_keywords_and_mesh_export_needs_its_folder(tmp_path) -> None:
    with pytest.raises(TypeError, match="out_dir"):
        MeshExport(collection_root=str(tmp_path))
    with pytest.raises(TypeError):
        SegmentationMetrics(str(tmp_path))  # keyword-only, as every caller gives them
