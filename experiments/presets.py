"""Presets, variants and studies as config files, composed in order (a defaults list, as Hydra has).

Every file lives under `experiments/configs/` and holds values laid out like the experiment config, plus two
optional keys of its own:

- `defaults`: files (names relative to `experiments/configs/`, without `.yaml`) merged in order before the
  file's own values; they may have defaults of their own.
- `collections` (presets only): `{data.family: [files]}`, variants applied for one collection after the preset
  and before the experiment YAML (chairs under the cpu preset).

The presets are `presets/<name>.yaml`: `paper` (every number the paper gives, for GPUs), `paper-small` (the
paper's method at sizes that train on 2 CPU cores), `cpu` (paper-small plus each departure as a named variant,
the ladder of docs/experiments/ladder.md) and `tiny` (tests). `python -m experiments.config <name>` prints a
preset's composition and its networks' parameter counts.
"""

from __future__ import annotations

import difflib
from dataclasses import dataclass, field
from pathlib import Path

import yaml

#: Where config files live; a reference "presets/cpu" names CONFIG_ROOT / "presets/cpu.yaml".
CONFIG_ROOT = Path(__file__).resolve().parent / "configs"
#: Keys a config file may hold beside the experiment config's own.
COMPOSITION_KEYS = ("defaults", "collections")


class CompositionError(ValueError):
    """A config file that cannot be found, read or composed; the message names the file."""


@dataclass
class Layer:
    """One file's own values (composition keys removed) and the name it was referenced by."""

    name: str
    values: dict


@dataclass
class Composition:
    """A file expanded: its layers in merge order (defaults first, each file once) and the collection variants
    its files declare ({family: [file references]}, later files' entries last)."""

    layers: list[Layer] = field(default_factory=list)
    collections: dict[str, list[str]] = field(default_factory=dict)

    @property
    def files(self) -> list[str]:
        return [layer.name for layer in self.layers]

    def merged(self) -> dict:
        """The layers' values deep-merged in order (mappings merge, everything else is replaced)."""
        out: dict = {}
        for layer in self.layers:
            deep_merge(out, layer.values)
        return out


def deep_merge(into: dict, other: dict) -> dict:
    """Merge `other` into `into` in place (nested mappings merge, lists and values replace) and return it."""
    for key, value in other.items():
        if isinstance(value, dict) and isinstance(into.get(key), dict):
            deep_merge(into[key], value)
        else:
            into[key] = value
    return into


def config_path(reference: str) -> Path:
    """The file a reference names: an existing path to a YAML file as it is, else `CONFIG_ROOT/<reference>.yaml`.
    CompositionError naming the reference and the nearest existing names when there is none."""
    given = Path(reference)
    if given.suffix in (".yaml", ".yml") and given.is_file():
        return given
    path = CONFIG_ROOT / f"{reference.removesuffix('.yaml')}.yaml"
    if path.is_file():
        return path
    known = available()
    near = difflib.get_close_matches(reference, known, n=3, cutoff=0.4)
    hint = f"; nearest: {', '.join(near)}" if near else f"; config files: {', '.join(known)}"
    raise CompositionError(f"no config file {reference!r} (looked for {path}){hint}")


def available(folder: str = "") -> list[str]:
    """References of every config file under CONFIG_ROOT (or one folder of it), sorted."""
    root = CONFIG_ROOT / folder
    return sorted(str(p.relative_to(CONFIG_ROOT).with_suffix("")) for p in root.rglob("*.yaml"))


def read_file(path: Path) -> dict:
    """A config file's top-level mapping (empty for an empty file); CompositionError naming the file otherwise."""
    try:
        values = yaml.safe_load(path.read_text()) or {}
    except (OSError, yaml.YAMLError) as exc:
        raise CompositionError(f"{path}: not readable as YAML: {exc}") from exc
    if not isinstance(values, dict):
        raise CompositionError(f"{path}: expected a mapping at the top level, got {type(values).__name__}")
    return values


def split_composition(values: dict, origin: str) -> tuple[list[str], dict[str, list[str]], dict]:
    """(defaults, collections, own values) of a file's mapping, with their types checked."""
    values = dict(values)
    defaults = values.pop("defaults", None) or []
    collections = values.pop("collections", None) or {}
    if not isinstance(defaults, list) or not all(isinstance(d, str) for d in defaults):
        raise CompositionError(f"{origin}: 'defaults' must be a list of config file names, got {defaults!r}")
    if not isinstance(collections, dict) or not all(
        isinstance(v, list) and all(isinstance(f, str) for f in v) for v in collections.values()
    ):
        raise CompositionError(
            f"{origin}: 'collections' must map a data.family to a list of config file names, got {collections!r}"
        )
    return defaults, {str(k): list(v) for k, v in collections.items()}, values


def compose(reference: str, _chain: tuple[str, ...] = ()) -> Composition:
    """Expand a config file: its defaults (recursively, in order), then its own values. A file reached twice
    is merged once, where it is first reached; a cycle is a CompositionError naming the chain."""
    if reference in _chain:
        raise CompositionError(f"config files include each other: {' -> '.join(_chain + (reference,))}")
    path = config_path(reference)
    defaults, collections, own = split_composition(read_file(path), str(path))
    out = Composition()
    for default in defaults:
        part = compose(default, _chain + (reference,))
        for layer in part.layers:
            if layer.name not in out.files:
                out.layers.append(layer)
        for family, files in part.collections.items():
            out.collections.setdefault(family, []).extend(f for f in files if f not in out.collections.get(family, []))
    out.layers.append(Layer(reference, own))
    for family, files in collections.items():
        out.collections.setdefault(family, []).extend(f for f in files if f not in out.collections.get(family, []))
    return out


PRESET_NAMES = tuple(name.split("/", 1)[1] for name in available("presets"))


def preset_reference(name: str) -> str:
    """ "presets/<name>" for a preset name; ValueError naming the presets there are when it is unknown."""
    if name not in PRESET_NAMES:
        raise ValueError(f"unknown preset {name!r}; available: {', '.join(PRESET_NAMES)}")
    return f"presets/{name}"


def compose_preset(name: str) -> Composition:
    """The preset's composition (ValueError for an unknown name)."""
    return compose(preset_reference(name))


def preset_overrides(name: str) -> dict:
    """The nested dict a preset merges over the structured defaults (its files merged in order)."""
    return compose_preset(name).merged()


def ladder(name: str = "cpu") -> list[str]:
    """The rows of the ladder to a preset: its first default (the faithful base) and then each further default,
    one switch per row; the last row is the preset itself."""
    path = config_path(preset_reference(name))
    defaults, _, _ = split_composition(read_file(path), str(path))
    if not defaults:
        raise ValueError(f"preset {name!r} has no defaults list, so no ladder")
    return defaults
