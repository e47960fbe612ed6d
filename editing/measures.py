"""Latent-space and segmentation measures on top of the editing API (paper Section 4.3, Appendix B), as
the evaluation protocols (experiments/protocols/) and the training callbacks (callbacks/) report them.

Each function takes a :class:`editing.api.ShapeEditor` first and runs under its inference mode; the editor
exposes them as methods of the same names (:class:`MeasureMethods`). Every latent measure goes through the paper's projection P(h, s) =
encode(decode(h, s)) with the trained encoders only; the editor's inference-time options (a decoder fit, symmetric
editing) enter only :func:`outward_edit`, when asked for, and are reported apart. The paper's projection is
two-sided, so the measures come in pairs: a plausible edit is kept (:func:`toward_shape_kept`), implausible
change is removed (:func:`handle_noise_left`, :func:`noise_left`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
from scipy.optimize import linear_sum_assignment

from editing.codec import BOX_BOUND, inference
from editing.projection import EditResult, check_integer, check_positive, plain_numbers


@dataclass(frozen=True)
class EditProbe:
    """The sizes of the editability measures below, one set for the training-time check
    (callbacks/edit_projection.py) and the evaluation's protocol 1c (experiments/protocols/latent_properties.py),
    so that both take the same edits.

    shift: random handle shifts U[-shift, shift] per coordinate (:func:`edit_retention`); noise: the amplitude
    of the handle noise U[-noise, noise] (:func:`handle_noise_left`; the training-time check adds as much SDF
    noise, :func:`noise_left`); trials: random draws per shape of those measures; toward_fraction: how far a
    shape moves toward another's handles (:func:`toward_shape_kept`); surface_distance: the handle move of
    :func:`surface_follows_handle`; edit_offset: the outward move of the full edit (:func:`outward_edit`).
    """

    shift: float = 0.1
    noise: float = 0.03
    trials: int = 4
    toward_fraction: float = 0.3
    surface_distance: float = 0.15
    edit_offset: float = 0.2

    def __post_init__(self) -> None:
        plain_numbers(self)


@dataclass
class EditRetention:
    """Outcome of :func:`edit_retention` (fractions of the shift, see there)."""

    kept: float
    base_error: float
    lost: float


@dataclass
class OutwardEdit:
    """Outcome of :func:`outward_edit`: the edited and the mirrored handle's indices, the target, the fraction
    of the requested move kept, the mirror's motion as a fraction of it, and the edit itself."""

    handle: int
    mirror: int
    target: list
    kept: float
    mirror_ratio: float
    result: EditResult


@inference
def noise_left(editor: Any, shape: Any, noise: float = 0.03, seed: int = 0, n_trials: int = 1) -> float:
    """Fraction of SDF noise left after one decode/encode (paper Section 4.3, 59.5% on chairs).

    Each fixed-position sample's distance d_i is shifted by e_i ~ U[-noise, noise]; the noised cloud is
    encoded and decoded at the same positions. Definition used: the remaining noise is measured against
    the clean shape's reconstruction (encode/decode of the un-noised cloud), not the raw input, so the
    autoencoder's reconstruction error is not counted as noise:
        noise_left = mean_i |dec(enc(d + e))_i - dec(enc(d))_i| / mean_i |e_i|.
    With n_trials > 1, n_trials independent noisings run as one batch and the ratio uses the means over
    all of them.
    """
    check_positive("noise", noise)
    n_trials = check_integer("n_trials", n_trials)
    clean = editor._fixed_sdf(shape).to(editor.device)  # (n,)
    gen = torch.Generator().manual_seed(int(seed))
    eps = ((torch.rand(n_trials, clean.shape[0], generator=gen) * 2 - 1) * noise).to(editor.device)
    batch = torch.cat([clean[None], clean[None] + eps])  # (1 + T, n)
    h, s = editor._encode_sdf(batch)
    dec = editor._decode_batch(h, s, editor._positions_t())
    left = (dec[1:] - dec[:1]).abs().mean()
    return float(left / eps.abs().mean())


