"""Structured experiment configuration: defaults <- the preset's files <- the preset's collection variants <-
the experiment YAML's own defaults and values <- `+file` arguments <- `key=value` overrides.

Every field is typed; an unknown key or a value of the wrong type fails at load time with the key, the
expected type, the nearest valid names and the file it came from. Presets, variants and studies are files
under `experiments/configs/` (experiments.presets); the files that made a config are listed in its
`composed_from`.
"""

from __future__ import annotations

import difflib
from dataclasses import dataclass, field, is_dataclass
from pathlib import Path
from typing import Any

from omegaconf import DictConfig, OmegaConf
from omegaconf.errors import ConfigKeyError, OmegaConfBaseException, ValidationError

from datamodules.config import AugmentConfig, DataConfig
from experiments.presets import CompositionError, compose, compose_preset, split_composition
from lightning_modules.config import LossConfig, NetworkConfig, OptimConfig
from lightning_modules.config_migration import migrate_config


@dataclass
class StageConfig:
    """How long and on what batches one training stage runs."""

    max_epochs: int = 100  # epochs of this stage's Trainer fit
    max_steps: int = -1  # optimiser steps cap (-1: only max_epochs counts)
    max_minutes: float | None = None  # wall-clock cap of the fit in minutes (None: no cap)
    batch_size: int = 16  # shapes per batch
    check_val_every_n_epoch: int = 10  # validation frequency in epochs
    optim: OptimConfig = field(default_factory=OptimConfig)  # optimiser of this stage
    ema_decay: float | None = (
        None  # exponential moving average of the weights with this decay per step, used for validation and saved as the stage's weights (None: off, the paper)
    )
    ema_start_step: int = (
        0  # optimiser step from which the average is taken (the weights before it are not averaged in)
    )
    refresh_batch_norm: bool = False  # recompute the module's batch-norm statistics (the style pool's) for the weights in place, from one pass over the training set, before every validation and at the end (False: the running averages of training, the paper)
    milestones_time_fraction: float | None = (
        None  # with max_minutes: once this fraction of the minutes has passed, the lr drop and the average's start still ahead move to the next step (None: steps only)
    )


@dataclass
class HandleEncoderStageConfig(StageConfig):
    """The handle encoder stage: a training stage with geometric augmentation of its batches."""

    augment: AugmentConfig = field(
        default_factory=AugmentConfig
    )  # translations, stretches, warps of the training clouds


@dataclass
class HandlesConfig:
    """How stage 3 places the canonical handles on every shape."""

    mirror_tolerance: float | None = (
        None  # take handles in mirror pairs about x = 0 when the mean shape is symmetric to within this distance (None: plain farthest point sampling, the paper)
    )
    placement: str = "decoded"  # "decoded": the canonicalizer's output points (paper); "surface": those clouds refined onto each shape's surface, the handles snapped to it
    refine_steps: int = 60  # "surface": Adam steps fitting each decoded cloud to its surface
    refine_smoothness: float = 3.0  # "surface": weight of the displacement's graph Laplacian (keeps the correspondence)
    refine_surface_points: int = 1024  # "surface": surface points per shape the clouds are fitted to


@dataclass
class TrainerConfig:
    """Lightning Trainer flags passed through to every stage."""

    accelerator: str = "cpu"  # "cpu", "gpu", "auto", ...
    devices: Any = 1  # number of devices or "auto"
    strategy: str = "auto"  # "auto", "ddp", "ddp_spawn", ...
    num_nodes: int = 1  # nodes for multi-node DDP
    precision: str = "32-true"  # "32-true", "bf16-mixed", "16-mixed", or "auto": bf16-mixed where the device does bf16 in hardware (CUDA, AVX512-BF16/AMX CPUs), else 32-true
    deterministic: bool = False  # torch deterministic algorithms and seeded workers
    log_every_n_steps: int = 10  # logging frequency in steps
    gradient_clip_val: float | None = None  # clip gradients by norm (None: off)
    num_threads: int = 0  # torch intra-op threads on CPU (0: leave torch's default)
    enable_progress_bar: bool = True  # rich progress bar per stage


