"""The browser editor's settings, their allowed ranges and the colours it draws parts in.

Every value that comes from a page is validated by :func:`check_setting` (ValueError naming the setting and
its range), so the GUI layer can pass raw widget values through; the page's widgets use the same bounds.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace
from typing import Any

import numpy as np

__all__ = ["PART_COLOURS", "SETTING_BOUNDS", "EditorSettings", "check_setting", "finite_number"]

#: Colours of segmentation parts (RGB, uint8), repeated when there are more parts.
PART_COLOURS = np.array(
    [
        [230, 85, 80],
        [80, 160, 230],
        [110, 200, 100],
        [240, 180, 60],
        [170, 110, 220],
        [60, 200, 200],
        [240, 120, 180],
        [150, 150, 150],
        [200, 140, 90],
        [100, 120, 200],
        [190, 210, 80],
        [90, 90, 90],
    ],
    dtype=np.uint8,
)

#: (min, max) allowed for each setting; the page's widgets use the same bounds.
SETTING_BOUNDS: dict[str, tuple[float, float]] = {
    "step": (0.001, 0.5),
    "max_rounds": (1, 50),
    "min_progress": (0.0, 0.5),
    "preview_resolution": (17, 129),
    "final_resolution": (33, 257),
    "level": (-0.5, 0.5),
    "n_parts": (2, 12),
    "n_shifts": (1, 1024),
    "segment_points": (64, 4096),
    "fit_steps": (0, 100),
    "mirror": (0, 1),
}
_INT_SETTINGS = {
    "max_rounds",
    "preview_resolution",
    "final_resolution",
    "n_parts",
    "n_shifts",
    "segment_points",
    "fit_steps",
}
#: Settings that are switches (given as booleans, or 0 / 1 from the page).
_BOOL_SETTINGS = {"mirror"}


@dataclass
class EditorSettings:
    """Editor settings (all validated against SETTING_BOUNDS).

    step / max_rounds / min_progress: the gradual projection (paper: 0.075, 10, 0.03).
    preview_resolution: marching-cubes grid points per axis after every edit (fast);
    final_resolution: for "render final" and exports. level: the iso-level meshed.
    n_parts: segmentation part count; n_shifts: handle shifts per handle (paper 1024; fewer is faster);
    segment_points: mesh vertices the segmentation measures (labels spread to all vertices by nearest one).
    fit_steps / mirror: the editor's inference-time options beyond the paper's projection (ShapeEditor.edit):
    each round's handles fitted through the decoder, made mirror symmetric (symmetric editing). Off: what the
    model learned.
    """

    step: float = 0.075
    max_rounds: int = 10
    min_progress: float = 0.03
    preview_resolution: int = 49
    final_resolution: int = 129
    level: float = 0.0
    n_parts: int = 4
    n_shifts: int = 128
    segment_points: int = 1024
    fit_steps: int = 0
    mirror: bool = False

    def validated(self) -> EditorSettings:
        """A copy with every field checked (ValueError naming the field and its allowed range)."""
        return replace(self, **{f.name: check_setting(f.name, getattr(self, f.name)) for f in fields(self)})


def finite_number(name: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ValueError(f"{name} must be a number, got {value!r}")
    v = float(value)
    if not math.isfinite(v):
        raise ValueError(f"{name} must be finite, got {value!r}")
    return v


def check_setting(name: str, value: Any) -> float | int | bool:
    """Validate one setting value -> int, float or bool; ValueError naming the setting and the allowed range."""
    if name not in SETTING_BOUNDS:
        raise ValueError(f"unknown setting {name!r}; settings are {sorted(SETTING_BOUNDS)}")
    if name in _BOOL_SETTINGS:
        if isinstance(value, (bool, np.bool_)) or (isinstance(value, (int, float)) and value in (0, 1)):
            return bool(value)
        raise ValueError(f"{name} must be true or false, got {value!r}")
    lo, hi = SETTING_BOUNDS[name]
    v = finite_number(name, value)
    if name in _INT_SETTINGS:
        if v != int(v):
            raise ValueError(f"{name} must be an integer in {int(lo)}..{int(hi)}, got {value!r}")
        if not lo <= v <= hi:
            raise ValueError(f"{name} must be an integer in {int(lo)}..{int(hi)}, got {int(v)}")
        return int(v)
    if name == "step" and v <= 0:
        raise ValueError(f"step must be > 0, got {v}")
    if not lo <= v <= hi:
        raise ValueError(f"{name} must be in [{lo}, {hi}], got {v}")
    return v
