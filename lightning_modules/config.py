"""Network, loss and optimiser configuration (plain dataclasses, OmegaConf structured-config compatible).

`PRESETS[name]` holds the values of one preset laid out like the experiment config: `network`, `losses`
and, per training stage, `canonicalizer.optim`, `handle_encoder.optim`, `autoencoder.optim`.

- `paper`: every number the paper gives (Appendix A). Its parameter count (`count_parameters("paper")`)
  is 4,823,345 for the main network (handle encoder 1.33M + style/residual encoder 1.42M + decoder 2.07M +
  8 handle weights) against the paper's 4.5M (+7.2%), with the style and residual encoders sharing one
  embedding AND one 512-256 trunk followed by two linear output layers ("one joint [encoder] for style and residual", Appendix A). Separate 512-256
  heads for style and residual would give 6,003,761 (+33.4%), so the shared trunk is the reading we take.
  The canonicalizer (4.74M alone) is a separate pre-training network and not part of the 4.5M.
- `cpu`: the same method scaled down for a 2-core CPU (the whole airplane pipeline in about 25 minutes):
  PointNet 32-64-256, heads 256-128, style 64, residual 32, decoder 160 x 6 with the skip at layer 3,
  512 canonicalizer points, one-sided clamp 0.1 on the near-surface samples, L_ind on 512 of the uniform
  samples with targets encoded at the same 512, L_ind ramped in after 400 reconstruction-only steps;
  beyond the paper: handle encoder in the near-surface centroid frame with two rounds of local
  per-handle refinement and a mirror filter (a shape's first encoding mirror symmetric, a re-encoding
  keeping 0.25 of its asymmetric part), handles acting on the
  decoder only through its warp (width 0.15), L_ind trained through the decoder only and no L_d (both
  collapse the style otherwise), the style pool batch-normalised, re-projections fitted through the
  decoder (20 steps) with the style of the latent being projected.
- `tiny`: for tests (seconds).
"""

import copy
from dataclasses import asdict, dataclass, field, fields
from typing import Any, Optional

from lightning_modules.components.canonicalizer_net import CanonicalizerNet
from lightning_modules.components.decoder import DECODER_INITS, SDFDecoder
from lightning_modules.components.encoders import HandleEncoderNet, StyleResidualEncoderNet


#: The parts of NetworkConfig whose fields key one stage each (the runner's config hash, see
#: experiments/stages.py): "canonicalizer" (stage 2), "n_handles" (stage 3), "encoder" (the handle
#: encoder, stage 4) and "decoder" (the style/residual autoencoder, stage 5).
NETWORK_PARTS = ("canonicalizer", "n_handles", "encoder", "decoder")


def _part(part: str, keyed_when_set: bool = False) -> dict:
    """Field metadata naming the network part (NETWORK_PARTS) whose stage a field's value keys.

    keyed_when_set: a field added after run folders existed; at its default it is left out of the stage
    key, so those runs keep their keys (experiments/runner.py)."""
    if part not in NETWORK_PARTS:
        raise ValueError(f"unknown network part {part!r}; parts: {NETWORK_PARTS}")
    return {"part": part, "keyed_when_set": keyed_when_set}


