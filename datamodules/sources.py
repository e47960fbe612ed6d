"""Shape sources: what a collection contains and, per item, its geometry as two callables.

Every source reduces a shape to :class:`ShapeGeometry` (``signed_distance`` and ``sample_surface``) in
normalised coordinates, and :func:`compute_samples` turns any geometry into the cached arrays. Items
and settings are small picklable dataclasses so worker processes can rebuild the geometry themselves.
"""

from __future__ import annotations

import difflib
import hashlib
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from datamodules.config import DataConfig
from datamodules.mesh_folder import default_ground_z, ignored_files, is_supported, list_mesh_files, load_normalized_mesh
from geometry.mesh_sdf import MeshSignedDistance
from geometry.sampling import near_surface_positions, sample_mesh_surface

__all__ = [
    "SourceItem",
    "GeometrySettings",
    "ShapeGeometry",
    "CollectionSource",
    "resolve_source",
    "load_geometry",
    "compute_samples",
    "shape_seed",
    "SAMPLE_KEYS",
]

SAMPLE_KEYS = ("uniform_sdf", "near_points", "near_sdf", "surface_points", "surface_normals", "surface_labels")
# Offset (normalised units, shapes are 2 wide) used to test on which side of a sampled face the
# outside lies, so stored normals agree with the SDF sign even where the file's faces are flipped.
_NORMAL_PROBE = 1e-3


@dataclass(frozen=True)
class SourceItem:
    """One shape of a collection. ``kind`` is "procedural" (``family``, ``index``) or "mesh" (``path``)."""

    shape_id: str
    kind: str
    index: int = -1
    family: str | None = None
    path: str | None = None

    def describe(self) -> str:
        """The file, or ``procedural:<family>:<index>``: what failure messages name."""
        return self.path if self.path is not None else f"procedural:{self.family}:{self.index}"


@dataclass(frozen=True)
class GeometrySettings:
    """Resolved per-shape settings (no "auto" or None left)."""

    seed: int
    up_axis: str
    ground_z: float
    sign_type: str = "fast_winding_number"
    remove_internal_faces: bool = True
    rare_share: float = 0.0  # procedural: share of rare designs (`procedural.make_shape`)


def _settings_identity(settings: GeometrySettings) -> dict[str, Any]:
    """The settings as they enter a cache's identity."""
    return asdict(settings)


@dataclass
class ShapeGeometry:
    """A shape in normalised coordinates.

    ``signed_distance(points (N,3)) -> (N,)`` negative inside; ``sample_surface(n, seed) ->
    (points (n,3), normals (n,3), labels (n,) int | None)``; ``sample_points(n, seed) -> (n,3)``
    optional (defaults to the points of ``sample_surface``).
    """

    signed_distance: Callable[[np.ndarray], np.ndarray]
    sample_surface: Callable[[int, int], tuple[np.ndarray, np.ndarray, np.ndarray | None]]
    info: dict[str, Any] = field(default_factory=dict)
    # Optional cheaper ``(n, seed) -> points (n, 3)`` for when normals and labels are not needed.
    sample_points: Callable[[int, int], np.ndarray] | None = None


@dataclass
class CollectionSource:
    """A resolved collection: name, items in order, settings, label names, and what the cache hashes;
    for a mesh folder also its root and the files it holds that no reader takes (`ignored`, not hashed)."""

    name: str
    items: list[SourceItem]
    settings: GeometrySettings
    label_names: list[str] | None
    identity: dict[str, Any]
    root: str | None = None
    ignored: list[str] = field(default_factory=list)


def shape_seed(seed: int, shape_id: str) -> int:
    """Per-shape sample seed from the collection seed and the id, independent of the item's position."""
    digest = hashlib.sha256(f"{int(seed)}:{shape_id}".encode()).digest()
    return int.from_bytes(digest[:4], "little") & 0x3FFFFFFF


def _procedural():
    # Imported lazily: mesh-only use should not need the procedural package.
    import datamodules.procedural as procedural

    return procedural


def _resolve_family(family: str) -> str:
    names = list(_procedural().FAMILIES)
    for candidate in (family, f"{family}s", family.rstrip("s")):
        if candidate in names:
            return candidate
    close = difflib.get_close_matches(family, names, n=3)
    hint = f"; did you mean {', '.join(close)}?" if close else ""
    raise ValueError(f"unknown procedural family {family!r}: valid families are {', '.join(names)}{hint}")


