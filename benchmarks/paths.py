"""Synthetic 5-axis toolpaths of any length for scaling benchmarks (deterministic)."""
from __future__ import annotations

from pathlib import Path

import numpy as np


def sinuous_5axis(n_points: int, spacing_mm: float = 0.5) -> tuple[np.ndarray, np.ndarray]:
    """A blade-like sweep: sinuous in y and z, tool tilt 8-32 deg, azimuth swinging 0-240 deg."""
    t = np.arange(n_points) * spacing_mm
    P = np.c_[t, 6.0 * np.sin(2 * np.pi * t / 50.0), 4.0 * np.sin(2 * np.pi * t / 80.0)]
    tilt = np.radians(20.0 + 12.0 * np.sin(2 * np.pi * t / 60.0))
    az = np.radians(120.0 + 120.0 * np.sin(2 * np.pi * t / 200.0))
    O = np.c_[np.sin(tilt) * np.cos(az), np.sin(tilt) * np.sin(az), np.cos(tilt)]
    return P, O


def wound_5axis(n_points: int, spacing_mm: float = 0.5) -> tuple[np.ndarray, np.ndarray]:
    """A long finishing pass that stays on the part, as real long programs do: round a
    60 mm hub, rising 0.4 mm a turn, with a sinuous flank and the tool tilt swinging 10-30 deg
    in a frame that turns with the pass (so C turns with it and A works too)."""
    t = np.arange(n_points) * spacing_mm
    R = 60.0
    phi = t / R
    r = R + 3.0 * np.sin(2 * np.pi * t / 37.0)
    P = np.c_[r * np.cos(phi), r * np.sin(phi), 0.4 * phi / (2 * np.pi) + 2.0 * np.sin(2 * np.pi * t / 53.0)]
    tilt = np.radians(20.0 + 10.0 * np.sin(2 * np.pi * t / 41.0))
    az = phi + np.radians(30.0 * np.sin(2 * np.pi * t / 97.0))
    O = np.c_[np.sin(tilt) * np.cos(az), np.sin(tilt) * np.sin(az), np.cos(tilt)]
    return P, O


def write_csv(path: Path, P: np.ndarray, O: np.ndarray, feed_mm_min: float = 3000.0) -> Path:
    rows = ["x,y,z,i,j,k,feed_mm_min"] + [
        f"{p[0]:.6f},{p[1]:.6f},{p[2]:.6f},{o[0]:.9f},{o[1]:.9f},{o[2]:.9f},{feed_mm_min:g}"
        for p, o in zip(P, O)]
    path.write_text("\n".join(rows) + "\n")
    return path


def write_ngc_passes(path: Path, passes: list, machine_file: Path, feed_mm_min: float = 3000.0,
                     clearance_mm: float = 5.0) -> Path:
    """A G-code program in machine axes (X Y Z A C, as a post writes for the table machine)
    of several passes, each reached by rapids from a clearance height: segments that
    `run --jobs` can schedule in parallel."""
    from feedopt.machine import load_machine

    kin = load_machine(machine_file).kinematics
    g = ["%", "(feedopt benchmark: passes joined by rapids)", "G21 G90 G94 G17"]
    c_prev = None
    for P, O in passes:
        q = kin.inverse(P, O, c_start=c_prev).q
        c_prev = float(q[-1, -1])
        names = kin.axis_names
        word = lambda row: " ".join(f"{n}{np.degrees(v) if n in kin.rotary_names else v:.6f}"  # noqa: E731
                                    for n, v in zip(names, row))
        above = q[0].copy()
        above[2] += clearance_mm
        g += [f"G0 {word(above)}", f"G0 {word(q[0])}", f"G1 F{feed_mm_min:g}"]
        g += [word(row) for row in q[1:]]
        top = q[-1].copy()
        top[2] += clearance_mm
        g.append(f"G0 {word(top)}")
    g += ["M30", "%"]
    path.write_text("\n".join(g) + "\n")
    return path
