"""The stage functions the runner calls (each takes a RunContext and returns its metrics, a flat dict) and
the stage registry, STAGE_REGISTRY: one entry per stage naming its function, the config sections its result
depends on and the artifact it leaves. A new stage is a function here (or in its own module) and one entry;
a training stage builds its module and datamodule and hands them to `fit_stage` (`experiments/trainers.py`).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from omegaconf import OmegaConf

from callbacks.edit_projection import EditProjectionCheck
from callbacks.mesh_export import MeshExport
from callbacks.segmentation_metrics import SegmentationMetrics
from datamodules.handles_file import load_handles
from datamodules.prepare import prepare_collection
from datamodules.shape_datamodule import ShapeDataModule
from editing.api import resolve_device
from experiments.config import section
from experiments.evaluation import evaluate_run
from experiments.handles import canonical_handles
from experiments.protocols.handle_geometry import collection_extent_metrics
from experiments.run_context import RunContext
from experiments.trainers import fit_stage, seed_stage
from geometry.io import atomic_save_npz, atomic_write_json
from geometry.registration import refine_correspondences, snap_to_surface
from lightning_modules.canonicalizer_module import CanonicalizerModule
from lightning_modules.handle_encoder_module import HandleEncoderModule
from lightning_modules.style_autoencoder_module import StyleAutoencoderModule


# ----------------------------------------------------------------------------------------------- helpers
def _data_config(ctx: RunContext):
    return OmegaConf.to_object(ctx.cfg.data)


def make_datamodule(ctx: RunContext, stage: str, handles_path: Path | None = None, augment: dict | None = None):
    """The ShapeDataModule for one training stage (batch size from that stage's config; `augment`: the
    handle encoder's AugmentConfig fields).

    Cache files that fail their checksum are rebuilt first (same bytes, so earlier stages stay valid)."""
    corrupt = ctx.collection.find_corrupt()
    if corrupt:
        print(f"{stage}: {len(corrupt)} corrupt or missing cache files ({', '.join(corrupt[:3])}); rebuilding them")
        prepare_collection(_data_config(ctx), progress=False)
    return ShapeDataModule.from_config(
        _data_config(ctx),
        collection_root=str(ctx.collection.root),
        batch_size=int(ctx.cfg[stage].batch_size),
        handles_path=str(handles_path) if handles_path else None,
        augment=augment,
    )


# ------------------------------------------------------------------------------------------------ stages
def run_prepare(ctx: RunContext) -> dict:
    collection = prepare_collection(_data_config(ctx), progress=bool(ctx.cfg.trainer.enable_progress_bar))
    ctx.collection_root = Path(collection.root)
    atomic_write_json(
        ctx.stage_dir("prepare") / "collection.json",
        {
            "root": str(Path(collection.root).resolve()),
            "n_shapes": len(collection.shape_ids),
            "label_names": collection.label_names,
            "failures": [list(f) for f in collection.failures],
        },
    )
    for item, reason in collection.failures:
        print(f"skipped {item}: {reason}")
    if collection.ignored:
        print(f"prepare: {collection.ignored} (listed in {Path(collection.root) / 'failures.json'})")
    if not collection.shape_ids:
        raise ValueError(
            f"no shape could be prepared from {ctx.cfg.data.source} data; see {collection.root}/failures.json"
        )
    return {
        "n_shapes": len(collection.shape_ids),
        "n_failed": len(collection.failures),
        "n_prepared_now": collection.n_prepared_now,
    }


def run_canonicalizer(ctx: RunContext) -> dict:
    if ctx.cfg.handles_file:
        return {"skipped": "user-given handles"}

    seed_stage(ctx)
    module = CanonicalizerModule(network=section(ctx.cfg, "network"), optim=section(ctx.cfg, "canonicalizer.optim"))
    return fit_stage(ctx, "canonicalizer", module, make_datamodule(ctx, "canonicalizer"))


def stage_device(ctx: RunContext) -> torch.device:
    """Where a stage's own tensor work runs outside a Trainer (the handles' decoding and refinement, the
    evaluation): the device of `trainer.accelerator` ("auto": CUDA when available)."""
    return resolve_device(ctx.cfg.trainer.accelerator)


@torch.no_grad()
def decode_canonical_clouds(module, collection, n_points: int, batch_size: int = 64) -> np.ndarray:
    """Canonicalizer outputs for every shape of the collection, on the module's device: (n_shapes, P, 3)."""
    module.eval()
    device = next(module.parameters()).device
    outputs = []
    ids = list(collection.shape_ids)
    for start in range(0, len(ids), batch_size):
        clouds = [collection.load(i)["surface_points"][:n_points] for i in ids[start : start + batch_size]]
        x = torch.from_numpy(np.stack(clouds)).float().to(device)
        outputs.append(module(x).float().cpu().numpy())
    return np.concatenate(outputs)


