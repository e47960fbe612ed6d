"""`shape-edit`: prepare data, train the staged pipeline, evaluate and edit shapes.

    shape-edit prepare experiments/airplanes.yaml [key=value ...]
    shape-edit config  experiments/airplanes.yaml [key=value ...]   (print the resolved config)
    shape-edit train   experiments/airplanes.yaml [key=value ...] [--dry-run]
    shape-edit evaluate runs/airplanes
    shape-edit handles|edit|transfer|variations|segment RUN ...
    shape-edit editor RUN            (the browser editor on 127.0.0.1)

Exit status: 0 on success, 1 when some shapes failed under `--strict` or a stage failed, 2 for bad
input (a config, a path or a value that cannot be used; the message names it).
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from callbacks.nan_guard import NonFiniteLossError
from datamodules.prepare import PrepareError, prepare_collection
from experiments import analysis_commands, edit_commands, editor_command
from experiments.config import ConfigError, load_config, to_yaml
from experiments.evaluation import evaluate_run
from experiments.runner import STAGES, format_plan, plan_stages, run_experiment
from experiments.summary import format_summary


def tune_allocator() -> None:
    """Keep freed memory in glibc's heap instead of returning it to the OS.

    Training allocates and frees the same large activation tensors every step; with glibc's defaults each
    of them is a fresh mmap and pays its page faults again, which slows every training step on CPU
    (docs/experiments/benchmarks.md).
    """
    import ctypes

    try:
        libc = ctypes.CDLL("libc.so.6")
    except OSError:  # not glibc: nothing to tune
        return
    m_trim_threshold, m_top_pad, m_mmap_threshold = -1, -2, -3
    libc.mallopt(m_mmap_threshold, 1 << 30)
    libc.mallopt(m_trim_threshold, 2**31 - 1)
    libc.mallopt(m_top_pad, 1 << 30)


def _setup_environment() -> None:
    tune_allocator()
    # Offline by default: no account or network needed; `wandb sync` uploads later.
    os.environ.setdefault("WANDB_MODE", "offline")
    os.environ.setdefault("WANDB_SILENT", "true")
    os.environ.setdefault("WANDB_CONSOLE", "off")


def _cmd_prepare(args: argparse.Namespace) -> int:
    cfg = load_config(args.config, args.overrides)
    from omegaconf import OmegaConf

    collection = prepare_collection(OmegaConf.to_object(cfg.data), progress=True)
    print(f"prepared collection: {collection.root}")
    print(f"  shapes ready: {len(collection.shape_ids)} (prepared now: {collection.n_prepared_now})")
    if collection.ignored:
        print(f"  {collection.ignored} (listed in {Path(collection.root) / 'failures.json'})")
    if collection.failures:
        print(f"  failed: {len(collection.failures)} (listed in {Path(collection.root) / 'failures.json'})")
        for item, reason in collection.failures:
            print(f"    {item}: {reason}")
    if args.strict and collection.failures:
        return 1
    return 0 if collection.shape_ids else 1


def _cmd_config(args: argparse.Namespace) -> int:
    print(to_yaml(load_config(args.config, args.overrides)), end="")
    return 0


def _cmd_train(args: argparse.Namespace) -> int:
    cfg = load_config(args.config, args.overrides)
    stages = None
    if args.stages:
        stages = [s.strip() for s in args.stages.split(",") if s.strip()]
        bad = [s for s in stages if s not in STAGES]
        if bad:
            raise ValueError(f"unknown stage(s) {bad}; stages are {', '.join(STAGES)}")
    if args.dry_run:
        print(format_plan(cfg, plan_stages(cfg, stages)))
        return 0
    run_experiment(cfg, stages=stages)
    return 0


def _cmd_evaluate(args: argparse.Namespace) -> int:
    run = Path(args.run)
    if not (run / "config.yaml").is_file():
        raise FileNotFoundError(f"{run}: not a run folder (no config.yaml)")
    cfg = load_config(run / "config.yaml", args.overrides)
    metrics = evaluate_run(run, cfg)
    print(format_summary(metrics, run))
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="shape-edit", description=__doc__.split("\n\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("prepare", help="normalise shapes and cache their SDF samples")
    p.add_argument("config", help="experiment YAML")
    p.add_argument("overrides", nargs="*", help="key=value overrides")
    p.add_argument("--strict", action="store_true", help="fail (exit 1) if any shape fails")
    p.set_defaults(func=_cmd_prepare)

    p = sub.add_parser("config", help="print the resolved config (defaults <- preset <- YAML <- overrides)")
    p.add_argument("config", help="experiment YAML")
    p.add_argument("overrides", nargs="*", help="key=value overrides")
    p.set_defaults(func=_cmd_config)

    p = sub.add_parser("train", help="run (or resume) every stage of an experiment")
    p.add_argument("config", help="experiment YAML")
    p.add_argument("overrides", nargs="*", help="key=value overrides")
    p.add_argument("--stages", default=None, help="comma-separated subset of stages to run")
    p.add_argument(
        "--dry-run",
        action="store_true",
        dest="dry_run",
        help="print which stages would run, resume or be skipped and why; run and write nothing",
    )
    p.set_defaults(func=_cmd_train)

    p = sub.add_parser("evaluate", help="evaluate a trained run (writes evaluate/metrics.json)")
    p.add_argument("run", help="run folder")
    p.add_argument("overrides", nargs="*", help="key=value overrides of the evaluation section")
    p.set_defaults(func=_cmd_evaluate)

    edit_commands.register(sub)
    editor_command.register(sub)
    analysis_commands.register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    _setup_environment()
    parser = build_parser()
    args = parser.parse_args(argv)

    try:
        return int(args.func(args) or 0)
    except (ConfigError, ValueError, FileNotFoundError) as exc:
        print(f"shape-edit {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except RuntimeError as exc:
        if not isinstance(exc, (PrepareError, NonFiniteLossError)):
            raise
        print(f"shape-edit {args.command}: failed: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt as exc:
        print(f"shape-edit {args.command}: interrupted: {exc}", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
