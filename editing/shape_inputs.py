"""What the editing API accepts as a shape, resolved to the encoder's input.

A shape is one of
- a collection shape id (``str``) or index (``int``) of the run's prepared collection,
- a mesh file path (``str`` / ``Path``; normalised like the collection, signed distance at the fixed
  encoder positions),
- SDF samples ``(N, 4)`` (xyz + signed distance), normally at the fixed encoder positions,
- a :class:`~editing.codec.Latent` (used as is).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import torch

from datamodules.mesh_folder import load_normalized_mesh
from datamodules.procedural import family_ground_z
from datamodules.sources import ShapeGeometry, compute_samples
from editing.codec import Latent
from geometry.mesh_sdf import mesh_signed_distance
from geometry.sampling import sample_mesh_surface, uniform_positions

#: File suffixes treated as mesh paths even when the file is missing (to name the missing file).
MESH_SUFFIXES = (".obj", ".ply", ".off", ".stl", ".glb", ".gltf")

ShapeLike = str | int | Path | np.ndarray | torch.Tensor | Latent


def describe(shape: Any) -> str:
    """A short description of a shape argument for error messages."""
    if isinstance(shape, (np.ndarray, torch.Tensor)):
        return f"array of shape {tuple(shape.shape)}"
    return repr(shape)


def is_index(value: Any) -> bool:
    """An integer that is not a bool (a collection index)."""
    return isinstance(value, (int, np.integer)) and not isinstance(value, bool)


def manifest_value(collection: Any, key: str) -> Any:
    """A key of a collection's manifest, at the top level or one level down (e.g. 'geometry_settings')."""
    manifest = getattr(collection, "manifest", None)
    if not manifest:
        try:
            manifest = json.loads((Path(collection.root) / "manifest.json").read_text())
        except (OSError, json.JSONDecodeError, AttributeError, TypeError):
            return None
    if not isinstance(manifest, dict):
        return None
    if manifest.get(key) is not None:
        return manifest[key]
    for value in manifest.values():
        if isinstance(value, dict) and value.get(key) is not None:
            return value[key]
    return None


