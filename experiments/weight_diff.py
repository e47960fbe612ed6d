"""Whether two runs learned the same weights: the largest absolute difference of every stage's checkpoint
tensors, run A against run B (a refactor that keeps the computation trains bit-identical weights on the same
seed, config and machine; docs/experiments/refactor-identity.md).

    shape-edit compare-weights RUN_A RUN_B [--stages canonicalizer,handle_encoder,autoencoder]
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import torch

from lightning_modules.components.decoder import LEGACY_STATE_KEYS

#: The stages whose `<stage>/<stage>.ckpt` hold trained weights.
TRAINED_STAGES = ("canonicalizer", "handle_encoder", "autoencoder")


@dataclass(frozen=True)
class StageDiff:
    """One stage's checkpoints compared: tensors in both, names only in A or only in B, shapes that differ, and
    the largest absolute difference over the shared tensors of one shape (0.0: identical)."""

    stage: str
    shared: int
    only_a: tuple[str, ...]
    only_b: tuple[str, ...]
    reshaped: tuple[str, ...]
    max_abs_diff: float

    @property
    def identical(self) -> bool:
        return not (self.only_a or self.only_b or self.reshaped) and self.max_abs_diff == 0.0


def _current_name(name: str) -> str:
    """A tensor's name as the code names it now: the decoder's tensors renamed since (`LEGACY_STATE_KEYS`) take
    their new names, so a checkpoint from before a rename compares with one from after it."""
    for old, new in LEGACY_STATE_KEYS.items():
        if name.endswith(f"decoder.{old}"):
            return name[: -len(old)] + new
    return name


def _state_dict(run: Path, stage: str) -> dict[str, torch.Tensor]:
    path = run / stage / f"{stage}.ckpt"
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no checkpoint of stage {stage!r} in run {run}")
    checkpoint = torch.load(path, map_location="cpu", weights_only=False)
    if "state_dict" not in checkpoint:
        raise ValueError(f"{path}: not a Lightning checkpoint (no 'state_dict')")
    return {_current_name(k): v for k, v in checkpoint["state_dict"].items()}


def compare_stage(run_a: str | Path, run_b: str | Path, stage: str) -> StageDiff:
    """`StageDiff` of one stage's checkpoints in the two run folders."""
    a, b = _state_dict(Path(run_a), stage), _state_dict(Path(run_b), stage)
    shared = sorted(set(a) & set(b))
    reshaped = tuple(k for k in shared if a[k].shape != b[k].shape)
    same_shape = [k for k in shared if a[k].shape == b[k].shape]
    diff = max(((a[k].double() - b[k].double()).abs().max().item() for k in same_shape if a[k].numel()), default=0.0)
    return StageDiff(
        stage=stage,
        shared=len(shared),
        only_a=tuple(sorted(set(a) - set(b))),
        only_b=tuple(sorted(set(b) - set(a))),
        reshaped=reshaped,
        max_abs_diff=float(diff),
    )


def compare_runs(run_a: str | Path, run_b: str | Path, stages: Sequence[str] = TRAINED_STAGES) -> list[StageDiff]:
    """`StageDiff` of every stage in `stages`."""
    return [compare_stage(run_a, run_b, stage) for stage in stages]


def format_diffs(diffs: Sequence[StageDiff]) -> str:
    """One line per stage: identical or what differs."""
    lines = []
    for d in diffs:
        parts = [f"{d.stage}: {d.shared} tensors, max |A - B| = {d.max_abs_diff:.3g}"]
        for what, names in (("only in A", d.only_a), ("only in B", d.only_b), ("shape differs", d.reshaped)):
            if names:
                parts.append(f"{what}: {', '.join(names[:5])}{' ...' if len(names) > 5 else ''}")
        parts.append("identical" if d.identical else "DIFFERENT")
        lines.append("; ".join(parts))
    return "\n".join(lines)
