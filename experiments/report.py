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

import csv
import json
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from geometry.io import atomic_write_bytes
from geometry.render import render_mesh, save_png

TRAINING_STAGES = ("canonicalizer", "handle_encoder", "autoencoder")

#: (metric key, label, format) of the report's table, in order; "%" formats a fraction as percent.
REPORT_METRICS: list[tuple[str, str, str]] = [
    ("recon_chamfer_x100", "reconstruction Chamfer x100 (held out)", "f"),
    ("recon_refined_chamfer_x100", "  from refined latents (fitted to the shape's samples)", "f"),
    ("floor_chamfer_x100", "  sampling floor (same points)", "f"),
    ("retrieval_chamfer_x100", "  retrieval baseline (nearest training shape)", "f"),
    ("recon_hausdorff_x100", "reconstruction Hausdorff x100 (held out, MeshLab)", "f"),
    ("floor_hausdorff_x100", "  sampling floor (same points)", "f"),
    ("toward_shape_kept_mean", "toward a shape (handles 0.3 of the way to another's): kept, mean", "f"),
    ("handle_noise_left_mean", "handle noise U[-0.03, 0.03] left after one projection, mean", "f"),
    ("noise_left_mean", "SDF noise left after one re-projection, mean", "%"),
    ("noise_left_median", "noise left, median", "%"),
    ("edit_kept_median", "edit kept (random shifts, baseline-corrected), median", "f"),
    ("edit_base_error_median", "  base re-encoding error / shift, median", "f"),
    ("unique_edit_kept_median", "edit kept, most unique shapes", "f"),
    ("common_edit_kept_median", "edit kept, least unique shapes", "f"),
    ("uniqueness_kept_gap", "  gap of the means, least minus most unique (s.e. below)", "f"),
    ("uniqueness_kept_gap_se", "  standard error of that gap", "f"),
    ("unique_outward_kept_mean", "most unique shapes: a shift away from the mean handles, kept", "f"),
    ("unique_inward_kept_mean", "most unique shapes: a shift toward the mean handles, kept", "f"),
    ("unique_boundary_gap", "  toward minus away, paired (s.e. below)", "f"),
    ("unique_boundary_gap_se", "  standard error of that gap", "f"),
    ("edit_lost_mean", "edit lost (paper's measure, random shifts), mean", "%"),
    ("unique_edit_lost_mean", "edit lost, most unique shapes", "%"),
    ("common_edit_lost_mean", "edit lost, least unique shapes", "%"),
    ("uniqueness_lost_gap", "  gap of the means, most minus least unique (s.e. below)", "f"),
    ("uniqueness_lost_gap_se", "  standard error of that gap", "f"),
    (
        "surface_follows_median",
        "surface follows a moved handle (x the move), median; by construction under the warp",
        "f",
    ),
    ("full_edit_kept_median", "learned propagation, full 0.2 edit: fraction kept, median", "f"),
    ("full_edit_mirror_ratio_median", "  mirrored handle / edited, median", "f"),
    ("asymmetric_stretched_tip", "asymmetric input (x > 0 stretched 15%): stretched tip's share read", "f"),
    ("asymmetric_other_tip", "  the other tip's share (0: read as asymmetric)", "f"),
    ("full_edit_with_fit_kept_median", "editor with fit (10 steps): full edit kept, median", "f"),
    ("full_edit_with_fit_mirror_ratio_median", "  mirrored handle / edited, median", "f"),
    ("full_edit_with_mirror_kept_median", "editor with mirror: full edit kept, median", "f"),
    ("full_edit_with_mirror_mirror_ratio_median", "  mirrored handle / edited, median (by construction)", "f"),
    ("full_edit_pinned_kept_median", "editor pinned: full edit kept, median", "f"),
    ("full_edit_pinned_mirror_ratio_median", "  mirrored handle / edited, median", "f"),
    ("canonical_extent_x_correlation", "canonical outermost handle x vs half width: correlation", "f"),
    ("canonical_extent_x_slope", "  slope", "f"),
    ("encoder_translation_response", "handle encoder: response to a 0.08 translation", "f"),
    ("encoder_stretch_response", "handle encoder: response to a 15% width stretch", "f"),
    ("encoder_warp_read", "handle encoder: share of per-handle warps U[-0.1, 0.1] read", "f"),
    ("cov_percent", "COV % (variations)", "f1"),
    ("mmd_x100", "MMD x100, 4096 points", "f"),
    ("mmd_x100_rescaled", "MMD x100, rescaled to evaluation.cov_rescale_points", "f"),
    ("cov_floor_x100", "  4096-point sampling floor", "f"),
    ("noedit_cov_percent", "COV % no edit (A reconstructed)", "f1"),
    ("noedit_mmd_x100", "MMD x100 no edit, 4096 points", "f"),
    ("gtA_cov_percent", "COV % ground-truth A", "f1"),
    ("gtA_mmd_x100", "MMD x100 ground-truth A, 4096 points", "f"),
    ("segmentation_accuracy", "segmentation point accuracy", "%"),
    ("segmentation_miou", "segmentation mean IoU (BAE-Net)", "f"),
    ("abl_handle_sensitivity", "dSDF per unit handle step", "f"),
    ("abl_handle_sensitivity_cv", "  spread across handles (CV)", "f"),
    ("abl_style_sensitivity", "dSDF per unit style step", "f"),
    ("abl_edit_output_change", "output change of a 0.1 handle edit", "f"),
    ("abl_edit_shortfall", "edit shortfall", "%"),
    ("abl_edit_collateral", "edit change away from / at the moved handles", "f"),
    ("abl_handle_sensitivity_p95_median", "dSDF per single step: p95 / median", "f"),
    ("abl_topology_changes", "topology changes per small handle step", "%"),
    ("abl_swap_handle_error", "swap: handle error (relative)", "f"),
    ("abl_swap_style_error", "swap: style error (relative)", "f"),
    ("abl_swap_handle_share", "swap: handles' share of the change", "f"),
    ("evaluation_seconds", "evaluation time (s)", "f0"),
]

