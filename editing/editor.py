"""Interactive browser editor (``shape-edit editor RUN``): drag handles, see the shape follow.

A viser page (three.js viewer + React GUI served by a local websocket server; no network needed) on
top of :class:`editing.editor_session.EditorSession`, which does everything through the editing API.

Layout: the mesh with one translation gizmo per handle (index labels), a ground grid, and arrows from
each handle's previous position to its new one after an edit (the propagation). GUI panel: status line,
mesh info, shape picker and upload, numeric edit controls (handle index + target + "Apply edit"),
projection, meshing, style transfer, segmentation, history and export.

Dragging: releasing a gizmo stages that handle's target; with "Apply on release" (default on) the edit
runs at once with every staged target, otherwise several handles can be dragged and applied together
with "Apply edit". Work runs on one worker thread (jobs queue; staged moves coalesce into one edit), so
the page stays usable and shows a status line while an edit or mesh is computed.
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
import trimesh
from scipy.spatial import cKDTree

from editing.api import BOX_BOUND
from editing.editor_session import PART_COLOURS, SETTING_BOUNDS, UPLOAD_SUFFIXES, EditorSession, EditorSettings
from editing.projection import validate_moves
from geometry.meshlab import decimate_mesh

#: Colours (RGB) of the plain mesh, of handle dots and of staged (not yet applied) handles.
MESH_COLOUR = (170, 190, 215)
HANDLE_COLOUR = (240, 90, 60)
STAGED_COLOUR = (250, 200, 40)
#: Jobs waiting at most; more requests while busy are refused with a message.
MAX_QUEUED_JOBS = 4


def _box_tuple(xyz: Any) -> tuple[float, float, float]:
    """A position as a 3-tuple clipped into the target box (encoded handles may lie just outside it)."""
    x, y, z = np.clip(np.asarray(xyz, dtype=np.float64), -BOX_BOUND, BOX_BOUND).tolist()
    return (x, y, z)


#: Faces drawn in the page at most (exports keep every face).
DEFAULT_MAX_FACES = 50_000


def display_mesh(
    mesh: trimesh.Trimesh, colours: np.ndarray | None, max_faces: int
) -> tuple[trimesh.Trimesh, np.ndarray | None]:
    """The mesh the page draws: `mesh` decimated to at most `max_faces` faces (MeshLab quadric edge
    collapse, boundaries kept; 0: every face) and its (V', 3) uint8 part colours, each new vertex taking
    the colour of the nearest original vertex (so part colours stay discrete, never blended)."""
    if max_faces <= 0 or len(mesh.faces) <= max_faces:
        return mesh, colours
    small = decimate_mesh(trimesh.Trimesh(mesh.vertices, mesh.faces, process=False), int(max_faces))
    if colours is None or len(small.vertices) == 0:
        return small, None
    _, nearest = cKDTree(np.asarray(mesh.vertices)).query(np.asarray(small.vertices))
    return small, np.asarray(colours)[nearest]


def is_loopback(host: str) -> bool:
    """True for 'localhost' and loopback addresses (127.0.0.0/8, ::1)."""
    if host.strip().lower() == "localhost":
        return True
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:
        return False


class EditorApp:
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
    def _build_scene(self) -> None:
        scene = self.server.scene
        scene.set_up_direction("+z")
        gz = float(self.session.editor.ground_z)
        scene.add_grid("/ground", width=2.4, height=2.4, cell_size=0.2, position=(0.0, 0.0, gz))
        self.server.initial_camera.position = (1.5, -1.7, gz + 1.8)
        self.server.initial_camera.look_at = (0.0, 0.0, gz + 0.5)

    def _build_gui(self) -> None:
        gui = self.server.gui
        s = self.session.settings
        b = SETTING_BOUNDS
        gui.configure_theme(control_width="large", dark_mode=False)
        gui.add_markdown("**Latent shape editor** — drag the handles; the shape follows.")
        self.status = gui.add_text("Status", "starting", disabled=True)
        self.info = gui.add_markdown("Mesh v0")
        self.message = gui.add_markdown("")

        with gui.add_folder("Shape"):
            self.shape_dropdown = gui.add_dropdown(
                "Shape", self.session.shape_ids, initial_value=self.session.shape_ids[0]
            )
            self.upload = gui.add_upload_button(
                f"Upload mesh ({' '.join(UPLOAD_SUFFIXES)}, ≤ {self.session.max_upload_bytes / 2**20:g} MB)",
                icon=None,
                mime_type="*/*",
            )

        with gui.add_folder("Edit"):
            self.apply_on_release = gui.add_checkbox(
                "Apply on release", True, hint="run the edit when a dragged handle is released"
            )
            self.handle_index = gui.add_number("Handle index", 0, min=0, max=self.session.n_handles - 1, step=1)
            self.target = gui.add_vector3(
                "Target", (0.0, 0.0, 0.0), min=(-BOX_BOUND,) * 3, max=(BOX_BOUND,) * 3, step=0.01
            )
            self.stage_button = gui.add_button("Stage target", hint="stage the handle's target without applying")
            self.apply_button = gui.add_button("Apply edit", hint="apply the staged targets and the target above")
            self.discard_button = gui.add_button("Discard staged")
            self.staged_text = gui.add_markdown("No staged moves.")

        with gui.add_folder("Projection", expand_by_default=False):
            self.rounds = gui.add_slider("Rounds", int(b["max_rounds"][0]), int(b["max_rounds"][1]), 1, s.max_rounds)
            self.step = gui.add_number("Step", s.step, min=b["step"][0], max=b["step"][1], step=0.005)
            self.min_progress = gui.add_number(
                "Min progress", s.min_progress, min=b["min_progress"][0], max=b["min_progress"][1], step=0.005
            )
            # Inference-time options beyond the paper's projection (off: what the model learned).
            self.mirror = gui.add_checkbox("Mirror (symmetric editing)", s.mirror)
            self.fit_steps = gui.add_number(
                "Decoder fit steps", s.fit_steps, min=b["fit_steps"][0], max=b["fit_steps"][1], step=1
            )

        with gui.add_folder("Meshing", expand_by_default=False):
            self.preview_res = gui.add_slider(
                "Preview res", int(b["preview_resolution"][0]), int(b["preview_resolution"][1]), 4, s.preview_resolution
            )
            self.final_res = gui.add_slider(
                "Final res", int(b["final_resolution"][0]), int(b["final_resolution"][1]), 16, s.final_resolution
            )
            self.level = gui.add_number("Level", s.level, min=b["level"][0], max=b["level"][1], step=0.005)
            self.final_button = gui.add_button("Show final resolution")

        with gui.add_folder("Style transfer", expand_by_default=False):
            self.style_dropdown = gui.add_dropdown(
                "Style from", self.session.shape_ids, initial_value=self.session.shape_ids[-1]
            )
            self.style_button = gui.add_button("Transfer style")

        with gui.add_folder("Segmentation", expand_by_default=False):
            self.n_parts = gui.add_slider("Parts", int(b["n_parts"][0]), int(b["n_parts"][1]), 1, s.n_parts)
            self.n_shifts = gui.add_number("Shifts", s.n_shifts, min=b["n_shifts"][0], max=b["n_shifts"][1], step=1)
            self.segment_button = gui.add_button("Colour parts")
            self.clear_button = gui.add_button("Clear colours")

        with gui.add_folder("History"):
            self.undo_button = gui.add_button("Undo", disabled=True)
            self.redo_button = gui.add_button("Redo", disabled=True)
            self.reset_button = gui.add_button("Reset")

        with gui.add_folder("Export", expand_by_default=False):
            self.export_ply = gui.add_button("Export PLY")
            self.export_obj = gui.add_button("Export OBJ")
            self.export_npz = gui.add_button("Export latent (.npz)")
            gui.add_markdown(f"Files are also written to `{self.session.downloads_dir}`.")

        self._wire()

    def _wire(self) -> None:
        ses = self.session

        @self.shape_dropdown.on_update
        def _(event: Any) -> None:
            if event.client is not None and self.shape_dropdown.value != ses.shape_name:
                self._select(str(self.shape_dropdown.value))

        @self.upload.on_upload
        def _(event: Any) -> None:
            f = event.target.value
            self._submit(
                f"reading upload {f.name[:40]}", lambda: ses.load_upload(f.name, f.content), client=event.client
            )

        @self.handle_index.on_update
        def _(_: Any) -> None:
            idx = self._gui_index()
            if idx is not None and ses.state is not None:
                with self._staged_lock:
                    pos = self._staged.get(idx)
                self.target.value = _box_tuple(pos if pos is not None else ses.handles[idx])

        @self.stage_button.on_click
        def _(event: Any) -> None:
            self._stage_from_gui(event.client)

        @self.apply_button.on_click
        def _(event: Any) -> None:
            if self._stage_from_gui(event.client, only_if_moved=True):
                self._queue_apply(event.client)

        @self.discard_button.on_click
        def _(_: Any) -> None:
            with self._staged_lock:
                self._staged.clear()
            self._refresh(force=True)

        def setting(handle: Any, name: str) -> None:
            @handle.on_update
            def _(event: Any) -> None:
                if event.client is None:
                    return
                value = handle.value
                remeshing = name in ("preview_resolution", "level")

                def job() -> Any:
                    try:
                        return ses.update_settings(**{name: value})
                    except ValueError:
                        handle.value = getattr(ses.settings, name)  # show the value still in use
                        raise

                self._submit(f"setting {name}", job, client=event.client, quiet=not remeshing)

        for handle, name in (
            (self.rounds, "max_rounds"),
            (self.step, "step"),
            (self.min_progress, "min_progress"),
            (self.mirror, "mirror"),
            (self.fit_steps, "fit_steps"),
            (self.preview_res, "preview_resolution"),
            (self.final_res, "final_resolution"),
            (self.level, "level"),
            (self.n_parts, "n_parts"),
            (self.n_shifts, "n_shifts"),
        ):
            setting(handle, name)

        @self.final_button.on_click
        def _(event: Any) -> None:
            self._submit("meshing at final resolution", self._show_final, client=event.client)

        @self.style_button.on_click
        def _(event: Any) -> None:
            other = str(self.style_dropdown.value)
            self._submit(f"transferring style of {other}", lambda: ses.transfer_from(other), client=event.client)

        @self.segment_button.on_click
        def _(event: Any) -> None:
            self._submit("segmenting", lambda: ses.segment_colours(), client=event.client)

        @self.clear_button.on_click
        def _(event: Any) -> None:
            self._submit("clearing colours", ses.clear_colours, client=event.client, quiet=True)

        for button, label, fn in (
            (self.undo_button, "undo", ses.undo),
            (self.redo_button, "redo", ses.redo),
            (self.reset_button, "reset", ses.reset),
        ):

            def bind(button: Any = button, label: str = label, fn: Callable = fn) -> None:
                @button.on_click
                def _(event: Any) -> None:
                    self._clear_staged()
                    self._submit(label, fn, client=event.client)

            bind()

        for button, fmt in ((self.export_ply, "ply"), (self.export_obj, "obj"), (self.export_npz, "npz")):

            def bind_export(button: Any = button, fmt: str = fmt) -> None:
                @button.on_click
                def _(event: Any) -> None:
                    self._submit(
                        f"exporting {fmt.upper()}", lambda: self._export(fmt, event.client), client=event.client
                    )

            bind_export()

    def _install_upload_guard(self) -> None:
        """Refuse an upload whose declared size is over the limit before its parts are buffered.

        viser assembles an upload in memory before calling on_upload; this handler runs right after
        viser's own start-of-transfer handler and drops the transfer's buffer, so the parts that follow
        are ignored. (parse_upload checks the real size again.) Uses viser internals; skipped if absent.
        """
        from viser import _messages

        gui = self.server.gui
        states = getattr(gui, "_current_file_upload_states", None)
        iface = getattr(gui, "_websock_interface", None)
        if states is None or iface is None:
            return
        limit = self.session.max_upload_bytes

        def guard(client_id: int, message: Any) -> None:
            if message.size_bytes > limit and message.transfer_uuid in states:
                states.pop(message.transfer_uuid, None)
                self._show_error(
                    f"upload {message.filename[:80]!r} is {message.size_bytes / 2**20:.1f} MB, over the limit of "
                    f"{limit / 2**20:g} MB (--max-upload-mb); refused",
                    None,
                )

        iface.register_handler(_messages.FileTransferStartUpload, guard)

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

    # ------------------------------------------------------------------ drawing
    def _draw_mesh(self, mesh: Any, colours: np.ndarray | None = None) -> None:
        scene = self.server.scene
        if len(mesh.vertices) == 0:
            if self._mesh_handle is not None:
                self._mesh_handle.remove()
                self._mesh_handle = None
            return
        mesh, colours = display_mesh(mesh, colours, self.max_faces)
        self.shown_faces = int(len(mesh.faces))
        if colours is None:
            self._mesh_handle = scene.add_mesh_simple(
                "/shape",
                np.asarray(mesh.vertices, np.float32),
                np.asarray(mesh.faces, np.uint32),
                color=MESH_COLOUR,
                flat_shading=False,
                side="double",
            )
        else:
            coloured = trimesh.Trimesh(mesh.vertices, mesh.faces, process=False)
            coloured.visual.vertex_colors = np.concatenate([colours, np.full((len(colours), 1), 255, np.uint8)], axis=1)
            self._mesh_handle = scene.add_mesh_trimesh("/shape", coloured)

    def _draw_handles(self, handles: np.ndarray, staged: dict[int, tuple[float, float, float]]) -> None:
        scene = self.server.scene
        k = len(handles)
        while len(self._gizmos) < k:
            i = len(self._gizmos)
            g = scene.add_transform_controls(
                f"/handles/{i}",
                scale=0.18,
                line_width=2.0,
                disable_rotations=True,
                depth_test=False,
                translation_limits=((-BOX_BOUND, BOX_BOUND),) * 3,
                position=tuple(handles[i]),
            )
            g.on_update(lambda event, i=i: self._on_gizmo(i, event))
            self._dots.append(scene.add_icosphere(f"/handles/{i}/dot", radius=0.025, color=HANDLE_COLOUR))
            scene.add_label(f"/handles/{i}/label", str(i), position=(0.03, 0.03, 0.03))
            self._gizmos.append(g)
        for i, g in enumerate(self._gizmos):
            pos = staged.get(i, tuple(float(v) for v in handles[i]))
            g.position = tuple(float(v) for v in pos)
            self._dots[i].color = STAGED_COLOUR if i in staged else HANDLE_COLOUR

    def _draw_targets(self, targets: dict[int, tuple[float, float, float]]) -> None:
        """Small markers at the targets of the edit in progress (none when targets is empty)."""
        for handle in self._target_markers:
            handle.remove()
        self._target_markers = [
            self.server.scene.add_icosphere(
                f"/targets/{i}", radius=0.02, color=STAGED_COLOUR, position=tuple(t), opacity=0.8
            )
            for i, t in sorted(targets.items())
        ]

    def _draw_propagation(self, before: np.ndarray | None, after: np.ndarray) -> None:
        """Segments from each handle's previous position to its new one (how an edit propagated)."""
        if self._propagation is not None:
            self._propagation.remove()
            self._propagation = None
        if before is None or before.shape != after.shape or np.allclose(before, after, atol=1e-6):
            return
        segs = np.stack([before, after], axis=1).astype(np.float32)
        self._propagation = self.server.scene.add_line_segments(
            "/propagation", segs, colors=(40, 60, 220), thickness=0.012
        )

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
