"""The report's pictures: loss curves from the stages' CSV logs, bar plots of the main metrics, and renders of
the meshes the evaluate stage wrote (reconstructions over their ground truth, the demo edit, style transfers).

Each function writes PNGs into the report's files folder and returns their paths (None or nothing written
when a run has no such log or mesh), so a report of runs that skipped a stage still builds. matplotlib draws
off-screen (Agg); the meshes are rendered by `geometry.render`.
"""

from __future__ import annotations

import csv
import json
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from experiments.report_table import RunInfo
from geometry.render import render_mesh, save_png

TRAINING_STAGES = ("canonicalizer", "handle_encoder", "autoencoder")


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
