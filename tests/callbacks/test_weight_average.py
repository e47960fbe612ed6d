"""WeightAverage: the exponential moving average of the weights, checked step by step against one computed by
hand; what validation, later callbacks and checkpoints see; resuming repeats a straight run."""

from __future__ import annotations

import lightning as L
import pytest
import torch
from lightning.pytorch.callbacks import Callback, ModelCheckpoint
from torch.utils.data import DataLoader, TensorDataset

from callbacks.weight_average import WeightAverage
from tests.quiet_trainer import quiet_trainer

BATCHES_PER_EPOCH = 4
DECAY = 0.8


class TinyRegression(L.LightningModule):
    def __init__(self) -> None:
        super().__init__()
        torch.manual_seed(0)
        self.lin = torch.nn.Linear(3, 1)

    def training_step(self, batch, batch_idx):
        x, y = batch
        return ((self.lin(x).squeeze(-1) - y) ** 2).mean()

    def validation_step(self, batch, batch_idx):
        x, y = batch
        self.log("val/loss", ((self.lin(x).squeeze(-1) - y) ** 2).mean())

    def configure_optimizers(self):
        return torch.optim.SGD(self.parameters(), lr=0.05)


class Recorder(Callback):
    """The weights after every optimiser step, and those the validation epochs' last hook sees."""

    def __init__(self) -> None:
        self.after_step: list[torch.Tensor] = []
        self.at_validation: list[tuple[int, torch.Tensor]] = []
        self.at_train_end: torch.Tensor | None = None

    def on_train_batch_end(self, trainer, pl_module, outputs, batch, batch_idx) -> None:
        self.after_step.append(_flat(pl_module))

    def on_validation_epoch_end(self, trainer, pl_module) -> None:
        self.at_validation.append((trainer.global_step, _flat(pl_module)))

    def on_train_end(self, trainer, pl_module) -> None:
        self.at_train_end = _flat(pl_module)


def _flat(module) -> torch.Tensor:
    return torch.cat([p.detach().flatten() for p in module.parameters()]).clone()


def _loader() -> DataLoader:
    g = torch.Generator().manual_seed(0)
    x = torch.randn(4 * BATCHES_PER_EPOCH, 3, generator=g)
    return DataLoader(TensorDataset(x, x @ torch.tensor([1.0, -2.0, 0.5]) + 0.3), batch_size=4)


def _fit(tmp_path, epochs: int, start_step: int = 0, resume: bool = False):
    recorder = Recorder()
    trainer = quiet_trainer(
        max_epochs=epochs,
        callbacks=[
            WeightAverage(decay=DECAY, start_step=start_step),
            recorder,
            ModelCheckpoint(dirpath=tmp_path / "ckpt", save_last=True, every_n_epochs=1),
        ],
        num_sanity_val_steps=0,
    )
    module = TinyRegression()
    last = tmp_path / "ckpt" / "last.ckpt"
    trainer.fit(module, _loader(), _loader(), ckpt_path=str(last) if resume else None)
    return module, recorder, trainer


def _hand_average(weights: list[torch.Tensor], start_step: int) -> list[torch.Tensor | None]:
    """The average after each step (None before `start_step`): the first update copies, then EMA."""
    out: list[torch.Tensor | None] = []
    average = None
    for step, w in enumerate(weights):
        if step >= start_step:
            average = w.clone() if average is None else DECAY * average + (1 - DECAY) * w
        out.append(None if average is None else average.clone())
    return out


def test_average_matches_hand_computed_ema_everywhere(tmp_path):
    module, rec, _ = _fit(tmp_path, epochs=3)
    averages = _hand_average(rec.after_step, start_step=0)
    assert len(rec.after_step) == 3 * BATCHES_PER_EPOCH
    # Validation (and every callback's validation-epoch hook after the average's) sees the average ...
    assert [s for s, _ in rec.at_validation] == [4, 8, 12]
    for step, seen in rec.at_validation:
        torch.testing.assert_close(seen, averages[step - 1])
    # ... while training went on from the training weights: they differ from the average.
    assert not torch.allclose(rec.after_step[-1], averages[-1], atol=1e-4)
    # The other callbacks' final measures and the module after fit hold the average.
    torch.testing.assert_close(rec.at_train_end, averages[-1])
    torch.testing.assert_close(_flat(module), averages[-1])
    # A checkpoint holds the average as its weights and the training weights beside them.
    ckpt = torch.load(tmp_path / "ckpt" / "last.ckpt", weights_only=False)
    torch.testing.assert_close(torch.cat([v.flatten() for v in ckpt["state_dict"].values()]), averages[-1])
    torch.testing.assert_close(
        torch.cat([v.flatten() for v in ckpt["current_model_state"].values()]), rec.after_step[-1]
    )


def test_before_start_step_nothing_is_averaged(tmp_path):
    start = 6
    module, rec, _ = _fit(tmp_path, epochs=3, start_step=start)
    averages = _hand_average(rec.after_step, start_step=start)
    step, seen = rec.at_validation[0]
    assert step == 4 and averages[step - 1] is None
    torch.testing.assert_close(seen, rec.after_step[step - 1])  # the training weights, not the fit's start
    for step, seen in rec.at_validation[1:]:
        torch.testing.assert_close(seen, averages[step - 1])
    torch.testing.assert_close(_flat(module), averages[-1])


def test_checkpoint_before_start_step_holds_the_training_weights(tmp_path):
    module, rec, _ = _fit(tmp_path, epochs=1, start_step=100)
    ckpt = torch.load(tmp_path / "ckpt" / "last.ckpt", weights_only=False)
    assert "current_model_state" not in ckpt
    torch.testing.assert_close(torch.cat([v.flatten() for v in ckpt["state_dict"].values()]), rec.after_step[-1])
    torch.testing.assert_close(_flat(module), rec.after_step[-1])


@pytest.mark.parametrize("start", [0, 10])  # 10: the checkpoint resumed from (step 8) holds no average yet
def test_resumed_fit_repeats_a_straight_one(tmp_path, start):
    straight, _, _ = _fit(tmp_path / "straight", epochs=4, start_step=start)
    _fit(tmp_path / "resumed", epochs=2, start_step=start)
    resumed, rec, _ = _fit(tmp_path / "resumed", epochs=4, start_step=start, resume=True)
    assert len(rec.after_step) == 2 * BATCHES_PER_EPOCH  # only the second half ran
    torch.testing.assert_close(_flat(resumed), _flat(straight))


@pytest.mark.parametrize("decay, start", [(0.0, 0), (1.0, 0), (0.9, -1)])
def test_bad_settings_are_named(decay, start):
    with pytest.raises(ValueError, match="weight average"):
        WeightAverage(decay=decay, start_step=start)
