"""Shared helpers of the benchmark scripts: machine description, timing, peak FLOP/s, a result table.

Every benchmark prints :func:`print_header` first (CPU model, cores, clock, ISA, torch version and
threads, load average: the machine is shared, so a high load means noisy timings) and ends with a
:class:`ResultTable` that puts each figure next to its goal and says whether it was met.
"""

from __future__ import annotations

import os
import platform
import re
import statistics
import subprocess
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

REPO_ROOT = Path(__file__).resolve().parents[1]
if str(REPO_ROOT) not in sys.path:  # scripts run as `python bench/x.py` from the repo root
    sys.path.insert(0, str(REPO_ROOT))

from experiments.config import preset_config  # noqa: E402,F401  (the benchmarks build their networks from presets)
from experiments.environment import _cpuinfo, cpu_flags, cpu_kind, cpu_model  # noqa: E402,F401
from lightning_modules.training import has_native_bf16  # noqa: E402

# AVX-512 FMA: 2 FMA ports x 16 fp32 lanes x 2 FLOP per FMA (Sapphire Rapids / Ice Lake server).
AVX512_FP32_FLOP_PER_CYCLE = 2 * 16 * 2
AVX2_FP32_FLOP_PER_CYCLE = 2 * 8 * 2


def cpu_clock_ghz() -> tuple[float, str]:
    """Core clock in GHz and where it came from.

    ``lscpu``'s "CPU max MHz" when present (the turbo ceiling), else /proc/cpuinfo's "cpu MHz"
    (under KVM the nominal TSC clock; the guest cannot see turbo), else 2.0 GHz as a guess.
    """
    try:
        out = subprocess.run(["lscpu"], capture_output=True, text=True, timeout=10).stdout
        m = re.search(r"^CPU max MHz:\s*([\d.]+)", out, re.M)
        if m:
            return float(m.group(1)) / 1000.0, "lscpu 'CPU max MHz'"
    except (OSError, subprocess.SubprocessError):
        pass
    mhz = [float(x) for x in re.findall(r"^cpu MHz\s*:\s*([\d.]+)", _cpuinfo(), re.M)]
    if mhz:
        return max(mhz) / 1000.0, "/proc/cpuinfo 'cpu MHz' (no turbo visible under a hypervisor)"
    return 2.0, "unknown (2.0 GHz assumed)"


