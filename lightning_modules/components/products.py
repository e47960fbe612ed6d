"""Matrix products of the hand-written backward passes, in the layout the CPU's GEMM kernels run fastest."""

import torch

#: Rows from which `row_reduction` splits its reduction in two (below it the one product is as fast).
SPLIT_ROWS = 8192


def row_reduction(left: torch.Tensor, right: torch.Tensor) -> torch.Tensor:
    """`left.t() @ right`, a product that sums over the rows: left `(M, P)`, right `(M, Q)` -> `(P, Q)` (a layer's
    weight gradient over its M points: the output gradients against the inputs).

    Reducing over a long M into a small `(P, Q)` result runs well below the GEMM rate of the same FLOPs laid out
    the other way on CPU (bench/bench_training.py measures the step). For M >= `SPLIT_ROWS` and even, the rows
    are taken as two halves in one batched product and the two partial results added: the same sum, in a layout
    the kernels parallelise better. In bf16 each half is rounded once before the sum, which keeps the error at
    the size of the one product's rounding.
    """
    m = left.shape[0]
    if m < SPLIT_ROWS or m % 2:
        return torch.mm(left.t(), right)
    halves = torch.bmm(left.view(2, m // 2, -1).transpose(1, 2), right.view(2, m // 2, -1))
    return halves[0] + halves[1]
