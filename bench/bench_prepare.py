"""Prepare throughput: shapes per second for procedural and mesh shapes at the default sample counts.

    python bench/bench_prepare.py [--shapes 8] [--family airplanes]

Mesh shapes are generated here (no downloads): unions of overlapping icospheres, subdivided boxes and
capsules (closed parts with internal faces, as in ShapeNet), and noisy open icospheres with a hole,
10k-50k faces each. Each configuration runs into a fresh temporary cache, once in-process and once
with 2 worker processes (pool start-up included).
"""

from __future__ import annotations

import argparse
import os
import platform
import resource
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import trimesh

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from datamodules.config import DataConfig  # noqa: E402
from datamodules.prepare import prepare_collection  # noqa: E402


def make_meshes(folder: Path, n: int, seed: int = 0) -> list[int]:
    """Write n meshes of 10k-50k faces into folder; returns their face counts."""
    rng = np.random.default_rng(seed)
    counts = []
    for i in range(n):
        if i % 2 == 0:
            parts = [trimesh.creation.icosphere(subdivisions=5, radius=0.5).apply_translation([0.0, 0.0, 0.0])]
            box = trimesh.creation.box(extents=(1.6, 0.3, 0.2)).subdivide_to_size(max_edge=0.05)
            parts.append(box.apply_translation([0.2 * rng.standard_normal(), 0.0, 0.1]))
            parts.append(
                trimesh.creation.capsule(height=1.2, radius=0.12, count=(32, 32)).apply_translation([0.0, 0.4, 0.0])
            )
            mesh = trimesh.util.concatenate(parts)
        else:
            mesh = trimesh.creation.icosphere(subdivisions=5, radius=0.6)
            mesh.vertices += rng.normal(0.0, 0.004, mesh.vertices.shape)
            keep = mesh.triangles_center[:, 0] < 0.57  # cut a hole: the mesh is open
            mesh = trimesh.Trimesh(mesh.vertices, mesh.faces[keep], process=False)
        mesh.export(folder / f"mesh_{i:02d}.ply")
        counts.append(len(mesh.faces))
    return counts


def _cpu_seconds() -> float:
    own, children = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + children.ru_utime + children.ru_stime


def run(cfg: DataConfig) -> tuple[float, float, int]:
    """(wall seconds, CPU seconds of this process and its finished workers, shapes prepared)."""
    start, cpu = time.perf_counter(), _cpu_seconds()
    collection = prepare_collection(cfg, progress=False)
    elapsed, cpu = time.perf_counter() - start, _cpu_seconds() - cpu
    if collection.failures:
        raise RuntimeError(f"benchmark shapes failed: {collection.failures}")
    return elapsed, cpu, collection.n_prepared_now


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--shapes", type=int, default=8, help="shapes per configuration")
    parser.add_argument("--family", default="airplanes")
    args = parser.parse_args()
    machine = platform.processor() or platform.machine()
    print(
        f"machine: {machine}, {os.cpu_count()} cores, Python {platform.python_version()}, load {os.getloadavg()[0]:.1f}"
    )
    defaults = DataConfig()
    print(f"samples per shape: {defaults.n_uniform} uniform, {defaults.n_near} near, {defaults.n_surface} surface")
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp) / "meshes"
        folder.mkdir()
        faces = make_meshes(folder, args.shapes)
        print(f"mesh shapes: {len(faces)} meshes, {min(faces)}-{max(faces)} faces")
        rows = []
        for label, base in (
            (f"procedural {args.family}", DataConfig(family=args.family, n_shapes=args.shapes)),
            ("mesh folder", DataConfig(source="mesh_folder", root=str(folder))),
        ):
            for workers in (1, 2):
                cache = Path(tmp) / f"cache-{len(rows)}"
                cfg = DataConfig(**{**base.__dict__, "workers": workers, "cache_dir": str(cache)})
                elapsed, cpu, n = run(cfg)
                rows.append((label, workers, n, elapsed))
                print(
                    f"{label:24s} workers={workers}: {n} shapes in {elapsed:6.2f} s = {n / elapsed:5.2f} shapes/s "
                    f"({cpu / n:5.2f} CPU s/shape)"
                )
        rerun_cfg = DataConfig(**{**base.__dict__, "workers": 2, "cache_dir": str(Path(tmp) / "cache-3")})
        elapsed, _, n = run(rerun_cfg)
        print(f"{'re-run (all cached)':24s} workers=2: {n} shapes prepared in {elapsed:6.2f} s")
    # Shared machines distort wall times; the load average says how much.
    print(f"load average (1, 5, 15 min): {', '.join(f'{x:.1f}' for x in os.getloadavg())}")


if __name__ == "__main__":
    main()
