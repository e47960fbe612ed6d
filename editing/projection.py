"""The paper's editing algorithm (Section 3.4): handles move toward their targets a bounded step per round,
and every round projects the moved latent back onto the learned manifold (decode, re-encode). Also the
argument checks every editing operation shares, and symmetric editing (`mirror_symmetric`), an inference-time
option of the editor beyond the paper, which learns propagation instead of writing it.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, fields
from typing import Any

import numpy as np
import torch

from editing.codec import BOX_BOUND, Latent
from editing.shape_inputs import is_index

_NUMBER_KINDS = {"int": int, "float": float}

#: One projection round: handles (B, k, 3), style (B, S) -> re-encoded handles (B, k, 3), style (B, S).
Project = Callable[[torch.Tensor, torch.Tensor], tuple[torch.Tensor, torch.Tensor]]


def check_integer(name: str, value: Any, minimum: int = 1) -> int:
    """`value` as an int; ValueError naming `name` unless it is an integer (not a bool) >= minimum."""
    if (
        isinstance(value, bool)
        or not isinstance(value, (int, float, np.integer, np.floating))
        or not math.isfinite(value)
        or int(value) != value
        or value < minimum
    ):
        raise ValueError(f"{name} must be an integer >= {minimum}, got {value}")
    return int(value)


def plain_numbers(instance: Any) -> None:
    """Make every `int` / `float` field of a dataclass instance (a frozen one too) a plain number of that kind:
    configs give OmegaConf values, arrays numpy scalars, and results written as JSON should not depend on which."""
    for f in fields(instance):
        kind = _NUMBER_KINDS.get(f.type if isinstance(f.type, str) else getattr(f.type, "__name__", ""))
        if kind is not None:
            object.__setattr__(instance, f.name, kind(getattr(instance, f.name)))


def check_positive(name: str, value: float) -> float:
    """`value` as a float; ValueError naming `name` unless it is a positive finite number."""
    if not (math.isfinite(value) and value > 0):
        raise ValueError(f"{name} must be a positive finite number, got {value}")
    return float(value)


def validate_moves(
    moves: Mapping[Any, Any], n_handles: int, page_numbers: bool = False
) -> dict[int, tuple[float, float, float]]:
    """Check handle moves {handle_index: (x, y, z) target} -> {int: (x, y, z)}.

    Indices must be integers in 0..n_handles-1; with ``page_numbers`` (the browser editor, whose page sends
    numbers as floats or strings) integral floats and digit strings count as integers. Targets must be three
    finite numbers inside [-BOX_BOUND, BOX_BOUND]^3. ValueError naming the value and what is allowed.
    """
    k = int(n_handles)
    if not isinstance(moves, Mapping) or len(moves) == 0:
        raise ValueError(
            "no handle moves given: moves must be a non-empty mapping {handle_index: (x, y, z) target} "
            "(in the editor: drag a handle or set a target first)"
        )
    out: dict[int, tuple[float, float, float]] = {}
    for key, target in moves.items():
        if page_numbers and isinstance(key, str) and key.strip().lstrip("-").isdigit():
            key = int(key)
        numeric = page_numbers and isinstance(key, (float, np.floating)) and math.isfinite(key)
        if not (is_index(key) or numeric):
            raise ValueError(f"handle index {key!r} must be an integer in 0..{k - 1}")
        if float(key) != int(key) or not 0 <= int(key) < k:
            shown = int(key) if float(key) == int(key) else key
            raise ValueError(f"handle index {shown} is out of range: this model has {k} handles (0..{k - 1})")
        idx = int(key)
        try:
            t = np.asarray(target, dtype=np.float64)
        except (TypeError, ValueError):
            raise ValueError(f"target for handle {idx} must be 3 numbers (x, y, z), got {target!r}") from None
        if t.shape != (3,):
            raise ValueError(f"target for handle {idx} must be 3 numbers (x, y, z), got shape {t.shape}")
        if not np.all(np.isfinite(t)):
            raise ValueError(
                f"target for handle {idx} is {t.tolist()}: NaN and infinite coordinates are not allowed "
                "(each must be finite)"
            )
        if np.any(np.abs(t) > BOX_BOUND):
            raise ValueError(
                f"target for handle {idx} is {t.tolist()}: outside the allowed box [-{BOX_BOUND}, {BOX_BOUND}]^3"
            )
        out[idx] = (float(t[0]), float(t[1]), float(t[2]))
    return out


@dataclass(frozen=True)
class MirrorPlane:
    """Symmetric editing's mirror: each handle's partner `(k,)` and the plane x = `x`."""

    partner: torch.Tensor
    x: float


def mirror_plane_of(handles: torch.Tensor) -> MirrorPlane:
    """The mirror of handles (k, 3): each handle's partner is the handle nearest to its image in the plane
    x = mean x (itself when the pairing is not mutual or it lies on the plane), and the plane is the median of
    the midpoints (x_j + x_m(j)) / 2, which a single odd handle does not move."""
    ref = torch.as_tensor(handles, dtype=torch.float64).reshape(-1, 3)
    mirrored = ref.clone()
    mirrored[:, 0] = 2 * ref[:, 0].mean() - ref[:, 0]
    partner = torch.cdist(mirrored, ref).argmin(dim=1)
    own = torch.arange(len(ref))
    partner = torch.where(partner[partner] == own, partner, own)
    return MirrorPlane(partner, float((0.5 * (ref[:, 0] + ref[partner, 0])).median()))


def mirror_symmetric(handles: torch.Tensor, mirror: MirrorPlane) -> torch.Tensor:
    """handles (B, k, 3) -> their mirror-symmetric part (B, k, 3) about the plane x = c (`mirror_plane_of` of the
    start of an edit, held through it): with d_j = h_j - c e_x, M the reflection x -> -x and m(j) the partner
    of j, the result is c e_x + (d_j + M d_m(j)) / 2."""
    centre = torch.zeros(3, dtype=handles.dtype, device=handles.device)
    centre[0] = mirror.x
    d = handles - centre
    reflect = torch.tensor([-1.0, 1.0, 1.0], dtype=handles.dtype, device=handles.device)
    return centre + 0.5 * (d + d[:, mirror.partner.to(handles.device)] * reflect)


@dataclass
class EditResult:
    """Outcome of :func:`gradual_edit` (and ShapeEditor.edit).

    latent: the edited latent (style = the original style).
    trajectory: one dict per round, round 0 being the start:
        ``{"round": int, "handles": (k, 3) nested list (after re-encoding), "distance_to_target":
        {index: float}, "progress": float | None (mean decrease of the edited handles' distance in that
        round), "requested": {index: [x, y, z]} | None (where the round put the edited handles before
        decoding)}``.
    rounds: number of projection rounds run (0 when every target was already within reach).
    stopped_because: ``"max_rounds"``, ``"min_progress"`` or ``"target_reached"``.
    """

    latent: Latent
    trajectory: list[dict]
    rounds: int
    stopped_because: str


def step_toward(current: torch.Tensor, target: torch.Tensor, step: float) -> torch.Tensor:
    """current, target (..., 3) -> current moved toward target by at most `step` (Euclidean), (..., 3)."""
    delta = target - current
    norm = torch.linalg.norm(delta, dim=-1, keepdim=True)
    return current + delta * torch.clamp(step / torch.clamp(norm, min=1e-12), max=1.0)


def gradual_edit(
    project: Project,
    latent: Latent,
    targets: Mapping[int, tuple[float, float, float]],
    step: float,
    max_rounds: int,
    min_progress: float,
    pin: bool = False,
    on_round: Callable[[int, np.ndarray], None] | None = None,
) -> EditResult:
    """Move handles toward targets with the paper's gradual projection.

    targets: validated {handle_index: (x, y, z)} (:func:`validate_moves`). Each round moves every edited
    handle at most ``step`` toward its target, projects (h, s_original) and takes the re-encoded handles
    (how an edit propagates, e.g. to the mirrored wing); the style stays the original one. Stops after
    ``max_rounds``, when a round brings the edited handles (mean over them) less than ``min_progress``
    closer ("min_progress"; that round's result is kept), or when every edited handle is already closer
    than ``min_progress`` ("target_reached"). ``pin`` keeps the edited handles where each round put them
    (only the others come from the re-encoding). ``on_round(round, handles (k, 3))`` is called after every
    round (live feedback in the browser editor).
    """
    idx = torch.tensor(sorted(targets), dtype=torch.long)
    tgt = torch.tensor([targets[i] for i in idx.tolist()], dtype=torch.float32)  # (m, 3)
    style = latent.style.clone()
    handles = latent.handles.clone()

    def distances(h: torch.Tensor) -> torch.Tensor:
        return torch.linalg.norm(h[idx] - tgt, dim=-1)  # (m,)

    def record(
        r: int, h: torch.Tensor, d: torch.Tensor, progress: float | None, requested: torch.Tensor | None
    ) -> dict:
        return {
            "round": r,
            "handles": h.tolist(),
            "distance_to_target": {int(i): float(v) for i, v in zip(idx.tolist(), d.tolist())},
            "progress": progress,
            "requested": None
            if requested is None
            else {int(i): requested[j].tolist() for j, i in enumerate(idx.tolist())},
        }

    dist = distances(handles)
    trajectory = [record(0, handles, dist, None, None)]
    stopped = "max_rounds"
    rounds = 0
    # Within min_progress of every target no round can bring the required progress any more.
    tolerance = max(float(min_progress), 1e-6)
    for r in range(1, int(max_rounds) + 1):
        if float(dist.max()) < tolerance:
            stopped = "target_reached"
            break
        moved = handles.clone()
        moved[idx] = step_toward(handles[idx], tgt, step)
        new_h, _ = project(moved[None], style[None])
        handles = new_h[0].cpu()
        if pin:
            handles[idx] = moved[idx]
        new_dist = distances(handles)
        progress = float((dist - new_dist).mean())
        dist = new_dist
        rounds = r
        trajectory.append(record(r, handles, dist, progress, moved[idx]))
        if on_round is not None:
            on_round(r, handles.numpy().copy())
        if progress < min_progress:
            stopped = "min_progress"
            break
    return EditResult(Latent(handles, style), trajectory, rounds, stopped)