@dataclass
class LoggerConfig:
    """Weights & Biases logging."""

    mode: str = "offline"  # "offline" (default, no account), "online", or "disabled"
    project: str = "latent-shape-edit"  # wandb project
    entity: str | None = None  # wandb entity (team or user), online only
    tags: list[str] = field(default_factory=list)  # extra tags for every stage's run
    group: str | None = None  # wandb group of every stage's run (None: the run name; sweeps set the sweep name)
    log_model: bool | None = (
        None  # log each training stage's final checkpoint (+ config.yaml) as a wandb model artifact (None: only when mode is online, since offline runs copy every checkpoint into wandb's staging folder)
    )


@dataclass
class CallbacksConfig:
    """Callbacks of the autoencoder stage."""

    mesh_every_n_epochs: int = 50  # mesh export frequency (and always at the end)
    mesh_resolution: int = 96  # marching-cubes grid points per axis for exported meshes
    mesh_level: float = 0.0  # marching-cubes level (paper: 0 to 0.05)
    n_mesh_shapes: int = 3  # validation shapes exported
    mesh_max_faces: int = 20000  # faces of the mesh copies logged to wandb (MeshLab quadric edge collapse; PLY files keep every face; 0: no decimation)
    projection_every_n_epochs: int = 50  # edit-projection check frequency
    n_projection_shapes: int = 4  # validation shapes in the edit-projection check
    segmentation_every_n_epochs: int = 0  # segmentation metrics frequency (0: only at the end)
    n_segmentation_shapes: int = 3  # labelled validation shapes scored
    segmentation_shifts: int = 128  # handle shifts per segmentation (paper: 1024)
    segmentation_points: int = 1024  # labelled surface points segmented per shape, drawn with the callback's seed (0: every one); the evaluation's count


@dataclass
class EvaluationConfig:
    """The evaluation stage at the end of a run."""

    n_shapes: int = 32  # held-out shapes scored (test split, capped)
    surface_points: int = 30000  # points per shape for reconstruction Chamfer (DeepSDF: 30k)
    mesh_resolution: int = 128  # marching-cubes grid for reconstructions
    mesh_level: float = 0.0  # marching-cubes level
    refine_steps: int = (
        0  # also score reconstructions from latents fitted to the shape's samples (ShapeEditor.refine; 0: off)
    )
    refine_lr: float = 0.005  # that fit's Adam learning rate
    refine_points: int = 4096  # near-surface and as many uniform samples it fits to
    n_noise_trials: int = 50  # noise re-projection trials (paper: 1000)
    n_edit_trials: int = 32  # random handle shift trials (edit_lost)
    segmentation_shapes: int = 8  # labelled held-out shapes segmented
    segmentation_shifts: int = 256  # handle shifts per segmentation (paper: 1024)
    edit_offset: float = 0.2  # outward move of the demo edit and the full-edit measure (normalised units)
    surface_follow_distance: float = 0.15  # handle move of the surface-follows-handle measure
    encoder_response_shapes: int = 8  # held-out shapes of the handle-encoder translation/stretch probe (0: off)
    # Protocol sizes below default to the cpu preset (sized for a whole evaluation in minutes on 2 CPU cores);
    # the paper's values are in brackets. 0 turns a protocol off.
    noise_amplitude: float = 0.03  # 1a: SDF noise U[-a, a] per sample (paper 0.03)
    uniqueness_group: int = 8  # 1b: shapes in the most- and in the least-unique group (paper 100)
    uniqueness_shifts: int = 10  # 1b: random handle shifts per shape (paper 10)
    uniqueness_shift: float = 0.1  # 1b: shift U[-s, s] per handle coordinate (paper 0.1)
    uniqueness_pool: int | None = None  # 1b: shapes ranked by uniqueness (None: the whole collection)
    uniqueness_paired_draws: bool = False  # 1b: the same shifts for every shape, so the groups differ by the model, not by their draws (False: each shape its own, the paper)
    cov_a: int = 4  # 2: shapes in A (paper 500); 0 disables COV/MMD
    cov_variations: int = 20  # 2: variations per A shape (paper 20)
    cov_rounds: int = 4  # 2: projection rounds per variation (paper 4)
    cov_b: int | None = 32  # 2: shapes in B, drawn from the rest (None: the whole rest, as the paper)
    cov_points: int = 4096  # 2: surface points per cloud (paper 4096)
    cov_mesh_resolution: int = 64  # 2: marching-cubes grid of the variations (paper 200)
    cov_rescale_points: int = 30000  # 2: larger count the 4096-point Chamfer is rescaled to (paper 100000; 0: off)
    cov_rescale_pairs: int = 3  # 2: ground-truth pairs the rescale coefficient is estimated on
    segmentation_points: int = 1024  # 3: surface points segmented per shape (paper: BAE-Net's points)
    segmentation_engine_to: str = "wing"  # 3: airplane engines merged into "wing" (BAE-Net) or "body"
    ablation_shapes: int = 4  # ablation measures: shapes probed (0: off)
    ablation_step: float = 0.02  # ablation measures: finite-difference latent step
    ablation_directions: int = 1  # ablation measures: random directions per handle
    ablation_topology_shapes: int = (
        8  # ablation measures: held-out shapes whose mesh topology is checked under small handle steps (0: off)
    )
    ablation_topology_steps: int = 4  # ablation measures: small handle steps per shape of that check
    ablation_swap_shapes: int | None = (
        None  # ablation measures: held-out shapes paired for the handle/style swaps (None: ablation_shapes)
    )
    ablation_style_shapes: int | None = (
        None  # ablation measures: held-out shapes warped with their handles (4 warps each) for the style's shift (None: ablation_shapes; 0: off)
    )
    saved_reconstructions: int = 4  # reconstructions written as PLY for the report


