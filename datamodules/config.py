"""Data configuration (an OmegaConf structured config)."""

from __future__ import annotations

from dataclasses import dataclass

from geometry.axes import AXES

__all__ = ["AugmentConfig", "DataConfig", "SOURCES", "UP_AXES", "SIGN_TYPES", "ENCODE_SUBSETS"]

SOURCES = ("procedural", "mesh_folder")
UP_AXES = ("auto", *AXES)
SIGN_TYPES = ("fast_winding_number", "winding_number")
ENCODE_SUBSETS = ("farthest", "random")


@dataclass
class DataConfig:
    """Where shapes come from, how they are sampled and cached, and how batches are cut.

    Fields:
        source: "procedural" (built-in families) or "mesh_folder" (any folder of meshes, ShapeNet v1/v2).
        family: procedural family: airplanes, chairs, tables or cars (ignored for mesh folders).
        n_shapes: number of procedural shapes.
        seed: seeds the procedural shapes, the shared uniform positions and every per-shape sample.
        rare_share: procedural: share of the shapes drawn from the family's rare designs instead (airplanes:
            one-offs, each with three wing or fuselage parameters beyond the common ranges), a tail of unique
            shapes; the others stay as with 0.
        root: mesh folder (source="mesh_folder"); a ShapeNet synset folder or any folder of meshes.
        max_meshes: take at most this many meshes of the folder in sorted order (0 = all).
        up_axis: the meshes' up axis (x, y, z, -x, -y or -z), converted to our z-up; "auto" = "y" for ShapeNet
            layouts, else "z". Mesh files given to the editing commands are converted the same way by default.
        ground_z: height of the ground plane; None = family default (-0.5 airplanes, else -1.0; for
            mesh folders -0.5 for the ShapeNet airplane synset 02691156, else -1.0).
        cache_dir: folder holding one sub-folder per collection and settings.
        n_uniform: shared uniform positions in [-1.1, 1.1]^3 per collection.
        n_near: near-surface samples per shape (two Gaussian scales).
        n_surface: surface points (with normals and labels) per shape.
        workers: worker processes for prepare (0 or 1 = in the calling process).
        strict: make prepare fail (after preparing the rest) when any shape failed.
        sign_type: winding-number variant for mesh signs: "fast_winding_number" or "winding_number".
        remove_internal_faces: drop faces inside the solid before measuring mesh distances.
        val_fraction: fraction of shapes in the validation split.
        test_fraction: fraction of shapes in the test split.
        split_seed: seeds the train/val/test split.
        uniform_per_item: uniform samples per shape in a batch (the same positions for the whole batch).
        near_per_item: near-surface samples per shape in a batch.
        surface_per_item: surface points per shape in a batch.
        encode_subset: how the fixed subset of the uniform positions that validation, evaluation and the
            editor encode from is drawn: "farthest" (farthest-point sampling: evenly spread, so an
            encoding follows a moved shape alike for every shape) or "random" (runs made before the option).
    """

    source: str = "procedural"
    family: str = "airplanes"
    n_shapes: int = 64
    seed: int = 0
    # Keyed only when set, so stages trained before the field existed keep their stage keys.
    rare_share: float = 0.0
    root: str | None = None
    max_meshes: int = 0
    up_axis: str = "auto"
    ground_z: float | None = None
    cache_dir: str = "data_cache"
    n_uniform: int = 32768
    n_near: int = 32768
    n_surface: int = 4096
    workers: int = 2
    strict: bool = False
    sign_type: str = "fast_winding_number"
    remove_internal_faces: bool = True
    val_fraction: float = 0.1
    test_fraction: float = 0.1
    split_seed: int = 0
    uniform_per_item: int = 4096
    near_per_item: int = 4096
    surface_per_item: int = 2048
    encode_subset: str = "farthest"

    def validate(self) -> DataConfig:
        """Raise ValueError naming the first bad field; returns self."""
        if self.source not in SOURCES:
            raise ValueError(f"data.source must be one of {SOURCES}, got {self.source!r}")
        if self.up_axis not in UP_AXES:
            raise ValueError(f"data.up_axis must be one of {UP_AXES}, got {self.up_axis!r}")
        if self.encode_subset not in ENCODE_SUBSETS:
            raise ValueError(f"data.encode_subset must be one of {ENCODE_SUBSETS}, got {self.encode_subset!r}")
        if self.sign_type not in SIGN_TYPES:
            raise ValueError(f"data.sign_type must be one of {SIGN_TYPES}, got {self.sign_type!r}")
        for name in ("n_uniform", "n_near", "n_surface", "uniform_per_item", "near_per_item", "surface_per_item"):
            if int(getattr(self, name)) < 1:
                raise ValueError(f"data.{name} must be >= 1, got {getattr(self, name)!r}")
        if self.source == "procedural" and int(self.n_shapes) < 1:
            raise ValueError(f"data.n_shapes must be >= 1, got {self.n_shapes!r}")
        if not 0.0 <= float(self.rare_share) <= 1.0:
            raise ValueError(f"data.rare_share must be in [0, 1], got {self.rare_share!r}")
        if self.source == "mesh_folder" and float(self.rare_share):
            raise ValueError(
                f"data.rare_share is for procedural shapes; a mesh folder's shapes are its own, got {self.rare_share!r}"
            )
        if int(self.max_meshes) < 0:
            raise ValueError(f"data.max_meshes must be >= 0 (0 = all), got {self.max_meshes!r}")
        if int(self.workers) < 0:
            raise ValueError(f"data.workers must be >= 0, got {self.workers!r}")
        for name in ("val_fraction", "test_fraction"):
            value = float(getattr(self, name))
            if not 0.0 <= value < 1.0:
                raise ValueError(f"data.{name} must be in [0, 1), got {value!r}")
        if self.val_fraction + self.test_fraction >= 1.0:
            raise ValueError(
                f"data.val_fraction + data.test_fraction must be < 1, got {self.val_fraction} + {self.test_fraction}"
            )
        if self.source == "mesh_folder" and not self.root:
            raise ValueError("data.root must name a mesh folder when data.source='mesh_folder'")
        return self


