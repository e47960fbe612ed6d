"""Network, loss and optimiser configuration (plain dataclasses, OmegaConf structured-config compatible).

The defaults are the paper's method at the paper's sizes (Appendix A). Presets and variants are config files
composed over these dataclasses (experiments/configs/, experiments.presets). The style and residual encoders
share one embedding AND one 512-256 trunk followed by two linear output layers ("one joint [encoder] for style
and residual", Appendix A): the reading whose parameter count is nearest the paper's 4.5M
(`python -m experiments.presets paper`).
"""

from dataclasses import asdict, dataclass, field, fields
from typing import Any

from lightning_modules.components.canonicalizer_net import CanonicalizerNet
from lightning_modules.components.decoder import DECODER_INITS, SDFDecoder
from lightning_modules.components.encoders import HandleEncoderNet, StyleResidualEncoderNet

#: The parts of NetworkConfig whose fields key one stage each (the runner's config hash, see
#: experiments/stages.py): "canonicalizer" (stage 2), "n_handles" (stage 3), "encoder" (the handle
#: encoder, stage 4) and "decoder" (the style/residual autoencoder, stage 5).
NETWORK_PARTS = ("canonicalizer", "n_handles", "encoder", "decoder")


def _part(part: str) -> dict:
    """Field metadata naming the network part (NETWORK_PARTS) whose stage a field's value keys."""
    if part not in NETWORK_PARTS:
        raise ValueError(f"unknown network part {part!r}; parts: {NETWORK_PARTS}")
    return {"part": part}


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
        handle_prior_widths: hidden widths of a learned prior over handle sets that the decoder reads the handles
            through (`HandlePrior`, beyond the paper; empty: none, the paper), trained as a denoiser of the
            collection's handle sets (`losses.lambda_prior`, `losses.prior_noise`).
        style_pool_batch_norm: batch-normalise the style/residual encoder's pooled embedding (running
            statistics at evaluation), so the style differs between shapes from the first step (beyond the
            paper, whose Appendix A names no normalisation).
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
    handle_refine_rounds: int = field(default=0, metadata=_part("encoder"))
    handle_refine_widths: list[int] = field(default_factory=lambda: [32, 64], metadata=_part("encoder"))
    handle_refine_radius: float = field(default=0.4, metadata=_part("encoder"))
    handle_refine_neighbours: int = field(default=128, metadata=_part("encoder"))
    style_head_widths: list[int] = field(default_factory=lambda: [512, 256], metadata=_part("decoder"))
    shared_style_trunk: bool = field(default=True, metadata=_part("decoder"))
    style_dim: int = field(default=200, metadata=_part("decoder"))
    residual_dim: int = field(default=200, metadata=_part("decoder"))
    decoder_width: int = field(default=512, metadata=_part("decoder"))
    decoder_depth: int = field(default=8, metadata=_part("decoder"))
    decoder_skip_layers: list[int] = field(default_factory=lambda: [4], metadata=_part("decoder"))
    decoder_handle_warp: bool = field(default=False, metadata=_part("decoder"))
    decoder_warp_sigma: float = field(default=0.3, metadata=_part("decoder"))
    decoder_handle_input: bool = field(default=True, metadata=_part("decoder"))
    decoder_fourier_bands: int = field(default=0, metadata=_part("decoder"))
    decoder_init: str = field(default="default", metadata=_part("decoder"))
    handle_prior_widths: list[int] = field(default_factory=list, metadata=_part("decoder"))
    style_pool_batch_norm: bool = field(default=False, metadata=_part("decoder"))
    negative_slope: float = field(default=0.01, metadata=_part("canonicalizer"))
    canonicalizer_points: int = field(default=2048, metadata=_part("canonicalizer"))
    canonicalizer_embed_widths: list[int] = field(
        default_factory=lambda: [64, 128, 1024], metadata=_part("canonicalizer")
    )
    canonicalizer_encoder_widths: list[int] = field(
        default_factory=lambda: [512, 256, 256], metadata=_part("canonicalizer")
    )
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
        warmup_steps: training steps with L_ind and L_d off (not computed) before they ramp in, so the
            decoder first learns to reconstruct (0: from the start, the paper).
        ramp_steps: steps over which lambda_ind and lambda_d then rise linearly to their values.
        ind_trains: "all": L_ind's gradients reach the style encoder and the decoder (the paper); "decoder":
            L_ind trains the decoder only (the swapped codes and the targets enter detached, the style is
            re-encoded with the encoder's weights held fixed), so it cannot be met by making every style the same.
        d_relative: False: L_d compares D_output with D_input as they are (the paper); True: each divided by
            its mean over the batch's pairs, so L_d asks the latent distances to be proportional to the input
            distances and leaves their scale free (D_input ~0.1 would otherwise hold every latent distance
            at ~0.1, less than the handle term alone, and squeeze the style to one point).
        ind_style_weight: weight of L_ind's style term against its handle term (1: the paper; 0: L_ind asks only
            that the handles survive a decode and re-encode, with any style).
        lambda_prior, prior_noise: with `network.handle_prior_widths`, the weight of its denoising loss and the
            standard deviation of the noise it removes (normalised units per coordinate).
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
    clamp: float | None = None
    ind_points: int | None = None
    ind_matched_targets: bool = False
    handle_weight_init: float = 1.0
    warmup_steps: int = 0
    ramp_steps: int = 0
    ind_trains: str = "all"
    d_relative: bool = False
    ind_style_weight: float = 1.0
    lambda_prior: float = 100.0
    prior_noise: float = 0.05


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
    lr_drop_epoch: int | None = 500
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
        raise ValueError(
            f"network config: style_dim must be > 0 and residual_dim >= 0, got {cfg.style_dim}, {cfg.residual_dim}"
        )
    if cfg.decoder_depth < 1 or cfg.decoder_width < 1:
        raise ValueError(
            f"network config: decoder_depth/decoder_width must be >= 1, got {cfg.decoder_depth}, {cfg.decoder_width}"
        )
    for s in cfg.decoder_skip_layers:
        if not 1 <= s < cfg.decoder_depth:
            raise ValueError(
                f"network config: decoder_skip_layers entry {s} must lie in [1, decoder_depth={cfg.decoder_depth})"
            )
    for name in ("embed_widths", "canonicalizer_embed_widths", "canonicalizer_encoder_widths"):
        if len(getattr(cfg, name)) == 0:
            raise ValueError(f"network config: {name} must not be empty")
    if cfg.decoder_init not in DECODER_INITS:
        raise ValueError(f"network config: decoder_init must be one of {DECODER_INITS}, got {cfg.decoder_init!r}")
    if cfg.canonicalizer_points <= 0:
        raise ValueError(f"network config: canonicalizer_points must be > 0, got {cfg.canonicalizer_points}")
    if (
        cfg.handle_refine_rounds < 0
        or cfg.handle_refine_neighbours < 1
        or cfg.handle_refine_radius <= 0
        or not cfg.handle_refine_widths
    ):
        raise ValueError(
            f"network config: handle_refine_rounds must be >= 0, handle_refine_neighbours >= 1, "
            f"handle_refine_radius > 0 and handle_refine_widths non-empty, got {cfg.handle_refine_rounds}, "
            f"{cfg.handle_refine_neighbours}, {cfg.handle_refine_radius}, {cfg.handle_refine_widths}"
        )
    return cfg


