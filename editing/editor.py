"""Interactive browser editor (``shape-edit editor RUN``): drag handles, see the shape follow.

A viser page (three.js viewer + React GUI served by a local websocket server; no network needed) on
top of :class:`editing.editor_session.EditorSession`, which does everything through the editing API.

Layout: the mesh with one translation gizmo per handle (index labels), a ground grid, and arrows from
each handle's previous position to its new one after an edit (the propagation). GUI panel: status line,
mesh info, shape picker and upload (with the file's up / forward axis and its fit to the training
collection), numeric edit controls (handle index + target + "Apply edit"),
projection, meshing, style transfer, segmentation, history and export.

Dragging: releasing a gizmo stages that handle's target; with "Apply on release" (default on) the edit
runs at once with every staged target, otherwise several handles can be dragged and applied together
with "Apply edit". Work runs on one worker thread (jobs queue; staged moves coalesce into one edit), so
the page stays usable and shows a status line while an edit or mesh is computed. The panel is built in
editing/editor_gui.py, the scene drawn by editing/editor_scene.py.
"""

from __future__ import annotations

import ipaddress
import queue
import sys
import threading
import time
import traceback
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import torch

from editing.api import BOX_BOUND
from editing.editor_gui import EditorGui
from editing.editor_scene import DEFAULT_MAX_FACES, SceneDrawing, display_mesh
from editing.editor_scene import box_tuple as _box_tuple
from editing.editor_session import PART_COLOURS, EditorSession, EditorSettings
from editing.projection import validate_moves

__all__ = ["DEFAULT_MAX_FACES", "EditorApp", "display_mesh", "is_loopback", "run_editor"]

#: Jobs waiting at most; more requests while busy are refused with a message.
MAX_QUEUED_JOBS = 4


def is_loopback(host: str) -> bool:
    """True for 'localhost' and loopback addresses (127.0.0.0/8, ::1)."""
    if host.strip().lower() == "localhost":
        return True
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:
        return False


