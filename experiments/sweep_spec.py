"""The sweep spec: a W&B sweep YAML read and checked, and the trials it asks for.

A spec is a W&B sweep configuration (https://docs.wandb.ai/guides/sweeps/define-sweep-configuration):

    name: airplanes-lambdas
    method: grid                      # grid | random
    metric: {name: eval/recon_chamfer_x100, goal: minimize}
    run_cap: 4
    parameters:
      losses.lambda_d: {values: [10, 100]}
      losses.lambda_ind: {values: [10, 100]}
      autoencoder.max_minutes: {value: 6}          # fixed for every trial
    command: [${env}, ${interpreter}, -m, experiments.cli, sweep, --trial, experiments/sweeps/airplanes_lambdas.yaml,
              experiments/airplanes.yaml, ${args_no_hyphens}]

The experiment YAML is the item of `command` that ends in .yaml/.yml and is not the spec itself (so a
`command: [..., shape-edit, train, experiments/airplanes.yaml, ${args_no_hyphens}]` spec works too).

`load_sweep_spec` reads and checks a spec, `generate_trials` draws its trials (the grid as a cartesian product
in the spec's order, or seeded random draws of W&B's distributions) and `trial_name` names a trial's run
folder by its parameters; `experiments/sweep.py` runs them.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

METHODS = ("grid", "random")


@dataclass
class SweepSpec:
    """A parsed W&B sweep spec.

    swept: parameter -> W&B parameter dict (values | distribution/min/max | ...), in the spec's order.
    fixed: parameter -> value for `value:` parameters (passed to every trial).
    """

    path: Path
    name: str
    method: str
    metric_name: str
    goal: str
    run_cap: int | None
    swept: dict[str, dict]
    fixed: dict[str, Any]
    experiment: Path
    command: list[str] = field(default_factory=list)

    @property
    def metric_key(self) -> str:
        """The metric's key in metrics.json (W&B logs it with the `eval/` prefix)."""
        return self.metric_name.split("/", 1)[1] if self.metric_name.startswith("eval/") else self.metric_name


def format_value(value: Any) -> str:
    if isinstance(value, bool):
        return str(value).lower()
    if value is None:
        return "null"
    if isinstance(value, (list, tuple)):
        return "[" + ",".join(format_value(v) for v in value) + "]"
    if isinstance(value, dict):  # a group of keys swept together, e.g. `losses: {lambda_d: 3.0}`
        return "{" + ", ".join(f"{k}: {format_value(v)}" for k, v in value.items()) + "}"
    return str(value)


def _check_parameter(spec_path: Path, key: str, p: Any) -> None:
    if not isinstance(p, dict):
        raise ValueError(f"{spec_path}: parameter {key!r} must be a mapping (values:, value:, or min:/max:), got {p!r}")
    if "values" in p:
        if not isinstance(p["values"], list) or not p["values"]:
            raise ValueError(f"{spec_path}: parameter {key!r}: 'values' must be a non-empty list, got {p['values']!r}")
    elif "value" in p:
        pass
    elif "min" in p and "max" in p:
        if not p["min"] < p["max"]:
            raise ValueError(f"{spec_path}: parameter {key!r}: min {p['min']} must be < max {p['max']}")
    elif p.get("distribution") in ("normal", "log_normal", "q_normal", "q_log_normal"):
        pass
    else:
        raise ValueError(f"{spec_path}: parameter {key!r} needs 'values', 'value' or 'min'/'max', got keys {sorted(p)}")


