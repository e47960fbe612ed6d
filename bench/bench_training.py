"""Training throughput of the autoencoder stage (StyleAutoencoderModule), cpu and paper presets, fp32 and bf16:
five code paths of the same computation side by side (`PATHS`), the memory each keeps for its backward
pass, the counted FLOP rate against the matmul rate measured beside the steps, and (--profile) the time of each part
of a cpu-preset bf16 step and the share of it spent in matrix products (`step_profile.py`; torch.profiler: what a
rewrite that keeps the FLOPs can gain at most). On a CPU without AVX512-BF16 or AMX (bf16 emulated, orders of magnitude slower than fp32) the bf16
runs are skipped and fp32 is what counts.

Paths (`PATHS`), each one change on the one before where it can be: `reference` (every layer through
autograd: the plain decoder path, `nn.Sequential` PointNet layers, autograd's amax in every pool, the
handle warp's blend weights from the `(N, k, 3)` difference array); `autograd layers` (`max_over_points`
in the pools and the blend weights as one product, the layers still through autograd); `fused decoder`
(the decoder MLP's forward and backward written out, `SDFDecoder.fused_training`); `fused encoders` (the
PointNet layers' instead, `PointNetEmbedding.fused_layers`); `default` (what training runs).

    python bench/bench_training.py [--batch 16] [--uniform 2048] [--near 2048] [--steps 8] [--paper-steps 1] [--quick]
                                   [--profile] [--compile]

One step = ``compute_losses(batch)`` (every active loss of the preset: L_rec, L_ind, L_spen, L_rpen,
and L_d where the preset has it, the paper's) + ``backward`` + the module's own AdamW(AMSGrad)
``step``, outside Lightning (no logging, no dataloader). bf16 = ``torch.autocast("cpu", torch.bfloat16)``
around ``compute_losses`` (weights and optimiser stay fp32). The batch is real data: procedural airplanes
with exact SDFs, ``uniform`` at one shared random subset of positions (as the datamodule does) and ``near``
per shape.

shapes/s = batch / step time; points/s counts the SDF samples of the batch (batch x (uniform +
near)); the L_ind decode/re-encode runs on top (`losses.ind.points` per pair, all uniform points when None).
The paths take their steps in turn (step i of every path, then step i + 1), each with its own module built
from the same seed, so a host whose speed drifts slows all of them alike; `kept for the backward pass` is
the bytes of the distinct storages one forward pass saves for its backward pass (the activation memory).
The FLOP rate's denominator is the median rate of a 2048^3 matmul (the step's precision) timed between the
rounds, so it is the machine's speed at the time of the steps. The paper preset runs `reference` and
`default` only (its step holds GiBs; all paths in one process crowd a 24 GiB machine).
Step times are the median of the measured steps after a warm-up step; the process CPU time per step
is printed too (on a shared machine wall time includes waiting for the cores). The allocator is tuned as
the `shape-edit` CLI tunes it (large arrays stay on the heap instead of fresh mmaps).

Counted FLOP = 2 x the multiply-adds of the per-point layers (decoder on the L_rec and L_ind points, the
PointNet layers of every encoder pass), x 3 where gradients flow (forward, input and weight gradients;
x 2 for the frozen handle encoder's L_ind pass and, with `losses.ind.strategy=decoder_only`, the style
encoder's, which need input gradients only), latent columns and the per-shape heads excluded.
"""

from __future__ import annotations

import argparse
import resource
import time

import numpy as np
import torch
from common import (
    ResultTable,
    bf16_matmul_gflops,
    measured_matmul_gflops,
    median,
    preset_config,
    print_header,
)
from step_profile import optimizer_of, profile_parts

from datamodules.procedural import make_shape
from experiments.cli import tune_allocator
from geometry import warp
from geometry.sampling import near_surface_positions, uniform_positions
from lightning_modules.components.decoder import SDFDecoder
from lightning_modules.components.pointnet import PointNetEmbedding
from lightning_modules.config import network_config
from lightning_modules.style_autoencoder_module import StyleAutoencoderModule


def make_batch(batch: int, n_uniform: int, n_near: int, seed: int = 0) -> dict[str, torch.Tensor]:
    """uniform (B, Nu, 4), near (B, Ng, 4) float32 from procedural airplanes (exact SDF)."""
    positions = uniform_positions(n_uniform, seed=seed)
    uniform, near = [], []
    for i in range(batch):
        shape = make_shape("airplanes", i, seed)
        surface, _, _ = shape.sample_surface(max(n_near, 1024), seed=i)
        p = near_surface_positions(surface, n_near, seed=i)
        uniform.append(np.concatenate([positions, shape.sdf(positions)[:, None]], 1))
        near.append(np.concatenate([p, shape.sdf(p)[:, None]], 1))
    return {
        "uniform": torch.from_numpy(np.stack(uniform).astype(np.float32)),
        "near": torch.from_numpy(np.stack(near).astype(np.float32)),
    }


