"""The staged experiment runner: prepare -> canonicalizer -> handles -> handle encoder -> autoencoder -> evaluate.

Each stage writes into its own sub-folder of the run folder and records `stage.json` with the hash of the
config it ran with (chained through every earlier stage). Re-running the same command skips finished stages
with the same hash, resumes an unfinished training stage from `checkpoints/last.ckpt`, and reruns a stage
whose config changed together with every stage after it.

Under Lightning's DDP launcher the script is re-executed on every rank; non-zero ranks join the training
stages' fits and wait for rank zero's results of the other stages.
"""

from __future__ import annotations

import datetime
import hashlib
import json
import os
import shutil
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Optional

import numpy as np
from omegaconf import DictConfig, OmegaConf

from geometry.io import atomic_write_bytes, atomic_write_json

STAGES = ("prepare", "canonicalizer", "handles", "handle_encoder", "autoencoder", "evaluate")
TRAINING_STAGES = ("canonicalizer", "handle_encoder", "autoencoder")

# The config sections each stage depends on, in addition to everything its predecessors depend on.
# Trainer flags (devices, strategy, ...), logging and callback settings change how a stage runs, not what
# it produces, so they do not invalidate finished stages.
STAGE_SECTIONS: dict[str, tuple[str, ...]] = {
    "prepare": ("data",),
    "canonicalizer": ("seed", "network.canonicalizer", "canonicalizer"),
    "handles": ("handles_file", "network.n_handles", "handles"),
    "handle_encoder": ("network.encoder", "handle_encoder"),
    "autoencoder": ("network.decoder", "losses", "autoencoder"),
    "evaluate": ("evaluation",),
}


def is_rank_zero() -> bool:
    """True in the launching process and on global rank 0 of a DDP job."""
    return int(os.environ.get("LOCAL_RANK", 0)) == 0 and int(os.environ.get("NODE_RANK", 0)) == 0


def _select_for_hash(cfg: DictConfig, key: str) -> Any:
    from experiments.presets import network_section_keys

    if key.startswith("network."):
        part = key.split(".", 1)[1]
        fields = network_section_keys(part)
        return {f: OmegaConf.to_container(cfg.network, resolve=True).get(f) for f in fields}
    value = OmegaConf.select(cfg, key)
    if isinstance(value, DictConfig):
        return OmegaConf.to_container(value, resolve=True)
    return value


def stage_keys(cfg: DictConfig) -> dict[str, str]:
    """Chained config hashes: a stage's key changes when its sections or any earlier stage's change."""
    keys, previous = {}, ""
    for stage in STAGES:
        payload = {"previous": previous, "sections": {k: _select_for_hash(cfg, k) for k in STAGE_SECTIONS[stage]}}
        digest = hashlib.sha256(json.dumps(payload, sort_keys=True, default=str).encode()).hexdigest()[:16]
        keys[stage] = previous = digest
    return keys


@dataclass
class StageResult:
    """What one stage reports at the end: its time, whether it was skipped and its main metric."""

    name: str
    seconds: float
    skipped: bool
    metrics: dict[str, Any] = field(default_factory=dict)
    main_metric: Optional[str] = None


@dataclass
class RunContext:
    """Everything a stage needs: the config, the run folder, the artifacts of earlier stages."""

    cfg: DictConfig
    run_dir: Path
    keys: dict[str, str]
    collection_root: Optional[Path] = None
    # Stages reused from `cfg.shared_run` (same config hash) live in that run's folder.
    shared_dirs: dict[str, Path] = field(default_factory=dict)

    def stage_dir(self, stage: str) -> Path:
        return self.shared_dirs.get(stage, self.run_dir / stage)

    @property
    def collection(self):
        from datamodules.prepare import open_collection

        if self.collection_root is None:
            info = json.loads((self.stage_dir("prepare") / "collection.json").read_text())
            self.collection_root = Path(info["root"])
        return open_collection(self.collection_root)


def _read_state(stage_dir: Path) -> Optional[dict]:
    path = stage_dir / "stage.json"
    if not path.is_file():
        return None
    try:
        return json.loads(path.read_text())
    except (OSError, json.JSONDecodeError):
        return None  # a torn state file means the stage did not finish


