"""Procedural cars: labels {body, wheel}.

Raw frame: z up, the floor at z = 0, the car drives toward +y, its width along x (mirror plane x = 0).

Continuous parameters: length, width, ground clearance, body height and edge rounding, hood slope,
front face height, roof length, cabin height/width/rounding/position, windshield and rear-window
angles, wheel radius and width, front and rear overhang.
Discrete choices: cabin style (sedan, hatchback, pickup with an open bed), a rear spoiler
(sedans, yes/no) and a second rear axle (pickups: 4 or 6 wheels).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from datamodules.procedural.base import Part, PartList
from geometry.primitives import Box, Cylinder, Prism

LABEL_NAMES = ["body", "wheel"]
GROUND_Z = -1.0
#: Not a class of the paper's segmentation table: scored on its own labels.
SEGMENTATION_PARTS: tuple[str, ...] = ()


def _u(rng: np.random.Generator, lo: float, hi: float) -> float:
    return float(rng.uniform(lo, hi))


_YZX = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])  # local x, y, z -> world y, z, x


def _side_prism(profile: list[tuple[float, float]], half_width: float, radius: float) -> Prism:
    """A side profile ``[(y, z), ...]`` (convex, outer outline) extruded across x, edges rounded.

    The core polygon is the outline pulled in by ``radius`` toward its centroid along y and z
    separately, so the rounded solid keeps (almost exactly) the outline's extents.
    """
    poly = np.asarray(profile, dtype=np.float64)
    lo, hi = poly.min(axis=0), poly.max(axis=0)
    mid, half = 0.5 * (lo + hi), 0.5 * (hi - lo)
    core = mid + (poly - mid) * (half - radius) / half
    return Prism(core, half_width - radius, [0.0, 0.0, 0.0], _YZX, radius)


def build_car(rng: np.random.Generator) -> tuple[list[Part], dict[str, Any]]:
    """Sample one car -> (raw parts, params)."""
    parts = PartList(LABEL_NAMES)
    style = str(rng.choice(["sedan", "hatchback", "pickup"]))
    spoiler = style == "sedan" and bool(rng.uniform() < 0.45)
    wheel_count = 6 if style == "pickup" and rng.uniform() < 0.4 else 4

    length = _u(rng, 1.8, 2.2)
    width = length * _u(rng, 0.38, 0.46)
    clearance = _u(rng, 0.05, 0.12)
    body_h = _u(rng, 0.2, 0.3)
    body_round = _u(rng, 0.02, 0.05)
    nose_run = length * _u(rng, 0.06, 0.16)  # length of the hood's downward slope at the front
    nose_h = body_h * _u(rng, 0.45, 0.75)  # height of the front face
    tail_drop = body_h * _u(rng, 0.1, 0.35)
    tail_run = length * _u(rng, 0.02, 0.06)
    # the wheels must reach well into the body but not poke through its top
    wheel_r = float(np.clip(_u(rng, 0.14, 0.21), 0.5 * (clearance + 0.08), 0.5 * (clearance + 0.8 * body_h)))
    wheel_w = _u(rng, 0.1, 0.18)
    front_oh = wheel_r + length * _u(rng, 0.06, 0.14)
    rear_oh = wheel_r + length * _u(rng, 0.06, 0.14)
    cabin_h = _u(rng, 0.18, 0.3)
    cabin_hw = 0.5 * width * _u(rng, 0.78, 0.94)
    cabin_round = _u(rng, 0.03, 0.07)
    windshield = math.radians(_u(rng, 28.0, 55.0))

    z_top = clearance + body_h
    overlap = 0.06
    y0, y1, c = -0.5 * length, 0.5 * length, 0.04  # c: bottom chamfer
    body = [
        (y0 + c, clearance),
        (y1 - c, clearance),
        (y1, clearance + c),
        (y1, clearance + nose_h),
        (y1 - nose_run, z_top),
        (y0 + tail_run, z_top),
        (y0, z_top - tail_drop),
        (y0, clearance + c),
    ]
    parts.add("body", _side_prism(body, 0.5 * width, body_round))

    if style == "sedan":
        rear_window = math.radians(_u(rng, 25.0, 55.0))
        roof = length * _u(rng, 0.18, 0.3)
        roof_mid = length * _u(rng, -0.12, 0.0)
    elif style == "hatchback":
        rear_window = math.radians(_u(rng, 55.0, 80.0))
        roof = length * _u(rng, 0.25, 0.38)
        roof_mid = 0.0  # placed below, against the rear end
    else:
        rear_window = math.radians(88.0)
        roof = length * _u(rng, 0.12, 0.2)
        roof_mid = length * _u(rng, 0.0, 0.1)
    run_f = cabin_h / math.tan(windshield)
    run_r = cabin_h / math.tan(rear_window)
    if style == "hatchback":
        roof_mid = y0 + tail_run + _u(rng, 0.0, 0.04) * length + run_r + 0.5 * roof
    # keep the windshield's foot behind the start of the hood slope
    roof_mid = min(roof_mid, y1 - nose_run - 0.05 - run_f - 0.5 * roof)
    y_ft, y_rt = roof_mid + 0.5 * roof, roof_mid - 0.5 * roof
    y_fb, y_rb = y_ft + run_f, y_rt - run_r
    z0, z_roof = z_top - overlap, z_top + cabin_h
    cabin = [(y_rb, z0), (y_fb, z0), (y_fb, z_top), (y_ft, z_roof), (y_rt, z_roof), (y_rb, z_top)]
    parts.add("body", _side_prism(cabin, cabin_hw, cabin_round))

    params: dict[str, Any] = {
        "length": length,
        "width": width,
        "ground_clearance": clearance,
        "body_height": body_h,
        "body_rounding": body_round,
        "hood_slope_length": nose_run,
        "front_face_height": nose_h,
        "roof_length": roof,
        "cabin_height": cabin_h,
        "cabin_half_width": cabin_hw,
        "cabin_rounding": cabin_round,
        "cabin_position": roof_mid,
        "windshield_angle_deg": math.degrees(windshield),
        "rear_window_angle_deg": math.degrees(rear_window),
        "wheel_radius": wheel_r,
        "wheel_width": wheel_w,
        "front_overhang": front_oh,
        "rear_overhang": rear_oh,
        "cabin_style": style,
        "wheel_count": wheel_count,
    }

    if style == "pickup":
        wall_t = _u(rng, 0.04, 0.06)
        bed_h = _u(rng, 0.08, 0.15)
        params.update(bed_wall_thickness=wall_t, bed_wall_height=bed_h)
        b0, b1 = y0 + tail_run, y_rb - 0.02
        zc, hz = z_top + 0.5 * (bed_h - overlap), 0.5 * (bed_h + overlap)
        r = 0.3 * 0.5 * wall_t
        parts.add_mirrored(
            "body", Box([0.5 * width - 0.5 * wall_t, 0.5 * (b0 + b1), zc], [0.5 * wall_t, 0.5 * (b1 - b0), hz], r)
        )
        parts.add("body", Box([0.0, b0 + 0.5 * wall_t, zc], [0.5 * width, 0.5 * wall_t, hz], r))
    if spoiler:
        chord = _u(rng, 0.08, 0.14)
        lift = _u(rng, 0.06, 0.12)
        thick = _u(rng, 0.04, 0.05)
        if y_rb - (y0 + tail_run) < chord + 0.08:
            spoiler = False
        else:
            params.update(spoiler_chord=chord, spoiler_height=lift)
            y_s = y0 + tail_run + 0.5 * chord + 0.02
            parts.add(
                "body",
                Box(
                    [0.0, y_s, z_top + lift], [0.5 * width * _u(rng, 0.75, 0.9), 0.5 * chord, 0.5 * thick], 0.2 * thick
                ),
            )
            parts.add_mirrored(
                "body",
                Box([0.28 * width, y_s, z_top + 0.5 * (lift - overlap)], [0.025, 0.03, 0.5 * (lift + overlap)], 0.01),
            )
    params["spoiler"] = spoiler

    axles = [y1 - front_oh, y0 + rear_oh]
    if wheel_count == 6:
        axles.append(axles[1] + 2.0 * wheel_r + _u(rng, 0.03, 0.08))
    x_in, x_out = 0.5 * width - 0.65 * wheel_w, 0.5 * width + 0.35 * wheel_w
    for y in axles:
        parts.add_mirrored("wheel", Cylinder([x_in, y, wheel_r], [x_out, y, wheel_r], wheel_r))
    return parts.parts, params
