"""The shared training helpers: the Trainer precision picked for the hardware."""

from __future__ import annotations

import pytest
import torch

from experiments.trainers import trainer_precision
from lightning_modules.training import has_native_bf16, resolve_precision


@pytest.fixture
def cpu_flags(monkeypatch):
    """Set the CPU capabilities torch reports: cpu_flags(**{"amx_bf16": True})."""

    def set_flags(**flags):
        monkeypatch.setattr(torch.cpu, "get_capabilities", lambda: dict(flags))

    return set_flags


@pytest.mark.parametrize(
    "flags, native",
    [({"amx_bf16": True}, True), ({"avx512_bf16": True}, True), ({"avx2": True, "avx512_f": True}, False), ({}, False)],
)
def test_auto_precision_follows_the_cpu(cpu_flags, flags, native):
    cpu_flags(**flags)
    assert has_native_bf16(torch.device("cpu")) is native
    assert resolve_precision("auto", torch.device("cpu")) == ("bf16-mixed" if native else "32-true")


def test_explicit_precision_is_kept(cpu_flags):
    cpu_flags()
    for precision in ("32-true", "bf16-mixed", "16-mixed"):
        assert resolve_precision(precision, torch.device("cpu")) == precision


def test_stage_precision_is_printed_and_emulated_bf16_is_named(cpu_flags, capsys):
    cpu_flags(avx2=True)
    assert trainer_precision("auto", "cpu", "autoencoder") == "32-true"
    assert "autoencoder: trainer.precision=auto -> 32-true (no native bf16 on cpu)" in capsys.readouterr().out
    assert trainer_precision("bf16-mixed", "cpu", "autoencoder") == "bf16-mixed"
    assert "emulated" in capsys.readouterr().out
    cpu_flags(amx_bf16=True)
    assert trainer_precision("auto", "cpu", "canonicalizer") == "bf16-mixed"
    assert trainer_precision("bf16-mixed", "cpu", "canonicalizer") == "bf16-mixed"
    assert "emulated" not in capsys.readouterr().out
