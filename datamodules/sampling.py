"""The sampling kernels of a training batch: random subsets of each shape's samples and their gather.

A batch takes, per shape, a random subset of its near-surface and surface samples, and one random subset of
the shared uniform positions for all its shapes; these two functions are that work, batched over the rows
of a batch (no Python loop over shapes), because a batch's draw runs at every training step and over tens of
thousands of samples per shape (figures: docs/experiments/training-speed.md).
"""

from __future__ import annotations

import math

import torch


def gather_rows(array: torch.Tensor, index: torch.Tensor, columns: torch.Tensor) -> torch.Tensor:
    """array `(S, N, ...)`, shapes `index (B,)`, per-shape sample indices `columns (B, k)` -> `(B, k, ...)`,
    `array[index[:, None], columns]` as one `index_select` over the flattened first two axes (advanced
    indexing with two index tensors is slower on a batch's near samples: docs/experiments/benchmarks.md)."""
    flat = (index[:, None] * array.shape[1] + columns).flatten()
    return array.flatten(0, 1).index_select(0, flat).view(*columns.shape, *array.shape[2:])


def random_subsets(rows: int, n_total: int, k: int) -> torch.Tensor:
    """`(rows, k)` long indices into range(n_total): each row a uniformly random k-subset in random order
    (sampling without replacement), from the torch RNG.

    Each row draws a little more than the expected number of uniform indices it takes to meet k distinct ones
    (n_total ln(n_total / (n_total - k))) and keeps its first k distinct ones in draw order: sequential
    sampling that skips repeats, which is sampling without replacement. A value's first draw is found by a
    scatter of draw positions (min) into an `(rows, n_total)` int32 table, a fill where a permutation or the
    top k of n_total random keys sorts or selects over n_total per row (the top-k draw was most of a
    canonicalizer batch's time: docs/experiments/training-speed.md). A row that met fewer than k
    distinct indices (improbable: the margin is 4 standard deviations and more) and every row of a large k
    (k > n_total / 8, where the table is no cheaper than the keys) take the top k of random keys instead."""
    if not 0 <= k <= n_total:
        raise ValueError(f"random_subsets: need 0 <= k <= n_total, got k={k}, n_total={n_total}")

    def top_k_keys(n_rows: int) -> torch.Tensor:  # sorted keys: the subset in random order
        return torch.rand(n_rows, n_total).topk(k, dim=1).indices

    if k > n_total // 8:
        return top_k_keys(rows)
    n_draws = int(math.ceil(n_total * math.log(n_total / (n_total - k)) + 4 * math.sqrt(k) + 16))
    draws = torch.randint(n_total, (rows, n_draws))
    position = torch.arange(n_draws, dtype=torch.int32).expand(rows, -1)
    first_draw = torch.full((rows, n_total), n_draws, dtype=torch.int32).scatter_reduce_(1, draws, position, "amin")
    kept = first_draw.gather(1, draws) == position  # (rows, n_draws): a value's first draw
    rank = kept.cumsum(dim=1)
    # The first k kept draws go to their columns; every other draw to a spare column k, then cut off.
    column = torch.where(kept & (rank <= k), rank - 1, k)
    subsets = torch.empty(rows, k + 1, dtype=torch.long).scatter_(1, column, draws)[:, :k]
    short = rank[:, -1] < k
    if bool(short.any()):
        subsets[short] = top_k_keys(int(short.sum()))
    return subsets
