"""SDF preparation speed and sign accuracy on a 20k-face OPEN mesh: geometry/mesh_sdf vs trimesh and mesh_to_sdf.

    python bench/bench_sdf.py [--uniform 32768] [--near 32768] [--trimesh-points 2000] [--extra-site DIR] [--quick]

Test mesh: an icosphere (radius 0.6, 5120 faces) and a grid-triangulated box "wing" (1.6 x 0.3 x 0.2, 15k faces)
concatenated without boolean union (so, as in ShapeNet, faces of each part lie inside the other),
then a cap of the sphere (face centroids with z > 0.55, 4% of its solid angle) removed: the mesh is
open. Exact SDF: min(sphere, box). Query points per shape: the default sample counts, 32768 uniform
in [-1.1, 1.1]^3 and 32768 near the surface (exact surface samples + N(0, 0.05) / N(0, 0.0158)).

Sign accuracy is measured against the exact SDF's sign on the points "away from the hole"
(farther than 0.1 from every removed face) and away from the surface by more than 2e-3 (the
icosphere's chord error is 6e-4, below it the polyhedron and the sphere may legitimately differ);
the excluded counts are printed.

Timings per shape (the work done once per mesh and per query point is all counted):
- ours: ``MeshSignedDistance(V, F)`` (internal-face test + AABB tree) and its call on all points;
- trimesh: ``trimesh.proximity.signed_distance`` (needs ``rtree``) on a fresh copy of the mesh. It is slow, so it is
  timed on a subset (``--trimesh-points``, half uniform half near) after a 10-point call that builds
  its acceleration structures; per shape = build + per-point time x all points (EXTRAPOLATED);
- mesh_to_sdf (when importable; it needs pyrender): run in a subprocess (it must import OpenGL first); ``surface_point_method="scan"``
  (its default, needs an OpenGL context) is tried, then ``"sample"`` (10M surface samples, its
  default count) with ``sign_method="normal"``, on all points.

The baselines' packages are not project dependencies; install them outside the project's venv:
``pip install --target /tmp/bench_site --no-deps rtree mesh-to-sdf pyrender PyOpenGL six freetype-py
"pyglet<2"`` (``--extra-site DIR``, default /tmp/bench_site when present; appended to sys.path).
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import trimesh
from common import ResultTable, print_header
from scipy.spatial import cKDTree

from geometry.mesh_sdf import MeshSignedDistance
from geometry.sampling import near_surface_positions, uniform_positions

SPHERE_R = 0.6
SPHERE_C = np.array([0.0, 0.0, 0.0])
BOX_C = np.array([0.15, 0.0, 0.05])
BOX_HALF = np.array([0.8, 0.15, 0.1])
HOLE_Z = 0.55
DEFAULT_SITE = "/tmp/bench_site"


def grid_box(center: np.ndarray, half: np.ndarray, spacing: float) -> trimesh.Trimesh:
    """Closed box surface (outward faces) triangulated on a regular grid of about ``spacing``."""
    counts = np.maximum(1, np.round(2 * half / spacing).astype(int))
    verts, faces = [], []
    offset = 0
    for axis in range(3):
        u, v = [a for a in range(3) if a != axis]
        for side in (-1.0, 1.0):
            gu = np.linspace(-half[u], half[u], counts[u] + 1)
            gv = np.linspace(-half[v], half[v], counts[v] + 1)
            uu, vv = np.meshgrid(gu, gv, indexing="ij")
            p = np.zeros((uu.size, 3))
            p[:, axis], p[:, u], p[:, v] = side * half[axis], uu.ravel(), vv.ravel()
            i = np.arange(counts[u])[:, None] * (counts[v] + 1) + np.arange(counts[v])[None, :]
            a, b, c, d = i, i + counts[v] + 1, i + counts[v] + 2, i + 1
            quads = np.stack([a, b, c, d], -1).reshape(-1, 4) + offset
            tris = np.concatenate([quads[:, [0, 1, 2]], quads[:, [0, 2, 3]]])
            verts.append(p)
            faces.append(tris)
            offset += len(p)
    mesh = trimesh.Trimesh(np.concatenate(verts) + center, np.concatenate(faces), process=True)
    mesh.fix_normals()
    return mesh


def make_open_mesh(spacing: float = 0.015) -> tuple[trimesh.Trimesh, np.ndarray]:
    """The open test mesh (about 20k faces) and the (H, 3) centroids of the faces removed to open it."""
    sphere = trimesh.creation.icosphere(subdivisions=4, radius=SPHERE_R)
    box = grid_box(BOX_C, BOX_HALF, spacing)
    centres = sphere.triangles_center
    hole = centres[:, 2] > HOLE_Z
    opened = trimesh.Trimesh(sphere.vertices, sphere.faces[~hole], process=False)
    mesh = trimesh.util.concatenate([opened, box])
    return mesh, centres[hole]


def exact_sdf(p: np.ndarray) -> np.ndarray:
    sphere = np.linalg.norm(p - SPHERE_C, axis=1) - SPHERE_R
    q = np.abs(p - BOX_C) - BOX_HALF
    box = np.linalg.norm(np.maximum(q, 0.0), axis=1) + np.minimum(q.max(axis=1), 0.0)
    return np.minimum(sphere, box)


def exact_surface(n: int, seed: int) -> np.ndarray:
    """Points (n, 3) on the union's surface (sphere and box surface samples outside the other part)."""
    rng = np.random.default_rng(seed)
    out = []
    while sum(len(o) for o in out) < n:
        v = rng.standard_normal((n, 3))
        s = SPHERE_C + SPHERE_R * v / np.linalg.norm(v, axis=1, keepdims=True)
        box = trimesh.creation.box(extents=2 * BOX_HALF)
        b = trimesh.sample.sample_surface(box, n, seed=int(rng.integers(1 << 31)))[0] + BOX_C
        cand = np.concatenate([s, b])
        out.append(cand[np.abs(exact_sdf(cand)) < 1e-9])
    return np.concatenate(out)[:n]


