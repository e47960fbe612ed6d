"""An exponential moving average of a stage's weights: what validation, the other callbacks' final
measures and the stage's checkpoint see (`<stage>.ema_decay`, beyond the paper)."""

from __future__ import annotations

from lightning.pytorch.callbacks import EMAWeightAveraging


class WeightAverage(EMAWeightAveraging):
    """Lightning's EMA callback, with the training weights swapped back at `on_validation_end` instead of
    `on_validation_epoch_end`.

    Placed first among the callbacks, it swaps the average in before any other callback's validation-epoch
    hooks run and back only after all of them have run (Lightning calls a hook on every callback in list order
    before the next hook), and at the end of training copies the average in before the other callbacks'
    final measures: the mesh exports, the edit-projection check and the segmentation metrics all measure the
    averaged weights the checkpoint holds.

    Until the first update (`start_step`) nothing is swapped and checkpoints hold the training weights alone;
    resuming from such a checkpoint starts the average afresh. Unlike the measuring callbacks it runs on every
    rank: each rank holds the weights it validates and saves.

    decay: the average's decay per optimiser step (0.995: the last ~200 steps weigh most).
    start_step: optimiser step from which the average is taken; its first update copies the weights.
    """

    def __init__(self, decay: float, start_step: int = 0) -> None:
        if not 0.0 < decay < 1.0:
            raise ValueError(f"weight average: decay must lie in (0, 1), got {decay}")
        if start_step < 0:
            raise ValueError(f"weight average: start_step must be >= 0, got {start_step}")
        super().__init__(decay=decay, update_starting_at_step=start_step)

    @property
    def averaging(self) -> bool:
        """Whether the average holds any step yet (before `start_step` it holds the weights of the fit's start)."""
        return self._average_model is not None and int(self._average_model.n_averaged) > 0

    def on_validation_epoch_start(self, trainer, pl_module) -> None:
        if self.averaging:
            self._swap_models(pl_module)

    def on_validation_epoch_end(self, trainer, pl_module) -> None:
        pass

    def on_validation_end(self, trainer, pl_module) -> None:
        if self.averaging:
            self._swap_models(pl_module)

    def on_train_end(self, trainer, pl_module) -> None:
        if self.averaging:
            self._copy_average_to_current(pl_module)

    def adopt_buffers(self, pl_module) -> None:
        """Copy the module's buffers into the average (after `on_train_end` copied it in and the buffers were
        recomputed for it: `BatchNormRefresh`), so the checkpoint, which holds the average, has them."""
        if self.averaging:
            for average, current in zip(self._average_model.module.buffers(), pl_module.buffers()):
                average.data.copy_(current.data)

    def state_dict(self) -> dict:
        # The start step may have moved during the fit (callbacks.time_milestones): a resume keeps it.
        return {**super().state_dict(), "start_step": self.update_starting_at_step}

    def load_state_dict(self, state_dict: dict) -> None:
        super().load_state_dict(state_dict)
        if state_dict.get("start_step") is not None:
            self.update_starting_at_step = int(state_dict["start_step"])

    def on_save_checkpoint(self, trainer, pl_module, checkpoint: dict) -> None:
        if self.averaging:
            super().on_save_checkpoint(trainer, pl_module, checkpoint)

    def on_load_checkpoint(self, trainer, pl_module, checkpoint: dict) -> None:
        # A checkpoint saved before the first update holds no average (and needs none: the first update copies).
        if "averaging_state" in checkpoint:
            super().on_load_checkpoint(trainer, pl_module, checkpoint)
