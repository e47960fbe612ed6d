"""Loss-weight sweeps from W&B sweep YAML (`experiments/sweep_spec.py`), run locally and offline or by
`wandb agent` online.

Locally (`shape-edit sweep SPEC [key=value ...]`): trials come from the grid (cartesian product in the
spec's order) or from seeded random sampling, at most `run_cap` of them. A base run `<sweep>-base` trains
stages 1-4 once; every trial is a run `<sweep>-<hash8>` with `shared_run=<base run>`, wandb group = the
sweep name (`logger.group`), tags `sweep:<sweep>`, so only its autoencoder and evaluation run. The results
table (every trial's parameters and main metrics, sorted by the sweep metric) is printed and written to
`<runs_dir>/<sweep>/sweep_results.md` and `.json`.

Online (`wandb sweep SPEC`, then `wandb agent <id>`): the agent runs the spec's command once per trial
with the trial's parameters as `key=value`; `--trial` runs that one trial the same way (base run trained
by the first trial that needs it) and reports the metric to the agent's wandb run.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import yaml
from omegaconf import DictConfig

from experiments.config import load_config
from experiments.results import effects_table, load_run, measure_table
from experiments.runner import run_experiment
from experiments.sweep_spec import SweepSpec, format_value, generate_trials, load_sweep_spec, trial_name
from geometry.io import atomic_write_bytes, atomic_write_json

BASE_STAGES = ["prepare", "canonicalizer", "handles", "handle_encoder"]
#: Columns of the results table besides the swept parameters and the sweep metric.
RESULT_KEYS = (
    "recon_chamfer_x100",
    "recon_refined_chamfer_x100",
    "toward_shape_kept_mean",
    "handle_noise_left_mean",
    "noise_left_mean",
    "edit_kept_median",
    "edit_lost_mean",
    "surface_follows_median",
    "full_edit_kept_median",
    "cov_percent",
    "mmd_x100",
    "segmentation_accuracy",
    "abl_handle_sensitivity_cv",
)
_AGENT_ENV = ("WANDB_RUN_ID", "WANDB_SWEEP_ID", "WANDB_SWEEP_PARAM_PATH")


def _dotlist(params: dict[str, Any]) -> list[str]:
    return [f"{k}={format_value(v)}" for k, v in params.items()]


def base_config(spec: SweepSpec, overrides: Sequence[str] = (), base_run: str | None = None) -> DictConfig:
    """Config of the base run whose stages 1-4 every trial shares."""
    items = _dotlist(spec.fixed) + list(overrides)
    if base_run is None:
        items.append(f"name={spec.name}-base")
    cfg = load_config(spec.experiment, items)
    if base_run is not None:
        path = Path(base_run)
        cfg.runs_dir, cfg.name = str(path.parent), path.name
    return cfg


def trial_config(spec: SweepSpec, params: dict[str, Any], overrides: Sequence[str], base_dir: Path) -> DictConfig:
    """One trial: fixed + swept parameters + user overrides, shared stages from base_dir, grouped by sweep."""
    items = _dotlist(spec.fixed) + _dotlist(params) + list(overrides)
    items += [f"name={trial_name(spec, params)}", f"shared_run={Path(base_dir).resolve()}", f"logger.group={spec.name}"]
    cfg = load_config(spec.experiment, items)
    tag = f"sweep:{spec.name}"
    if tag not in cfg.logger.tags:
        cfg.logger.tags.append(tag)
    return cfg


def _metrics(run_dir: Path) -> dict:
    path = run_dir / "metrics.json"
    return json.loads(path.read_text()) if path.is_file() else {}


def run_sweep(
    spec_path: str | Path,
    overrides: Sequence[str] = (),
    seed: int = 0,
    max_trials: int | None = None,
    base_run: str | None = None,
    console=None,
) -> dict:
    """Run every trial of a sweep locally; returns {"rows", "markdown", "path", "base"}."""
    from rich.console import Console

    console = console or Console()
    spec = load_sweep_spec(spec_path)
    trials = generate_trials(spec, seed=seed, max_trials=max_trials)
    base = base_config(spec, overrides, base_run)
    base_dir = Path(str(base.runs_dir)) / str(base.name)
    if base_run is None:
        console.rule(f"[bold]sweep {spec.name}: base run {base_dir} (stages 1-4)")
        run_experiment(base, stages=BASE_STAGES, console=console)
        base_dir = _stage_home(base, base_dir)
    else:
        # A given base run is only read (its config.yaml still describes its own later stages).
        check_base_run(base_dir)
    rows = []
    for i, params in enumerate(trials):
        cfg = trial_config(spec, params, overrides, base_dir)
        console.rule(f"[bold]sweep {spec.name}: trial {i + 1}/{len(trials)} {cfg.name} {params}")
        results = run_experiment(cfg, console=console)
        run_dir = Path(str(cfg.runs_dir)) / str(cfg.name)
        rows.append(_row(spec, i, params, run_dir, results))
    return write_results(spec, rows, Path(str(base.runs_dir)) / spec.name, base_dir, console)


def check_base_run(base_dir: Path) -> None:
    """Raise FileNotFoundError/ValueError unless base_dir finished stages 1-4."""
    if not (base_dir / "config.yaml").is_file():
        raise FileNotFoundError(f"--base {base_dir}: not a run folder (no config.yaml)")
    for stage in BASE_STAGES:
        path = base_dir / stage / "stage.json"
        state = json.loads(path.read_text()) if path.is_file() else {}
        if state.get("status") != "done":
            raise ValueError(f"--base {base_dir}: stage {stage} has not finished ({path}); train it first")


def _stage_home(cfg: DictConfig, run_dir: Path) -> Path:
    """The folder holding the run's stages 1-4: the run itself, or the run it shared them from."""
    if all((run_dir / s / "stage.json").is_file() for s in BASE_STAGES) or not cfg.shared_run:
        return run_dir
    return Path(str(cfg.shared_run))


