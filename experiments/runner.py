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
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from omegaconf import DictConfig, OmegaConf
from rich.console import Console
from rich.table import Table

from datamodules.sources import generator_identity
from editing.run_folder import is_done, read_state, shared_stage_dir, write_run_record
from experiments.config import flatten, to_yaml
from experiments.run_context import RunContext, StageResult, is_rank_zero
from experiments.stages import STAGE_REGISTRY, Stage
from experiments.summary import format_summary
from geometry.io import atomic_write_json
from lightning_modules.config_migration import is_flat_part, migrate_config, migrate_network

#: The stages by name, in order (the registry is experiments.stages.STAGE_REGISTRY).
STAGE_SPECS: dict[str, Stage] = {stage.name: stage for stage in STAGE_REGISTRY}
STAGES = tuple(STAGE_SPECS)
TRAINING_STAGES = tuple(stage.name for stage in STAGE_REGISTRY if stage.trains)


def _select_for_hash(cfg: DictConfig, key: str) -> Any:
    value = OmegaConf.select(cfg, key)
    return OmegaConf.to_container(value, resolve=True) if isinstance(value, DictConfig) else value


def stage_sections(cfg: DictConfig, stage: str) -> dict[str, Any]:
    """The resolved values of a stage's own config sections (what its key hashes beside the earlier keys); the
    prepare stage also hashes the procedural generator's version past 1 (`generator_identity`)."""
    sections = {k: _select_for_hash(cfg, k) for k in STAGE_SPECS[stage].sections}
    if stage == "prepare":
        sections.update(generator_identity(str(cfg.data.source), str(cfg.data.family)))
    return sections


def stage_keys(cfg: DictConfig) -> dict[str, str]:
    """Chained config hashes: a stage's key changes when its sections or any earlier stage's change."""
    keys, previous = {}, ""
    for stage in STAGES:
        payload = {"previous": previous, "sections": stage_sections(cfg, stage)}
        digest = hashlib.sha256(json.dumps(payload, sort_keys=True, default=str).encode()).hexdigest()[:16]
        keys[stage] = previous = digest
    return keys


def _finished_after(state: dict, since: float | None) -> bool:
    if since is None:
        return True
    try:
        return datetime.datetime.fromisoformat(str(state.get("finished"))).timestamp() >= since
    except ValueError:
        return False


def _wait_for_stage(stage_dir: Path, key: str, timeout_s: float = 3600.0, since: float | None = None) -> dict:
    """Non-zero DDP ranks wait here for rank zero to finish a non-training stage (`since`: a state finished
    before this time is a stale one that rank zero is about to replace)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        state = read_state(stage_dir)
        if is_done(state, key) and _finished_after(state, since):
            return state
        time.sleep(0.5)
    raise TimeoutError(
        f"a non-zero rank gave up waiting for rank zero to finish stage {stage_dir.name} ({timeout_s:.0f} s)"
    )


def _shared_stage(cfg: DictConfig, stage: str, key: str) -> Path | None:
    """The finished stage folder of `cfg.shared_run` with the same config hash and its artifact, if any."""
    return shared_stage_dir(cfg.shared_run, stage, key, stage_artifact(cfg, stage))


def stage_artifact(cfg: DictConfig, stage: str) -> str | None:
    """The artifact file of a stage inside its folder (None: the stage leaves none, e.g. the canonicalizer
    when `handles_file` gives the handles)."""
    if stage == "canonicalizer" and cfg.handles_file:
        return None
    return STAGE_SPECS[stage].artifact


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


def _changed_keys(old: dict[str, Any], new: dict[str, Any], old_complete: bool = True) -> list[str]:
    """'key: old -> new' for every leaf that differs between two stage_sections() dicts (with `old_complete` False,
    a record that holds only some of the keys, only for the keys it holds)."""
    before: dict[str, Any] = {}
    after: dict[str, Any] = {}
    for section in set(old) | set(new):
        before.update(flatten(old.get(section), section))
        after.update(flatten(new.get(section), section))
    changes = []
    for key in sorted(set(before) | set(after)):
        a, b = before.get(key, "<unset>"), after.get(key, "<unset>")
        if key not in before and not old_complete:
            continue
        if json.dumps(a, sort_keys=True, default=str) != json.dumps(b, sort_keys=True, default=str):
            changes.append(f"{key}: {a!r} -> {b!r}")
    return changes


#: The sections stages recorded before the network had sections of its own: "network.<part>" held the flat
#: NetworkConfig fields of that part (lightning_modules/config_migration.py).
_FLAT_NETWORK_PARTS = ("network.canonicalizer", "network.n_handles", "network.encoder", "network.decoder")


def _recorded_sections(sections: dict[str, Any], stage: str) -> tuple[dict[str, Any], bool]:
    """A stage.json's sections as today's, and whether they are complete: flat network parts of older runs
    rewritten into the network's sections this stage keys (incomplete: the keys they did not hold are left out)."""
    parts = [
        k
        for k in _FLAT_NETWORK_PARTS
        if isinstance(sections.get(k), dict)
        and (k in ("network.n_handles", "network.encoder") or is_flat_part(sections[k]))
    ]
    if not parts:
        return migrate_config(sections), True
    flat: dict[str, Any] = {}
    for part in parts:
        flat.update(sections[part])
    network = OmegaConf.create(migrate_network(flat))
    out = {k: v for k, v in sections.items() if k not in parts}
    for key in STAGE_SPECS[stage].sections:
        if key.startswith("network."):
            value = OmegaConf.select(network, key.split(".", 1)[1])
            out[key] = OmegaConf.to_container(value) if isinstance(value, DictConfig) else value
    return migrate_config(out), False


