"""`shape-edit editor RUN`: serve the interactive browser editor (editing/editor.py) for a trained run.

    shape-edit editor runs/airplanes [--host 127.0.0.1] [--port 8080] [--max-upload-mb 20]
        [--preview-resolution 49] [--final-resolution 129] [--level 0.0] [--threads 1]
        [--device auto] [--max-faces 50000]

Serves on 127.0.0.1 by default; any other --host is reachable from other machines and prints a warning.
Prints the address, then serves until Ctrl+C. A missing run folder or checkpoint exits with status 2.
"""

from __future__ import annotations

import argparse
from typing import Any

from editing.editor import run_editor
from editing.editor_session import EditorSettings


def _cmd_editor(args: argparse.Namespace) -> int:
    import importlib.util

    if importlib.util.find_spec("viser") is None:
        raise ValueError(
            "the browser editor needs viser, the `editor` extra: pip install -e '.[editor]' (make venv installs it)"
        )

    if not 0 <= args.port <= 65535:
        raise ValueError(f"--port must be in 0..65535, got {args.port}")
    if not args.max_upload_mb > 0:
        raise ValueError(f"--max-upload-mb must be > 0, got {args.max_upload_mb}")
    if args.threads < 0:
        raise ValueError(f"--threads must be >= 0 (0 = torch's default), got {args.threads}")
    if args.max_faces < 0:
        raise ValueError(f"--max-faces must be >= 0 (0 = draw every face), got {args.max_faces}")
    settings = EditorSettings(
        preview_resolution=args.preview_resolution, final_resolution=args.final_resolution, level=args.level
    ).validated()
    print(f"loading run {args.run} ...", flush=True)
    run_editor(
        args.run,
        host=args.host,
        port=args.port,
        max_upload_mb=args.max_upload_mb,
        settings=settings,
        threads=args.threads,
        device=args.device,
        max_faces=args.max_faces,
        block=True,
    )
    return 0


def register(subparsers: Any) -> argparse.ArgumentParser:
    """Add the `editor` subcommand to shape-edit's subparsers (sets func)."""
    p = subparsers.add_parser("editor", help="interactive browser editor: drag handles, see the shape follow")
    p.add_argument("run", help="run folder (with prepare/collection.json and autoencoder/autoencoder.ckpt)")
    p.add_argument("--host", default="127.0.0.1", help="address to bind (default 127.0.0.1; others print a warning)")
    p.add_argument("--port", type=int, default=8080, help="port (default 8080; 0 picks a free one)")
    p.add_argument(
        "--max-upload-mb", type=float, default=20.0, help="largest mesh upload accepted, in MiB (default 20)"
    )
    p.add_argument("--preview-resolution", type=int, default=49, help="marching-cubes points per axis after each edit")
    p.add_argument("--final-resolution", type=int, default=129, help="points per axis for 'show final' and exports")
    p.add_argument("--level", type=float, default=0.0, help="iso-level to mesh (default 0)")
    # One thread: an edit's small products gain little from a second thread, whose OpenMP workers wait on each
    # other when other jobs share the cores (docs/experiments/benchmarks.md), and it leaves a core to the server.
    p.add_argument("--threads", type=int, default=1, help="torch CPU threads (default 1; 0 = torch's default)")
    p.add_argument(
        "--device",
        default="auto",
        help="torch device: auto (default: CUDA when available, else cpu), cpu, cuda, cuda:N or mps",
    )
    # The page redraws the whole mesh after each edit: a final-resolution airplane (~100k faces) is decimated
    # so the websocket message and the browser's redraw stay small; exports keep every face.
    p.add_argument(
        "--max-faces",
        type=int,
        default=50000,
        dest="max_faces",
        help="faces drawn in the page at most (MeshLab quadric edge collapse; 0 = every face; "
        "exported meshes keep every face)",
    )
    p.set_defaults(func=_cmd_editor)
    return p
