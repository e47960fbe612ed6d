"""The one editing API: encode, decode, edit with manifold projection, style transfer, variations,
segmentation and the two latent-space measurements of the paper (Sections 3.4, 4.3, Appendix B).

Every caller (the ``shape-edit`` CLI, the callbacks, the evaluation and the browser editor) goes through
:class:`ShapeEditor`. All public methods run under ``torch.no_grad()`` with the module in eval mode and
restore the module's previous train/eval mode afterwards, so callbacks may call them during training.

Shapes are given as one of
- a collection shape id (``str``) or index (``int``) of the run's prepared collection,
- a mesh file path (``str`` / ``Path``; normalised like the collection, signed distance at the fixed
  encoder positions),
- SDF samples ``(N, 4)`` (xyz + signed distance), normally at :attr:`ShapeEditor.encode_positions`,
- a :class:`Latent` (used as is).
"""

from __future__ import annotations

import contextlib
import functools
import json
import math
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Iterator, Mapping, Sequence, Union

import numpy as np
import torch

#: Uniform SDF samples and edit targets live in this box (paper: [-1.1, 1.1]^3).
BOX_BOUND = 1.1
#: Points decoded per forward pass (latents x points); keeps memory bounded on a 2-core CPU.
MAX_POINTS_PER_PASS = 262_144
#: Points encoded per forward pass (latents x points): 16 clouds of 4096 points.
MAX_ENCODE_POINTS_PER_PASS = 65_536
#: File suffixes treated as mesh paths even when the file is missing (to name the missing file).
MESH_SUFFIXES = (".obj", ".ply", ".off", ".stl", ".glb", ".gltf")


@dataclass
class Latent:
    """A shape's latent code.

    handles: (k, 3) float32 tensor, the handle points (on the surface, normalised coordinates).
    style: (S,) float32 tensor, the style vector.
    """

    handles: torch.Tensor
    style: torch.Tensor

    def __post_init__(self) -> None:
        self.handles = torch.as_tensor(self.handles, dtype=torch.float32).detach().cpu()
        self.style = torch.as_tensor(self.style, dtype=torch.float32).detach().cpu()
        if self.handles.ndim != 2 or self.handles.shape[1] != 3:
            raise ValueError(f"Latent.handles must have shape (k, 3), got {tuple(self.handles.shape)}")
        if self.style.ndim != 1:
            raise ValueError(f"Latent.style must have shape (S,), got {tuple(self.style.shape)}")

    def clone(self) -> "Latent":
        return Latent(self.handles.clone(), self.style.clone())


@dataclass
class EditResult:
    """Outcome of :meth:`ShapeEditor.edit`.

    latent: the edited latent (style = the original style).
    trajectory: one dict per round, round 0 being the start:
        ``{"round": int, "handles": (k, 3) nested list (after re-encoding), "distance_to_target":
        {index: float}, "progress": float | None (mean decrease of the edited handles' distance in that
        round), "requested": {index: [x, y, z]} | None (where the round put the edited handles before
        decoding)}``.
    rounds: number of projection rounds run (0 when every target was already within reach).
    stopped_because: ``"max_rounds"``, ``"min_progress"`` or ``"target_reached"``.
    """

    latent: Latent
    trajectory: list[dict]
    rounds: int
    stopped_because: str


@dataclass
class EditRetention:
    """Outcome of :meth:`ShapeEditor.edit_retention` (fractions of the shift, see there)."""

    kept: float
    base_error: float
    lost: float


@dataclass
class OutwardEdit:
    """Outcome of :meth:`ShapeEditor.outward_edit`: the edited and the mirrored handle's indices, the target,
    the fraction of the requested move kept, the mirror's motion as a fraction of it, and the edit itself."""

    handle: int
    mirror: int
    target: list
    kept: float
    mirror_ratio: float
    result: EditResult


ShapeLike = Union[str, int, Path, np.ndarray, torch.Tensor, Latent]

#: Lightning accelerator names that mean "the current CUDA device".
_CUDA_NAMES = ("gpu", "cuda")


def resolve_device(device: str | torch.device | None = "auto") -> torch.device:
    """The torch device for a device or Lightning accelerator name.

    "auto" or None: CUDA when available, else the CPU; "cpu"; "gpu" / "cuda": the current CUDA device;
    "cuda:N"; "mps"; or a torch.device. Raises ValueError naming the value when it is unknown or names a
    device this machine does not have (so a run configured for a GPU fails before any work on a CPU box).
    """
    if isinstance(device, torch.device):
        name = str(device)
    else:
        name = "auto" if device is None else str(device).strip().lower()
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if name in _CUDA_NAMES:
        name = "cuda"
    try:
        resolved = torch.device(name)
    except (RuntimeError, ValueError):
        raise ValueError(f"unknown device {device!r}: use auto, cpu, gpu, cuda, cuda:N or mps") from None
    if resolved.type == "cuda":
        if not torch.cuda.is_available():
            raise ValueError(f"device {device!r} asks for CUDA, but torch sees no CUDA device here "
                             f"(torch {torch.__version__}); use cpu or auto")
        if resolved.index is not None and resolved.index >= torch.cuda.device_count():
            raise ValueError(f"device {device!r}: only {torch.cuda.device_count()} CUDA device(s) are visible")
    elif resolved.type == "mps":
        if not torch.backends.mps.is_available():
            raise ValueError(f"device {device!r} asks for Apple's MPS, which is not available here; use cpu or auto")
    elif resolved.type != "cpu":
        raise ValueError(f"device {device!r} is not supported by the editing API: use auto, cpu, gpu, cuda, cuda:N or mps")
    return resolved


def _inference(method: Callable) -> Callable:
    """Run a ShapeEditor method under no_grad with the module in eval mode, restoring its mode after."""

    @functools.wraps(method)
    def wrapper(self: "ShapeEditor", *args: Any, **kwargs: Any) -> Any:
        with self._inference_mode():
            return method(self, *args, **kwargs)

    return wrapper


def _describe(shape: Any) -> str:
    if isinstance(shape, (np.ndarray, torch.Tensor)):
        return f"array of shape {tuple(shape.shape)}"
    return repr(shape)


