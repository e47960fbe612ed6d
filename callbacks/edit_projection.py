"""Latent-space measurements on validation shapes during training (paper Section 4.3, taken so that each
number means one thing), all through the paper's projection with the trained encoders: a plausible edit kept and
implausible handle noise left, SDF noise left, edit kept / base re-encoding error / the paper's edit lost, how far
the surface follows a moved handle, and the full edit (kept, mirror ratio: learned propagation)."""

from __future__ import annotations

from typing import Any

import numpy as np

from callbacks.base import PeriodicEditorCallback


class EditProjectionCheck(PeriodicEditorCallback):
    """Logs, as medians over the validation shapes:
    `val/toward_shape_kept` (`ShapeEditor.toward_shape_kept`: each shape 0.3 of the way to the next one's handles),
    `val/handle_noise_left` (`handle_noise_left`, U[-0.03, 0.03]),
    `val/noise_left` (fraction of U[-0.03, 0.03] SDF noise left after one decode/encode),
    `val/edit_kept`, `val/edit_base_error`, `val/edit_lost` (`ShapeEditor.edit_retention` of `shift_trials`
    U[-0.1, 0.1] handle shifts per shape), `val/surface_follows` (`surface_follows_handle`, 0.15) and
    `val/full_edit_kept`, `val/full_edit_mirror_ratio` (`outward_edit`, 0.2)."""

    name = "edit_projection"

    def __init__(
        self,
        collection_root: str,
        every_n_epochs: int = 50,
        n_shapes: int = 4,
        noise: float = 0.03,
        shift: float = 0.1,
        seed: int = 0,
        shift_trials: int = 4,
    ) -> None:
        super().__init__(collection_root, every_n_epochs, n_shapes)
        self.noise, self.shift, self.seed, self.shift_trials = float(noise), float(shift), int(seed), int(shift_trials)

    def measure(self, trainer, pl_module, editor, shape_ids: list[str], final: bool) -> dict[str, Any]:
        noise = [editor.noise_left(s, noise=self.noise, seed=self.seed + i) for i, s in enumerate(shape_ids)]
        toward = (
            [editor.toward_shape_kept(s, shape_ids[(i + 1) % len(shape_ids)]) for i, s in enumerate(shape_ids)]
            if len(shape_ids) > 1
            else [float("nan")]
        )
        handle_noise = [
            editor.handle_noise_left(s, amplitude=self.noise, seed=self.seed + i, n_trials=self.shift_trials)
            for i, s in enumerate(shape_ids)
        ]
        kept = [
            editor.edit_retention(s, shift=self.shift, seed=self.seed + i, n_trials=self.shift_trials)
            for i, s in enumerate(shape_ids)
        ]
        follows = [editor.surface_follows_handle(s) for s in shape_ids]
        full = [editor.outward_edit(s) for s in shape_ids]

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