def _row(spec: SweepSpec, index: int, params: dict, run_dir: Path, results) -> dict:
    metrics = _metrics(run_dir)
    shared = [r.name for r in results if r.skipped and not (run_dir / r.name / "stage.json").is_file()]
    return {
        "trial": index,
        "run": str(run_dir),
        **params,
        spec.metric_key: metrics.get(spec.metric_key),
        **{k: metrics.get(k) for k in RESULT_KEYS if k != spec.metric_key},
        "shared_stages": shared,
    }


def write_results(spec: SweepSpec, rows: list[dict], out_dir: Path, base_dir: Path, console=None) -> dict:
    """Sort by the sweep metric, write sweep_results.md/.json, print the table."""
    sign = 1 if spec.goal == "minimize" else -1

    def key(row: dict) -> float:
        v = row.get(spec.metric_key)
        return sign * v if isinstance(v, (int, float)) and math.isfinite(v) else math.inf

    ranked = sorted(rows, key=key)
    columns = ["trial", *spec.swept, spec.metric_key, *[k for k in RESULT_KEYS if k != spec.metric_key], "run"]

    def cell(v: Any) -> str:
        return f"{v:.4g}" if isinstance(v, float) else str(v)

    lines = [
        f"# Sweep {spec.name}",
        "",
        f"method {spec.method}, metric {spec.metric_name} ({spec.goal}), {len(rows)} trials, "
        f"stages 1-4 shared from {base_dir}; fixed: {spec.fixed}",
        "",
        "| " + " | ".join(columns) + " |",
        "|" + "---|" * len(columns),
    ]
    lines += ["| " + " | ".join(cell(r.get(c)) for c in columns) + " |" for r in ranked]
    figures = _trial_figures(spec, rows)
    if figures:
        lines += [
            "",
            "Every measure of the results table, one column per trial (in trial order):",
            "",
            measure_table(figures),
            "",
            f"Paired effects against trial 0 ({figures[0].title}), over the held-out shapes and draws both "
            "evaluated alike (± s.e.; bold: beyond 2 s.e.):",
            "",
            effects_table([(f, figures[0]) for f in figures[1:]]),
        ]
    markdown = "\n".join(lines) + "\n"
    out_dir.mkdir(parents=True, exist_ok=True)
    atomic_write_bytes(out_dir / "sweep_results.md", markdown.encode())
    atomic_write_json(
        out_dir / "sweep_results.json",
        {
            "sweep": spec.name,
            "method": spec.method,
            "metric": spec.metric_name,
            "goal": spec.goal,
            "base_run": str(base_dir),
            "rows": ranked,
        },
    )
    if console is not None:
        from rich.table import Table

        table = Table(title=f"sweep {spec.name} ({spec.metric_name}, {spec.goal})")
        for c in columns:
            table.add_column(c)
        for r in ranked:
            table.add_row(*[cell(r.get(c)) for c in columns])
        console.print(table)
        console.print(f"results: {out_dir / 'sweep_results.md'}")
    return {"rows": ranked, "markdown": markdown, "path": str(out_dir / "sweep_results.md"), "base": str(base_dir)}


