"""Circular and helical arcs of G-code (G2/G3) as CL points: centres from R words, spirals
within LinuxCNC's radius tolerances, linearised within a chord tolerance.
"""
from __future__ import annotations

import math

import numpy as np

from ..errors import InputError

MM_PER_INCH = 25.4
#: an R-format arc's radius may fall short of half its chord by the larger of these
ARC_RADIUS_ABS_TOL_MM = 0.002
ARC_RADIUS_REL_TOL = 1e-3
#: LinuxCNC's CENTER_ARC_RADIUS_TOLERANCE_MM / _INCH (rs274ngc_interp.hh), in program units:
#: an I J K arc's end radius may differ from its start radius by this much (endpoints and
#: centre rounded to 0.01 mm / 0.001 in), or by up to SPIRAL_RELATIVE_TOLERANCE of the radius
#: as long as that is at most 100 times this; the arc then runs as a spiral
CENTER_ARC_RADIUS_TOLERANCE_MM = 2 * 0.01 * math.sqrt(2)
CENTER_ARC_RADIUS_TOLERANCE_INCH = 2 * 0.001 * math.sqrt(2)
SPIRAL_RELATIVE_TOLERANCE = 0.001
#: bound on the points one arc may expand to, so a hostile file cannot exhaust memory
MAX_ARC_POINTS = 1_000_000
#: even with a coarse tolerance an arc gets at least one point per quarter turn
MAX_ARC_STEP_RAD = math.pi / 2
_PLANES = {170: (0, 1, 2), 180: (2, 0, 1), 190: (1, 2, 0)}


def arc_centre_from_radius(s: np.ndarray, e: np.ndarray, radius: float, cw: bool,
                           path: str, line: int) -> np.ndarray:
    """Centre of the R-format arc from ``s`` to ``e`` (in-plane (u, v) coordinates).

    A positive radius selects the arc of at most 180 deg, a negative one the longer arc.
    """
    chord = e - s
    d = float(np.hypot(*chord))
    r = abs(radius)
    if d == 0.0:
        raise InputError(path, line, "R-format arc with end point = start point: a full circle "
                         "needs I J K")
    if r == 0.0:
        raise InputError(path, line, "arc radius R is zero")
    half = d / 2.0
    if half > r:
        if half - r > max(ARC_RADIUS_ABS_TOL_MM, ARC_RADIUS_REL_TOL * r):
            raise InputError(path, line, f"arc radius R{radius:g} is too small for the chord of "
                             f"{d:.6g} mm between start and end point")
        h = 0.0
    else:
        h = math.sqrt(r * r - half * half)
    # For a clockwise arc of at most 180 deg the centre lies right of the chord direction.
    right = np.array([chord[1], -chord[0]]) / d
    side = 1.0 if cw else -1.0
    if radius < 0:
        side = -side
    return (s + e) / 2.0 + side * h * right


def spiral_radius_ok(r0: float, r1: float, abs_tol: float) -> bool:
    """LinuxCNC's test (``arc_data_ijk``) for an I J K arc whose radii differ.

    ``r0``, ``r1`` and ``abs_tol`` in the same unit (the program's, as LinuxCNC compares them).
    Accepted when the difference is within ``abs_tol``, or within
    :data:`SPIRAL_RELATIVE_TOLERANCE` of the larger radius and within ``100 * abs_tol``.
    """
    abs_err = abs(r1 - r0)
    rel_err = abs_err / max(r0, r1)
    return not (abs_err > 100.0 * abs_tol or (rel_err > SPIRAL_RELATIVE_TOLERANCE
                                                and abs_err > abs_tol))


