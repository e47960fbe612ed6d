"""TimeMilestones: on a clock where each step takes one second, a 10-second stage with the milestones at half
its time drops the learning rate and starts the weight average at step 5 instead of 1000; milestones already
before that stay; a resumed fit keeps what moved."""

from __future__ import annotations

import lightning as L
import pytest
import torch
from lightning.pytorch.callbacks import Callback, ModelCheckpoint
from torch.utils.data import DataLoader, TensorDataset

from callbacks.time_milestones import TimeMilestones
from callbacks.weight_average import WeightAverage
from tests.quiet_trainer import quiet_trainer

LR, LR_AFTER = 0.05, 0.01
BUDGET_MINUTES = 10 / 60  # 10 "seconds" of the fake clock below: due at step 5 with fraction 0.5


class SteppedRegression(L.LightningModule):
    def __init__(self, milestone: int) -> None:
        super().__init__()
        torch.manual_seed(0)
        self.lin = torch.nn.Linear(3, 1)
        self.milestone = milestone

    def training_step(self, batch, batch_idx):
        x, y = batch
        return ((self.lin(x).squeeze(-1) - y) ** 2).mean()

    def configure_optimizers(self):
        opt = torch.optim.SGD(self.parameters(), lr=LR)
        sched = torch.optim.lr_scheduler.MultiStepLR(opt, milestones=[self.milestone], gamma=LR_AFTER / LR)
        return {"optimizer": opt, "lr_scheduler": {"scheduler": sched, "interval": "step"}}


class LrRecorder(Callback):
    def __init__(self) -> None:
        self.lrs: dict[int, float] = {}

    def on_train_batch_start(self, trainer, pl_module, batch, batch_idx) -> None:
        self.lrs[trainer.global_step] = trainer.optimizers[0].param_groups[0]["lr"]


@pytest.fixture(autouse=True)
def one_second_per_step(monkeypatch):
    monkeypatch.setattr(TimeMilestones, "elapsed_seconds", staticmethod(lambda trainer: float(trainer.global_step)))


def _loader() -> DataLoader:
    g = torch.Generator().manual_seed(0)
    x = torch.randn(16, 3, generator=g)
    return DataLoader(TensorDataset(x, x @ torch.tensor([1.0, -2.0, 0.5])), batch_size=4)


def _fit(tmp_path, max_steps: int, milestone: int = 1000, start: int = 1000, resume: bool = False):
    average, milestones, lrs = (
        WeightAverage(decay=0.8, start_step=start),
        TimeMilestones(0.5, BUDGET_MINUTES),
        LrRecorder(),
    )
    trainer = quiet_trainer(
        max_steps=max_steps,
        max_time={"minutes": 10},
        callbacks=[average, milestones, lrs, ModelCheckpoint(dirpath=tmp_path, save_last=True, every_n_train_steps=1)],
    )
    last = tmp_path / "last.ckpt"
    trainer.fit(SteppedRegression(milestone), _loader(), ckpt_path=str(last) if resume else None)
    return trainer, average, milestones, lrs.lrs


def test_milestones_move_to_the_time_fraction(tmp_path, capsys):
    trainer, average, milestones, lrs = _fit(tmp_path, max_steps=12)
    assert milestones.moved_at == 5
    # The step due (5) still runs at the first rate; every step after it at the dropped one.
    assert all(lrs[s] == pytest.approx(LR) for s in range(6))
    assert all(lrs[s] == pytest.approx(LR_AFTER) for s in range(6, 12))
    assert average.update_starting_at_step == 5
    assert int(average._average_model.n_averaged) == 12 - 5  # steps 5..11 averaged
    assert "learning-rate drop 1000 -> 6" in capsys.readouterr().out


def test_milestones_before_the_time_fraction_stay(tmp_path, capsys):
    trainer, average, milestones, lrs = _fit(tmp_path, max_steps=10, milestone=3, start=2)
    assert lrs[2] == pytest.approx(LR) and lrs[3] == pytest.approx(LR_AFTER)  # dropped where configured
    assert average.update_starting_at_step == 2 and int(average._average_model.n_averaged) == 10 - 2
    assert milestones.moved_at == 5 and "passed at step" not in capsys.readouterr().out


def test_a_resumed_fit_keeps_what_moved(tmp_path):
    _fit(tmp_path, max_steps=8)
    trainer, average, milestones, lrs = _fit(tmp_path, max_steps=12, resume=True)
    assert sorted(lrs) == [8, 9, 10, 11]  # only the rest ran
    assert all(lr == pytest.approx(LR_AFTER) for lr in lrs.values())
    assert average.update_starting_at_step == 5 and milestones.moved_at == 5
    assert int(average._average_model.n_averaged) == 12 - 5


@pytest.mark.parametrize("fraction, minutes", [(0.0, 1.0), (1.0, 1.0), (0.5, None), (0.5, 0.0)])
def test_bad_settings_are_named(fraction, minutes):
    with pytest.raises(ValueError, match="time milestones"):
        TimeMilestones(fraction, minutes)
