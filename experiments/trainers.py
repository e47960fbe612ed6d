"""The Lightning side of a training stage: its loggers, its Trainer, and the fit that resumes and saves it.

`fit_stage` is what every training stage of `experiments/stages.py` calls: it resumes from
`<stage>/checkpoints/last.ckpt` when an interrupted fit left one (keeping the CSV log whole,
`experiments/csv_history.py`), fits with the Trainer of `make_trainer` (the config's Trainer flags, the
stage's callbacks, the profiler behind `<stage>/stage_times.json`), validates once more and saves
`<stage>/<stage>.ckpt` on rank zero while every other rank waits for it.
"""

from __future__ import annotations

import datetime
import os
import time

import torch
from omegaconf import OmegaConf

from callbacks.batch_norm_refresh import BatchNormRefresh
from callbacks.epoch_seed import EpochSeed
from callbacks.nan_guard import NanGuard
from callbacks.time_milestones import TimeMilestones
from callbacks.weight_average import WeightAverage
from editing.api import resolve_device
from experiments.csv_history import restore_csv_history, stash_csv_history
from experiments.run_context import RunContext, is_rank_zero
from experiments.stage_times import StageProfiler, describe, stage_times
from experiments.wandb_logging import collection_name, finish_loggers, log_stage_artifact, run_tags, wandb_group
from geometry.io import atomic_write_json
from lightning_modules.training import has_native_bf16, resolve_precision

LAST_CKPT = "last.ckpt"


def make_loggers(ctx: RunContext, stage: str) -> list:
    """A CSV log under the stage folder (for reports) and, unless disabled, one wandb run per stage,
    grouped by experiment and tagged with collection, preset, ablation and stage."""
    from lightning.pytorch.loggers import CSVLogger

    cfg = ctx.cfg
    loggers: list = [CSVLogger(save_dir=str(ctx.stage_dir(stage)), name="csv", version="")]
    if cfg.logger.mode == "disabled":
        return loggers
    from lightning.pytorch.loggers import WandbLogger

    collection = collection_name(cfg)
    os.environ.setdefault("WANDB_SILENT", "true")
    loggers.insert(
        0,
        WandbLogger(
            project=cfg.logger.project,
            entity=cfg.logger.entity,
            name=f"{cfg.name}-{stage}",
            group=wandb_group(cfg),
            job_type=stage,
            tags=run_tags(cfg, stage),
            save_dir=str(ctx.run_dir),
            mode=cfg.logger.mode,
            id=f"{cfg.name}-{stage}-{ctx.keys[stage]}".replace("/", "-")[:120],
            resume="allow",
            config={**OmegaConf.to_container(cfg, resolve=True), "stage": stage, "collection": collection},
        ),
    )
    return loggers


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