def generator_identity(source: str, family: str) -> dict[str, int]:
    """``{"generator_version": v}`` for a procedural collection (`data.source`, `data.family`) whose generator is
    past version 1, else ``{}``: what a cache's identity and the prepare stage's key add for the generator
    (`Family.version`)."""
    if source != "procedural":
        return {}
    version = _procedural().family_version(_resolve_family(family))
    return {"generator_version": version} if version != 1 else {}


def resolve_source(cfg: DataConfig) -> CollectionSource:
    """Items and settings for a config; fails fast on a missing folder or an empty collection.

    Raises:
        FileNotFoundError: the mesh folder does not exist.
        ValueError: bad config values, unknown family, or a folder without any mesh file.
    """
    cfg.validate()
    counts = {"n_uniform": int(cfg.n_uniform), "n_near": int(cfg.n_near), "n_surface": int(cfg.n_surface)}
    if cfg.source == "procedural":
        procedural = _procedural()
        family = _resolve_family(cfg.family)
        family_z = float(procedural.family_ground_z(family))
        ground_z = family_z if cfg.ground_z is None else float(cfg.ground_z)
        try:  # here, before any shape is built: in prepare's workers it would fail every shape alone
            procedural.check_rare_share(family, cfg.rare_share)
        except ValueError as exc:
            raise ValueError(f"data.rare_share: {exc}") from None
        settings = GeometrySettings(
            seed=int(cfg.seed), up_axis="z", ground_z=ground_z, rare_share=float(cfg.rare_share)
        )
        items = [
            SourceItem(shape_id=f"{family}_{i:05d}", kind="procedural", index=i, family=family)
            for i in range(int(cfg.n_shapes))
        ]
        identity = {
            "source": "procedural",
            "family": family,
            "n_shapes": int(cfg.n_shapes),
            **_settings_identity(settings),
            **generator_identity(cfg.source, family),
        }
        return CollectionSource(
            family, items, settings, list(procedural.family_label_names(family)), {**identity, **counts}
        )
    root = Path(str(cfg.root)).expanduser()
    entries = list_mesh_files(root)
    if not any(is_supported(e) for e in entries):
        raise ValueError(
            f"mesh folder {str(root)!r} holds no mesh files (.obj/.off/.ply/.stl/.glb, searched recursively)"
        )
    if cfg.max_meshes:
        entries = entries[: int(cfg.max_meshes)]
    up_axis = cfg.up_axis if cfg.up_axis != "auto" else ("y" if entries[0].layout.startswith("shapenet") else "z")
    ground_z = default_ground_z(entries) if cfg.ground_z is None else float(cfg.ground_z)
    settings = GeometrySettings(
        seed=int(cfg.seed),
        up_axis=up_axis,
        ground_z=ground_z,
        sign_type=cfg.sign_type,
        remove_internal_faces=bool(cfg.remove_internal_faces),
    )
    items = [SourceItem(shape_id=e.shape_id, kind="mesh", path=e.path) for e in entries]
    resolved_root = str(root.resolve())
    identity = {
        "source": "mesh_folder",
        "root": resolved_root,
        "layout": entries[0].layout,
        "max_meshes": int(cfg.max_meshes),
        **_settings_identity(settings),
        **counts,
    }
    return CollectionSource(
        root.resolve().name or "meshes", items, settings, None, identity, resolved_root, ignored_files(root)
    )


