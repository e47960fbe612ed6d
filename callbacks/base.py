"""Shared plumbing of the autoencoder stage's callbacks: when to run, on which shapes, where to write."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from lightning.pytorch.callbacks import Callback

from datamodules.prepare import open_collection
from editing.api import ShapeEditor
from editing.projection import plain_numbers


@dataclass(eq=False, kw_only=True)
class PeriodicEditorCallback(Callback):
    """Runs `measure(trainer, pl_module, editor, shape_ids)` every N epochs (after validation) and at the end.

    Works on rank zero only, through the editing API (which switches the module to eval/no_grad and back),
    on the first `n_shapes` validation shapes. Results go to the logger and, one JSON line per call, to
    `<out_dir>/<name>.jsonl` under the run folder.

    collection_root: the prepared collection the shapes are read from; every_n_epochs: how often (0: only at
    the end of training); out_dir: where the JSON lines go (None: the trainer's root folder). A subclass is a
    keyword-only dataclass too: its options are fields beside these, and it re-declares a field of the schedule
    to give it another default. Every int / float field holds a plain number (`editing.projection.plain_numbers`).
    """

    name = "editor_callback"

    collection_root: str
    every_n_epochs: int = 50
    n_shapes: int = 3
    out_dir: str | None = None

    def __post_init__(self) -> None:
        plain_numbers(self)
        self._collection = None
        self.last_metrics: dict[str, Any] = {}

    # -------------------------------------------------------------------------------- what subclasses give
    def measure(self, trainer, pl_module, editor, shape_ids: list[str], final: bool) -> dict[str, Any]:
        raise NotImplementedError

    # ------------------------------------------------------------------------------------------- plumbing
    @property
    def collection(self):
        if self._collection is None:
            self._collection = open_collection(self.collection_root)
        return self._collection

    def _shape_ids(self, trainer) -> list[str]:
        dm = trainer.datamodule
        ids = list(getattr(dm, "val_ids", []) or []) or list(getattr(dm, "train_ids", []) or [])
        return ids[: self.n_shapes]

    def _output_dir(self, trainer) -> Path:
        return Path(self.out_dir) if self.out_dir else Path(trainer.default_root_dir)

    def _run(self, trainer, pl_module, final: bool) -> None:
        if not trainer.is_global_zero or trainer.sanity_checking:
            return
        ids = self._shape_ids(trainer)
        if not ids:
            return

        # The encoders see as many samples as in training (PointNet's max pool depends on the count).
        count = int(getattr(trainer.datamodule, "uniform_per_item", 4096) or 4096)
        editor = ShapeEditor(
            pl_module,
            self.collection.uniform_positions,
            self.collection,
            n_encode_points=count,
            device=pl_module.device,
            encode_subset=getattr(trainer.datamodule, "encode_subset", "farthest"),
        )
        metrics = self.measure(trainer, pl_module, editor, ids, final)
        self.last_metrics = metrics
        numeric = {k: float(v) for k, v in metrics.items() if isinstance(v, (int, float))}
        if numeric:
            for logger in trainer.loggers:
                logger.log_metrics(numeric, step=trainer.global_step)
        out = self._output_dir(trainer)
        out.mkdir(parents=True, exist_ok=True)
        with open(out / f"{self.name}.jsonl", "a") as fh:
            fh.write(
                json.dumps(
                    {"epoch": trainer.current_epoch, "step": trainer.global_step, "final": final, **metrics},
                    default=str,
                )
                + "\n"
            )

    def on_validation_epoch_end(self, trainer, pl_module) -> None:
        if (
            self.every_n_epochs > 0
            and (trainer.current_epoch + 1) % self.every_n_epochs == 0
            and trainer.state.fn == "fit"
        ):
            self._run(trainer, pl_module, final=False)

    def on_train_end(self, trainer, pl_module) -> None:
        self._run(trainer, pl_module, final=True)
