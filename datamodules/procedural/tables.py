"""Procedural tables: labels {top, leg}.

Raw frame: z up, the floor at z = 0, the top's width along x and depth along y; tables are mirror
symmetric about x = 0 (and y = 0).

Continuous parameters: top width/depth/thickness/corner rounding, height, leg thickness, leg taper,
leg inset, pedestal column radius, base radius/thickness, trestle panel width, stretcher height.
Discrete choices: top shape (rectangular or round), base (four legs, central pedestal, two trestle
panels joined by a stretcher), leg section (round or square, for four legs; "none" otherwise).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from datamodules.procedural.base import Part, PartList
from geometry.primitives import Box, Cylinder, RoundCone

LABEL_NAMES = ["top", "leg"]
GROUND_Z = -1.0
#: The paper's parts of the class (BAE-Net's table).
SEGMENTATION_PARTS: tuple[str, ...] = ("top", "leg")


def _u(rng: np.random.Generator, lo: float, hi: float) -> float:
    return float(rng.uniform(lo, hi))


def build_table(rng: np.random.Generator) -> tuple[list[Part], dict[str, Any]]:
    """Sample one table -> (raw parts, params)."""
    parts = PartList(LABEL_NAMES)
    top_shape = str(rng.choice(["rectangular", "round"], p=[0.65, 0.35]))
    base = str(rng.choice(["four_legs", "pedestal", "trestle"], p=[0.5, 0.25, 0.25]))
    leg_section = str(rng.choice(["round", "square"]))
    if base != "four_legs":
        leg_section = "none"  # only four-legged tables have a leg section choice

    width = _u(rng, 1.4, 2.0)
    depth = width * _u(rng, 0.45, 0.8) if top_shape == "rectangular" else width
    height = _u(rng, 0.55, 1.3)
    top_t = _u(rng, 0.05, 0.12)
    corner = _u(rng, 0.01, 0.45) * top_t
    leg_t = _u(rng, 0.06, 0.13)  # leg diameter / side
    inset = _u(rng, 0.02, 0.2)
    z_mid = height - 0.5 * top_t
    params: dict[str, Any] = {
        "top_width": width,
        "top_depth": depth,
        "top_thickness": top_t,
        "top_corner_radius": corner,
        "height": height,
        "leg_thickness": leg_t,
        "leg_inset": inset,
        "top_shape": top_shape,
        "base": base,
        "leg_section": leg_section,
    }
    if top_shape == "rectangular":
        parts.add("top", Box([0.0, 0.0, z_mid], [0.5 * width, 0.5 * depth, 0.5 * top_t], corner))
    else:
        parts.add("top", Cylinder([0.0, 0.0, height - top_t], [0.0, 0.0, height], 0.5 * width))

    if base == "four_legs":
        taper = _u(rng, 0.6, 1.0) if leg_section == "round" else 1.0
        params["leg_taper"] = taper
        if top_shape == "rectangular":
            lx = 0.5 * width - inset - 0.5 * leg_t
            ly = 0.5 * depth - inset - 0.5 * leg_t
        else:
            rad = 0.5 * width - inset - 0.5 * leg_t
            lx = ly = rad / math.sqrt(2.0)
        for sy in (-1.0, 1.0):
            if leg_section == "round":
                r_top = 0.5 * leg_t
                r_bot = r_top * taper
                leg = RoundCone([lx, sy * ly, z_mid], [lx, sy * ly, r_bot], r_top, r_bot)
            else:
                leg = Box([lx, sy * ly, 0.5 * z_mid], [0.5 * leg_t, 0.5 * leg_t, 0.5 * z_mid], 0.15 * leg_t)
            parts.add_mirrored("leg", leg)
    elif base == "pedestal":
        col_r = _u(rng, 0.05, 0.12)
        base_r = _u(rng, 0.25, 0.4) * min(width, depth)
        base_t = _u(rng, 0.04, 0.08)
        base_r = max(base_r, 2.0 * col_r)
        params.update(column_radius=col_r, base_radius=base_r, base_thickness=base_t)
        parts.add("leg", Cylinder([0.0, 0.0, 0.0], [0.0, 0.0, base_t], base_r))
        parts.add("leg", Cylinder([0.0, 0.0, 0.5 * base_t], [0.0, 0.0, z_mid], col_r))
    else:
        # two panels at +-x joined by a stretcher, each standing on a foot rail
        reach = 0.5 * width if top_shape == "rectangular" else 0.5 * width * 0.7
        x_p = reach - inset - 0.5 * leg_t
        half_y_avail = 0.5 * depth if top_shape == "rectangular" else math.sqrt(max((0.5 * width) ** 2 - x_p**2, 0.0))
        panel_half_y = half_y_avail * _u(rng, 0.45, 0.75)
        foot_h = _u(rng, 0.05, 0.1)
        foot_half_y = min(half_y_avail * 0.95, panel_half_y * _u(rng, 1.2, 1.5))
        stretch_z = z_mid * _u(rng, 0.2, 0.55)
        stretch_t = _u(rng, 0.05, 0.1)
        params.update(panel_half_depth=panel_half_y, foot_height=foot_h, stretcher_height=stretch_z)
        r = 0.2 * min(leg_t, foot_h)
        parts.add_mirrored("leg", Box([x_p, 0.0, 0.5 * z_mid], [0.5 * leg_t, panel_half_y, 0.5 * z_mid], r))
        parts.add_mirrored("leg", Box([x_p, 0.0, 0.5 * foot_h], [0.8 * leg_t, foot_half_y, 0.5 * foot_h], r))
        parts.add("leg", Box([0.0, 0.0, stretch_z], [x_p, 0.5 * stretch_t, 0.5 * stretch_t], 0.2 * stretch_t))
    return parts.parts, params