def _procedural_geometry(item: SourceItem, settings: GeometrySettings) -> ShapeGeometry:
    procedural = _procedural()
    shape = procedural.make_shape(item.family, item.index, settings.seed, settings.rare_share)
    shift = np.array([0.0, 0.0, settings.ground_z - float(procedural.family_ground_z(item.family))])

    def signed_distance(points: np.ndarray) -> np.ndarray:
        return np.asarray(shape.sdf(np.asarray(points, dtype=np.float64) - shift))

    def sample_surface(n: int, seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
        points, normals, labels = shape.sample_surface(n, seed)
        return np.asarray(points) + shift, np.asarray(normals), None if labels is None else np.asarray(labels)

    return ShapeGeometry(signed_distance, sample_surface, {"params": getattr(shape, "params", {})})


def _mesh_geometry(item: SourceItem, settings: GeometrySettings) -> ShapeGeometry:
    import trimesh

    mesh, norm = load_normalized_mesh(item.path, up_axis=settings.up_axis, ground_z=settings.ground_z)
    sdf = MeshSignedDistance(
        np.asarray(mesh.vertices),
        np.asarray(mesh.faces),
        sign_type=settings.sign_type,  # type: ignore[arg-type]
        remove_internal=settings.remove_internal_faces,
    )
    # Surface samples come from the boundary faces only: points on internal faces lie inside the solid.
    boundary = trimesh.Trimesh(sdf.vertices, sdf.distance_faces, process=False)

    def sample_points(n: int, seed: int) -> np.ndarray:
        return sample_mesh_surface(boundary, n, seed)[0]

    def sample_surface(n: int, seed: int) -> tuple[np.ndarray, np.ndarray, None]:
        points, normals, _ = sample_mesh_surface(boundary, n, seed)
        probe = points.astype(np.float64) + _NORMAL_PROBE * normals
        flip = np.abs(sdf.winding_number(probe)) > 0.5  # normal points into the solid
        normals = np.where(flip[:, None], -normals, normals)
        return points, normals, None

    info = {
        "n_faces": int(len(mesh.faces)),
        "n_internal_faces": sdf.n_internal_faces,
        "normalization": norm.to_dict(),
    }
    return ShapeGeometry(sdf, sample_surface, info, sample_points)


def load_geometry(item: SourceItem, settings: GeometrySettings) -> ShapeGeometry:
    """The geometry of one item (procedural: make_shape; mesh: load, normalise, winding-number SDF).

    Raises:
        ValueError / FileNotFoundError: the item cannot be loaded (message names the file).
    """
    if item.kind == "procedural":
        return _procedural_geometry(item, settings)
    if item.kind == "mesh":
        return _mesh_geometry(item, settings)
    raise ValueError(f"unknown item kind {item.kind!r} for {item.shape_id!r}")


def _check(name: str, array: np.ndarray, shape: tuple[int, ...]) -> np.ndarray:
    if array.shape != shape:
        raise ValueError(f"{name} has shape {array.shape}, expected {shape}")
    if array.dtype.kind == "f" and not np.all(np.isfinite(array)):
        raise ValueError(f"{name} contains NaN or inf ({int(np.count_nonzero(~np.isfinite(array)))} values)")
    return array


def compute_samples(
    geometry: ShapeGeometry, uniform_positions: np.ndarray, n_near: int, n_surface: int, seed: int
) -> dict[str, np.ndarray]:
    """All cached arrays of one shape.

    Args:
        geometry: the shape.
        uniform_positions: (n_uniform, 3) positions shared by the collection.
        n_near: near-surface samples (Gaussian around fresh surface points, two scales).
        n_surface: surface points.
        seed: per-shape seed (see :func:`shape_seed`).

    Returns:
        ``uniform_sdf (n_uniform,)``, ``near_points (n_near,3)``, ``near_sdf (n_near,)``,
        ``surface_points (n_surface,3)``, ``surface_normals (n_surface,3)`` float32 and
        ``surface_labels (n_surface,)`` int16 (-1 when unknown).

    Raises:
        ValueError: non-finite values, wrong shapes, or a shape without interior (no negative SDF).
    """
    uniform = np.asarray(uniform_positions, dtype=np.float32)
    n_uniform = uniform.shape[0]
    points, normals, labels = geometry.sample_surface(int(n_surface), seed)
    points = _check("surface_points", np.asarray(points, dtype=np.float32), (n_surface, 3))
    normals = _check("surface_normals", np.asarray(normals, dtype=np.float32), (n_surface, 3))
    if labels is None:
        labels = np.full(n_surface, -1, dtype=np.int16)
    labels = _check("surface_labels", np.asarray(labels).astype(np.int16), (n_surface,))
    if geometry.sample_points is not None:
        base = geometry.sample_points(int(n_near), seed + 1)
    else:
        base = geometry.sample_surface(int(n_near), seed + 1)[0]
    near_points = near_surface_positions(np.asarray(base), int(n_near), seed + 2)
    near_sdf = _check("near_sdf", np.asarray(geometry.signed_distance(near_points), dtype=np.float32), (n_near,))
    uniform_sdf = _check("uniform_sdf", np.asarray(geometry.signed_distance(uniform), dtype=np.float32), (n_uniform,))
    if not (np.any(near_sdf < 0) or np.any(uniform_sdf < 0)):
        raise ValueError(
            "the shape encloses no volume: no sample has a negative signed distance (open or inside-out mesh)"
        )
    return {
        "uniform_sdf": uniform_sdf,
        "near_points": _check("near_points", near_points.astype(np.float32), (n_near, 3)),
        "near_sdf": near_sdf,
        "surface_points": points,
        "surface_normals": normals,
        "surface_labels": labels,
    }