@dataclass
class ExperimentConfig:
    """One experiment: data, networks, stages, logging, evaluation."""

    name: str = "experiment"  # run name; the run folder is <runs_dir>/<name>
    runs_dir: str = "runs"  # parent folder of run folders
    preset: str = "cpu"  # a file of experiments/configs/presets/: paper, paper-small, cpu or tiny
    composed_from: list[str] = field(
        default_factory=list
    )  # the config files merged into this config, in order (set when loaded)
    ablation: str = "full"  # name of the ablation, a tag in wandb
    seed: int = 0  # global seed of every stage
    handles_file: str | None = None  # user-given handles (npz `handles (n_shapes,k,3)` or .npy): skips stage 2
    shared_run: str | None = None  # another run folder whose finished stages with the same config hash are reused
    data: DataConfig = field(default_factory=DataConfig)
    network: NetworkConfig = field(default_factory=NetworkConfig)
    losses: LossConfig = field(default_factory=LossConfig)
    canonicalizer: StageConfig = field(default_factory=StageConfig)
    handles: HandlesConfig = field(default_factory=HandlesConfig)
    handle_encoder: HandleEncoderStageConfig = field(default_factory=HandleEncoderStageConfig)
    autoencoder: StageConfig = field(default_factory=StageConfig)
    trainer: TrainerConfig = field(default_factory=TrainerConfig)
    logger: LoggerConfig = field(default_factory=LoggerConfig)
    callbacks: CallbacksConfig = field(default_factory=CallbacksConfig)
    evaluation: EvaluationConfig = field(default_factory=EvaluationConfig)


class ConfigError(ValueError):
    """A configuration that cannot be used, with the key and what is allowed."""


def _valid_keys(node: DictConfig, prefix: str = "") -> list[str]:
    keys = []
    for key, value in node.items_ex(resolve=False) if hasattr(node, "items_ex") else node.items():
        full = f"{prefix}{key}"
        keys.append(full)
        if isinstance(value, DictConfig) and value._is_none():  # an optional section that is off: its schema's keys
            ref = value._metadata.ref_type
            value = OmegaConf.structured(ref) if is_dataclass(ref) else None
        if isinstance(value, DictConfig):
            keys.extend(_valid_keys(value, full + "."))
    return keys


def _explain(exc: OmegaConfBaseException, schema: DictConfig, origin: str) -> ConfigError:
    key = getattr(exc, "full_key", None) or ""
    valid = _valid_keys(schema)
    if isinstance(exc, ConfigKeyError) or "not in struct" in str(exc) or "Key '" in str(exc):
        near = difflib.get_close_matches(key, valid, n=3, cutoff=0.5)
        if not near:
            leaf = key.split(".")[-1]
            near = [
                k
                for k in valid
                if k.split(".")[-1] in difflib.get_close_matches(leaf, [v.split(".")[-1] for v in valid], n=3)
            ]
        hint = f"; nearest valid names: {', '.join(near[:3])}" if near else ""
        return ConfigError(f"{origin}: unknown config key '{key}'{hint}")
    expected = ""
    try:
        parent, _, leaf = key.rpartition(".")
        node = OmegaConf.select(schema, parent) if parent else schema
        expected = type(node[leaf]).__name__ if node is not None and leaf in node else ""
        ref = OmegaConf.get_type(node, leaf) if node is not None and leaf in node else None
        if ref is not None:
            expected = getattr(ref, "__name__", str(ref))
    except Exception:  # the explanation must never hide the original error
        pass
    msg = str(exc).splitlines()[0]
    want = f" (expected {expected})" if expected else ""
    return ConfigError(f"{origin}: bad value for '{key}'{want}: {msg}")