class ShapeEditor:
    """Editing API on a trained StyleAutoencoderModule.

    module: a StyleAutoencoderModule (``encode(uniform (B,N,4))`` -> dict(handles (B,k,3), style (B,S), ...),
        ``decoder_cache(handles (B,k,3), style (B,S))``, ``decode_cached(cache, xyz (B,N,3)) -> (B,N)``).
    uniform_positions: (Nu, 3) the collection's shared uniform sample positions.
    collection: the PreparedCollection the run was trained on (needed for shape ids/indices, default
        segmentation points and the variations pool); None for pure latent/SDF use.
    n_encode_points: size of the FIXED (seeded) subset of ``uniform_positions`` the encoder sees.
    device: where to run (see :func:`resolve_device`); None keeps the module where it is (callbacks pass a
        module that is training, which must not be moved).
    encode_seed: seed of the fixed subset.
    """

    def __init__(
        self,
        module: torch.nn.Module,
        uniform_positions: np.ndarray,
        collection: Any | None = None,
        n_encode_points: int = 4096,
        device: str | torch.device | None = None,
        encode_seed: int = 0,
    ) -> None:
        positions = np.asarray(uniform_positions, dtype=np.float32)
        if positions.ndim != 2 or positions.shape[1] != 3 or len(positions) == 0:
            raise ValueError(f"uniform_positions must have shape (Nu, 3) with Nu > 0, got {positions.shape}")
        if n_encode_points < 1:
            raise ValueError(f"n_encode_points must be >= 1, got {n_encode_points}")
        self.module = module
        if device is not None:
            self.module.to(resolve_device(device))
        self.collection = collection
        self.uniform_positions = positions
        n = min(int(n_encode_points), len(positions))
        rng = np.random.default_rng(encode_seed)
        # Sorted so that reading the subset from an npz array is a cheap fancy index.
        self.encode_index = np.sort(rng.choice(len(positions), size=n, replace=False)).astype(np.int64)
        self.encode_positions = positions[self.encode_index]  # (n, 3)
        self._encode_positions_t: torch.Tensor | None = None
        self._ground_z: float | None = None

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_run(cls, run_dir: str | Path, device: str | torch.device | None = "auto", **kwargs: Any) -> "ShapeEditor":
        """Load ``run_dir/autoencoder/autoencoder.ckpt`` onto ``device`` (:func:`resolve_device`; "auto":
        CUDA when available, else the CPU) and the collection named in
        ``run_dir/prepare/collection.json`` ({"root": path}). A stage the run reused from another run
        (its config's ``shared_run``: ablations, sweep trials) is read from that run's folder. Unless
        given, ``n_encode_points`` is the run's ``data.uniform_per_item``: the encoders see as many samples
        as in training (PointNet's max pool depends on the count).

        Raises FileNotFoundError naming the missing file when the run lacks one of them.
        """
        from datamodules.prepare import open_collection
        from lightning_modules.style_autoencoder_module import StyleAutoencoderModule

        target = resolve_device(device)  # a bad device name fails before any file is read
        run_dir = Path(run_dir)
        if not run_dir.is_dir():
            raise FileNotFoundError(f"run folder {run_dir} does not exist (expected a folder made by `shape-edit train`)")
        ckpt = stage_file(run_dir, "autoencoder/autoencoder.ckpt")
        coll_json = stage_file(run_dir, "prepare/collection.json")
        for needed, stage in ((ckpt, "autoencoder"), (coll_json, "prepare")):
            if not needed.is_file():
                raise FileNotFoundError(
                    f"run folder {run_dir} lacks {needed} (the {stage} stage has not finished; run `shape-edit train` first)"
                )
        try:
            root = json.loads(coll_json.read_text())["root"]
        except (json.JSONDecodeError, KeyError, TypeError) as exc:
            raise ValueError(f"{coll_json} is not a JSON object with a 'root' entry: {exc}") from exc
        root_path = Path(root)
        if not root_path.is_absolute() and not root_path.exists():
            # A run folder moved with its cache: resolve relative to the run folder.
            root_path = run_dir / root_path
        if not root_path.exists():
            raise FileNotFoundError(f"collection root {root} named in {coll_json} does not exist")
        collection = open_collection(root_path)
        config = run_dir / "config.yaml"
        if "n_encode_points" not in kwargs and config.is_file():
            from omegaconf import OmegaConf

            count = OmegaConf.select(OmegaConf.load(config), "data.uniform_per_item", default=None)
            if count:
                kwargs["n_encode_points"] = int(count)
        module = StyleAutoencoderModule.load_from_checkpoint(str(ckpt), map_location=target)
        module.to(target)
        module.eval()
        return cls(module, collection.uniform_positions, collection=collection, device=target, **kwargs)

    # ------------------------------------------------------------------ internals
    @property
    def device(self) -> torch.device:
        for p in self.module.parameters():
            return p.device
        return torch.device("cpu")

    @contextlib.contextmanager
    def _inference_mode(self) -> Iterator[None]:
        was_training = self.module.training
        self.module.eval()
        try:
            with torch.no_grad():
                yield
        finally:
            self.module.train(was_training)

    @property
    def n_handles(self) -> int:
        """k, the number of handles the module encodes."""
        if not hasattr(self, "_k"):
            k = getattr(self.module, "n_handles", None)
            if not isinstance(k, int):
                h, _ = self._encode_sdf(torch.zeros(1, len(self.encode_positions)))
                k = int(h.shape[1])
            self._k = k
        return self._k

    def _positions_t(self) -> torch.Tensor:
        if self._encode_positions_t is None or self._encode_positions_t.device != self.device:
            self._encode_positions_t = torch.from_numpy(self.encode_positions).to(self.device)
        return self._encode_positions_t

    def _encode_sdf(self, sdf: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """sdf (B, n) at the fixed positions -> handles (B, k, 3), style (B, S) on self.device.

        Latents go through the encoder in chunks of at most MAX_ENCODE_POINTS_PER_PASS points (PointNet
        keeps a (B, n, width) activation per layer).
        """
        with self._inference_mode():
            sdf = sdf.to(self.device, torch.float32)
            pos = self._positions_t()
            chunk = max(1, MAX_ENCODE_POINTS_PER_PASS // max(1, sdf.shape[1]))
            handles, styles = [], []
            for b0 in range(0, sdf.shape[0], chunk):
                part = sdf[b0 : b0 + chunk]
                cloud = torch.cat([pos.unsqueeze(0).expand(part.shape[0], -1, -1), part.unsqueeze(-1)], dim=-1)
                out = self.module.encode(cloud)
                handles.append(out["handles"].float())
                styles.append(out["style"].float())
            return torch.cat(handles), torch.cat(styles)

    def _encode_cloud(self, cloud: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """cloud (B, N, 4) -> handles (B, k, 3), style (B, S)."""
        with self._inference_mode():
            out = self.module.encode(cloud.to(self.device, torch.float32))
            return out["handles"].float(), out["style"].float()

    def _decode_batch(self, handles: torch.Tensor, style: torch.Tensor, xyz: torch.Tensor | np.ndarray) -> torch.Tensor:
        """handles (B, k, 3), style (B, S), xyz (N, 3) shared by all latents -> sdf (B, N) on self.device.

        The latent part of the decoder is computed once per latent (decoder_cache) and points go in
        large chunks; latents are chunked so that one pass holds at most MAX_POINTS_PER_PASS points.
        """
        with self._inference_mode():
            dev = self.device
            handles = handles.to(dev, torch.float32)
            style = style.to(dev, torch.float32)
            xyz = torch.as_tensor(np.asarray(xyz, dtype=np.float32) if isinstance(xyz, np.ndarray) else xyz)
            xyz = xyz.to(dev, torch.float32)
            b_total, n_total = handles.shape[0], xyz.shape[0]
            out = torch.empty(b_total, n_total, device=dev)
            b_chunk = max(1, min(b_total, MAX_POINTS_PER_PASS // max(1, n_total)))
            for b0 in range(0, b_total, b_chunk):
                b1 = min(b_total, b0 + b_chunk)
                cache = self.module.decoder_cache(handles[b0:b1], style[b0:b1])
                n_chunk = max(1, MAX_POINTS_PER_PASS // (b1 - b0))
                for n0 in range(0, n_total, n_chunk):
                    n1 = min(n_total, n0 + n_chunk)
                    pts = xyz[n0:n1].unsqueeze(0).expand(b1 - b0, -1, -1)
                    out[b0:b1, n0:n1] = self.module.decode_cached(cache, pts).float()
            return out

    def _project(self, handles: torch.Tensor, style: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """One decode/encode round: (B,k,3), (B,S) -> re-encoded handles (B,k,3), style (B,S)."""
        sdf = self._decode_batch(handles, style, self._positions_t())
        return self._encode_sdf(sdf)

    # ---- shape resolution
    def _collection_index(self, shape: str | int) -> str:
        """Collection shape id for an id or index; raises ValueError naming the allowed range/ids."""
        if self.collection is None:
            raise ValueError(f"shape {shape!r} names a collection item, but this editor has no collection")
        ids = list(self.collection.shape_ids)
        if isinstance(shape, (int, np.integer)) and not isinstance(shape, bool):
            i = int(shape)
            if not 0 <= i < len(ids):
                raise ValueError(f"shape index {i} is out of range: the collection has {len(ids)} shapes (0..{len(ids) - 1})")
            return ids[i]
        if shape in ids:
            return str(shape)
        raise ValueError(f"shape id {shape!r} is not in the collection (examples: {ids[:3]})")

    def _is_collection_id(self, shape: Any) -> bool:
        return self.collection is not None and isinstance(shape, str) and shape in set(self.collection.shape_ids)

    @property
    def ground_z(self) -> float:
        """Height of the collection's ground plane (from its manifest); -1.0 when unknown (paper default)."""
        if self._ground_z is None:
            gz: Any = None
            if self.collection is not None:
                gz = _manifest_value(self.collection, "ground_z")
                if gz is None:
                    family = _manifest_value(self.collection, "family")
                    if family:
                        try:
                            from datamodules.procedural import family_ground_z

                            gz = family_ground_z(str(family))
                        except Exception:  # noqa: BLE001 - unknown family: fall back to the default
                            gz = None
            self._ground_z = float(gz) if gz is not None else -1.0
        return self._ground_z

    def _load_mesh(self, path: str | Path) -> Any:
        """Read a mesh file and normalise it like the collection (its up axis converted to z, centred,
        largest side 2, lowest point on ground_z) -> trimesh.Trimesh.

        Raises FileNotFoundError for a missing file, ValueError naming the file when it is unreadable.
        """
        from datamodules.mesh_folder import load_normalized_mesh

        up_axis = None
        if self.collection is not None:
            up_axis = _manifest_value(self.collection, "up_axis")
        if up_axis not in ("x", "y", "z"):
            up_axis = "z"
        mesh, _ = load_normalized_mesh(path, up_axis=up_axis, ground_z=self.ground_z)
        return mesh

    def _shape_input(self, shape: ShapeLike) -> tuple[str, Any]:
        """Resolve a shape to ("sdf", (n,) tensor at the fixed positions), ("cloud", (N,4) tensor) or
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
        if isinstance(shape, (int, np.integer)) and not isinstance(shape, bool):
            sid = self._collection_index(shape)
            return "sdf", self._collection_sdf(sid)
        if isinstance(shape, str) and self._is_collection_id(shape):
            return "sdf", self._collection_sdf(shape)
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
            mesh = self._load_mesh(p)
            from geometry.mesh_sdf import mesh_signed_distance

            sdf = mesh_signed_distance(
                np.asarray(mesh.vertices, dtype=np.float64), np.asarray(mesh.faces), self.encode_positions
            )
            return "sdf", torch.from_numpy(np.asarray(sdf, dtype=np.float32))
        raise ValueError(
            f"cannot use {_describe(shape)} as a shape: expected a collection shape id or index, a mesh file path, "
            "SDF samples (N, 4) or a Latent"
        )

    def _collection_sdf(self, shape_id: str) -> torch.Tensor:
        data = self.collection.load(shape_id)
        return torch.from_numpy(np.asarray(data["uniform_sdf"], dtype=np.float32)[self.encode_index])

    def _fixed_sdf(self, shape: ShapeLike) -> torch.Tensor:
        """(n,) signed distances at the fixed encoder positions (a Latent or foreign cloud is decoded there)."""
        kind, value = self._shape_input(shape)
        if kind == "sdf":
            return value
        latent = value if kind == "latent" else self.encode(value)
        return self._decode_batch(latent.handles[None], latent.style[None], self._positions_t())[0].cpu()

    # ------------------------------------------------------------------ public API
    @_inference
    def encode(self, shape: ShapeLike) -> Latent:
        """Encode a shape (id, index, mesh path, (N,4) SDF samples or Latent) -> Latent (handles (k,3), style (S,))."""
        kind, value = self._shape_input(shape)
        if kind == "latent":
            return value.clone()
        if kind == "sdf":
            h, s = self._encode_sdf(value[None])
        else:
            h, s = self._encode_cloud(value[None])
        return Latent(h[0], s[0])

    def encode_many(self, shapes: Sequence[ShapeLike]) -> list[Latent]:
        """Encode several shapes; those given as SDF at the fixed positions go through one batch."""
        with self._inference_mode():
            inputs = [self._shape_input(s) for s in shapes]
            out: list[Latent | None] = [None] * len(inputs)
            sdf_rows = [i for i, (kind, _) in enumerate(inputs) if kind == "sdf"]
            if sdf_rows:
                h, s = self._encode_sdf(torch.stack([inputs[i][1] for i in sdf_rows]))
                for j, i in enumerate(sdf_rows):
                    out[i] = Latent(h[j], s[j])
            for i, (kind, value) in enumerate(inputs):
                if kind == "latent":
                    out[i] = value.clone()
                elif kind == "cloud":
                    hh, ss = self._encode_cloud(value[None])
                    out[i] = Latent(hh[0], ss[0])
            return out  # type: ignore[return-value]

    @_inference
    def decode_sdf(self, latent: Latent, points: np.ndarray) -> np.ndarray:
        """Signed distance of a latent at points (N, 3) -> (N,) float32 (decoder latent part computed once)."""
        pts = np.asarray(points, dtype=np.float32)
        if pts.ndim != 2 or pts.shape[1] != 3:
            raise ValueError(f"points must have shape (N, 3), got {pts.shape}")
        if len(pts) == 0:
            return np.zeros(0, dtype=np.float32)
        return self._decode_batch(latent.handles[None], latent.style[None], pts)[0].cpu().numpy()

    def sdf_function(self, latent: Latent) -> Callable[[np.ndarray], np.ndarray]:
        """A numpy SDF callable (N,3) -> (N,) for the latent, with the decoder cache built once."""
        with self._inference_mode():
            cache = self.module.decoder_cache(
                latent.handles[None].to(self.device), latent.style[None].to(self.device)
            )

        def sdf_fn(points: np.ndarray) -> np.ndarray:
            with self._inference_mode():
                pts = torch.from_numpy(np.ascontiguousarray(points, dtype=np.float32)).to(self.device)
                out = np.empty(len(pts), dtype=np.float32)
                for n0 in range(0, len(pts), MAX_POINTS_PER_PASS):
                    chunk = pts[n0 : n0 + MAX_POINTS_PER_PASS][None]
                    out[n0 : n0 + len(chunk[0])] = self.module.decode_cached(cache, chunk)[0].float().cpu().numpy()
                return out

        return sdf_fn

    @_inference
    def decode_mesh(self, latent: Latent, resolution: int = 64, level: float = 0.0, **extract_kwargs: Any) -> Any:
        """Mesh of a latent's level set via geometry.marching_cubes.extract_mesh -> trimesh.Trimesh
        (0 vertices when the level is never crossed)."""
        from geometry.marching_cubes import extract_mesh

        if int(resolution) < 2:
            raise ValueError(f"resolution must be >= 2 grid points per axis, got {resolution}")
        if not math.isfinite(float(level)):
            raise ValueError(f"level must be a finite number, got {level}")
        return extract_mesh(self.sdf_function(latent), resolution=int(resolution), level=float(level), bound=BOX_BOUND, **extract_kwargs)

    @_inference
    def reencode(self, latent: Latent) -> Latent:
        """Decode a latent at the fixed positions and encode the result -> Latent (one projection)."""
        h, s = self._project(latent.handles[None], latent.style[None])
        return Latent(h[0], s[0])

    # ---- editing
    def _validate_moves(self, moves: Mapping[int, Any], k: int) -> dict[int, torch.Tensor]:
        if not isinstance(moves, Mapping) or len(moves) == 0:
            raise ValueError("moves must be a non-empty mapping {handle_index: (x, y, z) target}")
        out: dict[int, torch.Tensor] = {}
        for key, target in moves.items():
            if isinstance(key, bool) or not isinstance(key, (int, np.integer)):
                raise ValueError(f"handle index {key!r} must be an integer in 0..{k - 1}")
            idx = int(key)
            if not 0 <= idx < k:
                raise ValueError(f"handle index {idx} is out of range: this model has {k} handles (0..{k - 1})")
            t = np.asarray(target, dtype=np.float64)
            if t.shape != (3,):
                raise ValueError(f"target for handle {idx} must be 3 numbers (x, y, z), got shape {t.shape}")
            if not np.all(np.isfinite(t)):
                raise ValueError(f"target for handle {idx} is {t.tolist()}: NaN and infinite coordinates are not allowed")
            if np.any(np.abs(t) > BOX_BOUND):
                raise ValueError(
                    f"target for handle {idx} is {t.tolist()}: outside the allowed box [-{BOX_BOUND}, {BOX_BOUND}]^3"
                )
            out[idx] = torch.tensor(t, dtype=torch.float32)
        return out

    @_inference
    def edit(
        self,
        shape_or_latent: ShapeLike,
        moves: Mapping[int, Any],
        step: float = 0.075,
        max_rounds: int = 10,
        min_progress: float = 0.03,
        pin: bool = False,
    ) -> EditResult:
        """Move handles toward targets with the paper's gradual projection (Section 3.4).

        moves: {handle_index: target (3,)}. Each round moves every edited handle at most ``step`` toward
        its target, decodes (h, s_original) at the fixed positions and re-encodes; the round's handles are
        the re-encoded ones (how an edit propagates, e.g. to the mirrored wing), the style stays the
        original one. Stops after ``max_rounds``, when a round brings the edited handles (mean over
        them) less than ``min_progress`` closer to their targets ("min_progress"; that round's result is
        kept), or when every edited handle is already closer than ``min_progress`` to its target
        ("target_reached").
        pin: keep the edited handles where each round put them instead of taking them from the
            re-encoding (only the other handles come from it): an edit the decoder barely shows is then
            not snapped back round by round. The paper's procedure is ``pin=False``.
        Raises ValueError on a bad index/target or parameter, naming the value and what is allowed.
        """
        if not (math.isfinite(step) and step > 0):
            raise ValueError(f"step must be a positive finite number, got {step}")
        if isinstance(max_rounds, bool) or int(max_rounds) != max_rounds or max_rounds < 1:
            raise ValueError(f"max_rounds must be an integer >= 1, got {max_rounds}")
        if not (math.isfinite(min_progress) and min_progress >= 0):
            raise ValueError(f"min_progress must be a finite number >= 0, got {min_progress}")
        if isinstance(shape_or_latent, Latent):
            k = int(shape_or_latent.handles.shape[0])
        else:
            k = self.n_handles
        # Validated before encoding so that bad input fails before any expensive work (mesh SDF).
        targets = self._validate_moves(moves, k)
        latent = self.encode(shape_or_latent)
        idx = torch.tensor(sorted(targets), dtype=torch.long)
        tgt = torch.stack([targets[i] for i in idx.tolist()])  # (m, 3)
        style = latent.style.clone()
        handles = latent.handles.clone()

        def distances(h: torch.Tensor) -> torch.Tensor:
            return torch.linalg.norm(h[idx] - tgt, dim=-1)  # (m,)

        def record(r: int, h: torch.Tensor, d: torch.Tensor, progress: float | None, requested: torch.Tensor | None) -> dict:
            return {
                "round": r,
                "handles": h.tolist(),
                "distance_to_target": {int(i): float(v) for i, v in zip(idx.tolist(), d.tolist())},
                "progress": progress,
                "requested": None if requested is None else {int(i): requested[j].tolist() for j, i in enumerate(idx.tolist())},
            }

        dist = distances(handles)
        trajectory = [record(0, handles, dist, None, None)]
        stopped = "max_rounds"
        rounds = 0
        # Within min_progress of every target no round can bring the required progress any more.
        tolerance = max(float(min_progress), 1e-6)
        for r in range(1, int(max_rounds) + 1):
            if float(dist.max()) < tolerance:
                stopped = "target_reached"
                break
            moved = handles.clone()
            delta = tgt - handles[idx]
            norm = torch.linalg.norm(delta, dim=-1, keepdim=True)
            scale = torch.clamp(step / torch.clamp(norm, min=1e-12), max=1.0)
            moved[idx] = handles[idx] + delta * scale
            new_h, _ = self._project(moved[None], style[None])
            handles = new_h[0].cpu()
            if pin:
                handles[idx] = moved[idx]
            new_dist = distances(handles)
            progress = float((dist - new_dist).mean())
            dist = new_dist
            rounds = r
            trajectory.append(record(r, handles, dist, progress, moved[idx]))
            if progress < min_progress:
                stopped = "min_progress"
                break
        return EditResult(Latent(handles, style), trajectory, rounds, stopped)

    @_inference
    def transfer_style(self, a: ShapeLike, b: ShapeLike) -> tuple[Latent, Latent]:
        """Swap style vectors -> (Latent(a.handles, b.style), Latent(b.handles, a.style))."""
        # Encoded one at a time so each half equals encode(a) / encode(b) bit for bit (batched BLAS
        # kernels differ in the last bits).
        la, lb = self.encode(a), self.encode(b)
        return Latent(la.handles, lb.style), Latent(lb.handles, la.style)

    @_inference
    def variations(
        self,
        shape: ShapeLike,
        n: int,
        pool: Sequence[ShapeLike] | None = None,
        rounds: int = 4,
        step: float = 0.075,
        seed: int = 0,
    ) -> list[Latent]:
        """The paper's variation generator (Section 4.3): n latents, each moving one random handle toward
        the same handle of another random pool shape over ``rounds`` projection rounds (at most ``step``
        per round), style free (each round keeps the re-encoded style). All n variations are decoded and
        encoded as one batch.

        pool: shapes/latents to draw targets from; None = the collection (without the shape itself).
        """
        if isinstance(n, bool) or int(n) != n or n < 1:
            raise ValueError(f"n must be an integer >= 1, got {n}")
        if isinstance(rounds, bool) or int(rounds) != rounds or rounds < 1:
            raise ValueError(f"rounds must be an integer >= 1, got {rounds}")
        if not (math.isfinite(step) and step > 0):
            raise ValueError(f"step must be a positive finite number, got {step}")
        n, rounds = int(n), int(rounds)
        base = self.encode(shape)
        if pool is None:
            if self.collection is None:
                raise ValueError("variations needs a pool of shapes: give pool=[...] or an editor with a collection")
            ids = list(self.collection.shape_ids)
            own = None
            if isinstance(shape, (int, np.integer)) and not isinstance(shape, bool):
                own = ids[int(shape)]
            elif self._is_collection_id(shape):
                own = shape
            pool = [s for s in ids if s != own] or ids
        if len(pool) == 0:
            raise ValueError("variations pool is empty: give at least one shape")
        rng = np.random.default_rng(seed)
        k = int(base.handles.shape[0])
        picks = rng.integers(0, len(pool), size=n)
        handle_idx = torch.from_numpy(rng.integers(0, k, size=n)).long()
        uniq = sorted(set(int(p) for p in picks))
        pool_latents = dict(zip(uniq, self.encode_many([pool[i] for i in uniq])))
        targets = torch.stack([pool_latents[int(p)].handles[int(h)] for p, h in zip(picks, handle_idx)])  # (n, 3)
        handles = base.handles[None].repeat(n, 1, 1)  # (n, k, 3)
        style = base.style[None].repeat(n, 1)  # (n, S)
        rows = torch.arange(n)
        for _ in range(rounds):
            current = handles[rows, handle_idx]  # (n, 3)
            delta = targets - current
            norm = torch.linalg.norm(delta, dim=-1, keepdim=True)
            scale = torch.clamp(step / torch.clamp(norm, min=1e-12), max=1.0)
            moved = handles.clone()
            moved[rows, handle_idx] = current + delta * scale
            handles, style = (t.cpu() for t in self._project(moved, style))
        return [Latent(handles[i], style[i]) for i in range(n)]

    # ---- segmentation (Appendix B)
    def default_points(self, shape: ShapeLike, seed: int = 0) -> np.ndarray:
        """Surface points (M, 3) to segment: the collection's surface points of a collection shape, or
        2048 points sampled (seeded) on a mesh file's normalised surface."""
        if isinstance(shape, (int, np.integer)) and not isinstance(shape, bool) or self._is_collection_id(shape):
            sid = self._collection_index(shape)  # type: ignore[arg-type]
            return np.asarray(self.collection.load(sid)["surface_points"], dtype=np.float32)
        if isinstance(shape, (str, Path)):
            from geometry.sampling import sample_mesh_surface

            mesh = self._load_mesh(shape)
            pts, _, _ = sample_mesh_surface(mesh, 2048, seed)
            return np.asarray(pts, dtype=np.float32)
        raise ValueError(f"segment needs points (M, 3) for {_describe(shape)}: only collection shapes and mesh files have default surface points")

    @_inference
    def segmentation_features(
        self, shape: ShapeLike, points: np.ndarray, n_shifts: int = 1024, seed: int = 0
    ) -> np.ndarray:
        """Appendix B descriptors: (M, k * n_shifts) float32, l1-normalised per handle block, then per row.

        Each handle separately gets n_shifts Gaussian 3D shifts with standard deviation = the minimum
        per-axis standard deviation of the points; a feature is |SDF(shifted) - SDF(original)| at a point.
        """
        pts = np.asarray(points, dtype=np.float32)
        if pts.ndim != 2 or pts.shape[1] != 3 or len(pts) < 2:
            raise ValueError(f"points must have shape (M, 3) with M >= 2, got {pts.shape}")
        if isinstance(n_shifts, bool) or int(n_shifts) != n_shifts or n_shifts < 1:
            raise ValueError(f"n_shifts must be an integer >= 1, got {n_shifts}")
        n_shifts = int(n_shifts)
        latent = self.encode(shape)
        k = int(latent.handles.shape[0])
        sigma = float(pts.std(axis=0).min())
        gen = torch.Generator().manual_seed(int(seed))
        shifts = torch.randn(k, n_shifts, 3, generator=gen) * sigma  # (k, n_shifts, 3)
        base = self._decode_batch(latent.handles[None], latent.style[None], pts)[0]  # (M,)
        feats = torch.empty(len(pts), k, n_shifts)
        # One batch of latents per handle (n_shifts latents; _decode_batch chunks by memory).
        for h in range(k):
            hs = latent.handles[None].repeat(n_shifts, 1, 1)
            hs[:, h] += shifts[h]
            sdf = self._decode_batch(hs, latent.style[None].expand(n_shifts, -1), pts)  # (n_shifts, M)
            feats[:, h, :] = (sdf - base[None]).abs().T.cpu()
        feats = feats.double()
        # Handles differ in how much they move the SDF; equalise each handle's block (joint l1 norm).
        feats /= feats.sum(dim=(0, 2), keepdim=True).clamp_min(1e-30)
        feats = feats.reshape(len(pts), k * n_shifts)
        # Then remove the gap between very active and almost inactive points (row l1 norm).
        feats /= feats.sum(dim=1, keepdim=True).clamp_min(1e-30)
        return feats.float().numpy()

    @_inference
    def segment(
        self,
        shape: ShapeLike,
        n_parts: int,
        points: np.ndarray | None = None,
        n_shifts: int = 1024,
        knn_fraction: float = 0.05,
        seed: int = 0,
    ) -> np.ndarray:
        """Unsupervised part segmentation (Appendix B) -> (M,) int64 labels in 0..n_parts-1.

        points: (M, 3) where to measure; default the collection's surface points of the shape (or 2048
        points sampled on a mesh file's normalised surface).
        Affinity: a kNN graph (n_neighbors = knn_fraction * M) in descriptor space with
        s_ij = exp(-||f_i - f_j|| / (||f_i|| ||f_j||)), symmetrised, then sklearn SpectralClustering.
        """
        from scipy import sparse
        from sklearn.cluster import SpectralClustering
        from sklearn.neighbors import NearestNeighbors

        if isinstance(n_parts, bool) or int(n_parts) != n_parts or n_parts < 1:
            raise ValueError(f"n_parts must be an integer >= 1, got {n_parts}")
        if not (0 < knn_fraction <= 1):
            raise ValueError(f"knn_fraction must be in (0, 1], got {knn_fraction}")
        pts = self.default_points(shape, seed) if points is None else np.asarray(points, dtype=np.float32)
        m = len(pts)
        if m < max(2, int(n_parts)):
            raise ValueError(f"segment needs at least max(2, n_parts) = {max(2, int(n_parts))} points, got {m}")
        n_parts = int(n_parts)
        if n_parts == 1:
            return np.zeros(m, dtype=np.int64)
        feats = self.segmentation_features(shape, pts, n_shifts=n_shifts, seed=seed).astype(np.float64)
        n_neighbors = int(min(m - 1, max(1, round(knn_fraction * m))))
        nn = NearestNeighbors(n_neighbors=n_neighbors + 1).fit(feats)
        dist, nbr = nn.kneighbors(feats)
        # Drop each point itself (the first neighbour at distance 0, unless duplicates reorder them).
        rows = np.repeat(np.arange(m), n_neighbors + 1).reshape(m, -1)
        keep = nbr != rows
        keep[keep.sum(axis=1) > n_neighbors, -1] = False  # a point not found as its own neighbour
        i_idx, j_idx, d = rows[keep], nbr[keep], dist[keep]
        norms = np.linalg.norm(feats, axis=1)
        ratio = d / np.maximum(norms[i_idx] * norms[j_idx], 1e-300)
        # exp(-ratio) underflows for long descriptors; a global factor exp(min ratio) leaves the spectral
        # embedding (normalised Laplacian) unchanged and keeps the weights representable.
        weights = np.exp(-(ratio - ratio.min()))
        affinity = sparse.csr_matrix((weights, (i_idx, j_idx)), shape=(m, m))
        affinity = 0.5 * (affinity + affinity.T)
        clustering = SpectralClustering(
            n_clusters=n_parts, affinity="precomputed", random_state=int(seed), assign_labels="kmeans"
        )
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", message=".*not fully connected.*")
            labels = clustering.fit_predict(affinity)
        return np.asarray(labels, dtype=np.int64)

    # ---- latent-space measurements (Section 4.3)
    @_inference
    def noise_left(self, shape: ShapeLike, noise: float = 0.03, seed: int = 0, n_trials: int = 1) -> float:
        """Fraction of SDF noise left after one decode/encode (paper Section 4.3, 59.5% on chairs).

        Each fixed-position sample's distance d_i is shifted by e_i ~ U[-noise, noise]; the noised cloud is
        encoded and decoded at the same positions. Definition used: the remaining noise is measured against
        the clean shape's reconstruction (encode/decode of the un-noised cloud), not the raw input, so the
        autoencoder's reconstruction error is not counted as noise:
            noise_left = mean_i |dec(enc(d + e))_i - dec(enc(d))_i| / mean_i |e_i|.
        With n_trials > 1, n_trials independent noisings run as one batch and the ratio uses the means over
        all of them.
        """
        if not (math.isfinite(noise) and noise > 0):
            raise ValueError(f"noise must be a positive finite number, got {noise}")
        if isinstance(n_trials, bool) or int(n_trials) != n_trials or n_trials < 1:
            raise ValueError(f"n_trials must be an integer >= 1, got {n_trials}")
        clean = self._fixed_sdf(shape).to(self.device)  # (n,)
        gen = torch.Generator().manual_seed(int(seed))
        eps = ((torch.rand(int(n_trials), clean.shape[0], generator=gen) * 2 - 1) * noise).to(self.device)
        batch = torch.cat([clean[None], clean[None] + eps])  # (1 + T, n)
        h, s = self._encode_sdf(batch)
        dec = self._decode_batch(h, s, self._positions_t())
        left = (dec[1:] - dec[:1]).abs().mean()
        return float(left / eps.abs().mean())

    @_inference
    def edit_retention(self, shape: ShapeLike, shift: float = 0.1, seed: int = 0, n_trials: int = 1) -> "EditRetention":
        """How much of a random handle shift survives one decode/encode, with the re-encoding's own bias
        taken out (Section 4.3's experiment, measured so that each number means one thing).

        Every handle is shifted by u ~ U[-shift, shift]^3; the unshifted and the shifted latents are
        decoded at the fixed positions and re-encoded in one batch: hb = P(h0, s), hs = P(h0 + u, s).
            kept       = sum <hs - hb, u> / sum ||u||^2            (1: the shift is kept, 0: reverted)
            base_error = mean_j ||hb_j - h0_j|| / mean_j ||u_j||     (the re-encoding's bias, apart)
            lost       = mean_j ||hs_j - (h0_j + u_j)|| / mean_j ||u_j||   (the paper's "edit lost")
        Sums and means run over the handles and the n_trials shifts.
        """
        if not (math.isfinite(shift) and shift > 0):
            raise ValueError(f"shift must be a positive finite number, got {shift}")
        if isinstance(n_trials, bool) or int(n_trials) != n_trials or n_trials < 1:
            raise ValueError(f"n_trials must be an integer >= 1, got {n_trials}")
        latent = self.encode(shape)
        gen = torch.Generator().manual_seed(int(seed))
        t = int(n_trials)
        u = (torch.rand(t, *latent.handles.shape, generator=gen) * 2 - 1) * shift  # (T, k, 3)
        handles = torch.cat([latent.handles[None], latent.handles[None] + u])  # (1 + T, k, 3)
        projected, _ = self._project(handles, latent.style[None].expand(t + 1, -1))
        projected = projected.cpu()
        hb, hs = projected[:1], projected[1:]
        u_norm = torch.linalg.norm(u, dim=-1).mean()
        return EditRetention(
            kept=float(((hs - hb) * u).sum() / (u * u).sum()),
            base_error=float(torch.linalg.norm(hb[0] - latent.handles, dim=-1).mean() / u_norm),
            lost=float(torch.linalg.norm(hs - handles[1:], dim=-1).mean() / u_norm),
        )

    def edit_lost(self, shape: ShapeLike, shift: float = 0.1, seed: int = 0, n_trials: int = 1) -> float:
        """The paper's fraction of a random handle shift lost by re-encoding (Section 4.3: 58-75% on chairs):
        mean_j ||h'_j - (h_j + u_j)|| / mean_j ||u_j||. It mixes reverting with the re-encoding's bias;
        :meth:`edit_retention` separates the two."""
        return self.edit_retention(shape, shift=shift, seed=seed, n_trials=n_trials).lost

    @_inference
    def surface_follows_handle(self, shape: ShapeLike, distance: float = 0.15, samples: int = 2048) -> float:
        """How far the decoded surface follows a moved handle, with no projection: the handle farthest from
        the handles' centroid c moves ``distance`` further away from c; on the ray from c through it, the
        outermost zero crossing of the decoded SDF is found before and after (to 1/``samples`` of the ray,
        then refined linearly). Returns (t_after - t_before) / distance (1: the surface moved as far as
        the handle); NaN when either SDF has no crossing on the ray inside the box.
        """
        if not (math.isfinite(distance) and distance > 0):
            raise ValueError(f"distance must be a positive finite number, got {distance}")
        latent = self.encode(shape)
        handles = latent.handles.double()
        centroid = handles.mean(dim=0)
        j = int(torch.linalg.norm(handles - centroid, dim=-1).argmax())
        direction = handles[j] - centroid
        direction = direction / torch.linalg.norm(direction).clamp_min(1e-12)
        moved = latent.handles.clone()
        moved[j] = (handles[j] + distance * direction).float()
        t = _ray_to_box(centroid.numpy(), direction.numpy(), BOX_BOUND) * np.linspace(0.0, 1.0, int(samples))
        points = (centroid.numpy()[None] + t[:, None] * direction.numpy()[None]).astype(np.float32)
        sdf = self._decode_batch(torch.stack([latent.handles, moved]), latent.style[None].expand(2, -1), points).cpu().numpy()
        before, after = (_outermost_crossing(t, row) for row in sdf)
        return float((after - before) / distance)

    @_inference
    def outward_edit(self, shape: ShapeLike, offset: float = 0.2, pin: bool = False, **edit_kwargs: Any) -> "OutwardEdit":
        """The full edit: :meth:`edit` moves the outermost handle (largest |x|, a wing tip on airplanes)
        ``offset`` outward along x; then the start and the result are re-encoded in one batch (so the
        re-encoding's own bias cancels) and
            kept         = <P(h_end)_j - P(h_0)_j, r> / ||r||^2     (r: the requested move of handle j)
            mirror_ratio = <P(h_end)_m - P(h_0)_m, M r> / <P(h_end)_j - P(h_0)_j, r>
        where m is the handle nearest to j's mirror image M h_j (M: x -> -x; the collections are mirror
        symmetric about x = 0). mirror_ratio is NaN when j is its own mirror or did not move.
        """
        if not (math.isfinite(offset) and offset > 0):
            raise ValueError(f"offset must be a positive finite number, got {offset}")
        latent = self.encode(shape)
        h = latent.handles.double()
        j = int(h[:, 0].abs().argmax())
        direction = torch.tensor([float(torch.sign(h[j, 0])) or 1.0, 0.0, 0.0], dtype=torch.float64)
        target = (h[j] + offset * direction).clamp(-BOX_BOUND, BOX_BOUND)
        mirror = torch.tensor([-1.0, 1.0, 1.0], dtype=torch.float64)
        m = int(torch.linalg.norm(h - h[j] * mirror, dim=-1).argmin())
        result = self.edit(latent, {j: target.numpy()}, pin=pin, **edit_kwargs)
        start_end, _ = self._project(torch.stack([latent.handles, result.latent.handles]), latent.style[None].expand(2, -1))
        motion = (start_end[1] - start_end[0]).cpu().double()
        request = target - h[j]
        along = float(motion[j] @ request)
        kept = along / max(float(request @ request), 1e-12)
        ratio = float(motion[m] @ (request * mirror)) / along if m != j and abs(along) > 1e-12 else float("nan")
        return OutwardEdit(handle=j, mirror=m, target=target.tolist(), kept=kept, mirror_ratio=ratio, result=result)

# ---------------------------------------------------------------------- module-level helpers
def stage_file(run_dir: Path, rel: str) -> Path:
    """``run_dir/rel``, or the same file of the run named by ``run_dir/config.yaml``'s ``shared_run`` when
    the run reused that stage; ``run_dir/rel`` (missing) when neither has it."""
    own = run_dir / rel
    config = run_dir / "config.yaml"
    if own.is_file() or not config.is_file():
        return own
    from omegaconf import OmegaConf

    shared = OmegaConf.load(config).get("shared_run")
    if shared and (Path(str(shared)) / rel).is_file():
        return Path(str(shared)) / rel
    return own


def _ray_to_box(origin: np.ndarray, direction: np.ndarray, bound: float) -> float:
    """Length t >= 0 at which origin + t * direction (unit) leaves the box [-bound, bound]^3 (origin inside)."""
    with np.errstate(divide="ignore"):
        exits = np.where(direction > 0, (bound - origin) / direction, np.where(direction < 0, (-bound - origin) / direction, np.inf))
    return float(max(0.0, exits.min()))


def _outermost_crossing(t: np.ndarray, sdf: np.ndarray) -> float:
    """Largest t where sdf changes sign along a ray, linearly interpolated; NaN when it never does."""
    sign = sdf <= 0
    change = np.nonzero(sign[:-1] != sign[1:])[0]
    if len(change) == 0:
        return float("nan")
    i = change[-1]
    a, b = float(sdf[i]), float(sdf[i + 1])
    return float(t[i] + (t[i + 1] - t[i]) * (a / (a - b) if a != b else 0.5))


def score_segmentation(pred: np.ndarray, truth: np.ndarray, n_parts: int) -> dict:
    """Score a segmentation against part labels after Hungarian mapping of predicted to true labels.

    pred, truth: (M,) int labels in 0..n_parts-1 (truth < 0 = unknown; those points are ignored).
    Returns dict(accuracy: float, mean_iou: float, per_part_iou: list[float] (n_parts,), mapping:
    list[int] (pred label -> truth label)). IoU is BAE-Net style: a part absent from both the mapped
    prediction and the truth scores 1.
    """
    from scipy.optimize import linear_sum_assignment

    pred = np.asarray(pred).reshape(-1)
    truth = np.asarray(truth).reshape(-1)
    if pred.shape != truth.shape:
        raise ValueError(f"pred and truth must have the same shape (M,), got {pred.shape} and {truth.shape}")
    if isinstance(n_parts, bool) or int(n_parts) != n_parts or n_parts < 1:
        raise ValueError(f"n_parts must be an integer >= 1, got {n_parts}")
    n_parts = int(n_parts)
    known = truth >= 0
    pred, truth = pred[known].astype(np.int64), truth[known].astype(np.int64)
    if len(truth) == 0:
        raise ValueError("truth has no known labels (all < 0): nothing to score")
    for name, arr in (("pred", pred), ("truth", truth)):
        if arr.min() < 0 or arr.max() >= n_parts:
            raise ValueError(f"{name} labels must be in 0..{n_parts - 1}, got values {arr.min()}..{arr.max()}")
    confusion = np.zeros((n_parts, n_parts), dtype=np.int64)
    np.add.at(confusion, (pred, truth), 1)
    row, col = linear_sum_assignment(-confusion)
    mapping = np.arange(n_parts)
    mapping[row] = col
    mapped = mapping[pred]
    accuracy = float(np.mean(mapped == truth))
    ious = []
    for p in range(n_parts):
        inter = np.sum((mapped == p) & (truth == p))
        union = np.sum((mapped == p) | (truth == p))
        ious.append(1.0 if union == 0 else float(inter / union))
    return {"accuracy": accuracy, "mean_iou": float(np.mean(ious)), "per_part_iou": ious, "mapping": mapping.tolist()}


def _manifest_value(collection: Any, key: str) -> Any:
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
