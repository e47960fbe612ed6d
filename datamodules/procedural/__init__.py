"""Procedural shape collections (the built-in default data): airplanes, chairs, tables, cars.

``make_shape(family, index, seed)`` builds shape ``index`` of a collection deterministically from
``(seed, family, index)``; a collection of any size is ``[make_shape(f, i, seed) for i in range(n)]``.
``rare_share`` swaps a share of them for a family's rare designs (airplanes: one-offs, each with three
wing or fuselage parameters beyond the common ranges), a tail of unique shapes such as real collections have.
Every shape is a union of labelled convex primitives with an exact SDF, normalised to the paper's
frame (centred in x/y, largest bbox side 2, lowest point on ``family_ground_z(family)``), z up,
mirror-symmetric about x = 0; airplanes fly and cars drive toward +y, chairs face -y.
"""

from __future__ import annotations

import zlib

import numpy as np

from datamodules.procedural import airplanes, cars, chairs, tables
from datamodules.procedural.base import Family, Part, ProceduralShape

__all__ = [
    "FAMILIES",
    "Family",
    "Part",
    "ProceduralShape",
    "check_rare_share",
    "family_forward",
    "family_ground_z",
    "family_label_names",
    "family_version",
    "make_shape",
]

FAMILIES: dict[str, Family] = {
    "airplanes": Family(
        "airplanes",
        airplanes.LABEL_NAMES,
        airplanes.GROUND_Z,
        airplanes.build_airplane,
        airplanes.SEGMENTATION_PARTS,
        airplanes.RARE_DESIGNS,
        forward="y",
    ),
    "chairs": Family(
        "chairs", chairs.LABEL_NAMES, chairs.GROUND_Z, chairs.build_chair, chairs.SEGMENTATION_PARTS, forward="-y"
    ),
    "tables": Family("tables", tables.LABEL_NAMES, tables.GROUND_Z, tables.build_table, tables.SEGMENTATION_PARTS),
    "cars": Family("cars", cars.LABEL_NAMES, cars.GROUND_Z, cars.build_car, cars.SEGMENTATION_PARTS, forward="y"),
}


_RARE_STREAM = 0x52415245  # "RARE": the entropy word of the per-index draw of a rare design


def _family(family: str) -> Family:
    try:
        return FAMILIES[family]
    except (KeyError, TypeError):
        raise ValueError(f"unknown procedural family {family!r}; choose one of {sorted(FAMILIES)}") from None


def family_version(family: str) -> int:
    """The generator version of ``family`` (`Family.version`)."""
    return int(_family(family).version)


def family_label_names(family: str) -> list[str]:
    """Part label names of ``family``, in label-index order."""
    return list(_family(family).label_names)


def family_forward(family: str) -> str | None:
    """The horizontal axis ``family``'s shapes point along ("y" airplanes and cars, "-y" chairs; None tables)."""
    return _family(family).forward


def family_ground_z(family: str) -> float:
    """Ground plane height of ``family`` in normalised coordinates (-0.5 airplanes, -1.0 otherwise)."""
    return float(_family(family).ground_z)


def check_rare_share(family: str, rare_share: float) -> None:
    """Raise ValueError unless ``rare_share`` is in [0, 1] and, when set, ``family`` has rare designs."""
    if not 0.0 <= float(rare_share) <= 1.0:
        raise ValueError(f"procedural rare_share must be in [0, 1], got {rare_share!r}")
    designed = [name for name, fam in FAMILIES.items() if fam.rare_designs]
    if rare_share and family not in designed:
        raise ValueError(
            f"procedural family {family!r} has no rare designs (families with some: {designed}); "
            f"rare_share must be 0, got {rare_share!r}"
        )


def make_shape(family: str, index: int, seed: int, rare_share: float = 0.0) -> ProceduralShape:
    """Shape ``index`` of the seeded collection of ``family`` (deterministic in ``(family, index, seed,
    rare_share)``). With ``rare_share`` > 0 that share of the indices (drawn per index) is one of the family's
    rare designs instead, in equal parts; every other shape is the same as with ``rare_share`` 0."""
    fam = _family(family)
    for name, value in (("index", index), ("seed", seed)):
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 0:
            raise ValueError(f"procedural {name} must be a non-negative integer, got {value!r}")
    check_rare_share(fam.name, rare_share)
    key = [int(seed), zlib.crc32(fam.name.encode()), int(index)]
    design = None
    if rare_share:
        # A stream of its own: the common shapes' geometry does not depend on rare_share.
        pick = np.random.default_rng(np.random.SeedSequence(key + [_RARE_STREAM]))
        if pick.random() < float(rare_share):
            design = fam.rare_designs[int(pick.integers(len(fam.rare_designs)))]
    rng = np.random.default_rng(np.random.SeedSequence(key))
    return fam.make(rng, extra_params={"family": fam.name, "index": int(index), "seed": int(seed)}, design=design)
