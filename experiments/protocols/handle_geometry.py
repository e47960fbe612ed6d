"""Do the handles follow the geometry? Two checks of the handle side of the latent space.

- Extent fit (canonical handles, or the handles an encoder reports): along an axis a, the handle whose
  mean |coordinate a| over the shapes is largest (a wing tip along x, the nose or the tail along y) is
  regressed against each shape's half extent along a (max |coordinate a| of its surface points, the
  bounding box: shapes are centred in x and y). A handle at the tip of every shape gives correlation 1
  and slope 1; handles that sit near the mean shape whatever the shape give slope ~0.
- Part extent fit (labelled collections): the same fit per part and axis, with the part's own half extent
  (max |coordinate a| of the surface points labelled with it: a chair's leg spread, its seat width, an
  airplane's wing span) and the outermost of the handles that belong to the part (a handle belongs to the
  part that labels its nearest surface point in most shapes). A chair's bounding box is set by its widest
  part, which changes from chair to chair (seat, arms, splayed legs), so its box fit mixes parts.
- Handle-encoder response (the frozen f_H on exact signed distances at the editor's fixed positions):
  a shape translated by t should move every handle by t (`translation_response` = mean_j <dh_j, t> /
  ||t||^2 over the three axes), and a shape stretched by 1 + s along x about the mirror plane x = 0
  should move the two outermost handles by s times their |x| (`stretch_response` = mean of
  d|x_j| / (s |x_j|)). Stretched shapes are meshed (marching cubes of the exact SDF), scaled and
  their signed distance computed again from the mesh; the unstretched one goes through the same meshing, so
  the meshing error cancels. Shapes whose stretched half extent would leave the sampling box are skipped.
  Asymmetric input: only the x > 0 half stretched by 1 + s (x -> (1 + s) x where x > 0): the handle with the
  largest x should move by s times its x (`asymmetric_stretched_tip` = dx / (s x), 1 when read exactly) and the
  one with the smallest x not at all (`asymmetric_other_tip` = d|x| / (s |x|), 0 when read exactly): an
  encoder that writes symmetry into its reading reports an asymmetric shape as a symmetric one.
  `warp_read`: every handle moved on its own by u ~ U[-0.1, 0.1]^3 and the exact SDF warped with them
  (`geometry.warp`, width `warp_sigma`; the SDF of the warped shape at p is the shape's at the warp's
  preimage of p): <h(warped) - h, u> / ||u||^2 (1: every handle's own move is read; what the encoder
  reports of a one-part edit, the signal a re-encoding needs).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np
import torch

from datamodules.augment import invert_warp
from geometry.marching_cubes import extract_mesh
from geometry.mesh_sdf import mesh_signed_distance

AXES = "xyz"
WARP_SIGMA = 0.15  # width of the per-handle warps (the cpu preset's decoder warp and handle-encoder augmentation)


def extent_fit(handles: np.ndarray, surface_points: Sequence[np.ndarray], axis: int = 0) -> dict:
    """handles `(n, k, 3)`, one `(M_i, 3)` surface cloud per shape -> the fit of the outermost handle.

    Returns dict(handle: index, correlation, slope, intercept, n, extent_min, extent_max).
    """
    h = np.asarray(handles, dtype=np.float64)
    if h.ndim != 3 or h.shape[2] != 3 or len(h) != len(surface_points):
        raise ValueError(
            f"extent_fit: expected handles (n, k, 3) and n surface clouds, got {h.shape} and {len(surface_points)}"
        )
    if len(h) < 3:
        raise ValueError(f"extent_fit needs at least 3 shapes, got {len(h)}")
    coord = np.abs(h[:, :, axis])  # (n, k)
    j = int(coord.mean(axis=0).argmax())
    extent = np.array([np.abs(np.asarray(p, dtype=np.float64)[:, axis]).max() for p in surface_points])
    x, y = extent, coord[:, j]
    slope, intercept = np.polyfit(x, y, 1) if np.ptp(x) > 0 else (float("nan"), float("nan"))
    corr = float(np.corrcoef(x, y)[0, 1]) if np.std(x) > 0 and np.std(y) > 0 else float("nan")
    return {
        "handle": j,
        "correlation": corr,
        "slope": float(slope),
        "intercept": float(intercept),
        "n": int(len(h)),
        "extent_min": float(x.min()),
        "extent_max": float(x.max()),
    }


def extent_metrics(prefix: str, handles: np.ndarray, surface_points: Sequence[np.ndarray], axes: str = "xy") -> dict:
    """`extent_fit` along each named axis, flattened to `{prefix}_{axis}_correlation` / `_slope` / `_handle`."""
    out = {}
    for name in axes:
        fit = extent_fit(handles, surface_points, AXES.index(name))
        out.update(
            {
                f"{prefix}_{name}_correlation": fit["correlation"],
                f"{prefix}_{name}_slope": fit["slope"],
                f"{prefix}_{name}_handle": fit["handle"],
            }
        )
    return out


def handle_parts(
    handles: np.ndarray, surface_points: Sequence[np.ndarray], surface_labels: Sequence[np.ndarray]
) -> np.ndarray:
    """handles `(n, k, 3)`, per shape surface points `(M_i, 3)` and their labels `(M_i,)` -> `(k,)` the part
    of each handle: the label of its nearest surface point, the most frequent over the n shapes."""
    h = np.asarray(handles, dtype=np.float64)
    if h.ndim != 3 or h.shape[2] != 3 or not len(h) == len(surface_points) == len(surface_labels):
        raise ValueError(
            f"handle_parts: expected handles (n, k, 3) and n labelled surface clouds, got {h.shape}, "
            f"{len(surface_points)} clouds and {len(surface_labels)} label arrays"
        )
    votes = []
    for hs, pts, labels in zip(h, surface_points, surface_labels):
        pts, labels = np.asarray(pts, dtype=np.float64), np.asarray(labels)
        if len(pts) != len(labels):
            raise ValueError(f"handle_parts: a cloud of {len(pts)} points has {len(labels)} labels")
        votes.append(labels[np.linalg.norm(pts[None] - hs[:, None], axis=-1).argmin(axis=1)])
    votes = np.stack(votes).astype(np.int64)  # (n, k)
    return np.array([np.bincount(column).argmax() for column in votes.T])


def part_extent_metrics(
    prefix: str,
    handles: np.ndarray,
    surface_points: Sequence[np.ndarray],
    surface_labels: Sequence[np.ndarray],
    label_names: Sequence[str],
    axes: str = "xy",
    min_points: int = 10,
) -> dict:
    """`extent_fit` of each part's outermost handle against the part's half extent (module docstring), over
    the shapes with at least `min_points` surface points of the part, flattened to
    `{prefix}_{part}_{axis}_correlation` / `_slope` / `_handle` (the handle's index among all k). Parts no
    handle belongs to, or present in fewer than 3 shapes, are left out."""
    parts = handle_parts(handles, surface_points, surface_labels)
    h = np.asarray(handles, dtype=np.float64)
    out = {}
    for label, name in enumerate(label_names):
        members = np.flatnonzero(parts == label)
        masks = [np.asarray(labels) == label for labels in surface_labels]
        shapes = [i for i, mask in enumerate(masks) if mask.sum() >= min_points]
        if len(members) == 0 or len(shapes) < 3:
            continue
        clouds = [np.asarray(surface_points[i])[masks[i]] for i in shapes]
        for axis_name in axes:
            fit = extent_fit(h[shapes][:, members], clouds, AXES.index(axis_name))
            key = f"{prefix}_{name}_{axis_name}"
            out.update(
                {
                    f"{key}_correlation": fit["correlation"],
                    f"{key}_slope": fit["slope"],
                    f"{key}_handle": int(members[fit["handle"]]),
                }
            )
    return out


def collection_extent_metrics(prefix: str, handles: np.ndarray, collection, shape_ids: Sequence[str]) -> dict:
    """`extent_metrics` of handles `(n, k, 3)` of the collection's shapes `shape_ids` (n of them), and for a
    labelled collection `part_extent_metrics` under `{prefix}_part`."""
    data = [collection.load(i) for i in shape_ids]
    surfaces = [d["surface_points"] for d in data]
    out = extent_metrics(prefix, handles, surfaces)
    if collection.label_names and all("surface_labels" in d for d in data):
        out.update(
            part_extent_metrics(
                f"{prefix}_part", handles, surfaces, [d["surface_labels"] for d in data], list(collection.label_names)
            )
        )
    return out


def sdf_cloud(positions: np.ndarray, sdf: np.ndarray) -> np.ndarray:
    """positions `(n, 3)` and their signed distances `(n,)` -> the cloud `(n, 4)` an editor encodes."""
    return np.concatenate([positions, np.asarray(sdf, dtype=np.float32)[:, None]], axis=1)


def warped_clouds(
    sdf: Callable[[np.ndarray], np.ndarray], positions: np.ndarray, handles, shifts, sigma: float = WARP_SIGMA
) -> list[np.ndarray]:
    """The shape of `sdf` warped with its handles, once per set of handle moves: handles `(k, 3)`, shifts
    `(T, k, 3)` -> T clouds `(n, 4)` at positions `(n, 3)`; a warped shape's SDF at p is the shape's at the
    warp's preimage of p (`geometry.warp`, width `sigma`)."""
    h = torch.as_tensor(handles, dtype=torch.float32)
    u = torch.as_tensor(shifts, dtype=torch.float32)
    points = torch.from_numpy(np.asarray(positions, dtype=np.float32)).expand(len(u), -1, -1)
    preimage = invert_warp(points, h.expand(len(u), -1, -1), u, sigma).numpy().astype(np.float64)
    return [sdf_cloud(positions, sdf(q)) for q in preimage]


def handle_encoder_response(
    editor,
    signed_distance_of: Callable[[str], Callable[[np.ndarray], np.ndarray]],
    ids: Sequence[str],
    translation: float = 0.08,
    stretch: float = 0.15,
    mesh_resolution: int = 96,
    bound: float = 1.1,
    warp_shift: float = 0.1,
    warp_sigma: float = WARP_SIGMA,
    warp_trials: int = 4,
    seed: int = 0,
) -> dict:
    """Translation and stretch responses of the editor's handle encoder (see the module docstring).

    signed_distance_of(shape_id) -> an exact SDF callable `(N, 3) -> (N,)` of the ground-truth shape.
    """
    if translation <= 0 or stretch <= 0:
        raise ValueError(f"translation and stretch must be > 0, got {translation}, {stretch}")
    pos = np.asarray(editor.encode_positions, dtype=np.float64)
    trans, stretched, skipped, read_num, read_den = [], [], 0, [], []
    stretched_tip: list[float] = []
    other_tip: list[float] = []
    gen = torch.Generator().manual_seed(int(seed))
    for shape_id in ids:
        sdf = signed_distance_of(shape_id)
        clouds = [sdf_cloud(pos, sdf(pos))]
        shifts = translation * np.eye(3)
        clouds += [sdf_cloud(pos, sdf(pos - t)) for t in shifts]
        mesh = extract_mesh(
            lambda p, sdf=sdf: np.asarray(sdf(p), dtype=np.float32), resolution=int(mesh_resolution), bound=bound
        )
        v, f = np.asarray(mesh.vertices, dtype=np.float64), np.asarray(mesh.faces)
        fits = len(f) > 0 and np.abs(v[:, 0]).max() * (1.0 + stretch) < bound
        if fits:
            one_sided = v.copy()
            one_sided[:, 0] = np.where(v[:, 0] > 0, (1.0 + stretch) * v[:, 0], v[:, 0])
            clouds += [
                sdf_cloud(pos, mesh_signed_distance(m, f, pos))
                for m in (v, v * np.array([1.0 + stretch, 1.0, 1.0]), one_sided)
            ]
        latents = editor.encode_many(clouds)
        h = [lat.handles.numpy().astype(np.float64) for lat in latents]
        trans += [float(((h[1 + a] - h[0]) @ shifts[a]).mean() / translation**2) for a in range(3)]
        if warp_trials > 0:
            u = ((torch.rand(int(warp_trials), *h[0].shape, generator=gen) * 2 - 1) * warp_shift).numpy()  # (T, k, 3)
            warped = editor.encode_many(warped_clouds(sdf, pos, h[0], u, warp_sigma))
            moved = np.stack([lat.handles.numpy().astype(np.float64) for lat in warped]) - h[0]
            read_num.append(float((moved * u).sum()))
            read_den.append(float((u**2).sum()))
        if fits:
            h_mesh, h_long, h_one = h[4], h[5], h[6]
            outer = np.argsort(-np.abs(h_mesh[:, 0]))[:2]
            stretched += [
                float((np.abs(h_long[j, 0]) - np.abs(h_mesh[j, 0])) / (stretch * np.abs(h_mesh[j, 0]))) for j in outer
            ]
            tip, other = int(h_mesh[:, 0].argmax()), int(h_mesh[:, 0].argmin())
            if h_mesh[tip, 0] > 0 > h_mesh[other, 0]:
                stretched_tip.append(float((h_one[tip, 0] - h_mesh[tip, 0]) / (stretch * h_mesh[tip, 0])))
                other_tip.append(
                    float((abs(h_one[other, 0]) - abs(h_mesh[other, 0])) / (stretch * abs(h_mesh[other, 0])))
                )
        else:
            skipped += 1
    return {
        "encoder_translation_response": float(np.median(trans)) if trans else float("nan"),
        "encoder_stretch_response": float(np.median(stretched)) if stretched else float("nan"),
        "encoder_response_shapes": len(list(ids)),
        "encoder_stretch_skipped": skipped,
        "asymmetric_stretched_tip": float(np.median(stretched_tip)) if stretched_tip else float("nan"),
        "asymmetric_other_tip": float(np.median(other_tip)) if other_tip else float("nan"),
        "encoder_warp_read": float(sum(read_num) / sum(read_den)) if read_den else float("nan"),
        "encoder_response_params": {
            "translation": float(translation),
            "stretch": float(stretch),
            "warp_shift": float(warp_shift),
            "warp_sigma": float(warp_sigma),
            "warp_trials": int(warp_trials),
            "warp_statistic": "pooled ratio of sums",
            "mesh_resolution": int(mesh_resolution),
            "statistic": "median",
        },
    }