@inference
def edit_retention(editor: Any, shape: Any, shift: float = 0.1, seed: int = 0, n_trials: int = 1) -> EditRetention:
    """How much of a random handle shift survives one decode/encode, with the re-encoding's own bias
    taken out (Section 4.3's experiment, measured so that each number means one thing).

    Every handle is shifted by u ~ U[-shift, shift]^3; the unshifted and the shifted latents are
    decoded at the fixed positions and re-encoded in one batch: hb = P(h0, s), hs = P(h0 + u, s).
        kept       = sum <hs - hb, u> / sum ||u||^2            (1: the shift is kept, 0: reverted)
        base_error = mean_j ||hb_j - h0_j|| / mean_j ||u_j||     (the re-encoding's bias, apart)
        lost       = mean_j ||hs_j - (h0_j + u_j)|| / mean_j ||u_j||   (the paper's "edit lost")
    Sums and means run over the handles and the n_trials shifts.
    """
    check_positive("shift", shift)
    t = check_integer("n_trials", n_trials)
    latent = editor.encode(shape)
    gen = torch.Generator().manual_seed(int(seed))
    u = (torch.rand(t, *latent.handles.shape, generator=gen) * 2 - 1) * shift  # (T, k, 3)
    hb, hs = _project_shifted(editor, latent, u)
    u_norm = torch.linalg.norm(u, dim=-1).mean()
    return EditRetention(
        kept=float(((hs - hb) * u).sum() / (u * u).sum()),
        base_error=float(torch.linalg.norm(hb[0] - latent.handles, dim=-1).mean() / u_norm),
        lost=float(torch.linalg.norm(hs - (latent.handles + u), dim=-1).mean() / u_norm),
    )


@inference
def toward_shape_kept(editor: Any, shape: Any, other: Any, fraction: float = 0.3) -> float:
    """Share of a plausible edit kept by one projection: every handle of `shape` moved `fraction` of the way to
    `other`'s handles (u = fraction (h_other - h), the style kept), <P(h + u) - P(h), u> / ||u||^2 (1: kept,
    0: reverted; the identity projection gives 1, a constant one 0)."""
    check_positive("fraction", fraction)
    start, goal = editor.encode(shape), editor.encode(other)
    u = float(fraction) * (goal.handles - start.handles)
    if float((u * u).sum()) == 0:
        raise ValueError("toward_shape_kept: the two shapes have the same handles, so there is no move")
    return float(directed_kept(editor, start, u[None].numpy())[0])


def handle_noise_left(editor: Any, shape: Any, amplitude: float = 0.03, seed: int = 0, n_trials: int = 1) -> float:
    """Share of small independent handle noise u ~ U[-amplitude, amplitude]^(k x 3) left after one projection,
    sum <P(h + u) - P(h), u> / sum ||u||^2 over n_trials draws (:func:`edit_retention`'s kept at this shift): an
    implausible change the projection should remove (a linear projection of rank r in 3k dimensions leaves
    r / 3k of isotropic noise)."""
    return edit_retention(editor, shape, shift=amplitude, seed=seed, n_trials=n_trials).kept


@inference
def directed_kept(editor: Any, shape: Any, shifts: Any) -> np.ndarray:
    """:func:`edit_retention`'s kept for given handle shifts, one number per shift: shifts `(T, k, 3)`
    (e.g. away from and toward the collection's mean handles) -> `(T,)` with
    kept_t = <hs_t - hb, u_t> / ||u_t||^2, the unshifted and the T shifted latents re-encoded in one batch."""
    latent = editor.encode(shape)
    u = torch.as_tensor(np.asarray(shifts, dtype=np.float32))
    if u.ndim != 3 or tuple(u.shape[1:]) != tuple(latent.handles.shape):
        raise ValueError(
            f"directed_kept: shifts must have shape (T, {', '.join(map(str, latent.handles.shape))}), "
            f"got {tuple(u.shape)}"
        )
    norm2 = (u * u).flatten(1).sum(1)
    if not bool((norm2 > 0).all()):
        raise ValueError("directed_kept: every shift must be non-zero")
    hb, hs = _project_shifted(editor, latent, u)
    return (((hs - hb) * u).flatten(1).sum(1) / norm2).numpy()