class ShapeInputs:
    """Resolves shapes against a collection (None: SDF samples and latents only) and the fixed encoder
    positions ``encode_positions`` (n, 3), rows ``encode_index`` (n,) of the collection's uniform samples."""

    def __init__(self, collection: Any | None, encode_positions: np.ndarray, encode_index: np.ndarray) -> None:
        self.collection = collection
        self.encode_positions = encode_positions
        self.encode_index = encode_index
        self._ground_z: float | None = None

    def collection_id(self, shape: str | int) -> str:
        """Collection shape id for an id or index; raises ValueError naming the allowed range/ids."""
        if self.collection is None:
            raise ValueError(f"shape {shape!r} names a collection item, but this editor has no collection")
        ids = list(self.collection.shape_ids)
        if is_index(shape):
            i = int(shape)
            if not 0 <= i < len(ids):
                raise ValueError(
                    f"shape index {i} is out of range: the collection has {len(ids)} shapes (0..{len(ids) - 1})"
                )
            return ids[i]
        if shape in ids:
            return str(shape)
        raise ValueError(f"shape id {shape!r} is not in the collection (examples: {ids[:3]})")

    def is_collection_id(self, shape: Any) -> bool:
        return self.collection is not None and isinstance(shape, str) and shape in set(self.collection.shape_ids)

    @property
    def ground_z(self) -> float:
        """Height of the collection's ground plane (from its manifest); -1.0 when unknown (paper default)."""
        if self._ground_z is None:
            gz: Any = None
            if self.collection is not None:
                gz = manifest_value(self.collection, "ground_z")
                if gz is None:
                    family = manifest_value(self.collection, "family")
                    if family:
                        try:
                            gz = family_ground_z(str(family))
                        except Exception:  # noqa: BLE001 - unknown family: fall back to the default
                            gz = None
            self._ground_z = float(gz) if gz is not None else -1.0
        return self._ground_z

    def load_mesh(self, path: str | Path) -> Any:
        """Read a mesh file and normalise it like the collection (its up axis converted to z, centred,
        largest side 2, lowest point on ground_z) -> trimesh.Trimesh.

        Raises FileNotFoundError for a missing file, ValueError naming the file when it is unreadable.
        """
        up_axis = None
        if self.collection is not None:
            up_axis = manifest_value(self.collection, "up_axis")
        if up_axis not in ("x", "y", "z"):
            up_axis = "z"
        mesh, _ = load_normalized_mesh(path, up_axis=up_axis, ground_z=self.ground_z)
        return mesh

    def resolve(self, shape: ShapeLike) -> tuple[str, Any]:
        """Resolve a shape to ("sdf", (n,) tensor at the fixed positions), ("cloud", (N, 4) tensor) or
        ("latent", Latent)."""
        if isinstance(shape, Latent):
            return "latent", shape
        if isinstance(shape, (np.ndarray, torch.Tensor)):
            arr = torch.as_tensor(np.asarray(shape, dtype=np.float32) if isinstance(shape, np.ndarray) else shape)
            arr = arr.detach().float().cpu()
            if arr.ndim != 2 or arr.shape[1] != 4 or arr.shape[0] == 0:
                raise ValueError(f"SDF samples must have shape (N, 4) (xyz + distance), got {tuple(arr.shape)}")
            if not torch.isfinite(arr).all():
                raise ValueError("SDF samples contain NaN or infinite values; all must be finite")
            pos = torch.from_numpy(self.encode_positions)
            if arr.shape[0] == pos.shape[0] and torch.allclose(arr[:, :3], pos, atol=1e-5):
                return "sdf", arr[:, 3]
            return "cloud", arr
        if is_index(shape):
            return "sdf", self.collection_sdf(self.collection_id(shape))
        if isinstance(shape, str) and self.is_collection_id(shape):
            return "sdf", self.collection_sdf(shape)
        if isinstance(shape, (str, Path)):
            p = Path(shape)
            if not p.exists() and p.suffix.lower() not in MESH_SUFFIXES:
                if self.collection is None:
                    raise ValueError(
                        f"shape {str(shape)!r} is not an existing mesh file, and this editor has no collection to look it up in"
                    )
                ids = list(self.collection.shape_ids)
                raise ValueError(
                    f"shape {str(shape)!r} is neither a collection shape id (e.g. {ids[:3]}), an index 0..{len(ids) - 1}, nor a mesh file"
                )
            mesh = self.load_mesh(p)
            sdf = mesh_signed_distance(
                np.asarray(mesh.vertices, dtype=np.float64), np.asarray(mesh.faces), self.encode_positions
            )
            return "sdf", torch.from_numpy(np.asarray(sdf, dtype=np.float32))
        raise ValueError(
            f"cannot use {describe(shape)} as a shape: expected a collection shape id or index, a mesh file path, "
            "SDF samples (N, 4) or a Latent"
        )

    def collection_sdf(self, shape_id: str) -> torch.Tensor:
        """(n,) signed distances of a collection shape at the fixed encoder positions."""
        data = self.collection.load(shape_id)
        return torch.from_numpy(np.asarray(data["uniform_sdf"], dtype=np.float32)[self.encode_index])

    def own_id(self, shape: Any) -> str | None:
        """The collection id a shape argument names (an index or an id), None for any other shape."""
        if is_index(shape):
            return list(self.collection.shape_ids)[int(shape)]
        return shape if self.is_collection_id(shape) else None

    def fit_samples(self, shape: ShapeLike, n: int, seed: int = 0) -> np.ndarray:
        """SDF samples `(M, 4)` to fit a latent to: n near-surface samples beside n uniform ones in the box
        (near ones alone leave the far field free to grow spurious surface), drawn seeded. A collection
        shape gives its prepared samples, a mesh file fresh ones made as `shape-edit prepare` makes them
        (its normalised mesh's exact SDF), SDF samples `(N, 4)` are used as given. Raises ValueError for
        a Latent, which has no samples."""
        if isinstance(shape, Latent):
            raise ValueError("fitting a latent needs the shape's SDF samples: a Latent has none (pass the shape)")
        if isinstance(shape, (np.ndarray, torch.Tensor)):
            self.resolve(shape)  # checks the array's shape and values
            return np.asarray(torch.as_tensor(shape).detach().float().cpu().numpy(), dtype=np.float32)
        if is_index(shape) or self.is_collection_id(shape):
            data = self.collection.load(self.collection_id(shape))  # type: ignore[arg-type]
            positions = self.collection.uniform_positions
        else:
            if not isinstance(shape, (str, Path)) or not Path(shape).exists():
                self.resolve(shape)  # raises the error that names what the shape is not
            mesh = self.load_mesh(shape)  # type: ignore[arg-type]
            vertices, faces = np.asarray(mesh.vertices, dtype=np.float64), np.asarray(mesh.faces)
            geometry = ShapeGeometry(
                lambda p: mesh_signed_distance(vertices, faces, p),
                lambda m, s: (*sample_mesh_surface(mesh, m, s)[:2], None),
            )
            positions = uniform_positions(n, seed=seed)
            data = compute_samples(geometry, positions, n_near=n, n_surface=1, seed=seed)
        rng = np.random.default_rng(seed)
        near = rng.choice(len(data["near_sdf"]), min(n, len(data["near_sdf"])), replace=False)
        far = rng.choice(len(positions), min(n, len(positions)), replace=False)
        xyz = np.concatenate([data["near_points"][near], positions[far]])
        sdf = np.concatenate([data["near_sdf"][near], data["uniform_sdf"][far]])
        return np.concatenate([xyz, sdf[:, None]], axis=1).astype(np.float32)

    def default_points(self, shape: ShapeLike, seed: int = 0) -> np.ndarray:
        """Surface points (M, 3) to segment: the collection's surface points of a collection shape, or
        2048 points sampled (seeded) on a mesh file's normalised surface."""
        if is_index(shape) or self.is_collection_id(shape):
            sid = self.collection_id(shape)  # type: ignore[arg-type]
            return np.asarray(self.collection.load(sid)["surface_points"], dtype=np.float32)
        if isinstance(shape, (str, Path)):
            mesh = self.load_mesh(shape)
            pts, _, _ = sample_mesh_surface(mesh, 2048, seed)
            return np.asarray(pts, dtype=np.float32)
        raise ValueError(
            f"segment needs points (M, 3) for {describe(shape)}: only collection shapes and mesh files have default surface points"
        )
