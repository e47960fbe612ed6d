"""Fixtures of the experiments tests: the session's one run of the full tiny pipeline."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import pytest

from tests.experiments.tiny_pipeline import AIRPLANES, tiny_overrides


@dataclass(frozen=True)
class TinyPipeline:
    root: Path  # holds runs/ (runs_dir), cache/ (the data cache) and wandb_data/ (wandb's staged artifacts)
    cfg: object  # the run's loaded config
    run: Path  # root / "runs" / cfg.name
    results: list  # run_experiment's StageResults of the first (training) run


@pytest.fixture(scope="session")
def tiny_pipeline(tmp_path_factory):
    """Every stage of the runner on the tiny preset, run once per test session and shared by the runner,
    protocol, ablation, sweep and report tests.

    Logged to wandb offline with every checkpoint as an artifact. Tests read this run or run stages beside it
    (`tiny_overrides(root, name=...)`, `shared_run`), or copy it before changing it: none changes its stages.
    """
    from experiments.config import load_config
    from experiments.runner import run_experiment

    root = tmp_path_factory.mktemp("tiny_pipeline")
    with pytest.MonkeyPatch.context() as env:
        env.setenv("WANDB_MODE", "offline")
        # Offline artifacts are staged under wandb's data folder until `wandb sync`: keep them in the test's folder.
        env.setenv("WANDB_DATA_DIR", str(root / "wandb_data"))
        cfg = load_config(AIRPLANES, tiny_overrides(root, **{"logger.mode": "offline", "logger.log_model": True}))
        results = run_experiment(cfg)
        yield TinyPipeline(root=root, cfg=cfg, run=Path(cfg.runs_dir) / cfg.name, results=results)
