"""Hierarchical vs dense mesh extraction of a decoder SDF, and the analytic thin plate.

    python bench/bench_extraction.py [--resolution 256] [--fit-steps 400] [--refit] [--quick]

Decoder SDF: the ``cpu``-preset ``SDFDecoder`` with a FIXED latent is fitted (geometric init, 400
Adam steps of plain L1 on 4096 exact SDF samples near the surface and in the cube; under a minute on
an idle 2-core machine) to procedural airplane 0 (seed 0); the weights are cached under ``/tmp/latent_shape_edit_bench/`` so a re-run skips the fit
(``--refit`` forces it). A ``paper``-preset decoder (width 512, depth 8, skip at 4) is made to compute
the SAME function: the fitted network is embedded in its first units, x, y, z are carried through
the layers that do not see them as LeakyReLU pairs (v = (lrelu(v) - lrelu(-v)) / (1 + slope)), the
two extra layers carry the last hidden state the same way, the latent's contribution is folded into
the biases and every other weight is zero. Dense GEMMs do not skip zeros, so its cost is that of any
paper-size decoder, and both decoders represent a real shape with a clean surface.

Both methods call the decoder through the same ``sdf_fn`` with the same ``batch_size`` (65536).
Figures: decoder evaluations and wall time, dense / hierarchical (goals >= 20x, >= 10x), Hausdorff
distance between the two meshes (both ways, vertex to nearest vertex, which bounds the surface
Hausdorff from above) in voxels (goal <= 1) and the relative surface-area difference (goal <= 1%).
The paper decoder's dense 256^3 grid would take minutes, so it is compared at 128^3, and its
hierarchical 256^3 time is reported with the dense time ESTIMATED from the measured dense 128^3
throughput (marked as such). The thin plate is an analytic box 1.5 voxels thick at the target
resolution, placed between the coarse grid's planes so no coarse point lies inside it.
"""

from __future__ import annotations

import argparse
import hashlib
import math
import time
from pathlib import Path

import numpy as np
import torch
import trimesh
from common import ResultTable, preset_config, print_header
from scipy.spatial import cKDTree

from datamodules.procedural import make_shape
from geometry import primitives
from geometry.chamfer import chamfer_distance
from geometry.marching_cubes import coarse_stride, extract_mesh
from geometry.sampling import near_surface_positions, sample_mesh_surface, uniform_positions
from lightning_modules.components.decoder import SDFDecoder
from lightning_modules.config import network_config

BOUND = 1.1
BATCH = 65536
CACHE_DIR = Path("/tmp/latent_shape_edit_bench")


# ----------------------------------------------------------------------------------------- decoders
def preset_decoder(preset: str) -> SDFDecoder:
    return SDFDecoder.from_config(network_config(preset_config(preset)["network"]))


def geometric_init(dec: SDFDecoder, radius: float = 0.5) -> None:
    """SAL's geometric initialisation (Atzmon & Lipman 2020): the network starts close to the SDF of
    a sphere, so a short fit converges to a clean, nearly 1-Lipschitz SDF (closer to the exact airplane
    after the same steps than from the default initialisation: docs/experiments/benchmarks.md)."""
    with torch.no_grad():
        for layer in dec.layers:
            torch.nn.init.normal_(layer.weight, 0.0, math.sqrt(2.0) / math.sqrt(layer.out_features))
            torch.nn.init.zeros_(layer.bias)
        torch.nn.init.normal_(dec.output.weight, math.sqrt(math.pi) / math.sqrt(dec.width), 1e-4)
        torch.nn.init.constant_(dec.output.bias, -radius)


