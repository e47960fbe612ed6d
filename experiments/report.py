"""The comparison report of finished runs.

    shape-edit report RUN [RUN ...] --out report.md [--wandb offline|online|disabled]

Writes `report.md` and its PNGs into `<report stem>_files/` beside it:
- the metrics table of all runs side by side, with the paper's numbers beside ours (ShapeNet vs our
  procedural collections: the columns say which);
- loss curves of every training stage from `<run>/<stage>/csv/metrics.csv` (a shared stage is read from
  the run it was shared from) and bar plots of the main metrics (matplotlib, Agg);
- a grid of rendered reconstructions (ground truth above, reconstruction below), the demo edit (before /
  after, handles drawn) and the style transfers (A, B, handles A + style B, handles B + style A), from the
  meshes the evaluate stage wrote;
- the same table as a wandb Table in a wandb run (offline by default, under `<report stem>_files/wandb`).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from experiments.report_figures import (
    plot_loss_curves,
    plot_metrics,
    render_edit,
    render_reconstructions,
    render_transfer,
)
from experiments.report_table import load_run, markdown_table, metrics_table
from geometry.io import atomic_write_bytes


def build_report(
    run_dirs: Sequence[str | Path],
    out: str | Path = "report.md",
    wandb_mode: str = "offline",
    wandb_project: str = "latent-shape-edit",
) -> dict:
    """Write the Markdown report and its PNGs; log the table to a wandb run. Returns paths and the table."""
    if not run_dirs:
        raise ValueError("report needs at least one run folder")
    if wandb_mode not in ("offline", "online", "disabled"):
        raise ValueError(f"wandb mode must be offline, online or disabled, got {wandb_mode!r}")
    runs = [load_run(p) for p in run_dirs]
    out = Path(out)
    files = out.parent / f"{out.stem}_files"
    files.mkdir(parents=True, exist_ok=True)
    header, rows = metrics_table(runs)
    curves = plot_loss_curves(runs, files)
    metric_plot = plot_metrics(runs, files)
    renders = {
        kind: [p for p in (fn(r, files) for r in runs) if p is not None]
        for kind, fn in (("recon", render_reconstructions), ("edit", render_edit), ("transfer", render_transfer))
    }

    def rel(p: Path) -> str:
        return p.relative_to(out.parent).as_posix()

    lines = [
        "# Latent shape editing: comparison report",
        "",
        "Our numbers are on procedural collections (airplanes, chairs, tables, cars made by `datamodules/procedural`); "
        "the paper's are on ShapeNet (Tables 1 and 2, Section 4.3), so they compare methods' behaviour, not "
        "the same data. The paper's MMD is its 4096-point Chamfer rescaled to approximate 100k points; our "
        "`rescaled` row does the same toward `evaluation.cov_rescale_points` (100k in the paper preset, 30k in "
        "the cpu preset) with a coefficient estimated on our collection.",
        "",
        "## Runs",
        "",
    ]
    lines += [
        f"- **{r.name}**: `{r.path}`, collection {r.family}, preset {r.preset}, ablation {r.ablation}" for r in runs
    ]
    lines += ["", "## Metrics", "", markdown_table(header, rows), ""]
    if curves or metric_plot:
        lines += ["## Loss curves and metrics", ""]
        lines += [f"![{p.stem}]({rel(p)})" for p in curves]
        if metric_plot:
            lines += ["", f"![metrics]({rel(metric_plot)})"]
        lines.append("")
    for kind, title in (
        ("recon", "Reconstructions (truth above, ours below)"),
        ("edit", "Edits (before / after, handles drawn)"),
        ("transfer", "Style transfers"),
    ):
        if renders[kind]:
            lines += [f"## {title}", ""] + [f"![{p.stem}]({rel(p)})" for p in renders[kind]] + [""]
    markdown = "\n".join(lines)
    atomic_write_bytes(out, markdown.encode())
    pngs = [*curves, *([metric_plot] if metric_plot else []), *(p for v in renders.values() for p in v)]
    wandb_dir = _log_report_to_wandb(runs, header, rows, pngs, files, wandb_mode, wandb_project)
    return {
        "markdown": str(out),
        "files": str(files),
        "pngs": [str(p) for p in pngs],
        "header": header,
        "rows": rows,
        "wandb_dir": wandb_dir,
    }


def _log_report_to_wandb(runs, header, rows, pngs, files: Path, mode: str, project: str) -> str | None:
    if mode == "disabled":
        return None
    import os

    import wandb

    os.environ.setdefault("WANDB_SILENT", "true")
    run = wandb.init(
        project=project,
        name="report",
        job_type="report",
        group="report",
        dir=str(files),
        mode=mode,
        reinit="finish_previous",
        tags=["report", *sorted({f"collection:{r.family}" for r in runs})],
        config={"runs": [str(r.path) for r in runs]},
    )
    run.log({"report/metrics": wandb.Table(columns=header, data=rows)})
    for p in pngs:
        run.log({f"report/{p.stem}": wandb.Image(str(p))})
    run.finish()
    return str(files / "wandb")
