"""DeepSDF-style decoder g(handles, style, xyz) -> signed distance."""

import math
from collections.abc import Mapping
from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import nn
from torch.autograd.function import once_differentiable

from lightning_modules.components.autocast import autocast_inputs
from lightning_modules.components.products import row_reduction
from lightning_modules.components.registry import DECODER_INPUTS


@dataclass
class DecoderCache:
    """The latent's contribution to the first layer and to every skip layer, computed once per shape.

    first: `(B, width)` = W0[:, latent] @ latent + b0; skips: {layer index: `(B, width)`} likewise;
    handles: `(B, k, 3)` for a decoder with an input that reads them (the warp), else None.
    """

    first: torch.Tensor
    skips: dict[int, torch.Tensor]
    handles: torch.Tensor | None = None


class _FusedMLP(torch.autograd.Function):
    """The decoder MLP's forward and backward in few passes over its `(M, width)` activations, M = B x N.

    Forward: the point features' columns of layer 0 and of every skip layer are ONE `(M, D) @ (D, width (1 +
    skips))` product `T`, the per-shape cache rows added in place; every hidden layer is one `addmm` (a skip
    layer's onto its block of `T`), activations in place. Only the post-activations are kept: LeakyReLU with a
    positive slope keeps the sign, so each one also tells its own derivative.
    Backward: the output layer's rank-one product as a broadcast multiply; each activation's derivative
    written where its gradient goes (in place, or into its block of `dT`); `dT` gives the point features',
    the shared weights' and the cache rows' gradients in one product and one sum each.

    Takes its inputs in one dtype (`autocast_inputs` casts them as autocast would cast `F.linear`'s).
    Inputs: xyz features `(B, N, D)`, rows `(B, width (1 + skips))`, xyz_weight `(D, width (1 + skips))`,
    output weight `(1, width)` and bias `(1,)`, the negative slope, the skip layers, then per hidden layer
    1..depth-1 its `(width, width)` weight and its bias (None at a skip layer: its bias is in `rows`).
    """

    @staticmethod
    def forward(ctx, feats, rows, xyz_weight, out_weight, out_bias, slope, skips, *hidden):
        b, n, d = feats.shape
        width = out_weight.shape[1]
        x = feats.reshape(b * n, d)
        terms = torch.mm(x, xyz_weight)
        terms.view(b, n, -1).add_(rows.unsqueeze(1))
        h = F.leaky_relu_(terms[:, :width], slope)
        kept, block = [h], 1
        for i in range(1, len(hidden) // 2 + 1):
            weight, bias = hidden[2 * i - 2], hidden[2 * i - 1]
            if i in skips:
                h = torch.addmm(terms[:, block * width : (block + 1) * width], h, weight.t())
                block += 1
            else:
                h = torch.addmm(bias, h, weight.t())
            kept.append(F.leaky_relu_(h, slope))
        out = torch.addmm(out_bias, h, out_weight.t())
        ctx.save_for_backward(x, xyz_weight, out_weight, *kept, *hidden[0::2])
        ctx.meta = (b, n, slope, tuple(skips), [bias is not None for bias in hidden[1::2]])
        return out.view(b, n)

    @staticmethod
    @once_differentiable
    def backward(ctx, grad):
        b, n, slope, skips, has_bias = ctx.meta
        x, xyz_weight, out_weight, *rest = ctx.saved_tensors
        depth = len(has_bias) + 1
        kept, weights = rest[:depth], rest[depth:]
        width = out_weight.shape[1]
        g_out = grad.reshape(b * n, 1).to(kept[-1].dtype)
        d_out_weight = torch.mm(g_out.t(), kept[-1])
        d_out_bias = g_out.sum(0)
        d_terms = torch.empty(b * n, xyz_weight.shape[1], dtype=kept[0].dtype, device=x.device)
        blocks = {0: 0, **{s: j + 1 for j, s in enumerate(skips)}}
        g = g_out * out_weight
        d_hidden: list = [None] * (2 * (depth - 1))
        for i in range(depth - 1, -1, -1):
            # d/dpre leaky_relu from its output (the slope is positive): into dT's block or over g itself.
            target = d_terms[:, blocks[i] * width : (blocks[i] + 1) * width] if i in blocks else g
            g_pre = torch.ops.aten.leaky_relu_backward.grad_input(g, kept[i], slope, True, grad_input=target)
            if i == 0:
                break
            d_hidden[2 * i - 2] = row_reduction(g_pre, kept[i - 1])
            if has_bias[i - 1]:
                d_hidden[2 * i - 1] = g_pre.sum(0)
            g = torch.mm(g_pre, weights[i - 1])
        d_feats = torch.mm(d_terms, xyz_weight.t()).view(b, n, -1) if ctx.needs_input_grad[0] else None
        d_xyz_weight = row_reduction(x, d_terms) if ctx.needs_input_grad[2] else None
        d_rows = d_terms.view(b, n, -1).sum(1) if ctx.needs_input_grad[1] else None
        return (d_feats, d_rows, d_xyz_weight, d_out_weight, d_out_bias, None, None, *d_hidden)


#: SDFDecoder initialisations (`network.decoder.init`).
DECODER_INITS = ("default", "geometric")

#: State-dict names of the handle warp before it was a decoder input of its own -> its names now (checkpoints
#: written before still load).
LEGACY_STATE_KEYS = {"reference_handles": "inputs.warp.reference_handles", "log_warp_sigma": "inputs.warp.log_sigma"}


class SDFDecoder(nn.Module):
    """MLP on (latent ++ what it reads of the query point): `depth` hidden layers of `width`, the full input
    concatenated again to the input of every layer in `skip_layers` (0-based; the paper's "5th layer" = 4),
    LeakyReLU after every hidden layer, a linear output layer `width -> 1` with no activation.

    Each layer that sees the input keeps ONE `nn.Linear` (columns ordered [hidden | latent | xyz] at skip
    layers, [latent | xyz] at layer 0) but is evaluated split: the latent columns once per shape
    (`latent_cache`), the xyz (and hidden) columns per point. `forward` uses the same path, so
    `forward(latent, xyz) == forward_cached(latent_cache(latent), xyz)` exactly, and a shape's latent is
    never repeated over its N points.

    ``inputs`` (beyond the paper; none: the point itself, the paper) are the decoder inputs picked by name from
    `components.registry.DECODER_INPUTS`, applied to every query point in order before the MLP reads it (e.g. the
    handle warp `QueryWarp`, then `FourierFeatures`). An input with ``needs_handles`` reads the handles, the
    latent's first 3k entries; one with ``handle_input=False`` (the warp's option) has the handles' entries of
    the latent zeroed where the MLP reads them, so that they act only through it.

    Shapes: latent `(B, L)`, xyz `(B, N, 3)` -> sdf `(B, N)`.
    """

    #: Points per GEMM chain on the inference path. Bounded so every `(chunk, width)` activation stays
    #: small enough for the allocator to reuse heap memory: larger arrays are fresh mmaps whose page
    #: faults, not the GEMMs, then dominate (bench/bench_decoder.py).
    inference_chunk_points: int = 4096
    #: Autograd path: `_forward_fused` (True, the MLP's backward written out, fewer passes over the activations
    #: and less memory kept for the backward pass) or the reference `_forward_plain` (bench/bench_training.py
    #: measures both; a test checks they agree in values and gradients).
    fused_training: bool = True

    def __init__(
        self,
        latent_dim: int,
        width: int,
        depth: int,
        skip_layers: list[int] | tuple[int, ...] = (4,),
        negative_slope: float = 0.01,
        inputs: Mapping[str, nn.Module] | None = None,
        init: str = "default",
    ) -> None:
        super().__init__()
        self.inputs = nn.ModuleDict(dict(inputs or {}))
        self.xyz_dim = 3
        for module in self.inputs.values():
            self.xyz_dim = module.out_dim(self.xyz_dim)
        counts = {int(m.n_handles) for m in self.inputs.values() if m.needs_handles}
        if len(counts) > 1 or 3 * max(counts, default=0) > latent_dim:
            raise ValueError(
                f"SDFDecoder: the inputs that read handles must agree on k, with 3k <= latent_dim; got k in "
                f"{sorted(counts)}, latent_dim {latent_dim}"
            )
        self.n_handles = max(counts, default=0)
        self.handle_input = all(getattr(m, "handle_input", True) for m in self.inputs.values())
        if latent_dim < 0 or width <= 0 or depth <= 0:
            raise ValueError(
                f"SDFDecoder: need latent_dim >= 0, width > 0, depth > 0, got {latent_dim}, {width}, {depth}"
            )
        skips = sorted({int(s) for s in skip_layers})
        for s in skips:
            if not 1 <= s < depth:
                raise ValueError(f"SDFDecoder: skip layer {s} must lie in [1, depth={depth})")
        self.latent_dim, self.width, self.depth, self.skip_layers = int(latent_dim), int(width), int(depth), skips
        in_dim = self.latent_dim + self.xyz_dim
        self.layers = nn.ModuleList()
        for i in range(depth):
            n_in = in_dim if i == 0 else (width + in_dim if i in skips else width)
            self.layers.append(nn.Linear(n_in, width))
        self.output = nn.Linear(width, 1)
        self.negative_slope = float(negative_slope)
        if init not in DECODER_INITS:
            raise ValueError(f"SDFDecoder: init must be one of {DECODER_INITS}, got {init!r}")
        if init == "geometric":
            self.geometric_init()

    @classmethod
    def from_config(cls, cfg) -> "SDFDecoder":
        """Build from a NetworkConfig: latent = 3 * n_handles + style_dim, the inputs `network.decoder.inputs`
        names, in the registry's order."""
        dec = cfg.decoder
        inputs = {
            name: build.from_config(getattr(dec.inputs, name), cfg)
            for name, build in DECODER_INPUTS.items()
            if getattr(dec.inputs, name) is not None
        }
        latent_dim = 3 * cfg.n_handles + cfg.style_encoder.style_dim
        return cls(latent_dim, dec.width, dec.depth, dec.skip_layers, cfg.negative_slope, inputs, dec.init)

    @property
    def handles_through_inputs_only(self) -> bool:
        """Whether the handles reach the decoder only through its inputs (the warp without handle input)."""
        return bool(self.n_handles) and not self.handle_input

    def _load_from_state_dict(self, state_dict, prefix, *args, **kwargs) -> None:
        for old, new in LEGACY_STATE_KEYS.items():  # checkpoints from before the decoder inputs
            if prefix + old in state_dict:
                state_dict[prefix + new] = state_dict.pop(prefix + old)
        super()._load_from_state_dict(state_dict, prefix, *args, **kwargs)

    @torch.no_grad()
    def geometric_init(self, radius: float = 0.5) -> None:
        """SAL's geometric initialisation (Atzmon & Lipman 2020): the MLP on the raw point alone is the SDF of
        a sphere of `radius`, |x'| - radius, up to the random features' spread, with hidden weights
        N(0, 2 / width) so activations keep their scale through the layers (PyTorch's default shrinks them
        layer by layer, so the untrained decoder returns a near-constant SDF that its latent hardly moves:
        docs/experiments/decoder-init.md). Every column the point's raw coordinates do not feed (the
        latent, the Fourier features, the input again at skip layers) starts at zero,
        as in IGR, and grows from its first gradient."""
        std = math.sqrt(2.0 / self.width)
        xyz_first = self.latent_dim  # layer 0's columns: [latent | x, y, z | Fourier]
        for i, layer in enumerate(self.layers):
            layer.bias.zero_()
            if i == 0:
                layer.weight.zero_()
                layer.weight[:, xyz_first : xyz_first + 3].normal_(0.0, std)
            else:
                layer.weight.normal_(0.0, std)
                if i in self.skip_layers:
                    layer.weight[:, self.width :].zero_()
        self.output.weight.normal_(math.sqrt(math.pi) / math.sqrt(self.width), 1e-4)
        self.output.bias.fill_(-radius)

    def mlp_input(self, xyz: torch.Tensor, handles: torch.Tensor | None) -> torch.Tensor:
        """Query points `(B, N, 3)` -> what the MLP reads of them `(B, N, xyz_dim)`: through every input in order."""
        for module in self.inputs.values():
            xyz = module(xyz, handles)
        return xyz

    def split_latent(self, latent: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor | None]:
        """latent `(B, L)` -> (what the latent columns read `(B, L)`, handles `(B, k, 3)` or None)."""
        if latent.dim() != 2 or latent.shape[1] != self.latent_dim:
            raise ValueError(f"SDFDecoder: expected latent (B, {self.latent_dim}), got {tuple(latent.shape)}")
        k3 = 3 * self.n_handles
        handles = latent[:, :k3].reshape(-1, self.n_handles, 3) if self.n_handles else None
        code = latent
        if not self.handle_input:
            code = torch.cat([torch.zeros_like(code[:, :k3]), code[:, k3:]], dim=1)
        return code, handles

    def _latent_columns(self, i: int) -> slice:
        start = 0 if i == 0 else self.width
        return slice(start, start + self.latent_dim)

    def latent_cache(self, latent: torch.Tensor) -> DecoderCache:
        """latent `(B, L)` -> DecoderCache with `(B, width)` contributions to layer 0 and the skip layers."""
        read, handles = self.split_latent(latent)

        def part(i: int) -> torch.Tensor:
            layer = self.layers[i]
            return F.linear(read, layer.weight[:, self._latent_columns(i)], layer.bias)

        return DecoderCache(first=part(0), skips={s: part(s) for s in self.skip_layers}, handles=handles)

    def forward_cached(self, cache: DecoderCache, xyz: torch.Tensor) -> torch.Tensor:
        """cache (from `latent_cache`, B shapes), xyz `(B, N, 3)` -> sdf `(B, N)`.

        With gradients off (extraction, editing previews, evaluation) `_forward_inference` runs;
        with gradients on, the batched path below, which autograd handles as
        a few large ops. The two agree to float rounding (a test checks)."""
        if xyz.dim() != 3 or xyz.shape[-1] != 3 or xyz.shape[0] != cache.first.shape[0]:
            raise ValueError(f"SDFDecoder: expected xyz ({cache.first.shape[0]}, N, 3), got {tuple(xyz.shape)}")
        if not torch.is_grad_enabled() and xyz.shape[0] > 0:
            return self._forward_inference(cache, xyz)
        xyz = self.mlp_input(xyz, cache.handles)
        return self._forward_fused(cache, xyz) if self.fused_training else self._forward_plain(cache, xyz)

    def _forward_plain(self, cache: DecoderCache, xyz: torch.Tensor) -> torch.Tensor:
        """The reference autograd path: one `F.linear` per input block, separate adds, fresh activations."""
        L = self.latent_dim
        h = xyz
        for i, layer in enumerate(self.layers):
            w = layer.weight
            if i == 0:
                pre = F.linear(xyz, w[:, L:]) + cache.first.unsqueeze(1)
            elif i in cache.skips:
                pre = F.linear(h, w[:, : self.width]) + F.linear(xyz, w[:, self.width + L :])
                pre = pre + cache.skips[i].unsqueeze(1)
            else:
                pre = layer(h)
            h = F.leaky_relu(pre, self.negative_slope)
        return self.output(h).squeeze(-1)

    def _xyz_weight(self) -> torch.Tensor:
        """`(xyz_dim, width (1 + skips))`: the point features' columns of layer 0 and of every skip layer, side by
        side, so that one product gives what the points add to all of them."""
        W, L = self.width, self.latent_dim
        return torch.cat(
            [self.layers[0].weight[:, L:]] + [self.layers[s].weight[:, W + L :] for s in self.skip_layers]
        ).t()

    def _forward_fused(self, cache: DecoderCache, xyz: torch.Tensor) -> torch.Tensor:
        """The training path: the same function as `_forward_plain`, its forward and backward written out
        (`_FusedMLP`) so that fewer passes go over the `(B, N, width)` arrays."""
        W = self.width
        xyz_weight = self._xyz_weight()
        rows = torch.cat([cache.first] + [cache.skips[s] for s in self.skip_layers], dim=1)
        hidden = []
        for i in range(1, self.depth):
            layer = self.layers[i]
            skip = i in self.skip_layers
            hidden += [layer.weight[:, :W] if skip else layer.weight, None if skip else layer.bias]
        xyz, rows, xyz_weight, out_weight, out_bias, *hidden = autocast_inputs(
            xyz, rows, xyz_weight, self.output.weight, self.output.bias, *hidden
        )
        with torch.autocast(xyz.device.type, enabled=False):
            return _FusedMLP.apply(
                xyz, rows, xyz_weight, out_weight, out_bias, self.negative_slope, tuple(self.skip_layers), *hidden
            )

    def _forward_inference(self, cache: DecoderCache, xyz: torch.Tensor) -> torch.Tensor:
        """cache (B shapes), xyz `(B, N, 3)` -> `(B, N)`, gradients off: shape by shape, in chunks of
        `inference_chunk_points` points.

        Every per-shape term rides inside a GEMM as its `addmm` input (beta = 1): layer 0 and the xyz
        columns of every skip layer are ONE `(N, 3) @ (3, width * (1 + skips))` product whose input
        rows are [first | skip caches], and a skip layer then accumulates its hidden-column GEMM onto
        its block. Activations run in place: the batched path's separate bias / cache adds and fresh
        activation tensors are memory-bound passes over `(N, width)` arrays (bench/bench_decoder.py
        compares the two)."""
        xyz_weight = self._xyz_weight()
        sdf = []
        for b in range(xyz.shape[0]):
            rows = torch.cat([cache.first[b]] + [cache.skips[s][b] for s in self.skip_layers])
            handles = None if cache.handles is None else cache.handles[b : b + 1]
            sdf.append(
                torch.cat(
                    [
                        self._inference_chunk(rows, xyz_weight, self.mlp_input(part[None], handles)[0])
                        for part in xyz[b].split(self.inference_chunk_points)
                    ]
                )
            )
        return torch.stack(sdf)

    def _inference_chunk(self, rows: torch.Tensor, xyz_weight: torch.Tensor, xyz: torch.Tensor) -> torch.Tensor:
        """One shape's fused chain (see `_forward_inference`): rows `(width * (1 + skips),)`, xyz_weight
        `(xyz_dim, width * (1 + skips))`, xyz features `(n, xyz_dim)` -> `(n,)`."""
        W = self.width
        xyz_terms = torch.addmm(rows, xyz, xyz_weight)
        h = F.leaky_relu(xyz_terms[:, :W], self.negative_slope, inplace=True)
        block = 1
        for i in range(1, self.depth):
            layer = self.layers[i]
            if i in self.skip_layers:
                h = torch.addmm(xyz_terms[:, block * W : (block + 1) * W], h, layer.weight[:, :W].t())
                block += 1
            else:
                h = torch.addmm(layer.bias, h, layer.weight.t())
            h = F.leaky_relu(h, self.negative_slope, inplace=True)
        return torch.addmm(self.output.bias, h, self.output.weight.t()).squeeze(-1)

    def forward(self, latent: torch.Tensor, xyz: torch.Tensor) -> torch.Tensor:
        """latent `(B, L)`, xyz `(B, N, 3)` -> sdf `(B, N)`."""
        return self.forward_cached(self.latent_cache(latent), xyz)

    def forward_concat(self, latent: torch.Tensor, xyz: torch.Tensor) -> torch.Tensor:
        """Reference evaluation with the latent repeated per point and concatenated (DeepSDF's way);
        equal to `forward` up to float rounding. latent `(B, L)`, xyz `(B, N, 3)` -> `(B, N)`."""
        code, handles = self.split_latent(latent)
        xyz = self.mlp_input(xyz, handles)
        inp = torch.cat([code.unsqueeze(1).expand(-1, xyz.shape[1], -1), xyz], dim=-1)
        h = inp
        for i, layer in enumerate(self.layers):
            if i in self.skip_layers:
                h = torch.cat([h, inp], dim=-1)
            h = F.leaky_relu(layer(h), self.negative_slope)
        return self.output(h).squeeze(-1)
