"""The evaluation stage: every protocol of the registry on a trained run, written to `metrics.json`.

`evaluate_run` loads the run's editor, computes the seeded splits the DataModule trained on and runs the
protocols of `PROTOCOLS` in order on an `EvaluationContext`: held-out reconstruction
(`experiments/reconstruction.py`), latent-space checks, handle geometry, COV/MMD, segmentation, the ablation
measures (`experiments/protocols/`) and a demo edit and style transfer (`experiments/demo_edit.py`). Their
sizes are `evaluation.*` fields (cpu-sized defaults); each protocol's parameters are written beside its
numbers in `metrics.json` (`protocols`) and logged to wandb (`experiments/wandb_logging.py`).
`evaluate/details.json` holds the per-shape rows of every protocol (also kept in `evaluate/metrics.json`);
`experiments/summary.py` prints the flat metrics.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from omegaconf import DictConfig, OmegaConf

from datamodules.shape_datamodule import split_indices
from datamodules.sources import load_geometry, resolve_source
from editing.api import ShapeEditor, resolve_device
from editing.measures import EditProbe
from editing.run_folder import stage_file
from experiments.demo_edit import demo_edit, demo_transfer
from experiments.environment import environment
from experiments.protocols.ablation_measures import ablation_measures
from experiments.protocols.cov_mmd import cov_mmd_protocol
from experiments.protocols.handle_geometry import collection_extent_metrics, handle_encoder_response
from experiments.protocols.latent_properties import editability, noise_reprojection, uniqueness_editability
from experiments.protocols.segmentation_protocol import segmentation_protocol
from experiments.reconstruction import geometry_loader, reconstruction_metrics, surface_sampler
from experiments.wandb_logging import log_evaluation
from geometry.io import atomic_export_mesh, atomic_write_json
from geometry.marching_cubes import extract_mesh
from lightning_modules.losses import style_spread, vector_penalty


def _splits(cfg: DictConfig, collection) -> tuple[list[str], list[str], list[str]]:
    """The DataModule's seeded (train, val, test) split of the collection, as shape ids."""
    ids = list(collection.shape_ids)
    parts = split_indices(
        len(ids), float(cfg.data.val_fraction), float(cfg.data.test_fraction), int(cfg.data.split_seed)
    )
    return tuple([ids[i] for i in part] for part in parts)  # type: ignore[return-value]


def latent_metrics(editor, cfg: DictConfig, ids: list[str], seed: int = 0) -> dict:
    """Noise re-projection (protocol 1a) and editability (1c) on held-out shapes."""
    ev = cfg.evaluation
    out = noise_reprojection(
        editor, ids, int(ev.n_noise_trials), noise=float(ev.get("noise_amplitude", 0.03)), seed=seed
    )
    out.update(
        editability(
            editor,
            ids,
            int(ev.n_edit_trials),
            EditProbe(
                shift=ev.uniqueness_shift, surface_distance=ev.surface_follow_distance, edit_offset=ev.edit_offset
            ),
            seed=seed,
        )
    )
    return out


def style_spread_metrics(styles: np.ndarray) -> dict:
    """The encoded styles `(M, S)` of M >= 2 shapes -> `style_spread` (`lightning_modules.losses.style_spread`,
    the same figure training logs) and `style_norm`, the mean ||s||."""
    styles_t = torch.as_tensor(np.asarray(styles, dtype=np.float64))
    return {"style_spread": float(style_spread(styles_t)), "style_norm": float(vector_penalty(styles_t))}


