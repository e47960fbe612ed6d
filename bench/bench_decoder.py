"""Decoder inference throughput (points/s) in fp32 and bf16 and the fraction of the fp32 peak it reaches.

    python bench/bench_decoder.py [--points 65536] [--repeats 3] [--threads 2] [--quick]

The cached-latent path (``SDFDecoder.latent_cache`` once, then ``forward_cached`` on one large
point batch) of the ``paper`` and ``cpu`` presets, under ``torch.inference_mode``, in three modes:
``fp32``; ``autocast-bf16`` (fp32 weights, ``torch.autocast("cpu", torch.bfloat16)``); ``bf16-weights``
(decoder, cache and points cast to bfloat16).

FLOP per point = 2 x the multiply-accumulates of every layer per point, the latent columns excluded
(they are computed once per shape in the cache): layer 0 ``3 W``, a skip layer ``(W + 3) W``, other
hidden layers ``W^2``, the output layer ``W``. Bias adds and activations are not counted.

Peaks: theoretical fp32 = cores x clock x 64 FLOP/cycle (AVX-512: 2 FMA units x 16 fp32 lanes x 2);
measured = the best GFLOP/s of a 4096^3 fp32 ``torch.matmul`` on the same threads (and bf16, for context:
on a CPU with AMX it runs in hardware). The goal (>= 50% of the fp32 peak) is checked against the
theoretical peak, by wall time and by process CPU time / threads (an estimate for dedicated cores
when other jobs share the machine).
Diagnostics: a batch-size sweep and the same layer GEMMs without activations (``gemm-only``, on the
whole batch at once) show where the time goes. The decoder's inference path runs the batch in chunks of
``SDFDecoder.inference_chunk_points`` points with the per-shape terms fused into the GEMMs, so it can beat
``gemm-only``: at 65,536 points every unchunked ``(N, 512)`` activation is a fresh 128 MB mmap whose page
faults cost more than the bias and activation passes.
"""

from __future__ import annotations

import argparse
import copy

import torch
import torch.nn.functional as F
from common import (
    ResultTable,
    bf16_matmul_gflops,
    measured_matmul_gflops,
    preset_config,
    print_header,
    theoretical_fp32_peak,
    time_best_cpu,
)

from lightning_modules.components.decoder import SDFDecoder
from lightning_modules.config import network_config


def flop_per_point(dec: SDFDecoder) -> int:
    """2 x MACs per point of the per-point part of the decoder (latent columns excluded)."""
    w = dec.width
    macs = 3 * w + w  # layer 0 (xyz columns) + output layer
    for i in range(1, dec.depth):
        macs += (w + 3) * w if i in dec.skip_layers else w * w
    return 2 * macs


def build(preset: str, seed: int = 0) -> tuple[SDFDecoder, torch.Tensor]:
    torch.manual_seed(seed)
    dec = SDFDecoder.from_config(network_config(preset_config(preset)["network"])).eval()
    latent = 0.1 * torch.randn(1, dec.latent_dim)
    return dec, latent


def runner(dec: SDFDecoder, latent: torch.Tensor, xyz: torch.Tensor, mode: str):
    """A no-argument callable evaluating one batch in ``mode``; returns it and its fp32 output."""
    if mode == "bf16-weights":
        d = copy.deepcopy(dec).to(torch.bfloat16)
        with torch.inference_mode():
            cache = d.latent_cache(latent.to(torch.bfloat16))
        x = xyz.to(torch.bfloat16)

        def fn():
            with torch.inference_mode():
                return d.forward_cached(cache, x)
    elif mode == "autocast-bf16":
        with torch.inference_mode():
            cache = dec.latent_cache(latent)

        def fn():
            with torch.inference_mode(), torch.autocast("cpu", dtype=torch.bfloat16):
                return dec.forward_cached(cache, xyz)
    elif mode == "fp32":
        with torch.inference_mode():
            cache = dec.latent_cache(latent)

        def fn():
            with torch.inference_mode():
                return dec.forward_cached(cache, xyz)
    else:
        raise ValueError(f"unknown mode {mode!r}")
    return fn


