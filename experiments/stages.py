"""The stage functions the runner calls (each takes a RunContext and returns its metrics, a flat dict) and
the stage registry, STAGE_REGISTRY: one entry per stage naming its function, the config sections its result
depends on and the artifact it leaves. A new stage is a function here (or in its own module) and one entry.
"""

from __future__ import annotations

import csv
import datetime
import io
import os
import re
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from omegaconf import OmegaConf

from callbacks.batch_norm_refresh import BatchNormRefresh
from callbacks.edit_projection import EditProjectionCheck
from callbacks.epoch_seed import EpochSeed
from callbacks.mesh_export import MeshExport
from callbacks.nan_guard import NanGuard
from callbacks.segmentation_metrics import SegmentationMetrics
from callbacks.time_milestones import TimeMilestones
from callbacks.weight_average import WeightAverage
from datamodules.handles_file import load_handles
from datamodules.prepare import prepare_collection
from datamodules.shape_datamodule import ShapeDataModule
from editing.api import resolve_device
from experiments.config import section
from experiments.evaluation import evaluate_run
from experiments.handles import canonical_handles
from experiments.protocols.handle_geometry import collection_extent_metrics
from experiments.run_context import RunContext, is_rank_zero
from experiments.stage_times import StageProfiler, describe, stage_times
from geometry.io import atomic_save_npz, atomic_write_bytes, atomic_write_json
from geometry.registration import refine_correspondences, snap_to_surface
from lightning_modules.canonicalizer_module import CanonicalizerModule
from lightning_modules.handle_encoder_module import HandleEncoderModule
from lightning_modules.style_autoencoder_module import StyleAutoencoderModule
from lightning_modules.training import has_native_bf16, resolve_precision

LAST_CKPT = "last.ckpt"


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


def make_loggers(ctx: RunContext, stage: str) -> list:
    """A CSV log under the stage folder (for reports) and, unless disabled, one wandb run per stage,
    grouped by experiment and tagged with collection, preset, ablation and stage."""
    from lightning.pytorch.loggers import CSVLogger

    cfg = ctx.cfg
    loggers: list = [CSVLogger(save_dir=str(ctx.stage_dir(stage)), name="csv", version="")]
    if cfg.logger.mode == "disabled":
        return loggers
    from lightning.pytorch.loggers import WandbLogger

    collection = cfg.data.family if cfg.data.source == "procedural" else Path(str(cfg.data.root)).name
    tags = [
        f"collection:{collection}",
        f"preset:{cfg.preset}",
        f"ablation:{cfg.ablation}",
        f"stage:{stage}",
        *list(cfg.logger.tags),
    ]
    os.environ.setdefault("WANDB_SILENT", "true")
    loggers.insert(
        0,
        WandbLogger(
            project=cfg.logger.project,
            entity=cfg.logger.entity,
            name=f"{cfg.name}-{stage}",
            group=cfg.logger.group or cfg.name,
            job_type=stage,
            tags=tags,
            save_dir=str(ctx.run_dir),
            mode=cfg.logger.mode,
            id=f"{cfg.name}-{stage}-{ctx.keys[stage]}".replace("/", "-")[:120],
            resume="allow",
            config={**OmegaConf.to_container(cfg, resolve=True), "stage": stage, "collection": collection},
        ),
    )
    return loggers


def log_model_enabled(cfg) -> bool:
    """Whether stage checkpoints go to wandb as artifacts: `logger.log_model`, by default only online."""
    if cfg.logger.mode == "disabled":
        return False
    value = OmegaConf.select(cfg, "logger.log_model", default=None)
    return cfg.logger.mode == "online" if value is None else bool(value)


def artifact_name(cfg, stage: str) -> str:
    """The wandb artifact name of a stage's checkpoint: `<run name>-<stage>` in the characters wandb allows."""
    return re.sub(r"[^A-Za-z0-9_.-]", "-", f"{cfg.name}-{stage}")


