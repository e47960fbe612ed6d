"""Stage 2: the canonicalizer (point-cloud autoencoder, Chamfer loss); the handles it leads to are
experiments/handles.py's."""

from collections.abc import Iterable

import torch

from geometry.chamfer import chamfer_euclidean, chamfer_squared
from lightning_modules.components.canonicalizer_net import CanonicalizerNet
from lightning_modules.training import SingleNetModule


class CanonicalizerModule(SingleNetModule):
    """PointNet point-cloud autoencoder trained with the (squared) Chamfer distance.

    Args: `network` (NetworkConfig sections as a plain dict; `canonicalizer` and `negative_slope` are used), `optim`
    (OptimConfig fields; the paper uses no weight decay here). Batch key: `surface (B, Ns, 3)`.
    Logs `{split}/loss` (squared Chamfer) and `{split}/chamfer` (mean Euclidean Chamfer, a MeanMetric).
    """

    net_class = CanonicalizerNet
    metric = "chamfer"

    def forward(self, points: torch.Tensor) -> torch.Tensor:
        """points `(B, N, 3)` -> decoded points `(B, P, 3)`."""
        return self.net(points)

    def _common_step(self, batch: dict, split: str) -> torch.Tensor:
        surface = batch["surface"]
        if surface.dim() != 3 or surface.shape[-1] != 3:
            raise ValueError(f"CanonicalizerModule: batch['surface'] must be (B, N, 3), got {tuple(surface.shape)}")
        pred = self(surface)
        loss = chamfer_squared(pred, surface).mean()
        bs = surface.shape[0]
        self.log(f"{split}/loss", loss, batch_size=bs, prog_bar=split == "train", sync_dist=split != "train")
        with torch.no_grad():
            metric = getattr(self, f"{split}_chamfer")
            metric.update(chamfer_euclidean(pred.detach(), surface))
        self.log(f"{split}/chamfer", metric, batch_size=bs, on_step=False, on_epoch=True)
        return loss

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