def sign_stats(pred: np.ndarray, exact: np.ndarray, keep: np.ndarray) -> tuple[float, float]:
    """(fraction of correct signs on ``keep``, mean |pred - exact| on ``keep``)."""
    ok = (pred[keep] < 0) == (exact[keep] < 0)
    return float(ok.mean()), float(np.abs(pred[keep] - exact[keep]).mean())


def m2s_worker(args: list[str]) -> None:
    """Subprocess entry: mesh_to_sdf on IN.npz -> OUT.npz (sdf, seconds)."""
    in_path, out_path, method, site = args
    if site:
        sys.path.append(site)
    if method == "scan":
        os.environ.setdefault("PYOPENGL_PLATFORM", "egl")
    import mesh_to_sdf  # noqa: PLC0415 (must come before anything imports OpenGL)

    data = np.load(in_path)
    mesh = trimesh.Trimesh(data["vertices"], data["faces"], process=False)
    np.random.seed(0)
    start = time.perf_counter()
    sdf = mesh_to_sdf.mesh_to_sdf(mesh, data["points"], surface_point_method=method, sign_method="normal")
    np.savez(out_path, sdf=np.asarray(sdf, dtype=np.float32), seconds=time.perf_counter() - start)


def run_mesh_to_sdf(mesh: trimesh.Trimesh, points: np.ndarray, site: str, timeout: float) -> tuple[str, dict | str]:
    """Try mesh_to_sdf (scan, then sample) in a subprocess; (method, result dict) or (reason, message)."""
    with tempfile.TemporaryDirectory() as tmp:
        in_path = Path(tmp) / "in.npz"
        np.savez(in_path, vertices=mesh.vertices, faces=mesh.faces, points=points)
        errors = []
        for method in ("scan", "sample"):
            out_path = Path(tmp) / f"out-{method}.npz"
            cmd = [
                sys.executable,
                str(Path(__file__).resolve()),
                "--m2s-worker",
                str(in_path),
                str(out_path),
                method,
                site,
            ]
            try:
                proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)
            except subprocess.TimeoutExpired:
                errors.append(f"{method}: timed out after {timeout:.0f} s")
                continue
            if proc.returncode == 0 and out_path.is_file():
                res = np.load(out_path)
                return method, {"sdf": res["sdf"], "seconds": float(res["seconds"]), "errors": errors}
            last = (proc.stderr.strip().splitlines() or ["no output"])[-1]
            errors.append(f"{method}: {last[:160]}")
        return "unavailable", "; ".join(errors)