def linearise_arc(start: np.ndarray, end: np.ndarray, centre: np.ndarray, plane: int, cw: bool,
                  turns: int, chord_tol_mm: float, path: str, line: int,
                  inch: bool = False) -> tuple[np.ndarray, float]:
    """Points along a circular (or helical) arc, start excluded, end included exactly.

    When the end radius differs from the start radius (within LinuxCNC's tolerance, see
    :func:`spiral_radius_ok`), the arc is a spiral: the radius varies linearly with the angle.

    Parameters
    ----------
    start, end : (3,) X Y Z [mm].
    centre : (2,) centre in the plane's (u, v) coordinates [mm].
    plane : 170, 180 or 190 (G17, G18, G19).
    cw : True for G2.
    turns : LinuxCNC ``P``: number of turns (1 = the shortest arc in the direction).
    chord_tol_mm : largest distance between the arc and its chords.
    inch : the program is in inches (the radius tolerance is LinuxCNC's inch one).

    Returns
    -------
    points : (k, 3) array
    length : arc length [mm] (helix length when the normal axis moves).
    """
    u, v, w = _PLANES[plane]
    s_rel = start[[u, v]] - centre
    e_rel = end[[u, v]] - centre
    r0, r1 = float(np.hypot(*s_rel)), float(np.hypot(*e_rel))
    if r0 == 0.0 or r1 == 0.0:
        raise InputError(path, line, "arc radius is zero: start or end point is the centre")
    if not (math.isfinite(r0) and math.isfinite(r1)):
        # e.g. R99...9: the centre overflows, and the chord step below would be zero
        raise InputError(path, line, "arc radius is too large: it overflows")
    unit, scale = ("in", MM_PER_INCH) if inch else ("mm", 1.0)
    tol = CENTER_ARC_RADIUS_TOLERANCE_INCH if inch else CENTER_ARC_RADIUS_TOLERANCE_MM
    if not spiral_radius_ok(r0 / scale, r1 / scale, tol):
        raise InputError(path, line, f"inconsistent arc: radius {r0 / scale:.6g} {unit} at the "
                         f"start but {r1 / scale:.6g} {unit} at the end (LinuxCNC accepts a "
                         f"difference of {tol:.4g} {unit}, or {SPIRAL_RELATIVE_TOLERANCE:.1%} of "
                         f"the radius up to {100 * tol:.4g} {unit})")
    a0 = math.atan2(s_rel[1], s_rel[0])
    a1 = math.atan2(e_rel[1], e_rel[0])
    full = float(np.hypot(*(end[[u, v]] - start[[u, v]]))) <= 1e-9 * max(1.0, r0)
    if full:
        sweep = 2 * math.pi
    else:
        sweep = (a0 - a1) % (2 * math.pi) if cw else (a1 - a0) % (2 * math.pi)
        if sweep == 0.0:
            # a spiral whose end lies on the start's ray: one full turn, as for a circle
            sweep = 2 * math.pi
    sweep += 2 * math.pi * (turns - 1)
    if cw:
        sweep = -sweep
    # A spiral r = r0 + k * angle bends like a circle of radius (r^2 + 2k^2) / sqrt(r^2 + k^2)
    # (its curvature times r^2 + k^2, the squared speed); k = 0 gives r for a circle.
    r_max = max(r0, r1)
    q = abs(r1 - r0) / abs(sweep) / r_max
    r_max = r_max * (1.0 + 2.0 * q * q) / math.sqrt(1.0 + q * q) if q < 1e100 else math.inf
    step = 4.0 * math.asin(min(1.0, math.sqrt(chord_tol_mm / (2.0 * r_max))))
    step = min(step, MAX_ARC_STEP_RAD)
    # a huge radius or turn count P makes the step 0 or the count inf
    segments = abs(sweep) / step if step > 0 else math.inf
    if not segments <= MAX_ARC_POINTS:
        shown = math.ceil(segments) if math.isfinite(segments) else "infinitely many"
        raise InputError(path, line, f"arc would need {shown} segments at chord tolerance "
                         f"{chord_tol_mm:g} mm (more than {MAX_ARC_POINTS})")
    k = max(1, math.ceil(segments))
    t = np.arange(1, k + 1) / k
    ang = a0 + sweep * t
    rad = r0 + (r1 - r0) * t
    pts = np.empty((k, 3))
    pts[:, u] = centre[0] + rad * np.cos(ang)
    pts[:, v] = centre[1] + rad * np.sin(ang)
    pts[:, w] = start[w] + (end[w] - start[w]) * t
    pts[-1] = end
    length = math.hypot(0.5 * (r0 + r1) * sweep, end[w] - start[w])
    return pts, length
