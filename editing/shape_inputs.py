"""What the editing API accepts as a shape, resolved to the encoder's input.

A shape is one of
- a collection shape id (``str``) or index (``int``) of the run's prepared collection,
- a mesh file path (``str`` / ``Path``), or a :class:`MeshFile` naming the file's up (and forward) axis:
  converted to z-up (by default the way the run's collection was prepared), normalised like the collection,
  signed distance at the fixed encoder positions; :meth:`ShapeInputs.frame` keeps the transform so that
  what is made of it can be written back in the file's own axes and scale,
- SDF samples ``(N, 4)`` (xyz + signed distance), normally at the fixed encoder positions,
- a :class:`~editing.codec.Latent` (used as is).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from datamodules.mesh_folder import load_normalized_mesh
from datamodules.procedural import family_forward, family_ground_z
from datamodules.sources import ShapeGeometry, compute_samples
from editing.codec import Latent
from geometry.axes import AXES, up_rotation
from geometry.mesh_sdf import mesh_signed_distance
from geometry.normalize import FileFrame
from geometry.sampling import sample_mesh_surface, uniform_positions

#: File suffixes treated as mesh paths even when the file is missing (to name the missing file).
MESH_SUFFIXES = (".obj", ".ply", ".off", ".stl", ".glb", ".gltf")


@dataclass(frozen=True)
class MeshFile:
    """A mesh file with the axes it was made in. up_axis: the file's up axis (one of
    ``geometry.axes.AXES``); forward_axis: the file's axis its front points along, turned onto the
    collection's forward direction (only where the collection has one, e.g. airplanes' nose toward +y).
    None: the run's convention (the collection's up axis, ``data.up_axis``; no turn about the vertical)."""

    path: str | Path
    up_axis: str | None = None
    forward_axis: str | None = None


ShapeLike = str | int | Path | np.ndarray | torch.Tensor | Latent | MeshFile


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


def in_file_frame(mesh: Any, frame: FileFrame | None) -> Any:
    """A copy of a model-frame mesh or point cloud (trimesh) moved into a file's axes and scale by
    ``frame.to_file`` (the mesh itself when frame is None). The rotation is proper and the scale positive,
    so faces keep their orientation; vertex colours are kept."""
    if frame is None:
        return mesh
    moved = mesh.copy()
    moved.vertices = frame.to_file(np.asarray(mesh.vertices, dtype=np.float64))
    return moved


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

    @property
    def default_up_axis(self) -> str:
        """The up axis the run's collection was prepared in (its manifest's, e.g. "y" for a ShapeNet
        folder): a mesh file is read the same way unless told otherwise. "z" without a collection."""
        up_axis = None if self.collection is None else manifest_value(self.collection, "up_axis")
        return up_axis if up_axis in AXES else "z"

    @property
    def forward(self) -> str | None:
        """The collection's forward direction in the normalised frame (a procedural family's, e.g. "y" for
        airplanes; a manifest's "forward" key), None where it has none."""
        if self.collection is None:
            return None
        forward = manifest_value(self.collection, "forward")
        family = manifest_value(self.collection, "family")
        if forward is None and family and manifest_value(self.collection, "source") == "procedural":
            try:
                forward = family_forward(str(family))
            except ValueError:  # an unknown family: no forward direction
                forward = None
        return forward if forward in AXES else None

    def mesh_file(self, shape: Any) -> MeshFile | None:
        """The MeshFile a shape argument names (a MeshFile, or a path that is not a collection id), else None."""
        if isinstance(shape, MeshFile):
            return shape
        if isinstance(shape, (str, Path)) and not self.is_collection_id(shape):
            return MeshFile(shape)
        return None

    def orientation(self, file: MeshFile) -> tuple[str, str | None]:
        """(up axis, forward axis or None) a file is read with: its own, else the run's default up axis.
        Raises ValueError naming a bad axis, or a forward axis where the collection defines no front."""
        up = self.default_up_axis if file.up_axis is None else file.up_axis
        if up not in AXES:
            raise ValueError(f"up axis must be one of {', '.join(AXES)}, got {up!r}")
        if file.forward_axis is not None and self.forward is None:
            raise ValueError(
                f"forward axis {file.forward_axis!r} given, but this run's collection defines no forward "
                "direction (only the up axis can be set)"
            )
        up_rotation(up, file.forward_axis, self.forward)  # checks the forward axis against the up axis
        return up, file.forward_axis

    def load_file(self, shape: MeshFile | str | Path) -> tuple[Any, FileFrame]:
        """Read a mesh file, convert its axes to z-up and normalise it like the collection (centred, largest
        side 2, lowest point on ground_z) -> (trimesh.Trimesh, the FileFrame from the file's coordinates).

        Raises FileNotFoundError for a missing file, ValueError naming the file when it is unreadable or
        an axis when it is not allowed.
        """
        file = shape if isinstance(shape, MeshFile) else MeshFile(shape)
        up, forward = self.orientation(file)
        rotation = up_rotation(up, forward, self.forward)
        mesh, norm = load_normalized_mesh(file.path, ground_z=self.ground_z, rotation=rotation)
        return mesh, FileFrame(rotation, norm)

    def load_mesh(self, path: MeshFile | str | Path) -> Any:
        """:meth:`load_file`'s normalised mesh (trimesh.Trimesh)."""
        return self.load_file(path)[0]

    def frame(self, shape: Any) -> FileFrame | None:
        """The FileFrame of a shape given as a mesh file (None for any other shape): ``frame.to_file``
        takes what is made in the model's frame back over the file."""
        file = self.mesh_file(shape)
        return None if file is None else self.load_file(file)[1]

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
        if isinstance(shape, (str, Path, MeshFile)):
            file = self.mesh_file(shape)
            p = Path(file.path)
            if not p.exists() and p.suffix.lower() not in MESH_SUFFIXES:
                if self.collection is None:
                    raise ValueError(
                        f"shape {str(shape)!r} is not an existing mesh file, and this editor has no collection to look it up in"
                    )
                ids = list(self.collection.shape_ids)
                raise ValueError(
                    f"shape {str(shape)!r} is neither a collection shape id (e.g. {ids[:3]}), an index 0..{len(ids) - 1}, nor a mesh file"
                )
            mesh = self.load_mesh(file)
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
            file = self.mesh_file(shape)
            if file is None or not Path(file.path).exists():
                self.resolve(shape)  # raises the error that names what the shape is not
            mesh = self.load_mesh(file)  # type: ignore[arg-type]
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
        if isinstance(shape, (str, Path, MeshFile)):
            mesh = self.load_mesh(shape)
            pts, _, _ = sample_mesh_surface(mesh, 2048, seed)
            return np.asarray(pts, dtype=np.float32)
        raise ValueError(
            f"segment needs points (M, 3) for {describe(shape)}: only collection shapes and mesh files have default surface points"
        )
