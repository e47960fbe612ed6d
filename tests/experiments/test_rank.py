"""Which process is rank zero: the runner asks Lightning's cluster environments (torchrun, SLURM, LSF, its own
launcher), so every launcher's rank variables are understood, also before any Trainer exists."""

from __future__ import annotations

import pytest
from lightning.fabric.utilities.rank_zero import rank_zero_only

from experiments.run_context import is_rank_zero

RANK_VARIABLES = (
    "RANK",
    "LOCAL_RANK",
    "NODE_RANK",
    "GROUP_RANK",
    "WORLD_SIZE",
    "LOCAL_WORLD_SIZE",
    "TORCHELASTIC_RUN_ID",
    "SLURM_NTASKS",
    "SLURM_NTASKS_PER_NODE",
    "SLURM_PROCID",
    "SLURM_LOCALID",
    "SLURM_NODEID",
    "SLURM_JOB_NAME",
    "LSB_JOBID",
    "JSM_NAMESPACE_RANK",
)


@pytest.fixture
def clean_env(monkeypatch):
    for name in RANK_VARIABLES:
        monkeypatch.delenv(name, raising=False)
    monkeypatch.setattr(rank_zero_only, "rank", 0)
    return monkeypatch


def _slurm(env, procid: int, localid: int, nodeid: int) -> None:
    for name, value in {
        "SLURM_NTASKS": "4",
        "SLURM_NTASKS_PER_NODE": "2",
        "SLURM_PROCID": str(procid),
        "SLURM_LOCALID": str(localid),
        "SLURM_NODEID": str(nodeid),
        "SLURM_JOB_NAME": "train",
    }.items():
        env.setenv(name, value)


def test_plain_process_is_rank_zero(clean_env):
    assert is_rank_zero()


@pytest.mark.parametrize("procid, localid, nodeid, zero", [(0, 0, 0, True), (1, 1, 0, False), (2, 0, 1, False)])
def test_slurm_tasks_under_srun(clean_env, procid, localid, nodeid, zero):
    """srun starts every task itself and sets SLURM_PROCID, not LOCAL_RANK: task 2 is local rank 0 of node 1."""
    _slurm(clean_env, procid, localid, nodeid)
    assert is_rank_zero() is zero


def test_slurm_interactive_shell_is_not_a_task(clean_env):
    _slurm(clean_env, 3, 1, 1)
    clean_env.setenv("SLURM_JOB_NAME", "bash")  # salloc + a shell: Lightning's own launcher decides
    assert is_rank_zero()


@pytest.mark.parametrize("rank, local, group, zero", [(0, 0, 0, True), (1, 1, 0, False), (2, 0, 1, False)])
def test_torchrun_ranks(clean_env, rank, local, group, zero):
    """torchrun sets RANK and GROUP_RANK but no NODE_RANK: local rank 0 of the second node is rank 2."""
    for name, value in {
        "TORCHELASTIC_RUN_ID": "job",
        "RANK": str(rank),
        "LOCAL_RANK": str(local),
        "GROUP_RANK": str(group),
        "WORLD_SIZE": "4",
        "LOCAL_WORLD_SIZE": "2",
    }.items():
        clean_env.setenv(name, value)
    assert is_rank_zero() is zero


@pytest.mark.parametrize(
    "local, node, zero", [(None, None, True), ("1", None, False), (None, "1", False), ("0", "1", False)]
)
def test_lightning_launcher_ranks(clean_env, local, node, zero):
    """Lightning's launcher: LOCAL_RANK per spawned process, NODE_RANK per node (the launching process has none)."""
    if local is not None:
        clean_env.setenv("LOCAL_RANK", local)
    if node is not None:
        clean_env.setenv("NODE_RANK", node)
    assert is_rank_zero() is zero


def test_rank_set_by_a_strategy_wins(clean_env):
    clean_env.setattr(rank_zero_only, "rank", 3)
    assert not is_rank_zero()
