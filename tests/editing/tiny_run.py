"""Builds one tiny run folder per test session (shared by tests/editing and tests/experiments).

The run holds what ShapeEditor.from_run reads: a tiny procedural airplane collection prepared with
small counts, `prepare/collection.json` and `autoencoder/autoencoder.ckpt` of a tiny-preset
StyleAutoencoderModule fitted for 5 steps by a real Lightning Trainer.
"""

from __future__ import annotations

from pathlib import Path

_CACHE: dict[str, Path] = {}


def build_tiny_run(base: Path) -> Path:
    import lightning as L
    import torch

    from datamodules.config import DataConfig
    from datamodules.prepare import prepare_collection
    from datamodules.shape_datamodule import ShapeDataModule
    from geometry.io import atomic_write_json
    from experiments.config import preset_config
    from lightning_modules.style_autoencoder_module import StyleAutoencoderModule

    cfg = DataConfig(
        source="procedural", family="airplanes", n_shapes=6, seed=0, cache_dir=str(base / "cache"),
        n_uniform=2048, n_near=1024, n_surface=256, workers=0,
        uniform_per_item=1024, near_per_item=512, surface_per_item=128,
    )
    collection = prepare_collection(cfg, progress=False)
    preset = preset_config("tiny")
    torch.manual_seed(0)
    module = StyleAutoencoderModule(network=preset["network"], losses=preset["losses"], optim=preset["autoencoder"]["optim"])
    datamodule = ShapeDataModule(
        str(collection.root), batch_size=3, uniform_per_item=1024, near_per_item=512, surface_per_item=128,
        val_fraction=0.0, test_fraction=0.0,
    )
    trainer = L.Trainer(
        max_steps=5, accelerator="cpu", devices=1, logger=False, enable_checkpointing=False,
        enable_progress_bar=False, enable_model_summary=False, limit_val_batches=0, default_root_dir=str(base),
    )
    trainer.fit(module, datamodule=datamodule)
    run = base / "run"
    (run / "autoencoder").mkdir(parents=True)
    trainer.save_checkpoint(str(run / "autoencoder" / "autoencoder.ckpt"))
    atomic_write_json(run / "prepare" / "collection.json", {"root": str(collection.root)})
    return run


def get_tiny_run(tmp_path_factory) -> Path:
    """The session's tiny run folder (built on first use)."""
    if "run" not in _CACHE:
        _CACHE["run"] = build_tiny_run(tmp_path_factory.mktemp("tiny_edit_run"))
    return _CACHE["run"]
