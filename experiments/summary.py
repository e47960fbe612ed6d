"""The console summary of an evaluation: one line per protocol, from the flat metrics of `metrics.json`.

`shape-edit train` prints it when the evaluate stage ran and `shape-edit evaluate` after evaluating; it only
reads the metrics (a missing one shows as n/a), so it formats the metrics of any run folder alike.
"""

from __future__ import annotations

import math
from pathlib import Path

from experiments.protocols.latent_properties import EDIT_OPTIONS


def format_summary(metrics: dict, run_dir: Path) -> str:
    """The end-of-run summary lines."""

    def f(key: str, fmt: str = "{:.3f}") -> str:
        v = metrics.get(key)
        return fmt.format(v) if isinstance(v, (int, float)) and not math.isnan(v) else "n/a"

    lines = [
        f"run folder: {run_dir}",
        f"held-out reconstruction x100 ({metrics.get('recon_surface_points', '?')} pts, {metrics.get('recon_shapes', '?')} shapes): "
        f"Chamfer {f('recon_chamfer_x100')}, Hausdorff {f('recon_hausdorff_x100')}  | sampling floor: Chamfer "
        f"{f('floor_chamfer_x100')}, Hausdorff {f('floor_hausdorff_x100')}  | retrieval baseline Chamfer "
        f"{f('retrieval_chamfer_x100')}  | mean paired difference {f('recon_minus_retrieval_x100')}"
        + (
            f"  | {metrics['recon_empty_meshes']} empty reconstruction(s): Hausdorff inf, left out of the means"
            if metrics.get("recon_empty_meshes")
            else ""
        ),
        "through the paper's projection (decode, encode; the trained encoders only):",
        f"  toward a shape (every handle 0.3 of the way to another's): kept {f('toward_shape_kept_mean')} +- "
        f"{f('toward_shape_kept_se')} | handle noise U[-0.03, 0.03] left {f('handle_noise_left_mean')} +- "
        f"{f('handle_noise_left_se')} | SDF noise left: mean {f('noise_left_mean', '{:.1%}')}, median "
        f"{f('noise_left_median', '{:.1%}')} ({metrics.get('noise_trials', '?')} trials)",
        f"  random handle shifts: edit kept median {f('edit_kept_median')} (mean {f('edit_kept_mean')}), base re-encoding "
        f"error / shift {f('edit_base_error_median')}, paper edit lost {f('edit_lost_mean', '{:.1%}')}",
        f"  learned propagation (full 0.2 edit, gradual rounds): kept {f('full_edit_kept_median')}, mirrored handle "
        f"{f('full_edit_mirror_ratio_median')} x | asymmetric input (x > 0 half stretched): stretched tip "
        f"{f('asymmetric_stretched_tip')}, other tip {f('asymmetric_other_tip')}",
        "editor options (inference time, not learned): "
        + " | ".join(
            f"{name.replace('_', ' ')}: kept {f(f'full_edit_{name}_kept_median')}, mirrored "
            f"{f(f'full_edit_{name}_mirror_ratio_median')} x"
            for name in EDIT_OPTIONS
        ),
        f"surface follows a moved handle: {f('surface_follows_median')} x"
        + (
            " (by construction: the decoder reads the handles only through its warp)"
            if metrics.get("surface_follows_by_construction")
            else ""
        ),
    ]
    if "canonical_extent_x_correlation" in metrics or "encoder_translation_response" in metrics:
        lines.append(
            f"handles vs half extent x: canonical corr {f('canonical_extent_x_correlation')} slope "
            f"{f('canonical_extent_x_slope')}, encoded corr {f('encoded_extent_x_correlation')} slope "
            f"{f('encoded_extent_x_slope')} | encoder response: translation {f('encoder_translation_response')}, "
            f"stretch {f('encoder_stretch_response')}, per-handle warps read {f('encoder_warp_read')}"
        )
    part_fits = sorted(
        {
            k[len("canonical_extent_part_") : -len("_correlation")]
            for k in metrics
            if k.startswith("canonical_extent_part_") and k.endswith("_correlation")
        }
    )
    if part_fits:
        lines.append(
            "canonical handles vs part half extents (corr / slope): "
            + ", ".join(
                f"{fit.replace('_', ' ')} {f(f'canonical_extent_part_{fit}_correlation')} / "
                f"{f(f'canonical_extent_part_{fit}_slope')}"
                for fit in part_fits
            )
        )
    if "style_spread" in metrics:
        lines.append(
            f"style of the held-out shapes: spread {f('style_spread', '{:.4f}')} (std over shapes, mean over "
            f"entries; near 0: every shape gets the same style), mean norm {f('style_norm', '{:.4f}')}"
        )
    if "recon_refined_chamfer_x100" in metrics:
        lines.append(
            f"refined latents ({metrics.get('refine_steps')} fit steps, {f('refine_seconds_per_shape', '{:.1f}')} s "
            f"per shape): Chamfer {f('recon_refined_chamfer_x100')} (median {f('recon_refined_chamfer_x100_median')}), "
            f"mean paired difference to retrieval {f('recon_refined_minus_retrieval_x100')}"
        )
    for prefix in ("recon_iou_", "recon_refined_iou_"):
        ious = [k for k in metrics if k.startswith(prefix)]
        if ious:
            lines.append(
                ("refined " if "refined" in prefix else "")
                + "reconstruction part IoU: "
                + ", ".join(f"{k[len(prefix) :]} {f(k, '{:.2f}')}" for k in ious)
            )
    if "unique_edit_lost_mean" in metrics:
        lines.append(
            f"uniqueness vs editability ({metrics.get('uniqueness_group')} shapes per group): edit kept "
            f"most unique {f('unique_edit_kept_median')}, least unique {f('common_edit_kept_median')} (medians), gap of the "
            f"means {f('uniqueness_kept_gap', '{:+.3f}')} +- {f('uniqueness_kept_gap_se', '{:.3f}')} (s.e.); "
            f"edit lost most unique {f('unique_edit_lost_mean', '{:.1%}')}, least unique "
            f"{f('common_edit_lost_mean', '{:.1%}')}, gap {f('uniqueness_lost_gap', '{:+.3f}')} +- "
            f"{f('uniqueness_lost_gap_se', '{:.3f}')} (paper, chairs: 75% / 58%)"
        )
    if "unique_boundary_gap" in metrics:
        lines.append(
            f"collection boundary: a shift away from / toward the mean handles kept {f('unique_outward_kept_mean')} / "
            f"{f('unique_inward_kept_mean')} by the most unique shapes (paired gap {f('unique_boundary_gap', '{:+.3f}')} +- "
            f"{f('unique_boundary_gap_se', '{:.3f}')}), {f('common_outward_kept_mean')} / {f('common_inward_kept_mean')} by "
            f"the least unique ({f('common_boundary_gap', '{:+.3f}')} +- {f('common_boundary_gap_se', '{:.3f}')})"
        )
    if "cov_percent" in metrics:
        lines.append(
            f"COV/MMD (4096 pts): variations COV {f('cov_percent', '{:.1f}')}%, MMD x100 {f('mmd_x100')} "
            f"(rescaled {f('mmd_x100_rescaled')}, coef {f('cov_rescale_coefficient')}) | sampling floor {f('cov_floor_x100')}"
            f" | no edit: COV {f('noedit_cov_percent', '{:.1f}')}%, MMD {f('noedit_mmd_x100')}"
            f" | ground-truth A: COV {f('gtA_cov_percent', '{:.1f}')}%, MMD {f('gtA_mmd_x100')}"
        )
    lines += [
        f"segmentation ({metrics.get('segmentation_class', '?')}, {metrics.get('segmentation_parts', '?')} parts): "
        f"accuracy {f('segmentation_accuracy', '{:.1%}')}, mean IoU {f('segmentation_miou', '{:.3f}')}",
    ]
    if "abl_handle_sensitivity" in metrics:
        lines.append(
            f"latent probes: dSDF/step handles {f('abl_handle_sensitivity')} (CV {f('abl_handle_sensitivity_cv')}), "
            f"style {f('abl_style_sensitivity')} | edit output change {f('abl_edit_output_change', '{:.4f}')}, "
            f"shortfall {f('abl_edit_shortfall', '{:.1%}')}, change away / at the moved handles "
            f"{f('abl_edit_collateral')} | swap errors: handles {f('abl_swap_handle_error')}, "
            f"style {f('abl_swap_style_error')}, handles' share of the change {f('abl_swap_handle_share')} | "
            f"single steps: dSDF/step p95 / median {f('abl_handle_sensitivity_p95_median')}, "
            f"topology changed {f('abl_topology_changes', '{:.1%}')}, away from its handle "
            f"{f('abl_step_far_share')} | handle warps: style shift {f('abl_warp_style_shift')} of the shapes' "
            f"style distance, the style's share of the change {f('abl_warp_style_share')}"
        )
    lines += [
        f"demo edit: handle {metrics.get('edit_handle')} moved {f('edit_handle_moved')}, mirrored handle ratio "
        f"{f('edit_mirror_ratio')}, surface next to it (mean {f('edit_surface_distance')} away) moved "
        f"{f('edit_surface_motion_ratio')} x as far (normal to it), its extreme along the move {f('edit_surface_extension_ratio')} x",
        f"edited meshes: {metrics.get('edit_before_mesh')} -> {metrics.get('edit_after_mesh')}",
        f"style transfer: {metrics.get('transfer_handles_a_style_b')} , {metrics.get('transfer_handles_b_style_a')}",
        f"evaluation time: {f('evaluation_seconds', '{:.0f}')} s",
    ]
    return "\n".join(lines)
