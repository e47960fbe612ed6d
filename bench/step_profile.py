"""Where the time of one autoencoder training step goes (`bench_training.py --profile`): each part of the step
timed alone, and the share of the step spent in matrix products under torch.profiler.

The parts (encoders, the decoder for L_rec, L_ind, the cheap terms, the optimizer) tell which rewrite could pay
off; the matrix products' share is what a rewrite that keeps the FLOPs can gain at most, since the rest of the
step (elementwise passes, reductions, copies, Python) is all it could remove.
"""

from __future__ import annotations

import math
import time

import torch
from common import median, preset_config, time_all

from lightning_modules.style_autoencoder_module import StyleAutoencoderModule


def optimizer_of(module: StyleAutoencoderModule) -> torch.optim.Optimizer:
    conf = module.configure_optimizers()
    return conf["optimizer"] if isinstance(conf, dict) else conf


def profile_parts(preset: str, batch: dict, bf16: bool, repeats: int = 3) -> dict[str, float]:
    """Wall seconds of each part of one step, each run alone (forward + backward where it trains).

    encoders: f_H forward (frozen, no grad) + f_S/f_R forward and backward on the batch; decoder (L_rec):
    the decoder forward and backward on uniform + near points; L_ind: the swapped decodes and both
    re-encodes, forward and backward; L_d and penalties: the cheap terms; optimizer: the AdamW step;
    step: the whole step as `bench` runs it. The parts overlap the step only approximately (each is
    timed with its own backward), so they are shares, not a partition.
    """
    torch.manual_seed(0)
    cfg = preset_config(preset)
    module = StyleAutoencoderModule(network=cfg["network"], losses=cfg["losses"], optim=cfg["autoencoder"]["optim"])
    module.train()
    opt = optimizer_of(module)
    uniform, near = batch["uniform"], batch["near"]
    ctx = lambda: torch.autocast("cpu", dtype=torch.bfloat16, enabled=bf16)  # noqa: E731

    def encoders():
        with ctx():
            with torch.no_grad():
                module.handle_encoder(uniform)
            style, residual = module.style_encoder(uniform)
        (style.float().sum() + residual.float().sum()).backward()

    with torch.no_grad(), ctx():
        handles = module.handle_encoder(uniform)
    style_fixed = module.style_encoder(uniform)[0].detach()

    def decoder():
        xyz = torch.cat([uniform[..., :3], near[..., :3]], dim=1)
        with ctx():
            pred = module.decode(handles, style_fixed.requires_grad_(), xyz)
        pred.float().square().mean().backward()

    def independence():
        with ctx():
            loss = module._independence(uniform, handles, style_fixed.requires_grad_())
        loss.backward()

    def cheap_terms():
        from lightning_modules.losses import (
            distance_loss,
            input_distance,
            output_distance,
            successive_pairs,
            vector_penalty,
        )

        s = style_fixed.clone().requires_grad_()
        d_in = input_distance(*successive_pairs(uniform[..., 3]))
        d_out = output_distance(*successive_pairs(s), *successive_pairs(handles), module.handle_weights)
        (distance_loss(d_in, d_out) + vector_penalty(s)).backward()

    def step():
        opt.zero_grad(set_to_none=True)
        with ctx():
            total, _, _ = module.compute_losses(batch)
        total.backward()
        opt.step()

    step()  # gradients exist for the optimizer timing

    def optimizer():
        opt.step()

    parts = {
        "encoders": encoders,
        "decoder (L_rec)": decoder,
        "L_ind": independence,
        "L_d and penalties": cheap_terms,
        "optimizer": optimizer,
        "step": step,
    }
    times = {name: median(time_all(fn, repeats=repeats, warmup=1)) for name, fn in parts.items()}
    return times, matrix_products(step, repeats)


#: The ops that are matrix products, and where their (M, K) and (K, N) operands sit among the op's inputs.
_PRODUCT_OPERANDS = {"aten::mm": (0, 1), "aten::addmm": (1, 2), "aten::bmm": (0, 1), "aten::baddbmm": (1, 2)}


def matrix_products(step, repeats: int) -> dict[str, float]:
    """The matrix products of `repeats` steps under torch.profiler (the op shapes recorded): their share of
    the steps' wall time (`share`), their FLOP (`gflop`, counted from the shapes, per step) and their
    seconds (`seconds`, per step). The rest of the step (elementwise passes, reductions, copies, Python) is
    what any rewrite that keeps the FLOPs could remove."""
    from torch.profiler import ProfilerActivity, profile

    with profile(activities=[ProfilerActivity.CPU], record_shapes=True) as prof:
        t0 = time.perf_counter()
        for _ in range(repeats):
            step()
        wall = time.perf_counter() - t0
    seconds = flop = 0.0
    for event in prof.key_averages(group_by_input_shape=True):
        if event.key not in _PRODUCT_OPERANDS:
            continue
        a, b = (event.input_shapes[i] for i in _PRODUCT_OPERANDS[event.key])
        flop += 2.0 * math.prod(a) * b[-1] * event.count
        seconds += event.self_cpu_time_total / 1e6
    return {"share": seconds / wall, "gflop": flop / repeats / 1e9, "seconds": seconds / repeats}
