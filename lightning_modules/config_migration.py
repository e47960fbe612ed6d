"""Saved configs of runs before the network's sections: flat `network` and `losses` keys rewritten nested.

Run folders (`config.yaml`, `stage.json`) and checkpoints (their hyper-parameters) written before
NetworkConfig had one section per network hold flat keys (`decoder_width`, `decoder_handle_warp`,
`handle_refine_rounds`, `losses.ind_points`, ...). `migrate_config` is the one place that knows them: every
reader of a saved config or of a checkpoint's hyper-parameters passes it through, so old runs load, resume and
evaluate as before. A flag that switched a component on becomes that component's section; off, its null.
"""

from __future__ import annotations

import copy
from collections.abc import Mapping
from typing import Any

#: Flat NetworkConfig field -> its dotted key now (the flags that switch components are handled apart).
NETWORK_RENAMES = {
    "handle_head_widths": "handle_encoder.head_widths",
    "style_head_widths": "style_encoder.head_widths",
    "shared_style_trunk": "style_encoder.shared_trunk",
    "style_dim": "style_encoder.style_dim",
    "residual_dim": "style_encoder.residual_dim",
    "style_pool_batch_norm": "style_encoder.pool_batch_norm",
    "decoder_width": "decoder.width",
    "decoder_depth": "decoder.depth",
    "decoder_skip_layers": "decoder.skip_layers",
    "decoder_init": "decoder.init",
    "canonicalizer_points": "canonicalizer.points",
    "canonicalizer_embed_widths": "canonicalizer.embed_widths",
    "canonicalizer_encoder_widths": "canonicalizer.encoder_widths",
    "canonicalizer_decoder_widths": "canonicalizer.decoder_widths",
}
#: Flat fields of the components that are sections now: {switch field: (section, {flat field: section key})}.
#: A switch that is off (False, 0, "absolute", []) makes the section null.
NETWORK_SWITCHES = {
    "handle_encoder_frame": (
        "handle_encoder.wrappers.centroid_frame",
        {"handle_frame_temperature": "temperature"},
    ),
    "handle_refine_rounds": (
        "handle_encoder.wrappers.refiner",
        {
            "handle_refine_rounds": "rounds",
            "handle_refine_widths": "widths",
            "handle_refine_radius": "radius",
            "handle_refine_neighbours": "neighbours",
        },
    ),
    "decoder_handle_warp": (
        "decoder.inputs.warp",
        {"decoder_warp_sigma": "sigma", "decoder_handle_input": "handle_input"},
    ),
    "decoder_fourier_bands": ("decoder.inputs.fourier", {"decoder_fourier_bands": "bands"}),
    "handle_prior_widths": ("prior", {"handle_prior_widths": "widths"}),
}
#: Flat LossConfig field -> its dotted key now.
LOSS_RENAMES = {
    "ind_points": "ind.points",
    "ind_matched_targets": "ind.matched_targets",
    "ind_style_weight": "ind.style_weight",
    "ind_trains": "ind.strategy",
}
#: Old values of `ind_trains` -> the strategy's name.
IND_TRAINS = {"all": "paper", "decoder": "decoder_only"}
#: Every flat key that no longer exists (`embed_widths` fed both encoders; it goes to both sections).
FLAT_NETWORK_KEYS = frozenset(
    {"embed_widths", *NETWORK_RENAMES, *NETWORK_SWITCHES, *(k for _, fs in NETWORK_SWITCHES.values() for k in fs)}
)


def _put(tree: dict, dotted: str, value: Any) -> None:
    *parents, leaf = dotted.split(".")
    for key in parents:
        node = tree.get(key)
        if not isinstance(node, dict):
            node = tree[key] = {}
        tree = node
    tree[leaf] = value


def _switched_on(field: str, value: Any) -> bool:
    if field == "handle_encoder_frame":
        return value == "surface_centroid"
    return bool(value)


def _merge(into: dict, other: Mapping) -> dict:
    for key, value in other.items():
        if isinstance(value, Mapping) and isinstance(into.get(key), dict):
            _merge(into[key], value)
        else:
            into[key] = copy.deepcopy(value)
    return into


def is_flat_network(network: Any) -> bool:
    """Whether a `network` mapping holds keys of the flat layout."""
    return isinstance(network, Mapping) and any(key in FLAT_NETWORK_KEYS for key in network)


def is_flat_part(values: Any) -> bool:
    """Whether a mapping of some NetworkConfig fields (a stage's recorded part) is of the flat layout: it holds a
    flat key that no section has (`embed_widths` is a key of the encoders' sections too)."""
    return isinstance(values, Mapping) and any(key in FLAT_NETWORK_KEYS - {"embed_widths"} for key in values)


def migrate_network(network: Mapping) -> dict:
    """A `network` mapping with the flat keys rewritten into the sections (keys already nested kept, over them);
    only the keys it holds (a partial mapping stays partial)."""
    flat = {k: v for k, v in network.items() if k in FLAT_NETWORK_KEYS}
    out: dict = {}
    if "embed_widths" in flat:
        _put(out, "handle_encoder.embed_widths", copy.deepcopy(flat["embed_widths"]))
        _put(out, "style_encoder.embed_widths", copy.deepcopy(flat["embed_widths"]))
    for old, new in NETWORK_RENAMES.items():
        if old in flat:
            _put(out, new, copy.deepcopy(flat[old]))
    for switch, (section, members) in NETWORK_SWITCHES.items():
        if switch not in flat:
            continue
        if not _switched_on(switch, flat[switch]):
            _put(out, section, None)
            continue
        values = {key: copy.deepcopy(flat[old]) for old, key in members.items() if old in flat}
        _put(out, section, values)
    return _merge(out, {k: v for k, v in network.items() if k not in FLAT_NETWORK_KEYS})


def migrate_losses(losses: Mapping) -> dict:
    """A `losses` mapping with the flat L_ind keys rewritten into `ind` (keys already nested kept, over them)."""
    out: dict = {}
    for old, new in LOSS_RENAMES.items():
        if old in losses:
            value = losses[old]
            _put(out, new, IND_TRAINS.get(value, value) if old == "ind_trains" else value)
    return _merge(out, {k: v for k, v in losses.items() if k not in LOSS_RENAMES})


def migrate_config(tree: Mapping | None) -> dict:
    """A saved config or a checkpoint's hyper-parameters (a mapping whose `network` and `losses`, where present,
    may be flat) with both nested; a config already nested comes back equal. A plain dict, a copy."""
    out = {k: copy.deepcopy(v) for k, v in (tree or {}).items()}
    if is_flat_network(out.get("network")):
        out["network"] = migrate_network(out["network"])
    losses = out.get("losses")
    if isinstance(losses, Mapping) and any(key in LOSS_RENAMES for key in losses):
        out["losses"] = migrate_losses(losses)
    return out
