"""Editing latency and propagation on a trained run (issue 5's figures).

    python bench/bench_editing.py runs/airplanes [--shapes 8] [--threads 1]

For held-out shapes: move the outermost handle (largest |x|: a wing tip on airplanes) 0.2 outward and report
- the time of one edit of up to 10 projection rounds without meshing (and one with min_progress=0 (runs until no progress at all)),
- the time of a preview mesh at resolution 64,
- how far the mirrored handle (nearest to the edited one mirrored at x = 0) moves outward, as a ratio of
  the edited handle's own outward motion (the paper claims symmetry is kept).
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("run", help="trained run folder")
    parser.add_argument("--shapes", type=int, default=8, help="held-out shapes edited")
    parser.add_argument("--threads", type=int, default=1, help="torch threads (1 is fastest for one small model)")
    parser.add_argument("--offset", type=float, default=0.2, help="outward move of the edited handle")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)

    from editing.api import ShapeEditor
    from experiments.config import load_config
    from experiments.evaluation import _splits

    run = Path(args.run)
    cfg = load_config(run / "config.yaml")
    editor = ShapeEditor.from_run(run)
    _, val_ids, test_ids = _splits(cfg, editor.collection)
    ids = (test_ids or val_ids)[: args.shapes]
    edit_s, edit10_s, mesh_s, ratios, rounds = [], [], [], [], []
    editor.decode_mesh(editor.encode(ids[0]), resolution=64)  # warm-up
    for shape_id in ids:
        latent = editor.encode(shape_id)
        h = latent.handles.detach().cpu().numpy().astype(np.float64)
        idx = int(np.argmax(np.abs(h[:, 0])))
        outward = np.array([np.sign(h[idx, 0]) or 1.0, 0.0, 0.0])
        target = np.clip(h[idx] + args.offset * outward, -1.1, 1.1)
        others = [j for j in range(len(h)) if j != idx]
        mirror = others[int(np.argmin(np.linalg.norm(h[others] - h[idx] * [-1, 1, 1], axis=1)))]
        t0 = time.perf_counter()
        result = editor.edit(latent, {idx: target})
        edit_s.append(time.perf_counter() - t0)
        rounds.append(result.rounds)
        t0 = time.perf_counter()
        editor.edit(latent, {idx: target}, min_progress=0.0)  # stops only on no progress at all
        edit10_s.append(time.perf_counter() - t0)
        new = result.latent.handles.detach().cpu().numpy().astype(np.float64)
        moved = float(np.dot(new[idx] - h[idx], outward))
        mirror_moved = float(np.dot(new[mirror] - h[mirror], -outward))
        if abs(moved) > 1e-6:
            ratios.append(mirror_moved / moved)
        t0 = time.perf_counter()
        editor.decode_mesh(result.latent, resolution=64)
        mesh_s.append(time.perf_counter() - t0)
    print(f"run {run}, {len(ids)} held-out shapes, {args.threads} torch thread(s)")
    print(
        f"edit (<=10 rounds, stops early): median {statistics.median(edit_s):.3f} s, max {max(edit_s):.3f} s, "
        f"rounds median {statistics.median(rounds)}  (goal <= 1 s)"
    )
    print(f"edit (min_progress=0):          median {statistics.median(edit10_s):.3f} s, max {max(edit10_s):.3f} s")
    print(
        f"preview mesh at 64:             median {statistics.median(mesh_s):.3f} s, max {max(mesh_s):.3f} s  (goal <= 1 s)"
    )
    if ratios:
        print(
            f"mirrored handle outward motion / edited handle outward motion: median {statistics.median(ratios):.2f}, "
            f"mean {statistics.mean(ratios):.2f} over {len(ratios)} edits"
        )


if __name__ == "__main__":
    main()
