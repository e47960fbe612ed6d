"""Shape normalisation to the paper's frame.

Convention (z up): the bounding-box centre is moved to x = y = 0, the largest bounding-box side is
scaled to 2, and the lowest point is placed on the ground plane ``z = ground_z`` (-1.0 by default,
-0.5 for airplanes).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = ["FileFrame", "Normalization", "fit_normalization", "normalize_vertices"]


def _as_points(points: np.ndarray, name: str) -> np.ndarray:
    array = np.asarray(points)
    if array.ndim != 2 or array.shape[1] != 3:
        raise ValueError(f"{name} must have shape (N, 3), got {array.shape}")
    return array


def _out_dtype(array: np.ndarray) -> np.dtype:
    # Keep float32 inputs float32 (stored samples are float32); everything else becomes float64.
    return array.dtype if np.issubdtype(array.dtype, np.floating) else np.dtype(np.float64)


@dataclass
class Normalization:
    """Uniform scale followed by a translation: ``normalized = points * scale + offset``.

    Attributes:
        scale: positive uniform scale factor.
        offset: (3,) translation applied after scaling.
    """

    scale: float
    offset: np.ndarray = field(default_factory=lambda: np.zeros(3))

    def __post_init__(self) -> None:
        self.scale = float(self.scale)
        if not np.isfinite(self.scale) or self.scale <= 0.0:
            raise ValueError(f"Normalization.scale must be a positive finite number, got {self.scale}")
        offset = np.asarray(self.offset, dtype=np.float64).reshape(-1)
        if offset.shape != (3,) or not np.all(np.isfinite(offset)):
            raise ValueError(f"Normalization.offset must be 3 finite numbers, got {self.offset!r}")
        self.offset = offset

    def apply(self, points: np.ndarray) -> np.ndarray:
        """Map original points (N, 3) to the normalised frame (N, 3)."""
        array = _as_points(points, "points")
        return (array.astype(np.float64) * self.scale + self.offset).astype(_out_dtype(array))

    def invert(self, points: np.ndarray) -> np.ndarray:
        """Map normalised points (N, 3) back to the original frame (N, 3)."""
        array = _as_points(points, "points")
        return ((array.astype(np.float64) - self.offset) / self.scale).astype(_out_dtype(array))

    def to_dict(self) -> dict[str, float | list[float]]:
        """Plain-JSON form ``{"scale": float, "offset": [x, y, z]}``."""
        return {"scale": self.scale, "offset": [float(v) for v in self.offset]}

    @classmethod
    def from_dict(cls, data: dict) -> Normalization:
        """Inverse of :meth:`to_dict`."""
        return cls(scale=float(data["scale"]), offset=np.asarray(data["offset"], dtype=np.float64))


def fit_normalization(bbox_min: np.ndarray, bbox_max: np.ndarray, ground_z: float = -1.0) -> Normalization:
    """Normalisation for a bounding box given by its (3,) corners.

    Raises:
        ValueError: on non-finite corners, ``bbox_max < bbox_min`` or a zero-size box.
    """
    lo = np.asarray(bbox_min, dtype=np.float64).reshape(-1)
    hi = np.asarray(bbox_max, dtype=np.float64).reshape(-1)
    if lo.shape != (3,) or hi.shape != (3,):
        raise ValueError(f"bbox_min and bbox_max must have 3 entries, got {lo.shape} and {hi.shape}")
    if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
        raise ValueError(f"bounding box has non-finite coordinates: min={lo}, max={hi}")
    if not np.isfinite(ground_z):
        raise ValueError(f"ground_z must be finite, got {ground_z}")
    extent = hi - lo
    if np.any(extent < 0):
        raise ValueError(f"bbox_max {hi} is below bbox_min {lo}")
    largest = float(extent.max())
    if largest <= 0.0:
        raise ValueError(f"bounding box has zero size (min={lo}, max={hi})")
    scale = 2.0 / largest
    centre = 0.5 * (lo + hi)
    offset = np.array([-centre[0] * scale, -centre[1] * scale, float(ground_z) - lo[2] * scale])
    return Normalization(scale=scale, offset=offset)


def normalize_vertices(vertices: np.ndarray, ground_z: float = -1.0) -> tuple[np.ndarray, Normalization]:
    """Normalise mesh vertices (V, 3); returns the normalised (V, 3) vertices and the transform.

    Raises:
        ValueError: on empty input, NaN/inf coordinates or a zero-size bounding box.
    """
    array = _as_points(vertices, "vertices")
    if array.shape[0] == 0:
        raise ValueError("vertices is empty (shape (0, 3)); cannot normalise")
    if not np.all(np.isfinite(array)):
        bad = int(np.count_nonzero(~np.isfinite(array).all(axis=1)))
        raise ValueError(f"vertices contain NaN or inf coordinates ({bad} of {array.shape[0]} rows)")
    norm = fit_normalization(array.min(axis=0), array.max(axis=0), ground_z=ground_z)
    return norm.apply(array), norm


@dataclass
class FileFrame:
    """Where a mesh file's coordinates go in the model's frame, and back: first the proper rotation that
    converts the file's axes (``geometry.axes.up_rotation``), then the normalisation of the rotated mesh.
    ``to_file`` is the exact inverse of ``to_model``, so what is made in the model's frame (a reconstruction,
    an edit, handles) can be written back over the file in its own axes and scale.

    Attributes:
        rotation: (3, 3) proper rotation, ``rotated = points @ rotation.T``.
        normalization: the Normalization of the rotated points.
    """

    rotation: np.ndarray
    normalization: Normalization

    def __post_init__(self) -> None:
        r = np.asarray(self.rotation, dtype=np.float64)
        if r.shape != (3, 3) or not np.allclose(r @ r.T, np.eye(3), atol=1e-9) or np.linalg.det(r) < 0:
            raise ValueError(f"FileFrame.rotation must be a proper 3x3 rotation, got {self.rotation!r}")
        self.rotation = r

    def to_model(self, points: np.ndarray) -> np.ndarray:
        """File coordinates (N, 3) -> the model's normalised frame (N, 3)."""
        array = _as_points(points, "points")
        return self.normalization.apply((array.astype(np.float64) @ self.rotation.T).astype(_out_dtype(array)))

    def to_file(self, points: np.ndarray) -> np.ndarray:
        """Model-frame points (N, 3) -> the file's coordinates (N, 3)."""
        array = _as_points(points, "points")
        back = self.normalization.invert(array.astype(np.float64)) @ self.rotation
        return back.astype(_out_dtype(array))

    def to_dict(self) -> dict:
        """Plain-JSON form ``{"rotation": 3x3 nested list, "scale": float, "offset": [x, y, z]}``."""
        return {"rotation": self.rotation.tolist(), **self.normalization.to_dict()}

    @classmethod
    def from_dict(cls, data: dict) -> FileFrame:
        """Inverse of :meth:`to_dict`."""
        return cls(np.asarray(data["rotation"], dtype=np.float64), Normalization.from_dict(data))
