"""The paper's four ablations beside the full model (Section 4.2, Fig. "Ablation"), as five runs sharing
stages 1-4.

    shape-edit ablations experiments/airplanes.yaml [key=value ...] [--only no_residual,no_d]

Run 1 is the full model under the experiment's own name (so a finished `make train-airplanes` run is
reused as is); runs 2-5 are named `<name>-<ablation>`, set `ablation=<ablation>`, the ablation's loss
switch, and `shared_run=<full run folder>`, so prepare, canonicalizer, handles and handle encoder (whose
config hashes do not depend on the losses) are taken from the full run and only the autoencoder and the
evaluation run again. Every run is tagged `ablation:<name>` (runner) and `ablation-study:<name>`.
The evaluation of each run includes the ablation measures (experiments/protocols/ablation_measures.py);
`<runs_dir>/<name>-ablations/ablations.md` and `.json` tabulate them for the five runs. An ablation the full
run already is (its switch already off in the config, e.g. L_d in the cpu preset) is not run again: the
table says so under its rows.

`make ablations-airplanes` holds every run to the same number of autoencoder steps
(experiments/configs/studies/ablations-airplanes.yaml).
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path

from omegaconf import DictConfig, OmegaConf

from experiments.config import load_config
from experiments.protocols.ablation_measures import ABLATION_COLUMNS
from experiments.protocols.latent_properties import paired_difference
from experiments.results import effects_table, load_run, measure_table
from experiments.runner import run_experiment
from geometry.io import atomic_write_bytes, atomic_write_json

#: Ablation name -> the overrides that make it (paper order: no residual, no L_ind, no L_spen, no L_d). Each
#: name is `no_<x>` for the loss switch `losses.use_<x>` and the logged term `loss_<x>`.
ABLATIONS: dict[str, dict[str, object]] = {
    "full": {},
    "no_residual": {"losses.use_residual": False},
    "no_ind": {"losses.use_ind": False},
    "no_spen": {"losses.use_spen": False},
    "no_d": {"losses.use_d": False},
}


def _fmt_value(value: object) -> str:
    return str(value).lower() if isinstance(value, bool) else str(value)


def already_ablated(cfg: DictConfig) -> dict[str, str]:
    """{ablation: why} for the ablations the config's own full run already is (every switch of the ablation
    already holds in it, e.g. `losses.use_d=false` in the preset): such a run would repeat the full one."""
    out = {}
    for name, switches in ABLATIONS.items():
        if switches and all(OmegaConf.select(cfg, k) == v for k, v in switches.items()):
            out[name] = "the full run already has " + ", ".join(f"{k}={_fmt_value(v)}" for k, v in switches.items())
    return out


def ablation_configs(
    yaml_path: str | Path, overrides: Sequence[str] = (), only: Sequence[str] | None = None
) -> list[tuple[str, DictConfig]]:
    """The (ablation name, config) pairs, full model first: five, less those the full run already is
    (`already_ablated`).

    only: a subset of ABLATIONS' names (the full run is always built: the others share its stages).
    Raises ValueError naming an unknown ablation.
    """
    unknown = [n for n in (only or []) if n not in ABLATIONS]
    if unknown:
        raise ValueError(f"unknown ablation(s) {unknown}; available: {', '.join(ABLATIONS)}")
    base = load_config(yaml_path, list(overrides))
    base_name = str(base.name)
    full_dir = (Path(str(base.runs_dir)) / base_name).resolve()
    study_tag = f"ablation-study:{base_name}"
    same_as_full = already_ablated(base)
    out = []
    for name, switches in ABLATIONS.items():
        if (only and name not in only and name != "full") or name in same_as_full:
            continue
        items = list(overrides)
        if name == "full":
            items += ["ablation=full"]
        else:
            items += [f"name={base_name}-{name}", f"ablation={name}", f"shared_run={full_dir}"]
            items += [f"{k}={_fmt_value(v)}" for k, v in switches.items()]
        cfg = load_config(yaml_path, items)
        if study_tag not in cfg.logger.tags:
            cfg.logger.tags.append(study_tag)
        out.append((name, cfg))
    return out


def run_ablations(
    yaml_path: str | Path, overrides: Sequence[str] = (), only: Sequence[str] | None = None, console=None
) -> dict:
    """Run (or resume) the five runs, then write and return the ablation table."""
    from rich.console import Console

    console = console or Console()
    configs = ablation_configs(yaml_path, overrides, only)
    not_run = {name: why for name, why in already_ablated(configs[0][1]).items() if not only or name in only}
    for name, why in not_run.items():
        console.print(f"ablation {name}: not run, {why}")
    run_dirs = []
    for name, cfg in configs:
        console.rule(f"[bold]ablation {name}: run {cfg.name}")
        run_experiment(cfg, console=console)
        run_dirs.append((name, Path(str(cfg.runs_dir)) / str(cfg.name)))
    base = configs[0][1]
    out_dir = Path(str(base.runs_dir)) / f"{base.name}-ablations"
    table = write_ablation_table(run_dirs, out_dir, not_run)
    console.print(table["markdown"])
    console.print(f"ablation table: {out_dir / 'ablations.md'}")
    return table


def _load_metrics(run_dir: Path) -> dict:
    path = Path(run_dir) / "metrics.json"
    if not path.is_file():
        raise FileNotFoundError(f"{path} missing: the run {run_dir} has not finished its evaluate stage")
    return json.loads(path.read_text())


#: Per-draw measures in each run's evaluate/details.json, compared with the full run draw by draw: every run of a
#: study is evaluated with the same seed, so the draws (shape, shift; shape, step; pair) are the same.
#: (details key, value in each draw, column title)
PAIRED_COLUMNS = [
    ("edit_draws", "kept", "edit kept - full, paired over the draws (+- s.e.)"),
    ("topology_draws", "changed", "topology changes - full, paired over the steps"),
    ("locality_draws", "far_share", "small step's change away from its handle - full, paired over the steps"),
    ("swap_draws", "handle_share", "handles' share of a swap - full, paired over the swaps"),
    ("style_draws", "style_shift", "style shift under a handle warp - full, paired over the warps"),
    ("style_draws", "style_share", "style's share of a warped shape's change - full, paired over the warps"),
]


def _load_draws(run_dir: Path) -> dict:
    path = Path(run_dir) / "evaluate" / "details.json"
    if not path.is_file():
        return {}
    details = json.loads(path.read_text())
    return {key: details[key] for key, _, _ in PAIRED_COLUMNS if key in details}


def _paired_column(key: str, value: str) -> str:
    """A table row's key for the paired column of `value` in the `key` draws (one set of draws, e.g. the warps'
    `style_draws`, can feed several columns)."""
    return f"{key}_{value}_vs_full"


def _paired_vs_full(draws: dict, name: str, key: str, value: str) -> list[float] | None:
    """[mean, s.e.] of this run's draws minus the full run's over the same draws; None where either run
    lacks them (evaluated before they were recorded) or they are not the same draws."""
    full, own = draws.get("full", {}).get(key), draws.get(name, {}).get(key)
    if name == "full" or not full or not own:
        return None
    try:
        return list(paired_difference(own, full, value))
    except ValueError:
        return None


def _paired_cell(value: list[float] | None, name: str) -> str:
    if name == "full":
        return "(reference)"
    return "n/a" if value is None else f"{value[0]:+.4f} +- {value[1]:.4f}"


def _cell(value: object) -> str:
    if isinstance(value, bool) or value is None:
        return "n/a" if value is None else str(value)
    if isinstance(value, (int, float)):
        return f"{value:.4g}"
    return str(value)


def _learned_measures(runs: Sequence[tuple[str, Path]]) -> list[str]:
    """The results table's measures for every run, and each ablation paired against the full run (lines)."""
    figures = {name: load_run(run_dir, name) for name, run_dir in runs}
    full = figures.get("full")
    lines = [
        "The measures through the paper's projection (experiments/results.py), one column per run:",
        "",
        measure_table(list(figures.values())),
        "",
    ]
    if full is not None and len(figures) > 1:
        lines += [
            "Each ablation paired against the full run over the held-out shapes and draws both evaluated alike "
            "(ablation minus full, ± s.e.; bold: beyond 2 s.e.):",
            "",
            effects_table([(f, full) for name, f in figures.items() if name != "full"]),
            "",
        ]
    return lines


