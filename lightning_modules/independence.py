"""L_ind, the independence loss, as strategies picked by name (`losses.ind.strategy`).

L_ind over successive pairs (i, i+1) of a batch: decode (h_i, s_{i+1}) and (h_{i+1}, s_i) at S_u^i positions,
re-encode the two clouds with f_H (frozen, gradients pass through) and f_S, and compare with h_i and s_i
(`losses.independence_loss`). A strategy decides where its gradients go; the samples it reads (`points`,
`matched_targets`) and the style term's weight (`style_weight`) are options every strategy shares
(`lightning_modules.config.IndependenceConfig`).

A strategy is called with the StyleAutoencoderModule whose networks it uses (`handle_encoder`, `style_encoder`,
`decoder`, `latent`, `training`). B shapes, N uniform samples, P = B - 1 pairs, k handles, S style size.
"""

from __future__ import annotations

import torch

from lightning_modules.losses import independence_loss, successive_pairs


class PaperIndependence:
    """The paper's L_ind: its gradients reach the style encoder and the decoder (through the frozen handle
    encoder). The style target keeps its gradient, as the formula is written (detaching it alone let the style
    encoder run away, |s| ~ 1e3 within 200 steps, in our overfit runs)."""

    def __init__(self, cfg) -> None:
        self.points = cfg.points
        self.matched_targets = bool(cfg.matched_targets)
        self.style_weight = float(cfg.style_weight)

    def subset(self, module, uniform: torch.Tensor) -> torch.Tensor | None:
        """The indices `(m,)` of the uniform samples L_ind reads (random while training, the first m otherwise),
        or None for all N of them."""
        n, m = uniform.shape[1], self.points
        if m is None or m >= n:
            return None
        return (
            torch.randperm(n, device=uniform.device)[:m] if module.training else torch.arange(m, device=uniform.device)
        )

    def swapped_style(self, style: torch.Tensor) -> torch.Tensor:
        """The encoded style `(B, S)` as it enters the swaps and the targets."""
        return style

    def style_target(self, target: torch.Tensor) -> torch.Tensor:
        """The style target `(P, S)` as the loss compares it."""
        return target

    def reencode_style(self, module, clouds: torch.Tensor) -> torch.Tensor:
        """Decoded clouds `(P, N, 4)` -> their style `(P, S)` (no batch-norm statistics updated)."""
        return module.style_encoder(clouds, track_stats=False)[0]

    def __call__(self, module, uniform: torch.Tensor, handles: torch.Tensor, style: torch.Tensor) -> torch.Tensor:
        """uniform `(B, N, 4)`, handles `(B, k, 3)` (the frozen encoder's), style `(B, S)` -> L_ind (scalar)."""
        # At style weight 0 the style half (its decode, its re-encode, its matched target) is not computed.
        style_term = self.style_weight > 0
        style = self.swapped_style(style)
        h_i, h_j = successive_pairs(handles)
        s_i, s_j = successive_pairs(style)
        target_h, target_s = h_i, s_i
        sel = self.subset(module, uniform)
        if sel is not None:
            pts = uniform[:-1, sel]
            if self.matched_targets:
                # Targets read from the true SDF at the same m points: PointNet's count-dependent pooling
                # then affects both sides of L_ind alike.
                with torch.no_grad():
                    target_h = module.handle_encoder(pts)
                if style_term:
                    target_s = module.style_encoder(pts, track_stats=False)[0]
        else:
            pts = uniform[:-1]
        xyz = pts[..., :3]
        target_s = self.style_target(target_s) if style_term else target_s.detach()
        # One decoder call for both swaps: rows [0, P) are (h_i, s_{i+1}), rows [P, 2P) are (h_{i+1}, s_i).
        latents = [module.latent(h_i, s_j)] + ([module.latent(h_j, s_i)] if style_term else [])
        xyz_rows = torch.cat([xyz] * len(latents), dim=0)
        sdf = module.decoder(torch.cat(latents, dim=0), xyz_rows)
        clouds = torch.cat([xyz_rows, sdf.unsqueeze(-1).to(xyz.dtype)], dim=-1)
        p = h_i.shape[0]
        h_re = module.handle_encoder(clouds[:p])
        s_re = self.reencode_style(module, clouds[p:]) if style_term else target_s  # else the style term is 0
        return independence_loss(h_re, target_h.detach(), s_re, target_s, self.style_weight)


class DecoderOnlyIndependence(PaperIndependence):
    """L_ind trains the decoder only: the swapped codes and the targets enter detached and the style is re-encoded
    with the style encoder's weights held fixed, so L_ind cannot be met by making every style the same (beyond
    the paper)."""

    def swapped_style(self, style: torch.Tensor) -> torch.Tensor:
        return style.detach()

    def style_target(self, target: torch.Tensor) -> torch.Tensor:
        return target.detach()

    def reencode_style(self, module, clouds: torch.Tensor) -> torch.Tensor:
        fixed = {name: w.detach() for name, w in module.style_encoder.named_parameters()}
        return torch.func.functional_call(module.style_encoder, fixed, (clouds,), {"track_stats": False})[0]


#: L_ind's strategies by name (`losses.ind.strategy`).
IND_STRATEGIES = {"paper": PaperIndependence, "decoder_only": DecoderOnlyIndependence}
