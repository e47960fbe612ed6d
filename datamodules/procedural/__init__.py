"""Procedural shape collections (the built-in default data): airplanes, chairs, tables, cars.

``make_shape(family, index, seed)`` builds shape ``index`` of a collection deterministically from
``(seed, family, index)``; a collection of any size is ``[make_shape(f, i, seed) for i in range(n)]``.
Every shape is a union of labelled convex primitives with an exact SDF, normalised to the paper's
frame (centred in x/y, largest bbox side 2, lowest point on ``family_ground_z(family)``), z up,
mirror-symmetric about x = 0; airplanes fly and cars drive toward +y, chairs face -y.
"""

from __future__ import annotations

import zlib

import numpy as np

from datamodules.procedural import airplanes, cars, chairs, tables
from datamodules.procedural.base import Family, Part, ProceduralShape

__all__ = ["FAMILIES", "Family", "Part", "ProceduralShape", "family_ground_z", "family_label_names", "make_shape"]

FAMILIES: dict[str, Family] = {
    "airplanes": Family("airplanes", airplanes.LABEL_NAMES, airplanes.GROUND_Z, airplanes.build_airplane, airplanes.SEGMENTATION_PARTS),
    "chairs": Family("chairs", chairs.LABEL_NAMES, chairs.GROUND_Z, chairs.build_chair, chairs.SEGMENTATION_PARTS),
    "tables": Family("tables", tables.LABEL_NAMES, tables.GROUND_Z, tables.build_table, tables.SEGMENTATION_PARTS),
    "cars": Family("cars", cars.LABEL_NAMES, cars.GROUND_Z, cars.build_car, cars.SEGMENTATION_PARTS),
}


def _family(family: str) -> Family:
    try:
        return FAMILIES[family]
    except (KeyError, TypeError):
        raise ValueError(f"unknown procedural family {family!r}; choose one of {sorted(FAMILIES)}") from None


def family_label_names(family: str) -> list[str]:
    """Part label names of ``family``, in label-index order."""
    return list(_family(family).label_names)


def family_ground_z(family: str) -> float:
    """Ground plane height of ``family`` in normalised coordinates (-0.5 airplanes, -1.0 otherwise)."""
    return float(_family(family).ground_z)


def make_shape(family: str, index: int, seed: int) -> ProceduralShape:
    """Shape ``index`` of the seeded collection of ``family`` (deterministic in ``(family, index, seed)``)."""
    fam = _family(family)
    for name, value in (("index", index), ("seed", seed)):
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 0:
            raise ValueError(f"procedural {name} must be a non-negative integer, got {value!r}")
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), zlib.crc32(fam.name.encode()), int(index)]))
    return fam.make(rng, extra_params={"family": fam.name, "index": int(index), "seed": int(seed)})