def _merge(base: DictConfig, other: Any, origin: str) -> DictConfig:
    try:
        return OmegaConf.merge(base, other)
    except (ValidationError, ConfigKeyError, OmegaConfBaseException) as exc:
        raise _explain(exc, base, origin) from exc


def _read_experiment(yaml_path: str | Path | None) -> tuple[list[str], DictConfig]:
    """(its defaults list, its own values) of an experiment YAML; ConfigError naming the file."""
    if yaml_path is None:
        return [], OmegaConf.create()
    path = Path(yaml_path)
    if not path.is_file():
        raise ConfigError(f"experiment file not found: {path}")
    try:
        values = OmegaConf.to_container(OmegaConf.load(path))
    except Exception as exc:
        raise ConfigError(f"{path}: not valid YAML: {exc}") from exc
    if not isinstance(values, dict):
        raise ConfigError(f"{path}: expected a mapping at the top level")
    try:
        defaults, collections, own = split_composition(values, str(path))
    except CompositionError as exc:
        raise ConfigError(str(exc)) from exc
    if collections:
        raise ConfigError(f"{path}: 'collections' belongs in a preset file (experiments/configs/presets/)")
    own = migrate_config(own)  # a run's config.yaml from before the network's sections
    own.pop("composed_from", None)  # a saved run config's record of its own composition is rewritten below
    return defaults, OmegaConf.create(own)


def _expand(layers: list, references: list[str]) -> list:
    """`layers` followed by the layers of each referenced file (experiments.presets.compose) not already there."""
    out = list(layers)
    for reference in references:
        out += [layer for layer in compose(reference).layers if layer.name not in {x.name for x in out}]
    return out


def load_config(yaml_path: str | Path | None = None, overrides: list[str] | None = None) -> DictConfig:
    """Load an experiment: the structured defaults, then the preset's files (`preset=...` in the YAML or the
    overrides; experiments.presets), the preset's variants for the collection's `data.family`, the YAML's own
    `defaults` files and values, `+<file>` arguments (a config file name under experiments/configs/, e.g.
    `+studies/ladder`, or a path) and the `key=value` overrides, each over the one before.
    """
    schema = OmegaConf.structured(ExperimentConfig)
    defaults, file_cfg = _read_experiment(yaml_path)
    extra = [item[1:] for item in overrides or [] if item.startswith("+")]
    dotlist = [item for item in overrides or [] if not item.startswith("+")]
    for item in dotlist:
        if "=" not in item:
            raise ConfigError(f"override '{item}' is not of the form key=value (or +<config file>)")
    try:
        cli_cfg = OmegaConf.from_dotlist(dotlist)
    except Exception as exc:
        raise ConfigError(f"command-line overrides: {exc}") from exc
    # Validate keys and types of the YAML and the overrides before the preset is chosen from them.
    origin = str(yaml_path or "config")
    _merge(schema, file_cfg, origin)
    _merge(schema, cli_cfg, "command line")
    preset = (
        OmegaConf.select(cli_cfg, "preset", default=None)
        or OmegaConf.select(file_cfg, "preset", default=None)
        or schema.preset
    )
    family = (
        OmegaConf.select(cli_cfg, "data.family", default=None)
        or OmegaConf.select(file_cfg, "data.family", default=None)
        or schema.data.family
    )
    try:
        preset_part = compose_preset(str(preset))
        before = _expand(preset_part.layers, preset_part.collections.get(str(family), []) + defaults)
        after = _expand(before, extra)[len(before) :]
    except (CompositionError, ValueError) as exc:
        raise ConfigError(str(exc)) from exc
    cfg = schema
    for layer in before:
        cfg = _merge(cfg, layer.values, f"config file {layer.name}")
    cfg = _merge(cfg, file_cfg, origin)
    for layer in after:
        cfg = _merge(cfg, layer.values, f"config file {layer.name}")
    cfg = _merge(cfg, cli_cfg, "command line")
    cfg.composed_from = (
        [layer.name for layer in before] + ([origin] if yaml_path is not None else []) + [layer.name for layer in after]
    )
    validate(cfg)
    return cfg


