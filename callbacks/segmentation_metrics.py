"""Unsupervised segmentation by handle perturbation (Appendix B) scored against part labels."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from callbacks.base import PeriodicEditorCallback
from editing.measures import labelled_points, score_segmentation


def segment_and_score(
    editor, shape_id: str, truth: np.ndarray, n_shifts: int, seed: int = 0, points: np.ndarray | None = None
) -> dict | None:
    """Segment one shape into as many parts as its labels show and score it (None if < 2 parts present).

    truth: the labels `(M,)` of `points (M, 3)` (default: the shape's surface points, `editor.default_points`).
    Labels present are renumbered 0..n-1 for the Hungarian mapping; `per_label_iou` maps each original label
    back to its IoU.
    """
    truth = np.asarray(truth, dtype=np.int64)
    present = np.unique(truth[truth >= 0])
    if len(present) < 2:
        return None
    ranks = np.full(int(present.max()) + 1, -1, dtype=np.int64)
    ranks[present] = np.arange(len(present))
    dense_truth = np.where(truth >= 0, ranks[np.clip(truth, 0, None)], -1)
    pred = editor.segment(shape_id, len(present), points=points, n_shifts=n_shifts, seed=seed)
    score = score_segmentation(pred, dense_truth, len(present))
    score["per_label_iou"] = {int(label): float(score["per_part_iou"][j]) for j, label in enumerate(present)}
    return score


@dataclass(eq=False, kw_only=True)
class SegmentationMetrics(PeriodicEditorCallback):
    """Point accuracy and mean IoU after Hungarian mapping on labelled validation shapes, each shape segmented
    into the parts it shows (`val/seg_present_accuracy`, `val/seg_present_miou`), plus IoU per class.

    `every_n_epochs=0` runs it only at the end of training (it is the most expensive callback). n_points: the
    labelled surface points segmented per shape, drawn with `seed` (0: every one; the spectral clustering's
    cost grows faster than the count).
    """

    name = "segmentation"

    every_n_epochs: int = 0
    n_shifts: int = 128
    seed: int = 0
    n_points: int = 1024

    def measure(self, trainer, pl_module, editor, shape_ids: list[str], final: bool) -> dict[str, Any]:
        names = list(self.collection.label_names or [])
        accs, ious, per_class = [], [], {n: [] for n in names}
        rng = np.random.default_rng(self.seed)
        for shape_id in shape_ids:
            data = self.collection.load(shape_id)
            points, truth = labelled_points(data, data["surface_labels"], self.n_points, rng)
            score = segment_and_score(editor, shape_id, truth, self.n_shifts, self.seed, points)
            if score is None:
                continue
            accs.append(score["accuracy"])
            ious.append(score["mean_iou"])
            for label, iou in score["per_label_iou"].items():
                if label < len(names):
                    per_class[names[label]].append(iou)
        if not accs:
            return {}
        # "present": scored on the parts each shape shows, unlike the evaluation's segmentation_miou, which uses
        # the paper's fixed part count per class (experiments/protocols/segmentation_protocol.py).
        out = {"val/seg_present_accuracy": float(np.mean(accs)), "val/seg_present_miou": float(np.mean(ious))}
        out.update({f"val/seg_iou_{n}": float(np.mean(v)) for n, v in per_class.items() if v})
        return out
