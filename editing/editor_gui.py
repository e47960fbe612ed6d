"""The browser editor's panel: the widgets of every folder and what each one does when used (each action
queued on the app's worker thread), and the guard that refuses an upload over the size limit before its
parts are buffered.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from editing.api import BOX_BOUND
from editing.editor_scene import box_tuple
from editing.editor_session import SETTING_BOUNDS, UPLOAD_SUFFIXES
from geometry.axes import AXES

__all__ = ["EditorGui", "NO_FORWARD", "RUN_DEFAULT"]

#: The Up axis choice that reads an upload as the run's collection was prepared, and the Forward axis
#: choice that turns nothing about the vertical.
RUN_DEFAULT = "run default"
NO_FORWARD = "none"


class EditorGui:
    """The panel-building methods of :class:`editing.editor.EditorApp` (its server, session and job queue)."""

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
            # The axes an upload is read in: set before uploading, or changed after (the upload is read again).
            default_up = self.session.editor.inputs.default_up_axis
            self.up_axis = gui.add_dropdown(
                "Up axis",
                (RUN_DEFAULT, *AXES),
                initial_value=RUN_DEFAULT,
                hint=f"the uploaded file's up axis ({RUN_DEFAULT}: {default_up}, as the run's collection); "
                "ShapeNet and most CAD exports are y",
            )
            self.forward_axis = None
            if self.session.editor.inputs.forward is not None:
                self.forward_axis = gui.add_dropdown(
                    "Forward axis",
                    (NO_FORWARD, *AXES),
                    initial_value=NO_FORWARD,
                    hint="the file's axis its front points along (airplanes: the nose), turned onto the collection's",
                )
            self.upload = gui.add_upload_button(
                f"Upload mesh ({' '.join(UPLOAD_SUFFIXES)}, ≤ {self.session.max_upload_bytes / 2**20:g} MB)",
                icon=None,
                mime_type="*/*",
            )
            self.fit_info = gui.add_markdown("")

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
            up, forward = self._upload_axes()
            self._submit(
                f"reading upload {f.name[:40]}",
                lambda: self._after_upload(ses.load_upload(f.name, f.content, up, forward), event.client),
                client=event.client,
            )

        for dropdown in (self.up_axis, self.forward_axis):
            if dropdown is None:
                continue

            @dropdown.on_update
            def _(event: Any) -> None:
                if event.client is None or ses.upload is None:
                    return  # used for the next upload
                up, forward = self._upload_axes()
                self._submit(
                    f"reading the upload with {'up ' + (up or 'default')}",
                    lambda: self._after_upload(ses.reorient_upload(up, forward), event.client),
                    client=event.client,
                )

        @self.handle_index.on_update
        def _(_: Any) -> None:
            idx = self._gui_index()
            if idx is not None and ses.state is not None:
                with self._staged_lock:
                    pos = self._staged.get(idx)
                self.target.value = box_tuple(pos if pos is not None else ses.handles[idx])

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

    def _upload_axes(self) -> tuple[str | None, str | None]:
        """The (up, forward) axes the panel names for an upload (None: the run's default / no turn)."""
        up = None if self.up_axis.value == RUN_DEFAULT else str(self.up_axis.value)
        forward = None
        if self.forward_axis is not None and self.forward_axis.value != NO_FORWARD:
            forward = str(self.forward_axis.value)
        return up, forward

    def _after_upload(self, state: Any, client: Any) -> str:
        """After an upload was encoded: notify when it lies outside what the model learned -> the status."""
        upload = self.session.upload
        if upload is not None and upload.report is not None and upload.report.warn:
            for c in [client] if client is not None else list(self.server.get_clients().values()):
                try:
                    c.add_notification(
                        "Outside what the model learned", upload.report.warning(cli=False), color="yellow"
                    )
                except Exception:  # noqa: BLE001 - a disconnected page
                    pass
            return f"loaded {state.description}: outside what the model learned (see Shape)"
        return f"loaded {state.description}"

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
