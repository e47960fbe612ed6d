"""The one editing API: encode, decode, edit with manifold projection, style transfer, variations,
segmentation and the two latent-space measurements of the paper (Sections 3.4, 4.3, Appendix B).

Every caller (the ``shape-edit`` CLI, the callbacks, the evaluation and the browser editor) goes through
:class:`ShapeEditor`. All public methods run under ``torch.no_grad()`` with the module in eval mode and
restore the module's previous train/eval mode afterwards, so callbacks may call them during training.
ShapeEditor ties together the modules that do the work: editing.run_folder (which files of a run folder),
editing.shape_inputs (what a shape argument means), editing.codec (chunked encode/decode),
editing.projection (the editing algorithm), editing.variations, editing.segmentation, editing.measures (the
measures) and editing.familiarity (how far a user's mesh lies from the training collection).

Shapes are given as one of
- a collection shape id (``str``) or index (``int``) of the run's prepared collection,
- a mesh file path (``str`` / ``Path``) or a :class:`MeshFile` (the path with its up / forward axis; a
  bare path is read in the axes the run's collection was prepared in), converted to z-up, normalised like
  the collection, signed distance at the fixed encoder positions; :meth:`ShapeEditor.frame` maps results
  back into the file's own axes and scale, :meth:`ShapeEditor.fit_report` says how far the file lies
  from the training collection,
- SDF samples ``(N, 4)`` (xyz + signed distance), normally at :attr:`ShapeEditor.encode_positions`,
- a :class:`Latent` (used as is).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch

from datamodules.prepare import open_collection
from datamodules.shape_datamodule import fixed_uniform_subset
from editing import codec, variations
from editing.codec import (
    BOX_BOUND,
    MAX_POINTS_PER_PASS,
    Latent,
    inference,
    inference_mode,
    module_device,
    resolve_device,
)
from editing.measures import EditRetention, MeasureMethods, OutwardEdit, score_segmentation
from editing.projection import (
    EditResult,
    MirrorPlane,
    check_integer,
    check_positive,
    gradual_edit,
    mirror_plane_of,
    mirror_symmetric,
    validate_moves,
)
from editing.run_folder import collection_root, read_config_value, stage_file
from editing.segmentation import SegmentationMethods
from editing.shape_inputs import MESH_SUFFIXES, MeshFile, ShapeInputs, ShapeLike
from geometry.marching_cubes import extract_mesh
from lightning_modules.style_autoencoder_module import StyleAutoencoderModule

__all__ = [
    "BOX_BOUND",
    "MAX_POINTS_PER_PASS",
    "MESH_SUFFIXES",
    "EditResult",
    "EditRetention",
    "Latent",
    "MeshFile",
    "OutwardEdit",
    "ShapeEditor",
    "ShapeLike",
    "resolve_device",
    "score_segmentation",
]


class ShapeEditor(MeasureMethods, SegmentationMethods):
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
    encode_subset: how it is drawn ("farthest" or "random", `fixed_uniform_subset`); the datamodule that
        trained the module must use the same (validation and the norm statistics read that subset).
    """

    def __init__(
        self,
        module: torch.nn.Module,
        uniform_positions: np.ndarray,
        collection: Any | None = None,
        n_encode_points: int = 4096,
        device: str | torch.device | None = None,
        encode_seed: int = 0,
        encode_subset: str = "farthest",
    ) -> None:
        positions = np.asarray(uniform_positions, dtype=np.float32)
        if positions.ndim != 2 or positions.shape[1] != 3 or len(positions) == 0:
            raise ValueError(f"uniform_positions must have shape (Nu, 3) with Nu > 0, got {positions.shape}")
        check_integer("n_encode_points", n_encode_points)
        self.module = module
        if device is not None:
            self.module.to(resolve_device(device))
        self.collection = collection
        self.uniform_positions = positions
        # The subset validation encodes from too: the style pool's norm statistics are computed at it.
        self.encode_index = fixed_uniform_subset(
            positions, int(n_encode_points), encode_seed, encode_subset, getattr(collection, "root", None)
        )
        self.encode_positions = positions[self.encode_index]  # (n, 3)
        self._encode_positions_t: torch.Tensor | None = None
        self.inputs = ShapeInputs(collection, self.encode_positions, self.encode_index)
        #: The run folder (set by from_run): where the collection statistics of `fit_report` are kept.
        self.run_dir: Path | None = None

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_run(cls, run_dir: str | Path, device: str | torch.device | None = "auto", **kwargs: Any) -> ShapeEditor:
        """Load ``run_dir/autoencoder/autoencoder.ckpt`` onto ``device`` (:func:`resolve_device`; "auto":
        CUDA when available, else the CPU) and the collection named in
        ``run_dir/prepare/collection.json`` ({"root": path}). A stage the run reused from another run
        (its config's ``shared_run``: ablations, sweep trials) is read from that run's folder. Unless
        given, ``n_encode_points`` is the run's ``data.uniform_per_item``: the encoders see as many samples
        as in training (PointNet's max pool depends on the count), and ``encode_subset`` the run's
        ``data.encode_subset`` ("random" for runs whose config predates the option).

        Raises FileNotFoundError naming the missing file when the run lacks one of them.
        """
        target = resolve_device(device)  # a bad device name fails before any file is read
        run_dir = Path(run_dir)
        if not run_dir.is_dir():
            raise FileNotFoundError(
                f"run folder {run_dir} does not exist (expected a folder made by `shape-edit train`)"
            )
        ckpt = stage_file(run_dir, "autoencoder", "autoencoder.ckpt")
        coll_json = stage_file(run_dir, "prepare", "collection.json")
        for needed, stage in ((ckpt, "autoencoder"), (coll_json, "prepare")):
            if not needed.is_file():
                raise FileNotFoundError(
                    f"run folder {run_dir} lacks {needed} (the {stage} stage has not finished; run `shape-edit train` first)"
                )
        collection = open_collection(collection_root(run_dir, coll_json))
        if "n_encode_points" not in kwargs:
            count = read_config_value(run_dir, "data.uniform_per_item")
            if count:
                kwargs["n_encode_points"] = int(count)
        kwargs.setdefault("encode_subset", read_config_value(run_dir, "data.encode_subset", "random"))
        module = StyleAutoencoderModule.load_from_checkpoint(str(ckpt), map_location=target)
        module.to(target)
        module.eval()
        editor = cls(module, collection.uniform_positions, collection=collection, device=target, **kwargs)
        editor.run_dir = run_dir
        return editor

    # ------------------------------------------------------------------ internals
    @property
    def device(self) -> torch.device:
        return module_device(self.module)

    def _inference_mode(self):
        return inference_mode(self.module)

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
        """sdf (B, n) at the fixed positions -> handles (B, k, 3), style (B, S) on self.device."""
        return codec.encode_sdf(self.module, self._positions_t(), sdf)

    def _encode_cloud(self, cloud: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """cloud (B, N, 4) -> handles (B, k, 3), style (B, S)."""
        return codec.encode_cloud(self.module, cloud)

    def _decode_batch(self, handles: torch.Tensor, style: torch.Tensor, xyz: torch.Tensor | np.ndarray) -> torch.Tensor:
        """handles (B, k, 3), style (B, S), xyz (N, 3) shared by all latents -> sdf (B, N) on self.device."""
        return codec.decode_batch(self.module, handles, style, xyz)

    def _project(
        self, handles: torch.Tensor, style: torch.Tensor, fit_steps: int = 0, mirror: MirrorPlane | None = None
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """One decode/encode round, the paper's projection: (B,k,3), (B,S) -> re-encoded handles (B,k,3), style
        (B,S). The editor's inference-time options, off by default and in every measure: `fit_steps` > 0 fits
        the re-encoded handles through the decoder with the given style (`codec.fit_handles`);
        `mirror` makes them mirror symmetric about it (`projection.mirror_symmetric`)."""
        sdf = self._decode_batch(handles, style, self._positions_t())
        h, s = self._encode_sdf(sdf)
        if fit_steps > 0:
            h = codec.fit_handles(self.module, self._positions_t(), sdf, h, style, fit_steps)
        if mirror is not None:
            h = mirror_symmetric(h, mirror)
        return h, s

    @property
    def surface_follows_by_construction(self) -> bool:
        """Whether the decoder reads the handles only through its warp of the query points, as they are (no
        learned handle prior before it): a moved handle then moves the surface near it because it moves the
        space, so `surface_follows_handle` holds by construction and measures nothing learned."""
        warp_only = bool(getattr(getattr(self.module, "decoder", None), "handles_through_inputs_only", False))
        return warp_only and getattr(self.module, "handle_prior", None) is None

    @property
    def ground_z(self) -> float:
        """Height of the collection's ground plane (from its manifest); -1.0 when unknown (paper default)."""
        return self.inputs.ground_z

    def _shape_input(self, shape: ShapeLike) -> tuple[str, Any]:
        return self.inputs.resolve(shape)

    def _fixed_sdf(self, shape: ShapeLike) -> torch.Tensor:
        """(n,) signed distances at the fixed encoder positions (a Latent or foreign cloud is decoded there)."""
        kind, value = self._shape_input(shape)
        if kind == "sdf":
            return value
        latent = value if kind == "latent" else self.encode(value)
        return self._decode_batch(latent.handles[None], latent.style[None], self._positions_t())[0].cpu()

    # ------------------------------------------------------------------ public API
    @inference
    def encode(self, shape: ShapeLike, up_axis: str | None = None, forward_axis: str | None = None) -> Latent:
        """Encode a shape (id, index, mesh path or MeshFile, (N,4) SDF samples or Latent) -> Latent (handles
        (k,3), style (S,)). up_axis / forward_axis: the axes of a mesh file (`geometry.axes.AXES`; None: the
        run's convention, see :class:`MeshFile`); ValueError for any other shape."""
        if up_axis is not None or forward_axis is not None:
            shape = self.mesh_file(shape, up_axis, forward_axis)
        kind, value = self._shape_input(shape)
        if kind == "latent":
            return value.clone()
        if kind == "sdf":
            h, s = self._encode_sdf(value[None])
        else:
            h, s = self._encode_cloud(value[None])
        return Latent(h[0], s[0])

    def mesh_file(self, shape: ShapeLike, up_axis: str | None = None, forward_axis: str | None = None) -> MeshFile:
        """The MeshFile of a mesh path (or MeshFile) with the given axes; ValueError for any other shape or
        a bad axis (checked here, before any mesh is read)."""
        file = self.inputs.mesh_file(shape)
        if file is None:
            raise ValueError(f"up_axis / forward_axis apply to mesh files only, not to {shape!r}")
        file = MeshFile(file.path, up_axis or file.up_axis, forward_axis or file.forward_axis)
        self.inputs.orientation(file)
        return file

    def frame(self, shape: ShapeLike) -> Any:
        """The `geometry.normalize.FileFrame` of a shape given as a mesh file (None for other shapes):
        ``frame.to_file(points)`` takes model-frame points back into the file's axes and scale."""
        return self.inputs.frame(shape)

    def fit_report(
        self, shape: ShapeLike, latent: Latent | None = None, mesh: Any = None, guess: bool | None = None
    ) -> Any:
        """How far a shape (a user's mesh file) lies from the training collection:
        :func:`editing.familiarity.fit_report` (latent: its encoding, default `encode(shape)`; mesh: that
        latent's mesh when already made at the reference resolution; guess: try the other orientations,
        default only when the report warns)."""
        from editing.familiarity import fit_report

        return fit_report(self, shape, latent=latent, mesh=mesh, guess=guess)

    def refine(
        self,
        shape: ShapeLike,
        steps: int = 300,
        lr: float = 0.005,
        points: int = 4096,
        latent: Latent | None = None,
        seed: int = 0,
    ) -> Latent:
        """Encode a shape, then fit its latent (handles and style) to `points` near-surface and `points`
        uniform SDF samples of the shape through the decoder (`StyleAutoencoderModule.fit_latent`;
        DeepSDF's inference, beyond the paper's feed-forward encoder): `steps` Adam steps from learning
        rate `lr`. latent: start there instead of the encoding. Shapes as for `encode` except a Latent
        (it has no samples to fit to). A fit can grow small surface pieces where none of its samples lie
        (the refine figures in docs/experiments/reconstruction-one-change-at-a-time.md)."""
        steps = check_integer("steps", steps, minimum=0)
        points = check_integer("points", points)
        lr = check_positive("lr", lr)
        start = latent if latent is not None else self.encode(shape)
        if steps == 0:
            return start.clone()
        samples = torch.from_numpy(self.inputs.fit_samples(shape, points, seed))[None].to(self.device)
        with self._inference_mode():
            handles, style = self.module.fit_latent(
                samples, start.handles[None].to(self.device), start.style[None].to(self.device), steps, lr
            )
        return Latent(handles[0], style[0])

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

    @inference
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
        return codec.sdf_function(self.module, latent)

    @inference
    def decode_mesh(self, latent: Latent, resolution: int = 64, level: float = 0.0, **extract_kwargs: Any) -> Any:
        """Mesh of a latent's level set via geometry.marching_cubes.extract_mesh -> trimesh.Trimesh
        (0 vertices when the level is never crossed)."""
        if int(resolution) < 2:
            raise ValueError(f"resolution must be >= 2 grid points per axis, got {resolution}")
        if not math.isfinite(float(level)):
            raise ValueError(f"level must be a finite number, got {level}")
        return extract_mesh(
            self.sdf_function(latent), resolution=int(resolution), level=float(level), bound=BOX_BOUND, **extract_kwargs
        )

    @inference
    def reencode(self, latent: Latent) -> Latent:
        """Decode a latent at the fixed positions and encode the result -> Latent (one projection)."""
        h, s = self._project(latent.handles[None], latent.style[None])
        return Latent(h[0], s[0])

    # ---- editing
    @inference
    def edit(
        self,
        shape_or_latent: ShapeLike,
        moves: Mapping[int, Any],
        step: float = 0.075,
        max_rounds: int = 10,
        min_progress: float = 0.03,
        pin: bool = False,
        on_round: Callable[[int, np.ndarray], None] | None = None,
        fit_steps: int = 0,
        mirror: bool = False,
    ) -> EditResult:
        """Move handles toward targets with the paper's gradual projection (Section 3.4,
        :func:`editing.projection.gradual_edit`).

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
        on_round(round, handles (k, 3)): called after every projection round (live feedback).
        fit_steps: an option beyond the paper: each round's re-encoded handles are fitted through the decoder
            for this many steps (`codec.fit_handles`), so the edit keeps what the decoder draws rather than
            what the encoder reads (0: the paper's projection).
        mirror: symmetric editing, an option beyond the paper: each round's handles are made mirror
            symmetric (`projection.mirror_symmetric`, the pairs and the plane from the start's handles), so a one-sided
            move is carried to the mirrored handle by construction rather than by what was learned.
        Raises ValueError on a bad index/target or parameter, naming the value and what is allowed.
        """
        check_positive("step", step)
        max_rounds = check_integer("max_rounds", max_rounds)
        if not (math.isfinite(min_progress) and min_progress >= 0):
            raise ValueError(f"min_progress must be a finite number >= 0, got {min_progress}")
        if isinstance(shape_or_latent, Latent):
            k = int(shape_or_latent.handles.shape[0])
        else:
            k = self.n_handles
        # Validated before encoding so that bad input fails before any expensive work (mesh SDF).
        targets = validate_moves(moves, k)
        fit_steps = check_integer("fit_steps", fit_steps, minimum=0)
        latent = self.encode(shape_or_latent)
        plane = mirror_plane_of(latent.handles) if mirror else None

        def project(h: torch.Tensor, s: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
            return self._project(h, s, fit_steps=fit_steps, mirror=plane)

        return gradual_edit(
            project,
            latent,
            targets,
            step=step,
            max_rounds=max_rounds,
            min_progress=min_progress,
            pin=pin,
            on_round=on_round,
        )

    @inference
    def transfer_style(self, a: ShapeLike, b: ShapeLike) -> tuple[Latent, Latent]:
        """Swap style vectors -> (Latent(a.handles, b.style), Latent(b.handles, a.style))."""
        # Encoded one at a time so each half equals encode(a) / encode(b) bit for bit (batched BLAS
        # kernels differ in the last bits).
        la, lb = self.encode(a), self.encode(b)
        return Latent(la.handles, lb.style), Latent(lb.handles, la.style)

    # ---- segmentation (Appendix B)
    def default_points(self, shape: ShapeLike, seed: int = 0) -> np.ndarray:
        """Surface points (M, 3) to segment: the collection's surface points of a collection shape, or
        2048 points sampled (seeded) on a mesh file's normalised surface."""
        return self.inputs.default_points(shape, seed)

    #: :func:`editing.variations.variations`: the paper's variation generator (Section 4.3), n latents.
    variations = inference(variations.variations)
