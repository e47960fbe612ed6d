"""Latent-space measurements on validation shapes during training (paper Section 4.3, taken so that each
number means one thing), all through the paper's projection with the trained encoders: a plausible edit kept and
implausible handle noise left, SDF noise left, edit kept / base re-encoding error / the paper's edit lost, how far
the surface follows a moved handle, and the full edit (kept, mirror ratio: learned propagation)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from callbacks.base import PeriodicEditorCallback
from editing.measures import EditProbe


@dataclass(eq=False, kw_only=True)
class EditProjectionCheck(PeriodicEditorCallback):
    """Logs, as medians over the validation shapes, the editability measures at the sizes of `probe`
    (`editing.measures.EditProbe`, the sizes the evaluation's protocol 1c takes):
    `val/toward_shape_kept` (`ShapeEditor.toward_shape_kept`: each shape toward the next one's handles),
    `val/handle_noise_left` (`handle_noise_left`),
    `val/noise_left` (fraction of as much SDF noise left after one decode/encode),
    `val/edit_kept`, `val/edit_base_error`, `val/edit_lost` (`ShapeEditor.edit_retention` of `probe.trials`
    handle shifts per shape), `val/surface_follows` (`surface_follows_handle`) and
    `val/full_edit_kept`, `val/full_edit_mirror_ratio` (`outward_edit`)."""

    name = "edit_projection"

    n_shapes: int = 4
    probe: EditProbe = field(default_factory=EditProbe)
    seed: int = 0

    def measure(self, trainer, pl_module, editor, shape_ids: list[str], final: bool) -> dict[str, Any]:
        p = self.probe
        noise = [editor.noise_left(s, noise=p.noise, seed=self.seed + i) for i, s in enumerate(shape_ids)]
        toward = (
            [
                editor.toward_shape_kept(s, shape_ids[(i + 1) % len(shape_ids)], fraction=p.toward_fraction)
                for i, s in enumerate(shape_ids)
            ]
            if len(shape_ids) > 1
            else [float("nan")]
        )
        handle_noise = [
            editor.handle_noise_left(s, amplitude=p.noise, seed=self.seed + i, n_trials=p.trials)
            for i, s in enumerate(shape_ids)
        ]
        kept = [
            editor.edit_retention(s, shift=p.shift, seed=self.seed + i, n_trials=p.trials)
            for i, s in enumerate(shape_ids)
        ]
        follows = [editor.surface_follows_handle(s, distance=p.surface_distance) for s in shape_ids]
        full = [editor.outward_edit(s, offset=p.edit_offset) for s in shape_ids]

        def median(values) -> float:
            values = np.asarray(values, dtype=np.float64)
            return float(np.nanmedian(values)) if np.isfinite(values).any() else float("nan")

        return {
            "val/toward_shape_kept": median(toward),
            "val/handle_noise_left": median(handle_noise),
            "val/noise_left": median(noise),
            "val/edit_kept": median([r.kept for r in kept]),
            "val/edit_base_error": median([r.base_error for r in kept]),
            "val/edit_lost": median([r.lost for r in kept]),
            "val/surface_follows": median(follows),
            "val/full_edit_kept": median([e.kept for e in full]),
            "val/full_edit_mirror_ratio": median([e.mirror_ratio for e in full]),
        }