def log_stage_artifact(ctx: RunContext, stage: str, loggers: list, checkpoint: Path, metrics: dict) -> str | None:
    """Log a finished stage's checkpoint and the run's config.yaml as a wandb "model" artifact of the stage's
    run (aliases "latest" and "key-<config hash>"), so the run can be resumed or evaluated elsewhere
    (`wandb artifact get <entity>/<project>/<name>:latest`). Returns "<name>:key-<hash>", or None when
    `logger.log_model` is off or no wandb logger runs."""
    from lightning.pytorch.loggers import WandbLogger

    wandb_loggers = [lg for lg in loggers if isinstance(lg, WandbLogger)]
    if not wandb_loggers or not log_model_enabled(ctx.cfg) or not checkpoint.is_file():
        return None
    import wandb

    name, key = artifact_name(ctx.cfg, stage), ctx.keys[stage]
    artifact = wandb.Artifact(
        name,
        type="model",
        description=f"{stage} checkpoint of run {ctx.cfg.name}",
        metadata={
            "stage": stage,
            "run": str(ctx.cfg.name),
            "config_key": key,
            "metrics": {k: v for k, v in metrics.items() if isinstance(v, (int, float))},
        },
    )
    artifact.add_file(str(checkpoint), name=checkpoint.name)
    config = ctx.run_dir / "config.yaml"
    if config.is_file():
        artifact.add_file(str(config), name="config.yaml")
    wandb_loggers[0].experiment.log_artifact(artifact, aliases=["latest", f"key-{key}"])
    return f"{name}:key-{key}"


def finish_loggers(loggers: list) -> None:
    from lightning.pytorch.loggers import WandbLogger

    for logger in loggers:
        if isinstance(logger, WandbLogger) and is_rank_zero():
            try:
                logger.experiment.finish()
            except Exception:  # a logger that never started has nothing to finish
                pass


def make_trainer(ctx: RunContext, stage: str, loggers: list, extra_callbacks: list | None = None):
    """A Lightning Trainer for one stage: the config's Trainer flags, checkpoints under the stage folder."""
    import lightning as L
    from lightning.pytorch.callbacks import LearningRateMonitor, ModelCheckpoint, RichProgressBar

    cfg, tcfg, scfg = ctx.cfg, ctx.cfg.trainer, ctx.cfg[stage]
    if tcfg.num_threads and tcfg.accelerator == "cpu":
        torch.set_num_threads(int(tcfg.num_threads))
    stage_dir = ctx.stage_dir(stage)
    callbacks: list = []
    if scfg.ema_decay is not None:
        # First: see WeightAverage for why its place in the list matters.
        callbacks.append(WeightAverage(decay=float(scfg.ema_decay), start_step=int(scfg.ema_start_step)))
    if scfg.refresh_batch_norm:
        # Right after the weight average: it refreshes what the average swapped in.
        callbacks.append(BatchNormRefresh())
    if scfg.milestones_time_fraction is not None:
        callbacks.append(TimeMilestones(float(scfg.milestones_time_fraction), float(scfg.max_minutes)))
    callbacks += [
        ModelCheckpoint(
            dirpath=str(stage_dir / "checkpoints"),
            filename="epoch{epoch:04d}",
            auto_insert_metric_name=False,
            save_last=True,
            save_top_k=1,
            every_n_epochs=1,
        ),
        NanGuard(stage=stage),
        EpochSeed(int(cfg.seed)),  # epoch randomness = f(seed, epoch): a resumed stage repeats a straight one
    ]
    if tcfg.enable_progress_bar:
        callbacks.append(RichProgressBar(leave=True))
    callbacks.append(LearningRateMonitor(logging_interval="step"))
    callbacks.extend(extra_callbacks or [])
    max_time = datetime.timedelta(minutes=float(scfg.max_minutes)) if scfg.max_minutes else None
    precision = trainer_precision(tcfg.precision, tcfg.accelerator, stage)
    return L.Trainer(
        accelerator=tcfg.accelerator,
        devices=tcfg.devices,
        strategy=tcfg.strategy,
        num_nodes=tcfg.num_nodes,
        precision=precision,
        deterministic=tcfg.deterministic,
        max_epochs=int(scfg.max_epochs),
        max_steps=int(scfg.max_steps),
        max_time=max_time,
        check_val_every_n_epoch=int(scfg.check_val_every_n_epoch),
        log_every_n_steps=int(tcfg.log_every_n_steps),
        gradient_clip_val=tcfg.gradient_clip_val,
        enable_progress_bar=bool(tcfg.enable_progress_bar),
        default_root_dir=str(stage_dir),
        logger=loggers,
        callbacks=callbacks,
        num_sanity_val_steps=0,
        profiler=StageProfiler(),  # where the stage's time goes: `<stage>/stage_times.json`
    )