def _wait_for_stage(stage_dir: Path, key: str, timeout_s: float = 3600.0) -> dict:
    """Non-zero DDP ranks wait here for rank zero to finish a non-training stage."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        state = _read_state(stage_dir)
        if state and state.get("status") == "done" and state.get("key") == key:
            return state
        time.sleep(0.5)
    raise TimeoutError(f"rank {os.environ.get('LOCAL_RANK')} gave up waiting for stage {stage_dir.name}")


def _shared_stage(cfg: DictConfig, stage: str, key: str) -> Optional[Path]:
    """The finished stage folder of `cfg.shared_run` with the same config hash, if any."""
    if not cfg.shared_run:
        return None
    folder = Path(cfg.shared_run) / stage
    state = _read_state(folder)
    if state and state.get("status") == "done" and state.get("key") == key:
        return folder
    return None


def _stage_functions() -> dict[str, Callable[[RunContext], dict]]:
    from experiments import stages

    return {
        "prepare": stages.run_prepare,
        "canonicalizer": stages.run_canonicalizer,
        "handles": stages.run_handles,
        "handle_encoder": stages.run_handle_encoder,
        "autoencoder": stages.run_autoencoder,
        "evaluate": stages.run_evaluate,
    }


MAIN_METRICS = {
    "prepare": "n_shapes",
    "canonicalizer": "val/chamfer",
    "handles": "min_handle_spacing",
    "handle_encoder": "val/handle_l2",
    "autoencoder": "val/loss_rec",
    "evaluate": "recon_chamfer_x100",
}


def run_experiment(cfg: DictConfig, stages: Optional[list[str]] = None, console=None) -> list[StageResult]:
    """Run (or resume) every stage of an experiment; returns one result per stage."""
    from rich.console import Console

    console = console or Console()
    run_dir = Path(cfg.runs_dir) / cfg.name
    keys = stage_keys(cfg)
    ctx = RunContext(cfg=cfg, run_dir=run_dir, keys=keys)
    rank_zero = is_rank_zero()
    if rank_zero:
        run_dir.mkdir(parents=True, exist_ok=True)
        from experiments.config import to_yaml

        atomic_write_bytes(run_dir / "config.yaml", to_yaml(cfg).encode())
    functions = _stage_functions()
    selected = list(stages) if stages else list(STAGES)
    results: list[StageResult] = []
    for stage in STAGES:
        if stage not in selected:
            continue
        stage_dir = ctx.stage_dir(stage)
        state = _read_state(stage_dir)
        shared = _shared_stage(cfg, stage, keys[stage])
        if shared is not None and not (state and state.get("status") == "done" and state.get("key") == keys[stage]):
            ctx.shared_dirs[stage] = shared
            state = _read_state(shared)
            console.print(f"{stage}: reusing {shared}")
        if state and state.get("status") == "done" and state.get("key") == keys[stage]:
            results.append(StageResult(stage, state.get("seconds", 0.0), True, state.get("metrics", {}), MAIN_METRICS[stage]))
            continue
        if not rank_zero and stage not in TRAINING_STAGES:
            if stage == "evaluate":
                break
            state = _wait_for_stage(stage_dir, keys[stage])
            results.append(StageResult(stage, state.get("seconds", 0.0), True, state.get("metrics", {}), MAIN_METRICS[stage]))
            continue
        if rank_zero:
            if state and state.get("key") != keys[stage] and stage_dir.exists():
                console.print(f"[yellow]{stage}: config changed since the last run, starting it again[/yellow]")
                shutil.rmtree(stage_dir)
            stage_dir.mkdir(parents=True, exist_ok=True)
            atomic_write_json(stage_dir / "stage.json", {"key": keys[stage], "status": "running",
                                                         "started": datetime.datetime.now().isoformat()})
        console.rule(f"[bold]{stage}")
        t0 = time.perf_counter()
        metrics = functions[stage](ctx) or {}
        seconds = time.perf_counter() - t0
        if rank_zero:
            atomic_write_json(stage_dir / "stage.json", {"key": keys[stage], "status": "done", "seconds": seconds,
                                                         "finished": datetime.datetime.now().isoformat(),
                                                         "metrics": _jsonable(metrics)})
        results.append(StageResult(stage, seconds, False, metrics, MAIN_METRICS[stage]))
    if rank_zero:
        _print_summary(console, results, run_dir)
    return results


def _jsonable(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, (np.floating, np.integer)):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if hasattr(obj, "item") and callable(obj.item):
        try:
            return obj.item()
        except (ValueError, RuntimeError):
            return str(obj)
    if isinstance(obj, Path):
        return str(obj)
    return obj


def _fmt(value: Any) -> str:
    if isinstance(value, float):
        return f"{value:.4g}"
    return str(value)


def _print_summary(console, results: list[StageResult], run_dir: Path) -> None:
    from rich.table import Table

    table = Table(title=f"run {run_dir}")
    table.add_column("stage")
    table.add_column("time", justify="right")
    table.add_column("main metric")
    for r in results:
        value = r.metrics.get(r.main_metric) if r.main_metric else None
        metric = f"{r.main_metric} = {_fmt(value)}" if value is not None else ""
        table.add_row(r.name, ("skipped " if r.skipped else "") + f"{r.seconds:7.1f} s", metric)
    console.print(table)
    evaluation = next((r for r in results if r.name == "evaluate"), None)
    if evaluation is not None and evaluation.metrics:
        from experiments.evaluation import format_summary

        console.print(format_summary(evaluation.metrics, run_dir))
