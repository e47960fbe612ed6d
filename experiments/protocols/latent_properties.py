"""Latent-space properties (paper Section 4.3).

1a. Noise re-projection: N trials, each on a random shape (seeded): every fixed-position uniform sample's
    distance is shifted by U[-a, a] (a = 0.03), the cloud is encoded and decoded once, and the fraction of
    the noise left is `ShapeEditor.noise_left` (mean |dec(enc(d + e)) - dec(enc(d))| / mean |e|, i.e.
    taken against the clean shape's reconstruction so the autoencoder's own error is not counted as
    noise). Mean and median over the trials (paper: 59.5% / 56.2% on ShapeNet chairs).
1b. Uniqueness vs editability: every shape of the pool is encoded; a shape's uniqueness is the Euclidean
    distance of its flattened handle set (3k) to the nearest other shape's. The `group` most and the
    `group` least unique shapes each get `shifts` random shifts U[-s, s]^3 of every handle (s = 0.1),
    re-encoded once (`ShapeEditor.edit_retention`, batched per shape): the edit kept (sum <P(h+u) - P(h), u> /
    sum ||u||^2, the re-encoding's own bias taken out) and the paper's fraction lost (mean_j ||h'_j - (h_j+u_j)||
    / mean_j ||u_j||). Mean and median over the shapes of each group (paper: 75% lost unique, 58% common, on
    chairs), and the gap of the groups' mean edit kept (least minus most unique: positive in the paper's order)
    with its standard error over the shapes, so a gap smaller than the shape-to-shape spread reads as such.
    The collection's boundary, apart: each shape of both groups also gets one shift away from the pool's
    mean handle set and one toward it (along h - mean, as long as a random shift's RMS norm s sqrt(k)),
    re-encoded in one batch (`ShapeEditor.directed_kept`): a model that projects onto the collection keeps
    less of the outward one where the collection ends, i.e. at its most unique shapes (the paper's "fewer
    plausible directions"), which a random shift in 3k dimensions probes only along 1/(3k) of its square.
1c. Editability on held-out shapes, through the paper's projection with the trained encoders only: the edit
    kept, the base re-encoding error and the paper's edit lost of random shifts; a plausible edit (every handle
    moved 0.3 of the way to another held-out shape's handles) and its share kept; implausible change (small
    independent handle noise U[-0.03, 0.03]) and its share left; how far the decoded surface follows a handle
    moved 0.15 away from the handles' centroid (no projection; labelled by construction when the decoder reads
    the handles only through its warp); and the full edit: `ShapeEditor.edit` moves the outermost handle 0.2
    outward with the paper's gradual rounds, the fraction of the request kept and the mirrored handle's motion
    as a fraction of it (learned propagation), then the same edit with each of the editor's inference-time
    options (`EDIT_OPTIONS`: a decoder fit, symmetric editing, the edited handle pinned) in rows of their own.
"""

from __future__ import annotations

import time
from collections.abc import Sequence

import numpy as np

from editing.measures import EditProbe


def noise_reprojection(editor, ids: Sequence[str], n_trials: int, noise: float = 0.03, seed: int = 0) -> dict:
    """Protocol 1a. Returns noise_left_mean/median (fractions), noise_trials, per-trial values, params."""
    if n_trials < 1:
        raise ValueError(f"n_trials must be >= 1, got {n_trials}")
    if not ids:
        raise ValueError("noise_reprojection needs at least one shape id")
    rng = np.random.default_rng(seed)
    t0 = time.perf_counter()
    shapes = rng.integers(len(ids), size=int(n_trials))
    seeds = rng.integers(1 << 30, size=int(n_trials))
    values = np.array([editor.noise_left(ids[int(i)], noise=float(noise), seed=int(s)) for i, s in zip(shapes, seeds)])
    return {
        "noise_left_mean": float(values.mean()),
        "noise_left_median": float(np.median(values)),
        "noise_trials": int(n_trials),
        "noise_left_values": values.tolist(),
        "noise_seconds": time.perf_counter() - t0,
        "noise_params": {
            "trials": int(n_trials),
            "amplitude": float(noise),
            "seed": int(seed),
            "shapes": len(ids),
            "reference": "reconstruction of the clean cloud",
        },
    }


