"""Loss and optimiser configuration (plain dataclasses, OmegaConf structured-config compatible), the network's
(lightning_modules/network_config.py, re-exported here) and the parameter counts of the networks it builds.

The defaults are the paper's method at the paper's sizes (Appendix A). Presets and variants are config files
composed over these dataclasses (experiments/configs/, experiments.presets).
"""

from dataclasses import asdict, dataclass, field
from typing import Any

from lightning_modules.components.canonicalizer_net import CanonicalizerNet
from lightning_modules.components.decoder import SDFDecoder
from lightning_modules.components.encoders import HandleEncoderNet, StyleResidualEncoderNet
from lightning_modules.independence import IND_STRATEGIES
from lightning_modules.network_config import NetworkConfig, network_config, structured_from_dict

__all__ = [
    "IndependenceConfig",
    "LossConfig",
    "NetworkConfig",
    "OptimConfig",
    "as_plain_dict",
    "count_parameters",
    "loss_config",
    "network_config",
    "optim_config",
]


@dataclass
class IndependenceConfig:
    """L_ind: the strategy that computes it (by name, lightning_modules/independence.py's IND_STRATEGIES) and the
    samples it reads.

    Fields:
        strategy: "paper": L_ind's gradients reach the style encoder and the decoder; "decoder_only": L_ind trains
            the decoder only (the swapped codes and the targets enter detached, the style is re-encoded with the
            encoder's weights held fixed), so it cannot be met by making every style the same.
        points: uniform samples per pair used for the L_ind decode/re-encode (None: all of them, the count its
            targets are encoded from; fewer is a cost knob that leaves a floor under L_ind, PointNet's max pool
            depends on the count).
        matched_targets: with `points` below the sample count, L_ind's targets are encoded from the true SDF at the
            same subset as the re-encodings (so the count's bias cancels instead of leaving that floor); False:
            targets from all the samples (the paper's L_ind, which uses all of them).
        style_weight: weight of L_ind's style term against its handle term (1: the paper; 0: L_ind asks only that
            the handles survive a decode and re-encode, with any style).
    """

    strategy: str = "paper"
    points: int | None = None
    matched_targets: bool = False
    style_weight: float = 1.0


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
        handle_weight_init: initial value of the learned per-handle weights w_k of D_output.
        warmup_steps: training steps with L_ind and L_d off (not computed) before they ramp in, so the
            decoder first learns to reconstruct (0: from the start, the paper).
        ramp_steps: steps over which lambda_ind and lambda_d then rise linearly to their values.
        d_relative: False: L_d compares D_output with D_input as they are (the paper); True: each divided by
            its mean over the batch's pairs, so L_d asks the latent distances to be proportional to the input
            distances and leaves their scale free (D_input ~0.1 would otherwise hold every latent distance
            at ~0.1, less than the handle term alone, and squeeze the style to one point).
        ind: L_ind's strategy and samples.
        lambda_prior, prior_noise: with `network.prior`, the weight of its denoising loss and the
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
    handle_weight_init: float = 1.0
    warmup_steps: int = 0
    ramp_steps: int = 0
    d_relative: bool = False
    ind: IndependenceConfig = field(default_factory=IndependenceConfig)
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


def loss_config(values: dict | LossConfig | None) -> LossConfig:
    """LossConfig from a plain dict (missing keys take the defaults)."""
    cfg = values if isinstance(values, LossConfig) else structured_from_dict(LossConfig, values, "loss config")
    if cfg.clamp is not None and cfg.clamp <= 0:
        raise ValueError(f"loss config: clamp must be > 0 or None, got {cfg.clamp}")
    if cfg.warmup_steps < 0 or cfg.ramp_steps < 0:
        raise ValueError(
            f"loss config: warmup_steps and ramp_steps must be >= 0, got {cfg.warmup_steps}, {cfg.ramp_steps}"
        )
    if cfg.ind.points is not None and cfg.ind.points <= 0:
        raise ValueError(f"loss config: ind.points must be > 0 or None, got {cfg.ind.points}")
    if cfg.lambda_prior < 0 or cfg.prior_noise <= 0:
        raise ValueError(
            f"loss config: lambda_prior must be >= 0 and prior_noise > 0, got {cfg.lambda_prior}, {cfg.prior_noise}"
        )
    if cfg.ind.style_weight < 0:
        raise ValueError(f"loss config: ind.style_weight must be >= 0, got {cfg.ind.style_weight}")
    if cfg.ind.strategy not in IND_STRATEGIES:
        raise ValueError(f"loss config: ind.strategy must be one of {tuple(IND_STRATEGIES)}, got {cfg.ind.strategy!r}")
    return cfg


def optim_config(values: dict | OptimConfig | None) -> OptimConfig:
    """OptimConfig from a plain dict (missing keys take the defaults)."""
    cfg = values if isinstance(values, OptimConfig) else structured_from_dict(OptimConfig, values, "optim config")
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