def fit_decoder(
    family: str, index: int, seed: int, steps: int, max_seconds: float, batch: int, refit: bool
) -> tuple[SDFDecoder, torch.Tensor, dict]:
    """The cpu-preset decoder fitted to one procedural shape; (decoder, latent (1, L), info).

    ``steps`` Adam steps (lr 1e-3 cosine to 1e-4) of plain L1 on ``batch`` exact SDF samples (3/4
    near the surface at sigmas 0.05 / 0.0158 / 0.005, 1/4 uniform in the cube); stops early after
    ``max_seconds`` (a loaded machine), in which case the fit is not cached.
    """
    dec = preset_decoder("cpu")
    key = hashlib.sha256(
        f"{family}-{index}-{seed}-{steps}-{batch}-{dec.width}-{dec.depth}-geo-v2".encode()
    ).hexdigest()[:12]
    path = CACHE_DIR / f"fit-{key}.pt"
    if path.is_file() and not refit:
        state = torch.load(path, map_location="cpu", weights_only=True)
        dec.load_state_dict(state["decoder"])
        info = {k: float(v) for k, v in state["info"].items()}
        info["cached"] = 1.0
        print(f"fitted decoder loaded from {path} (fit: {info['steps']:.0f} steps, {info['seconds']:.1f} s)")
        return dec.eval(), state["latent"], info

    shape = make_shape(family, index, seed)
    surface, _, _ = shape.sample_surface(100_000, seed=1)
    near = near_surface_positions(surface, 240_000, seed=2, sigmas=(0.05, 0.0158, 0.005))
    uni = uniform_positions(80_000, seed=3, bound=BOUND)
    pts = torch.from_numpy(np.concatenate([near, uni]))
    sdf = torch.from_numpy(shape.sdf(pts.numpy()).astype(np.float32))
    n_near = near.shape[0]
    gen = torch.Generator().manual_seed(0)
    torch.manual_seed(0)
    geometric_init(dec)
    latent = 0.1 * torch.randn(1, dec.latent_dim, generator=gen)
    lr0, lr1 = 1e-3, 1e-4
    opt = torch.optim.Adam(dec.parameters(), lr=lr0)
    print(
        f"fitting the cpu decoder to {family} {index} (seed {seed}): {steps} steps of {batch} points "
        f"(stops after {max_seconds:.0f} s) ...",
        flush=True,
    )
    start, step, loss = time.perf_counter(), 0, float("nan")
    n_near_batch = batch * 3 // 4
    while step < steps and time.perf_counter() - start < max_seconds:
        for g in opt.param_groups:
            g["lr"] = lr1 + 0.5 * (lr0 - lr1) * (1 + math.cos(math.pi * step / steps))
        idx = torch.cat(
            [
                torch.randint(0, n_near, (n_near_batch,), generator=gen),
                torch.randint(n_near, pts.shape[0], (batch - n_near_batch,), generator=gen),
            ]
        )
        loss_t = (dec(latent, pts[idx].unsqueeze(0))[0] - sdf[idx]).abs().mean()
        opt.zero_grad(set_to_none=True)
        loss_t.backward()
        opt.step()
        loss = loss_t.item()
        step += 1
    elapsed = time.perf_counter() - start
    dec.eval()
    with torch.inference_mode():
        test = torch.from_numpy(near_surface_positions(surface, 20_000, seed=9, sigmas=(0.0158,)))
        mae = float((dec(latent, test.unsqueeze(0))[0] - torch.from_numpy(shape.sdf(test.numpy()))).abs().mean())
    info = {"steps": float(step), "seconds": elapsed, "final_batch_l1": loss, "near_mae": mae, "cached": 0.0}
    print(f"fit: {step} steps in {elapsed:.1f} s, last batch L1 {loss:.4f}, near-surface MAE {mae:.4f}")
    if step == steps:
        CACHE_DIR.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(".tmp")
        torch.save({"decoder": dec.state_dict(), "latent": latent, "info": info}, tmp)
        tmp.replace(path)
        print(f"fit cached at {path}")
    else:
        print(f"WARNING: fit stopped by the {max_seconds:.0f} s limit after {step} of {steps} steps; not cached")
    return dec, latent, info