def run_handles(ctx: RunContext) -> dict:
    collection = ctx.collection
    k = int(ctx.cfg.network.n_handles)
    out = ctx.stage_dir("handles") / "handles.npz"
    if ctx.cfg.handles_file:
        handles = load_handles(Path(ctx.cfg.handles_file), list(collection.shape_ids), k)
        indices, mean_shape = np.arange(k), handles.mean(axis=0)
    else:
        device = stage_device(ctx)
        module = CanonicalizerModule.load_from_checkpoint(
            ctx.stage_dir("canonicalizer") / "canonicalizer.ckpt", map_location=device
        )
        decoded = decode_canonical_clouds(module, collection, int(ctx.cfg.data.surface_per_item))
        tolerance = ctx.cfg.handles.mirror_tolerance
        indices, handles, mean_shape = canonical_handles(
            decoded, k, mirror_tolerance=float(tolerance) if tolerance else None
        )
        if ctx.cfg.handles.placement == "surface":
            hc = ctx.cfg.handles
            surfaces = np.stack([collection.load(i)["surface_points"] for i in collection.shape_ids])
            refined = refine_correspondences(
                decoded,
                surfaces[:, : int(hc.refine_surface_points)],
                steps=int(hc.refine_steps),
                smoothness=float(hc.refine_smoothness),
                device=device,
            )
            handles = snap_to_surface(refined[:, indices], surfaces)
    atomic_save_npz(
        out,
        handles=handles.astype(np.float32),
        indices=np.asarray(indices),
        mean_shape=mean_shape.astype(np.float32),
        shape_ids=np.asarray(collection.shape_ids),
    )
    spacing = np.linalg.norm(mean_shape[indices][:, None] - mean_shape[indices][None], axis=-1)
    spacing = spacing[~np.eye(k, dtype=bool)].min() if k > 1 else 0.0
    metrics = {"n_shapes": int(handles.shape[0]), "k": k, "min_handle_spacing": float(spacing)}
    if len(handles) >= 3:
        metrics.update(collection_extent_metrics("canonical_extent", handles, collection, list(collection.shape_ids)))
    return metrics


def mean_canonical_handles(ctx: RunContext) -> torch.Tensor:
    """The collection's mean canonical handles `(k, 3)` (handles stage): the reference frame of the decoder's
    warp and of the handle prior."""
    with np.load(ctx.stage_dir("handles") / "handles.npz") as z:
        return torch.from_numpy(z["handles"].mean(axis=0))


def run_handle_encoder(ctx: RunContext) -> dict:
    seed_stage(ctx)
    module = HandleEncoderModule(network=section(ctx.cfg, "network"), optim=section(ctx.cfg, "handle_encoder.optim"))
    dm = make_datamodule(
        ctx,
        "handle_encoder",
        handles_path=ctx.stage_dir("handles") / "handles.npz",
        augment=section(ctx.cfg, "handle_encoder.augment"),
    )
    return fit_stage(ctx, "handle_encoder", module, dm)


