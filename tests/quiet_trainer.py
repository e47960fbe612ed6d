"""The Lightning Trainer of the small fits in the tests: one CPU device, no logger, no progress bar and no model
summary, so a test's output shows only what it checks."""

from __future__ import annotations

import lightning as L


def quiet_trainer(**kwargs) -> L.Trainer:
    """`L.Trainer(**kwargs)` on one CPU device without logger, progress bar or model summary."""
    return L.Trainer(
        logger=False, enable_progress_bar=False, enable_model_summary=False, accelerator="cpu", devices=1, **kwargs
    )