@torch.no_grad()
def embed_decoder(small: SDFDecoder, latent: torch.Tensor, big: SDFDecoder) -> None:
    """Set ``big``'s weights so that big(any latent, xyz) == small(latent, xyz) (see the module doc)."""
    ws, wb, a = small.width, big.width, small.negative_slope
    if big.negative_slope != a or big.depth < small.depth or 2 * ws > wb or ws + 6 > wb:
        raise ValueError(f"cannot embed a width-{ws} depth-{small.depth} decoder in width {wb} depth {big.depth}")
    inv = 1.0 / (1.0 + a)
    ls, lb = small.latent_dim, big.latent_dim
    for layer in big.layers:
        layer.weight.zero_()
        layer.bias.zero_()
    lat = latent.reshape(-1)
    eye3 = torch.eye(3)

    def xyz_cols(b: int) -> slice:  # xyz columns of big layer b
        return slice(lb, lb + 3) if b == 0 else slice(wb + lb, wb + lb + 3)

    for b in range(big.depth):
        W, bias = big.layers[b].weight, big.layers[b].bias
        big_sees_xyz = b == 0 or b in big.skip_layers
        if b < small.depth:
            sl = small.layers[b]
            sw = sl.weight
            # small layer b: hidden columns (none at layer 0), latent columns, xyz columns
            if b == 0:
                s_hidden, s_lat, s_xyz = None, sw[:, :ls], sw[:, ls : ls + 3]
            elif b in small.skip_layers:
                s_hidden, s_lat, s_xyz = sw[:, :ws], sw[:, ws : ws + ls], sw[:, ws + ls : ws + ls + 3]
            else:
                s_hidden, s_lat, s_xyz = sw, None, None
            bias[:ws] = sl.bias + (s_lat @ lat if s_lat is not None else 0.0)
            if s_hidden is not None:
                W[:ws, :ws] = s_hidden
            # xyz for this layer and for the carry: direct input, or the pair units of layer b-1
            if big_sees_xyz:
                cols = xyz_cols(b)
                if s_xyz is not None:
                    W[:ws, cols] = s_xyz
                W[ws : ws + 3, cols] = eye3
                W[ws + 3 : ws + 6, cols] = -eye3
            else:
                p, q = slice(ws, ws + 3), slice(ws + 3, ws + 6)
                if s_xyz is not None:
                    W[:ws, p] = s_xyz * inv
                    W[:ws, q] = -s_xyz * inv
                W[ws : ws + 3, p], W[ws : ws + 3, q] = eye3 * inv, -eye3 * inv
                W[ws + 3 : ws + 6, p], W[ws + 3 : ws + 6, q] = -eye3 * inv, eye3 * inv
        else:
            # identity layers: carry the small net's last hidden state h as pairs (lrelu(h), lrelu(-h))
            eye = torch.eye(ws)
            if b == small.depth:  # input units [0, ws) hold h itself
                W[:ws, :ws], W[ws : 2 * ws, :ws] = eye, -eye
            else:
                p, q = slice(0, ws), slice(ws, 2 * ws)
                W[:ws, p], W[:ws, q] = eye * inv, -eye * inv
                W[ws : 2 * ws, p], W[ws : 2 * ws, q] = -eye * inv, eye * inv
    big.output.weight.zero_()
    if big.depth == small.depth:
        big.output.weight[:, :ws] = small.output.weight
    else:
        big.output.weight[:, :ws] = small.output.weight * inv
        big.output.weight[:, ws : 2 * ws] = -small.output.weight * inv
    big.output.bias.copy_(small.output.bias)


class DecoderSDF:
    """``sdf_fn`` for extract_mesh: points (N, 3) float32 numpy -> (N,) float32, one shape's cache."""

    def __init__(self, decoder: SDFDecoder, latent: torch.Tensor) -> None:
        self.decoder = decoder.eval()
        with torch.inference_mode():
            self.cache = decoder.latent_cache(latent)
        self.evaluations = 0

    def __call__(self, points: np.ndarray) -> np.ndarray:
        self.evaluations += points.shape[0]
        with torch.inference_mode():
            return self.decoder.forward_cached(self.cache, torch.from_numpy(points).unsqueeze(0))[0].numpy()


# ----------------------------------------------------------------------------------------- metrics
def hausdorff(a: trimesh.Trimesh, b: trimesh.Trimesh) -> float:
    """Symmetric vertex-to-nearest-vertex Hausdorff distance (upper bound of the surface one)."""
    if len(a.vertices) == 0 or len(b.vertices) == 0:
        return float("inf")
    da, _ = cKDTree(b.vertices).query(a.vertices)
    db, _ = cKDTree(a.vertices).query(b.vertices)
    return float(max(da.max(), db.max()))


def voxel(resolution: int) -> float:
    return 2 * BOUND / (resolution - 1)


