"""How far a user's mesh lies from what the model learned, and an honest word when it lies outside.

Every encoding of a mesh file is measured two ways against the run's training collection
(`editing.collection_stats`):
- its handles' distance to the nearest training shape's, in the units of the uniqueness protocol, and as
  a percentile of the collection's own nearest-neighbour distances: beyond the 99th percentile the shape
  is as far from the collection as only 1% of its own shapes are from one another;
- its reconstruction's Chamfer x100 to the input, as the evaluation measures a held-out shape's, against
  the held-out median: more than ``RECON_FACTOR`` times the median is a reconstruction much worse than
  the model's usual.
Either one makes the report warn, with the likely cause and the fix: the file's axes (when another axis
choice fits better, `editing.orientation`; the suggestion is printed, never applied), its proportions (a
normalised bounding box unlike any of the collection's: a part far from the rest, a base plate, another
scale per axis), else a shape unlike the collection; fixed by naming the axes, fitting the latent to the
shape (``--refine``), or training on a collection that holds such shapes.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from editing.collection_stats import CollectionStats, collection_stats, mesh_chamfer, nearest_distances, recon_chamfer
from editing.orientation import OrientationFit, guess_orientation
from geometry.axes import orientation_label
from geometry.sampling import sample_mesh_surface

__all__ = ["FitReport", "assess", "fit_report", "RECON_FACTOR", "PROPORTION_MARGIN"]

#: A reconstruction Chamfer above this multiple of the held-out median is "much worse".
RECON_FACTOR = 2.0
#: A normalised bounding-box side this much (normalised units; the largest side is 2) outside the range
#: of the collection's is an unusual proportion.
PROPORTION_MARGIN = 0.15
#: An orientation fits "better" when its error is below this share of the one used.
BETTER_ORIENTATION = 0.8
#: The axes are the likely cause when the better orientation brings the shape inside the collection, or
#: reconstructs it with at most this share of the Chamfer of the one used.
AXES_CHAMFER_SHARE = 0.5


@dataclass
class FitReport:
    """The fit of one encoding of a mesh file (see the module docstring). Distances in normalised units,
    Chamfer x100; orientation: (up, forward) the file was read with and rotation (3, 3) the rotation that
    gave, defaulted: whether that was the run's default; guesses: every axis choice, best first (only
    measured when asked for or when warning)."""

    file: str
    orientation: tuple[str, str | None]
    rotation: np.ndarray
    defaulted: bool
    handle_distance: float
    handle_percentile: float
    handle_limit: float
    chamfer_x100: float
    reference_median: float
    reference_source: str
    extents: np.ndarray
    collection_extents: tuple[np.ndarray, np.ndarray]
    guesses: list[OrientationFit] | None = None
    flags: dict = field(default_factory=dict)

    @property
    def warn(self) -> bool:
        """Whether the shape lies outside what the model learned."""
        return bool(self.flags.get("handles_far") or self.flags.get("reconstruction_poor"))

    @property
    def better_orientation(self) -> OrientationFit | None:
        """The best-fitting axis choice when it is not the one used, clearly fits better (error below
        BETTER_ORIENTATION of the used one's) and, where its Chamfer was measured, reconstructs closer; else None."""
        if not self.guesses:
            return None
        best = self.guesses[0]
        used = next((g for g in self.guesses if np.allclose(g.rotation, self.rotation)), None)
        if np.allclose(best.rotation, self.rotation):
            return None
        if used is not None and best.error >= BETTER_ORIENTATION * used.error:
            return None
        if best.chamfer_x100 is not None and not best.chamfer_x100 < self.chamfer_x100:
            return None
        return best

    def summary(self) -> str:
        """One line: the two measures against the collection's."""
        if not np.isfinite(self.chamfer_x100):
            recon = "reconstruction empty"
        else:
            recon = f"reconstruction Chamfer x100 {self.chamfer_x100:.2f}"
            if np.isfinite(self.reference_median):
                ratio = self.chamfer_x100 / self.reference_median
                recon += f" ({ratio:.1f}x the held-out median {self.reference_median:.2f})"
        return (
            f"fit to the training collection: handles {self.handle_distance:.3f} from the nearest training shape's "
            f"(percentile {self.handle_percentile:.0f} of the collection's nearest-neighbour distances, 99th "
            f"{self.handle_limit:.3f}); {recon}"
        )

    def warning(self, cli: bool = True) -> str:
        """The warning (several lines; "" when the report does not warn). cli: name the command-line
        options (else the editor's upload choices)."""
        if not self.warn:
            return ""
        up, forward = self.orientation
        read = _spoken(orientation_label(up, forward), cli) + (", the run's default" if self.defaulted else "")
        lines = [f"{self.file} lies outside what this model learned (read with {read}):"]
        if self.flags.get("handles_far"):
            lines.append(
                f"  - its handles are {self.handle_distance:.3f} from the nearest training shape's, farther than "
                f"{self.handle_percentile:.0f}% of the collection's shapes are from their nearest neighbour "
                f"(99th percentile {self.handle_limit:.3f})"
            )
        if self.flags.get("reconstruction_poor"):
            what = "empty" if not np.isfinite(self.chamfer_x100) else f"Chamfer x100 {self.chamfer_x100:.2f}"
            lines.append(
                f"  - its reconstruction ({what}) is much worse than the held-out median {self.reference_median:.2f}"
            )
        lines.append("  likely cause: " + self._cause(cli))
        axes = "--up-axis / --forward-axis" if cli else "the upload's Up axis / Forward axis"
        refine = "fit the latent to the shape (--refine STEPS), " if cli else ""
        lines.append(f"  fix: give the file's axes ({axes}), {refine}or train on a collection that holds such shapes")
        return "\n".join(lines)

    def _cause(self, cli: bool) -> str:
        """The likely cause: the axes when the file was read in the run's default ones and another choice
        fits better and would bring it inside the collection or much closer (AXES_CHAMFER_SHARE); else its
        proportions when they are unlike the collection's, else the shape itself (with the better-fitting
        axes as a note when they were given)."""
        better = self.better_orientation
        note = ""
        if better is not None and (better.inside or _much_closer(better.chamfer_x100, self.chamfer_x100)):
            label = _spoken(better.label, cli)
            if better.chamfer_x100 is not None:
                label += f" (reconstruction Chamfer x100 {better.chamfer_x100:.2f})"
            if better.inside is False:
                label += ", where it still lies outside the collection: a shape unlike the collection's"
            if self.defaulted:
                return f"the file's axes (read in the run's default ones): it fits best read with {label}"
            note = f"; in other axes it fits better: {label}"
        if self.flags.get("proportions_off"):
            lo, hi = self.collection_extents
            box = " x ".join(f"{v:.2f}" for v in self.extents)
            ranges = ", ".join(f"{a} {a_lo:.2f}-{a_hi:.2f}" for a, a_lo, a_hi in zip("xyz", lo, hi))
            return (
                f"its proportions or scale: normalised bounding box {box}, the collection's sides {ranges} "
                f"(a part far from the rest, a base plate, or another scale per axis){note}"
            )
        return "a shape unlike the collection's" + note

    def to_dict(self) -> dict:
        """Plain-JSON form (for the commands' records)."""
        return {
            "file": self.file,
            "up_axis": self.orientation[0],
            "forward_axis": self.orientation[1],
            "axes_defaulted": self.defaulted,
            "handle_distance": self.handle_distance,
            "handle_percentile": self.handle_percentile,
            "handle_limit_p99": self.handle_limit,
            "recon_chamfer_x100": self.chamfer_x100 if np.isfinite(self.chamfer_x100) else None,
            "reference_chamfer_x100_median": self.reference_median if np.isfinite(self.reference_median) else None,
            "reference_source": self.reference_source,
            "extents": [float(v) for v in self.extents],
            "warn": self.warn,
            "flags": dict(self.flags),
            "guesses": None if self.guesses is None else [g.to_dict() for g in self.guesses],
        }


def _much_closer(chamfer: float | None, used: float) -> bool:
    """Whether a Chamfer is at most AXES_CHAMFER_SHARE of the one used (any finite one beats an empty one)."""
    return chamfer is not None and np.isfinite(chamfer) and not chamfer > AXES_CHAMFER_SHARE * used


def _spoken(label: str, cli: bool) -> str:
    """An orientation's command-line options, or its words in the editor ("up y forward z")."""
    return label if cli else label.replace("--up-axis", "up").replace("--forward-axis", "forward").strip()


def assess(
    stats: CollectionStats, handles: np.ndarray, chamfer_x100: float, extents: np.ndarray, **fields: Any
) -> FitReport:
    """The report of an encoding's handles (k, 3), its reconstruction Chamfer x100 and its normalised
    bounding-box sides (3,) against a collection's statistics; fields: FitReport's file, orientation,
    defaulted (and guesses)."""
    distance = float(nearest_distances(np.asarray(handles)[None], stats.handles)[0])
    percentile = 100.0 * float(np.mean(stats.nn_distances <= distance))
    lo, hi = stats.extents.min(axis=0), stats.extents.max(axis=0)
    extents = np.asarray(extents, dtype=np.float64)
    median = float(stats.recon_median)
    flags = {
        "handles_far": distance > stats.handle_limit,
        "reconstruction_poor": bool(np.isfinite(median) and not chamfer_x100 <= RECON_FACTOR * median),
        "proportions_off": bool(np.any(extents < lo - PROPORTION_MARGIN) or np.any(extents > hi + PROPORTION_MARGIN)),
    }
    return FitReport(
        handle_distance=distance,
        handle_percentile=percentile,
        handle_limit=stats.handle_limit,
        chamfer_x100=float(chamfer_x100),
        reference_median=median,
        reference_source=stats.recon_source,
        extents=extents,
        collection_extents=(lo, hi),
        flags=flags,
        **fields,
    )


def fit_report(editor: Any, shape: Any, latent: Any = None, mesh: Any = None, guess: bool | None = None) -> FitReport:
    """The FitReport of a mesh file (a path or MeshFile) as the editor encodes it.

    latent: the encoding to judge (default ``editor.encode(shape)``; a refined one is judged as given).
    mesh: that latent's mesh when the caller already made it at the statistics' resolution and level
    (`editing.collection_stats.collection_stats(editor)`'s resolution / level); else it is made here. guess: measure every axis choice (None: only
    when the report warns); the best one, when it is not the one used, also gets its Chamfer measured.
    Raises ValueError for a shape that is not a mesh file.
    """
    file = editor.inputs.mesh_file(shape)
    if file is None:
        raise ValueError(f"fit reports are for mesh files; {shape!r} is not one")
    stats = collection_stats(editor)
    latent = editor.encode(file) if latent is None else latent
    normalised, frame = editor.inputs.load_file(file)
    truth = sample_mesh_surface(normalised, stats.surface_points, seed=1)[0]
    if mesh is None:
        chamfer = recon_chamfer(editor, latent, truth, stats.resolution, stats.level, stats.surface_points)
    else:
        chamfer = mesh_chamfer(mesh, truth, stats.surface_points)
    fields = {"file": str(file.path), "orientation": editor.inputs.orientation(file), "defaulted": file.up_axis is None}
    extents = np.ptp(np.asarray(normalised.vertices), axis=0)
    report = assess(stats, latent.handles.cpu().numpy(), chamfer, extents, rotation=frame.rotation, **fields)
    if guess or (guess is None and report.warn):
        report.guesses = guess_orientation(editor, file.path)
        better = report.better_orientation
        if better is not None:
            other = type(file)(file.path, better.up, better.forward)
            other_latent = editor.encode(other)
            other_truth = sample_mesh_surface(editor.inputs.load_mesh(other), stats.surface_points, seed=1)[0]
            better.chamfer_x100 = recon_chamfer(
                editor, other_latent, other_truth, stats.resolution, stats.level, stats.surface_points
            )
            handles = other_latent.handles.cpu().numpy()
            other_report = assess(stats, handles, better.chamfer_x100, extents, rotation=better.rotation, **fields)
            better.handle_distance = other_report.handle_distance
            better.inside = not other_report.warn
    return report