def trimesh_baseline(
    table: ResultTable,
    mesh: trimesh.Trimesh,
    points: np.ndarray,
    ours_sdf: np.ndarray,
    exact: np.ndarray,
    keep: np.ndarray,
    args: argparse.Namespace,
    t_ours: float,
) -> None:
    """trimesh.proximity.signed_distance on a subset of the points, extrapolated to all of them."""
    n = points.shape[0]
    rng = np.random.default_rng(3)
    half = args.trimesh_points // 2
    sub = np.concatenate(
        [
            rng.choice(args.uniform, half, replace=False),
            args.uniform + rng.choice(args.near, args.trimesh_points - half, replace=False),
        ]
    )
    fresh = trimesh.Trimesh(mesh.vertices.copy(), mesh.faces.copy(), process=False)
    start = time.perf_counter()
    trimesh.proximity.signed_distance(fresh, points[:10])
    t_build = time.perf_counter() - start
    start = time.perf_counter()
    tm_sdf = -np.asarray(trimesh.proximity.signed_distance(fresh, points[sub]), dtype=np.float64)  # + inside there
    t_sub = time.perf_counter() - start
    t_trimesh = t_build + t_sub * n / len(sub)
    sub_keep = keep[sub]
    acc_tm = float(((tm_sdf < 0) == (exact[sub] < 0))[sub_keep].mean())
    acc_ours_sub = float(((ours_sdf[sub] < 0) == (exact[sub] < 0))[sub_keep].mean())
    print(
        f"  trimesh.proximity.signed_distance: build {t_build:.2f} s + {t_sub:.2f} s for {len(sub)} points -> "
        f"{t_trimesh:.1f} s/shape EXTRAPOLATED to {n} points; signs {100 * acc_tm:.2f}% correct on the subset "
        f"(ours on the same subset {100 * acc_ours_sub:.2f}%)"
    )
    ratio = t_trimesh / t_ours
    table.add(
        "trimesh signed_distance shapes/s (extrapolated)",
        f"{1 / t_trimesh:.4f} ({t_trimesh:.1f} s/shape; signs {100 * acc_tm:.2f}%)",
    )
    table.add("speed ratio ours vs trimesh", f"{ratio:.0f}x", ">= 20x", ratio >= 20)