def counted_gflop(preset: str, batch: int, n_uniform: int, n_near: int) -> float:
    """Counted GFLOP of one training step (see the module docstring)."""
    cfg = preset_config(preset)
    net = network_config(cfg["network"])
    w, depth, skips = net.decoder.width, net.decoder.depth, set(net.decoder.skip_layers)
    xyz = SDFDecoder.from_config(net).xyz_dim  # what the MLP reads of a point
    decoder = xyz * w + sum(w * w + (xyz * w if i in skips else 0) for i in range(1, depth)) + w  # per point

    def pointnet(embed_widths: list[int]) -> int:
        widths = [4] + list(embed_widths)
        return sum(a * b for a, b in zip(widths[:-1], widths[1:]))

    f_h, f_s = pointnet(net.handle_encoder.embed_widths), pointnet(net.style_encoder.embed_widths)
    ind_cfg = cfg["losses"]["ind"]
    ind = ind_cfg["points"] or n_uniform
    pairs = batch - 1
    # L_ind's style half (decode + f_S re-encode) is skipped at style weight 0; with the decoder_only strategy its
    # f_S re-encode needs input gradients only, like f_H's.
    style_half = ind_cfg["style_weight"] > 0
    f_s_factor = 2 if ind_cfg["strategy"] == "decoder_only" else 3
    macs = (
        decoder * 3 * (batch * (n_uniform + n_near) + (2 if style_half else 1) * pairs * ind)  # L_rec, L_ind decodes
        + f_s * 3 * batch * n_uniform  # f_S trained
        + f_h * batch * n_uniform  # f_H forward only
        + f_s * (f_s_factor if style_half else 0) * pairs * ind  # L_ind's f_S re-encode
        + f_h * 2 * pairs * ind  # L_ind's f_H re-encode (input gradients)
    )
    return 2.0 * macs / 1e9


FAST_BLEND_WEIGHTS = warp.blend_weights
#: path -> (SDFDecoder.fused_training, PointNetEmbedding.fused_layers, PointNetEmbedding.fused_max_backward,
#: the blend weights as one product); the module docstring says what each is.
PATHS = {
    "reference": (False, False, False, False),
    "autograd layers": (False, False, True, True),
    "fused decoder": (True, False, True, True),
    "fused encoders": (False, True, True, True),
    "default": (SDFDecoder.fused_training, PointNetEmbedding.fused_layers, PointNetEmbedding.fused_max_backward, True),
}


def use_path(path: str) -> None:
    """Switch the code paths of `PATHS[path]` on (`use_path("default")` restores what training runs)."""
    decoder, layers, pool, blend = PATHS[path]
    SDFDecoder.fused_training, PointNetEmbedding.fused_layers, PointNetEmbedding.fused_max_backward = (
        decoder,
        layers,
        pool,
    )
    warp.blend_weights = FAST_BLEND_WEIGHTS if blend else warp.blend_weights_reference


def saved_for_backward_bytes(compute_losses, batch: dict, bf16: bool) -> int:
    """Bytes of the distinct storages one forward pass keeps for its backward pass (every tensor autograd or a
    hand-written `autograd.Function` saves, views of one array counted once): the step's activation memory."""
    storages: dict[int, int] = {}

    def pack(t: torch.Tensor) -> torch.Tensor:
        storage = t.untyped_storage()
        storages[storage.data_ptr()] = storage.nbytes()
        return t

    with torch.autograd.graph.saved_tensors_hooks(pack, lambda t: t):
        with torch.autocast("cpu", dtype=torch.bfloat16, enabled=bf16):
            compute_losses(batch)
    return sum(storages.values())