def _previous_sections(state: dict, run_dir: Path, stage: str) -> tuple[dict[str, Any], bool] | None:
    """The sections a stage last ran with and whether they are complete (`_recorded_sections`): recorded in its
    stage.json, else (older runs) read from the run's config.yaml, which holds the config of the last `train`
    (older layouts migrated)."""
    if isinstance(state.get("sections"), dict):
        return _recorded_sections(state["sections"], stage)
    config = run_dir / "config.yaml"
    if not config.is_file():
        return None
    try:
        saved = migrate_config(OmegaConf.to_container(OmegaConf.load(config)))
        return stage_sections(OmegaConf.create(saved), stage), True
    except Exception:  # an unreadable or older config: no diff to show, the hash still decides
        return None


def _checkpoint_step(path: Path) -> int | None:
    try:
        return int(torch.load(path, map_location="cpu", weights_only=False).get("global_step", 0))
    except Exception:  # a torn checkpoint: Lightning reports it when the stage resumes
        return None


def plan_stages(cfg: DictConfig, stages: list[str] | None = None) -> list[StagePlan]:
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
    changed_in: str | None = None  # the first stage whose own sections changed
    runs_again: str | None = None  # the first selected stage that runs (the later ones must follow it)
    for stage in STAGES:
        folder = run_dir / stage
        state = read_state(folder)
        artifact = stage_artifact(cfg, stage)
        if state and state.get("key") != keys[stage]:
            previous = _previous_sections(state, run_dir, stage)
            changes = _changed_keys(previous[0], stage_sections(cfg, stage), previous[1]) if previous else []
            if changes and changed_in is None:
                changed_in = stage
        else:
            changes = []
        if stage not in selected:
            plans.append(StagePlan(stage, "not selected", "not in --stages"))
            continue
        done = is_done(state, keys[stage])
        missing = done and artifact is not None and not (folder / artifact).is_file()
        plan: StagePlan
        if done and not missing and not runs_again:
            plan = StagePlan(stage, "skip", "finished with this config")
        elif (shared := _shared_stage(cfg, stage, keys[stage])) is not None:
            plan = StagePlan(
                stage, "reuse", f"finished with this config in the shared run {shared.parent}", fresh=done
            )  # a stale copy of its own gives way to the shared one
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
                plan = StagePlan(
                    stage,
                    "resume",
                    "interrupted; resumes from checkpoints/last.ckpt" + (f" (step {step})" if step is not None else ""),
                )
            else:
                plan = StagePlan(stage, "run", "interrupted before it finished")
        if runs_again and plan.action == "resume":  # its checkpoint was trained on the old artifacts
            plan = StagePlan(stage, "run", f"follows {runs_again}, which runs again", fresh=True)
        if plan.action in ("run", "resume") and folder.is_symlink():  # a stage linked from another run by hand
            plan = StagePlan(
                stage, "run", f"{plan.reason}; its folder links to another run's, so it gets its own", fresh=True
            )
        if plan.action in ("run", "resume") and runs_again is None:
            runs_again = stage
        plans.append(plan)
    return plans


def missing_shared_run(cfg: DictConfig) -> str | None:
    """The note for a `shared_run` that is not a folder (e.g. an ablation study started before
    `make train-airplanes`): every stage is then made in this run, which the user should know; else None."""
    if cfg.shared_run and not Path(str(cfg.shared_run)).is_dir():
        return f"shared_run {cfg.shared_run} is not a run folder: nothing is reused, this run makes its own stages"
    return None


