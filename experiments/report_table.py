"""The metrics table of the comparison report: which metrics, their labels and formats, the paper's numbers.

`REPORT_METRICS` orders the table's rows and `PAPER` holds the paper's ShapeNet figures beside them; a run
folder is read once into a `RunInfo` (its config, flat metrics and per-shape details) that the table, the
figures (`experiments/report_figures.py`) and the report (`experiments/report.py`) share.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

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


def markdown_table(header: list[str], rows: list[list[str]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(lines)
