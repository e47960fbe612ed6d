"""Procedural chairs: labels {back, seat, leg, arm}.

Raw frame: z up, the seat's width along x (mirror plane x = 0), the chair faces -y (backrest at +y),
the floor at z = 0.

Continuous parameters: seat width/depth/height/thickness, back height/tilt/thickness, leg radius,
leg taper, leg spread (splay), leg inset, arm height/width, pedestal column radius, base radius, ...
Discrete choices: back style (solid panel, vertical slats, ladder frame of horizontal rails),
armrests (yes/no), base (four legs or a pedestal column on a five-spoke base with casters).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from datamodules.procedural.base import Part, PartList
from geometry.primitives import Box, Capsule, Cylinder, RoundCone, Sphere, rotation_x

LABEL_NAMES = ["back", "seat", "leg", "arm"]
GROUND_Z = -1.0
#: The paper's parts of the class (BAE-Net's table).
SEGMENTATION_PARTS: tuple[str, ...] = ("back", "seat", "leg", "arm")


def _u(rng: np.random.Generator, lo: float, hi: float) -> float:
    return float(rng.uniform(lo, hi))


def build_chair(rng: np.random.Generator) -> tuple[list[Part], dict[str, Any]]:
    """Sample one chair -> (raw parts, params)."""
    parts = PartList(LABEL_NAMES)
    back_style = str(rng.choice(["solid", "slatted", "framed"]))
    armrests = bool(rng.uniform() < 0.4)
    base = str(rng.choice(["four_legs", "pedestal"], p=[0.7, 0.3]))

    width = _u(rng, 0.8, 1.15)
    depth = _u(rng, 0.75, 1.05)
    height = _u(rng, 0.8, 1.05)  # top of the seat above the floor
    seat_t = _u(rng, 0.07, 0.14)
    back_h = _u(rng, 0.75, 1.1)
    back_tilt = math.radians(_u(rng, 0.0, 18.0))
    back_t = _u(rng, 0.06, 0.1)
    seat_round = min(0.45 * seat_t, _u(rng, 0.01, 0.05))

    z_mid = height - 0.5 * seat_t
    parts.add("seat", Box([0.0, 0.0, z_mid], [0.5 * width, 0.5 * depth, 0.5 * seat_t], seat_round))

    params: dict[str, Any] = {
        "seat_width": width,
        "seat_depth": depth,
        "seat_height": height,
        "seat_thickness": seat_t,
        "back_height": back_h,
        "back_tilt_deg": math.degrees(back_tilt),
        "back_thickness": back_t,
        "back_style": back_style,
        "armrests": armrests,
        "base": base,
    }

    # ---- backrest: a tilted frame (local x = width, local y = thickness, local z = up the back)
    rot = rotation_x(-back_tilt)  # leans the top toward +y
    up = rot[:, 2]
    b0 = np.array([0.0, 0.5 * depth - 0.5 * back_t, z_mid])
    length = back_h + 0.5 * seat_t

    def back_box(x: float, s0: float, s1: float, half_x: float, half_t: float) -> Box:
        """Box spanning ``s0..s1`` along the back's up axis, centred at local x."""
        c = b0 + np.array([x, 0.0, 0.0]) + 0.5 * (s0 + s1) * up
        return Box(c, [half_x, half_t, 0.5 * (s1 - s0)], min(0.4 * min(half_x, half_t), 0.02), rot)

    if back_style == "solid":
        parts.add("back", back_box(0.0, 0.0, length, 0.5 * width, 0.5 * back_t))
    else:
        post_w = _u(rng, 0.06, 0.1)
        rail_h = _u(rng, 0.08, 0.16)
        params.update(post_width=post_w, top_rail_height=rail_h)
        x_post = 0.5 * width - 0.5 * post_w
        parts.add_mirrored("back", back_box(x_post, 0.0, length, 0.5 * post_w, 0.5 * back_t))
        parts.add("back", back_box(0.0, length - rail_h, length, 0.5 * width, 0.5 * back_t))
        inner = 0.5 * width - post_w
        if back_style == "slatted":
            n_slats = int(rng.integers(2, 6))
            slat_w = min(_u(rng, 0.045, 0.08), 1.6 * inner / (n_slats + 1))
            params.update(n_slats=n_slats, slat_width=slat_w)
            xs = np.linspace(-inner, inner, n_slats + 2)[1:-1]
            for x in xs[xs > 1e-9]:
                parts.add_mirrored("back", back_box(float(x), 0.0, length - 0.5 * rail_h, 0.5 * slat_w, 0.35 * back_t))
            if n_slats % 2:
                parts.add("back", back_box(0.0, 0.0, length - 0.5 * rail_h, 0.5 * slat_w, 0.35 * back_t))
        else:
            n_rails = int(rng.integers(1, 3))
            bar_h = _u(rng, 0.05, 0.09)
            params.update(n_rails=n_rails, rail_height=bar_h)
            free = length - rail_h - 0.5 * seat_t
            for k in range(n_rails):
                s = 0.5 * seat_t + free * (k + 1) / (n_rails + 1)
                parts.add("back", back_box(0.0, s - 0.5 * bar_h, s + 0.5 * bar_h, inner + 0.5 * post_w, 0.4 * back_t))

    # ---- base
    if base == "four_legs":
        leg_r = _u(rng, 0.035, 0.06)
        taper = _u(rng, 0.65, 1.0)
        inset = leg_r + _u(rng, 0.01, 0.1)
        spread = _u(rng, 0.0, 0.1)
        params.update(leg_radius=leg_r, leg_taper=taper, leg_inset=inset, leg_spread=spread)
        r_bot = leg_r * taper
        for sy in (-1.0, 1.0):
            top = [0.5 * width - inset, sy * (0.5 * depth - inset), z_mid]
            bot = [0.5 * width - inset + spread, sy * (0.5 * depth - inset + spread), r_bot]
            parts.add_mirrored("leg", RoundCone(top, bot, leg_r, r_bot))
    else:
        col_r = _u(rng, 0.045, 0.08)
        base_r = _u(rng, 0.38, 0.5) * max(width, depth)
        caster_r = _u(rng, 0.035, 0.05)
        spoke_r = _u(rng, 0.025, 0.04)
        params.update(column_radius=col_r, base_radius=base_r, caster_radius=caster_r, spoke_radius=spoke_r)
        z_hub = 2.0 * caster_r + spoke_r + _u(rng, 0.02, 0.08)
        parts.add("leg", Cylinder([0.0, 0.0, z_hub - spoke_r], [0.0, 0.0, z_mid], col_r))
        # five spokes at 90 + 72k degrees: a set closed under x -> -x
        for k in range(5):
            ang = math.radians(90.0 + 72.0 * k)
            end = np.array([base_r * math.cos(ang), base_r * math.sin(ang), 1.6 * caster_r])
            if abs(end[0]) < 1e-12:
                end[0] = 0.0
            if end[0] < 0.0:
                continue  # added as the mirror of its twin
            spoke = Capsule([0.0, 0.0, z_hub], end, spoke_r)
            caster = Sphere([end[0], end[1], caster_r], caster_r)
            if end[0] == 0.0:
                parts.add("leg", spoke)
                parts.add("leg", caster)
            else:
                parts.add_mirrored("leg", spoke)
                parts.add_mirrored("leg", caster)

    # ---- armrests: a rest on a front and a rear post standing on the seat's side edges
    if armrests:
        arm_h = _u(rng, 0.2, 0.32)
        arm_w = _u(rng, 0.06, 0.1)
        arm_t = _u(rng, 0.04, 0.07)
        post_r = _u(rng, 0.022, 0.035)
        params.update(arm_height=arm_h, arm_width=arm_w, arm_thickness=arm_t)
        x_a = 0.5 * width - 0.5 * arm_w
        y_front = -0.5 * depth + _u(rng, 0.0, 0.1)
        y_back = 0.5 * depth - back_t - 0.02
        z_top = height + arm_h
        rest_centre = [x_a, 0.5 * (y_front + y_back), z_top - 0.5 * arm_t]
        rest_half = [0.5 * arm_w, 0.5 * (y_back - y_front), 0.5 * arm_t]
        parts.add_mirrored("arm", Box(rest_centre, rest_half, 0.2 * min(arm_t, arm_w)))
        for y in (y_front + post_r + 0.02, y_back - post_r - 0.02):
            parts.add_mirrored("arm", Cylinder([x_a, y, z_mid], [x_a, y, z_top - 0.5 * arm_t], post_r))
    return parts.parts, params
