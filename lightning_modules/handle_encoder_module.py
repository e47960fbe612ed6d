"""Stage 4: the handle encoder f_H, trained with L2 to the canonical (or user-given) handles."""

import torch

from lightning_modules.components.encoders import HandleEncoderNet
from lightning_modules.losses import handle_l2
from lightning_modules.training import SingleNetModule


class HandleEncoderModule(SingleNetModule):
    """PointNet on 4D SDF samples -> k handles.

    Args: `network` (NetworkConfig sections as a plain dict), `optim` (OptimConfig fields). Geometric
    augmentation of the training batches happens in the datamodule (`datamodules.augment`).
    Batch keys: `uniform (B, N, 4)`, `handles (B, k, 3)`. The loss is the mean squared Euclidean distance
    per handle (`{split}/loss`); `{split}/handle_l2` is the mean Euclidean distance per handle (MeanMetric).
    A batch with `pair_index (P, 2)` (a paired augmentation) adds the same loss on the pairs' differences
    (`{split}/loss_pair`).
    The weights live in `self.net` (the stage-5 module loads the `net.*` entries of this checkpoint).
    """

    net_class = HandleEncoderNet
    metric = "handle_l2"

    def forward(self, uniform: torch.Tensor) -> torch.Tensor:
        """uniform `(B, N, 4)` -> handles `(B, k, 3)`."""
        return self.net(uniform)

    def _common_step(self, batch: dict, split: str) -> torch.Tensor:
        if "handles" not in batch:
            raise ValueError("HandleEncoderModule: the batch has no 'handles' (give the datamodule a handles_path)")
        uniform, target = batch["uniform"], batch["handles"]
        if target.shape[1:] != (self.net_cfg.n_handles, 3):
            raise ValueError(
                f"HandleEncoderModule: batch['handles'] must be (B, {self.net_cfg.n_handles}, 3), got {tuple(target.shape)}"
            )
        pred = self.net(uniform)
        loss, dist = handle_l2(pred, target)
        if "pair_index" in batch:  # the perturbation read as the difference of the pair's readings
            a, b = batch["pair_index"][:, 0], batch["pair_index"][:, 1]
            loss_pair, _ = handle_l2(pred[a] - pred[b], target[a] - target[b])
            self.log(f"{split}/loss_pair", loss_pair, batch_size=len(a), sync_dist=split != "train")
            loss = loss + loss_pair
        bs = uniform.shape[0]
        self.log(f"{split}/loss", loss, batch_size=bs, prog_bar=split == "train", sync_dist=split != "train")
        metric = getattr(self, f"{split}_handle_l2")
        metric.update(dist.detach(), weight=bs)
        self.log(f"{split}/handle_l2", metric, batch_size=bs, on_step=False, on_epoch=True)
        return loss