def _trial_figures(spec: SweepSpec, rows: list[dict]) -> list:
    """The finished trials' figures in trial order, titled by their swept values."""
    figures = []
    for row in sorted(rows, key=lambda r: r["trial"]):
        try:
            title = ", ".join(f"{format_value(row.get(k))}" for k in spec.swept) or f"trial {row['trial']}"
            figures.append(load_run(Path(row["run"]), f"{row['trial']}: {title}"))
        except FileNotFoundError:
            continue
    return figures


def parse_trial_args(args: Sequence[str]) -> tuple[str | None, list[str]]:
    """`[EXPERIMENT.yaml] key=value ...` (what `wandb agent` passes) -> (experiment or None, overrides)."""
    args = list(args)
    experiment = args.pop(0) if args and args[0].endswith((".yaml", ".yml")) and "=" not in args[0] else None
    return experiment, [a.lstrip("-") for a in args]


def run_trial(spec_path: str | Path, args: Sequence[str], console=None) -> dict:
    """One trial as `wandb agent` runs it: the swept keys among args are the trial's parameters, the rest are
    overrides. The base run is trained first when missing. Under an agent the sweep metric is logged to
    the agent's wandb run."""
    from rich.console import Console

    console = console or Console()
    spec = load_sweep_spec(spec_path)
    experiment, items = parse_trial_args(args)
    if experiment is not None:
        spec.experiment = Path(experiment)
    params, overrides = {}, []
    for item in items:
        key, _, value = item.partition("=")
        if key in spec.swept:
            params[key] = yaml.safe_load(value)
        elif key not in spec.fixed:
            overrides.append(item)
    agent_env = {k: os.environ.pop(k) for k in _AGENT_ENV if k in os.environ}
    try:
        # The stage runs must not attach to the agent's run; they get their own ids and the sweep's group.
        base = base_config(spec, overrides)
        base_dir = Path(str(base.runs_dir)) / str(base.name)
        run_experiment(base, stages=BASE_STAGES, console=console)
        base_dir = _stage_home(base, base_dir)
        cfg = trial_config(spec, params, overrides, base_dir)
        results = run_experiment(cfg, console=console)
    finally:
        os.environ.update(agent_env)
    run_dir = Path(str(cfg.runs_dir)) / str(cfg.name)
    row = _row(spec, 0, params, run_dir, results)
    if agent_env.get("WANDB_SWEEP_ID"):
        import wandb

        run = wandb.init(config=params)
        run.log(
            {
                f"eval/{k}": v
                for k, v in _metrics(run_dir).items()
                if isinstance(v, (int, float)) and not isinstance(v, bool)
            }
        )
        run.finish()
    return row
