"""The paper's variation generator (Section 4.3): plausible variations of a shape by moving one handle at a
time toward the same handle of another shape, through the projection (decode, re-encode) that keeps an edit
on the learned manifold. Runs inside :meth:`editing.api.ShapeEditor.variations` (its inference mode).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import torch

from editing.codec import Latent
from editing.projection import check_integer, check_positive, step_toward


def variations(
    editor: Any,
    shape: Any,
    n: int,
    pool: Sequence[Any] | None = None,
    rounds: int = 4,
    step: float = 0.075,
    seed: int = 0,
) -> list[Latent]:
    """The paper's variation generator (Section 4.3): n latents, each moving one random handle toward
    the same handle of another random pool shape over ``rounds`` projection rounds (at most ``step``
    per round), style free (each round keeps the re-encoded style). All n variations are decoded and
    encoded as one batch.

    pool: shapes/latents to draw targets from; None = the collection (without the shape itself).
    """
    n, rounds = check_integer("n", n), check_integer("rounds", rounds)
    check_positive("step", step)
    base = editor.encode(shape)
    if pool is None:
        if editor.collection is None:
            raise ValueError("variations needs a pool of shapes: give pool=[...] or an editor with a collection")
        ids = list(editor.collection.shape_ids)
        own = editor.inputs.own_id(shape)
        pool = [s for s in ids if s != own] or ids
    if len(pool) == 0:
        raise ValueError("variations pool is empty: give at least one shape")
    rng = np.random.default_rng(seed)
    k = int(base.handles.shape[0])
    picks = rng.integers(0, len(pool), size=n)
    handle_idx = torch.from_numpy(rng.integers(0, k, size=n)).long()
    uniq = sorted(set(int(p) for p in picks))
    pool_latents = dict(zip(uniq, editor.encode_many([pool[i] for i in uniq])))
    targets = torch.stack([pool_latents[int(p)].handles[int(h)] for p, h in zip(picks, handle_idx)])  # (n, 3)
    handles = base.handles[None].repeat(n, 1, 1)  # (n, k, 3)
    style = base.style[None].repeat(n, 1)  # (n, S)
    rows = torch.arange(n)
    for _ in range(rounds):
        moved = handles.clone()
        moved[rows, handle_idx] = step_toward(handles[rows, handle_idx], targets, step)
        handles, style = (t.cpu() for t in editor._project(moved, style))
    return [Latent(handles[i], style[i]) for i in range(n)]
