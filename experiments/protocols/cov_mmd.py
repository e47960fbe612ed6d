"""Coverage (COV) and minimum matching distance (MMD) of generated variations (paper Section 4.3 and
Appendix C, after DeepMetaHandles).

Protocol: the collection is split (seeded) into A (`cov_a` shapes) and B (the rest, optionally capped at
`cov_b`). Every A shape gets `cov_variations` variations from `ShapeEditor.variations` (one random handle
moved toward the same handle of another random A shape over `cov_rounds` projection rounds, style free),
each variation is meshed by marching cubes (`ShapeEditor.decode_mesh`) and sampled with `cov_points`
surface points; B's ground-truth surfaces are sampled with as many points. Every cloud is normalised to
the unit sphere and then levelled to the ground plane (min z = 0). Chamfer = mean Euclidean nearest
distance, both directions summed.

- COV = |{argmin_b D(v, b) : v in variations}| / |B|, in percent.
- MMD = mean_b min_v D(v, b), x100.

Beside them: the sampling floor at that point count (two independent samplings of the same B surface),
the no-edit baseline (A's shapes reconstructed, same B) and the ground-truth baseline (A's true shapes,
same B). The paper rescaled its 4096-point distances to approximate 100k points with one coefficient
estimated on the collection; `rescale_coefficient` estimates it as
mean_pairs CD(n_large) / mean_pairs CD(4096) on a few pairs of distinct ground-truth shapes.
Both MMDs are returned; the rescaled one is the one compared with the paper's numbers.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence

import numpy as np
import torch

from geometry.chamfer import chamfer_distance, chamfer_matrix, level_to_ground, normalize_to_unit_sphere
from geometry.sampling import sample_mesh_surface


def prepare_cloud(points: np.ndarray) -> np.ndarray:
    """The paper's cloud normalisation: unit sphere, then levelled to the ground. (N, 3) -> (N, 3) float64."""
    return level_to_ground(normalize_to_unit_sphere(np.asarray(points, dtype=np.float64)))


def coverage_mmd(dist: np.ndarray) -> tuple[float, float]:
    """COV and MMD from a (n_generated, n_reference) Chamfer matrix.

    COV = fraction of reference shapes that are the nearest reference of at least one generated shape;
    MMD = mean over reference shapes of the distance to their nearest generated shape (same unit as dist).
    """
    dist = np.asarray(dist, dtype=np.float64)
    if dist.ndim != 2 or 0 in dist.shape:
        raise ValueError(f"dist must be a non-empty (n_generated, n_reference) matrix, got shape {dist.shape}")
    matched = np.unique(np.argmin(dist, axis=1))
    return float(len(matched) / dist.shape[1]), float(np.mean(np.min(dist, axis=0)))


def split_a_b(ids: Sequence[str], n_a: int, n_b: int | None, seed: int) -> tuple[list[str], list[str]]:
    """Seeded split of a collection into A (n_a shapes) and B (the rest, capped at n_b when given)."""
    ids = list(ids)
    if n_a < 1 or n_a >= len(ids):
        raise ValueError(f"cov_a must be in 1..{len(ids) - 1} for a collection of {len(ids)} shapes, got {n_a}")
    order = np.random.default_rng(seed).permutation(len(ids))
    a = [ids[i] for i in order[:n_a]]
    rest = [ids[i] for i in order[n_a:]]
    return a, rest if n_b is None else rest[: max(1, int(n_b))]


def mesh_cloud(mesh, n_points: int, seed: int) -> np.ndarray | None:
    """n_points prepared surface points of a mesh, None when it is empty."""
    if mesh is None or len(mesh.faces) == 0:
        return None
    points, _, _ = sample_mesh_surface(mesh, n_points, seed=seed)
    return prepare_cloud(points)


def rescale_coefficient(
    sampler: Callable[[str, int, int], np.ndarray], ids: Sequence[str], n_points: int, n_large: int, n_pairs: int
) -> dict:
    """Coefficient c with CD(n_large) ~ c * CD(n_points), estimated on `n_pairs` successive pairs of distinct
    ground-truth shapes: c = mean CD_large / mean CD_small. Also the per-pair values."""
    pairs = [(ids[i], ids[i + 1]) for i in range(0, min(len(ids) - 1, 2 * n_pairs), 2)][:n_pairs]
    if not pairs or n_large <= 0:
        return {"coefficient": float("nan"), "pairs": []}
    rows = []
    for x, y in pairs:
        small = chamfer_distance(prepare_cloud(sampler(x, n_points, 11)), prepare_cloud(sampler(y, n_points, 12)))
        large = chamfer_distance(prepare_cloud(sampler(x, n_large, 13)), prepare_cloud(sampler(y, n_large, 14)))
        rows.append({"a": x, "b": y, "cd_small_x100": 100 * small, "cd_large_x100": 100 * large})
    coef = float(np.mean([r["cd_large_x100"] for r in rows]) / np.mean([r["cd_small_x100"] for r in rows]))
    return {"coefficient": coef, "pairs": rows}


def sampling_floor(
    sampler: Callable[[str, int, int], np.ndarray], ids: Sequence[str], n_points: int, n_shapes: int = 8
) -> float:
    """Mean Chamfer x100 between two independent n_points samplings of the same ground-truth surface."""
    values = []
    for shape_id in list(ids)[:n_shapes]:
        a = prepare_cloud(sampler(shape_id, n_points, 21))
        b = prepare_cloud(sampler(shape_id, n_points, 22))
        values.append(100 * chamfer_distance(a, b))
    return float(np.mean(values)) if values else float("nan")