def write_ablation_table(
    runs: Sequence[tuple[str, Path]], out_dir: Path, not_run: dict[str, str] | None = None
) -> dict:
    """Markdown + JSON table of the ablation measures of finished runs: rows = runs, columns = measures.

    not_run: {ablation: why} listed under the table (ablations the full run already is)."""
    not_run = dict(not_run or {})
    rows = []
    for name, run_dir in runs:
        metrics = _load_metrics(run_dir)
        rows.append(
            {"ablation": name, "run": str(run_dir), **{key: metrics.get(key) for key, _, _ in ABLATION_COLUMNS}}
        )
    draws = {name: _load_draws(run_dir) for name, run_dir in runs}
    for row in rows:
        for key, value, _ in PAIRED_COLUMNS:
            row[_paired_column(key, value)] = _paired_vs_full(draws, row["ablation"], key, value)
    header = (
        ["ablation"]
        + [f"{title} ({better})" if better != "-" else title for _, title, better in ABLATION_COLUMNS]
        + [title for _, _, title in PAIRED_COLUMNS]
    )
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for row in rows:
        cells = [row["ablation"]] + [_cell(row[k]) for k, _, _ in ABLATION_COLUMNS]
        cells += [_paired_cell(row[_paired_column(key, value)], row["ablation"]) for key, value, _ in PAIRED_COLUMNS]
        lines.append("| " + " | ".join(cells) + " |")
    markdown = "\n".join(
        [
            "# Ablations",
            "",
            "Five runs sharing stages 1-4; measures from each run's evaluate stage "
            "(definitions in experiments/protocols/ablation_measures.py).",
            "",
            *lines,
            "",
            *[f"Not run: {name} ({why})." for name, why in not_run.items()],
            *([""] if not_run else []),
            *_learned_measures(runs),
        ]
    )
    out_dir.mkdir(parents=True, exist_ok=True)
    atomic_write_bytes(out_dir / "ablations.md", markdown.encode())
    payload = {
        "columns": [{"key": k, "title": t, "better": b} for k, t, b in ABLATION_COLUMNS],
        "rows": rows,
        "not_run": not_run,
    }
    atomic_write_json(out_dir / "ablations.json", payload)
    return {"markdown": markdown, "rows": rows, "path": str(out_dir / "ablations.md")}
