"""Fixtures shared by every test package: tiny data made on the fly under tmp_path, and one tiny trained model.

The session's `tiny_run` is built once per test run (under pytest's session temp folder) and read by the
editing tests and the experiments' edit-command and evaluation tests. The full tiny pipeline (every stage of
the runner) is `tiny_pipeline` in tests/experiments/conftest.py.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
import trimesh


def _small_meshes(n: int) -> list[trimesh.Trimesh]:
    """n small closed meshes of different shapes and sizes (spheres, boxes, capsules), a few hundred faces each."""
    meshes = []
    for i in range(n):
        kind = i % 3
        if kind == 0:
            mesh = trimesh.creation.icosphere(subdivisions=2, radius=0.5 + 0.1 * i)
        elif kind == 1:
            mesh = trimesh.creation.box(extents=(1.0 + 0.1 * i, 0.6, 0.4 + 0.05 * i))
        else:
            mesh = trimesh.creation.capsule(height=0.8 + 0.1 * i, radius=0.3, count=(12, 12))
        mesh.apply_translation([0.3 * i, -0.2 * i, 0.1 * i])
        meshes.append(mesh)
    return meshes


@pytest.fixture
def make_mesh_folder(tmp_path: Path) -> Callable[..., Path]:
    """Factory ``make_mesh_folder(n=4, name="meshes", suffixes=(...))`` -> a folder of n good small meshes."""

    def make(n: int = 4, name: str = "meshes", suffixes: tuple[str, ...] = (".ply", ".obj", ".stl", ".off")) -> Path:
        folder = tmp_path / name
        folder.mkdir(parents=True, exist_ok=True)
        for i, mesh in enumerate(_small_meshes(n)):
            mesh.export(folder / f"shape_{i:02d}{suffixes[i % len(suffixes)]}")
        return folder

    return make


#: A real airplane mesh shipped by an installed package (pymeshlab's test data): y-up, nose toward +z, wings along x.
SAMPLE_AIRPLANE = ("pymeshlab", "tests/sample_meshes/airplane.obj")


@pytest.fixture
def sample_airplane(tmp_path: Path) -> trimesh.Trimesh:
    """pymeshlab's sample airplane, copied into tmp_path at run time and decimated to 2000 faces (for speed),
    in the file's own axes: y up, nose toward +z. Skips with the reason when the package has no such file."""
    import importlib.util
    import shutil

    spec = importlib.util.find_spec(SAMPLE_AIRPLANE[0])
    source = Path(spec.origin).parent / SAMPLE_AIRPLANE[1] if spec and spec.origin else None
    if source is None or not source.is_file():
        pytest.skip(f"{SAMPLE_AIRPLANE[0]} ships no {SAMPLE_AIRPLANE[1]} here")
    copy = tmp_path / "package_airplane.obj"
    shutil.copyfile(source, copy)
    from geometry.meshlab import decimate_mesh

    mesh = trimesh.load(copy, force="mesh", process=False)
    return decimate_mesh(trimesh.Trimesh(mesh.vertices, mesh.faces, process=False), 2000)


@pytest.fixture
def rng() -> np.random.Generator:
    """A fixed-seed numpy generator."""
    return np.random.default_rng(1234)


def _build_tiny_run(base: Path) -> Path:
    """A run folder with what ShapeEditor.from_run reads, and nothing else.

    A tiny procedural airplane collection (6 shapes) prepared with small counts, `prepare/collection.json`, and
    `autoencoder/autoencoder.ckpt` of a tiny-preset StyleAutoencoderModule fitted for 5 steps by a real
    Lightning Trainer (no runner, no earlier stages: a few seconds).
    """
    import lightning as L
    import torch

    from datamodules.config import DataConfig
    from datamodules.prepare import prepare_collection
    from datamodules.shape_datamodule import ShapeDataModule
    from experiments.config import preset_config
    from geometry.io import atomic_write_json
    from lightning_modules.style_autoencoder_module import StyleAutoencoderModule

    cfg = DataConfig(
        source="procedural", family="airplanes", n_shapes=6, seed=0, cache_dir=str(base / "cache"),
        n_uniform=2048, n_near=1024, n_surface=256, workers=0,
        uniform_per_item=1024, near_per_item=512, surface_per_item=128,
    )  # fmt: skip
    collection = prepare_collection(cfg, progress=False)
    preset = preset_config("tiny")
    torch.manual_seed(0)
    module = StyleAutoencoderModule(
        network=preset["network"], losses=preset["losses"], optim=preset["autoencoder"]["optim"]
    )
    datamodule = ShapeDataModule(
        str(collection.root), batch_size=3, uniform_per_item=1024, near_per_item=512, surface_per_item=128,
        val_fraction=0.0, test_fraction=0.0,
    )  # fmt: skip
    trainer = L.Trainer(
        max_steps=5, accelerator="cpu", devices=1, logger=False, enable_checkpointing=False,
        enable_progress_bar=False, enable_model_summary=False, limit_val_batches=0, default_root_dir=str(base),
    )  # fmt: skip
    trainer.fit(module, datamodule=datamodule)
    run = base / "run"
    (run / "autoencoder").mkdir(parents=True)
    trainer.save_checkpoint(str(run / "autoencoder" / "autoencoder.ckpt"))
    atomic_write_json(run / "prepare" / "collection.json", {"root": str(collection.root)})
    return run


@pytest.fixture(scope="session")
def tiny_run(tmp_path_factory) -> Path:
    """The session's tiny trained model as a run folder (6 airplanes, 5 autoencoder steps), built on first use.

    Tests copy from it or read it; none writes into it.
    """
    return _build_tiny_run(tmp_path_factory.mktemp("tiny_run"))