def loss_config(values: dict | LossConfig | None) -> LossConfig:
    """LossConfig from a plain dict (missing keys take the defaults)."""
    cfg = values if isinstance(values, LossConfig) else _dataclass_from_dict(LossConfig, values, "loss config")
    if cfg.clamp is not None and cfg.clamp <= 0:
        raise ValueError(f"loss config: clamp must be > 0 or None, got {cfg.clamp}")
    if cfg.warmup_steps < 0 or cfg.ramp_steps < 0:
        raise ValueError(
            f"loss config: warmup_steps and ramp_steps must be >= 0, got {cfg.warmup_steps}, {cfg.ramp_steps}"
        )
    if cfg.ind_points is not None and cfg.ind_points <= 0:
        raise ValueError(f"loss config: ind_points must be > 0 or None, got {cfg.ind_points}")
    if cfg.lambda_prior < 0 or cfg.prior_noise <= 0:
        raise ValueError(
            f"loss config: lambda_prior must be >= 0 and prior_noise > 0, got {cfg.lambda_prior}, {cfg.prior_noise}"
        )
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


def count_parameters(cfg: NetworkConfig) -> dict[str, int]:
    """Trainable parameter counts of the networks a NetworkConfig builds, per part.

    Returns keys `canonicalizer`, `handle_encoder`, `style_residual_encoder`, `decoder`, `handle_weights`
    (the learned D_output weights w_k), `main_total` (handle encoder + style/residual encoder + decoder +
    handle weights: the paper's "our network", 4.5M) and `main_total_separate_heads` (the same with separate
    style and residual MLP heads instead of the shared trunk, for comparison).
    """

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
