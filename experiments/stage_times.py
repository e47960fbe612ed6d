"""Where a stage's wall time goes: the training steps against the fixed costs around them (validation, the
callbacks' work, checkpoint writes), from the actions Lightning's profiler hooks already name.

`StageProfiler` is a Lightning `Profiler` that attributes every profiled action to a part of the stage
(`part_of`) and adds up, per part, the time of the outermost action that belongs to a part, so nested
actions (a checkpoint write inside `ModelCheckpoint`'s hook, a strategy's `training_step` inside
`run_training_batch`) count once. `stage_times` turns its totals and the stage's wall time into the
figures `fit_stage` (`experiments/trainers.py`) writes to `<stage>/stage_times.json`.
"""

from __future__ import annotations

import re
import time
from collections import defaultdict
from collections.abc import Iterator
from contextlib import contextmanager
from functools import cache

from lightning.pytorch.profilers import Profiler

#: The parts a step is made of; every other part is a fixed cost of the stage.
STEP_PARTS = ("training steps", "data loading")

_CALLBACK = re.compile(r"^\[Callback\]([A-Za-z_][A-Za-z0-9_]*)")


@cache  # a stage names a few dozen actions, asked for at every hook of every step
def part_of(action: str) -> str | None:
    """The part of a stage a Lightning profiler action belongs to, None for a container that only holds
    other actions (the epoch loop).

    >>> part_of("run_training_batch"), part_of("[Callback]MeshExport.on_validation_end")
    ('training steps', 'MeshExport')
    """
    if action == "run_training_batch":
        return "training steps"
    if action.endswith("train_dataloader_next"):
        return "data loading"
    if action.endswith("val_dataloader_next") or re.match(r"^\[Strategy\]\w+\.validation_step$", action):
        return "validation steps"
    if action == "save_checkpoint":
        return "checkpoint writes"
    match = _CALLBACK.match(action)
    if match:
        name = match.group(1)
        return "checkpoint writes" if name == "ModelCheckpoint" else name
    if action.startswith(("[LightningModule]", "[LightningDataModule]", "[Strategy]")):
        return "module and strategy hooks"
    return None


class StageProfiler(Profiler):
    """Per part of a stage (`part_of`), the summed wall time of its outermost actions and their count.

    Lightning nests its actions properly (context managers), so a stack of the open ones tells whether
    an action lies inside one that already counts. Cheap (a `perf_counter` per hook) and silent: it
    writes no report of its own.
    """

    def __init__(self) -> None:
        super().__init__()
        self.seconds: dict[str, float] = defaultdict(float)
        self.calls: dict[str, int] = defaultdict(int)
        self.actions: dict[str, float] = defaultdict(float)  # the same seconds by Lightning's action name
        self._open: list[tuple[str, str | None, float]] = []  # (action, its part, start)

    def start(self, action_name: str, part: str | None = None) -> None:
        """Open an action; it counts toward `part` (default: `part_of(action_name)`)."""
        self._open.append((action_name, part or part_of(action_name), time.perf_counter()))

    def stop(self, action_name: str) -> None:
        # Search from the top: an action that raised may have left its inner ones open.
        for i in range(len(self._open) - 1, -1, -1):
            if self._open[i][0] == action_name:
                _, part, started = self._open[i]
                del self._open[i:]
                if part is not None and not any(p is not None for _, p, _ in self._open):
                    seconds = time.perf_counter() - started
                    self.seconds[part] += seconds
                    self.calls[part] += 1
                    self.actions[action_name] += seconds
                return

    def summary(self) -> str:
        return ""

    @contextmanager
    def measure(self, part: str) -> Iterator[None]:
        """Time work around Lightning's fit (the stage's final validation) as `part`; what it holds counts once."""
        self.start(part, part)
        try:
            yield
        finally:
            self.stop(part)


def stage_times(
    seconds: dict[str, float],
    calls: dict[str, int],
    wall_seconds: float,
    steps: int,
    actions: dict[str, float] | None = None,
) -> dict:
    """The stage's time budget, for `<stage>/stage_times.json`.

    seconds / calls: per part (`StageProfiler`); actions: the same seconds by action name (the 12 largest
    are kept, to tell which hook a part's time went to); wall_seconds: the whole stage (>= the parts' sum, the
    remainder is Lightning's loop, logging and progress bar); steps: optimiser steps taken in it.
    Returns wall and step seconds, the fixed costs (everything but `STEP_PARTS`) in seconds and as a
    share of the stage, each part's seconds and calls, seconds per step and the largest actions.
    """
    if wall_seconds <= 0:
        raise ValueError(f"stage_times: wall_seconds must be > 0, got {wall_seconds}")
    step_seconds = sum(seconds.get(p, 0.0) for p in STEP_PARTS)
    fixed = max(wall_seconds - step_seconds, 0.0)
    spent = dict(seconds)
    spent["loop, logging and progress bar"] = max(wall_seconds - sum(seconds.values()), 0.0)
    parts = {
        p: {"seconds": round(s, 3), "calls": int(calls.get(p, 0))}
        for p, s in sorted(spent.items(), key=lambda kv: -kv[1])
    }
    return {
        "wall_seconds": round(wall_seconds, 3),
        "steps": int(steps),
        "step_seconds": round(step_seconds, 3),
        "seconds_per_step": round(seconds.get("training steps", 0.0) / steps, 4) if steps else None,
        "fixed_seconds": round(fixed, 3),
        "fixed_share": round(fixed / wall_seconds, 4),
        "parts": parts,
        "largest_actions": {a: round(t, 3) for a, t in sorted((actions or {}).items(), key=lambda kv: -kv[1])[:12]},
    }


def describe(times: dict, stage: str) -> str:
    """One line for the console: the fixed share and its three largest parts."""
    fixed = [(p, v["seconds"]) for p, v in times["parts"].items() if p not in STEP_PARTS][:3]
    top = ", ".join(f"{p} {s:.1f} s" for p, s in fixed)
    return (
        f"{stage}: {times['wall_seconds']:.0f} s, {times['steps']} steps; fixed costs {times['fixed_seconds']:.1f} s "
        f"= {times['fixed_share']:.1%} of the stage ({top})"
    )