def trainer_precision(precision: str, accelerator: str, stage: str) -> str:
    """The Trainer precision of a stage: "auto" resolved for the accelerator's device (`resolve_precision`),
    printed; an explicit bf16 on a CPU that emulates it is kept, with a warning naming the cost."""
    precision = str(precision)
    if precision != "auto" and not precision.startswith("bf16"):
        return precision
    device = resolve_device(accelerator)
    resolved = resolve_precision(precision, device)
    if precision == "auto":  # auto resolves to bf16 exactly where the device has it natively
        print(
            f"{stage}: trainer.precision=auto -> {resolved} ({'native' if resolved.startswith('bf16') else 'no native'} "
            f"bf16 on {device.type})"
        )
    elif resolved.startswith("bf16") and device.type == "cpu" and not has_native_bf16(device):
        print(
            f"warning: {stage}: trainer.precision={resolved} on a CPU without AVX512-BF16 or AMX: its bf16 matrix "
            f"products are emulated, 100-300x slower than fp32; trainer.precision=auto picks 32-true here"
        )
    return resolved


CSV_HISTORY = "metrics-before-resume.csv"  # rows a resumed stage logged before its checkpoint, while it runs on


def _read_csv_rows(path: Path) -> tuple[list[str], list[dict]]:
    if not path.is_file():
        return [], []
    with open(path, newline="") as fh:
        reader = csv.DictReader(fh)
        return list(reader.fieldnames or []), list(reader)


def _write_csv_rows(path: Path, fieldnames: list[str], rows: list[dict]) -> None:
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=fieldnames, restval="")
    writer.writeheader()
    writer.writerows(rows)
    atomic_write_bytes(path, buffer.getvalue().encode())


def _row_step(row: dict) -> float | None:
    """A CSV row's step, None for a row without one."""
    return None if row.get("step") in (None, "") else float(row["step"])


def _rows_before(rows: list[dict], step: float) -> list[dict]:
    return [r for r in rows if _row_step(r) is not None and _row_step(r) < step]


def stash_csv_history(csv_dir: Path, resumed_from_step: int) -> None:
    """Before a resumed fit: Lightning's CSVLogger deletes `metrics.csv` when it starts, so the rows logged before
    the step the fit resumes from go to `CSV_HISTORY` (with those of earlier interruptions; rows logged after
    that step are replayed by the resumed fit and dropped)."""
    old_fields, old = _read_csv_rows(csv_dir / CSV_HISTORY)
    new_fields, new = _read_csv_rows(csv_dir / "metrics.csv")
    if not new:
        return
    fields = old_fields + [f for f in new_fields if f not in old_fields]
    _write_csv_rows(csv_dir / CSV_HISTORY, fields, _rows_before(old + new, resumed_from_step))


def restore_csv_history(csv_dir: Path) -> None:
    """After a resumed fit: the stashed rows go back in front of the new `metrics.csv`, so the stage's log holds
    its whole learning curve as if it had run straight."""
    old_fields, old = _read_csv_rows(csv_dir / CSV_HISTORY)
    if not old_fields:
        return
    new_fields, new = _read_csv_rows(csv_dir / "metrics.csv")
    first = min((s for s in map(_row_step, new) if s is not None), default=float("inf"))
    fields = old_fields + [f for f in new_fields if f not in old_fields]
    _write_csv_rows(csv_dir / "metrics.csv", fields, _rows_before(old, first) + new)
    (csv_dir / CSV_HISTORY).unlink()


