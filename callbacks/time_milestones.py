"""A time-capped stage's step milestones (the learning-rate drop, the weight average's start) moved earlier
on a machine too slow to reach them within the stage's minutes (`<stage>.milestones_time_fraction`)."""

from __future__ import annotations

from collections import Counter

from lightning.pytorch.callbacks import Callback, Timer
from torch.optim.lr_scheduler import MultiStepLR

from callbacks.weight_average import WeightAverage


class TimeMilestones(Callback):
    """Once `fraction` of the stage's `max_minutes` has passed, the first learning-rate milestone still ahead
    (a `MultiStepLR`'s) and the start of a `WeightAverage` still ahead move to the next step.

    The presets count milestones in steps (the cpu preset's autoencoder drops its learning rate and starts
    averaging at step 1000, about halfway through its time budget on a CPU with native bf16); a CPU that runs
    the same stage at a fraction of the steps per minute would otherwise end it before either
    (docs/experiments/amd-no-bf16.md). Where the milestones come before `fraction` of the time
    nothing moves. Elapsed time is the Trainer's `Timer` (restored on resume); the decision is broadcast from
    rank zero so every DDP rank moves at the same step; what moved lives in the scheduler's and the weight
    average's checkpointed state.

    fraction: in (0, 1); max_minutes: the stage's time budget (> 0).
    """

    def __init__(self, fraction: float, max_minutes: float) -> None:
        if not 0.0 < fraction < 1.0:
            raise ValueError(f"time milestones: fraction must lie in (0, 1), got {fraction}")
        if not max_minutes or max_minutes <= 0:
            raise ValueError(f"time milestones: need the stage's max_minutes > 0, got {max_minutes}")
        self.fraction, self.budget_seconds = float(fraction), 60.0 * float(max_minutes)
        self.moved_at: int | None = None  # the step at which the milestones were due (None: not yet)

    @staticmethod
    def elapsed_seconds(trainer) -> float:
        """Training wall time of the fit so far (the Trainer's `Timer`, which `max_time` installs)."""
        timer = next((c for c in trainer.callbacks if isinstance(c, Timer)), None)
        if timer is None:
            raise RuntimeError("time milestones need the Trainer's max_time (the stage's max_minutes)")
        return float(timer.time_elapsed("train"))

    def on_train_batch_start(self, trainer, pl_module, batch, batch_idx: int) -> None:
        if self.moved_at is not None:
            return
        due = trainer.strategy.broadcast(self.elapsed_seconds(trainer) >= self.fraction * self.budget_seconds)
        if not due:
            return
        step = int(trainer.global_step)
        self.moved_at = step
        moved = []
        for config in trainer.lr_scheduler_configs:
            scheduler = config.scheduler
            if not isinstance(scheduler, MultiStepLR):
                continue
            # MultiStepLR applies a milestone when its counter reaches it exactly: the next call of `step()`.
            upcoming = scheduler.last_epoch + 1
            ahead = sorted(m for m in scheduler.milestones if m > upcoming)
            if ahead:
                counts = Counter(scheduler.milestones)
                counts[upcoming] += counts.pop(ahead[0])
                scheduler.milestones = counts
                moved.append(f"learning-rate drop {ahead[0]} -> {upcoming} ({config.interval})")
        for callback in trainer.callbacks:
            if isinstance(callback, WeightAverage) and (callback.update_starting_at_step or 0) > step:
                moved.append(f"weight average start {callback.update_starting_at_step} -> {step}")
                callback.update_starting_at_step = step
        if moved and trainer.is_global_zero:
            print(
                f"{self.fraction:.0%} of the stage's {self.budget_seconds / 60:g} minutes passed at step {step}: "
                + ", ".join(moved)
            )

    def state_dict(self) -> dict:
        return {"moved_at": self.moved_at}

    def load_state_dict(self, state_dict: dict) -> None:
        self.moved_at = state_dict.get("moved_at")