def handle_uniqueness(handles: np.ndarray) -> np.ndarray:
    """(n, k, 3) handle sets -> (n,) Euclidean distance of each flattened set to the nearest other one."""
    from scipy.spatial import cKDTree

    flat = np.asarray(handles, dtype=np.float64).reshape(len(handles), -1)
    if len(flat) < 2:
        raise ValueError(f"uniqueness needs at least 2 shapes, got {len(flat)}")
    dist, _ = cKDTree(flat).query(flat, k=2)
    return dist[:, 1]


def mean_gap(a: Sequence[float], b: Sequence[float]) -> tuple[float, float]:
    """mean(a) - mean(b) and its standard error sqrt(var(a)/n_a + var(b)/n_b) (unbiased variances; nan for a
    group of one)."""
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    if len(a) < 1 or len(b) < 1:
        raise ValueError(f"mean_gap needs two non-empty groups, got {len(a)} and {len(b)} values")
    se = float(np.sqrt(a.var(ddof=1) / len(a) + b.var(ddof=1) / len(b))) if min(len(a), len(b)) > 1 else float("nan")
    return float(a.mean() - b.mean()), se


def mean_se(values: Sequence[float]) -> tuple[float, float]:
    """Mean of paired differences (or any sample) and its standard error (unbiased; nan for fewer than 2 values,
    both nan for none)."""
    values = np.asarray(values, dtype=np.float64)
    if len(values) == 0:
        return float("nan"), float("nan")
    return float(values.mean()), float(values.std(ddof=1) / np.sqrt(len(values))) if len(values) > 1 else float("nan")