def compare(
    table: ResultTable, label: str, sdf_fn, resolution: int, dense_seconds_estimate: float | None = None, **hier_kwargs
) -> dict:
    """Run hierarchical then (unless an estimate is given) dense extraction; add the ratio rows."""
    hier, hs = extract_mesh(
        sdf_fn, resolution, bound=BOUND, method="hierarchical", batch_size=BATCH, return_stats=True, **hier_kwargs
    )
    print(
        f"  {label} hierarchical {resolution}^3: {hs['evaluations']:,} evaluations in {hs['seconds']:.1f} s "
        f"(coarse stride {hs['coarse_stride']}, per level {[lv['evaluations'] for lv in hs['levels']]}), "
        f"{len(hier.faces):,} faces",
        flush=True,
    )
    dense_evals = resolution**3
    result = {"hier": hier, "hier_stats": hs}
    if dense_seconds_estimate is None:
        dense, ds = extract_mesh(sdf_fn, resolution, bound=BOUND, method="dense", batch_size=BATCH, return_stats=True)
        print(
            f"  {label} dense {resolution}^3: {ds['evaluations']:,} evaluations in {ds['seconds']:.1f} s "
            f"({ds['evaluations'] / ds['seconds']:,.0f} points/s incl. marching cubes), {len(dense.faces):,} faces",
            flush=True,
        )
        result.update(dense=dense, dense_stats=ds)
        dense_seconds, tag = ds["seconds"], ""
    else:
        dense_seconds, tag = (
            dense_seconds_estimate,
            " (dense time ESTIMATED from dense throughput at a lower resolution)",
        )
    eval_ratio = dense_evals / hs["evaluations"]
    time_ratio = dense_seconds / hs["seconds"]
    # The ratio goals are set at 256^3; coarser grids have fewer refinement levels to gain from.
    at_goal = resolution >= 256
    table.add(
        f"{label} {resolution}^3 evaluations dense/hier",
        f"{dense_evals:,} / {hs['evaluations']:,} = {eval_ratio:.1f}x",
        ">= 20x" if at_goal else "(>= 20x at 256^3)",
        eval_ratio >= 20 if at_goal else None,
    )
    table.add(
        f"{label} {resolution}^3 wall time dense/hier",
        f"{dense_seconds:.1f} s / {hs['seconds']:.1f} s = {time_ratio:.1f}x{tag}",
        ">= 10x" if at_goal else "(>= 10x at 256^3)",
        time_ratio >= 10 if at_goal else None,
    )
    if "dense" in result:
        dense = result["dense"]
        hd = hausdorff(dense, hier) / voxel(resolution)
        area = abs(hier.area - dense.area) / dense.area
        table.add(f"{label} {resolution}^3 Hausdorff(hier, dense)", f"{hd:.3f} voxels", "<= 1 voxel", hd <= 1.0)
        table.add(
            f"{label} {resolution}^3 area difference",
            f"{100 * area:.3f}% (hier {hier.area:.4f}, dense {dense.area:.4f})",
            "<= 1%",
            area <= 0.01,
        )
        result.update(hausdorff_voxels=hd, area_diff=area)
    return result


def box_sdf(center, half, rotation: np.ndarray | None = None):
    """Exact (oriented) box SDF callable, float32 out like a decoder's."""
    return lambda p: primitives.box_sdf(p, center, half, rotation=rotation).astype(np.float32)


