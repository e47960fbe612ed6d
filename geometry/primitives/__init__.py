"""Exact signed distance functions of convex primitives, with analytic bounds and surface samplers.

All functions take ``points (N, 3)`` and return ``(N,)`` float64 signed distances, negative inside.
The formulas are the exact Euclidean distances (Inigo Quilez's derivations, vectorised), so the union
(min) of several primitives is exact outside the union and a valid lower bound of depth inside.

Besides the plain functions (``sphere_sdf``, ``box_sdf``, ...) the package exposes primitive objects
(``Sphere``, ``Box``, ``Capsule``, ``Cylinder``, ``RoundCone``, ``Prism``) that also know their exact axis-aligned
bounding box, their surface area, an area-uniform surface sampler with analytic normals and their
mirror image across the x = 0 plane; the procedural shape families are built from these.

The package's modules: `base` (the `Primitive` interface and shared checks), `rotations`, `round` (sphere,
capsule, cylinder, round cone), `box`, `prism` and `functions` (the function interface and `union_sdf`).
"""

from geometry.primitives.base import Primitive
from geometry.primitives.box import Box
from geometry.primitives.functions import (
    box_sdf,
    capsule_sdf,
    cylinder_sdf,
    oriented_box_sdf,
    prism_sdf,
    round_cone_sdf,
    rounded_box_sdf,
    sphere_sdf,
    union_sdf,
)
from geometry.primitives.prism import Prism
from geometry.primitives.rotations import rotation_about, rotation_x, rotation_y, rotation_z
from geometry.primitives.round import Capsule, Cylinder, RoundCone, Sphere

__all__ = [
    "Primitive",
    "Sphere",
    "Box",
    "Capsule",
    "Cylinder",
    "RoundCone",
    "Prism",
    "sphere_sdf",
    "box_sdf",
    "rounded_box_sdf",
    "oriented_box_sdf",
    "capsule_sdf",
    "cylinder_sdf",
    "round_cone_sdf",
    "prism_sdf",
    "union_sdf",
    "rotation_x",
    "rotation_y",
    "rotation_z",
    "rotation_about",
]