def uniqueness_editability(
    editor,
    ids: Sequence[str],
    group: int,
    n_shifts: int = 10,
    shift: float = 0.1,
    seed: int = 0,
    pool: int | None = None,
    paired_draws: bool = False,
) -> dict:
    """Protocol 1b. ``paired_draws``: every shape gets the same ``n_shifts`` shifts (False: its own), so the
    groups differ by the model alone, not by their draws. Returns unique_/common_edit_lost_mean/median and
    _edit_kept_mean/median, the gaps of the groups' means with their standard errors (`uniqueness_kept_gap` /
    `_se`, least minus most unique kept; `uniqueness_lost_gap` / `_se`, most minus least unique lost: both
    positive in the paper's order), the groups' uniqueness, the kept of the outward and the inward shift
    (`*_outward_kept_mean`, `*_inward_kept_mean`, their paired difference `*_boundary_gap` / `_se`), params and
    rows."""
    ids = list(ids)
    if pool is not None and pool < len(ids):
        order = np.random.default_rng(seed).permutation(len(ids))[: int(pool)]
        ids = [ids[i] for i in sorted(order)]
    if len(ids) < 2 or group < 1:
        raise ValueError(
            f"uniqueness_editability needs >= 2 shapes and group >= 1, got {len(ids)} shapes, group {group}"
        )
    t0 = time.perf_counter()
    group = min(int(group), len(ids) // 2)  # the two groups must not overlap
    latents = editor.encode_many(ids)
    handles = np.stack([lat.handles.numpy() for lat in latents])
    uniq = handle_uniqueness(handles)
    order = np.argsort(-uniq)  # most unique first
    groups = {"unique": order[:group], "common": order[::-1][:group]}
    centre = handles.mean(axis=0)  # (k, 3)
    out: dict = {}
    rows = []
    kept_by_group: dict[str, list[float]] = {}
    lost_by_group: dict[str, list[float]] = {}
    for name, members in groups.items():
        lost, kept, outward, inward = [], [], [], []
        for rank, i in enumerate(members):
            radial = handles[int(i)] - centre
            length = float(np.linalg.norm(radial))
            if length > 0:
                u = radial * (float(shift) * np.sqrt(len(centre)) / length)
                out_kept, in_kept = (float(v) for v in editor.directed_kept(latents[int(i)], np.stack([u, -u])))
            else:  # the mean set itself: no outward direction
                out_kept = in_kept = float("nan")
            outward.append(out_kept)
            inward.append(in_kept)
            draw_seed = int(seed) * 7919 + (0 if paired_draws else int(i))
            r = editor.edit_retention(latents[int(i)], shift=float(shift), seed=draw_seed, n_trials=int(n_shifts))
            lost.append(r.lost)
            kept.append(r.kept)
            rows.append(
                {
                    "group": name,
                    "rank": rank,
                    "shape": ids[int(i)],
                    "uniqueness": float(uniq[i]),
                    "edit_lost": r.lost,
                    "edit_kept": r.kept,
                    "edit_base_error": r.base_error,
                    "outward_kept": out_kept,
                    "inward_kept": in_kept,
                }
            )
        out[f"{name}_edit_lost_mean"] = float(np.mean(lost))
        out[f"{name}_edit_lost_median"] = float(np.median(lost))
        out[f"{name}_edit_kept_mean"] = float(np.mean(kept))
        out[f"{name}_edit_kept_median"] = float(np.median(kept))
        out[f"{name}_uniqueness_mean"] = float(np.mean(uniq[members]))
        # NaN only for a shape at the mean handle set itself (no outward direction): left out of all three.
        outward_a, inward_a = np.asarray(outward), np.asarray(inward)
        probed = np.isfinite(outward_a)
        out[f"{name}_outward_kept_mean"] = mean_se(outward_a[probed])[0]
        out[f"{name}_inward_kept_mean"] = mean_se(inward_a[probed])[0]
        # Paired over the group's shapes: positive when the outward shift is the one re-encoding reverts.
        out[f"{name}_boundary_gap"], out[f"{name}_boundary_gap_se"] = mean_se(inward_a[probed] - outward_a[probed])
        kept_by_group[name] = kept
        lost_by_group[name] = lost
    out["uniqueness_kept_gap"], out["uniqueness_kept_gap_se"] = mean_gap(
        kept_by_group["common"], kept_by_group["unique"]
    )
    out["uniqueness_lost_gap"], out["uniqueness_lost_gap_se"] = mean_gap(
        lost_by_group["unique"], lost_by_group["common"]
    )
    out.update(
        {
            "uniqueness_group": group,
            "uniqueness_shifts": int(n_shifts),
            "uniqueness_rows": rows,
            "uniqueness_seconds": time.perf_counter() - t0,
            "uniqueness_params": {
                "group": group,
                "shifts": int(n_shifts),
                "shift": float(shift),
                "pool": len(ids),
                "seed": int(seed),
                "paired_draws": bool(paired_draws),
                "uniqueness": "L2 distance of flattened handles to the nearest other shape",
                "boundary_shift": "along +-(h - the pool's mean handles), norm shift * sqrt(k)",
            },
        }
    )
    return out


def _retention_draws(editor, ids: Sequence[str], n_trials: int, shift: float, seed: int) -> dict:
    """`edit_{kept,base_error,lost}_{mean,median}` over n_trials random (shape, shift) draws, and the draws
    themselves (`edit_draws`: shape, shift seed, kept, base_error, lost), so two runs evaluated with the same
    seed compare draw by draw (`paired_difference`)."""
    rng = np.random.default_rng(seed + 1)
    picks = [(ids[rng.integers(len(ids))], int(s)) for s in rng.integers(1 << 30, size=int(n_trials))]
    draws = [editor.edit_retention(shape, shift=float(shift), seed=s) for shape, s in picks]
    out: dict = {}
    for key in ("kept", "base_error", "lost"):
        values = np.array([getattr(d, key) for d in draws])
        out[f"edit_{key}_mean"], out[f"edit_{key}_median"] = float(values.mean()), float(np.median(values))
    out["edit_draws"] = [
        {"shape": shape, "seed": s, "kept": float(d.kept), "base_error": float(d.base_error), "lost": float(d.lost)}
        for (shape, s), d in zip(picks, draws)
    ]
    return out


def paired_difference(draws_a: Sequence[dict], draws_b: Sequence[dict], key: str = "kept") -> tuple[float, float]:
    """Mean over the draws of a[key] - b[key] and its standard error, for two lists of `edit_draws` (or other
    per-draw rows) of the same (shape, seed) sequence (two runs evaluated with the same seed), over the draws
    where both values are finite; ValueError when the draws differ."""
    if [(d["shape"], d["seed"]) for d in draws_a] != [(d["shape"], d["seed"]) for d in draws_b] or not draws_a:
        raise ValueError("paired_difference needs the same non-empty (shape, seed) draws on both sides")
    differences = np.array([a[key] - b[key] for a, b in zip(draws_a, draws_b)], dtype=np.float64)
    return mean_se(differences[np.isfinite(differences)])


#: The editor's inference-time options, taken on the full edit beside what was learned (`full_edit_*`), each in
#: its own row (`full_edit_<name>_*`): name -> ShapeEditor.edit keywords.
EDIT_OPTIONS: dict[str, dict] = {
    "with_fit": {"fit_steps": 10},
    "with_mirror": {"mirror": True},
    "pinned": {"pin": True},
}


def editability(editor, ids: Sequence[str], n_trials: int, probe: EditProbe | None = None, seed: int = 0) -> dict:
    """Protocol 1c (see the module docstring) at the sizes of `probe` (`editing.measures.EditProbe`; None: its
    defaults): `edit_kept_*`, `edit_base_error_*`, `edit_lost_*` over n_trials random (shape, shift) draws;
    `toward_shape_kept_mean` / `_se` (every shape moved `probe.toward_fraction` of the way to another held-out
    shape's handles, drawn with the seed) and `handle_noise_left_mean` / `_se` (handle noise U[-noise, noise],
    `probe.trials` draws per shape) over the shapes; `surface_follows_median` (and
    `surface_follows_by_construction`: the decoder reads the handles only through its warp, so the surface moves
    with the space); `full_edit_kept_median`, `full_edit_mirror_ratio_median` (what was learned) and the same for
    every entry of EDIT_OPTIONS (`full_edit_<option>_*`)."""
    ids = list(ids)
    p = probe or EditProbe()
    if not ids or n_trials < 1:
        raise ValueError(f"editability needs shapes and n_trials >= 1, got {len(ids)} shapes, {n_trials} trials")
    t0 = time.perf_counter()
    out = _retention_draws(editor, ids, n_trials, p.shift, seed)
    rows = []
    rng = np.random.default_rng(seed + 2)
    if len(ids) >= 2:
        others = [ids[(j + 1 + int(rng.integers(len(ids) - 1))) % len(ids)] for j in range(len(ids))]
        toward = [editor.toward_shape_kept(i, o, fraction=p.toward_fraction) for i, o in zip(ids, others)]
        out["toward_shape_kept_mean"], out["toward_shape_kept_se"] = mean_se(toward)
        rows += [{"shape": i, "toward": o, "toward_shape_kept": float(v)} for i, o, v in zip(ids, others, toward)]
    noise = [
        editor.handle_noise_left(i, amplitude=p.noise, seed=int(seed) * 31 + j, n_trials=p.trials)
        for j, i in enumerate(ids)
    ]
    out["handle_noise_left_mean"], out["handle_noise_left_se"] = mean_se(noise)
    rows += [{"shape": i, "handle_noise_left": float(v)} for i, v in zip(ids, noise)]
    follows = np.array([editor.surface_follows_handle(i, distance=p.surface_distance) for i in ids])
    out["surface_follows_median"] = float(np.nanmedian(follows)) if np.isfinite(follows).any() else float("nan")
    out["surface_follows_missing"] = int((~np.isfinite(follows)).sum())
    out["surface_follows_by_construction"] = bool(editor.surface_follows_by_construction)
    for name, options in {"": {}, **EDIT_OPTIONS}.items():
        prefix = f"full_edit_{name}" if name else "full_edit"
        edits = [editor.outward_edit(i, offset=p.edit_offset, **options) for i in ids]
        kept = np.array([e.kept for e in edits])
        ratio = np.array([e.mirror_ratio for e in edits])
        out[f"{prefix}_kept_median"] = float(np.median(kept))
        out[f"{prefix}_mirror_ratio_median"] = float(np.nanmedian(ratio)) if np.isfinite(ratio).any() else float("nan")
        rows += [
            {"shape": i, "edit": name or "learned", "kept": float(k), "mirror_ratio": float(m)}
            for i, k, m in zip(ids, kept, ratio)
        ]
    out["editability_rows"] = rows + [{"shape": i, "surface_follows": float(f)} for i, f in zip(ids, follows)]
    out["editability_seconds"] = time.perf_counter() - t0
    out["editability_params"] = {
        "trials": int(n_trials),
        "shift": p.shift,
        "surface_distance": p.surface_distance,
        "edit_offset": p.edit_offset,
        "toward_fraction": p.toward_fraction,
        "handle_noise": p.noise,
        "handle_noise_trials": p.trials,
        "shapes": len(ids),
        "seed": int(seed),
        "options": EDIT_OPTIONS,
    }
    return out
