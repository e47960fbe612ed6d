"""What the three LightningModules share: the data splits they step on, the optimiser with its learning-rate
drop, the step methods that route each split to one `_common_step(batch, split)`, and the base of the two
stages that train one network (`SingleNetModule`)."""

from dataclasses import asdict

import lightning as L
import torch
from torchmetrics import MeanMetric

from lightning_modules.config import OptimConfig, network_config, optim_config
from lightning_modules.config_migration import migrate_config

#: The data splits a module steps on; each has its own metric objects, named `<split>_<metric>`.
SPLITS = ("train", "val", "test")


def has_native_bf16(device: torch.device) -> bool:
    """Whether `device` multiplies bf16 matrices in hardware: CUDA as torch reports it, a CPU with
    AVX512-BF16 or AMX-BF16. Elsewhere bf16 products are emulated, orders of magnitude slower than fp32
    (docs/experiments/benchmarks.md, docs/experiments/amd-no-bf16.md)."""
    if device.type == "cuda":
        return bool(torch.cuda.is_available() and torch.cuda.is_bf16_supported())
    if device.type == "cpu":
        capabilities = getattr(torch.cpu, "get_capabilities", None)
        flags = capabilities() if capabilities is not None else {}
        return bool(flags.get("avx512_bf16") or flags.get("amx_bf16"))
    return False


def resolve_precision(precision: str, device: torch.device) -> str:
    """A Trainer precision for `device`: "auto" -> "bf16-mixed" where bf16 runs in hardware
    (`has_native_bf16`), else "32-true"; any other value unchanged."""
    if precision != "auto":
        return precision
    return "bf16-mixed" if has_native_bf16(device) else "32-true"


def configure_adamw(param_groups: list[dict], optim: OptimConfig) -> dict | torch.optim.Optimizer:
    """AdamW (AMSGrad per config) over `param_groups` (dicts with `params` and optionally their own
    `weight_decay`), with the MultiStepLR-like drop lr -> lr_after at `lr_drop_epoch` (epochs or steps).
    Returns what `LightningModule.configure_optimizers` returns."""
    groups = [g for g in param_groups if len(list(g["params"])) > 0]
    opt = torch.optim.AdamW(groups, lr=optim.lr, weight_decay=optim.weight_decay, amsgrad=optim.amsgrad)
    if optim.lr_drop_epoch is None:
        return opt
    sched = torch.optim.lr_scheduler.MultiStepLR(
        opt, milestones=[int(optim.lr_drop_epoch)], gamma=optim.lr_after / optim.lr
    )
    return {"optimizer": opt, "lr_scheduler": {"scheduler": sched, "interval": optim.lr_drop_unit, "frequency": 1}}


class SplitSteps:
    """Lightning's training/validation/test steps as one `_common_step(batch, split)` per split (a mixin
    placed before `L.LightningModule` in a module's bases)."""

    def _common_step(self, batch: dict, split: str) -> torch.Tensor:
        raise NotImplementedError

    def training_step(self, batch: dict, batch_idx: int) -> torch.Tensor:
        return self._common_step(batch, "train")

    def validation_step(self, batch: dict, batch_idx: int) -> torch.Tensor:
        return self._common_step(batch, "val")

    def test_step(self, batch: dict, batch_idx: int) -> torch.Tensor:
        return self._common_step(batch, "test")


class SingleNetModule(SplitSteps, L.LightningModule):
    """A stage that trains one network of `lightning_modules.components`, `self.net`, with AdamW over all its
    weights and one MeanMetric per split: the canonicalizer and the handle encoder.

    Args: `network` (NetworkConfig sections as a plain dict; a flat one of an older checkpoint is migrated),
    `optim` (OptimConfig fields), both kept as the checkpoint's hyperparameters. A subclass names its network class (`net_class`, built by its
    `from_config(NetworkConfig)`) and the metric (`metric`: the attributes `<split>_<metric>`), and writes
    `forward` and `_common_step`.
    """

    net_class: type
    metric: str

    def __init__(self, network: dict | None = None, optim: dict | None = None) -> None:
        super().__init__()
        net_cfg, opt_cfg = network_config(migrate_config({"network": network})["network"]), optim_config(optim)
        self.save_hyperparameters({"network": asdict(net_cfg), "optim": asdict(opt_cfg)})
        self.net_cfg, self.optim_cfg = net_cfg, opt_cfg
        self.net = self.net_class.from_config(net_cfg)
        # One metric object per split (attributes, not a ModuleDict: "train" is an nn.Module method name).
        for split in SPLITS:
            setattr(self, f"{split}_{self.metric}", MeanMetric())

    def configure_optimizers(self):
        return configure_adamw([{"params": list(self.net.parameters())}], self.optim_cfg)
