"""MeshExport's wandb copies: decimated to the face budget, logged by an offline wandb run; PLYs keep every face."""

from __future__ import annotations

import types

import numpy as np
import pytest
import trimesh

from callbacks.mesh_export import MeshExport
from geometry.meshlab import hausdorff_distance


def test_wandb_copy_is_decimated_to_the_budget(tmp_path):
    sphere = trimesh.creation.icosphere(subdivisions=5)  # 20480 faces
    export = MeshExport(out_dir=str(tmp_path), collection_root=str(tmp_path), max_faces=1500)
    small = export.wandb_mesh(sphere)
    assert len(small.faces) <= 1500
    assert hausdorff_distance(small, sphere, n_samples=10000).distance < 0.05
    assert MeshExport(out_dir=str(tmp_path), collection_root=str(tmp_path), max_faces=0).wandb_mesh(sphere) is sphere
    with pytest.raises(ValueError, match="max_faces"):
        MeshExport(out_dir=str(tmp_path), collection_root=str(tmp_path), max_faces=-1)


def test_logged_glb_has_at_most_the_budget(tmp_path, monkeypatch):
    from lightning.pytorch.loggers import WandbLogger

    monkeypatch.setenv("WANDB_MODE", "offline")
    monkeypatch.setenv("WANDB_SILENT", "true")
    logger = WandbLogger(project="test", save_dir=str(tmp_path), mode="offline")
    trainer = types.SimpleNamespace(loggers=[logger], global_step=3)
    export = MeshExport(out_dir=str(tmp_path / "meshes"), collection_root=str(tmp_path), max_faces=800)
    sphere = trimesh.creation.icosphere(subdivisions=4)
    try:
        export._log_media(trainer, {"shape_0": (sphere, np.zeros((8, 8, 3), np.uint8))})
    finally:
        logger.experiment.finish()
    glb = trimesh.load(tmp_path / "meshes" / "_wandb" / "shape_0.glb", force="mesh")
    assert 0 < len(glb.faces) <= 800
    assert len(sphere.faces) == 5120  # the exported mesh itself is untouched
    assert list((tmp_path / "wandb").glob("offline-run-*/files/media/object3D/*"))