def validate(cfg: DictConfig) -> None:
    """Checks that types alone cannot express; raise ConfigError naming the key."""
    choices = {
        "logger.mode": ("offline", "online", "disabled"),
        "data.source": ("procedural", "mesh_folder"),
        "handles.placement": ("decoded", "surface"),
    }
    for key, allowed in choices.items():
        value = OmegaConf.select(cfg, key)
        if value not in allowed:
            raise ConfigError(f"bad value for '{key}': {value!r}; allowed: {', '.join(allowed)}")
    positive = [
        "network.n_handles",
        "canonicalizer.batch_size",
        "handle_encoder.batch_size",
        "autoencoder.batch_size",
        "evaluation.surface_points",
        "evaluation.mesh_resolution",
        "callbacks.mesh_resolution",
    ]
    for key in positive:
        value = OmegaConf.select(cfg, key)
        if value is not None and value <= 0:
            raise ConfigError(f"bad value for '{key}': {value}; must be > 0")
    for stage in ("canonicalizer", "handle_encoder", "autoencoder"):
        decay = OmegaConf.select(cfg, f"{stage}.ema_decay")
        if decay is not None and not 0.0 < decay < 1.0:
            raise ConfigError(f"bad value for '{stage}.ema_decay': {decay}; must lie in (0, 1) or be null (off)")
        start = OmegaConf.select(cfg, f"{stage}.ema_start_step")
        if start < 0:
            raise ConfigError(f"bad value for '{stage}.ema_start_step': {start}; must be >= 0")
        fraction = OmegaConf.select(cfg, f"{stage}.milestones_time_fraction")
        if fraction is not None and not 0.0 < fraction < 1.0:
            raise ConfigError(
                f"bad value for '{stage}.milestones_time_fraction': {fraction}; must lie in (0, 1) or be null"
            )
        if fraction is not None and not OmegaConf.select(cfg, f"{stage}.max_minutes"):
            raise ConfigError(f"'{stage}.milestones_time_fraction' needs '{stage}.max_minutes' (a time-capped stage)")
    for key in ("callbacks.mesh_max_faces",):
        value = OmegaConf.select(cfg, key)
        if value is not None and value < 0:
            raise ConfigError(f"bad value for '{key}': {value}; must be >= 0 (0: off)")


def to_yaml(cfg: DictConfig) -> str:
    """Plain YAML of the resolved config (no Python objects)."""
    return OmegaConf.to_yaml(cfg, resolve=True)


def section(cfg: DictConfig, key: str) -> dict:
    """A config subtree as a plain dict (for LightningModule hyperparameters)."""
    return OmegaConf.to_container(OmegaConf.select(cfg, key), resolve=True)  # type: ignore[return-value]


def flatten(tree: Any, prefix: str = "") -> dict[str, Any]:
    """Nested dicts as one dict of dotted keys: {"a": {"b": 1}} -> {"a.b": 1} (under ``prefix``, if any)."""
    if isinstance(tree, dict):
        out: dict[str, Any] = {}
        for key, value in tree.items():
            out.update(flatten(value, f"{prefix}.{key}" if prefix else str(key)))
        return out
    return {prefix: tree}


def preset_config(name: str) -> dict:
    """The whole experiment config a preset gives (its files over the structured defaults), as a plain dict."""
    return OmegaConf.to_container(load_config(None, [f"preset={name}"]), resolve=True)


if __name__ == "__main__":  # `python -m experiments.config [preset]`: the preset's files and parameter counts
    import sys

    from lightning_modules.config import count_parameters, network_config

    preset = sys.argv[1] if len(sys.argv) > 1 else "paper"
    print(f"preset {preset}: " + " <- ".join(compose_preset(preset).files))
    for part, value in count_parameters(network_config(preset_config(preset)["network"])).items():
        print(f"{part:28s} {value:>12,d}")