def handle_metrics(editor, cfg: DictConfig, run_dir: Path, collection, ids: list[str], geometry=None) -> dict:
    """Do the handles follow the geometry (experiments/protocols/handle_geometry.py): the canonical handles
    of every shape and the encoded handles of the held-out shapes against the shapes' half extents, and
    the handle encoder's response to translated and stretched exact SDFs."""
    ev = cfg.evaluation
    handles_file = stage_file(run_dir, "handles", "handles.npz")
    out: dict = {}
    if handles_file.is_file():
        with np.load(handles_file) as z:
            canonical, shape_ids = z["handles"], [str(i) for i in z["shape_ids"]]
        out.update(collection_extent_metrics("canonical_extent", canonical, collection, shape_ids))
    if len(ids) >= 3:
        latents = editor.encode_many(ids)
        encoded = np.stack([lat.handles.numpy() for lat in latents])
        out.update(collection_extent_metrics("encoded_extent", encoded, collection, ids))
        out.update(style_spread_metrics(np.stack([lat.style.numpy() for lat in latents])))
    n = int(ev.encoder_response_shapes)
    if n > 0:
        geometry = geometry or geometry_loader(cfg)
        out.update(
            handle_encoder_response(
                editor, lambda i: geometry(i).signed_distance, ids[:n], mesh_resolution=int(ev.mesh_resolution)
            )
        )
    return out


def uniqueness_metrics(editor, collection, cfg: DictConfig, seed: int = 0) -> dict:
    """Protocol 1b on the whole collection (or `uniqueness_pool` shapes of it)."""
    ev = cfg.evaluation
    if int(ev.uniqueness_group) <= 0 or len(collection.shape_ids) < 2:
        return {}
    return uniqueness_editability(
        editor,
        list(collection.shape_ids),
        int(ev.uniqueness_group),
        n_shifts=int(ev.uniqueness_shifts),
        shift=float(ev.uniqueness_shift),
        seed=seed,
        pool=ev.uniqueness_pool,
        paired_draws=bool(ev.uniqueness_paired_draws),
    )


def cov_mmd_metrics(editor, collection, cfg: DictConfig, seed: int = 0, geometry=None) -> dict:
    """Protocol 2 (COV/MMD of variations, with the no-edit and ground-truth baselines on the same split)."""
    ev = cfg.evaluation
    ids = list(collection.shape_ids)
    n_a = min(int(ev.cov_a), len(ids) - 1)
    if n_a <= 0:
        return {}
    return cov_mmd_protocol(
        editor,
        ids,
        surface_sampler(cfg, geometry),
        n_a=n_a,
        n_variations=int(ev.cov_variations),
        n_b=ev.cov_b,
        n_points=int(ev.cov_points),
        rounds=int(ev.cov_rounds),
        mesh_resolution=int(ev.cov_mesh_resolution),
        mesh_level=float(ev.mesh_level),
        rescale_points=int(ev.cov_rescale_points),
        rescale_pairs=int(ev.cov_rescale_pairs),
        seed=seed,
    )


def segmentation_metrics(editor, collection, cfg: DictConfig, ids: list[str], seed: int = 0) -> dict:
    """Protocol 3: handle-perturbation segmentation (Appendix B) into the paper's part count per class
    (airplane 3 with engines merged, chair 4, table 2), Hungarian-mapped accuracy and BAE-Net mean IoU."""
    if not collection.label_names:
        return {}
    ev = cfg.evaluation
    return segmentation_protocol(
        editor,
        collection,
        ids,
        n_shapes=int(ev.segmentation_shapes),
        n_shifts=int(ev.segmentation_shifts),
        n_points=int(ev.segmentation_points),
        engine_to=str(ev.segmentation_engine_to),
        seed=seed,
    )


def ablation_metrics(editor, cfg: DictConfig, ids: list[str], seed: int = 0, geometry=None) -> dict:
    """The ablation measures (experiments/protocols/ablation_measures.py) on held-out shapes."""
    ev = cfg.evaluation
    if int(ev.ablation_shapes) <= 0:
        return {}
    geometry = geometry or geometry_loader(cfg)
    return ablation_measures(
        editor,
        ids,
        int(ev.ablation_shapes),
        step=float(ev.ablation_step),
        directions=int(ev.ablation_directions),
        seed=seed,
        topology_shapes=int(ev.ablation_topology_shapes),
        topology_steps=int(ev.ablation_topology_steps),
        swap_shapes=None if ev.ablation_swap_shapes is None else int(ev.ablation_swap_shapes),
        signed_distance_of=lambda shape_id: geometry(shape_id).signed_distance,
        style_shapes=None if ev.ablation_style_shapes is None else int(ev.ablation_style_shapes),
    )


