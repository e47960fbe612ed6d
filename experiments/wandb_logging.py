"""What a run sends to Weights & Biases: the stage runs' names, groups and tags, the stage checkpoints as
artifacts, and the evaluation's metrics and tables.

Every wandb run of an experiment (one per training stage, one for the evaluation) carries the same group (the
run name, or `logger.group` for a sweep) and the same tags (collection, preset, ablation, stage), so a
dashboard compares the stages, runs and ablations side by side; they are made here so the trainers' loggers
(`experiments/trainers.py`) and the evaluation agree. wandb is imported only where a run logs (`logger.mode`
other than "disabled").
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

from omegaconf import DictConfig, OmegaConf

from experiments.run_context import RunContext, is_rank_zero


def collection_name(cfg: DictConfig) -> str:
    """The collection a run trains on: the procedural family, or the folder name of a mesh collection."""
    return cfg.data.family if cfg.data.source == "procedural" else Path(str(cfg.data.root)).name


def wandb_group(cfg: DictConfig) -> str:
    """The wandb group of a run's stages: `logger.group` when set (sweeps), else the run name."""
    return str(OmegaConf.select(cfg, "logger.group", default=None) or cfg.name)


def run_tags(cfg: DictConfig, stage: str) -> list[str]:
    """The tags of one stage's wandb run: collection, preset, ablation and stage, then `logger.tags`."""
    return [
        f"collection:{collection_name(cfg)}",
        f"preset:{cfg.preset}",
        f"ablation:{cfg.ablation}",
        f"stage:{stage}",
        *list(cfg.logger.tags),
    ]


def scalar_metrics(metrics: dict) -> dict[str, int | float]:
    """The entries of `metrics` that are numbers (booleans, strings, lists and blocks left out)."""
    return {k: v for k, v in metrics.items() if isinstance(v, (int, float)) and not isinstance(v, bool)}


# ------------------------------------------------------------------------------------ stage checkpoints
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
    """Finish the wandb runs among a stage's loggers (on rank zero), so the next stage starts its own."""
    from lightning.pytorch.loggers import WandbLogger

    for logger in loggers:
        if isinstance(logger, WandbLogger) and is_rank_zero():
            try:
                logger.experiment.finish()
            except Exception:  # a logger that never started has nothing to finish
                pass


# ------------------------------------------------------------------------------------------- evaluation
def _table(wandb, rows: list[dict]):
    columns = list(rows[0].keys())
    return wandb.Table(columns=columns, data=[[r.get(c) for c in columns] for r in rows])


def metrics_table_row(cfg: DictConfig, metrics: dict) -> dict:
    """The run's row of the `eval/metrics` wandb table: who it is (run, group, ablation, preset, collection),
    then every scalar metric by name. A dashboard concatenates these one-row tables of the runs it shows,
    so runs and ablations compare in one table."""
    row: dict[str, Any] = {
        "run": str(cfg.name),
        "group": wandb_group(cfg),
        "ablation": str(cfg.ablation),
        "preset": str(cfg.preset),
        "collection": collection_name(cfg),
    }
    row.update({k: float(v) for k, v in sorted(scalar_metrics(metrics).items())})
    return row


def log_evaluation(run_dir: Path, cfg: DictConfig, metrics: dict) -> None:
    """The evaluate stage's wandb run: every scalar metric (logged and in the summary), the protocols'
    parameters, the one-row `eval/metrics` table, the per-shape tables and the demo edit's render."""
    if cfg.logger.mode == "disabled":
        return
    import wandb

    run = wandb.init(
        project=cfg.logger.project,
        entity=cfg.logger.entity,
        group=wandb_group(cfg),
        job_type="evaluate",
        name=f"{cfg.name}-evaluate",
        dir=str(run_dir),
        mode=cfg.logger.mode,
        reinit="finish_previous",
        tags=run_tags(cfg, "evaluate"),
        config={**OmegaConf.to_container(cfg, resolve=True), "protocols": metrics.get("protocols", {})},
    )
    flat = {f"eval/{k}": v for k, v in scalar_metrics(metrics).items()}
    run.log(flat)
    for k, v in flat.items():
        run.summary[k] = v
    run.summary["eval/protocols"] = metrics.get("protocols", {})
    run.log({"eval/metrics": _table(wandb, [metrics_table_row(cfg, metrics)])})
    tables = {
        "eval/reconstruction": metrics.get("per_shape"),
        "eval/segmentation": metrics.get("segmentation_per_shape"),
        "eval/uniqueness": metrics.get("uniqueness_rows"),
        "eval/cov_rescale_pairs": metrics.get("cov_rescale_pairs_x100"),
    }
    if "cov_percent" in metrics:
        tables["eval/cov_mmd"] = [
            {
                "generated": name,
                "cov_percent": metrics.get(f"{p}cov_percent"),
                "mmd_x100": metrics.get(f"{p}mmd_x100"),
                "mmd_x100_rescaled": metrics.get(f"{p}mmd_x100_rescaled"),
                "floor_x100": metrics.get("cov_floor_x100"),
            }
            for name, p in (("variations", ""), ("no edit (A reconstructed)", "noedit_"), ("A ground truth", "gtA_"))
        ]
    for key, rows in tables.items():
        if rows:
            run.log({key: _table(wandb, rows)})
    for name in ("edit.png",):
        path = run_dir / "evaluate" / name
        if path.is_file():
            run.log({f"eval/{path.stem}": wandb.Image(str(path))})
    run.finish()
