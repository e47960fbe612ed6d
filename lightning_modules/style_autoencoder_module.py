"""Stage 5: style/residual encoders and the SDF decoder, with the frozen handle encoder (Section 3)."""

from collections.abc import Iterable
from dataclasses import asdict
from pathlib import Path

import lightning as L
import torch
from torch import nn
from torchmetrics import MeanMetric

from lightning_modules.components.decoder import DecoderCache, SDFDecoder
from lightning_modules.components.encoders import HandleEncoderNet, StyleResidualEncoderNet
from lightning_modules.components.handle_prior import HandlePrior
from lightning_modules.config import loss_config, network_config, optim_config
from lightning_modules.config_migration import migrate_config
from lightning_modules.independence import IND_STRATEGIES
from lightning_modules.losses import (
    distance_loss,
    handle_weights_from_raw,
    input_distance,
    output_distance,
    raw_from_handle_weight,
    reconstruction_loss,
    style_spread,
    successive_pairs,
    vector_penalty,
    weighted_l1,
)
from lightning_modules.training import SPLITS, SplitSteps, configure_adamw


def load_handle_encoder_weights(path: str | Path, net: HandleEncoderNet) -> None:
    """Copy the `net.*` weights of a HandleEncoderModule checkpoint into `net`.

    Raises FileNotFoundError for a missing file and ValueError when the checkpoint does not hold a
    handle encoder of the same architecture (e.g. another n_handles).
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"handle encoder checkpoint not found: {path}")
    # Our own Lightning checkpoint (trusted); it holds hyper-parameter dicts, not only tensors.
    ckpt = torch.load(path, map_location="cpu", weights_only=False)
    state = ckpt.get("state_dict", ckpt) if isinstance(ckpt, dict) else None
    if not isinstance(state, dict):
        raise ValueError(f"{path}: not a checkpoint with a state_dict")
    sub = {k[len("net.") :]: v for k, v in state.items() if k.startswith("net.")}
    if not sub:
        raise ValueError(f"{path}: no 'net.*' weights; is it a HandleEncoderModule checkpoint?")
    try:
        net.load_state_dict(sub, strict=True)
    except RuntimeError as exc:
        raise ValueError(f"{path}: handle encoder weights do not fit this network config: {exc}") from exc


class StyleAutoencoderModule(SplitSteps, L.LightningModule):
    """The main network: frozen f_H, trained f_S / f_R (one shared embedding) and decoder g, learned
    positive per-handle weights w_k of D_output.

    Args:
        network: NetworkConfig sections (plain dict; a flat one of an older checkpoint is migrated).
        losses: LossConfig fields (lambdas, ablation switches, clamp, L_ind's strategy; likewise migrated).
        optim: OptimConfig fields (AdamW + AMSGrad, weight decay 0.005, lr 1e-3 -> 2e-4 at lr_drop_epoch).
        handle_encoder_checkpoint: a HandleEncoderModule checkpoint whose weights become the frozen f_H.
            Not saved as a hyper-parameter: the weights are part of this module's state_dict, so
            `load_from_checkpoint(path)` needs no other file.
        handle_encoder_source: informational (the path used at construction), kept in the hparams.

    The handle encoder is frozen: requires_grad False, always in eval mode, not in the optimiser, but
    L_ind's gradients pass THROUGH it into the decoder and style encoder.
    Batch keys: `uniform (B, Nu, 4)` (the same positions for every item), `near (B, Ng, 4)` (optional).
    Logs `{split}/loss`, `{split}/loss_rec`, `loss_d`, `loss_ind`, `loss_spen`, `loss_rpen` (the unweighted
    terms that are active), `{split}/sdf_mae` (MeanMetric: plain mean |error| on near, else uniform).
    """

    def __init__(
        self,
        network: dict | None = None,
        losses: dict | None = None,
        optim: dict | None = None,
        handle_encoder_checkpoint: str | None = None,
        handle_encoder_source: str | None = None,
    ) -> None:
        super().__init__()
        saved = migrate_config({"network": network, "losses": losses})
        net_cfg, loss_cfg, opt_cfg = network_config(saved["network"]), loss_config(saved["losses"]), optim_config(optim)
        source = str(handle_encoder_checkpoint) if handle_encoder_checkpoint is not None else handle_encoder_source
        self.save_hyperparameters(
            {
                "network": asdict(net_cfg),
                "losses": asdict(loss_cfg),
                "optim": asdict(opt_cfg),
                "handle_encoder_source": source,
            }
        )
        self.net_cfg, self.loss_cfg, self.optim_cfg = net_cfg, loss_cfg, opt_cfg
        self.n_handles = net_cfg.n_handles

        self.handle_encoder = HandleEncoderNet.from_config(net_cfg)
        if handle_encoder_checkpoint is not None:
            load_handle_encoder_weights(handle_encoder_checkpoint, self.handle_encoder)
        self.handle_encoder.requires_grad_(False)
        self.handle_encoder.eval()

        residual_dim = net_cfg.style_encoder.residual_dim if loss_cfg.use_residual else 0
        self.style_encoder = StyleResidualEncoderNet.from_config(net_cfg, residual_dim=residual_dim)
        self.decoder = SDFDecoder.from_config(net_cfg)
        self.handle_prior = (
            HandlePrior(net_cfg.n_handles, net_cfg.prior.widths, net_cfg.negative_slope)
            if net_cfg.prior is not None
            else None
        )
        self.independence = IND_STRATEGIES[loss_cfg.ind.strategy](loss_cfg.ind)
        self.handle_weight_raw = nn.Parameter(
            torch.full((net_cfg.n_handles,), raw_from_handle_weight(loss_cfg.handle_weight_init)),
            requires_grad=loss_cfg.use_d,
        )  # only L_d uses them; an unused trainable parameter breaks DDP
        for split in SPLITS:
            setattr(self, f"{split}_sdf_mae", MeanMetric())

    # ------------------------------------------------------------------ frozen handle encoder
    def train(self, mode: bool = True) -> "StyleAutoencoderModule":
        """Switch train/eval mode; the frozen handle encoder always stays in eval mode."""
        super().train(mode)
        self.handle_encoder.eval()
        return self

    # ------------------------------------------------------------------ inference API
    def handle_references(self) -> list[torch.Tensor]:
        """The buffers `(k, 3)` to be set to the collection's mean canonical handles before training: the
        reference frame of every decoder input that has one (the warp's) and the handle prior's."""
        out = [m.reference_handles for m in self.decoder.inputs.values() if hasattr(m, "reference_handles")]
        return out + ([self.handle_prior.reference] if self.handle_prior is not None else [])

    @property
    def handle_weights(self) -> torch.Tensor:
        """The learned positive D_output weights w_k `(k,)`."""
        return handle_weights_from_raw(self.handle_weight_raw)

    def encode(self, uniform: torch.Tensor) -> dict[str, torch.Tensor]:
        """uniform `(B, N, 4)` -> dict(handles `(B, k, 3)`, style `(B, S)`, residual `(B, R)`): the trained encoders."""
        if uniform.dim() != 3 or uniform.shape[-1] != 4:
            raise ValueError(f"StyleAutoencoderModule.encode: expected uniform (B, N, 4), got {tuple(uniform.shape)}")
        handles = self.handle_encoder(uniform)
        style, residual = self.style_encoder(uniform)
        return {"handles": handles, "style": style, "residual": residual}

    def refresh_batch_norm(self, batches: Iterable[dict]) -> int:
        """Recompute the style encoder's pool-norm statistics for the current weights from the `uniform`
        `(B, N, 4)` entries of `batches` (one pass over the training set: `callbacks.BatchNormRefresh`);
        returns the number of shapes seen (0 when the style pool has no norm)."""
        device = self.handle_weight_raw.device
        return self.style_encoder.recompute_pool_statistics(batch["uniform"].to(device) for batch in batches)

    def fit_latent(
        self,
        samples: torch.Tensor,
        handles: torch.Tensor,
        style: torch.Tensor,
        steps: int,
        lr: float,
        fit_style: bool = True,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Fit a latent to SDF samples through the decoder (DeepSDF's inference, beyond the paper's encoder):
        Adam moves handles `(B, k, 3)` and, with fit_style, style `(B, S)` for `steps` steps (learning
        rate `lr`, decaying linearly to 0) to minimise the weighted L1 of L_rec between the decoded latent
        and samples `(B, N, 4)`. Returns the fitted (handles, style), float32, detached.

        Gradients go to the latent only (no parameter's `.grad` changes), so callbacks may call it while
        training."""
        xyz, target = samples[..., :3].detach().float(), samples[..., 3].detach().float()
        h = handles.detach().float().clone().requires_grad_()
        s = style.detach().float().clone().requires_grad_(fit_style)
        codes = [h, s] if fit_style else [h]
        with torch.enable_grad():
            opt = torch.optim.Adam(codes, lr=lr)
            for i in range(int(steps)):
                opt.param_groups[0]["lr"] = lr * (1.0 - i / steps)
                loss = weighted_l1(self.decode(h, s, xyz), target).sum()
                grads = torch.autograd.grad(loss, codes)
                for code, grad in zip(codes, grads):
                    code.grad = grad
                opt.step()
        return h.detach(), s.detach()

    def latent(self, handles: torch.Tensor, style: torch.Tensor) -> torch.Tensor:
        """handles `(B, k, 3)`, style `(B, S)` -> decoder latent `(B, 3k + S)` (handles flattened first, through the handle prior when there is one)."""
        if handles.dim() != 3 or handles.shape[1:] != (self.n_handles, 3):
            raise ValueError(
                f"StyleAutoencoderModule: expected handles (B, {self.n_handles}, 3), got {tuple(handles.shape)}"
            )
        if self.handle_prior is not None:  # the decoder draws the nearest plausible shape of the handle set
            handles = self.handle_prior(handles)
        return torch.cat([handles.flatten(1), style.to(handles.dtype)], dim=-1)

    def decoder_cache(self, handles: torch.Tensor, style: torch.Tensor) -> DecoderCache:
        """Precompute the latent part of the decoder once per shape. handles `(B, k, 3)`, style `(B, S)`."""
        return self.decoder.latent_cache(self.latent(handles, style))

    def decode_cached(self, cache: DecoderCache, xyz: torch.Tensor) -> torch.Tensor:
        """cache from `decoder_cache` (B shapes), xyz `(B, N, 3)` -> sdf `(B, N)`."""
        return self.decoder.forward_cached(cache, xyz)

    def decode(self, handles: torch.Tensor, style: torch.Tensor, xyz: torch.Tensor) -> torch.Tensor:
        """handles `(B, k, 3)`, style `(B, S)`, xyz `(B, N, 3)` -> sdf `(B, N)`."""
        return self.decoder(self.latent(handles, style), xyz)

    def forward(self, uniform: torch.Tensor, xyz: torch.Tensor) -> torch.Tensor:
        """Autoencode: uniform `(B, Nu, 4)`, query xyz `(B, N, 3)` -> sdf `(B, N)`."""
        code = self.encode(uniform)
        return self.decode(code["handles"], code["style"], xyz)

    # ------------------------------------------------------------------ losses
    def _independence(self, uniform: torch.Tensor, handles: torch.Tensor, style: torch.Tensor) -> torch.Tensor:
        """L_ind over successive pairs by the strategy `losses.ind.strategy` names (lightning_modules/independence.py):
        uniform `(B, N, 4)`, handles `(B, k, 3)`, style `(B, S)` -> scalar."""
        return self.independence(self, uniform, handles, style)

    def pairwise_weight(self) -> float:
        """The warm-up factor of lambda_ind and lambda_d at this training step (1 outside training)."""
        cfg = self.loss_cfg
        if not self.training or self._trainer is None or (cfg.warmup_steps == 0 and cfg.ramp_steps == 0):
            return 1.0
        after = self.trainer.global_step - cfg.warmup_steps
        if after < 0:
            return 0.0
        return 1.0 if cfg.ramp_steps == 0 else min(1.0, (after + 1) / cfg.ramp_steps)

    def compute_losses(self, batch: dict) -> tuple[torch.Tensor, dict[str, torch.Tensor], torch.Tensor]:
        """All active loss terms of one batch (L_ind and L_d scaled by `pairwise_weight`, skipped at 0).

        Returns (total loss, {term name: unweighted scalar}, plain |error| `(B, N)` for the sdf metric).
        """
        cfg = self.loss_cfg
        uniform = batch["uniform"]
        near = batch.get("near")
        if uniform.dim() != 3 or uniform.shape[-1] != 4:
            raise ValueError(f"StyleAutoencoderModule: batch['uniform'] must be (B, N, 4), got {tuple(uniform.shape)}")
        b, nu = uniform.shape[:2]
        with torch.no_grad():  # frozen; the main encoding needs no gradient through f_H
            handles = self.handle_encoder(uniform)
        style, residual = self.style_encoder(uniform)
        xyz = uniform[..., :3] if near is None else torch.cat([uniform[..., :3], near[..., :3]], dim=1)
        pred = self.decode(handles, style, xyz)
        pred_u, pred_n = pred[:, :nu], (pred[:, nu:] if near is not None else None)
        d_u = uniform[..., 3]
        d_n = near[..., 3] if near is not None else None

        terms: dict[str, torch.Tensor] = {"rec": reconstruction_loss(pred_u, d_u, pred_n, d_n, cfg.clamp)}
        total = cfg.lambda_rec * terms["rec"]
        ramp = self.pairwise_weight()
        if cfg.use_d and b >= 2 and ramp > 0:
            if not torch.equal(uniform[:1, :, :3].expand(b, -1, -1), uniform[..., :3]):
                raise ValueError(
                    "StyleAutoencoderModule: D_input needs batch['uniform'] at the SAME positions for "
                    "every item of the batch (a shared subset of the collection's uniform positions)"
                )
            d_in = input_distance(*successive_pairs(d_u))
            res = successive_pairs(residual) if cfg.use_residual and residual.shape[-1] > 0 else (None, None)
            d_out = output_distance(*successive_pairs(style), *successive_pairs(handles), self.handle_weights, *res)
            terms["d"] = distance_loss(d_in, d_out, relative=cfg.d_relative)
            terms["d_input_mean"] = d_in.mean().detach()
            terms["d_output_mean"] = d_out.mean().detach()
            total = total + ramp * cfg.lambda_d * terms["d"]
        elif cfg.use_d:
            # A batch of one has no pair; keep w_k in the graph so DDP sees every parameter used.
            total = total + 0.0 * self.handle_weight_raw.sum()
        if cfg.use_ind and b >= 2 and ramp > 0:
            terms["ind"] = self._independence(uniform, handles, style)
            total = total + ramp * cfg.lambda_ind * terms["ind"]
        if self.handle_prior is not None:
            terms["prior"] = self.handle_prior.denoising_loss(handles, cfg.prior_noise)
            total = total + cfg.lambda_prior * terms["prior"]
        terms["spen"] = vector_penalty(style)
        terms["style_spread"] = style_spread(style) if b >= 2 else style.new_zeros(())
        if cfg.use_spen:
            total = total + cfg.lambda_spen * terms["spen"]
        if cfg.use_residual and residual.shape[-1] > 0:
            terms["rpen"] = vector_penalty(residual)
            total = total + cfg.lambda_rpen * terms["rpen"]
        abs_err = ((pred_n if near is not None else pred_u).float() - (d_n if near is not None else d_u).float()).abs()
        return total, terms, abs_err.detach()

    def _common_step(self, batch: dict, split: str) -> torch.Tensor:
        total, terms, abs_err = self.compute_losses(batch)
        bs = batch["uniform"].shape[0]
        sync = split != "train"
        self.log(f"{split}/loss", total, batch_size=bs, prog_bar=split == "train", sync_dist=sync)
        for name, value in terms.items():
            key = f"{split}/loss_{name}" if name in ("rec", "d", "ind", "spen", "rpen", "prior") else f"{split}/{name}"
            self.log(key, value, batch_size=bs, sync_dist=sync)
        metric = getattr(self, f"{split}_sdf_mae")
        metric.update(abs_err.mean(dim=1))
        self.log(f"{split}/sdf_mae", metric, batch_size=bs, on_step=False, on_epoch=True)
        if split == "train" and self._trainer is not None and self.trainer.optimizers:
            self.log("train/lr", self.trainer.optimizers[0].param_groups[0]["lr"], batch_size=bs)
        return total

    def configure_optimizers(self):
        # The frozen handle encoder is left out; the positive handle weights are not decayed toward
        # softplus(0) = 0.69, they have their own meaning (each handle's influence on the SDF).
        prior = list(self.handle_prior.parameters()) if self.handle_prior is not None else []
        groups = [
            {"params": list(self.style_encoder.parameters()) + list(self.decoder.parameters()) + prior},
        ]
        if self.handle_weight_raw.requires_grad:
            groups.append({"params": [self.handle_weight_raw], "weight_decay": 0.0})
        return configure_adamw(groups, self.optim_cfg)
