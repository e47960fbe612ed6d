"""BatchNormRefresh: the statistics validation, the final measures and the checkpoint see are those of the
weights in place (the weight average's), computed over the training set; training itself is unchanged."""

from __future__ import annotations

import lightning as L
import pytest
import torch
from lightning.pytorch.callbacks import Callback
from torch.utils.data import DataLoader, TensorDataset

from callbacks.batch_norm_refresh import BatchNormRefresh
from callbacks.weight_average import WeightAverage
from tests.quiet_trainer import quiet_trainer


class TinyNormed(L.LightningModule):
    """x `(B, 3)` -> a linear layer, a BatchNorm over its 4 features, a linear read-out."""

    def __init__(self) -> None:
        super().__init__()
        torch.manual_seed(0)
        self.inner = torch.nn.Linear(3, 4)
        self.norm = torch.nn.BatchNorm1d(4)
        self.out = torch.nn.Linear(4, 1)

    def forward(self, x):
        return self.out(self.norm(self.inner(x))).squeeze(-1)

    def training_step(self, batch, batch_idx):
        x, y = batch
        return ((self(x) - y) ** 2).mean()

    def validation_step(self, batch, batch_idx):
        x, y = batch
        self.log("val/loss", ((self(x) - y) ** 2).mean())

    def configure_optimizers(self):
        return torch.optim.SGD(self.parameters(), lr=0.05)

    def refresh_batch_norm(self, batches) -> int:
        features = torch.cat([self.inner(x) for x, _ in batches])
        self.norm.running_mean.copy_(features.mean(0))
        self.norm.running_var.copy_(features.var(0))
        return len(features)


class Data(L.LightningDataModule):
    def __init__(self) -> None:
        super().__init__()
        g = torch.Generator().manual_seed(0)
        x = torch.randn(24, 3, generator=g) * torch.tensor([1.0, 3.0, 0.5]) + 2.0
        self.train_set = TensorDataset(x, x @ torch.tensor([1.0, -2.0, 0.5]) + 0.3)
        self.val_set = TensorDataset(x[:8], x[:8, 0])

    def train_dataloader(self):
        return DataLoader(self.train_set, batch_size=4, shuffle=True)

    def fixed_train_dataloader(self):
        return DataLoader(self.train_set, batch_size=4)

    def val_dataloader(self):
        return DataLoader(self.val_set, batch_size=4)


def _population(module) -> tuple[torch.Tensor, torch.Tensor]:
    with torch.no_grad():
        features = module.inner(Data().train_set.tensors[0])
    return features.mean(0), features.var(0)


class Checker(Callback):
    """Compares the statistics in place with the population's at every validation and at the end."""

    def __init__(self) -> None:
        self.gaps: list[float] = []

    def _gap(self, pl_module) -> float:
        mean, var = _population(pl_module)
        return max(
            (pl_module.norm.running_mean - mean).abs().max().item(),
            (pl_module.norm.running_var - var).abs().max().item(),
        )

    def on_validation_epoch_end(self, trainer, pl_module) -> None:
        self.gaps.append(self._gap(pl_module))

    def on_train_end(self, trainer, pl_module) -> None:
        self.gaps.append(self._gap(pl_module))


def _fit(tmp_path, refresh: bool):
    checker = Checker()
    callbacks = [WeightAverage(decay=0.8, start_step=2)] + ([BatchNormRefresh()] if refresh else []) + [checker]
    torch.manual_seed(1)
    trainer = quiet_trainer(
        max_epochs=3,
        callbacks=callbacks,
        num_sanity_val_steps=0,
        enable_checkpointing=False,
        default_root_dir=str(tmp_path),
    )
    module = TinyNormed()
    trainer.fit(module, datamodule=Data())
    return module, checker, trainer


def test_refreshed_statistics_belong_to_the_measured_weights_and_training_is_unchanged(tmp_path):
    module, checker, trainer = _fit(tmp_path / "a", refresh=True)
    assert len(checker.gaps) == 4  # three validations, the end
    assert max(checker.gaps) < 1e-5
    trainer.save_checkpoint(str(tmp_path / "final.ckpt"))
    saved = torch.load(tmp_path / "final.ckpt", weights_only=False)["state_dict"]
    mean, var = _population(module)  # the module now holds the average (WeightAverage.on_train_end)
    assert torch.allclose(saved["norm.running_mean"], mean, atol=1e-5) and torch.allclose(
        saved["norm.running_var"], var, atol=1e-5
    )
    plain, plain_checker, _ = _fit(tmp_path / "b", refresh=False)
    assert min(plain_checker.gaps) > 1e-3  # the running averages do not match the averaged weights
    # The refresh pass draws no training randomness: the shuffles, so the weights, are the same.
    for a, b in zip(module.parameters(), plain.parameters()):
        assert torch.equal(a, b)


def test_a_module_without_refresh_batch_norm_is_named(tmp_path):
    class Plain(TinyNormed):
        refresh_batch_norm = None

    trainer = quiet_trainer(
        max_epochs=1, callbacks=[BatchNormRefresh()], enable_checkpointing=False, default_root_dir=str(tmp_path)
    )
    with pytest.raises(ValueError, match="Plain has no refresh_batch_norm"):
        trainer.fit(Plain(), datamodule=Data())
