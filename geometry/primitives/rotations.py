"""Rotation matrices about the coordinate axes and about any axis: the frames primitives are placed in.

A rotated primitive takes a `(3, 3)` matrix whose columns are its local axes in world coordinates
(world = R @ local + center); these build the usual ones.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np


def rotation_x(angle: float) -> np.ndarray:
    """``(3, 3)`` rotation by ``angle`` radians about +x (right-handed)."""
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rotation_y(angle: float) -> np.ndarray:
    """``(3, 3)`` rotation by ``angle`` radians about +y (right-handed)."""
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rotation_z(angle: float) -> np.ndarray:
    """``(3, 3)`` rotation by ``angle`` radians about +z (right-handed)."""
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def rotation_about(axis: Sequence[float], angle: float) -> np.ndarray:
    """``(3, 3)`` rotation by ``angle`` radians about ``axis`` (any length > 0; Rodrigues' formula)."""
    a = np.asarray(axis, dtype=np.float64)
    length = float(np.linalg.norm(a))
    if not (length > 0.0 and math.isfinite(length)):
        raise ValueError(f"rotation axis must be a finite non-zero 3-vector, got {axis!r}")
    a = a / length
    k = np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])
    return np.eye(3) + math.sin(angle) * k + (1.0 - math.cos(angle)) * k @ k
