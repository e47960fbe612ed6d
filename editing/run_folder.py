"""The layout of a run folder and the reuse of another run's stages: the one module that knows both.

    <run>/config.yaml            the resolved config of the last `train` (plain OmegaConf YAML)
    <run>/stage_keys.json        {stage: config hash} for that config, written beside config.yaml
    <run>/<stage>/stage.json     {"key", "status": "running" | "done", "started", "finished", "seconds",
                                  "sections", "metrics"}
    <run>/<stage>/<artifact>     the file the stage leaves for the next ones (e.g. autoencoder.ckpt)

A stage the run reused from its config's ``shared_run`` lives in that run's folder instead, and counts only
when it finished there with the same config hash as this run's (and left its artifact): the runner reuses it
on that condition, and the editing API reads it on the same one. A shared run may itself have reused the
stage from its own ``shared_run``: the lookup follows that chain (`shared_runs`). Runs written before
`stage_keys.json` existed carry no hashes of their own; their shared stages are read as they are.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from omegaconf import OmegaConf

from geometry.io import atomic_write_bytes, atomic_write_json
from lightning_modules.config_migration import migrate_config

CONFIG_FILE = "config.yaml"
KEYS_FILE = "stage_keys.json"
STATE_FILE = "stage.json"


class SharedStageMismatch(ValueError):
    """A stage of the shared run finished with a config hash other than this run's."""


def read_state(stage_dir: Path) -> dict | None:
    """A stage folder's stage.json, or None when it is missing or torn (the stage did not finish)."""
    path = Path(stage_dir) / STATE_FILE
    if not path.is_file():
        return None
    try:
        return json.loads(path.read_text())
    except (OSError, json.JSONDecodeError):
        return None


def is_done(state: dict | None, key: str) -> bool:
    """Whether a stage state says: finished with config hash `key`."""
    return bool(state and state.get("status") == "done" and state.get("key") == key)


def shared_runs(shared_run: Any) -> list[Path]:
    """`shared_run` and, in turn, the run each one's config.yaml names as its own ``shared_run`` (an ablation
    run shares the full run's stages, which the full run took from `make train-airplanes`' run), nearest
    first, each run once; [] for None."""
    chain: list[Path] = []
    seen: set[Path] = set()
    current = shared_run
    while current:
        path = Path(str(current))
        if path.resolve() in seen:  # two runs naming each other
            break
        seen.add(path.resolve())
        chain.append(path)
        current = read_config_value(path, "shared_run")
    return chain


def shared_stage_dir(shared_run: Any, stage: str, key: str, artifact: str | None) -> Path | None:
    """The folder of `stage` in the nearest run of `shared_runs(shared_run)` where it finished with config
    hash `key` and holds `artifact` (None: the stage leaves none); else None."""
    for run in shared_runs(shared_run):
        folder = run / stage
        if is_done(read_state(folder), key) and (artifact is None or (folder / artifact).is_file()):
            return folder
    return None


def write_run_record(run_dir: Path, config_yaml: str, keys: dict[str, str]) -> None:
    """Write a run's config.yaml and the config hash of each of its stages."""
    run_dir = Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    atomic_write_bytes(run_dir / CONFIG_FILE, config_yaml.encode())
    atomic_write_json(run_dir / KEYS_FILE, dict(keys))


def read_keys(run_dir: Path) -> dict[str, str] | None:
    """The stage hashes recorded beside a run's config.yaml; None for a run that has none (older runs)."""
    path = Path(run_dir) / KEYS_FILE
    if not path.is_file():
        return None
    try:
        keys = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise ValueError(f"{path} is not readable JSON ({exc}); rerun `shape-edit train` to rewrite it") from None
    if not isinstance(keys, dict):
        raise ValueError(f"{path} must hold a JSON object {{stage: config hash}}, got {type(keys).__name__}")
    return {str(k): str(v) for k, v in keys.items()}


def read_config_value(run_dir: Path, key: str, default: Any = None) -> Any:
    """One dotted key of a run's config.yaml (`default` when the file or the key is missing)."""
    config = Path(run_dir) / CONFIG_FILE
    if not config.is_file():
        return default
    saved = migrate_config(OmegaConf.to_container(OmegaConf.load(config)))  # older runs' flat network keys
    return OmegaConf.select(OmegaConf.create(saved), key, default=default)


def stage_file(run_dir: Path, stage: str, name: str) -> Path:
    """Where a run's file `<stage>/<name>` is: in the run's own stage folder, else in the stage folder of
    the nearest run of its config's ``shared_run`` chain (`shared_runs`) that has it, the run having reused
    that stage; `run_dir/<stage>/<name>` (missing) when none has it.

    Raises SharedStageMismatch (a ValueError) naming both hashes when the shared run's stage finished with a
    config hash other than the one this run records for it (the runner would not have reused it either).
    """
    run_dir = Path(run_dir)
    own = run_dir / stage / name
    if own.is_file():
        return own
    chain = shared_runs(read_config_value(run_dir, "shared_run"))
    holders = [run / stage for run in chain if (run / stage / name).is_file()]
    if not holders:
        return own
    keys = read_keys(run_dir)
    if keys is None or stage not in keys:
        return holders[0] / name
    for folder in holders:  # the nearest one made with this run's config, as the runner reused it
        if is_done(read_state(folder), keys[stage]):
            return folder / name
    folder = holders[0]
    state = read_state(folder)
    found = state.get("key") if state else None
    raise SharedStageMismatch(
        f"run {run_dir} records config hash {keys[stage]} for stage {stage}, but {folder / STATE_FILE} "
        f"{'has hash ' + str(found) if found else 'does not say it finished'}: the shared run's {stage} was "
        f"made with another config; rerun `shape-edit train` for {run_dir} to train its own {stage}"
    )


def collection_root(run_dir: Path, collection_json: Path) -> Path:
    """The collection folder named by a run's `prepare/collection.json` ({"root": path}); a relative root
    that does not exist as given is read relative to the run folder (a run folder moved with its cache).

    Raises ValueError when the file is not such an object, FileNotFoundError when the root is missing.
    """
    try:
        root = json.loads(Path(collection_json).read_text())["root"]
    except (json.JSONDecodeError, KeyError, TypeError) as exc:
        raise ValueError(f"{collection_json} is not a JSON object with a 'root' entry: {exc}") from exc
    root_path = Path(root)
    if not root_path.is_absolute() and not root_path.exists():
        root_path = Path(run_dir) / root_path
    if not root_path.exists():
        raise FileNotFoundError(f"collection root {root} named in {collection_json} does not exist")
    return root_path
