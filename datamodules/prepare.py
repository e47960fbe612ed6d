"""Prepare a collection: compute the samples of every shape not yet in the cache, in worker processes.

A re-run computes only shapes whose file is missing, whose checksum does not match the manifest
(corrupt files are rebuilt, never trusted) or whose source file changed (size or mtime), plus those
that failed before. A shape that fails is skipped with a one-line reason naming its file and listed
in ``failures.json``; the others are prepared. A worker killed by a native crash is replaced and the
shapes it may have been working on are retried one at a time, so one bad file cannot stop the run.
"""

from __future__ import annotations

import hashlib
import io
import json
import logging
import multiprocessing
import os
import time
from collections.abc import Callable
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np

from datamodules.cache import (
    FAILURES_NAME,
    SHAPES_DIR,
    UNIFORM_NAME,
    UNIFORM_SHA_KEY,
    PreparedCollection,
    cache_lock,
    collection_dir,
    open_collection,
    read_manifest,
    remove_stale_temp_files,
    update_manifest,
    write_shape,
)
from datamodules.config import DataConfig
from datamodules.mesh_folder import describe_ignored, ignored_by_suffix
from datamodules.sources import (
    CollectionSource,
    GeometrySettings,
    SourceItem,
    compute_samples,
    load_geometry,
    resolve_source,
    shape_seed,
)
from geometry.io import atomic_write_bytes, atomic_write_json, sha256_file
from geometry.sampling import uniform_positions as make_uniform_positions

# open_collection and PreparedCollection live in datamodules.cache; re-exported for callers of prepare.
__all__ = [
    "PrepareError",
    "PreparedCollection",
    "prepare_collection",
    "prepare_shape",
    "collection_root_for",
    "open_collection",
]

log = logging.getLogger(__name__)
_FLUSH_EVERY_S = 2.0


class PrepareError(RuntimeError):
    """Raised at the end of a strict prepare when shapes failed; ``failures`` lists (file, reason)."""

    def __init__(self, message: str, failures: list[tuple[str, str]]) -> None:
        super().__init__(message)
        self.failures = failures


def _fingerprint(item: SourceItem) -> dict[str, int] | None:
    if item.path is None:
        return None
    try:
        stat = os.stat(item.path)
    except OSError:
        return None
    return {"size": int(stat.st_size), "mtime_ns": int(stat.st_mtime_ns)}


def _reason(exc: BaseException, item: SourceItem) -> str:
    text = str(exc).strip()
    prefix = f"{item.path}: " if item.path else ""
    if prefix and text.startswith(prefix):
        text = text[len(prefix) :]  # the file is named separately
    lines = text.splitlines()
    first = lines[0][:300] if lines else ""
    if isinstance(exc, (ValueError, FileNotFoundError)) and first:
        return first
    return f"{type(exc).__name__}: {first}" if first else type(exc).__name__


_UNIFORM_CACHE: dict[str, np.ndarray] = {}


def _uniform(path: str) -> np.ndarray:
    # Each worker reads the shared positions once, not once per shape.
    if path not in _UNIFORM_CACHE:
        _UNIFORM_CACHE[path] = np.load(path, allow_pickle=False)
    return _UNIFORM_CACHE[path]


def prepare_shape(
    item: SourceItem, settings: GeometrySettings, root: str, n_near: int, n_surface: int
) -> tuple[str, bool, dict[str, Any] | str]:
    """Compute and write one shape (runs in a worker). Returns (shape_id, ok, manifest entry | reason)."""
    try:
        geometry = load_geometry(item, settings)
        arrays = compute_samples(
            geometry,
            _uniform(str(Path(root) / UNIFORM_NAME)),
            n_near,
            n_surface,
            shape_seed(settings.seed, item.shape_id),
        )
        rel, sha = write_shape(Path(root), item.shape_id, arrays)
    except Exception as exc:  # any failure of one shape is reported, never fatal for the collection
        return item.shape_id, False, _reason(exc, item)
    entry = {"file": rel, "sha256": sha, "source": item.describe(), "fingerprint": _fingerprint(item)}
    info = {k: v for k, v in geometry.info.items() if k in ("n_faces", "n_internal_faces", "normalization")}
    return item.shape_id, True, {**entry, **info}


def collection_root_for(cfg: DataConfig) -> Path:
    """The cache folder a config prepares into (resolves the source, so it checks the folder exists)."""
    source = resolve_source(cfg)
    return collection_dir(cfg.cache_dir, source.name, source.identity)


def _base_manifest(source: CollectionSource, root: Path, n_uniform: int) -> dict[str, Any]:
    return {
        "format": 1,
        "name": source.name,
        "settings_hash": root.name.rsplit("-", 1)[-1],
        "settings": source.identity,
        "geometry_settings": asdict(source.settings),
        "label_names": source.label_names,
        "n_uniform": n_uniform,
        "uniform_positions": UNIFORM_NAME,
        "shape_ids": [],
        "shapes": {},
    }