def physical_cores() -> int:
    """Cores usable by this process (affinity), which on this VM equals the physical count."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:
        return os.cpu_count() or 1


@dataclass
class Peak:
    """Theoretical fp32 peak: ``cores x clock x FLOP/cycle/core``."""

    cores: int
    ghz: float
    flop_per_cycle: int
    clock_source: str
    isa: str

    @property
    def gflops(self) -> float:
        return self.cores * self.ghz * self.flop_per_cycle

    def describe(self) -> str:
        return (
            f"{self.cores} cores x {self.ghz:.2f} GHz ({self.clock_source}) x {self.flop_per_cycle} "
            f"FLOP/cycle ({self.isa}) = {self.gflops:.1f} GFLOP/s"
        )


def theoretical_fp32_peak(cores: int | None = None) -> Peak:
    """fp32 peak of ``cores`` cores (default: torch's thread count, i.e. the cores a benchmark uses)."""
    cores = cores if cores is not None else torch.get_num_threads()
    ghz, source = cpu_clock_ghz()
    flags = cpu_flags()
    if "avx512f" in flags:
        fpc, isa = AVX512_FP32_FLOP_PER_CYCLE, "AVX-512: 2 FMA units x 16 fp32 lanes x 2"
    elif "avx2" in flags and "fma" in flags:
        fpc, isa = AVX2_FP32_FLOP_PER_CYCLE, "AVX2: 2 FMA units x 8 fp32 lanes x 2"
    else:
        fpc, isa = 8, "SSE (guess)"
    return Peak(cores, ghz, fpc, source, isa)


def measured_matmul_gflops(dtype: torch.dtype = torch.float32, n: int = 4096, repeats: int = 5) -> tuple[float, float]:
    """Achievable GFLOP/s of an (n x n) @ (n x n) torch.matmul (best of ``repeats``).

    Returns (by wall time, by process CPU time / threads): see :func:`time_best_cpu`.
    """
    a = torch.randn(n, n).to(dtype)
    b = torch.randn(n, n).to(dtype)
    wall, cpu = time_best_cpu(lambda: torch.matmul(a, b), repeats=repeats, warmup=1)
    flop = 2.0 * n**3
    return flop / wall / 1e9, flop / (cpu / torch.get_num_threads()) / 1e9


def bf16_matmul_gflops(n: int = 4096) -> tuple[float, float, bool]:
    """(GFLOP/s by wall time, by CPU time, native) of a bf16 matmul: n^3 where the CPU multiplies bf16 in
    hardware (`has_native_bf16`), else a 256^3 probe (an emulated 4096^3 product would take minutes)."""
    native = has_native_bf16(torch.device("cpu"))
    wall, cpu = measured_matmul_gflops(torch.bfloat16, n=n if native else 256, repeats=5 if native else 1)
    return wall, cpu, native


def load_average() -> str:
    try:
        return " ".join(f"{x:.2f}" for x in os.getloadavg())
    except OSError:
        return "n/a"


def print_header(title: str, threads: int = 2) -> None:
    """Set torch's thread count and print the machine description."""
    torch.set_num_threads(threads)
    flags = cpu_flags()
    isa = [f for f in ("avx2", "avx512f", "avx512_bf16", "amx_bf16", "amx_tile") if f in flags]
    ghz, source = cpu_clock_ghz()
    print("=" * 100)
    print(title)
    print(
        f"machine: {cpu_model()} ({cpu_kind(flags)}), {physical_cores()} cores ({os.cpu_count()} logical), "
        f"{ghz:.2f} GHz ({source}), ISA: {' '.join(isa) or 'n/a'}"
    )
    print(
        f"python {platform.python_version()}, torch {torch.__version__}, numpy {np.__version__}, "
        f"torch threads {torch.get_num_threads()}"
    )
    print(
        f"load average (1/5/15 min) at start: {load_average()}  "
        f"(the machine is shared with other jobs; loads above {physical_cores()} mean noisy, slower timings)"
    )
    print("=" * 100)


def time_best(fn: Callable[[], object], repeats: int = 3, warmup: int = 1) -> float:
    """Best wall time in seconds of ``fn()`` over ``repeats`` runs after ``warmup`` runs.

    The best run, not the mean: on a shared machine other jobs only ever add time.
    """
    return min(time_all(fn, repeats, warmup))


def time_best_cpu(fn: Callable[[], object], repeats: int = 3, warmup: int = 1) -> tuple[float, float]:
    """(best wall seconds, process CPU seconds of that same run) of ``fn()``.

    CPU seconds / threads estimates the wall time on dedicated cores when other jobs share them
    (OpenMP threads that spin while waiting count as busy, so it errs on the slow side).
    """
    for _ in range(warmup):
        fn()
    best = (float("inf"), float("inf"))
    for _ in range(repeats):
        w0, c0 = time.perf_counter(), time.process_time()
        fn()
        run = (time.perf_counter() - w0, time.process_time() - c0)
        best = min(best, run)
    return best


def time_all(fn: Callable[[], object], repeats: int = 3, warmup: int = 1) -> list[float]:
    """All wall times (seconds) of ``repeats`` runs of ``fn()`` after ``warmup`` runs."""
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return times


def median(values: list[float]) -> float:
    return float(statistics.median(values))


@dataclass
class ResultTable:
    """Rows of (figure, measured, goal, verdict), printed aligned at the end of a benchmark."""

    title: str
    rows: list[tuple[str, str, str, str]] = field(default_factory=list)

    def add(self, figure: str, measured: str, goal: str = "", met: bool | None = None) -> None:
        verdict = "" if met is None else ("MET" if met else "NOT MET")
        self.rows.append((figure, measured, goal, verdict))
        # Printed at once too, so a long run that is cut short still leaves its figures.
        print(f"  -> {figure}: {measured}" + (f"   [goal {goal}: {verdict}]" if goal else ""), flush=True)

    def print(self) -> None:
        heads = ("figure", "measured", "goal", "verdict")
        widths = [max(len(h), *(len(r[i]) for r in self.rows)) if self.rows else len(h) for i, h in enumerate(heads)]
        line = "-+-".join("-" * w for w in widths)
        print()
        print(f"== {self.title} ==")
        print(" | ".join(h.ljust(w) for h, w in zip(heads, widths)))
        print(line)
        for row in self.rows:
            print(" | ".join(c.ljust(w) for c, w in zip(row, widths)))
        print(f"load average at end: {load_average()}")