def bench(
    preset: str,
    batch: dict,
    bf16: bool,
    steps: int,
    warmup: int,
    paths: tuple[str, ...] = ("default",),
    compiled: bool = False,
) -> dict[str, dict]:
    """Steps of each of `paths` (PATHS, module docstring), taken in turn: step i of every path, then step i + 1,
    so that a machine whose speed drifts (a shared host) slows every path alike. Each path has its own module
    and optimiser, built from the same seed, and step i of every path draws from the same seed. compiled:
    `torch.compile` (inductor, static shapes) of the whole `compute_losses`; the first (warm-up) step then
    includes the compile time, reported as `first`."""
    cfg = preset_config(preset)
    runs = {}
    for path in paths:
        torch.manual_seed(0)
        module = StyleAutoencoderModule(network=cfg["network"], losses=cfg["losses"], optim=cfg["autoencoder"]["optim"])
        module.train()
        compute = torch.compile(module.compute_losses, dynamic=False) if compiled else module.compute_losses
        runs[path] = {
            "optimizer": optimizer_of(module),
            "compute": compute,
            "walls": [],
            "cpus": [],
            "losses": [],
            "first": 0.0,
        }
    probe = [torch.randn(2048, 2048).to(torch.bfloat16 if bf16 else torch.float32) for _ in range(2)]
    rates = []  # the matmul rate between rounds: the FLOP rate's denominator at the time of the steps
    for i in range(warmup + steps):
        if i >= warmup:
            t0 = time.perf_counter()
            torch.matmul(*probe)
            rates.append(2.0 * 2048**3 / (time.perf_counter() - t0) / 1e9)
        for path, run in runs.items():
            use_path(path)
            torch.manual_seed(1 + i)  # step i draws the same L_ind points on every path
            w0, c0 = time.perf_counter(), time.process_time()
            run["optimizer"].zero_grad(set_to_none=True)
            with torch.autocast("cpu", dtype=torch.bfloat16, enabled=bf16):
                total, _, _ = run["compute"](batch)
            total.backward()
            run["optimizer"].step()
            if i >= warmup:
                run["walls"].append(time.perf_counter() - w0)
                run["cpus"].append(time.process_time() - c0)
            elif i == 0:
                run["first"] = time.perf_counter() - w0
            run["losses"].append(float(total.detach()))
    for path, run in runs.items():
        use_path(path)
        run["saved"] = saved_for_backward_bytes(run["compute"], batch, bf16)
    use_path("default")
    return {
        path: {
            "saved_bytes": r["saved"],
            "matmul_rate": median(rates),
            "wall": median(r["walls"]),
            "wall_best": min(r["walls"]),
            "cpu": median(r["cpus"]),
            "loss_first": r["losses"][0],
            "first": r["first"],
            "finite": bool(np.isfinite(r["losses"]).all()),
            "loss_last": r["losses"][-1],
            "ind_points": cfg["losses"]["ind"]["points"],
        }
        for path, r in runs.items()
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--batch", type=int, default=16)
    parser.add_argument("--uniform", type=int, default=2048, help="uniform samples per shape (cpu preset: 2048)")
    parser.add_argument("--near", type=int, default=2048, help="near-surface samples per shape (cpu preset: 2048)")
    parser.add_argument("--steps", type=int, default=8, help="measured steps, cpu preset")
    parser.add_argument("--paper-steps", type=int, default=1, help="measured steps, paper preset")
    parser.add_argument("--presets", default="cpu,paper")
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--quick", action="store_true", help="batch 4, 1024 + 1024 points, 3 / 1 steps")
    parser.add_argument(
        "--profile", action="store_true", help="also time each part of a cpu-preset step (bf16 where native, else fp32)"
    )
    parser.add_argument(
        "--compile",
        action="store_true",
        help="also the cpu preset's default path under torch.compile (fp32 and bf16; compile time counted)",
    )
    args = parser.parse_args()
    if args.quick:
        args.batch, args.uniform, args.near, args.steps, args.paper_steps = 4, 1024, 1024, 3, 1
    tune_allocator()
    print_header("bench_training: autoencoder stage (compute_losses + backward + AdamW step)", args.threads)
    batch = make_batch(args.batch, args.uniform, args.near)
    points = args.batch * (args.uniform + args.near)
    print(f"batch: {args.batch} shapes x ({args.uniform} uniform + {args.near} near) = {points:,} SDF samples")
    bf16_rate, _, native = bf16_matmul_gflops()
    fp32_rate, _ = measured_matmul_gflops(torch.float32)
    print(
        f"measured 4096^3 matmul: fp32 {fp32_rate:.0f} GFLOP/s, bf16 {bf16_rate:.1f} GFLOP/s"
        + (
            ""
            if native
            else " (256^3 probe: no AVX512-BF16 or AMX, bf16 is emulated; bf16 steps skipped, "
            "the cpu preset trains in fp32 here and the goals apply to it)"
        )
    )
    # The goals apply to the precision the cpu preset trains in on this machine (trainer.precision=auto).
    precisions = (False, True) if native else (False,)
    table = ResultTable("autoencoder training throughput")
    plain_runs: dict[tuple[str, bool], dict] = {}  # (preset, bf16) -> the default path's figures
    for preset in args.presets.split(","):
        steps = args.steps if preset != "paper" else args.paper_steps
        flop = counted_gflop(preset, args.batch, args.uniform, args.near)
        for bf16 in precisions:
            mode = "bf16-autocast" if bf16 else "fp32"
            # The paper preset's step holds GiBs: every path in one process would crowd a 24 GiB machine.
            runs = bench(
                preset,
                batch,
                bf16,
                steps,
                warmup=1,
                paths=tuple(PATHS) if preset != "paper" else ("reference", "default"),
            )
            rate = runs["default"]["matmul_rate"]
            plain_runs[(preset, bf16)] = runs["default"]
            for name, r in runs.items():
                rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20
                print(
                    f"  {preset:5s} {mode:13s} {name:15s}: {r['wall']:.3f} s/step (best {r['wall_best']:.3f}, CPU {r['cpu']:.3f} "
                    f"s/step over {steps} steps), {1 / r['wall']:.2f} steps/s, {points / r['wall']:,.0f} points/s, "
                    f"{flop / r['wall']:.0f} counted GFLOP/s = {flop / r['wall'] / rate:.0%} of the {mode[:4]} matmul rate, "
                    f"loss {r['loss_first']:.3f} -> {r['loss_last']:.3f}, L_ind points/pair {r['ind_points'] or args.uniform}, "
                    f"kept for the backward pass {r['saved_bytes'] / 2**30:.2f} GiB, peak RSS {rss:.1f} GiB",
                    flush=True,
                )
            ref = runs["reference"]["wall"]
            # The goals: with native bf16, bf16 default >= 1.8x the reference and >= 50% of the bf16 matmul rate;
            # on an fp32-only CPU, fp32 default >= 80% of the fp32 matmul rate.
            goal = bf16 == native and preset == "cpu"
            speedup_goal = goal and native
            for name in list(runs)[1:]:
                fast = runs[name]["wall"]
                table.add(
                    f"{preset} {mode} steps/s reference -> {name}",
                    f"{1 / ref:.2f} -> {1 / fast:.2f} ({ref / fast:.2f}x)",
                    "1.8x" if speedup_goal and name == "default" else "",
                    ref / fast >= 1.8 if speedup_goal and name == "default" else None,
                )
            table.add(
                f"{preset} {mode} kept for the backward pass reference -> default",
                f"{runs['reference']['saved_bytes'] / 2**30:.2f} -> {runs['default']['saved_bytes'] / 2**30:.2f} GiB",
            )
            fast = runs["default"]["wall"]
            table.add(
                f"{preset} {mode} counted FLOP rate / matmul rate (default)",
                f"{flop / fast / rate:.0%} ({flop:.1f} GFLOP/step)",
                (">= 50%" if native else ">= 80%") if goal else "",
                flop / fast / rate >= (0.5 if native else 0.8) if goal else None,
            )
    if args.compile:
        for bf16 in precisions:
            mode = "bf16-autocast" if bf16 else "fp32"
            plain = plain_runs.get(("cpu", bf16)) or bench("cpu", batch, bf16, args.steps, warmup=1)["default"]
            compiled = bench("cpu", batch, bf16, args.steps, warmup=1, compiled=True)["default"]
            print(
                f"  cpu   {mode:13s} torch.compile: first step (compiling) {compiled['first']:.1f} s, then "
                f"{1 / compiled['wall']:.2f} steps/s against {1 / plain['wall']:.2f} default; losses finite: {compiled['finite']}",
                flush=True,
            )
            table.add(
                f"cpu {mode} steps/s default -> torch.compile",
                f"{1 / plain['wall']:.2f} -> {1 / compiled['wall']:.2f} "
                f"({plain['wall'] / compiled['wall']:.2f}x; compile {compiled['first']:.0f} s"
                f"{'' if compiled['finite'] else '; NaN losses'})",
            )
    if args.profile:
        mode = "bf16" if native else "fp32"
        parts, products = profile_parts("cpu", batch, bf16=native)
        print(f"cpu preset {mode} step, parts timed alone (s):")
        for name, seconds in parts.items():
            table.add(f"cpu {mode} part: {name}", f"{seconds:.4f} s ({seconds / parts['step']:.0%} of the step)")
        probe_rate, _ = measured_matmul_gflops(torch.bfloat16 if native else torch.float32, n=2048, repeats=3)
        product_rate = products["gflop"] / products["seconds"]
        table.add(
            f"cpu {mode} matrix products' share of the step (torch.profiler)",
            f"{products['share']:.0%} ({products['gflop']:.1f} GFLOP/step at {product_rate:.0f} GFLOP/s, "
            f"{product_rate / probe_rate:.0%} of a 2048^3 matmul's {probe_rate:.0f})",
        )
        table.add(
            f"cpu {mode} the most a rewrite at these FLOPs gains (nothing but the products, at their rate)",
            f"{1 / products['share']:.2f}x",
        )
    table.print()


if __name__ == "__main__":
    main()
