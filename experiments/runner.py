"""The staged experiment runner: prepare -> canonicalizer -> handles -> handle encoder -> autoencoder -> evaluate.

Each stage writes into its own sub-folder of the run folder and records `stage.json` with the hash of the
config it ran with (chained through every earlier stage). Re-running the same command skips finished stages
with the same hash, resumes an unfinished training stage from `checkpoints/last.ckpt`, and reruns a stage
whose config changed together with every stage after it.

Under Lightning's DDP launcher the script is re-executed on every rank (under SLURM's `srun` or torchrun,
every rank starts it); non-zero ranks join the training stages' fits and wait for rank zero's results of
the other stages. Which process is rank zero comes from Lightning's own cluster environments.
"""

from __future__ import annotations

import datetime
import hashlib
import json
import shutil
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Optional

import numpy as np
import torch
from lightning.fabric.plugins.environments import (
    LightningEnvironment,
    LSFEnvironment,
    SLURMEnvironment,
    TorchElasticEnvironment,
)
from lightning.fabric.utilities.rank_zero import rank_zero_only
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
    """True in a plain run and on global rank 0 of a DDP, SLURM or torchrun job, read as Lightning reads it
    (also before any Trainer exists).

    A strategy that set this process up has set `rank_zero_only.rank` (at import it is read from RANK,
    LOCAL_RANK or SLURM_PROCID); otherwise the cluster environment Lightning would detect decides: torchrun
    (RANK), SLURM under `srun` (SLURM_PROCID), LSF (JSM_NAMESPACE_RANK), else Lightning's own launcher, whose
    rank zero is local rank 0 (LOCAL_RANK) of node 0 (NODE_RANK or GROUP_RANK).
    """
    if getattr(rank_zero_only, "rank", 0):
        return False
    for environment in (TorchElasticEnvironment, SLURMEnvironment, LSFEnvironment):
        if environment.detect():
            return environment().global_rank() == 0
    local = LightningEnvironment()
    return local.local_rank() == 0 and local.node_rank() == 0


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


def stage_sections(cfg: DictConfig, stage: str) -> dict[str, Any]:
    """The resolved values of a stage's own config sections (what its key hashes beside the earlier keys)."""
    return {k: _select_for_hash(cfg, k) for k in STAGE_SECTIONS[stage]}


def stage_keys(cfg: DictConfig) -> dict[str, str]:
    """Chained config hashes: a stage's key changes when its sections or any earlier stage's change."""
    keys, previous = {}, ""
    for stage in STAGES:
        payload = {"previous": previous, "sections": stage_sections(cfg, stage)}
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


def _finished_after(state: dict, since: Optional[float]) -> bool:
    if since is None:
        return True
    try:
        return datetime.datetime.fromisoformat(str(state.get("finished"))).timestamp() >= since
    except ValueError:
        return False