def fit_stage(ctx: RunContext, stage: str, module, datamodule, extra_callbacks: list | None = None) -> dict:
    """Fit (or resume) a stage and save `<stage>/<stage>.ckpt`; returns the last logged metrics."""
    last = ctx.stage_dir(stage) / "checkpoints" / LAST_CKPT
    csv_dir = ctx.stage_dir(stage) / "csv"
    resumed_from_step = 0
    if last.is_file():
        resumed_from_step = int(torch.load(last, map_location="cpu", weights_only=False).get("global_step", 0))
        print(f"{stage}: resuming from {last} (step {resumed_from_step})")
        if is_rank_zero():
            stash_csv_history(csv_dir, resumed_from_step)
    loggers = make_loggers(ctx, stage)
    trainer = make_trainer(ctx, stage, loggers, extra_callbacks)
    profiler = trainer.profiler
    started = time.perf_counter()
    try:
        trainer.fit(module, datamodule=datamodule, ckpt_path=str(last) if last.is_file() else None)
        metrics = _scalars(trainer.callback_metrics)
        if not trainer.interrupted:
            with profiler.measure("final validation"):
                trainer.validate(module, datamodule=datamodule, verbose=False)
            metrics.update(_scalars(trainer.callback_metrics))
        final = ctx.stage_dir(stage) / f"{stage}.ckpt"
        tmp = final.with_suffix(".ckpt.tmp")
        trainer.save_checkpoint(str(tmp))
        metrics["epochs"] = trainer.current_epoch
        metrics["steps"] = trainer.global_step
        metrics["resumed_from_step"] = resumed_from_step
        if trainer.is_global_zero:
            os.replace(tmp, final)
            times = stage_times(
                profiler.seconds,
                profiler.calls,
                time.perf_counter() - started,
                trainer.global_step - resumed_from_step,
                profiler.actions,
            )
            atomic_write_json(ctx.stage_dir(stage) / "stage_times.json", times)
            metrics["fixed_share"] = times["fixed_share"]
            print(describe(times, stage))
            logged = log_stage_artifact(ctx, stage, loggers, final, metrics)
            if logged:
                print(f"{stage}: checkpoint logged to wandb as artifact {logged}")
        # The next stage on every rank reads this checkpoint: no rank may go on before rank zero has put it in place.
        trainer.strategy.barrier(f"{stage}_checkpoint")
    finally:
        finish_loggers(loggers)
    if trainer.interrupted:
        raise KeyboardInterrupt(f"stage {stage} interrupted; rerun the same command to resume from {last}")
    if is_rank_zero():
        restore_csv_history(csv_dir)
    return metrics


def _scalars(metrics: dict) -> dict[str, float]:
    return {k: float(v) for k, v in metrics.items() if torch.is_tensor(v) and v.numel() == 1}


def seed_stage(ctx: RunContext) -> None:
    """Seed before a stage builds its module: initial weights must not depend on what ran before in the process."""
    import lightning as L

    L.seed_everything(int(ctx.cfg.seed), workers=True, verbose=False)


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
    warp."""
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
    if module.decoder.n_warp_handles:  # the warp's reference frame: the collection's mean canonical handles
        module.decoder.reference_handles.copy_(mean_canonical_handles(ctx))
    return fit_stage(ctx, "autoencoder", module, make_datamodule(ctx, "autoencoder"), autoencoder_callbacks(ctx))


def run_evaluate(ctx: RunContext) -> dict[str, Any]:
    return evaluate_run(ctx.run_dir, ctx.cfg)


# ------------------------------------------------------------------------------------------------ registry
@dataclass(frozen=True)
class Stage:
    """One stage of the pipeline.

    name: its folder in the run folder; run: the function the runner calls; sections: the config keys its
    result depends on beside those of the stages before it ("network.<part>": the NetworkConfig fields of
    that part, see lightning_modules.config.NETWORK_PARTS); artifact: the file it leaves in its folder for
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
        ("seed", "network.canonicalizer", "canonicalizer"),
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
        ("network.encoder", "handle_encoder"),
        "handle_encoder.ckpt",
        "val/handle_l2",
        trains=True,
    ),
    Stage(
        "autoencoder",
        run_autoencoder,
        ("network.decoder", "losses", "autoencoder"),
        "autoencoder.ckpt",
        "val/loss_rec",
        trains=True,
    ),
    Stage("evaluate", run_evaluate, ("evaluation",), "metrics.json", "recon_chamfer_x100"),
)
