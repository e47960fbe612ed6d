"""Autocast for hand-written `autograd.Function`s (autocast casts the inputs of the ops it knows, not theirs)."""

import torch


def autocast_inputs(*tensors: torch.Tensor | None) -> list[torch.Tensor | None]:
    """`tensors` in the dtype autocast gives a matrix product on their device (unchanged outside autocast),
    cast by autograd-tracked copies so their gradients come back in the original dtypes: what a
    hand-written `autograd.Function` needs to run under autocast as the layers it replaces would."""
    device = next(t for t in tensors if t is not None).device.type
    if not torch.is_autocast_enabled(device):
        return list(tensors)
    dtype = torch.get_autocast_dtype(device)
    return [None if t is None else t.to(dtype) for t in tensors]