#: The paper's numbers (ShapeNet), per metric key and class; fractions for "%" metrics.
PAPER: dict[str, dict[str, float]] = {
    "noise_left_mean": {"chair": 0.595},
    "noise_left_median": {"chair": 0.562},
    "unique_edit_lost_mean": {"chair": 0.75},
    "common_edit_lost_mean": {"chair": 0.58},
    "cov_percent": {"chair": 52.3, "car": 60.1, "table": 44.0},
    "mmd_x100_rescaled": {"chair": 4.20, "car": 2.53, "table": 3.99},
    "segmentation_accuracy": {"airplane": 0.675, "chair": 0.657, "table": 0.738},
}


@dataclass
class RunInfo:
    """A finished run as the report sees it."""

    path: Path
    name: str
    family: str
    preset: str
    ablation: str
    config: dict
    metrics: dict
    details: dict = field(default_factory=dict)

    @property
    def cls(self) -> str:
        """'airplane', 'chair', 'table', 'car' (singular family) or the collection name."""
        return self.family[:-1] if self.family.endswith("s") else self.family


def load_run(run_dir: str | Path) -> RunInfo:
    """Read config.yaml, metrics.json and evaluate/details.json of a run; FileNotFoundError names what is missing."""
    import yaml

    path = Path(run_dir)
    cfg_path, metrics_path = path / "config.yaml", path / "metrics.json"
    if not cfg_path.is_file():
        raise FileNotFoundError(f"{path}: not a run folder (no config.yaml)")
    if not metrics_path.is_file():
        raise FileNotFoundError(f"{path}: no metrics.json; run its evaluate stage first (`shape-edit evaluate {path}`)")
    config = yaml.safe_load(cfg_path.read_text()) or {}
    data = config.get("data", {})
    family = (
        data.get("family") if data.get("source", "procedural") == "procedural" else Path(str(data.get("root"))).name
    )
    details_path = path / "evaluate" / "details.json"
    details = json.loads(details_path.read_text()) if details_path.is_file() else {}
    return RunInfo(
        path=path,
        name=str(config.get("name", path.name)),
        family=str(family),
        preset=str(config.get("preset")),
        ablation=str(config.get("ablation", "full")),
        config=config,
        metrics=json.loads(metrics_path.read_text()),
        details=details,
    )


def _fmt(value: Any, kind: str) -> str:
    if not isinstance(value, (int, float)) or isinstance(value, bool):
        return "n/a" if value is None else str(value)
    if not math.isfinite(value):
        return "nan"
    if kind == "%":
        return f"{100 * value:.1f}%"
    if kind == "f1":
        return f"{value:.1f}"
    if kind == "f0":
        return f"{value:.0f}"
    return f"{value:.3f}"


def metrics_table(runs: Sequence[RunInfo]) -> tuple[list[str], list[list[str]]]:
    """Header and rows: metric | each run (procedural) | the paper (ShapeNet) for the runs' classes."""
    classes = sorted({r.cls for r in runs})
    header = ["metric"] + [f"{r.name} (procedural {r.family}, {r.preset}, {r.ablation})" for r in runs]
    header.append("paper (ShapeNet " + "/".join(classes) + ")")
    rows = []
    for key, label, kind in REPORT_METRICS:
        if not any(key in r.metrics for r in runs) and key not in PAPER:
            continue
        paper = PAPER.get(key, {})
        if paper:
            shown = {c: v for c, v in paper.items() if c in classes} or paper
            paper_cell = ", ".join(f"{_fmt(v, kind)} ({c})" for c, v in shown.items())
        else:
            paper_cell = ""
        rows.append([label] + [_fmt(r.metrics.get(key), kind) for r in runs] + [paper_cell])
    return header, rows