@dataclass
class NetworkConfig:
    """Widths, depths and sizes of every network (all integers, so presets and YAML set them).

    Fields:
        n_handles: number of handles k (the handle encoder outputs k x 3).
        embed_widths: PointNet per-point widths of the 4D (xyz + distance) embeddings of the main network;
            the embedding vector is max-pool ++ avg-pool, i.e. 2 * embed_widths[-1] long.
        handle_head_widths: hidden widths of the handle encoder MLP (then a linear layer to 3k).
        handle_encoder_frame: "absolute" (the paper: the MLP outputs coordinates) or "surface_centroid"
            (samples relative to their near-surface centroid, handles = centroid + MLP output).
        handle_frame_temperature: softmax temperature (distance units) of that centroid's weights.
        handle_refine_rounds: rounds of per-handle corrections read from each handle's neighbourhood
            (`LocalHandleRefiner`, beyond the paper; 0: none, the paper).
        handle_refine_widths: that refiner's per-point widths (its head has one hidden layer of the last).
        handle_refine_radius: the neighbourhood's length scale (normalised units): coordinates are
            divided by it and the pooling weights are a Gaussian of that width.
        handle_refine_neighbours: samples per handle the refiner reads (the nearest ones).
        handle_mirror_keep: None (the paper): the handle encoder outputs what it reads. A float a in
            [0, 1] (beyond the paper, for mirror-symmetric collections): its output keeps the reading's
            mirror-symmetric part and a of the rest (`HandleEncoderNet.mirror_filter`; pairs from the
            mean canonical handles), trained on unfiltered targets.
        handle_mirror_keep_first: with handle_mirror_keep set, the share of the asymmetric part a shape's
            first encoding keeps (None: handle_mirror_keep; re-encodings of decoded latents keep
            handle_mirror_keep). 0: shapes encode mirror symmetric, so re-encoding an unedited latent has
            no asymmetry left to remove (the filter is idempotent only at 0 and 1).
        style_head_widths: hidden widths of the style/residual encoder MLP.
        shared_style_trunk: True: style and residual share the hidden MLP and get two linear output
            layers; False: two separate MLPs on the shared embedding.
        style_dim: style vector size S.
        residual_dim: residual vector size R (0: no residual head).
        decoder_width: width of every hidden decoder layer.
        decoder_depth: number of hidden decoder layers (the output layer width -> 1 comes on top).
        decoder_skip_layers: 0-based indices of hidden layers whose input is concatenated with the full
            decoder input (latent ++ xyz) again; the paper's "5th layer" is index 4.
        decoder_handle_warp: warp query points into the reference handles' frame before the decoder MLP
            (`SDFDecoder`, beyond the paper: a moved handle moves the surface near it by construction).
        decoder_warp_sigma: initial width of that warp's blend weights (learned).
        decoder_handle_input: with the warp, False keeps the handles out of the MLP's input (they act only
            through the warp; beyond the paper). True: the MLP reads them too (the paper's decoder input).
        decoder_fourier_bands: octaves F of sin/cos features of the query point the decoder MLP reads
            beside it (beyond the paper; 0: the point alone, the paper).
        decoder_init: "default" (PyTorch's nn.Linear init, the paper names none) or "geometric" (beyond the
            paper: the SAL/IGR initialisation, so the untrained decoder is the SDF of a sphere and its hidden
            activations keep their scale through the layers; the latent and Fourier columns start at zero).
        style_local_grid: n > 0 makes the style's last n^3 * style_local_dim entries local codes, one per
            cell of an n^3 grid over [-1, 1]^3, pooled from the samples near its centre and read by the
            decoder where they are (beyond the paper; 0: one global style vector, the paper).
        style_local_dim: entries per local code.
        style_local_sigma: width of the Gaussian that pools the samples into an anchor's code and blends the
            codes at a query point.
        style_pool_batch_norm: batch-normalise the style/residual encoder's pooled embedding (running
            statistics at evaluation), so the style differs between shapes from the first step (beyond the
            paper, whose Appendix A names no normalisation).
        encode_fit_steps: steps of fitting the re-encoded handles of an edit's projection to the samples
            through the decoder (`StyleAutoencoderModule.fit_handles`, beyond the paper; 0: the
            feed-forward encoder, the paper's projection).
        encode_fit_given_style: that fit decodes with the style of the latent being projected (the one the
            samples were decoded from) instead of the style re-encoded from them: a re-encoded style that
            misses part of the shape then does not pull the fitted handles off (beyond the paper).
        encode_fit_lr: that fit's Adam learning rate (normalised units per step at the start).
        encode_fit_points: samples nearest the surface the fit compares (fewer: faster).
        negative_slope: LeakyReLU slope.
        canonicalizer_points: number of points P the canonicalizer outputs.
        canonicalizer_embed_widths: PointNet widths of the canonicalizer (3D input).
        canonicalizer_encoder_widths: linear layers from the embedding to the code (last = code size).
        canonicalizer_decoder_widths: hidden linear layers from the code to the 3P output layer.

    Each field's metadata names the part (NETWORK_PARTS) whose stage its value keys: a new field reruns
    that stage, and the stages after it, when its value changes.
    """

    n_handles: int = field(default=8, metadata=_part("n_handles"))
    embed_widths: list[int] = field(default_factory=lambda: [64, 128, 1024], metadata=_part("encoder"))
    handle_head_widths: list[int] = field(default_factory=lambda: [512, 256], metadata=_part("encoder"))
    handle_encoder_frame: str = field(default="absolute", metadata=_part("encoder"))
    handle_frame_temperature: float = field(default=0.05, metadata=_part("encoder"))
    handle_refine_rounds: int = field(default=0, metadata=_part("encoder", keyed_when_set=True))
    handle_refine_widths: list[int] = field(default_factory=lambda: [32, 64], metadata=_part("encoder", keyed_when_set=True))
    handle_refine_radius: float = field(default=0.4, metadata=_part("encoder", keyed_when_set=True))
    handle_refine_neighbours: int = field(default=128, metadata=_part("encoder", keyed_when_set=True))
    handle_mirror_keep: Optional[float] = field(default=None, metadata=_part("encoder", keyed_when_set=True))
    handle_mirror_keep_first: Optional[float] = field(default=None, metadata=_part("encoder", keyed_when_set=True))
    style_head_widths: list[int] = field(default_factory=lambda: [512, 256], metadata=_part("decoder"))
    shared_style_trunk: bool = field(default=True, metadata=_part("decoder"))
    style_dim: int = field(default=200, metadata=_part("decoder"))
    residual_dim: int = field(default=200, metadata=_part("decoder"))
    decoder_width: int = field(default=512, metadata=_part("decoder"))
    decoder_depth: int = field(default=8, metadata=_part("decoder"))
    decoder_skip_layers: list[int] = field(default_factory=lambda: [4], metadata=_part("decoder"))
    decoder_handle_warp: bool = field(default=False, metadata=_part("decoder"))
    decoder_warp_sigma: float = field(default=0.3, metadata=_part("decoder"))
    decoder_handle_input: bool = field(default=True, metadata=_part("decoder", keyed_when_set=True))
    decoder_fourier_bands: int = field(default=0, metadata=_part("decoder", keyed_when_set=True))
    decoder_init: str = field(default="default", metadata=_part("decoder", keyed_when_set=True))
    style_local_grid: int = field(default=0, metadata=_part("decoder", keyed_when_set=True))
    style_local_dim: int = field(default=8, metadata=_part("decoder", keyed_when_set=True))
    style_local_sigma: float = field(default=0.25, metadata=_part("decoder", keyed_when_set=True))
    style_pool_batch_norm: bool = field(default=False, metadata=_part("decoder", keyed_when_set=True))
    encode_fit_steps: int = field(default=0, metadata=_part("decoder", keyed_when_set=True))
    encode_fit_lr: float = field(default=0.01, metadata=_part("decoder", keyed_when_set=True))
    encode_fit_given_style: bool = field(default=False, metadata=_part("decoder", keyed_when_set=True))
    encode_fit_points: int = field(default=512, metadata=_part("decoder", keyed_when_set=True))
    negative_slope: float = field(default=0.01, metadata=_part("canonicalizer"))
    canonicalizer_points: int = field(default=2048, metadata=_part("canonicalizer"))
    canonicalizer_embed_widths: list[int] = field(default_factory=lambda: [64, 128, 1024], metadata=_part("canonicalizer"))
    canonicalizer_encoder_widths: list[int] = field(default_factory=lambda: [512, 256, 256], metadata=_part("canonicalizer"))
    canonicalizer_decoder_widths: list[int] = field(default_factory=lambda: [256, 512], metadata=_part("canonicalizer"))