class EditorApp(EditorGui, SceneDrawing):
    """The viser GUI over one EditorSession.

    session: the state/logic object (shared by all connected pages: one user, one shape).
    host / port: where to serve (loopback by default; anything else prints a warning).
    initial_shape: collection id loaded at start (default the first one; None loads nothing).
    max_faces: faces drawn at most (larger meshes are decimated for the page only; 0: every face).
    """

    def __init__(
        self,
        session: EditorSession,
        host: str = "127.0.0.1",
        port: int = 8080,
        initial_shape: str | None | bool = True,
        verbose: bool = True,
        max_faces: int = DEFAULT_MAX_FACES,
    ) -> None:
        import viser

        self.session = session
        self.max_faces = int(max_faces)
        self.host = host
        if not is_loopback(host):
            print(
                f"shape-edit editor: WARNING: serving on {host}, reachable from other machines: anyone who can "
                "reach the port can edit shapes, upload files and write exports into the run folder",
                file=sys.stderr,
                flush=True,
            )
        self.server = viser.ViserServer(host=host, port=port, verbose=False)
        self.port = int(self.server.get_port())
        self._jobs: queue.Queue[tuple[str, Callable[[], Any], Any, bool] | None] = queue.Queue(maxsize=MAX_QUEUED_JOBS)
        self._staged: dict[int, tuple[float, float, float]] = {}
        self._staged_lock = threading.Lock()
        self._apply_queued = False
        self._busy = threading.Event()
        self._pending = 0  # jobs queued or running
        self._pending_lock = threading.Lock()
        self._stopping = False
        self._gizmos: list[Any] = []
        self._dots: list[Any] = []
        self._shown_version = -1
        self._mesh_handle: Any = None
        self.shown_faces = 0  # faces of the mesh drawn in the page (after decimation)
        self._propagation: Any = None
        self._target_markers: list[Any] = []
        self.errors: list[str] = []
        self._build_scene()
        self._build_gui()
        self._install_upload_guard()
        self._worker = threading.Thread(target=self._work, name="editor-worker", daemon=True)
        self._worker.start()
        if initial_shape is True:
            initial_shape = session.shape_ids[0]
        if initial_shape:
            self._select(str(initial_shape))
        if verbose:
            print(f"shape editor running at {self.url}  (run: {session.run_dir}; Ctrl+C stops)", flush=True)

    @property
    def url(self) -> str:
        """Address to open (a wildcard bind is shown as 127.0.0.1)."""
        shown = "127.0.0.1" if self.host in ("0.0.0.0", "", "::") else self.host
        if ":" in shown:
            shown = f"[{shown}]"
        return f"http://{shown}:{self.port}"

    # ------------------------------------------------------------------ construction
    # ------------------------------------------------------------------ jobs
    def _submit(self, label: str, fn: Callable[[], Any], client: Any = None, quiet: bool = False) -> bool:
        """Queue work for the worker thread; refuses (with a message) when the queue is full."""
        if self._stopping:
            return False
        try:
            with self._pending_lock:
                self._jobs.put_nowait((label, fn, client, quiet))
                self._pending += 1
        except queue.Full:
            self._show_error(f"busy ({self.status.value}); {label} was not started, try again", client)
            return False
        if not quiet:
            self.status.value = f"queued: {label}" if self._busy.is_set() else f"working: {label} ..."
        return True

    def _work(self) -> None:
        while True:
            job = self._jobs.get()
            if job is None:
                return
            label, fn, client, quiet = job
            self._busy.set()
            if not quiet:
                self.status.value = f"working: {label} ..."
            t = time.perf_counter()
            try:
                outcome = fn()
            except Exception as exc:  # noqa: BLE001 - a failed job is shown; the server keeps running
                msg = str(exc) if isinstance(exc, (ValueError, FileNotFoundError)) else f"{type(exc).__name__}: {exc}"
                if not isinstance(exc, (ValueError, FileNotFoundError)):
                    traceback.print_exc()
                self._show_error(f"{label} failed: {msg}", client)
                self.status.value = f"failed: {label}"
            else:
                self.message.content = ""
                if isinstance(outcome, str):
                    self.status.value = outcome
                elif not quiet:
                    self.status.value = f"done: {label} in {time.perf_counter() - t:.2f} s"
            finally:
                try:
                    self._refresh()
                except Exception:  # noqa: BLE001 - a broken refresh must not kill the worker
                    traceback.print_exc()
                self._busy.clear()
                with self._pending_lock:
                    self._pending -= 1

    def _show_error(self, text: str, client: Any) -> None:
        self.errors.append(text)
        self.message.content = f"**Error:** {text}"
        targets = [client] if client is not None else list(self.server.get_clients().values())
        for c in targets:
            try:
                c.add_notification("Error", text, color="red", auto_close_seconds=8.0)
            except Exception:  # noqa: BLE001 - a disconnected page
                pass

    def stop(self) -> None:
        self._stopping = True
        try:
            self._jobs.put(None, timeout=5)
        except queue.Full:
            pass
        self.server.stop()

    def wait_idle(self, timeout: float = 60.0) -> bool:
        """Block until no job is queued or running (for tests and scripts)."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            with self._pending_lock:
                if self._pending == 0:
                    return True
            time.sleep(0.05)
        return False

    # ------------------------------------------------------------------ actions
    def _select(self, shape_id: str) -> None:
        self._clear_staged()
        self._submit(f"loading {shape_id}", lambda: self.session.select_shape(shape_id))

    def _gui_index(self) -> int | None:
        v = self.handle_index.value
        try:
            f = float(v)
        except (TypeError, ValueError):
            return None
        if f != int(f) or not 0 <= f < self.session.n_handles:
            return None
        return int(f)

    def _stage(self, idx: Any, target: Any) -> None:
        clean = validate_moves({idx: target}, self.session.n_handles, page_numbers=True)
        with self._staged_lock:
            self._staged.update(clean)

    def _stage_from_gui(self, client: Any, only_if_moved: bool = False) -> bool:
        """Stage the numeric target for the numeric handle index (validated). With only_if_moved, a
        target equal to the handle's current position is not staged (Apply then applies the staged
        drags alone). Returns False (and shows the error) when the values are invalid."""
        try:
            idx = self.handle_index.value
            target = tuple(self.target.value)
            ses = self.session
            if ses.state is None:
                raise ValueError("no shape selected yet")
            if only_if_moved:
                i = self._gui_index()
                if i is not None and np.allclose(
                    np.asarray(target, dtype=np.float64), _box_tuple(ses.handles[i]), atol=1e-4
                ):
                    with self._staged_lock:
                        if self._staged:
                            return True
            self._stage(idx, target)
        except ValueError as exc:
            self._show_error(str(exc), client)
            return False
        self._refresh(force=True)
        return True

    def _clear_staged(self) -> None:
        with self._staged_lock:
            self._staged.clear()

    def _queue_apply(self, client: Any) -> None:
        """Queue one edit for all staged moves; staged moves arriving while it waits join it."""
        with self._staged_lock:
            if self._apply_queued:
                return
            self._apply_queued = True

        def run() -> str:
            with self._staged_lock:
                moves = dict(self._staged)
                self._staged.clear()
                self._apply_queued = False
            if not moves:
                raise ValueError("no staged moves: drag a handle or set a target first")
            self._draw_targets(moves)
            n = self.session.settings.max_rounds

            def on_round(r: int, handles: np.ndarray) -> None:
                # Live feedback: handles move round by round before the mesh is rebuilt.
                self.status.value = f"working: edit round {r}/{n} ..."
                with self._staged_lock:
                    staged = dict(self._staged)  # handles dragged meanwhile stay where they were put
                self._draw_handles(handles, staged)

            try:
                result = self.session.apply_moves(moves, on_round=on_round)
            finally:
                self._draw_targets({})
            t = self.session.timings
            rounds = f"{result.rounds} round" + ("" if result.rounds == 1 else "s")
            return f"edited: {rounds}, {t.edit:.2f} s + mesh {t.mesh:.2f} s"

        if not self._submit("editing", run, client=client):
            with self._staged_lock:
                self._apply_queued = False

    def _on_gizmo(self, idx: int, event: Any) -> None:
        if getattr(event, "phase", "end") != "end" or event.client is None:
            return
        pos = np.clip(np.asarray(event.target.position, dtype=np.float64), -BOX_BOUND, BOX_BOUND)
        try:
            self._stage(idx, pos.tolist())
        except ValueError as exc:
            self._show_error(str(exc), event.client)
            return
        self.handle_index.value = idx
        self.target.value = tuple(float(v) for v in pos)
        if self.apply_on_release.value:
            self._queue_apply(event.client)
        else:
            self._refresh(force=True)

    def _show_final(self) -> None:
        mesh = self.session.render_final()
        self._draw_mesh(mesh)
        self._shown_version = self.session.mesh_version
        self.info.content = self._info_text(final=len(mesh.vertices))

    def _export(self, fmt: str, client: Any) -> None:
        path = self.session.export_latent() if fmt == "npz" else self.session.export_mesh(fmt)
        if client is not None:
            try:
                client.send_file_download(path.name, path.read_bytes())
            except Exception:  # noqa: BLE001 - the file is on disk either way
                traceback.print_exc()
        self.message.content = f"Wrote `{path}`."

    def _info_text(self, final: int | None = None) -> str:
        ses = self.session
        summ = ses.summary()
        t = summ["timings"]
        lines = [f"**Mesh v{summ['mesh_version']}** · {summ['shape']} · {summ['vertices']} vertices"]
        if final is not None:
            lines[0] += f" (showing final resolution: {final} vertices)"
        if summ["history"]:
            lines.append(f"Last: {summ['history']} · edit {t['edit']:.3f} s, mesh {t['mesh']:.3f} s")
        if ses.state is not None and ses.mesh_is_empty():
            lines.append(f"Empty mesh: {ses.empty_mesh_hint()}.")
        return "\n\n".join(lines)

    def _refresh(self, force: bool = False) -> None:
        """Bring the page in line with the session (mesh, handles, staged moves, buttons, info).

        Reads one snapshot of the session's state without its lock, so a page callback never waits
        for a running edit (the worker refreshes again when it finishes)."""
        ses = self.session
        state, version = ses.state, ses.mesh_version
        if state is None:
            return
        with self._staged_lock:
            staged = dict(self._staged)
        handles = state.latent.handles.numpy().astype(np.float32)
        if version != self._shown_version:
            colours = None if state.labels is None else PART_COLOURS[state.labels % len(PART_COLOURS)]
            self._draw_mesh(state.mesh, colours)
            self._draw_propagation(ses.previous_handles, handles)
            self._shown_version = version
            self.info.content = self._info_text()
            self.fit_info.content = ses.fit_text
            if ses.shape_name in ses.shape_ids and self.shape_dropdown.value != ses.shape_name:
                self.shape_dropdown.value = ses.shape_name
        self._draw_handles(handles, staged)
        self.undo_button.disabled = not ses.can_undo
        self.redo_button.disabled = not ses.can_redo
        if staged:
            self.staged_text.content = "Staged: " + "; ".join(
                f"h{i} → ({x:+.2f}, {y:+.2f}, {z:+.2f})" for i, (x, y, z) in sorted(staged.items())
            )
        else:
            self.staged_text.content = "No staged moves."
        idx = self._gui_index()
        if idx is not None and idx not in staged and not force:
            self.target.value = _box_tuple(handles[idx])


def run_editor(
    run_dir: str | Path,
    host: str = "127.0.0.1",
    port: int = 8080,
    max_upload_mb: float = 20.0,
    settings: EditorSettings | None = None,
    threads: int = 0,
    block: bool = True,
    device: str | None = "auto",
    max_faces: int = DEFAULT_MAX_FACES,
) -> EditorApp:
    """Load a run onto `device` ("auto": CUDA when available) and serve the editor; with block, serve until
    Ctrl+C. threads > 0 sets torch's CPU thread count (after the run loaded, so a failed start changes
    nothing); max_faces bounds the faces drawn in the page (0: every face)."""
    session = EditorSession.from_run(run_dir, settings=settings, max_upload_mb=max_upload_mb, device=device)
    if threads > 0:
        torch.set_num_threads(int(threads))
    app = EditorApp(session, host=host, port=port, max_faces=max_faces)
    if block:
        try:
            while True:
                time.sleep(1.0)
        except KeyboardInterrupt:
            print("stopping the editor", flush=True)
        finally:
            app.stop()
    return app
