"""`components.products.row_reduction`: the split product equals the one product."""

import pytest
import torch

from lightning_modules.components.products import SPLIT_ROWS, row_reduction


@pytest.mark.parametrize("rows", [SPLIT_ROWS - 2, SPLIT_ROWS, 3 * SPLIT_ROWS + 1, 4 * SPLIT_ROWS])
def test_exact_sums_of_integers(rows):
    # small integers: every partial and total sum is exact in fp32, whichever way the rows are split
    left = torch.ones(rows, 3)
    left[:, 1] = torch.arange(rows) % 7
    right = (torch.arange(rows * 2).view(rows, 2) % 5).float()
    truth = torch.stack([right.sum(0), ((torch.arange(rows) % 7)[:, None] * right).sum(0), right.sum(0)])
    assert torch.equal(row_reduction(left, right), truth)


def test_bf16_error_stays_at_one_rounding():
    g = torch.Generator().manual_seed(0)
    left, right = torch.randn(4 * SPLIT_ROWS, 16, generator=g), torch.randn(4 * SPLIT_ROWS, 24, generator=g)
    truth = left.double().t() @ right.double()
    one = torch.mm(left.bfloat16().t(), right.bfloat16()).double()
    split = row_reduction(left.bfloat16(), right.bfloat16()).double()
    assert split.dtype == one.dtype and split.shape == (16, 24)
    assert (split - truth).norm() <= 2 * (one - truth).norm() + 1e-9


def test_strided_inputs_split_like_contiguous_ones():
    # a block of a wider gradient (the decoder's skip layers write theirs into one array)
    wide = torch.randn(2 * SPLIT_ROWS, 10)
    block, inputs = wide[:, 2:6], torch.randn(2 * SPLIT_ROWS, 3)
    # fp32 sums of 16384 terms of size ~1 in another order: equal to ~1e-5 of their scale
    torch.testing.assert_close(row_reduction(block, inputs), block.t() @ inputs, rtol=1e-5, atol=1e-2)