def network_section_keys(part: str) -> tuple[str, ...]:
    """NetworkConfig field names that belong to `part` (one of NETWORK_PARTS), as declared on the fields."""
    if part not in NETWORK_PARTS:
        raise ValueError(f"unknown network part '{part}'; parts: {', '.join(NETWORK_PARTS)}")
    return tuple(f.name for f in fields(NetworkConfig) if f.metadata["part"] == part)


@dataclass
class LossConfig:
    """Weights and switches of the stage-3 loss L = l1 L_rec + l2 L_d + l3 L_ind + l4 L_rpen + l5 L_spen.

    Fields:
        lambda_rec, lambda_d, lambda_ind, lambda_rpen, lambda_spen: the paper's lambdas 1..5.
        use_residual: False (ablation): no residual head, no residual term in D_output, no L_rpen.
        use_ind, use_spen, use_d: False (ablations): drop L_ind, L_spen, L_d.
        clamp: None: plain weighted L1. A float c, on the near-surface samples only (the uniform ones
            always get the plain weighted L1): where the target lies beyond +-c, the prediction is
            clamped at c on that same side only (no loss once it is past c too); where |target| <= c
            nothing is clamped. (Clamping prediction and target everywhere, DeepSDF style, stalls
            training at a constant output.)
        ind_points: uniform samples per pair used for the L_ind decode/re-encode (None: all of them, the
            count its targets are encoded from; fewer is a cost knob that leaves a floor under L_ind,
            PointNet's max pool depends on the count).
        ind_matched_targets: with ind_points below the sample count, L_ind's targets are encoded from the
            true SDF at the same subset as the re-encodings (so the count's bias cancels instead of leaving
            that floor); False: targets from all the samples (the paper's L_ind, which uses all of them).
        handle_weight_init: initial value of the learned per-handle weights w_k of D_output.
        input_noise: training only: the encoders read the uniform samples with U[-a, a] noise on the
            distances while every loss uses the clean ones (a denoising autoencoder; 0: the paper).
        warmup_steps: training steps with L_ind and L_d off (not computed) before they ramp in, so the
            decoder first learns to reconstruct (0: from the start, the paper).
        ramp_steps: steps over which lambda_ind and lambda_d then rise linearly to their values.
        near_weight: factor of the near-surface set's term in L_rec (1: the two sets count alike, the
            paper; larger spends more of the decoder on the surface than on the far field).
        ind_trains: "all": L_ind's gradients reach the style encoder and the decoder (the paper); "decoder":
            L_ind trains the decoder only (the swapped codes and the targets enter detached, the style is
            re-encoded with the encoder's weights held fixed), so it cannot be met by making every style the same.
        d_relative: False: L_d compares D_output with D_input as they are (the paper); True: each divided by
            its mean over the batch's pairs, so L_d asks the latent distances to be proportional to the input
            distances and leaves their scale free (D_input ~0.1 would otherwise hold every latent distance
            at ~0.1, less than the handle term alone, and squeeze the style to one point).
        ind_style_weight: weight of L_ind's style term against its handle term (1: the paper; 0: L_ind asks only
            that the handles survive a decode and re-encode, with any style).
        learn_handle_weights: True: L_d learns the per-handle weights w_k of D_output (the paper); False:
            they stay at handle_weight_init, so L_d cannot meet D_input with the handle term alone.
    """

    lambda_rec: float = 100.0
    lambda_d: float = 100.0
    lambda_ind: float = 100.0
    lambda_rpen: float = 1.0
    lambda_spen: float = 0.1
    use_residual: bool = True
    use_ind: bool = True
    use_spen: bool = True
    use_d: bool = True
    clamp: Optional[float] = None
    ind_points: Optional[int] = None
    ind_matched_targets: bool = False
    handle_weight_init: float = 1.0
    input_noise: float = 0.0
    warmup_steps: int = 0
    ramp_steps: int = 0
    near_weight: float = field(default=1.0, metadata={"keyed_when_set": True})
    ind_trains: str = field(default="all", metadata={"keyed_when_set": True})
    learn_handle_weights: bool = field(default=True, metadata={"keyed_when_set": True})
    d_relative: bool = field(default=False, metadata={"keyed_when_set": True})
    ind_style_weight: float = field(default=1.0, metadata={"keyed_when_set": True})


