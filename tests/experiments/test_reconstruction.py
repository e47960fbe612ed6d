"""Held-out reconstruction on an editor that decodes the exact surfaces: the floor, an empty mesh, a shifted one."""

import math
from pathlib import Path

import numpy as np
import pytest
import trimesh


class _TruthOrEmptyEditor:
    """Stands in for a trained editor: decodes every shape to its exact surface (marching cubes of the true
    SDF at 64^3), moved by `shift` along x, except the shapes in `empty`, whose reconstruction has no
    surface at all."""

    def __init__(self, geometry, empty: set[str], shift: float = 0.0) -> None:
        self.geometry, self.empty, self.shift = geometry, empty, shift

    def encode(self, shape_id):
        return shape_id

    def refine(self, shape_id, steps: int, lr: float, points: int, latent=None):
        """A refined latent: the exact surface, empty or not before."""
        return ("refined", shape_id)

    def decode_mesh(self, shape_id, resolution: int = 64, level: float = 0.0):
        if isinstance(shape_id, tuple):
            shape_id = shape_id[1]
        elif shape_id in self.empty:
            return trimesh.Trimesh(np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int64))
        from geometry.marching_cubes import extract_mesh

        sdf = self.geometry(shape_id).signed_distance
        mesh = extract_mesh(lambda p: np.asarray(sdf(p), dtype=np.float32), resolution=64)
        mesh.apply_translation([self.shift, 0.0, 0.0])
        return mesh

    def sdf_function(self, shape_id):
        return self.geometry(shape_id[1] if isinstance(shape_id, tuple) else shape_id).signed_distance


def test_reconstruction_reports_hausdorff_and_an_empty_mesh_as_results(tiny_run):
    import json

    from datamodules.prepare import open_collection
    from experiments.config import load_config
    from experiments.reconstruction import geometry_loader, reconstruction_metrics
    from experiments.summary import format_summary

    collection = open_collection(json.loads((tiny_run / "prepare" / "collection.json").read_text())["root"])
    root = Path(__file__).resolve().parents[2]
    cfg = load_config(
        root / "experiments" / "airplanes.yaml", ["preset=tiny", "data.n_shapes=6", "evaluation.surface_points=4000"]
    )
    ids = list(collection.shape_ids)
    geometry = geometry_loader(cfg)
    metrics = reconstruction_metrics(_TruthOrEmptyEditor(geometry, {ids[1]}), collection, cfg, ids[:2], ids[2:])
    good, empty = metrics["per_shape"]
    assert not good["empty"] and empty["empty"]
    # The exact surface scores at the floor of 4000-point samples (two samplings of the truth).
    assert good["recon"] < good["floor"] + 0.5 and good["hausdorff"] < good["floor_hausdorff"] + 1.5
    assert good["hausdorff"] > good["recon"] / 2  # the largest gap is never below the mean gap
    assert math.isinf(empty["hausdorff"]) and math.isnan(empty["recon"])
    assert metrics["recon_empty_meshes"] == 1
    assert metrics["recon_hausdorff_x100"] == good["hausdorff"] and metrics["recon_chamfer_x100"] == good["recon"]
    text = format_summary(metrics, Path("run"))
    assert f"Hausdorff {good['hausdorff']:.3f}" in text and f"Chamfer {good['recon']:.3f}" in text
    assert "1 empty reconstruction(s)" in text and "refined latents" not in text
    # Refined latents are scored beside the encoder's: here they decode every shape, the empty one too.
    cfg.evaluation.refine_steps = 3
    refined = reconstruction_metrics(_TruthOrEmptyEditor(geometry, {ids[1]}), collection, cfg, ids[:2], ids[2:])
    rows = refined["per_shape"]
    assert rows[1]["empty"] and not rows[1]["empty_refined"] and refined["recon_refined_empty_meshes"] == 0
    assert refined["recon_refined_chamfer_x100"] == pytest.approx(
        (rows[0]["recon_refined"] + rows[1]["recon_refined"]) / 2
    )
    assert rows[1]["recon_refined"] < rows[1]["floor"] + 0.5 and refined["recon_empty_meshes"] == 1
    assert "refined latents (3 fit steps" in format_summary(refined, Path("run"))
    # A reconstruction 0.2 off to the side: Chamfer normalises each cloud on its own and does not see
    # it; the Hausdorff distance, measured in the truth's frame, does (0.2 / radius, radius ~1.1).
    shifted = reconstruction_metrics(_TruthOrEmptyEditor(geometry, set(), shift=0.2), collection, cfg, ids[:1], ids[2:])
    row = shifted["per_shape"][0]
    assert row["recon"] < good["floor"] + 0.5 and row["hausdorff"] > good["hausdorff"] + 10