def _ensure_uniform(root: Path, n: int, seed: int) -> str:
    """(Re)write the shared positions unless the file holds exactly them; returns the file's sha256."""
    positions = make_uniform_positions(n, seed)
    buffer = io.BytesIO()
    np.save(buffer, positions, allow_pickle=False)
    data = buffer.getvalue()  # np.save bytes are deterministic, so the checksum is too
    path = root / UNIFORM_NAME
    try:
        valid = path.is_file() and path.read_bytes() == data
    except OSError:  # unreadable: rewritten below
        valid = False
    if not valid:
        atomic_write_bytes(path, data)
    return hashlib.sha256(data).hexdigest()


def _is_cached(root: Path, item: SourceItem, entry: dict[str, Any] | None) -> bool:
    if not entry:
        return False
    path = root / entry.get("file", "")
    if not path.is_file() or entry.get("fingerprint") != _fingerprint(item):
        return False
    try:
        return sha256_file(path) == entry.get("sha256")
    except OSError:
        return False


def _start_method() -> str:
    # fork: workers start in milliseconds and need no importable __main__ (spawn re-imports it, which
    # fails for stdin or notebook callers). The workers use no OpenMP/torch, the usual fork hazard.
    return "fork" if "fork" in multiprocessing.get_all_start_methods() else "spawn"


def _run_in_process(
    items: list[SourceItem], task: Callable[[SourceItem], tuple[str, bool, Any]], on_result: Callable
) -> None:
    for item in items:
        on_result(item, task(item))


def _run_pool(
    items: list[SourceItem], workers: int, args: tuple, on_result: Callable[[SourceItem, tuple], None]
) -> None:
    """Run prepare_shape over items in a spawn pool; isolate items that were in flight when a worker died."""
    context = multiprocessing.get_context(_start_method())

    def run(batch: list[SourceItem], n_workers: int) -> list[SourceItem]:
        crashed: list[SourceItem] = []
        with ProcessPoolExecutor(max_workers=n_workers, mp_context=context) as pool:
            futures: dict[Future, SourceItem] = {pool.submit(prepare_shape, item, *args): item for item in batch}
            remaining = set(futures)
            while remaining:
                done, remaining = wait(remaining, return_when=FIRST_COMPLETED)
                for future in done:
                    try:
                        on_result(futures[future], future.result())
                    except BrokenProcessPool:
                        crashed.append(futures[future])
        return crashed

    suspects = run(items, workers)
    for item in suspects:  # alone, so a crash names exactly one file
        if run([item], 1):
            on_result(item, (item.shape_id, False, "worker process crashed (native library fault) while preparing it"))


def _known_failures(root: Path) -> dict[str, dict[str, Any]]:
    try:
        data = json.loads((root / FAILURES_NAME).read_text())
        return {str(f["shape_id"]): f for f in data if isinstance(f, dict) and f.get("shape_id") is not None}
    except (OSError, ValueError, TypeError, KeyError):
        return {}