@dataclass
class OptimConfig:
    """AdamW (with AMSGrad by default) and a one-step learning-rate drop (MultiStepLR-like).

    Fields:
        lr: learning rate until the drop.
        lr_after: learning rate from the drop on.
        lr_drop_epoch: epoch (or step, see lr_drop_unit) of the drop; None: constant lr.
        lr_drop_unit: "epoch" or "step".
        weight_decay: AdamW decoupled weight decay.
        amsgrad: AdamW's AMSGrad variant.
    """

    lr: float = 1e-3
    lr_after: float = 2e-4
    lr_drop_epoch: Optional[int] = 500
    lr_drop_unit: str = "epoch"
    weight_decay: float = 0.005
    amsgrad: bool = True


def _dataclass_from_dict(cls: type, values: dict | None, what: str) -> Any:
    """Build dataclass `cls` from a plain dict; unknown keys raise ValueError naming them."""
    values = dict(values or {})
    names = {f.name for f in fields(cls)}
    unknown = sorted(set(values) - names)
    if unknown:
        raise ValueError(f"{what}: unknown key(s) {unknown}; valid keys: {sorted(names)}")
    for key, value in list(values.items()):
        # OmegaConf ListConfig / tuples -> plain lists so hparams stay plain YAML-able values
        if isinstance(value, (tuple, list)) or type(value).__name__ == "ListConfig":
            values[key] = [v for v in value]
    return cls(**values)


