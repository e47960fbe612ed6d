"""Procedural airplanes: labels {body, wing, tail, engine}.

Raw frame: the airplane flies toward +y, the wings span x (mirror plane x = 0), z is up.

Continuous parameters: fuselage length and radius, nose length, tail-cone length/upsweep/taper,
wing span, root chord, taper, sweep, dihedral, thickness, longitudinal position and height on the fuselage,
tail size, sweep and taper, stabiliser dihedral, engine radius/length/span position.
Discrete choices: engine count (0, 2, 4), engine placement (under the wings or on the rear fuselage,
the latter with two engines only), tail type (conventional or T-tail; rear-mounted engines imply a
T-tail, as on real business jets).

Rare airplanes (``build_airplane(rng, "one_off")``, drawn for `data.rare_share` of a collection): each takes
three of its wing and fuselage parameters from beyond the common ranges, below or above (a tiny or a glider's
span, a forward or a delta's sweep, a huge or a slender chord, ...), so no two of them are alike: the tail of
unique shapes a real collection has (the paper's star destroyers).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np

from datamodules.procedural.base import Part, PartList
from geometry.primitives import Box, Capsule, Cylinder, Prism, RoundCone, rotation_y

LABEL_NAMES = ["body", "wing", "tail", "engine"]
GROUND_Z = -0.5
#: The paper's parts of the class (BAE-Net's table): the engines merge into the wing (or the body).
SEGMENTATION_PARTS: tuple[str, ...] = ("body", "wing", "tail")


#: ``build_airplane``'s designs besides the common one.
RARE_DESIGNS: tuple[str, ...] = ("one_off",)

# Ranges of the parameters a one-off may take to an extreme: (lo, hi); lengths in raw units, fractions of the
# fuselage length, angles in degrees. Every design draws the same sequence of numbers from them, so the common
# airplanes stay as they were whatever the rare ones do.
_COMMON_RANGES: dict[str, tuple[float, float]] = {
    "length": (1.7, 2.3),
    "span": (1.4, 2.4),
    "radius": (0.042, 0.065),
    "wing_chord": (0.12, 0.22),
    "wing_taper": (0.25, 0.8),
    "wing_sweep": (0.0, 38.0),
    "wing_pos": (0.38, 0.55),
    "wing_dihedral": (-3.0, 7.0),
}
#: Below and above each common range: a one-off draws ``_ONE_OFF_EXTREMES`` of these, each from one side.
_EXTREME_RANGES: dict[str, tuple[tuple[float, float], tuple[float, float]]] = {
    "length": ((1.3, 1.55), (2.45, 2.8)),
    "span": ((0.9, 1.25), (2.6, 3.5)),
    "radius": ((0.03, 0.037), (0.072, 0.09)),
    "wing_chord": ((0.06, 0.1), (0.26, 0.5)),
    "wing_taper": ((0.03, 0.18), (0.9, 1.0)),
    "wing_sweep": ((-30.0, -10.0), (45.0, 58.0)),
    "wing_pos": ((0.28, 0.34), (0.58, 0.64)),
    "wing_dihedral": ((-10.0, -5.0), (10.0, 16.0)),
}
_ONE_OFF_EXTREMES = 3
#: The common airplanes' thinnest fuselage radius over the largest side (0.042 * 1.7 / 2.4).
_MIN_FUSELAGE_RADIUS = 0.0297


def _u(rng: np.random.Generator, lo: float, hi: float) -> float:
    return float(rng.uniform(lo, hi))


def swept_planform(half_span: float, root_chord: float, taper: float, sweep: float) -> np.ndarray:
    """Trapezoid ``(4, 2)`` in (span, chord) coordinates: root chord centred on the origin, tip at
    ``half_span``, leading edge swept back by ``sweep`` radians, tip chord ``taper * root_chord``."""
    le_tip = 0.5 * root_chord - half_span * math.tan(sweep)
    return np.array(
        [
            [0.0, 0.5 * root_chord],
            [0.0, -0.5 * root_chord],
            [half_span, le_tip - taper * root_chord],
            [half_span, le_tip],
        ]
    )


def add_lifting_pair(
    parts: PartList,
    label: str,
    root: np.ndarray,
    half_span: float,
    root_chord: float,
    taper: float,
    sweep: float,
    dihedral: float,
    thickness: float,
) -> Callable[[float], tuple[np.ndarray, float]]:
    """Add a mirrored pair of tapered, swept, dihedral plates whose root chords meet on x = 0.

    Returns ``station(f) -> (mid-chord point (3,), chord)`` at the span fraction ``f`` of the right plate.
    """
    rot = rotation_y(-dihedral)  # local x = span (tip raised by the dihedral), y = chord, z = thickness
    radius = 0.4 * thickness
    poly = swept_planform(half_span, root_chord, taper, sweep)
    parts.add_mirrored(label, Prism(poly, 0.5 * thickness - radius, root, rot, radius))

    def station(f: float) -> tuple[np.ndarray, float]:
        chord = root_chord * (1.0 + (taper - 1.0) * f)
        le = 0.5 * root_chord - f * half_span * math.tan(sweep)
        return root + rot @ np.array([f * half_span, le - 0.5 * chord, 0.0]), chord

    return station


def _one_off_fits(params: dict[str, Any]) -> bool:
    """Whether the wing tips stay behind the nose and at most 10% of the length behind the tail, and the fuselage
    stays as thick, relative to the airplane's largest side, as the common ones' thinnest (marching cubes and the
    samples resolve it)."""
    length, half_span = params["fuselage_length"], 0.5 * params["wing_span"]
    chord, sweep = params["wing_root_chord"], math.radians(params["wing_sweep_deg"])
    tip_leading = 0.5 * length - params["wing_position"] * length + 0.5 * chord - half_span * math.tan(sweep)
    tip_trailing = tip_leading - params["wing_taper"] * chord
    thickness = params["fuselage_radius"] / max(length, 2.0 * half_span)
    return tip_leading < 0.5 * length - 0.05 and tip_trailing > -0.6 * length and thickness >= _MIN_FUSELAGE_RADIUS


def build_airplane(rng: np.random.Generator, design: str = "common") -> tuple[list[Part], dict[str, Any]]:
    """Sample one airplane of ``design`` ("common" or one of ``RARE_DESIGNS``) -> (raw parts, params)."""
    if design == "common":
        return _build_airplane(rng, _COMMON_RANGES, design)
    if design not in RARE_DESIGNS:
        raise ValueError(f"unknown airplane design {design!r}; choose 'common' or one of {list(RARE_DESIGNS)}")
    names = list(_EXTREME_RANGES)
    for _ in range(100):  # redraw the combinations that would make an implausible or unresolvable airplane
        picked = [names[i] for i in rng.choice(len(names), _ONE_OFF_EXTREMES, replace=False)]
        sides = rng.integers(2, size=len(picked))
        ranges = {**_COMMON_RANGES, **{n: _EXTREME_RANGES[n][int(side)] for n, side in zip(picked, sides)}}
        parts, params = _build_airplane(rng, ranges, design)
        if _one_off_fits(params):
            params["extremes"] = [f"{n} {'high' if side else 'low'}" for n, side in zip(picked, sides)]
            return parts, params
    raise RuntimeError("no fitting one-off airplane in 100 draws")  # pragma: no cover


def _build_airplane(
    rng: np.random.Generator, ranges: dict[str, tuple[float, float]], design: str
) -> tuple[list[Part], dict[str, Any]]:
    parts = PartList(LABEL_NAMES)
    engine_count = int(rng.choice([0, 2, 4], p=[0.2, 0.5, 0.3]))
    placement = "none"
    if engine_count == 2:
        placement = str(rng.choice(["under_wing", "rear_fuselage"], p=[0.65, 0.35]))
    elif engine_count == 4:
        placement = "under_wing"
    tail_type = "t_tail" if placement == "rear_fuselage" else str(rng.choice(["conventional", "t_tail"], p=[0.7, 0.3]))

    length = _u(rng, *ranges["length"])
    span = _u(rng, *ranges["span"])
    extent = max(length, span)  # ~ the largest bbox side: thicknesses below are in normalised units * extent / 2
    r_f = length * _u(rng, *ranges["radius"])
    nose_len = r_f * _u(rng, 1.2, 3.0)
    tail_frac = _u(rng, 0.2, 0.3)
    tail_rise = _u(rng, 0.2, 0.8)
    tail_taper = _u(rng, 0.3, 0.45)
    wing_chord = length * _u(rng, *ranges["wing_chord"])  # root chord
    wing_taper = _u(rng, *ranges["wing_taper"])
    wing_sweep = math.radians(_u(rng, *ranges["wing_sweep"]))
    wing_dihedral = math.radians(_u(rng, *ranges["wing_dihedral"]))
    wing_pos = _u(rng, *ranges["wing_pos"])  # root mid-chord, as a fraction of the length behind the nose
    wing_height = _u(rng, -0.6, 0.6)  # fraction of the fuselage radius (low- to high-wing)
    wing_t = 0.5 * extent * _u(rng, 0.045, 0.06)
    tail_size = _u(rng, 0.75, 1.2)
    tail_sweep = math.radians(_u(rng, 20.0, 50.0))
    tail_taper_ratio = _u(rng, 0.4, 0.8)
    stab_dihedral = math.radians(_u(rng, 0.0, 7.0))
    tail_t = max(0.9 * wing_t, 0.5 * extent * 0.042)

    # fuselage: nose cone, cylindrical cabin, upswept tapering tail cone
    y_nose = 0.5 * length
    y_tail = -0.5 * length
    y_cabin_front = y_nose - nose_len
    y_cabin_back = y_tail + tail_frac * length
    r_nose = 0.3 * r_f
    r_t = tail_taper * r_f
    tail_end = np.array([0.0, y_tail + r_t, tail_rise * r_f])
    cabin_back = np.array([0.0, y_cabin_back, 0.0])
    parts.add("body", RoundCone([0.0, y_cabin_front, 0.0], [0.0, y_nose - r_nose, -0.25 * r_f], r_f, r_nose))
    parts.add("body", Capsule(cabin_back, [0.0, y_cabin_front, 0.0], r_f))
    parts.add("body", RoundCone(cabin_back, tail_end, r_f, r_t))

    # main wing, root chord on the fuselage's mid plane
    root = np.array([0.0, y_nose - wing_pos * length, wing_height * r_f])
    half_span = 0.5 * span
    wing_station = add_lifting_pair(
        parts, "wing", root, half_span, wing_chord, wing_taper, wing_sweep, wing_dihedral, wing_t
    )

    def tail_axis(u: float) -> tuple[np.ndarray, float]:
        return cabin_back + u * (tail_end - cabin_back), r_f + u * (r_t - r_f)

    # vertical fin (polygon in the y-z plane, extruded along x), rooted inside the tail cone
    fin_h = tail_size * length * _u(rng, 0.12, 0.17)
    fin_chord = tail_size * length * _u(rng, 0.12, 0.17)
    fin_base, fin_r = tail_axis(_u(rng, 0.5, 0.7))
    fin_root = fin_base + np.array([0.0, 0.0, 0.4 * fin_r])
    sink = 0.6 * fin_r  # how far the fin reaches down into the tail cone
    tip_chord = tail_taper_ratio * fin_chord
    tip_le = 0.5 * fin_chord - (fin_h + sink) * math.tan(tail_sweep)
    fin_poly = np.array(
        [[0.5 * fin_chord, -sink], [-0.5 * fin_chord, -sink], [tip_le - tip_chord, fin_h], [tip_le, fin_h]]
    )
    fin_rot = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])  # local x,y,z -> world y,z,x
    parts.add("tail", Prism(fin_poly, 0.1 * tail_t, fin_root, fin_rot, 0.4 * tail_t))
    fin_tip = fin_root + np.array([0.0, tip_le - 0.5 * tip_chord, fin_h])

    # horizontal stabilisers: on the tail cone, or on top of the fin (T-tail)
    stab_half = min(tail_size * length * _u(rng, 0.1, 0.15), 0.38 * half_span)
    if tail_type == "t_tail":
        stab_chord = max(tip_chord * _u(rng, 1.0, 1.3), 0.6 * fin_chord)
        stab_root = fin_tip - np.array([0.0, 0.0, 0.3 * tail_t])
    else:
        stab_chord = fin_chord * _u(rng, 0.75, 1.0)
        stab_root, stab_r = tail_axis(_u(rng, 0.55, 0.75))
        stab_root = stab_root + np.array([0.0, 0.0, 0.1 * stab_r])
    stab_sweep = tail_sweep * _u(rng, 0.6, 1.0)
    add_lifting_pair(
        parts, "tail", stab_root, stab_half, stab_chord, tail_taper_ratio, stab_sweep, stab_dihedral, tail_t
    )

    params: dict[str, Any] = {
        "fuselage_length": length,
        "fuselage_radius": r_f,
        "nose_length": nose_len,
        "tail_cone_fraction": tail_frac,
        "tail_upsweep": tail_rise,
        "tail_cone_taper": tail_taper,
        "wing_span": span,
        "wing_root_chord": wing_chord,
        "wing_taper": wing_taper,
        "wing_sweep_deg": math.degrees(wing_sweep),
        "wing_dihedral_deg": math.degrees(wing_dihedral),
        "wing_position": wing_pos,
        "wing_height": wing_height,
        "wing_thickness": wing_t,
        "tail_size": tail_size,
        "tail_sweep_deg": math.degrees(tail_sweep),
        "tail_taper": tail_taper_ratio,
        "stabilizer_dihedral_deg": math.degrees(stab_dihedral),
        "engine_count": engine_count,
        "engine_placement": placement,
        "tail_type": tail_type,
        "design": design,
    }

    # engines: nacelle + pylon, the pylon reaching into both the nacelle and the wing / fuselage
    if engine_count:
        r_e = r_f * _u(rng, 0.5, 0.75)
        l_e = r_e * _u(rng, 3.0, 5.0)
        pylon_t = max(0.5 * r_e, 0.5 * extent * 0.04)
        params.update(engine_radius=r_e, engine_length=l_e)
        if placement == "under_wing":
            gap = r_e * _u(rng, 0.3, 0.8)
            # keep the inner nacelle clear of the fuselage
            f_min = min(max((r_f + 1.3 * r_e + 0.02) / (half_span * math.cos(wing_dihedral)), 0.2), 0.45)
            fractions = [_u(rng, f_min, f_min + 0.12)]
            if engine_count == 4:
                fractions.append(min(fractions[0] + _u(rng, 0.22, 0.3), 0.8))
            params["engine_span_positions"] = fractions
            for f in fractions:
                p, chord = wing_station(f)
                nacelle = p + np.array([0.0, 0.3 * chord + 0.1 * l_e, -(0.5 * wing_t + gap + r_e)])
                parts.add_mirrored(
                    "engine", Cylinder(nacelle + [0.0, -0.5 * l_e, 0.0], nacelle + [0.0, 0.5 * l_e, 0.0], r_e)
                )
                top, bottom = float(p[2]), float(nacelle[2])
                pylon_y = p[1] + 0.5 * (nacelle[1] - p[1])
                parts.add_mirrored(
                    "engine",
                    Box(
                        [p[0], pylon_y, 0.5 * (top + bottom)],
                        [0.5 * pylon_t, 0.3 * min(l_e, chord), 0.5 * (top - bottom)],
                        0.4 * pylon_t,
                    ),
                )
        else:
            gap = r_e * _u(rng, 0.3, 0.7)
            u = _u(rng, 0.05, 0.35)
            axis, r_here = tail_axis(u)
            y_e = float(axis[1])
            nacelle = np.array([r_here + gap + r_e, y_e, float(axis[2]) + 0.35 * r_here])
            params["engine_span_positions"] = [u]
            parts.add_mirrored(
                "engine", Cylinder(nacelle + [0.0, -0.5 * l_e, 0.0], nacelle + [0.0, 0.5 * l_e, 0.0], r_e)
            )
            half_x = 0.5 * float(nacelle[0])
            parts.add_mirrored(
                "engine", Box([half_x, y_e, nacelle[2]], [half_x, 0.3 * l_e, 0.5 * pylon_t], 0.4 * pylon_t)
            )
    return parts.parts, params