def save_ground_truth_meshes(cfg: DictConfig, ids: list[str], out_dir: Path, resolution: int = 96) -> None:
    """`gt_<id>.ply` of the source surfaces (marching cubes of the exact SDF) beside the reconstructions."""
    source = resolve_source(OmegaConf.to_object(cfg.data))
    items = {item.shape_id: item for item in source.items}
    for shape_id in ids:
        if shape_id not in items:
            continue
        geometry = load_geometry(items[shape_id], source.settings)
        mesh = extract_mesh(
            lambda p, g=geometry: np.asarray(g.signed_distance(p), dtype=np.float32), resolution=resolution
        )
        atomic_export_mesh(mesh, out_dir / f"gt_{shape_id}.ply")


@dataclass
class EvaluationContext:
    """What every evaluation protocol reads: the editor on the trained run, its config and folder, the seeded
    splits the DataModule trained on (train, held out) and the shapes' exact geometry; the collection, the
    output folder, the protocols' shapes and the seed follow from these."""

    editor: Any
    cfg: DictConfig
    run_dir: Path
    train_ids: list[str]
    held_out: list[str]
    geometry: Any  # `geometry_loader(cfg)`: each shape's exact geometry loaded once for every protocol

    @property
    def collection(self):
        """The run's prepared collection (the editor's)."""
        return self.editor.collection

    @property
    def out_dir(self) -> Path:
        """`<run>/evaluate/`, where the protocols write."""
        return self.run_dir / "evaluate"

    @property
    def held(self) -> list[str]:
        """The first `evaluation.n_shapes` held-out shapes."""
        return self.held_out[: int(self.cfg.evaluation.n_shapes)]

    @property
    def seed(self) -> int:
        return int(self.cfg.seed)


@dataclass(frozen=True)
class Protocol:
    """One entry of the evaluation registry.

    name: its key in `evaluation_timings`; run: EvaluationContext -> flat metrics; params: metrics keys of its
    parameter blocks -> their names under `protocols` in metrics.json; details: its per-shape / per-row
    lists (kept in evaluate/metrics.json and evaluate/details.json, not in the flat summary); when: whether
    it runs for a context (default: always).
    """

    name: str
    run: Callable[[EvaluationContext], dict]
    params: dict[str, str] = field(default_factory=dict)
    details: tuple[str, ...] = ()
    when: Callable[[EvaluationContext], bool] = lambda ctx: True


#: The evaluation protocols in the order they run: a new protocol is a module in experiments/protocols/
#: with a function of an EvaluationContext (its sizes as `evaluation.*` fields) and one entry here.
PROTOCOLS: tuple[Protocol, ...] = (
    Protocol(
        "reconstruction",
        lambda c: reconstruction_metrics(
            c.editor, c.collection, c.cfg, c.held, c.train_ids, mesh_dir=c.out_dir / "meshes", geometry=c.geometry
        ),
        details=("per_shape",),
    ),
    Protocol(
        "latent",
        lambda c: latent_metrics(c.editor, c.cfg, c.held, seed=c.seed),
        params={"noise_params": "noise_reprojection", "editability_params": "editability"},
        details=("noise_left_values", "editability_rows", "edit_draws"),
    ),
    Protocol(
        "handles",
        lambda c: handle_metrics(c.editor, c.cfg, c.run_dir, c.collection, c.held, geometry=c.geometry),
        params={"encoder_response_params": "handle_encoder_response"},
    ),
    Protocol(
        "uniqueness",
        lambda c: uniqueness_metrics(c.editor, c.collection, c.cfg, seed=c.seed),
        params={"uniqueness_params": "uniqueness_editability"},
        details=("uniqueness_rows",),
    ),
    Protocol(
        "cov_mmd",
        lambda c: cov_mmd_metrics(c.editor, c.collection, c.cfg, seed=c.seed, geometry=c.geometry),
        params={"cov_params": "cov_mmd"},
        details=("cov_rescale_pairs_x100",),
    ),
    Protocol(
        "segmentation",
        lambda c: segmentation_metrics(c.editor, c.collection, c.cfg, c.held_out, seed=c.seed),
        params={"segmentation_params": "segmentation"},
        details=("segmentation_per_shape",),
    ),
    Protocol(
        "ablation_measures",
        lambda c: ablation_metrics(c.editor, c.cfg, c.held_out, seed=c.seed, geometry=c.geometry),
        params={"ablation_params": "ablation_measures"},
        details=("abl_handle_sensitivity_per_handle", "topology_draws", "locality_draws", "swap_draws", "style_draws"),
    ),
    Protocol("demo_edit", lambda c: demo_edit(c.editor, c.cfg, c.held[0], c.out_dir)),
    Protocol(
        "demo_transfer",
        lambda c: demo_transfer(c.editor, c.cfg, c.held[0], c.held[1], c.out_dir),
        when=lambda c: len(c.held) > 1,
    ),
)
#: Per-shape / per-row lists: kept in evaluate/metrics.json and evaluate/details.json, not in the flat summary.
DETAIL_KEYS = tuple(key for protocol in PROTOCOLS for key in protocol.details)
#: Each protocol's parameter block (moved under `protocols` in metrics.json).
PARAM_KEYS = {key: name for protocol in PROTOCOLS for key, name in protocol.params.items()}