@dataclass
class AugmentConfig:
    """Geometric augmentation of the handle encoder's training batches (`datamodules.augment`); 0 turns one off.

    Fields:
        translation: per-axis translation U[-t, t] of the cloud and its handles.
        scale: per-axis scaling by U[1 - s, 1 + s] about the origin.
        blend: handle warp moving each item's handles U[0, b] of the way toward the next item's.
        sigma: width of the warps' blend weights (normalised units).
        perturb: every handle moved on its own by U[-p, p]^3 (the cloud warped alike).
        perturb_fraction: share of the items perturbed.
        off_manifold_keep: share of a perturbation outside the collection's principal handle subspace the
            target keeps (1: the encoder reads every perturbation faithfully; less: it learns to pull
            implausible edits back toward the manifold, the re-projection that propagates edits).
        subspace_variance: variance share of the collection's handle sets that subspace holds.
        sdf_noise: noise U[-a, a] added to the input distances (targets unchanged: a denoising encoder).
        paired: the odd items of a batch become copies of the even ones before them, with the same
            transforms except the perturbation (`pair_index` in the batch): the handle encoder's loss
            then also compares the two readings' difference with the perturbation, a signal free of the
            targets' own noise (half as many distinct shapes per batch).
    """

    translation: float = 0.0
    scale: float = 0.0
    blend: float = 0.0
    sigma: float = 0.3
    perturb: float = 0.0
    perturb_fraction: float = 0.5
    off_manifold_keep: float = 1.0
    subspace_variance: float = 0.99
    sdf_noise: float = 0.0
    paired: bool = False

    def validate(self) -> AugmentConfig:
        """Raise ValueError naming the bad values; returns self."""
        rules = {
            "translation": ">= 0",
            "blend": ">= 0",
            "perturb": ">= 0",
            "sdf_noise": ">= 0",
            "scale": "in [0, 1)",
            "sigma": "> 0",
            "perturb_fraction": "in [0, 1]",
            "off_manifold_keep": "in [0, 1]",
            "subspace_variance": "in (0, 1]",
        }
        ok = {
            ">= 0": lambda v: v >= 0,
            "in [0, 1)": lambda v: 0 <= v < 1,
            "> 0": lambda v: v > 0,
            "in [0, 1]": lambda v: 0 <= v <= 1,
            "in (0, 1]": lambda v: 0 < v <= 1,
        }
        bad = [
            f"{name}={getattr(self, name)} (must be {rule})"
            for name, rule in rules.items()
            if not ok[rule](getattr(self, name))
        ]
        if bad:
            raise ValueError(f"augment config: {', '.join(bad)}")
        return self
