"""The network configuration: one typed section per network (plain dataclasses, OmegaConf structured configs).

The defaults are the paper's method at the paper's sizes (Appendix A). Each section keys one stage of the runner
(its config hash, experiments/stages.py's STAGE_REGISTRY): `network.negative_slope` and `network.canonicalizer`
the canonicalizer (stage 2), `network.n_handles` the handles (stage 3), `network.handle_encoder` the handle encoder
(stage 4), `network.style_encoder`, `network.decoder` and `network.prior` the style/residual autoencoder (stage 5);
a change reruns that stage and the stages after it. The style and residual encoders share one embedding AND one
512-256 trunk followed by two linear output layers ("one joint [encoder] for style and residual", Appendix A):
the reading whose parameter count is nearest the paper's 4.5M (`python -m experiments.config paper`).

Components beyond the paper are picked by name (lightning_modules/components/registry.py): a section under
`network.decoder.inputs` or `network.handle_encoder.wrappers` set to a mapping turns its component on, null (the
default, the paper) leaves it out. Sections are mappings, not lists, so that variant files compose: each one
sets its own component, whatever the others set.
"""

from dataclasses import dataclass, field

from omegaconf import OmegaConf
from omegaconf.errors import OmegaConfBaseException

from lightning_modules.components.decoder import DECODER_INITS


@dataclass
class CanonicalizerNetConfig:
    """The canonicalizer's point-cloud autoencoder (keys stage 2).

    Fields:
        points: number of points P the canonicalizer outputs.
        embed_widths: PointNet widths of the canonicalizer (3D input).
        encoder_widths: linear layers from the embedding to the code (last = code size).
        decoder_widths: hidden linear layers from the code to the 3P output layer.
    """

    points: int = 2048
    embed_widths: list[int] = field(default_factory=lambda: [64, 128, 1024])
    encoder_widths: list[int] = field(default_factory=lambda: [512, 256, 256])
    decoder_widths: list[int] = field(default_factory=lambda: [256, 512])


@dataclass
class CentroidFrameConfig:
    """The handle encoder reads the samples relative to their near-surface centroid and adds it back to the handles
    (`CentroidFrame`, beyond the paper, whose MLP outputs absolute coordinates).

    Fields:
        temperature: softmax temperature (distance units) of that centroid's weights.
    """

    temperature: float = 0.05


@dataclass
class RefinerConfig:
    """Rounds of per-handle corrections read from each handle's neighbourhood (`LocalHandleRefiner`, beyond the paper).

    Fields:
        rounds: refinements in sequence, each from the previous handles, with the same weights (>= 1).
        widths: the refiner's per-point widths (its head has one hidden layer of the last).
        radius: the neighbourhood's length scale (normalised units): coordinates are divided by it and the pooling
            weights are a Gaussian of that width.
        neighbours: samples per handle the refiner reads (the nearest ones).
    """

    rounds: int = 1
    widths: list[int] = field(default_factory=lambda: [32, 64])
    radius: float = 0.4
    neighbours: int = 128


@dataclass
class HandleEncoderWrappersConfig:
    """What wraps the handle encoder's reading, by name (`HANDLE_ENCODER_WRAPPERS`, applied innermost first in this
    order); null: not used (the paper).

    Fields:
        centroid_frame: the samples read relative to their near-surface centroid (`CentroidFrame`).
        refiner: per-handle corrections from each handle's neighbourhood (`LocalHandleRefiner`).
    """

    centroid_frame: CentroidFrameConfig | None = None
    refiner: RefinerConfig | None = None


@dataclass
class HandleEncoderConfig:
    """The handle encoder f_H (keys stage 4).

    Fields:
        embed_widths: PointNet per-point widths of its 4D (xyz + distance) embedding; the embedding vector is
            max-pool ++ avg-pool, i.e. 2 * embed_widths[-1] long.
        head_widths: hidden widths of its MLP (then a linear layer to 3k).
        wrappers: the wrappers of its reading, by name.
    """

    embed_widths: list[int] = field(default_factory=lambda: [64, 128, 1024])
    head_widths: list[int] = field(default_factory=lambda: [512, 256])
    wrappers: HandleEncoderWrappersConfig = field(default_factory=HandleEncoderWrappersConfig)