def gemm_only(dec: SDFDecoder, n: int):
    """The decoder's per-point GEMMs (same shapes, contiguous weights, all n points at once), no activation or bias."""
    ws = []
    for i, layer in enumerate(dec.layers):
        w = layer.weight.detach()
        if i == 0:
            ws.append(w[:, dec.code_dim :].contiguous())
        elif i in dec.skip_layers:
            ws.append(torch.cat([w[:, : dec.width], w[:, dec.width + dec.code_dim :]], 1).contiguous())
        else:
            ws.append(w.contiguous())
    ws.append(dec.output.weight.detach().contiguous())
    # What the MLP reads of a point (xyz, Fourier features, local codes): xyz_dim numbers.
    x0 = torch.rand(n, dec.xyz_dim)
    xs = torch.rand(n, dec.width + dec.xyz_dim)

    def fn():
        with torch.inference_mode():
            h = F.linear(x0, ws[0])
            for i, w in enumerate(ws[1:-1], start=1):
                h = F.linear(xs if i in dec.skip_layers else h, w)
            return F.linear(h, ws[-1])

    return fn


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--points", type=int, default=65536, help="points per forward_cached call")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--quick", action="store_true", help="fewer repeats, smaller points batch, no sweep")
    args = parser.parse_args()
    if args.quick:
        args.points, args.repeats = min(args.points, 16384), 2
    print_header("bench_decoder: SDF decoder inference throughput (cached latent, one large point batch)", args.threads)
    peak = theoretical_fp32_peak(torch.get_num_threads())
    print(f"theoretical fp32 peak: {peak.describe()}")
    threads = torch.get_num_threads()
    mm32, mm32_cpu = measured_matmul_gflops(torch.float32, n=2048 if args.quick else 4096)
    mm16, mm16_cpu, native = bf16_matmul_gflops(n=2048 if args.quick else 4096)
    print(
        f"measured peak: fp32 4096^3 torch.matmul {mm32:.1f} GFLOP/s ({100 * mm32 / peak.gflops:.0f}% of theoretical; "
        f"{mm32_cpu:.1f} by CPU time); bf16 matmul {mm16:.1f} GFLOP/s ({mm16_cpu:.1f} by CPU time; "
        f"{mm16 / mm32:.1f}x fp32{'' if native else '; 256^3 probe, emulated: no AVX512-BF16 or AMX, bf16 modes skipped'})"
    )
    print(
        "figures 'by CPU time' divide the work by process CPU seconds / threads: an estimate for dedicated cores "
        "when other jobs share them (spinning OpenMP threads count as busy, so it errs low)"
    )
    table = ResultTable("decoder throughput")
    table.add("theoretical fp32 peak", f"{peak.gflops:.1f} GFLOP/s", "")
    table.add(
        "measured fp32 matmul peak",
        f"{mm32:.1f} GFLOP/s ({100 * mm32 / peak.gflops:.0f}% of theoretical); by CPU time {mm32_cpu:.1f}",
        "",
    )
    table.add("measured bf16 matmul peak", f"{mm16:.1f} GFLOP/s; by CPU time {mm16_cpu:.1f}", "")

    xyz = torch.rand(1, args.points, 3) * 2.2 - 1.1
    for preset in ("paper", "cpu"):
        dec, latent = build(preset)
        fpp = flop_per_point(dec)
        print(
            f"\n[{preset}] decoder width {dec.width}, depth {dec.depth}, skips {dec.skip_layers}, latent {dec.latent_dim}: "
            f"{fpp / 1e6:.3f} MFLOP/point (per-point part), batch {args.points} points"
        )
        reference = None
        fp32_rate = None
        for mode in ("fp32", "autocast-bf16", "bf16-weights") if native else ("fp32",):
            fn = runner(dec, latent, xyz, mode)
            out = fn().float()
            if reference is None:
                reference = out
            err = (out - reference).abs().max().item()
            seconds, cpu = time_best_cpu(fn, repeats=args.repeats, warmup=1)
            rate, rate_cpu = args.points / seconds, args.points / (cpu / threads)
            gflops, gflops_cpu = rate * fpp / 1e9, rate_cpu * fpp / 1e9
            fp32_rate = fp32_rate or rate
            frac_theo, frac_meas = gflops / peak.gflops, gflops / mm32
            print(
                f"  {mode:14s} {rate:12,.0f} points/s  {gflops:7.1f} GFLOP/s  {100 * frac_theo:5.1f}% of theoretical "
                f"fp32 peak, {100 * frac_meas:5.1f}% of measured fp32 matmul  (x{rate / fp32_rate:.2f} vs fp32; "
                f"max |out - fp32| {err:.2e}); by CPU time {rate_cpu:,.0f} points/s = "
                f"{100 * gflops_cpu / peak.gflops:.1f}% of theoretical"
            )
            table.add(
                f"{preset} {mode} points/s",
                f"{rate:,.0f} ({gflops:.1f} GFLOP/s, x{rate / fp32_rate:.2f} vs fp32); by CPU time {rate_cpu:,.0f}",
            )
            table.add(
                f"{preset} {mode} fraction of fp32 peak",
                f"{100 * frac_theo:.1f}% theoretical / {100 * frac_meas:.1f}% measured "
                f"(by CPU time {100 * gflops_cpu / peak.gflops:.1f}% / {100 * gflops_cpu / mm32_cpu:.1f}%)",
                ">= 50% of fp32 peak",
                frac_theo >= 0.5,
            )
            table.add(
                f"{preset} {mode} fraction of fp32 peak, dedicated-core estimate (CPU time)",
                f"{100 * gflops_cpu / peak.gflops:.1f}% of theoretical",
                ">= 50% of fp32 peak",
                gflops_cpu / peak.gflops >= 0.5,
            )
        # Where the fp32 time goes: GEMMs alone of the same shapes.
        seconds, cpu = time_best_cpu(gemm_only(dec, args.points), repeats=args.repeats, warmup=1)
        gflops, gflops_cpu = args.points * fpp / seconds / 1e9, args.points * fpp / (cpu / threads) / 1e9
        print(
            f"  {'gemm-only fp32':14s} {args.points / seconds:12,.0f} points/s  {gflops:7.1f} GFLOP/s  "
            f"(same GEMMs on the whole batch at once, no bias/activation/chunking); by CPU time {gflops_cpu:.1f} GFLOP/s"
        )
        table.add(
            f"{preset} fp32 GEMMs alone",
            f"{args.points / seconds:,.0f} points/s ({gflops:.1f} GFLOP/s; by CPU time {gflops_cpu:.1f})",
        )
        if not args.quick and preset == "paper":
            print("  batch-size sweep (fp32):")
            for n in (4096, 16384, 65536, 262144):
                x = torch.rand(1, n, 3) * 2.2 - 1.1
                fn = runner(dec, latent, x, "fp32")
                seconds, cpu = time_best_cpu(fn, repeats=max(2, args.repeats - 1), warmup=1)
                print(
                    f"    {n:7d} points/call: {n / seconds:12,.0f} points/s ({n * fpp / seconds / 1e9:.1f} GFLOP/s); "
                    f"by CPU time {n / (cpu / threads):,.0f} points/s"
                )
                table.add(
                    f"paper fp32 points/s at batch {n}", f"{n / seconds:,.0f}; by CPU time {n / (cpu / threads):,.0f}"
                )
    table.print()


if __name__ == "__main__":
    main()