def evaluate_run(run_dir: Path, cfg: DictConfig) -> dict[str, Any]:
    """Every evaluation of a trained run; writes `<run>/evaluate/metrics.json` (+ details.json) and
    `<run>/metrics.json`; returns the flat metrics (no per-shape rows)."""
    run_dir = Path(run_dir)
    out_dir = run_dir / "evaluate"
    # The trainer's accelerator decides where the evaluation's decoder and encoders run ("auto": CUDA when
    # available), so `trainer.accelerator=gpu` moves every protocol, not only the fits.
    device = resolve_device(OmegaConf.select(cfg, "trainer.accelerator", default="auto"))
    out_dir.mkdir(parents=True, exist_ok=True)
    editor = ShapeEditor.from_run(run_dir, device=device)
    train_ids, val_ids, test_ids = _splits(cfg, editor.collection)
    ctx = EvaluationContext(
        editor=editor,
        cfg=cfg,
        run_dir=run_dir,
        train_ids=train_ids,
        held_out=test_ids or val_ids,
        geometry=geometry_loader(cfg),
    )
    held = ctx.held
    t0 = time.perf_counter()
    metrics: dict[str, Any] = {}
    timings: dict[str, float] = {}
    for protocol in PROTOCOLS:
        if not protocol.when(ctx):
            continue
        t = time.perf_counter()
        metrics.update(protocol.run(ctx))
        timings[protocol.name] = time.perf_counter() - t
    n_saved = min(int(cfg.evaluation.saved_reconstructions), len(held))
    if n_saved:
        t = time.perf_counter()
        try:
            save_ground_truth_meshes(cfg, held[:n_saved], out_dir / "meshes")
        except (ValueError, FileNotFoundError, OSError) as exc:  # renders are a convenience, never fatal
            print(f"evaluate: ground-truth meshes not written: {exc}")
        timings["ground_truth_meshes"] = time.perf_counter() - t
    metrics["evaluation_seconds"] = time.perf_counter() - t0
    metrics["evaluation_device"] = str(editor.device)
    metrics["environment"] = environment()
    metrics["evaluation_timings"] = timings
    metrics["evaluation_config"] = OmegaConf.to_container(cfg.evaluation, resolve=True)
    metrics["protocols"] = {name: metrics.pop(key) for key, name in PARAM_KEYS.items() if key in metrics}
    metrics["ablation"] = str(cfg.ablation)
    atomic_write_json(out_dir / "metrics.json", metrics)
    atomic_write_json(out_dir / "details.json", {k: metrics[k] for k in DETAIL_KEYS if k in metrics})
    flat = {k: v for k, v in metrics.items() if k not in DETAIL_KEYS}
    atomic_write_json(run_dir / "metrics.json", flat)
    log_evaluation(run_dir, cfg, metrics)
    return flat
