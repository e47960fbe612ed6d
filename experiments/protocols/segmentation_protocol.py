"""Unsupervised part segmentation scored like BAE-Net's table (paper Appendix B, Table 2).

Per class, with the paper's part counts: airplane 3 (body, wing, tail; the procedural engines are merged
into the wing by default, as BAE-Net's "wing+engine", or into the body: `engine_to`), chair 4 (back,
seat, leg, arm), table 2 (top, leg). The merge is a label remap applied to the ground truth. Every shape
is segmented into exactly that many parts (the paper fixes the count, unlike BAE-Net's upper bound, so a
chair without arms still gets 4 clusters). Scores after Hungarian mapping of predicted to true labels:
point accuracy and BAE-Net's mean IoU over the class's parts, where a part absent from both the
prediction and the truth scores 1; both averaged over shapes.
"""

from __future__ import annotations

import time
from collections.abc import Sequence

import numpy as np

from datamodules.procedural import FAMILIES
from editing.measures import labelled_points, score_segmentation

#: The paper's part names per class (Table 2 / BAE-Net), as the procedural families declare them
#: (`Family.segmentation_parts`; class = family name without the plural s); label names map onto them.
PAPER_PARTS: dict[str, list[str]] = {
    name.rstrip("s"): list(family.segmentation_parts) for name, family in FAMILIES.items() if family.segmentation_parts
}


def class_of(family_or_names) -> str | None:
    """'airplanes' / 'chair' / label-name lists -> 'airplane' | 'chair' | 'table' | None."""
    if isinstance(family_or_names, str):
        name = family_or_names.lower().rstrip("s")
        return name if name in PAPER_PARTS else None
    names = list(family_or_names or [])
    for cls, parts in PAPER_PARTS.items():
        if set(parts) <= set(names) and len(set(names) - set(parts)) <= 1:
            return cls
    return None


def label_remap(label_names: Sequence[str], engine_to: str = "wing") -> tuple[np.ndarray, list[str]]:
    """Remap of the collection's labels to the paper's parts.

    Returns (mapping (n_labels,) int64: old label -> new label, new part names). For airplanes
    [body, wing, tail, engine] with engine_to="wing" the mapping is [0, 1, 2, 1] and the parts are
    [body, wing, tail]. Other classes map onto themselves (in the paper's part order when it is known).
    """
    names = list(label_names)
    if not names:
        raise ValueError("label_remap needs the collection's label names, got none")
    if "engine" in names:
        if engine_to not in ("wing", "body"):
            raise ValueError(f"segmentation_engine_to must be 'wing' or 'body', got {engine_to!r}")
        if engine_to not in names:
            raise ValueError(f"cannot merge engines into {engine_to!r}: labels are {names}")
    cls = class_of(names)
    targets = PAPER_PARTS[cls] if cls else [n for n in names if n != "engine"]
    mapping = np.empty(len(names), dtype=np.int64)
    for i, n in enumerate(names):
        key = engine_to if n == "engine" else n
        if key not in targets:
            targets = targets + [key]
        mapping[i] = targets.index(key)
    return mapping, list(targets)


def apply_remap(labels: np.ndarray, mapping: np.ndarray) -> np.ndarray:
    """(M,) labels (-1 = unknown) -> (M,) remapped labels (-1 stays -1)."""
    labels = np.asarray(labels, dtype=np.int64)
    if labels.size and labels.max() >= len(mapping):
        raise ValueError(f"label {labels.max()} has no entry in the remap of {len(mapping)} labels")
    return np.where(labels >= 0, mapping[np.clip(labels, 0, None)], -1)


def segmentation_protocol(
    editor,
    collection,
    ids: Sequence[str],
    *,
    n_shapes: int,
    n_shifts: int,
    n_points: int,
    engine_to: str = "wing",
    seed: int = 0,
) -> dict:
    """Segment up to n_shapes labelled shapes into the paper's part count and score them."""
    names = list(collection.label_names or [])
    if not names:
        return {}
    t0 = time.perf_counter()
    mapping, parts = label_remap(names, engine_to)
    n_parts = len(parts)
    rows, per_part = [], {p: [] for p in parts}
    rng = np.random.default_rng(seed)
    for shape_id in list(ids)[: int(n_shapes)]:
        data = collection.load(shape_id)
        truth_all = apply_remap(data["surface_labels"], mapping)
        if np.count_nonzero(truth_all >= 0) < max(2, n_parts):
            continue
        points, truth = labelled_points(data, truth_all, int(n_points), rng)
        pred = editor.segment(shape_id, n_parts, points=points, n_shifts=int(n_shifts), seed=seed)
        score = score_segmentation(pred, truth, n_parts)
        rows.append(
            {
                "shape": shape_id,
                "accuracy": score["accuracy"],
                "mean_iou": score["mean_iou"],
                **{f"iou_{p}": score["per_part_iou"][j] for j, p in enumerate(parts)},
            }
        )
        for j, p in enumerate(parts):
            per_part[p].append(score["per_part_iou"][j])
    if not rows:
        return {}
    cls = class_of(names) or "shape"
    out = {
        "segmentation_accuracy": float(np.mean([r["accuracy"] for r in rows])),
        "segmentation_miou": float(np.mean([r["mean_iou"] for r in rows])),
        "segmentation_shapes": len(rows),
        "segmentation_shifts": int(n_shifts),
        "segmentation_class": cls,
        "segmentation_parts": n_parts,
        **{f"segmentation_iou_{p}": float(np.mean(v)) for p, v in per_part.items()},
        "segmentation_per_shape": rows,
        "segmentation_seconds": time.perf_counter() - t0,
        "segmentation_params": {
            "class": cls,
            "parts": parts,
            "label_names": names,
            "remap": mapping.tolist(),
            "engine_to": engine_to if "engine" in names else None,
            "shapes": len(rows),
            "shifts": int(n_shifts),
            "points": int(n_points),
            "knn_fraction": 0.05,
            "seed": int(seed),
            "device": str(getattr(editor, "device", "cpu")),
            "iou": "BAE-Net: a part absent from prediction and truth scores 1",
        },
    }
    return out
