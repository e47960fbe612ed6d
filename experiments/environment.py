"""What a figure was computed on: the CPU (model and kind), torch, the commit and the date, recorded with every
evaluation (`metrics.json`'s `environment`) and printed by the benchmarks."""

from __future__ import annotations

import datetime
import platform
import re
import subprocess
from pathlib import Path

import torch

#: The CPU kinds whose matrix products differ: AMX tiles, AVX512-BF16 (native bf16 dot products), AVX2 only.
CPU_KINDS = ("AMX", "AVX512-BF16", "AVX512", "AVX2", "other")


def _cpuinfo() -> str:
    try:
        return Path("/proc/cpuinfo").read_text()
    except OSError:
        return ""


def cpu_model() -> str:
    """CPU model name (from /proc/cpuinfo, else platform.processor())."""
    m = re.search(r"^model name\s*:\s*(.+)$", _cpuinfo(), re.M)
    return m.group(1).strip() if m else (platform.processor() or platform.machine())


def cpu_flags() -> set[str]:
    """The CPU's feature flags (empty where /proc/cpuinfo is not readable)."""
    m = re.search(r"^flags\s*:\s*(.+)$", _cpuinfo(), re.M)
    return set(m.group(1).split()) if m else set()


def cpu_kind(flags: set[str] | None = None) -> str:
    """One of CPU_KINDS from the feature flags."""
    flags = cpu_flags() if flags is None else flags
    if "amx_bf16" in flags:
        return "AMX"
    if "avx512_bf16" in flags:
        return "AVX512-BF16"
    if "avx512f" in flags:
        return "AVX512"
    return "AVX2" if "avx2" in flags else "other"


def git_commit(root: Path | None = None) -> str:
    """The short hash of the checkout's HEAD (with "+changes" when the work tree differs), or "unknown"."""
    root = root or Path(__file__).resolve().parents[1]
    try:
        head = subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"], cwd=root, capture_output=True, text=True, timeout=10, check=True
        ).stdout.strip()
        dirty = subprocess.run(
            ["git", "status", "--porcelain", "--untracked-files=no"],
            cwd=root,
            capture_output=True,
            text=True,
            timeout=10,
        ).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    return head + ("+changes" if dirty else "")


#: The commit of the code this process loaded (read when the module is first imported: a long run keeps the code it
#: started with, whatever the checkout's HEAD says later).
COMMIT_AT_START = git_commit()


def environment() -> dict:
    """{cpu, cpu_kind, cores, torch, commit (of the code this process loaded), date} of this process."""
    import os

    return {
        "cpu": cpu_model(),
        "cpu_kind": cpu_kind(),
        "cores": len(os.sched_getaffinity(0)),
        "torch": torch.__version__,
        "commit": COMMIT_AT_START,
        "date": datetime.date.today().isoformat(),
    }