def autoencoder_callbacks(ctx: RunContext) -> list:
    c = ctx.cfg.callbacks
    collection = ctx.collection
    out = ctx.stage_dir("autoencoder")
    cbs = [
        MeshExport(
            out_dir=str(out / "meshes"),
            collection_root=str(collection.root),
            every_n_epochs=int(c.mesh_every_n_epochs),
            resolution=int(c.mesh_resolution),
            level=float(c.mesh_level),
            n_shapes=int(c.n_mesh_shapes),
            max_faces=int(c.mesh_max_faces),
        ),
        EditProjectionCheck(
            collection_root=str(collection.root),
            every_n_epochs=int(c.projection_every_n_epochs),
            n_shapes=int(c.n_projection_shapes),
        ),
    ]
    if collection.label_names:
        cbs.append(
            SegmentationMetrics(
                collection_root=str(collection.root),
                every_n_epochs=int(c.segmentation_every_n_epochs),
                n_shapes=int(c.n_segmentation_shapes),
                n_shifts=int(c.segmentation_shifts),
                n_points=int(c.segmentation_points),
            )
        )
    return cbs


def run_autoencoder(ctx: RunContext) -> dict:
    seed_stage(ctx)
    module = StyleAutoencoderModule(
        network=section(ctx.cfg, "network"),
        losses=section(ctx.cfg, "losses"),
        optim=section(ctx.cfg, "autoencoder.optim"),
        handle_encoder_checkpoint=str(ctx.stage_dir("handle_encoder") / "handle_encoder.ckpt"),
    )
    references = module.handle_references()  # the warp's reference frame, the frame the prior reads handle sets in
    if references:
        mean = mean_canonical_handles(ctx)
        for buffer in references:
            buffer.copy_(mean)
    return fit_stage(ctx, "autoencoder", module, make_datamodule(ctx, "autoencoder"), autoencoder_callbacks(ctx))


def run_evaluate(ctx: RunContext) -> dict[str, Any]:
    return evaluate_run(ctx.run_dir, ctx.cfg)


# ------------------------------------------------------------------------------------------------ registry
@dataclass(frozen=True)
class Stage:
    """One stage of the pipeline.

    name: its folder in the run folder; run: the function the runner calls; sections: the config keys its
    result depends on beside those of the stages before it (each `network.<section>` keys the stage whose network
    it configures, lightning_modules/network_config.py); artifact: the file it leaves in its folder for
    the next stages (a finished stage without it runs again); main_metric: the metric the run summary
    shows; trains: a Lightning fit that every DDP rank joins and that resumes from its last checkpoint.
    """

    name: str
    run: Callable[[RunContext], dict]
    sections: tuple[str, ...]
    artifact: str
    main_metric: str
    trains: bool = False


# Trainer flags (devices, strategy, ...), logging and callback settings change how a stage runs, not what it
# produces, so they key no stage.
STAGE_REGISTRY: tuple[Stage, ...] = (
    Stage("prepare", run_prepare, ("data",), "collection.json", "n_shapes"),
    Stage(
        "canonicalizer",
        run_canonicalizer,
        ("seed", "network.negative_slope", "network.canonicalizer", "canonicalizer"),
        "canonicalizer.ckpt",
        "val/chamfer",
        trains=True,
    ),
    Stage(
        "handles", run_handles, ("handles_file", "network.n_handles", "handles"), "handles.npz", "min_handle_spacing"
    ),
    Stage(
        "handle_encoder",
        run_handle_encoder,
        ("network.handle_encoder", "handle_encoder"),
        "handle_encoder.ckpt",
        "val/handle_l2",
        trains=True,
    ),
    Stage(
        "autoencoder",
        run_autoencoder,
        ("network.style_encoder", "network.decoder", "network.prior", "losses", "autoencoder"),
        "autoencoder.ckpt",
        "val/loss_rec",
        trains=True,
    ),
    Stage("evaluate", run_evaluate, ("evaluation",), "metrics.json", "recon_chamfer_x100"),
)