def prepare_collection(
    cfg: DataConfig, progress: bool = True, strict: bool | None = None, retry_failed: bool = False
) -> PreparedCollection:
    """Prepare (or complete) the cached samples of a collection; returns what is in the cache now.

    Args:
        cfg: data config (source, sample counts, cache_dir, workers, ...).
        progress: show a progress bar and one line per failed shape.
        strict: raise PrepareError after preparing when any shape failed (default ``cfg.strict``).
        retry_failed: retry mesh files that failed before although they did not change since
            (by default they are reported again without being re-read).

    Raises:
        FileNotFoundError: the mesh folder does not exist (before any work).
        ValueError: bad config or an empty collection (before any work).
        PrepareError: strict mode and at least one shape failed (after the others were prepared).
    """
    strict = bool(cfg.strict) if strict is None else bool(strict)
    source = resolve_source(cfg)
    root = collection_dir(cfg.cache_dir, source.name, source.identity)
    (root / SHAPES_DIR).mkdir(parents=True, exist_ok=True)
    base = _base_manifest(source, root, int(cfg.n_uniform))
    with cache_lock(root):
        base[UNIFORM_SHA_KEY] = _ensure_uniform(root, int(cfg.n_uniform), int(cfg.seed))
        remove_stale_temp_files(root / SHAPES_DIR)
        try:
            manifest = read_manifest(root) or base
        except ValueError as exc:
            log.warning("%s; rebuilding it", exc)
            manifest = base
    known = manifest.get("shapes", {})
    previous_failures = {} if retry_failed else _known_failures(root)
    failures: dict[str, tuple[str, str]] = {}
    todo: list[SourceItem] = []
    for item in source.items:
        if _is_cached(root, item, known.get(item.shape_id)):
            continue
        old = previous_failures.get(item.shape_id)
        fingerprint = _fingerprint(item)
        if old is not None and fingerprint is not None and old.get("fingerprint") == fingerprint:
            failures[item.shape_id] = (item.describe(), str(old.get("reason", "failed before")))
        else:
            todo.append(item)

    new_entries: dict[str, dict[str, Any]] = {}
    pending: dict[str, dict[str, Any]] = {}
    last_flush = [time.monotonic()]
    console = None
    bar = None
    task_id = None
    ignored = describe_ignored(source.ignored)
    if ignored:
        log.info("%s in %s", ignored, source.root)
    if progress:
        from rich.console import Console

        console = Console(stderr=True)
        if ignored:
            console.print(
                f"{ignored} (not a mesh format that is read; listed in {root / FAILURES_NAME})",
                style="yellow",
                markup=False,
                highlight=False,
                soft_wrap=True,
            )
        for described, reason in failures.values():
            line = f"skipped {described}: {reason} (failed before, file unchanged)"
            console.print(line, style="yellow", markup=False, highlight=False, soft_wrap=True)
    if progress and todo:
        from rich.progress import (
            BarColumn,
            MofNCompleteColumn,
            Progress,
            TextColumn,
            TimeElapsedColumn,
            TimeRemainingColumn,
        )

        bar = Progress(
            TextColumn("[bold]prepare[/] {task.description}"),
            BarColumn(),
            MofNCompleteColumn(),
            TimeElapsedColumn(),
            TimeRemainingColumn(),
            console=console,
            transient=False,
        )
        bar.start()
        task_id = bar.add_task(f"{source.name} ({len(todo)} of {len(source.items)} shapes)", total=len(todo))

    def flush() -> None:
        if pending:
            update_manifest(root, base, dict(pending))
            pending.clear()
        last_flush[0] = time.monotonic()

    def on_result(item: SourceItem, result: tuple[str, bool, Any]) -> None:
        _, ok, payload = result
        if ok:
            new_entries[item.shape_id] = payload
            pending[item.shape_id] = payload
        else:
            failures[item.shape_id] = (item.describe(), str(payload))
            line = f"skipped {item.describe()}: {payload}"
            if console is not None:
                console.print(line, style="yellow", markup=False, highlight=False, soft_wrap=True)
            else:
                log.warning(line)
        if bar is not None:
            bar.advance(task_id)
        if time.monotonic() - last_flush[0] > _FLUSH_EVERY_S:
            flush()

    args = (source.settings, str(root), int(cfg.n_near), int(cfg.n_surface))
    try:
        if int(cfg.workers) <= 1 or len(todo) <= 1:
            _run_in_process(todo, lambda item: prepare_shape(item, *args), on_result)
        else:
            _run_pool(todo, min(int(cfg.workers), len(todo)), args, on_result)
    finally:
        flush()  # finished shapes are recorded even when interrupted
        if bar is not None:
            bar.stop()

    failed = [failures[item.shape_id] for item in source.items if item.shape_id in failures]
    shape_ids = [item.shape_id for item in source.items if item.shape_id not in failures]
    with cache_lock(root):
        atomic_write_json(
            root / FAILURES_NAME,
            [
                {
                    "file": failures[i.shape_id][0],
                    "shape_id": i.shape_id,
                    "reason": failures[i.shape_id][1],
                    "fingerprint": _fingerprint(i),
                }
                for i in source.items
                if i.shape_id in failures
            ]
            + (
                [
                    {
                        "file": source.root,
                        "ignored": ignored_by_suffix(source.ignored),
                        "count": len(source.ignored),
                        "reason": ignored,
                    }
                ]
                if ignored
                else []
            ),
        )
    manifest = update_manifest(root, base, None, shape_ids=shape_ids, extra={UNIFORM_SHA_KEY: base[UNIFORM_SHA_KEY]})
    if not shape_ids:
        raise PrepareError(
            f"no shape of {source.name!r} could be prepared ({len(failed)} failed, listed in {root / FAILURES_NAME})",
            failed,
        )
    summary = f"prepared {len(new_entries)} shapes now, {len(shape_ids)} of {len(source.items)} ready in {root}"
    if failed:
        summary += f"; {len(failed)} failed (listed in {root / FAILURES_NAME})"
    log.info(summary)
    if console is not None:
        console.print(summary, highlight=False, soft_wrap=True)
    collection = PreparedCollection(
        root=root,
        shape_ids=shape_ids,
        label_names=manifest.get("label_names"),
        failures=failed,
        n_prepared_now=len(new_entries),
        manifest=manifest,
        ignored=ignored,
    )
    if strict and failed:
        raise PrepareError(
            f"{len(failed)} of {len(source.items)} shapes failed (strict mode): "
            + "; ".join(f"{f}: {r}" for f, r in failed[:5])
            + (" ..." if len(failed) > 5 else ""),
            failed,
        )
    return collection