def format_plan(cfg: DictConfig, plans: list[StagePlan]) -> str:
    """The dry run's report: one line per stage with its action and reason."""
    run_dir = Path(cfg.runs_dir) / cfg.name
    width = max(len(p.stage) for p in plans)
    lines = [f"dry run of {run_dir} (nothing is run or written):"]
    lines += [f"  {p.stage:<{width}}  {p.action:<12}  {p.reason}" for p in plans]
    if (note := missing_shared_run(cfg)) is not None:
        lines.append(f"  note: {note}")
    return "\n".join(lines)


def run_experiment(cfg: DictConfig, stages: list[str] | None = None, console=None) -> list[StageResult]:
    """Run (or resume) every stage of an experiment; returns one result per stage."""
    console = console or Console()
    run_dir = Path(cfg.runs_dir) / cfg.name
    keys = stage_keys(cfg)
    ctx = RunContext(cfg=cfg, run_dir=run_dir, keys=keys)
    rank_zero = is_rank_zero()
    started = time.time()
    plans = {plan.stage: plan for plan in plan_stages(cfg, stages)}
    if rank_zero:
        if (note := missing_shared_run(cfg)) is not None:
            console.print(f"[yellow]{note}[/yellow]")
        # Stages that run again because an earlier one does (or their artifact is gone) are cleared before
        # any work: their checkpoints came from the old artifacts.
        for plan in plans.values():
            stage_dir = run_dir / plan.stage
            if plan.fresh and (stage_dir.exists() or stage_dir.is_symlink()):
                console.print(f"[yellow]{plan.stage}: runs again from the start ({plan.reason})[/yellow]")
                if stage_dir.is_symlink():  # a stage linked from another run: drop the link, keep that run's stage
                    stage_dir.unlink()
                else:
                    shutil.rmtree(stage_dir)
        write_run_record(run_dir, to_yaml(cfg), keys)
    selected = list(stages) if stages else list(STAGES)
    results: list[StageResult] = []
    for stage in STAGES:
        if stage not in selected:
            continue
        stage_dir = ctx.stage_dir(stage)
        state = read_state(stage_dir)
        # A rank that started beside rank zero (srun, torchrun) may still see the stale state of a stage
        # rank zero reruns from the start: it must not take it for finished.
        fresh = plans[stage].fresh and not rank_zero
        if fresh:
            state = None
        shared = _shared_stage(cfg, stage, keys[stage])
        if shared is not None and not is_done(state, keys[stage]):
            ctx.shared_dirs[stage] = shared
            state = read_state(shared)
            console.print(f"{stage}: reusing {shared}")
        if is_done(state, keys[stage]):
            results.append(
                StageResult(
                    stage, state.get("seconds", 0.0), True, state.get("metrics", {}), STAGE_SPECS[stage].main_metric
                )
            )
            continue
        if not rank_zero and stage not in TRAINING_STAGES:
            if stage == "evaluate":
                break
            state = _wait_for_stage(stage_dir, keys[stage], since=started if fresh else None)
            results.append(
                StageResult(
                    stage, state.get("seconds", 0.0), True, state.get("metrics", {}), STAGE_SPECS[stage].main_metric
                )
            )
            continue
        if rank_zero:
            if state and state.get("key") != keys[stage] and stage_dir.exists():
                console.print(f"[yellow]{stage}: config changed since the last run, starting it again[/yellow]")
                shutil.rmtree(stage_dir)
            stage_dir.mkdir(parents=True, exist_ok=True)
            atomic_write_json(
                stage_dir / "stage.json",
                {
                    "key": keys[stage],
                    "status": "running",
                    "started": datetime.datetime.now().isoformat(),
                    "sections": stage_sections(cfg, stage),
                },
            )
        console.rule(f"[bold]{stage}")
        t0 = time.perf_counter()
        metrics = STAGE_SPECS[stage].run(ctx) or {}
        seconds = time.perf_counter() - t0
        if rank_zero:
            atomic_write_json(
                stage_dir / "stage.json",
                {
                    "key": keys[stage],
                    "status": "done",
                    "seconds": seconds,
                    "finished": datetime.datetime.now().isoformat(),
                    "sections": stage_sections(cfg, stage),
                    "metrics": _jsonable(metrics),
                },
            )
        results.append(StageResult(stage, seconds, False, metrics, STAGE_SPECS[stage].main_metric))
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
        console.print(format_summary(evaluation.metrics, run_dir))
