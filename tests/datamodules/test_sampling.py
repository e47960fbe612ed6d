"""The batch sampling kernels: random subsets without replacement, and the gather of a batch's rows."""

from __future__ import annotations

import pytest
import torch

from datamodules.sampling import gather_rows, random_subsets


@pytest.mark.parametrize("n_total, k", [(4096, 512), (64, 6), (64, 40), (10, 10), (10, 0)])
def test_random_subsets_are_distinct_indices_in_range(n_total, k):
    torch.manual_seed(0)
    subsets = random_subsets(300, n_total, k)
    assert subsets.shape == (300, k) and subsets.dtype == torch.long
    assert all(len(set(row.tolist())) == k for row in subsets)
    assert k == 0 or (subsets.min() >= 0 and subsets.max() < n_total)


@pytest.mark.parametrize("k", [6, 40])  # the first-draw table and the top-k keys
def test_random_subsets_draw_every_index_and_order_alike(k):
    """Sampling without replacement: every index in a row with probability k / n, and the first column (the
    draw order) uniform too; counts over 20,000 rows within 5 standard deviations of the binomial's mean."""
    torch.manual_seed(1)
    rows, n_total = 20_000, 64
    subsets = random_subsets(rows, n_total, k)
    counts = torch.bincount(subsets.flatten(), minlength=n_total).double()
    p = k / n_total
    assert ((counts - rows * p).abs() / (rows * p * (1 - p)) ** 0.5).max() < 5
    first = torch.bincount(subsets[:, 0], minlength=n_total).double()
    assert ((first - rows / n_total).abs() / (rows / n_total * (1 - 1 / n_total)) ** 0.5).max() < 5


def test_random_subsets_rows_short_of_distinct_draws_take_the_top_k_keys(monkeypatch):
    real_randint = torch.randint
    monkeypatch.setattr(torch, "randint", lambda high, size: torch.zeros(size, dtype=torch.long))  # one value only
    subsets = random_subsets(5, 1000, 20)
    monkeypatch.setattr(torch, "randint", real_randint)
    assert all(len(set(row.tolist())) == 20 for row in subsets) and subsets.max() < 1000


def test_gather_rows_is_indexing_by_shape_and_sample():
    array = torch.arange(5 * 7 * 2).view(5, 7, 2)
    index, columns = torch.tensor([3, 0, 3]), torch.tensor([[6, 0], [1, 2], [2, 6]])
    assert torch.equal(gather_rows(array, index, columns), array[index[:, None], columns])
    assert torch.equal(gather_rows(array[..., 0], index, columns), array[index[:, None], columns, 0])


def test_random_subsets_reject_more_than_there_are():
    with pytest.raises(ValueError, match="k=11, n_total=10"):
        random_subsets(2, 10, 11)