def network_config(values: dict | NetworkConfig | None) -> NetworkConfig:
    """NetworkConfig from a plain dict (missing keys take the defaults) with sanity checks."""
    cfg = values if isinstance(values, NetworkConfig) else _dataclass_from_dict(NetworkConfig, values, "network config")
    if cfg.n_handles <= 0:
        raise ValueError(f"network config: n_handles must be > 0, got {cfg.n_handles}")
    if cfg.style_dim <= 0 or cfg.residual_dim < 0:
        raise ValueError(f"network config: style_dim must be > 0 and residual_dim >= 0, got {cfg.style_dim}, {cfg.residual_dim}")
    if cfg.decoder_depth < 1 or cfg.decoder_width < 1:
        raise ValueError(f"network config: decoder_depth/decoder_width must be >= 1, got {cfg.decoder_depth}, {cfg.decoder_width}")
    for s in cfg.decoder_skip_layers:
        if not 1 <= s < cfg.decoder_depth:
            raise ValueError(f"network config: decoder_skip_layers entry {s} must lie in [1, decoder_depth={cfg.decoder_depth})")
    for name in ("embed_widths", "canonicalizer_embed_widths", "canonicalizer_encoder_widths"):
        if len(getattr(cfg, name)) == 0:
            raise ValueError(f"network config: {name} must not be empty")
    if cfg.decoder_init not in DECODER_INITS:
        raise ValueError(f"network config: decoder_init must be one of {DECODER_INITS}, got {cfg.decoder_init!r}")
    if cfg.canonicalizer_points <= 0:
        raise ValueError(f"network config: canonicalizer_points must be > 0, got {cfg.canonicalizer_points}")
    if cfg.encode_fit_steps < 0 or cfg.encode_fit_lr <= 0 or cfg.encode_fit_points < 1:
        raise ValueError(f"network config: encode_fit_steps must be >= 0, encode_fit_lr > 0 and encode_fit_points "
                         f">= 1, got {cfg.encode_fit_steps}, {cfg.encode_fit_lr}, {cfg.encode_fit_points}")
    if cfg.handle_refine_rounds < 0 or cfg.handle_refine_neighbours < 1 or cfg.handle_refine_radius <= 0 \
            or not cfg.handle_refine_widths:
        raise ValueError(f"network config: handle_refine_rounds must be >= 0, handle_refine_neighbours >= 1, "
                         f"handle_refine_radius > 0 and handle_refine_widths non-empty, got {cfg.handle_refine_rounds}, "
                         f"{cfg.handle_refine_neighbours}, {cfg.handle_refine_radius}, {cfg.handle_refine_widths}")
    return cfg


def loss_config(values: dict | LossConfig | None) -> LossConfig:
    """LossConfig from a plain dict (missing keys take the defaults)."""
    cfg = values if isinstance(values, LossConfig) else _dataclass_from_dict(LossConfig, values, "loss config")
    if cfg.clamp is not None and cfg.clamp <= 0:
        raise ValueError(f"loss config: clamp must be > 0 or None, got {cfg.clamp}")
    if cfg.input_noise < 0 or cfg.warmup_steps < 0 or cfg.ramp_steps < 0:
        raise ValueError(f"loss config: input_noise, warmup_steps and ramp_steps must be >= 0, got "
                         f"{cfg.input_noise}, {cfg.warmup_steps}, {cfg.ramp_steps}")
    if cfg.near_weight <= 0:
        raise ValueError(f"loss config: near_weight must be > 0, got {cfg.near_weight}")
    if cfg.ind_points is not None and cfg.ind_points <= 0:
        raise ValueError(f"loss config: ind_points must be > 0 or None, got {cfg.ind_points}")
    if cfg.ind_style_weight < 0:
        raise ValueError(f"loss config: ind_style_weight must be >= 0, got {cfg.ind_style_weight}")
    if cfg.ind_trains not in ("all", "decoder"):
        raise ValueError(f"loss config: ind_trains must be 'all' or 'decoder', got {cfg.ind_trains!r}")
    return cfg