def _scores(
    prefix: str,
    clouds: list[np.ndarray],
    b_clouds: list[np.ndarray],
    coef: float,
    backend: str,
    device: torch.device | None = None,
) -> tuple[dict, np.ndarray]:
    if not clouds:
        return {
            f"{prefix}cov_percent": float("nan"),
            f"{prefix}mmd_x100": float("nan"),
            f"{prefix}mmd_x100_rescaled": float("nan"),
        }, np.zeros((0, len(b_clouds)))
    dist = chamfer_matrix(clouds, b_clouds, backend=backend, device=device)
    cov, mmd = coverage_mmd(dist)
    return {
        f"{prefix}cov_percent": 100 * cov,
        f"{prefix}mmd_x100": 100 * mmd,
        f"{prefix}mmd_x100_rescaled": 100 * mmd * coef if np.isfinite(coef) else float("nan"),
    }, dist


def cov_mmd_protocol(
    editor,
    ids: Sequence[str],
    sampler: Callable[[str, int, int], np.ndarray],
    *,
    n_a: int,
    n_variations: int = 20,
    n_b: int | None = None,
    n_points: int = 4096,
    rounds: int = 4,
    mesh_resolution: int = 64,
    mesh_level: float = 0.0,
    rescale_points: int = 100000,
    rescale_pairs: int = 3,
    seed: int = 0,
    backend: str = "auto",
) -> dict:
    """The whole COV/MMD protocol on a trained editor; returns flat metrics plus `cov_params`.

    ids: the collection's shape ids; sampler(shape_id, n, seed) -> (n, 3) ground-truth surface points.
    Variations (and reconstructions) whose mesh is empty at `mesh_level` are left out and counted. The
    Chamfer matrices run where the editor's module runs (batched cdist on a CUDA device, KD-trees on the CPU).
    Keys: cov_percent, mmd_x100, mmd_x100_rescaled (variations), noedit_* (A reconstructed), gtA_* (A's
    true shapes), cov_floor_x100, cov_rescale_coefficient, cov_empty_meshes, cov_reported, cov_seconds.
    """
    t0 = time.perf_counter()
    a_ids, b_ids = split_a_b(ids, int(n_a), n_b, seed)
    b_clouds = [prepare_cloud(sampler(s, n_points, 1)) for s in b_ids]
    variation_clouds: list[np.ndarray] = []
    recon_clouds: list[np.ndarray] = []
    empty = 0
    for i, shape_id in enumerate(a_ids):
        pool = [s for s in a_ids if s != shape_id] or list(a_ids)
        latents = editor.variations(shape_id, int(n_variations), pool=pool, rounds=int(rounds), seed=seed * 100003 + i)
        for j, latent in enumerate(latents):
            cloud = mesh_cloud(
                editor.decode_mesh(latent, resolution=mesh_resolution, level=mesh_level), n_points, seed=1000 * i + j
            )
            if cloud is None:
                empty += 1
            else:
                variation_clouds.append(cloud)
        cloud = mesh_cloud(
            editor.decode_mesh(editor.encode(shape_id), resolution=mesh_resolution, level=mesh_level),
            n_points,
            seed=7 + i,
        )
        if cloud is not None:
            recon_clouds.append(cloud)
    t_meshes = time.perf_counter() - t0
    rescale = rescale_coefficient(sampler, b_ids, n_points, int(rescale_points), int(rescale_pairs))
    coef = rescale["coefficient"]
    out: dict = {}
    device = getattr(editor, "device", None)
    variation_scores, _ = _scores("", variation_clouds, b_clouds, coef, backend, device)
    out.update(variation_scores)
    out.update(_scores("noedit_", recon_clouds, b_clouds, coef, backend, device)[0])
    gt_clouds = [prepare_cloud(sampler(s, n_points, 3)) for s in a_ids]
    out.update(_scores("gtA_", gt_clouds, b_clouds, coef, backend, device)[0])
    out.update(
        {
            "cov_floor_x100": sampling_floor(sampler, b_ids, n_points),
            "cov_rescale_coefficient": coef,
            "cov_rescale_pairs_x100": rescale["pairs"],
            "cov_empty_meshes": empty,
            "cov_noedit_empty_meshes": len(a_ids) - len(recon_clouds),
            "cov_n_variations_scored": len(variation_clouds),
            "cov_reported": f"mmd_x100_rescaled (4096-point Chamfer rescaled to ~{int(rescale_points)} points); "
            "mmd_x100 is the raw 4096-point value, with cov_floor_x100 its sampling floor",
            "cov_mesh_seconds": t_meshes,
            "cov_seconds": time.perf_counter() - t0,
        }
    )
    out["cov_params"] = {
        "a": len(a_ids),
        "b": len(b_ids),
        "variations": int(n_variations),
        "rounds": int(rounds),
        "points": int(n_points),
        "mesh_resolution": int(mesh_resolution),
        "mesh_level": float(mesh_level),
        "rescale_points": int(rescale_points),
        "rescale_pairs": int(rescale_pairs),
        "seed": int(seed),
        "device": str(device) if device is not None else "cpu",
        "normalisation": "unit sphere (bbox centre, max norm 1), then min z = 0",
        "chamfer": "mean Euclidean nearest distance, both directions summed, x100",
    }
    return out
