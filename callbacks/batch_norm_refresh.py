"""Batch-norm statistics recomputed for the weights being evaluated, at the positions the encoder reads after
training (`<stage>.refresh_batch_norm`, beyond the paper)."""

from __future__ import annotations

import torch
from lightning.pytorch.callbacks import Callback

from callbacks.weight_average import WeightAverage


class BatchNormRefresh(Callback):
    """Before every validation and at the end of training, one pass over the training shapes at the fixed
    sample subset of validation and of `ShapeEditor` (the DataModule's `fixed_train_dataloader`) recomputes
    the module's batch-norm statistics (`refresh_batch_norm(batches)`) for the weights then in place: the
    weight average's where one is kept (placed right after `WeightAverage`, it runs after the swap), so
    validation, the other callbacks' final measures and the checkpoint all see statistics of their weights
    and of the positions they encode from.

    Why the positions matter: training draws one random subset of the uniform samples per batch, and the
    batch's own mean removes what that subset adds to every shape's pooled features; running statistics
    average over subsets and leave the fixed subset's offset in (a large share of the normalising scale:
    docs/experiments/batch-norm-statistics.md), which every encoded style then carries.

    The pass runs under a forked torch RNG, so the training batches drawn afterwards are the same as without
    it. Every rank reads all training shapes (the DataModule's loader, not the Trainer's distributed one), so
    all ranks hold the same statistics.
    """

    def setup(self, trainer, pl_module, stage: str) -> None:
        if not callable(getattr(pl_module, "refresh_batch_norm", None)):
            raise ValueError(
                f"refresh_batch_norm: {type(pl_module).__name__} has no refresh_batch_norm(batches) "
                f"method (only the autoencoder stage supports it)"
            )

    def _refresh(self, trainer, pl_module) -> None:
        datamodule = trainer.datamodule
        if not callable(getattr(datamodule, "fixed_train_dataloader", None)):
            raise ValueError("refresh_batch_norm needs the stage's DataModule with a fixed_train_dataloader()")
        with torch.random.fork_rng(devices=[]), torch.no_grad():
            pl_module.refresh_batch_norm(datamodule.fixed_train_dataloader())

    def on_validation_epoch_start(self, trainer, pl_module) -> None:
        self._refresh(trainer, pl_module)

    def on_train_end(self, trainer, pl_module) -> None:
        self._refresh(trainer, pl_module)
        for callback in trainer.callbacks:
            if isinstance(callback, WeightAverage):
                callback.adopt_buffers(pl_module)