def optim_config(values: dict | OptimConfig | None) -> OptimConfig:
    """OptimConfig from a plain dict (missing keys take the defaults)."""
    cfg = values if isinstance(values, OptimConfig) else _dataclass_from_dict(OptimConfig, values, "optim config")
    if cfg.lr_drop_unit not in ("epoch", "step"):
        raise ValueError(f"optim config: lr_drop_unit must be 'epoch' or 'step', got {cfg.lr_drop_unit!r}")
    if cfg.lr <= 0 or cfg.lr_after <= 0:
        raise ValueError(f"optim config: lr and lr_after must be > 0, got {cfg.lr}, {cfg.lr_after}")
    return cfg


def as_plain_dict(cfg: Any) -> dict:
    """A dataclass config as a plain dict (lists, floats, ints), e.g. for save_hyperparameters."""
    return asdict(cfg)


_PAPER_OPTIM = {"lr": 1e-3, "lr_after": 2e-4, "lr_drop_epoch": 500, "lr_drop_unit": "epoch", "weight_decay": 0.005, "amsgrad": True}

PRESETS: dict[str, dict] = {
    "paper": {
        "network": as_plain_dict(NetworkConfig()),
        "losses": as_plain_dict(LossConfig()),
        "canonicalizer": {"optim": {**_PAPER_OPTIM, "weight_decay": 0.0}},
        "handle_encoder": {"optim": dict(_PAPER_OPTIM)},
        "autoencoder": {"optim": dict(_PAPER_OPTIM)},
    },
    "cpu": {
        "network": as_plain_dict(NetworkConfig(
            n_handles=8,
            embed_widths=[32, 64, 256],
            handle_head_widths=[256, 128],
            style_head_widths=[256, 128],
            style_dim=64,
            residual_dim=32,
            decoder_width=160,
            decoder_depth=6,
            decoder_skip_layers=[3],
            canonicalizer_points=512,
            canonicalizer_embed_widths=[32, 64, 256],
            canonicalizer_encoder_widths=[256, 128, 128],
            canonicalizer_decoder_widths=[128, 256],
            handle_encoder_frame="surface_centroid",
            handle_frame_temperature=0.05,
            handle_refine_rounds=2,
            handle_refine_widths=[64, 128],
            # A shape encodes mirror symmetric; a re-encoding keeps 0.25 of its asymmetric part. Measured on the
            # weights of runs I / J (AMD): the symmetric first encoding cut the base re-encoding error
            # 0.038 -> 0.016 (airplanes) and 0.121 -> 0.016 (chairs, edit lost 58.0% -> 54.4%); keep 0.25
            # instead of 0.1 on top: edit lost 53.2% -> 45.5% / 54.4% -> 47.0%, mirror ratio 1.00 -> 0.94 /
            # 0.99 -> 0.95, noise left unchanged (docs/experiments/mirror-filter.md).
            handle_mirror_keep=0.25,
            handle_mirror_keep_first=0.0,
            decoder_handle_warp=True,
            decoder_warp_sigma=0.15,
            decoder_handle_input=False,
            decoder_fourier_bands=4,
            # An untrained decoder that is a sphere's SDF with live activations, not a near-constant: half the
            # loss over the first 50 steps, edit kept +0.02 in both airplane pairs measured, and chairs without
            # the stray surface pieces that carried their Chamfer (docs/experiments/decoder-init.md).
            decoder_init="geometric",
            # The re-projection's handle fit stops halfway to convergence: from the encoder's answer, 10 steps
            # keep most of a shift the decoder can draw (edit kept 0.65 / 0.66, airplanes / chairs, on the same
            # weights as 20 steps' 0.71 / 0.74) and leave part of the encoder's pull toward its collection, which
            # 20 steps fit away: the most unique shapes keep less than the least unique, +0.014 +- 0.007 /
            # +0.013 +- 0.006 (20 steps +0.001 / +0.005; docs/experiments/rare-airplanes.md).
            encode_fit_steps=10,
            style_pool_batch_norm=True,
            encode_fit_given_style=True,
        )),
        # Clamp: the CPU budget buys few steps; spending them near the surface is what shows in meshes.
        # handle_weight_init 0.1 (for L_d, when switched on): on procedural airplanes D_input is ~0.09
        # (0.04-0.15) per pair, while sum_k ||h_a^k - h_b^k|| of canonical handles is of order 0.1-1, so w_k = 1
        # would make L_d fight L_rec for longer than a CPU run lasts (w_k moves ~lr per step through the softplus).
        # lambda_ind 10, not the paper's 100: with handles acting through the decoder's warp and
        # re-projections fitted through the decoder, L_ind at 100 outweighed L_rec ~2:1 and cost half the
        # reconstruction (airplanes, 1985 steps: Chamfer x100 10.6 at 100, 6.5 at 10) for 0.03 of edit kept.
        # L_ind trained through the decoder only and no L_d: either of them through the style encoder (L_d at
        # the paper's scale: D_input ~0.09 per pair against a live style's distances ~1.4) collapses the
        # style to one point, and the decoder then returns the collection's average wherever the handles do
        # not say what is there (docs/experiments/style-collapse.md, "Keeping the style alive"). L_d's relative form kept the style but
        # cost reconstruction, so the preset leaves L_d out (the paper preset keeps it).
        "losses": as_plain_dict(LossConfig(lambda_ind=10.0, clamp=0.1, ind_points=512, ind_matched_targets=True,
                                           handle_weight_init=0.1, warmup_steps=400, ramp_steps=200,
                                           ind_trains="decoder", use_d=False)),
        # Stage lengths on a CPU are counted in steps, so the drop is too (the runner sets max_steps).
        "canonicalizer": {"optim": {**_PAPER_OPTIM, "weight_decay": 0.0, "lr_drop_epoch": None}},
        "handle_encoder": {"optim": {**_PAPER_OPTIM, "lr_drop_epoch": None}},
        "autoencoder": {"optim": {**_PAPER_OPTIM, "lr_drop_epoch": 1000, "lr_drop_unit": "step"}},
    },
    "tiny": {
        "network": as_plain_dict(NetworkConfig(
            n_handles=8,
            embed_widths=[16, 32, 64],
            handle_head_widths=[64, 32],
            style_head_widths=[64, 32],
            style_dim=16,
            residual_dim=8,
            decoder_width=96,
            decoder_depth=4,
            decoder_skip_layers=[2],
            canonicalizer_points=128,
            canonicalizer_embed_widths=[16, 32, 64],
            canonicalizer_encoder_widths=[64, 32, 32],
            canonicalizer_decoder_widths=[64, 128],
        )),
        "losses": as_plain_dict(LossConfig(ind_points=256)),
        "canonicalizer": {"optim": {**_PAPER_OPTIM, "weight_decay": 0.0, "lr_drop_epoch": None}},
        "handle_encoder": {"optim": {**_PAPER_OPTIM, "lr_drop_epoch": None}},
        "autoencoder": {"optim": {**_PAPER_OPTIM, "lr_drop_epoch": None}},
    },
}