def thin_plate(table: ResultTable, resolution: int, tilted: bool) -> None:
    h = voxel(resolution)
    stride = coarse_stride(resolution)
    # Centred half-way between two coarse planes so the axis-aligned plate holds no coarse point.
    plane = (resolution // 2 // stride) * stride + stride // 2
    sdf = box_sdf(
        (0.013, -0.021, -BOUND + plane * h),
        (0.6, 0.5, 0.75 * h),
        primitives.rotation_about((1, 1, 0), 0.35) if tilted else None,
    )
    label = "thin plate " + ("tilted" if tilted else "axis-aligned")
    if not tilted:
        index = np.append(np.arange(0, resolution, stride), resolution - 1)
        axis = -BOUND + index * h
        g = np.stack(np.meshgrid(axis, axis, axis, indexing="ij"), -1).reshape(-1, 3).astype(np.float32)
        missed = bool(np.all(sdf(g) > 0))
        print(
            f"  {label}: 1.5 voxels = {1.5 * h:.4f} thick, coarse spacing {stride * h:.4f}; "
            f"coarse grid alone sees no inside point: {missed}"
        )
    hier, hs = extract_mesh(sdf, resolution, bound=BOUND, return_stats=True)
    dense, ds = extract_mesh(sdf, resolution, bound=BOUND, method="dense", return_stats=True)
    analytic = 2 * (1.2 * 1.0) + 2 * (1.2 + 1.0) * 1.5 * h
    hd = hausdorff(dense, hier) / h
    rel_dense = abs(hier.area - dense.area) / dense.area
    rel_analytic = abs(hier.area - analytic) / analytic
    bounds_err = float(np.abs(hier.bounds - dense.bounds).max()) / h if len(hier.vertices) else float("inf")
    print(
        f"  {label}: hierarchical {hs['evaluations']:,} evaluations ({resolution**3 / hs['evaluations']:.1f}x fewer), "
        f"area hier {hier.area:.4f} / dense {dense.area:.4f} / analytic {analytic:.4f}, "
        f"bounds differ by {bounds_err:.3f} voxels, {len(hier.faces):,} vs {len(dense.faces):,} faces"
    )
    ok = rel_dense <= 0.01 and hd <= 1.0 and bounds_err <= 1.0
    table.add(
        f"{label} {resolution}^3 recovered (area vs dense, Hausdorff, bbox)",
        f"area {100 * rel_dense:.3f}% off dense, {100 * rel_analytic:.2f}% off analytic; Hausdorff {hd:.3f} vox; "
        f"bbox {bounds_err:.3f} vox",
        "fully recovered (<=1%, <=1 voxel)",
        ok,
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--resolution", type=int, default=256)
    parser.add_argument(
        "--paper-resolution", type=int, default=128, help="grid of the paper decoder's dense comparison"
    )
    parser.add_argument("--fit-steps", type=int, default=400)
    parser.add_argument("--fit-batch", type=int, default=4096)
    parser.add_argument("--fit-max-seconds", type=float, default=300.0, help="stop the fit early on a loaded machine")
    parser.add_argument("--refit", action="store_true", help="ignore the cached fit under /tmp")
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--quick", action="store_true", help="128^3 cpu, 64^3 paper, 200-step fit")
    args = parser.parse_args()
    if args.quick:
        args.resolution, args.paper_resolution, args.fit_steps = 128, 64, 200
    print_header(
        "bench_extraction: hierarchical vs dense extraction of a decoder SDF (same decoder, same batching)",
        args.threads,
    )
    started = time.perf_counter()
    table = ResultTable("mesh extraction")
    small, latent, info = fit_decoder(
        "airplanes", 0, 0, args.fit_steps, args.fit_max_seconds, args.fit_batch, args.refit
    )
    table.add(
        "fit of the cpu decoder to airplane 0",
        f"{info['steps']:.0f} steps, {info['seconds']:.0f} s, near-surface MAE {info['near_mae']:.4f}"
        + (" (cached)" if info.get("cached") else ""),
    )
    big = preset_decoder("paper")
    embed_decoder(small, latent, big)
    big_latent = torch.zeros(1, big.latent_dim)
    with torch.inference_mode():
        probe = torch.rand(1, 20000, 3) * 2.2 - 1.1
        diff = float((big(big_latent, probe) - small(latent, probe)).abs().max())
    print(f"paper-size decoder (width {big.width}, depth {big.depth}) embeds the fit: max |difference| {diff:.2e}")
    table.add("paper decoder == cpu fit (max abs difference)", f"{diff:.2e}", "< 1e-4", diff < 1e-4)

    shape = make_shape("airplanes", 0, 0)
    surface, _, _ = shape.sample_surface(30_000, seed=5)

    print(f"\n[cpu decoder] {args.resolution}^3")
    cpu = compare(table, "cpu decoder", DecoderSDF(small, latent), args.resolution)
    cd = chamfer_distance(sample_mesh_surface(cpu["dense"], 30_000, seed=0)[0], surface)
    table.add(
        "cpu decoder dense mesh vs exact airplane (Chamfer)", f"{cd:.4f} ({cd / voxel(args.resolution):.2f} voxels)"
    )
    if cpu["hausdorff_voxels"] > 1.0 or cpu["area_diff"] > 0.01:
        print("  (goal missed with the defaults; trying dilate_all_levels=True)")
        compare(
            table,
            "cpu decoder dilate_all_levels",
            DecoderSDF(small, latent),
            args.resolution,
            dense_seconds_estimate=cpu["dense_stats"]["seconds"],
            dilate_all_levels=True,
        )

    print(f"\n[paper decoder] {args.paper_resolution}^3 (dense {args.resolution}^3 would take minutes)")
    paper = compare(table, "paper decoder", DecoderSDF(big, big_latent), args.paper_resolution)
    rate = paper["dense_stats"]["evaluations"] / paper["dense_stats"]["seconds"]
    if args.resolution != args.paper_resolution:
        print(
            f"\n[paper decoder] {args.resolution}^3 hierarchical; dense estimated at the measured {rate:,.0f} points/s"
        )
        compare(
            table,
            "paper decoder",
            DecoderSDF(big, big_latent),
            args.resolution,
            dense_seconds_estimate=args.resolution**3 / rate,
        )

    print(f"\n[analytic thin plate] {args.resolution}^3")
    for tilted in (False, True):
        thin_plate(table, args.resolution, tilted)
    table.add(
        "whole benchmark wall time",
        f"{time.perf_counter() - started:.0f} s",
        "< 600 s",
        time.perf_counter() - started < 600,
    )
    table.print()


if __name__ == "__main__":
    main()
