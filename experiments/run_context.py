"""What every stage function receives and reports, and which process writes: shared by the runner, the
stage functions (experiments/stages.py) and what they train with (experiments/trainers.py,
experiments/wandb_logging.py), which import it and not the runner."""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from lightning.fabric.plugins.environments import (
    LightningEnvironment,
    LSFEnvironment,
    SLURMEnvironment,
    TorchElasticEnvironment,
)
from lightning.fabric.utilities.rank_zero import rank_zero_only
from omegaconf import DictConfig

from datamodules.prepare import open_collection


def is_rank_zero() -> bool:
    """True in a plain run and on global rank 0 of a DDP, SLURM or torchrun job, read as Lightning reads it
    (also before any Trainer exists).

    A strategy that set this process up has set `rank_zero_only.rank` (at import it is read from RANK,
    LOCAL_RANK or SLURM_PROCID); otherwise the cluster environment Lightning would detect decides: torchrun
    (RANK), SLURM under `srun` (SLURM_PROCID), LSF (JSM_NAMESPACE_RANK), else Lightning's own launcher, whose
    rank zero is local rank 0 (LOCAL_RANK) of node 0 (NODE_RANK or GROUP_RANK).
    """
    if getattr(rank_zero_only, "rank", 0):
        return False
    for environment in (TorchElasticEnvironment, SLURMEnvironment, LSFEnvironment):
        if environment.detect():
            return environment().global_rank() == 0
    local = LightningEnvironment()
    return local.local_rank() == 0 and local.node_rank() == 0


@dataclass
class StageResult:
    """What one stage reports at the end: its time, whether it was skipped and its main metric."""

    name: str
    seconds: float
    skipped: bool
    metrics: dict[str, Any] = field(default_factory=dict)
    main_metric: str | None = None


@dataclass
class RunContext:
    """Everything a stage needs: the config, the run folder, the artifacts of earlier stages."""

    cfg: DictConfig
    run_dir: Path
    keys: dict[str, str]
    collection_root: Path | None = None
    # Stages reused from `cfg.shared_run` (same config hash, see editing.run_folder) live in that run's folder.
    shared_dirs: dict[str, Path] = field(default_factory=dict)

    def stage_dir(self, stage: str) -> Path:
        return self.shared_dirs.get(stage, self.run_dir / stage)

    @property
    def collection(self):
        if self.collection_root is None:
            info = json.loads((self.stage_dir("prepare") / "collection.json").read_text())
            self.collection_root = Path(info["root"])
        return open_collection(self.collection_root)