def get_preset(name: str) -> dict:
    """A deep copy of PRESETS[name]; ValueError for an unknown name."""
    if name not in PRESETS:
        raise ValueError(f"unknown preset {name!r}; available: {sorted(PRESETS)}")
    return copy.deepcopy(PRESETS[name])


def count_parameters(preset_name: str) -> dict[str, int]:
    """Trainable parameter counts of the preset's networks, per part.

    Returns keys `canonicalizer`, `handle_encoder`, `style_residual_encoder`, `decoder`, `handle_weights`
    (the learned D_output weights w_k), `main_total` (handle encoder + style/residual encoder + decoder +
    handle weights: the paper's "our network", 4.5M) and `main_total_separate_heads` (the same with separate
    style and residual MLP heads instead of the shared trunk, for comparison).
    """
    cfg = network_config(get_preset(preset_name)["network"])

    def n(module) -> int:
        return sum(p.numel() for p in module.parameters())

    canon = CanonicalizerNet.from_config(cfg)
    handle = HandleEncoderNet.from_config(cfg)
    style = StyleResidualEncoderNet.from_config(cfg)
    style_sep = StyleResidualEncoderNet.from_config(cfg, shared_trunk=False)
    decoder = SDFDecoder.from_config(cfg)
    counts = {
        "canonicalizer": n(canon),
        "handle_encoder": n(handle),
        "style_residual_encoder": n(style),
        "decoder": n(decoder),
        "handle_weights": cfg.n_handles,
    }
    main = counts["handle_encoder"] + counts["style_residual_encoder"] + counts["decoder"] + counts["handle_weights"]
    counts["main_total"] = main
    counts["main_total_separate_heads"] = main - counts["style_residual_encoder"] + n(style_sep)
    return counts


if __name__ == "__main__":  # `python -m lightning_modules.config [preset]` prints the parameter counts
    import sys

    name = sys.argv[1] if len(sys.argv) > 1 else "paper"
    for part, value in count_parameters(name).items():
        print(f"{part:28s} {value:>12,d}")