def _markdown_table(header: list[str], rows: list[list[str]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(lines)


# ------------------------------------------------------------------------------------------------ curves
def read_csv_log(path: Path) -> dict[str, list[tuple[float, float]]]:
    """Lightning CSVLogger metrics.csv -> {column: [(step, value), ...]} for the non-empty cells."""
    series: dict[str, list[tuple[float, float]]] = {}
    with open(path, newline="") as fh:
        for row in csv.DictReader(fh):
            step = row.get("step")
            if step in (None, ""):
                continue
            for key, value in row.items():
                if key in ("step", "epoch") or value in (None, ""):
                    continue
                try:
                    series.setdefault(key, []).append((float(step), float(value)))
                except ValueError:
                    continue
    return series


def stage_csv(run: RunInfo, stage: str) -> Path | None:
    """The stage's CSV log: in the run folder, or in the run it shared the stage from."""
    own = run.path / stage / "csv" / "metrics.csv"
    if own.is_file():
        return own
    shared = run.config.get("shared_run")
    if shared:
        other = Path(shared) / stage / "csv" / "metrics.csv"
        if other.is_file():
            return other
    return None


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save_log_plot(plt, fig, ax, title: str, path: Path) -> Path:
    """Log-scale loss axes against steps, titled, saved as PNG and closed."""
    ax.set_yscale("log")
    ax.set_xlabel("step")
    ax.set_ylabel("loss")
    ax.set_title(title)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def plot_loss_curves(runs: Sequence[RunInfo], out_dir: Path) -> list[Path]:
    """`loss_<stage>.png` (every run's train/val loss per stage) and `terms_<run>.png` (autoencoder terms)."""
    plt = _pyplot()
    written = []
    for stage in TRAINING_STAGES:
        logs = [(r, stage_csv(r, stage)) for r in runs]
        logs = [(r, p) for r, p in logs if p is not None]
        if not logs:
            continue
        fig, ax = plt.subplots(figsize=(7, 4))
        plotted = False
        for r, p in logs:
            series = read_csv_log(p)
            for key, style in (("train/loss", "-"), ("val/loss", "--")):
                pts = series.get(key) or series.get(f"{key}_epoch")
                if pts:
                    x, y = zip(*pts)
                    ax.plot(x, y, style, label=f"{r.name} {key}")
                    plotted = True
        if not plotted:
            plt.close(fig)
            continue
        written.append(_save_log_plot(plt, fig, ax, f"{stage} loss", out_dir / f"loss_{stage}.png"))
    for r in runs:
        p = stage_csv(r, "autoencoder")
        if p is None:
            continue
        series = read_csv_log(p)
        terms = sorted(k for k in series if k.startswith("train/loss_"))
        if not terms:
            continue
        fig, ax = plt.subplots(figsize=(7, 4))
        for key in terms:
            x, y = zip(*series[key])
            ax.plot(x, np.maximum(np.asarray(y), 1e-12), label=key)
        written.append(
            _save_log_plot(
                plt, fig, ax, f"{r.name}: autoencoder loss terms (unweighted)", out_dir / f"terms_{_safe(r.name)}.png"
            )
        )
    return written


def plot_metrics(runs: Sequence[RunInfo], out_dir: Path) -> Path | None:
    """`metrics.png`: bar charts of the main metrics across runs (references as lines)."""
    plt = _pyplot()
    panels = [
        (
            "reconstruction Chamfer x100",
            ["recon_chamfer_x100", "recon_refined_chamfer_x100", "floor_chamfer_x100", "retrieval_chamfer_x100"],
        ),
        (
            "latent space (fractions)",
            [
                "noise_left_mean",
                "edit_kept_median",
                "edit_lost_mean",
                "surface_follows_median",
                "full_edit_kept_median",
                "full_edit_mirror_ratio_median",
            ],
        ),
        ("COV %", ["cov_percent", "noedit_cov_percent", "gtA_cov_percent"]),
        ("MMD x100 (4096 pts)", ["mmd_x100", "noedit_mmd_x100", "gtA_mmd_x100", "cov_floor_x100"]),
        ("segmentation", ["segmentation_accuracy", "segmentation_miou"]),
    ]
    panels = [
        (t, [k for k in keys if any(isinstance(r.metrics.get(k), (int, float)) for r in runs)]) for t, keys in panels
    ]
    panels = [(t, keys) for t, keys in panels if keys]
    if not panels:
        return None
    fig, axes = plt.subplots(1, len(panels), figsize=(4 * len(panels), 3.6), squeeze=False)
    width = 0.8 / max(1, len(runs))
    for ax, (title, keys) in zip(axes[0], panels):
        x = np.arange(len(keys))
        for i, r in enumerate(runs):
            values = [r.metrics.get(k) if isinstance(r.metrics.get(k), (int, float)) else np.nan for k in keys]
            ax.bar(x + i * width, values, width, label=r.name)
        ax.set_xticks(x + 0.4 - width / 2)
        ax.set_xticklabels(
            [k.replace("_x100", "").replace("_", " ") for k in keys], rotation=30, ha="right", fontsize=7
        )
        ax.set_title(title, fontsize=9)
    axes[0][0].legend(fontsize=7)
    fig.tight_layout()
    path = out_dir / "metrics.png"
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


# ----------------------------------------------------------------------------------------------- renders
def _safe(name: str) -> str:
    return "".join(c if c.isalnum() or c in "-_." else "_" for c in name)


def _load_mesh(path: Path):
    import trimesh

    if not path.is_file():
        return None
    mesh = trimesh.load(str(path), force="mesh", process=False)
    return mesh if isinstance(mesh, trimesh.Trimesh) else None


def _render(mesh, handles=None, size: int = 192) -> np.ndarray:
    return render_mesh(mesh, handles=handles, size=size, extent=1.25)


def _label(image: np.ndarray, text: str) -> np.ndarray:
    from PIL import Image, ImageDraw

    canvas = Image.fromarray(image)
    ImageDraw.Draw(canvas).text((4, 4), text[:40], fill=(0, 0, 0))
    return np.asarray(canvas, dtype=np.uint8).copy()


def render_reconstructions(run: RunInfo, out_dir: Path) -> Path | None:
    """Ground truth (top) over reconstruction (bottom) of the saved held-out shapes."""
    mesh_dir = run.path / "evaluate" / "meshes"
    recons = sorted(mesh_dir.glob("recon_*.ply"))
    if not recons:
        return None
    columns = []
    for p in recons:
        shape_id = p.stem[len("recon_") :]
        gt = _load_mesh(mesh_dir / f"gt_{shape_id}.ply")
        top = _label(_render(gt), f"truth {shape_id}")
        bottom = _label(_render(_load_mesh(p)), "reconstruction")
        columns.append(np.concatenate([top, bottom], axis=0))
    path = out_dir / f"recon_{_safe(run.name)}.png"
    save_png(np.concatenate(columns, axis=1), path)
    return path


def render_edit(run: RunInfo, out_dir: Path) -> Path | None:
    """The demo edit before / after with the handles (before: encoded, after: re-encoded)."""
    ev = run.path / "evaluate"
    before, after = _load_mesh(ev / "edit_before.ply"), _load_mesh(ev / "edit_after.ply")
    if before is None or after is None:
        return None
    h0 = h1 = None
    traj_path = ev / "edit_trajectory.json"
    if traj_path.is_file():
        traj = json.loads(traj_path.read_text()).get("trajectory") or []
        if traj:
            h0, h1 = np.asarray(traj[0]["handles"]), np.asarray(traj[-1]["handles"])
    image = np.concatenate(
        [_label(_render(before, h0, 256), "before"), _label(_render(after, h1, 256), "after edit")], axis=1
    )
    path = out_dir / f"edit_{_safe(run.name)}.png"
    save_png(image, path)
    return path


def render_transfer(run: RunInfo, out_dir: Path) -> Path | None:
    """A, B (reconstructions), handles of A + style of B, handles of B + style of A."""
    ev = run.path / "evaluate"
    a, b = run.metrics.get("transfer_a"), run.metrics.get("transfer_b")
    ab, ba = ev / "transfer_handles_a_style_b.ply", ev / "transfer_handles_b_style_a.ply"
    if not (a and b and ab.is_file() and ba.is_file()):
        return None
    tiles = [
        _label(_render(_load_mesh(ev / "meshes" / f"recon_{a}.ply")), f"A {a}"),
        _label(_render(_load_mesh(ev / "meshes" / f"recon_{b}.ply")), f"B {b}"),
        _label(_render(_load_mesh(ab)), "handles A + style B"),
        _label(_render(_load_mesh(ba)), "handles B + style A"),
    ]
    path = out_dir / f"transfer_{_safe(run.name)}.png"
    save_png(np.concatenate(tiles, axis=1), path)
    return path


# ------------------------------------------------------------------------------------------------ report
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
    lines += ["", "## Metrics", "", _markdown_table(header, rows), ""]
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