def _project_shifted(editor: Any, latent: Any, u: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """The latent's handles unshifted and shifted by each of u `(T, k, 3)`, decoded and re-encoded in one
    batch (the style fixed) -> hb `(1, k, 3)`, hs `(T, k, 3)` on the CPU."""
    handles = torch.cat([latent.handles[None], latent.handles[None] + u])  # (1 + T, k, 3)
    projected, _ = editor._project(handles, latent.style[None].expand(len(handles), -1))
    projected = projected.cpu()
    return projected[:1], projected[1:]


def edit_lost(editor: Any, shape: Any, shift: float = 0.1, seed: int = 0, n_trials: int = 1) -> float:
    """The paper's fraction of a random handle shift lost by re-encoding (Section 4.3: 58-75% on chairs):
    mean_j ||h'_j - (h_j + u_j)|| / mean_j ||u_j||. It mixes reverting with the re-encoding's bias;
    :func:`edit_retention` separates the two."""
    return edit_retention(editor, shape, shift=shift, seed=seed, n_trials=n_trials).lost


@inference
def surface_follows_handle(editor: Any, shape: Any, distance: float = 0.15, samples: int = 2048) -> float:
    """How far the decoded surface follows a moved handle, with no projection: the handle farthest from
    the handles' centroid c moves ``distance`` further away from c; on the ray from c through it, the
    outermost zero crossing of the decoded SDF is found before (on the ray inside the box) and after
    (on the ray extended by ``distance`` beyond the box: a part next to the box wall that follows the
    handle leaves the box), to 1/``samples`` of the ray, then refined linearly. Returns
    (t_after - t_before) / distance (1: the surface moved as far as the handle); NaN when either SDF has
    no crossing on its ray.
    """
    check_positive("distance", distance)
    latent = editor.encode(shape)
    handles = latent.handles.double()
    centroid = handles.mean(dim=0)
    j = int(torch.linalg.norm(handles - centroid, dim=-1).argmax())
    direction = handles[j] - centroid
    direction = direction / torch.linalg.norm(direction).clamp_min(1e-12)
    moved = latent.handles.clone()
    moved[j] = (handles[j] + distance * direction).float()
    inside = _ray_to_box(centroid.numpy(), direction.numpy(), BOX_BOUND)
    t = (inside + distance) * np.linspace(0.0, 1.0, int(samples))
    points = (centroid.numpy()[None] + t[:, None] * direction.numpy()[None]).astype(np.float32)
    sdf = (
        editor._decode_batch(torch.stack([latent.handles, moved]), latent.style[None].expand(2, -1), points)
        .cpu()
        .numpy()
    )
    in_box = t <= inside
    before, after = _outermost_crossing(t[in_box], sdf[0, in_box]), _outermost_crossing(t, sdf[1])
    return float((after - before) / distance)


@inference
def outward_edit(editor: Any, shape: Any, offset: float = 0.2, pin: bool = False, **edit_kwargs: Any) -> OutwardEdit:
    """The full edit: ShapeEditor.edit moves the outermost handle (largest |x|, a wing tip on airplanes)
    ``offset`` outward along x with the paper's gradual rounds (edit_kwargs: the editor's options, e.g.
    ``fit_steps`` or ``mirror``; none: what was learned); then the start and the result are re-encoded in one
    batch through the paper's projection (so the re-encoding's own bias cancels) and
        kept         = <P(h_end)_j - P(h_0)_j, r> / ||r||^2     (r: the requested move of handle j)
        mirror_ratio = <P(h_end)_m - P(h_0)_m, M r> / <P(h_end)_j - P(h_0)_j, r>
    where m is the handle nearest to j's mirror image M h_j (M: x -> -x; the collections are mirror
    symmetric about x = 0). mirror_ratio is NaN when j is its own mirror or did not move.
    """
    check_positive("offset", offset)
    latent = editor.encode(shape)
    h = latent.handles.double()
    j = int(h[:, 0].abs().argmax())
    direction = torch.tensor([float(torch.sign(h[j, 0])) or 1.0, 0.0, 0.0], dtype=torch.float64)
    target = (h[j] + offset * direction).clamp(-BOX_BOUND, BOX_BOUND)
    mirror = torch.tensor([-1.0, 1.0, 1.0], dtype=torch.float64)
    m = int(torch.linalg.norm(h - h[j] * mirror, dim=-1).argmin())
    result = editor.edit(latent, {j: target.numpy()}, pin=pin, **edit_kwargs)
    start_end, _ = editor._project(
        torch.stack([latent.handles, result.latent.handles]), latent.style[None].expand(2, -1)
    )
    motion = (start_end[1] - start_end[0]).cpu().double()
    request = target - h[j]
    along = float(motion[j] @ request)
    kept = along / max(float(request @ request), 1e-12)
    ratio = float(motion[m] @ (request * mirror)) / along if m != j and abs(along) > 1e-12 else float("nan")
    return OutwardEdit(handle=j, mirror=m, target=target.tolist(), kept=kept, mirror_ratio=ratio, result=result)


def _ray_to_box(origin: np.ndarray, direction: np.ndarray, bound: float) -> float:
    """Length t >= 0 at which origin + t * direction (unit) leaves the box [-bound, bound]^3 (origin inside)."""
    with np.errstate(divide="ignore"):
        exits = np.where(
            direction > 0, (bound - origin) / direction, np.where(direction < 0, (-bound - origin) / direction, np.inf)
        )
    return float(max(0.0, exits.min()))


def _outermost_crossing(t: np.ndarray, sdf: np.ndarray) -> float:
    """Largest t where sdf changes sign along a ray, linearly interpolated; NaN when it never does."""
    sign = sdf <= 0
    change = np.nonzero(sign[:-1] != sign[1:])[0]
    if len(change) == 0:
        return float("nan")
    i = change[-1]
    a, b = float(sdf[i]), float(sdf[i + 1])
    return float(t[i] + (t[i + 1] - t[i]) * (a / (a - b) if a != b else 0.5))


def labelled_subset(labels: np.ndarray, n_points: int, rng: np.random.Generator) -> np.ndarray:
    """Sorted indices of up to `n_points` of the labelled points (label >= 0) of `labels (M,)`, drawn without
    replacement by `rng` (which draws even when they are all taken, so later draws do not depend on it);
    every labelled point, with no draw, when `n_points` is 0."""
    known = np.flatnonzero(np.asarray(labels) >= 0)
    if n_points <= 0:
        return known
    return np.sort(rng.choice(known, size=min(int(n_points), len(known)), replace=False))


def labelled_points(
    data: Any, labels: np.ndarray, n_points: int, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray]:
    """Up to `n_points` of a collection shape's labelled surface points, drawn by :func:`labelled_subset` from
    `labels (M,)` (the labels of `data["surface_points"] (M, 3)`) -> (points (m, 3) float32, their labels (m,))."""
    pick = labelled_subset(labels, n_points, rng)
    return np.asarray(data["surface_points"], dtype=np.float32)[pick], np.asarray(labels)[pick]


def score_segmentation(pred: np.ndarray, truth: np.ndarray, n_parts: int) -> dict:
    """Score a segmentation against part labels after Hungarian mapping of predicted to true labels.

    pred, truth: (M,) int labels in 0..n_parts-1 (truth < 0 = unknown; those points are ignored).
    Returns dict(accuracy: float, mean_iou: float, per_part_iou: list[float] (n_parts,), mapping:
    list[int] (pred label -> truth label)). IoU is BAE-Net style: a part absent from both the mapped
    prediction and the truth scores 1.
    """
    pred = np.asarray(pred).reshape(-1)
    truth = np.asarray(truth).reshape(-1)
    if pred.shape != truth.shape:
        raise ValueError(f"pred and truth must have the same shape (M,), got {pred.shape} and {truth.shape}")
    n_parts = check_integer("n_parts", n_parts)
    known = truth >= 0
    pred, truth = pred[known].astype(np.int64), truth[known].astype(np.int64)
    if len(truth) == 0:
        raise ValueError("truth has no known labels (all < 0): nothing to score")
    for name, arr in (("pred", pred), ("truth", truth)):
        if arr.min() < 0 or arr.max() >= n_parts:
            raise ValueError(f"{name} labels must be in 0..{n_parts - 1}, got values {arr.min()}..{arr.max()}")
    confusion = np.zeros((n_parts, n_parts), dtype=np.int64)
    np.add.at(confusion, (pred, truth), 1)
    row, col = linear_sum_assignment(-confusion)
    mapping = np.arange(n_parts)
    mapping[row] = col
    mapped = mapping[pred]
    accuracy = float(np.mean(mapped == truth))
    ious = []
    for p in range(n_parts):
        inter = np.sum((mapped == p) & (truth == p))
        union = np.sum((mapped == p) | (truth == p))
        ious.append(1.0 if union == 0 else float(inter / union))
    return {"accuracy": accuracy, "mean_iou": float(np.mean(ious)), "per_part_iou": ious, "mapping": mapping.tolist()}


class MeasureMethods:
    """The measures as methods of :class:`editing.api.ShapeEditor` (each calls the function of its name)."""

    def noise_left(self, shape: Any, noise: float = 0.03, seed: int = 0, n_trials: int = 1) -> float:
        """:func:`editing.measures.noise_left` of a shape."""
        return noise_left(self, shape, noise=noise, seed=seed, n_trials=n_trials)

    def edit_retention(self, shape: Any, shift: float = 0.1, seed: int = 0, n_trials: int = 1) -> EditRetention:
        """:func:`editing.measures.edit_retention` of a shape."""
        return edit_retention(self, shape, shift=shift, seed=seed, n_trials=n_trials)

    def toward_shape_kept(self, shape: Any, other: Any, fraction: float = 0.3) -> float:
        """:func:`editing.measures.toward_shape_kept` of a shape toward another."""
        return toward_shape_kept(self, shape, other, fraction=fraction)

    def handle_noise_left(self, shape: Any, amplitude: float = 0.03, seed: int = 0, n_trials: int = 1) -> float:
        """:func:`editing.measures.handle_noise_left` of a shape."""
        return handle_noise_left(self, shape, amplitude=amplitude, seed=seed, n_trials=n_trials)

    def directed_kept(self, shape: Any, shifts: Any) -> np.ndarray:
        """:func:`editing.measures.directed_kept` of a shape."""
        return directed_kept(self, shape, shifts)

    def edit_lost(self, shape: Any, shift: float = 0.1, seed: int = 0, n_trials: int = 1) -> float:
        """:func:`editing.measures.edit_lost` of a shape."""
        return edit_lost(self, shape, shift=shift, seed=seed, n_trials=n_trials)

    def surface_follows_handle(self, shape: Any, distance: float = 0.15, samples: int = 2048) -> float:
        """:func:`editing.measures.surface_follows_handle` of a shape."""
        return surface_follows_handle(self, shape, distance=distance, samples=samples)

    def outward_edit(self, shape: Any, offset: float = 0.2, pin: bool = False, **edit_kwargs: Any) -> OutwardEdit:
        """:func:`editing.measures.outward_edit` of a shape."""
        return outward_edit(self, shape, offset=offset, pin=pin, **edit_kwargs)
