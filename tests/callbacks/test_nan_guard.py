"""NanGuard: stops at the first non-finite loss, before the weights change, and keeps the last good checkpoint."""

from __future__ import annotations

import math
from types import SimpleNamespace

import lightning as L
import pytest
import torch
from lightning.pytorch.callbacks import ModelCheckpoint
from torch.utils.data import DataLoader, TensorDataset

from callbacks.nan_guard import NanGuard, NonFiniteLossError
from tests.quiet_trainer import quiet_trainer

BATCHES_PER_EPOCH = 4


class TinyRegression(L.LightningModule):
    """A linear model whose loss becomes ``bad_value`` at global step ``bad_step`` (via NaN/inf inputs)."""

    def __init__(self, bad_step: int = -1, bad_value: float = math.nan, manual: bool = False) -> None:
        super().__init__()
        self.save_hyperparameters()
        self.lin = torch.nn.Linear(3, 1)
        self.automatic_optimization = not manual
        self.weights_at_bad_step: torch.Tensor | None = None

    def training_step(self, batch, batch_idx):
        x, y = batch
        if self.global_step == self.hparams.bad_step:
            x = x.clone()
            x[0, 0] = self.hparams.bad_value
            self.weights_at_bad_step = self.lin.weight.detach().clone()
        err = (self.lin(x).squeeze(-1) - y) ** 2
        self.log("train/loss_fit", err.mean())
        self.log("train/loss_penalty", 1e-3 * self.lin.weight.square().sum())
        loss = err.mean() + 1e-3 * self.lin.weight.square().sum()
        if self.automatic_optimization:
            return loss
        # Manual optimisation that never calls manual_backward: only the batch-end check sees the loss.
        self.optimizers().step()
        return loss

    def configure_optimizers(self):
        return torch.optim.SGD(self.parameters(), lr=0.05)


def _loader() -> DataLoader:
    g = torch.Generator().manual_seed(0)
    x = torch.randn(4 * BATCHES_PER_EPOCH, 3, generator=g)
    y = x @ torch.tensor([1.0, -2.0, 0.5])
    return DataLoader(TensorDataset(x, y), batch_size=4)


def _trainer(tmp_path, epochs: int = 3) -> L.Trainer:
    return quiet_trainer(
        max_epochs=epochs,
        callbacks=[
            NanGuard(stage="unit"),
            ModelCheckpoint(dirpath=tmp_path / "ckpt", save_last=True, every_n_epochs=1),
        ],
        default_root_dir=tmp_path,
    )


def test_finite_losses_train_normally(tmp_path):
    module = TinyRegression()
    trainer = _trainer(tmp_path)
    trainer.fit(module, _loader())
    assert trainer.global_step == 3 * BATCHES_PER_EPOCH
    assert (tmp_path / "ckpt" / "last.ckpt").is_file()


@pytest.mark.parametrize("bad_value", [math.nan, math.inf], ids=["nan", "inf"])
def test_non_finite_loss_stops_before_the_update_and_keeps_the_checkpoint(tmp_path, bad_value):
    bad_step = 2 * BATCHES_PER_EPOCH + 1  # epoch 2, batch 1: checkpoints of epochs 0 and 1 exist
    module = TinyRegression(bad_step=bad_step, bad_value=bad_value)
    trainer = _trainer(tmp_path, epochs=5)
    with pytest.raises(NonFiniteLossError) as info:
        trainer.fit(module, _loader())
    message = str(info.value)
    assert "stage 'unit'" in message and f"step {bad_step}" in message and "epoch 2, batch 1" in message
    assert "train/loss_fit" in message and "train/loss_penalty" not in message  # only the bad term is named
    assert ("nan" if math.isnan(bad_value) else "inf") in message
    assert "before the weights were updated" in message and "last.ckpt" in message
    assert info.value.stage == "unit" and info.value.step == bad_step and info.value.terms == ["train/loss_fit"]
    # The bad batch changed nothing in memory ...
    assert torch.equal(module.lin.weight.detach(), module.weights_at_bad_step)
    assert all(bool(torch.isfinite(p).all()) for p in module.parameters())
    # ... and the checkpoint on disk is the last good one (end of epoch 1), and loads.
    last = tmp_path / "ckpt" / "last.ckpt"
    state = torch.load(last, map_location="cpu", weights_only=False)
    assert state["global_step"] == 2 * BATCHES_PER_EPOCH and state["epoch"] == 1
    restored = TinyRegression.load_from_checkpoint(last)
    assert all(bool(torch.isfinite(p).all()) for p in restored.parameters())


def test_batch_end_check_catches_modules_without_backward(tmp_path):
    module = TinyRegression(bad_step=3, manual=True)
    with pytest.raises(NonFiniteLossError, match="step 3 .*after this batch's optimiser step"):
        _trainer(tmp_path).fit(module, _loader())


def test_no_checkpoint_yet_is_said(tmp_path):
    with pytest.raises(NonFiniteLossError, match="no checkpoint was written before it"):
        _trainer(tmp_path).fit(TinyRegression(bad_step=1), _loader())


def test_ddp_ranks_stop_together():
    """Under DDP the decision is shared: a rank with a finite loss stops too when another rank's is NaN."""
    calls = []

    def reduce_boolean_decision(decision, all=True):  # noqa: A002 - Lightning's argument name
        calls.append((decision, all))
        return True  # as if another rank reported a bad loss

    trainer = SimpleNamespace(
        world_size=2, strategy=SimpleNamespace(reduce_boolean_decision=reduce_boolean_decision),
        callback_metrics={}, global_step=7, current_epoch=1, checkpoint_callbacks=[],
        fit_loop=SimpleNamespace(epoch_loop=SimpleNamespace(batch_idx=3)),
    )  # fmt: skip
    guard = NanGuard(stage="ddp")
    with pytest.raises(NonFiniteLossError, match="on another DDP rank at step 7"):
        guard.on_before_backward(trainer, None, torch.tensor(1.0))
    assert calls == [(False, False)]  # "any rank", not "all ranks"
    calls.clear()
    trainer.strategy.reduce_boolean_decision = lambda decision, all=True: calls.append(decision) or decision
    guard.on_before_backward(trainer, None, torch.tensor(1.0))  # every rank finite: no error
    assert calls == [False]