def _wait_for_stage(stage_dir: Path, key: str, timeout_s: float = 3600.0, since: Optional[float] = None) -> dict:
    """Non-zero DDP ranks wait here for rank zero to finish a non-training stage (`since`: a state finished
    before this time is a stale one that rank zero is about to replace)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        state = _read_state(stage_dir)
        if state and state.get("status") == "done" and state.get("key") == key and _finished_after(state, since):
            return state
        time.sleep(0.5)
    raise TimeoutError(f"a non-zero rank gave up waiting for rank zero to finish stage {stage_dir.name} ({timeout_s:.0f} s)")


def _shared_stage(cfg: DictConfig, stage: str, key: str) -> Optional[Path]:
    """The finished stage folder of `cfg.shared_run` with the same config hash and its artifact, if any."""
    if not cfg.shared_run:
        return None
    folder = Path(cfg.shared_run) / stage
    state = _read_state(folder)
    artifact = stage_artifact(cfg, stage)
    if state and state.get("status") == "done" and state.get("key") == key and (artifact is None or (folder / artifact).is_file()):
        return folder
    return None


#: The file each stage leaves for the next ones; a finished stage without it runs again.
STAGE_ARTIFACTS = {
    "prepare": "collection.json",
    "canonicalizer": "canonicalizer.ckpt",
    "handles": "handles.npz",
    "handle_encoder": "handle_encoder.ckpt",
    "autoencoder": "autoencoder.ckpt",
    "evaluate": "metrics.json",
}


def stage_artifact(cfg: DictConfig, stage: str) -> Optional[str]:
    """The artifact file of a stage inside its folder (None: the stage leaves none, e.g. the canonicalizer
    when `handles_file` gives the handles)."""
    if stage == "canonicalizer" and cfg.handles_file:
        return None
    return STAGE_ARTIFACTS[stage]


@dataclass
class StagePlan:
    """What `run_experiment` does with one stage and why.

    action: "skip" (finished with this config), "reuse" (finished in `shared_run`), "resume" (an interrupted
    training stage continues from its last checkpoint), "run" (from the start) or "not selected" (`--stages`).
    fresh: the stage's folder is cleared before anything runs (a missing artifact, or an earlier stage that
    runs again: what is there was built from the old artifacts).
    """

    stage: str
    action: str
    reason: str
    fresh: bool = False


def _flatten(value: Any, prefix: str) -> dict[str, Any]:
    if isinstance(value, dict):
        out: dict[str, Any] = {}
        for k, v in value.items():
            out.update(_flatten(v, f"{prefix}.{k}" if prefix else str(k)))
        return out
    return {prefix: value}


def _section_prefix(section: str) -> str:
    # A "network.<part>" section holds NetworkConfig fields by name: they are network.<field> keys.
    return "network" if section.startswith("network.") else section


def _changed_keys(old: dict[str, Any], new: dict[str, Any]) -> list[str]:
    """'key: old -> new' for every leaf that differs between two stage_sections() dicts."""
    before: dict[str, Any] = {}
    after: dict[str, Any] = {}
    for section in set(old) | set(new):
        before.update(_flatten(old.get(section), _section_prefix(section)))
        after.update(_flatten(new.get(section), _section_prefix(section)))
    changes = []
    for key in sorted(set(before) | set(after)):
        a, b = before.get(key, "<unset>"), after.get(key, "<unset>")
        if json.dumps(a, sort_keys=True, default=str) != json.dumps(b, sort_keys=True, default=str):
            changes.append(f"{key}: {a!r} -> {b!r}")
    return changes


def _previous_sections(state: dict, run_dir: Path, stage: str) -> Optional[dict[str, Any]]:
    """The sections a stage last ran with: recorded in its stage.json, else (older runs) read from the run's
    config.yaml, which holds the config of the last `train`."""
    if isinstance(state.get("sections"), dict):
        return state["sections"]
    config = run_dir / "config.yaml"
    if not config.is_file():
        return None
    try:
        return stage_sections(OmegaConf.load(config), stage)
    except Exception:  # an unreadable or older config: no diff to show, the hash still decides
        return None


def _checkpoint_step(path: Path) -> Optional[int]:
    try:
        return int(torch.load(path, map_location="cpu", weights_only=False).get("global_step", 0))
    except Exception:  # a torn checkpoint: Lightning reports it when the stage resumes
        return None


def plan_stages(cfg: DictConfig, stages: Optional[list[str]] = None) -> list[StagePlan]:
    """What `run_experiment(cfg, stages)` would do with every stage, read from the run folder (writes nothing).

    A stage is skipped when it finished with the same config hash and its artifact is there; it runs again
    when its own config sections changed (named with old and new values), when an earlier stage's change
    reaches it through the hash chain, when its artifact is missing, or when an earlier selected stage runs
    again for one of those reasons; an interrupted training stage resumes from `checkpoints/last.ckpt`.
    """
    run_dir = Path(cfg.runs_dir) / cfg.name
    keys = stage_keys(cfg)
    selected = list(stages) if stages else list(STAGES)
    plans: list[StagePlan] = []
    changed_in: Optional[str] = None  # the first stage whose own sections changed
    runs_again: Optional[str] = None  # the first selected stage that runs (the later ones must follow it)
    for stage in STAGES:
        folder = run_dir / stage
        state = _read_state(folder)
        artifact = stage_artifact(cfg, stage)
        if state and state.get("key") != keys[stage]:
            previous = _previous_sections(state, run_dir, stage)
            changes = _changed_keys(previous, stage_sections(cfg, stage)) if previous is not None else []
            if changes and changed_in is None:
                changed_in = stage
        else:
            changes = []
        if stage not in selected:
            plans.append(StagePlan(stage, "not selected", "not in --stages"))
            continue
        done = bool(state and state.get("status") == "done" and state.get("key") == keys[stage])
        missing = done and artifact is not None and not (folder / artifact).is_file()
        plan: StagePlan
        if done and not missing and not runs_again:
            plan = StagePlan(stage, "skip", "finished with this config")
        elif _shared_stage(cfg, stage, keys[stage]) is not None:
            plan = StagePlan(stage, "reuse", f"finished with this config in the shared run {cfg.shared_run}",
                             fresh=done)  # a stale copy of its own gives way to the shared one
        elif missing:
            plan = StagePlan(stage, "run", f"missing artifact {stage}/{artifact}", fresh=True)
        elif done:
            plan = StagePlan(stage, "run", f"follows {runs_again}, which runs again", fresh=True)
        elif state is None:
            plan = StagePlan(stage, "run", "never ran" if not folder.exists() else "no finished state (stage.json)")
        elif state.get("key") != keys[stage]:
            if changes:
                shown = "; ".join(changes[:4]) + (f"; {len(changes) - 4} more" if len(changes) > 4 else "")
                plan = StagePlan(stage, "run", f"changed section: {shown}")
            elif changed_in is not None:
                plan = StagePlan(stage, "run", f"follows the change in {changed_in}")
            else:
                plan = StagePlan(stage, "run", "config changed since it ran")
        else:  # same key, not done: interrupted
            last = folder / "checkpoints" / "last.ckpt"
            if stage in TRAINING_STAGES and last.is_file():
                step = _checkpoint_step(last)
                plan = StagePlan(stage, "resume", "interrupted; resumes from checkpoints/last.ckpt"
                                 + (f" (step {step})" if step is not None else ""))
            else:
                plan = StagePlan(stage, "run", "interrupted before it finished")
        if runs_again and plan.action == "resume":  # its checkpoint was trained on the old artifacts
            plan = StagePlan(stage, "run", f"follows {runs_again}, which runs again", fresh=True)
        if plan.action in ("run", "resume") and runs_again is None:
            runs_again = stage
        plans.append(plan)
    return plans


def format_plan(cfg: DictConfig, plans: list[StagePlan]) -> str:
    """The dry run's report: one line per stage with its action and reason."""
    run_dir = Path(cfg.runs_dir) / cfg.name
    width = max(len(p.stage) for p in plans)
    lines = [f"dry run of {run_dir} (nothing is run or written):"]
    lines += [f"  {p.stage:<{width}}  {p.action:<12}  {p.reason}" for p in plans]
    return "\n".join(lines)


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
    started = time.time()
    plans = {plan.stage: plan for plan in plan_stages(cfg, stages)}
    if rank_zero:
        # Stages that run again because an earlier one does (or their artifact is gone) are cleared before
        # any work: their checkpoints came from the old artifacts.
        for plan in plans.values():
            if plan.fresh and (run_dir / plan.stage).exists():
                console.print(f"[yellow]{plan.stage}: runs again from the start ({plan.reason})[/yellow]")
                shutil.rmtree(run_dir / plan.stage)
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
        # A rank that started beside rank zero (srun, torchrun) may still see the stale state of a stage
        # rank zero reruns from the start: it must not take it for finished.
        fresh = plans[stage].fresh and not rank_zero
        if fresh:
            state = None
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
            state = _wait_for_stage(stage_dir, keys[stage], since=started if fresh else None)
            results.append(StageResult(stage, state.get("seconds", 0.0), True, state.get("metrics", {}), MAIN_METRICS[stage]))
            continue
        if rank_zero:
            if state and state.get("key") != keys[stage] and stage_dir.exists():
                console.print(f"[yellow]{stage}: config changed since the last run, starting it again[/yellow]")
                shutil.rmtree(stage_dir)
            stage_dir.mkdir(parents=True, exist_ok=True)
            atomic_write_json(stage_dir / "stage.json", {"key": keys[stage], "status": "running",
                                                         "started": datetime.datetime.now().isoformat(),
                                                         "sections": stage_sections(cfg, stage)})
        console.rule(f"[bold]{stage}")
        t0 = time.perf_counter()
        metrics = functions[stage](ctx) or {}
        seconds = time.perf_counter() - t0
        if rank_zero:
            atomic_write_json(stage_dir / "stage.json", {"key": keys[stage], "status": "done", "seconds": seconds,
                                                         "finished": datetime.datetime.now().isoformat(),
                                                         "sections": stage_sections(cfg, stage),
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