def main() -> None:
    if len(sys.argv) > 1 and sys.argv[1] == "--m2s-worker":
        m2s_worker(sys.argv[2:])
        return
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--uniform", type=int, default=32768)
    parser.add_argument("--near", type=int, default=32768)
    parser.add_argument("--trimesh-points", type=int, default=2000)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument(
        "--extra-site",
        default=DEFAULT_SITE if Path(DEFAULT_SITE).is_dir() else "",
        help="directory holding rtree, mesh_to_sdf and pyrender (pip install --target)",
    )
    parser.add_argument("--no-mesh-to-sdf", action="store_true")
    parser.add_argument("--m2s-timeout", type=float, default=300.0)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--quick", action="store_true", help="trimesh on 500 points, 1 repeat")
    args = parser.parse_args()
    if args.quick:
        args.trimesh_points, args.repeats = 500, 1
    if args.extra_site:
        sys.path.append(args.extra_site)
    print_header("bench_sdf: signed distance of a 20k-face open mesh (per-shape SDF preparation)", args.threads)
    mesh, hole_centres = make_open_mesh()
    print(
        f"test mesh: {len(mesh.faces):,} faces, {len(mesh.vertices):,} vertices, watertight={mesh.is_watertight}, "
        f"{len(hole_centres)} faces removed (hole); parts overlap (internal faces present)"
    )
    surface = exact_surface(20000, seed=0)
    points = np.concatenate(
        [uniform_positions(args.uniform, seed=1), near_surface_positions(surface, args.near, seed=2)]
    ).astype(np.float32)
    n = points.shape[0]
    exact = exact_sdf(points.astype(np.float64))
    far_from_hole = cKDTree(hole_centres).query(points)[0] > 0.1
    off_surface = np.abs(exact) > 2e-3
    keep = far_from_hole & off_surface
    print(
        f"query points: {args.uniform} uniform + {args.near} near = {n}; sign check on {keep.sum():,} "
        f"({(~far_from_hole).sum():,} within 0.1 of the hole and {(far_from_hole & ~off_surface).sum():,} within 2e-3 "
        f"of the surface excluded)"
    )
    table = ResultTable("SDF preparation")

    # ours
    def ours() -> np.ndarray:
        return MeshSignedDistance(mesh.vertices, mesh.faces)(points)

    times = []
    for _ in range(args.repeats):
        start = time.perf_counter()
        ours_sdf = ours()
        times.append(time.perf_counter() - start)
    t_ours = min(times)
    acc_ours, mae_ours = sign_stats(ours_sdf, exact, keep)
    acc_ours_all, _ = sign_stats(ours_sdf, exact, off_surface)
    print(
        f"  ours (geometry/mesh_sdf): {t_ours:.3f} s/shape = {1 / t_ours:.2f} shapes/s, signs {100 * acc_ours:.3f}% "
        f"correct away from the hole ({100 * acc_ours_all:.2f}% incl. near the hole), mean |error| {mae_ours:.2e}"
    )

    table.add("ours shapes/s (20k-face open mesh, 65536 points)", f"{1 / t_ours:.2f} ({t_ours:.2f} s/shape)")
    table.add(
        "ours sign accuracy away from the hole",
        f"{100 * acc_ours:.3f}% of {keep.sum():,} points",
        ">= 99.5%",
        acc_ours >= 0.995,
    )
    table.add("ours mean |sdf error| away from the hole", f"{mae_ours:.2e}")
    try:
        import rtree  # noqa: F401, PLC0415 (trimesh's proximity queries need it)
    except ImportError:
        print("  trimesh baseline skipped: rtree is not importable (see the module doc for --extra-site)")
        table.add("trimesh signed_distance", "skipped (rtree missing)")
    else:
        trimesh_baseline(table, mesh, points, ours_sdf, exact, keep, args, t_ours)

    if not args.no_mesh_to_sdf:
        method, res = run_mesh_to_sdf(mesh, points, args.extra_site, args.m2s_timeout)
        if isinstance(res, dict):
            acc_m2s, mae_m2s = sign_stats(res["sdf"], exact, keep)
            note = f" (failed first: {'; '.join(res['errors'])})" if res["errors"] else ""
            print(
                f"  mesh_to_sdf ({method}, sign normal): {res['seconds']:.2f} s/shape, signs {100 * acc_m2s:.2f}% correct "
                f"away from the hole, mean |error| {mae_m2s:.2e}{note}"
            )
            r2 = res["seconds"] / t_ours
            table.add(
                f"mesh_to_sdf ({method}) shapes/s",
                f"{1 / res['seconds']:.3f} ({res['seconds']:.1f} s/shape; signs {100 * acc_m2s:.2f}%)",
            )
            table.add(f"speed ratio ours vs mesh_to_sdf ({method})", f"{r2:.1f}x", ">= 20x", r2 >= 20)
        else:
            print(f"  mesh_to_sdf skipped: {res}")
            table.add("mesh_to_sdf", f"skipped ({res[:100]})")
    table.print()


if __name__ == "__main__":
    main()
