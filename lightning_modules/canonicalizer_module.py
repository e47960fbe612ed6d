"""Stage 2: the canonicalizer (point-cloud autoencoder, Chamfer loss) and the canonical handles."""

from dataclasses import asdict
from typing import Iterable

import lightning as L
import numpy as np
import torch
from torchmetrics import MeanMetric

from lightning_modules.components.canonicalizer_net import CanonicalizerNet
from lightning_modules.config import OptimConfig, network_config, optim_config
from lightning_modules.losses import chamfer_euclidean, chamfer_squared

SPLITS = ("train", "val", "test")


def configure_adamw(param_groups: list[dict], optim: OptimConfig) -> dict | torch.optim.Optimizer:
    """AdamW (AMSGrad per config) over `param_groups` (dicts with `params` and optionally their own
    `weight_decay`), with the MultiStepLR-like drop lr -> lr_after at `lr_drop_epoch` (epochs or steps).
    Returns what `LightningModule.configure_optimizers` returns."""
    groups = [g for g in param_groups if len(list(g["params"])) > 0]
    opt = torch.optim.AdamW(groups, lr=optim.lr, weight_decay=optim.weight_decay, amsgrad=optim.amsgrad)
    if optim.lr_drop_epoch is None:
        return opt
    sched = torch.optim.lr_scheduler.MultiStepLR(opt, milestones=[int(optim.lr_drop_epoch)], gamma=optim.lr_after / optim.lr)
    return {"optimizer": opt, "lr_scheduler": {"scheduler": sched, "interval": optim.lr_drop_unit, "frequency": 1}}


def canonical_handles(decoded: np.ndarray | torch.Tensor, k: int, start_index: int = 0,
                      mirror_tolerance: float | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Canonical handles from the canonicalizer's decoded clouds (paper Section 3.4).

    decoded `(n, P, 3)`: every shape's decoded points (point j is the same output neuron triplet for
    all shapes). The mean shape is the mean of each output point over the shapes; farthest point
    sampling of k of its points gives indices that every shape's handles share. With
    ``mirror_tolerance`` and a mean shape symmetric about x = 0 to within it, the sampling takes mirror
    pairs together (`geometry.sampling.symmetric_farthest_point_sampling`): a wing tip's handle then has
    its mirror handle, which is what lets an edit propagate to the other side (the sampling then starts at
    the point farthest from the mean shape's centroid instead of `start_index`).
    Returns (indices `(k,)` int64, handles `(n, k, 3)` float32, mean_shape `(P, 3)` float32).
    """
    from geometry.sampling import farthest_point_sampling, mirror_partners, symmetric_farthest_point_sampling

    arr = decoded.detach().cpu().numpy() if isinstance(decoded, torch.Tensor) else np.asarray(decoded)
    if arr.ndim != 3 or arr.shape[-1] != 3 or arr.shape[0] == 0:
        raise ValueError(f"canonical_handles: expected decoded clouds (n, P, 3) with n > 0, got {arr.shape}")
    if not 0 < k <= arr.shape[1]:
        raise ValueError(f"canonical_handles: k={k} must lie in [1, P={arr.shape[1]}]")
    arr = arr.astype(np.float32)
    mean_shape = arr.mean(axis=0)
    partners = mirror_partners(mean_shape, mirror_tolerance) if mirror_tolerance else None
    if partners is not None:  # start at the extremity farthest from the centre, a pair's worth of reach
        start = int(np.argmax(np.linalg.norm(mean_shape - mean_shape.mean(axis=0), axis=1)))
        indices = symmetric_farthest_point_sampling(mean_shape, k, partners, start_index=start)
    else:
        indices = np.asarray(farthest_point_sampling(mean_shape, k, start_index=start_index), dtype=np.int64)
    return indices, arr[:, indices].astype(np.float32), mean_shape.astype(np.float32)


class CanonicalizerModule(L.LightningModule):
    """PointNet point-cloud autoencoder trained with the (squared) Chamfer distance.

    Args: `network` (NetworkConfig fields as a plain dict; the `canonicalizer_*` ones are used), `optim`
    (OptimConfig fields; the paper uses no weight decay here). Batch key: `surface (B, Ns, 3)`.
    Logs `{split}/loss` (squared Chamfer) and `{split}/chamfer` (mean Euclidean Chamfer, a MeanMetric).
    """

    def __init__(self, network: dict | None = None, optim: dict | None = None) -> None:
        super().__init__()
        net_cfg, opt_cfg = network_config(network), optim_config(optim)
        self.save_hyperparameters({"network": asdict(net_cfg), "optim": asdict(opt_cfg)})
        self.net_cfg, self.optim_cfg = net_cfg, opt_cfg
        self.net = CanonicalizerNet.from_config(net_cfg)
        # One metric object per split (attributes, not a ModuleDict: "train" is an nn.Module method name).
        for split in SPLITS:
            setattr(self, f"{split}_chamfer", MeanMetric())

    def forward(self, points: torch.Tensor) -> torch.Tensor:
        """points `(B, N, 3)` -> decoded points `(B, P, 3)`."""
        return self.net(points)

    def _common_step(self, batch: dict, stage: str) -> torch.Tensor:
        surface = batch["surface"]
        if surface.dim() != 3 or surface.shape[-1] != 3:
            raise ValueError(f"CanonicalizerModule: batch['surface'] must be (B, N, 3), got {tuple(surface.shape)}")
        pred = self(surface)
        loss = chamfer_squared(pred, surface).mean()
        bs = surface.shape[0]
        self.log(f"{stage}/loss", loss, batch_size=bs, prog_bar=stage == "train", sync_dist=stage != "train")
        with torch.no_grad():
            metric = getattr(self, f"{stage}_chamfer")
            metric.update(chamfer_euclidean(pred.detach(), surface))
        self.log(f"{stage}/chamfer", metric, batch_size=bs, on_step=False, on_epoch=True)
        return loss

    def training_step(self, batch: dict, batch_idx: int) -> torch.Tensor:
        return self._common_step(batch, "train")

    def validation_step(self, batch: dict, batch_idx: int) -> torch.Tensor:
        return self._common_step(batch, "val")

    def test_step(self, batch: dict, batch_idx: int) -> torch.Tensor:
        return self._common_step(batch, "test")

    def configure_optimizers(self):
        return configure_adamw([{"params": list(self.net.parameters())}], self.optim_cfg)

    @torch.no_grad()
    def decode_all(self, dataloader: Iterable[dict], return_index: bool = False):
        """Decode every batch of `dataloader` (eval mode, the module's device).

        Returns decoded `(n, P, 3)` float32 tensor on the CPU, ordered by `batch["index"]` ascending when
        the batches carry it (so it aligns with the collection's shape_ids for a loader over all shapes),
        else in loader order; with `return_index=True` also the `(n,)` indices in that order.
        """
        was_training = self.training
        self.eval()
        outs, idxs = [], []
        try:
            for batch in dataloader:
                surface = batch["surface"].to(self.device, dtype=torch.float32)
                outs.append(self(surface).float().cpu())
                if "index" in batch:
                    idxs.append(torch.as_tensor(batch["index"]).long().cpu())
        finally:
            self.train(was_training)
        if not outs:
            raise ValueError("CanonicalizerModule.decode_all: the dataloader yielded no batches")
        decoded = torch.cat(outs)
        index = torch.cat(idxs) if len(idxs) == len(outs) else torch.arange(decoded.shape[0])
        order = torch.argsort(index)
        decoded, index = decoded[order], index[order]
        return (decoded, index) if return_index else decoded