def load_sweep_spec(path: str | Path) -> SweepSpec:
    """Parse and check a W&B sweep YAML; raises FileNotFoundError/ValueError naming the file and the key."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"sweep spec not found: {path}")
    try:
        raw = yaml.safe_load(path.read_text())
    except yaml.YAMLError as exc:
        raise ValueError(f"{path}: not valid YAML: {exc}") from exc
    if not isinstance(raw, dict):
        raise ValueError(f"{path}: expected a mapping at the top level")
    method = raw.get("method")
    if method not in METHODS:
        raise ValueError(f"{path}: 'method' must be one of {', '.join(METHODS)} for local runs, got {method!r}")
    metric = raw.get("metric") or {}
    if not isinstance(metric, dict) or not metric.get("name"):
        raise ValueError(f"{path}: 'metric' must be a mapping with a 'name' (and 'goal'), got {metric!r}")
    goal = metric.get("goal", "minimize")
    if goal not in ("minimize", "maximize"):
        raise ValueError(f"{path}: metric.goal must be 'minimize' or 'maximize', got {goal!r}")
    params = raw.get("parameters")
    if not isinstance(params, dict) or not params:
        raise ValueError(f"{path}: 'parameters' must be a non-empty mapping of config keys")
    swept, fixed = {}, {}
    for key, p in params.items():
        _check_parameter(path, key, p)
        if "value" in p and "values" not in p:
            fixed[key] = p["value"]
        else:
            swept[key] = dict(p)
    run_cap = raw.get("run_cap")
    if run_cap is not None and (not isinstance(run_cap, int) or run_cap < 1):
        raise ValueError(f"{path}: run_cap must be a positive integer, got {run_cap!r}")
    if method == "random" and run_cap is None:
        raise ValueError(f"{path}: a random sweep needs run_cap (the number of trials) to run locally")
    if method == "grid":
        bad = [k for k, p in swept.items() if "values" not in p]
        if bad:
            raise ValueError(f"{path}: a grid sweep needs 'values' lists; parameters {bad} have distributions")
    command = [str(c) for c in raw.get("command") or []]
    experiment = _experiment_from_command(path, command)
    return SweepSpec(
        path=path,
        name=str(raw.get("name") or path.stem),
        method=method,
        metric_name=str(metric["name"]),
        goal=goal,
        run_cap=run_cap,
        swept=swept,
        fixed=fixed,
        experiment=experiment,
        command=command,
    )


def _experiment_from_command(spec_path: Path, command: list[str]) -> Path:
    own = spec_path.resolve()
    for item in command:
        if item.endswith((".yaml", ".yml")):
            candidate = Path(item)
            if candidate.resolve() == own or candidate.name == spec_path.name:
                continue
            if candidate.is_absolute() or candidate.is_file():
                return candidate
            # Relative to the repository the spec lives in, when not run from there.
            for parent in own.parents:
                if (parent / candidate).is_file():
                    return parent / candidate
            return candidate
    raise ValueError(
        f"{spec_path}: 'command' must name the experiment YAML (e.g. experiments/airplanes.yaml) "
        f"besides the spec; got {command!r}"
    )


def _sample(rng: np.random.Generator, key: str, p: dict) -> Any:
    """One value of a W&B parameter definition."""
    if "values" in p:
        if p.get("probabilities"):
            return p["values"][int(rng.choice(len(p["values"]), p=np.asarray(p["probabilities"], dtype=float)))]
        return p["values"][int(rng.integers(len(p["values"])))]
    dist = p.get("distribution")
    lo, hi = p.get("min"), p.get("max")
    if dist is None:
        dist = "int_uniform" if isinstance(lo, int) and isinstance(hi, int) else "uniform"
    if dist == "int_uniform":
        return int(rng.integers(int(lo), int(hi) + 1))
    if dist == "uniform":
        return float(rng.uniform(lo, hi))
    if dist == "log_uniform_values":
        return float(math.exp(rng.uniform(math.log(lo), math.log(hi))))
    if dist == "log_uniform":  # W&B: min/max are natural-log exponents
        return float(math.exp(rng.uniform(lo, hi)))
    if dist in ("q_uniform", "q_log_uniform_values"):
        q = float(p.get("q", 1.0))
        x = rng.uniform(lo, hi) if dist == "q_uniform" else math.exp(rng.uniform(math.log(lo), math.log(hi)))
        return float(round(x / q) * q)
    if dist == "normal":
        return float(rng.normal(p.get("mu", 0.0), p.get("sigma", 1.0)))
    if dist == "log_normal":
        return float(math.exp(rng.normal(p.get("mu", 0.0), p.get("sigma", 1.0))))
    raise ValueError(f"parameter {key!r}: distribution {dist!r} is not supported locally")


def generate_trials(spec: SweepSpec, seed: int = 0, max_trials: int | None = None) -> list[dict[str, Any]]:
    """The trials' swept parameter values: grid (cartesian product, spec order) or seeded random draws;
    at most run_cap (and max_trials) of them."""
    cap = min(x for x in (spec.run_cap, max_trials, 10**9) if x is not None)
    if spec.method == "grid":
        keys = list(spec.swept)
        combos = itertools.product(*(spec.swept[k]["values"] for k in keys))
        return [dict(zip(keys, c)) for c in itertools.islice(combos, cap)]
    rng = np.random.default_rng(seed)
    return [{k: _sample(rng, k, p) for k, p in spec.swept.items()} for _ in range(cap)]


def trial_name(spec: SweepSpec, params: dict[str, Any]) -> str:
    """`<sweep>-<hash8>` of the trial's parameters (the same folder locally and under wandb agent)."""
    digest = hashlib.sha256(json.dumps({k: params[k] for k in sorted(params)}, sort_keys=True, default=str).encode())
    return f"{spec.name}-{digest.hexdigest()[:8]}"