@dataclass
class StyleEncoderConfig:
    """The style/residual encoders f_S and f_R, one shared embedding (keys stage 5).

    Fields:
        embed_widths: PointNet per-point widths of their shared 4D embedding (max-pool ++ avg-pool).
        head_widths: hidden widths of the style/residual MLP.
        shared_trunk: True: style and residual share the hidden MLP and get two linear output layers; False: two
            separate MLPs on the shared embedding.
        style_dim: style vector size S.
        residual_dim: residual vector size R (0: no residual head).
        pool_batch_norm: batch-normalise the pooled embedding (running statistics at evaluation), so the style differs
            between shapes from the first step (beyond the paper, whose Appendix A names no normalisation).
    """

    embed_widths: list[int] = field(default_factory=lambda: [64, 128, 1024])
    head_widths: list[int] = field(default_factory=lambda: [512, 256])
    shared_trunk: bool = True
    style_dim: int = 200
    residual_dim: int = 200
    pool_batch_norm: bool = False


@dataclass
class WarpConfig:
    """Query points warped into the reference handles' frame before the decoder MLP (`QueryWarp`, beyond the paper: a
    moved handle moves the surface near it by construction).

    Fields:
        sigma: initial width of the warp's blend weights (learned).
        handle_input: False keeps the handles out of the MLP's input (they act only through the warp; beyond the
            paper). True: the MLP reads them too (the paper's decoder input).
    """

    sigma: float = 0.3
    handle_input: bool = True


@dataclass
class FourierConfig:
    """sin/cos features of the (warped) query point that the decoder MLP reads beside it (`FourierFeatures`, beyond
    the paper, whose MLP reads the point alone).

    Fields:
        bands: octaves F: [x, sin(2^f pi x), cos(2^f pi x) for f < F], 3 + 6F numbers.
    """

    bands: int = 4


@dataclass
class DecoderInputsConfig:
    """What the decoder reads of a query point, by name (`DECODER_INPUTS`, applied in this order); null: not used
    (the paper: the point itself).

    Fields:
        warp: the handle warp of the query point (`QueryWarp`).
        fourier: Fourier features of the (warped) point (`FourierFeatures`).
    """

    warp: WarpConfig | None = None
    fourier: FourierConfig | None = None


@dataclass
class DecoderConfig:
    """The DeepSDF-style decoder g(handles, style, xyz) (keys stage 5).

    Fields:
        width: width of every hidden decoder layer.
        depth: number of hidden decoder layers (the output layer width -> 1 comes on top).
        skip_layers: 0-based indices of hidden layers whose input is concatenated with the full decoder input (latent
            ++ xyz) again; the paper's "5th layer" is index 4.
        init: "default" (PyTorch's nn.Linear init, the paper names none) or "geometric" (beyond the paper: the SAL/IGR
            initialisation, so the untrained decoder is the SDF of a sphere and its hidden activations keep their scale
            through the layers; the latent and Fourier columns start at zero).
        inputs: what the decoder reads of a query point, by name.
    """

    width: int = 512
    depth: int = 8
    skip_layers: list[int] = field(default_factory=lambda: [4])
    init: str = "default"
    inputs: DecoderInputsConfig = field(default_factory=DecoderInputsConfig)


@dataclass
class HandlePriorConfig:
    """A learned prior over handle sets that the decoder reads the handles through (`HandlePrior`, beyond the paper),
    trained as a denoiser of the collection's handle sets (`losses.lambda_prior`, `losses.prior_noise`).

    Fields:
        widths: hidden widths of its MLP.
    """

    widths: list[int] = field(default_factory=lambda: [128, 128])


