"""Where a stage's time goes: the profiler's attribution of nested actions, the budget's arithmetic, and the
file a real fit writes."""

import pytest

from experiments import stage_times as st
from experiments.stage_times import StageProfiler, part_of, stage_times


def test_part_of_names_lightnings_actions():
    assert part_of("run_training_batch") == "training steps"
    assert part_of("[_TrainingEpochLoop].train_dataloader_next") == "data loading"
    assert part_of("[_EvaluationLoop].val_dataloader_next") == "validation steps"
    assert part_of("[Strategy]SingleDeviceStrategy.validation_step") == "validation steps"
    assert part_of("[Strategy]SingleDeviceStrategy.training_step") == "module and strategy hooks"
    assert part_of("save_checkpoint") == "checkpoint writes"
    assert part_of("[Callback]ModelCheckpoint{'monitor': None}.on_train_epoch_end") == "checkpoint writes"
    assert part_of("[Callback]MeshExport.on_validation_end") == "MeshExport"
    assert part_of("run_training_epoch") is None


class FakeClock:
    def __init__(self):
        self.now = 0.0

    def __call__(self):
        return self.now


def test_nested_actions_count_once_in_their_outermost_part(monkeypatch):
    clock = FakeClock()
    monkeypatch.setattr(st.time, "perf_counter", clock)
    prof = StageProfiler()
    prof.start("run_training_epoch")  # a container: claims nothing
    for _ in range(3):
        prof.start("run_training_batch")
        prof.start("[Strategy]SingleDeviceStrategy.training_step")  # inside the step: not counted again
        clock.now += 2.0
        prof.stop("[Strategy]SingleDeviceStrategy.training_step")
        clock.now += 0.5
        prof.stop("run_training_batch")
    prof.start("[Callback]ModelCheckpoint{}.on_train_epoch_end")
    prof.start("save_checkpoint")
    prof.start("[Callback]WeightAverage.on_save_checkpoint")
    clock.now += 0.25
    prof.stop("[Callback]WeightAverage.on_save_checkpoint")
    prof.stop("save_checkpoint")
    prof.stop("[Callback]ModelCheckpoint{}.on_train_epoch_end")
    prof.stop("run_training_epoch")
    with prof.measure("final validation"):
        prof.start("[Strategy]SingleDeviceStrategy.validation_step")
        clock.now += 1.0
        prof.stop("[Strategy]SingleDeviceStrategy.validation_step")
    assert dict(prof.seconds) == {"training steps": 7.5, "checkpoint writes": 0.25, "final validation": 1.0}
    assert dict(prof.calls) == {"training steps": 3, "checkpoint writes": 1, "final validation": 1}
    assert (
        prof.actions["[Callback]ModelCheckpoint{}.on_train_epoch_end"] == 0.25 and "save_checkpoint" not in prof.actions
    )


def test_an_action_left_open_by_an_exception_does_not_block_its_parent(monkeypatch):
    clock = FakeClock()
    monkeypatch.setattr(st.time, "perf_counter", clock)
    prof = StageProfiler()
    prof.start("[Callback]MeshExport.on_validation_end")
    prof.start("[Strategy]SingleDeviceStrategy.batch_to_device")  # never stopped
    clock.now += 3.0
    prof.stop("[Callback]MeshExport.on_validation_end")
    prof.start("run_training_batch")
    clock.now += 1.0
    prof.stop("run_training_batch")
    assert dict(prof.seconds) == {"MeshExport": 3.0, "training steps": 1.0}


def test_stage_times_splits_the_wall_time():
    seconds = {"training steps": 90.0, "data loading": 2.0, "MeshExport": 4.0, "checkpoint writes": 1.0}
    calls = {"training steps": 45, "data loading": 45, "MeshExport": 1, "checkpoint writes": 3}
    times = stage_times(
        seconds, calls, wall_seconds=100.0, steps=45, actions={"run_training_batch": 90.0, "b": 1.0, "a": 4.0}
    )
    assert times["step_seconds"] == 92.0 and times["fixed_seconds"] == 8.0 and times["fixed_share"] == 0.08
    assert times["seconds_per_step"] == 2.0
    assert times["parts"]["loop, logging and progress bar"]["seconds"] == 3.0  # 100 - 97 profiled
    assert list(times["parts"])[:2] == ["training steps", "MeshExport"]  # largest first
    assert sum(p["seconds"] for p in times["parts"].values()) == pytest.approx(100.0)
    assert list(times["largest_actions"]) == ["run_training_batch", "a", "b"]
    with pytest.raises(ValueError, match="wall_seconds"):
        stage_times(seconds, calls, wall_seconds=0.0, steps=1)
