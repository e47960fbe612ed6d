"""`shape-edit ladder | ablations | sweep | report | results`: the analysis subcommands (registered by
experiments/cli.py).

    shape-edit ladder experiments/airplanes.yaml [key=value ...] [--seeds 0,1] [--rows 0,3] [--table-only] [--doc F]
    shape-edit ablations experiments/airplanes.yaml [key=value ...] [--only no_residual,no_d]
    shape-edit sweep experiments/sweeps/airplanes_lambdas.yaml [key=value ...] [--seed 0] [--max-trials N] [--base RUN]
    shape-edit sweep --trial SPEC [EXPERIMENT.yaml] key=value ...     (what `wandb agent` runs per trial)
    shape-edit report RUN [RUN ...] --out report.md [--wandb offline|online|disabled]
    shape-edit results [--readme README.md]
    shape-edit compare-weights RUN_A RUN_B [--stages canonicalizer,handle_encoder,autoencoder]
"""

from __future__ import annotations

import argparse

from experiments.ablations import run_ablations
from experiments.ladder import run_ladder
from experiments.report import build_report
from experiments.results import update_results
from experiments.sweep import run_sweep, run_trial
from experiments.weight_diff import TRAINED_STAGES, compare_runs, format_diffs


def _cmd_ablations(args: argparse.Namespace) -> int:
    only = [s.strip() for s in args.only.split(",") if s.strip()] if args.only else None
    run_ablations(args.config, args.overrides, only=only)
    return 0


def _integers(text: str | None, what: str) -> list[int] | None:
    if text is None:
        return None
    try:
        return [int(s) for s in text.split(",") if s.strip()]
    except ValueError:
        raise ValueError(f"{what} must be comma-separated integers, got {text!r}") from None


def _cmd_ladder(args: argparse.Namespace) -> int:
    run_ladder(
        args.config,
        args.overrides,
        seeds=_integers(args.seeds, "--seeds") or [0],
        rows=_integers(args.rows, "--rows"),
        table_only=args.table_only,
        doc=args.doc,
    )
    return 0


def _cmd_results(args: argparse.Namespace) -> int:
    from rich.console import Console

    console = Console()
    console.print(update_results(args.readme, console=console))
    console.print(f"wrote the results table into {args.readme}")
    return 0


def _cmd_sweep(args: argparse.Namespace) -> int:
    if args.trial:
        run_trial(args.spec, args.overrides)
        return 0
    if args.max_trials is not None and args.max_trials < 1:
        raise ValueError(f"--max-trials must be >= 1, got {args.max_trials}")
    run_sweep(args.spec, args.overrides, seed=args.seed, max_trials=args.max_trials, base_run=args.base)
    return 0


def _cmd_report(args: argparse.Namespace) -> int:
    result = build_report(args.runs, args.out, wandb_mode=args.wandb)
    print(f"report: {result['markdown']} ({len(result['pngs'])} images in {result['files']})")
    if result["wandb_dir"]:
        print(f"wandb run: {result['wandb_dir']} (upload with `wandb sync`)")
    return 0


def _cmd_compare_weights(args: argparse.Namespace) -> int:
    stages = [s.strip() for s in args.stages.split(",") if s.strip()]
    diffs = compare_runs(args.run_a, args.run_b, stages)
    print(format_diffs(diffs))
    return 0 if all(d.identical for d in diffs) else 1


def register(subparsers) -> None:
    """Add the `ladder`, `ablations`, `sweep`, `report`, `results` and `compare-weights` subcommands (each sets
    `func`)."""
    p = subparsers.add_parser(
        "ladder", help="from preset paper-small to cpu, one variant per row, same stages and steps"
    )
    p.add_argument("config", help="experiment YAML")
    p.add_argument("overrides", nargs="*", help="key=value overrides (or +<config file>) for every row")
    p.add_argument("--seeds", default=None, help="comma-separated seeds (default 0); each seed its own chain of rows")
    p.add_argument("--rows", default=None, help="comma-separated row indices to train (default: all)")
    p.add_argument("--table-only", action="store_true", dest="table_only", help="write the table of the finished rows")
    p.add_argument("--doc", default=None, help="also write the table as this study file (docs/experiments/ladder.md)")
    p.set_defaults(func=_cmd_ladder)

    p = subparsers.add_parser("results", help="fill the README's results table from the runs' metrics.json")
    p.add_argument("--readme", default="README.md", help="the file holding the results block")
    p.set_defaults(func=_cmd_results)

    p = subparsers.add_parser("ablations", help="the full model and the paper's four ablations, sharing stages 1-4")
    p.add_argument("config", help="experiment YAML")
    p.add_argument("overrides", nargs="*", help="key=value overrides for all five runs")
    p.add_argument(
        "--only", default=None, help="comma-separated ablations besides the full run (no_residual,no_ind,no_spen,no_d)"
    )
    p.set_defaults(func=_cmd_ablations)

    p = subparsers.add_parser("sweep", help="run a W&B sweep spec locally and offline (stages 1-4 shared)")
    p.add_argument("spec", help="sweep YAML in W&B's format")
    p.add_argument(
        "overrides", nargs="*", help="key=value overrides for every trial (with --trial: the trial's arguments)"
    )
    p.add_argument("--seed", type=int, default=0, help="seed of random search")
    p.add_argument("--max-trials", type=int, default=None, help="cap below the spec's run_cap")
    p.add_argument("--base", default=None, help="an existing run folder whose stages 1-4 the trials reuse")
    p.add_argument("--trial", action="store_true", help="run one trial from key=value arguments (wandb agent)")
    p.set_defaults(func=_cmd_sweep)

    p = subparsers.add_parser("report", help="Markdown + PNG comparison report of finished runs")
    p.add_argument("runs", nargs="+", help="run folders")
    p.add_argument("--out", default="report.md", help="Markdown file to write (PNGs go to <stem>_files/)")
    p.add_argument(
        "--wandb",
        default="offline",
        choices=("offline", "online", "disabled"),
        help="also log the table and images to a wandb run",
    )
    p.set_defaults(func=_cmd_report)

    p = subparsers.add_parser(
        "compare-weights", help="largest difference of two runs' checkpoint tensors per stage (exit 1 if any differ)"
    )
    p.add_argument("run_a", help="run folder")
    p.add_argument("run_b", help="run folder")
    p.add_argument("--stages", default=",".join(TRAINED_STAGES), help="comma-separated stages to compare")
    p.set_defaults(func=_cmd_compare_weights)