@dataclass
class NetworkConfig:
    """Widths, depths, sizes and components of every network, one section per network (the module docstring says
    which stage each keys).

    Fields:
        n_handles: number of handles k (the handle encoder outputs k x 3; keys stage 3).
        negative_slope: LeakyReLU slope of every network (keys stage 2, so every network after it).
        canonicalizer: the canonicalizer's point-cloud autoencoder.
        handle_encoder: the handle encoder f_H.
        style_encoder: the style/residual encoders.
        decoder: the SDF decoder.
        prior: the learned handle prior the decoder reads the handles through (null: none, the paper).
    """

    n_handles: int = 8
    negative_slope: float = 0.01
    canonicalizer: CanonicalizerNetConfig = field(default_factory=CanonicalizerNetConfig)
    handle_encoder: HandleEncoderConfig = field(default_factory=HandleEncoderConfig)
    style_encoder: StyleEncoderConfig = field(default_factory=StyleEncoderConfig)
    decoder: DecoderConfig = field(default_factory=DecoderConfig)
    prior: HandlePriorConfig | None = None


def structured_from_dict(cls: type, values, what: str):
    """Dataclass `cls` (nested sections too) from a plain dict or DictConfig, missing keys at their defaults;
    ValueError naming an unknown key or a value of the wrong type."""
    try:
        return OmegaConf.to_object(OmegaConf.merge(OmegaConf.structured(cls), values or {}))
    except OmegaConfBaseException as exc:
        raise ValueError(f"{what}: {str(exc).splitlines()[0]} (key '{getattr(exc, 'full_key', '')}')") from exc


def _check(ok: bool, message: str) -> None:
    if not ok:
        raise ValueError(f"network config: {message}")


def network_config(values: "dict | NetworkConfig | None") -> NetworkConfig:
    """NetworkConfig from a plain dict of its nested sections (missing keys take the defaults) with sanity checks.

    Flat dicts of runs before the sections go through `lightning_modules.config_migration.migrate_config` first."""
    cfg = values if isinstance(values, NetworkConfig) else structured_from_dict(NetworkConfig, values, "network config")
    _check(cfg.n_handles > 0, f"n_handles must be > 0, got {cfg.n_handles}")
    style, dec = cfg.style_encoder, cfg.decoder
    _check(
        style.style_dim > 0 and style.residual_dim >= 0,
        f"style_encoder.style_dim must be > 0 and residual_dim >= 0, got {style.style_dim}, {style.residual_dim}",
    )
    _check(dec.depth >= 1 and dec.width >= 1, f"decoder.depth/width must be >= 1, got {dec.depth}, {dec.width}")
    for s in dec.skip_layers:
        _check(1 <= s < dec.depth, f"decoder.skip_layers entry {s} must lie in [1, decoder.depth={dec.depth})")
    for name, widths in (
        ("handle_encoder.embed_widths", cfg.handle_encoder.embed_widths),
        ("style_encoder.embed_widths", style.embed_widths),
        ("canonicalizer.embed_widths", cfg.canonicalizer.embed_widths),
        ("canonicalizer.encoder_widths", cfg.canonicalizer.encoder_widths),
    ):
        _check(len(widths) > 0, f"{name} must not be empty")
    _check(dec.init in DECODER_INITS, f"decoder.init must be one of {DECODER_INITS}, got {dec.init!r}")
    _check(cfg.canonicalizer.points > 0, f"canonicalizer.points must be > 0, got {cfg.canonicalizer.points}")
    refiner = cfg.handle_encoder.wrappers.refiner
    if refiner is not None:
        _check(
            refiner.rounds >= 1 and refiner.neighbours >= 1 and refiner.radius > 0 and len(refiner.widths) > 0,
            "handle_encoder.wrappers.refiner needs rounds >= 1, neighbours >= 1, radius > 0 and widths, got "
            f"{refiner.rounds}, {refiner.neighbours}, {refiner.radius}, {refiner.widths}",
        )
    if dec.inputs.fourier is not None:
        _check(
            dec.inputs.fourier.bands >= 1, f"decoder.inputs.fourier.bands must be >= 1, got {dec.inputs.fourier.bands}"
        )
    if cfg.prior is not None:
        _check(len(cfg.prior.widths) > 0, "prior.widths must not be empty (prior: null for no prior)")
    return cfg
