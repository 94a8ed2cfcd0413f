"""Regenerate the bundled sample toolpaths (deterministic; run from the repository root).

planar_corners.*: an open rounded-rectangle path with corner radii 2, 4, 6 and 10 mm (for
configs/thesis-2axis.yaml). ac5_blade.*: a 5-axis sweep with a tilting, turning tool axis
for configs/thesis-5axis-ac.yaml (G-code in machine axes through that machine's kinematics).
ac5_hemisphere_head.*: a spiral over a 20 mm hemisphere, tool axis along the surface normal
from vertical at the top to horizontal at the equator, for configs/demo-5axis-ac-head.yaml
(G-code with C and A words of that head-head machine). bc5_cone_head_table.csv: a tilted-wall
circle for configs/demo-5axis-bc-head-table.yaml. ab5_blade.csv: the blade sweep turned to
suit configs/demo-5axis-ab-table.yaml.
"""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent / "src"))

from feedopt.kinematics import Kinematics, preset_chain  # noqa: E402

W, H = 40.0, 25.0
RADII = (2.0, 4.0, 6.0, 10.0)   # bottom-right, top-right, top-left, bottom-left


def planar_geometry():
    """Pieces of the rounded rectangle, counter-clockwise from the bottom edge's middle."""
    r0, r1, r2, r3 = RADII
    pieces = [
        ("line", (0.0, 0.0), (W / 2 - r0, 0.0)),
        ("arc", (W / 2 - r0, 0.0), (W / 2, r0), (W / 2 - r0, r0), r0),
        ("line", (W / 2, r0), (W / 2, H - r1)),
        ("arc", (W / 2, H - r1), (W / 2 - r1, H), (W / 2 - r1, H - r1), r1),
        ("line", (W / 2 - r1, H), (-W / 2 + r2, H)),
        ("arc", (-W / 2 + r2, H), (-W / 2, H - r2), (-W / 2 + r2, H - r2), r2),
        ("line", (-W / 2, H - r2), (-W / 2, r3)),
        ("arc", (-W / 2, r3), (-W / 2 + r3, 0.0), (-W / 2 + r3, r3), r3),
        ("line", (-W / 2 + r3, 0.0), (-5.0, 0.0)),
    ]
    return pieces


def planar_points(line_step=0.5, chord_tol=0.001):
    pts = [np.array([[0.0, 0.0]])]
    for p in planar_geometry():
        if p[0] == "line":
            a, b = np.array(p[1]), np.array(p[2])
            n = max(1, int(np.ceil(np.linalg.norm(b - a) / line_step)))
            t = np.arange(1, n + 1) / n
            pts.append(a + t[:, None] * (b - a))
        else:
            a, b, c, r = np.array(p[1]), np.array(p[2]), np.array(p[3]), p[4]
            th0 = np.arctan2(*(a - c)[::-1])
            th1 = np.arctan2(*(b - c)[::-1])
            th1 = th1 if th1 > th0 else th1 + 2 * np.pi
            dth = 2 * np.arccos(1 - chord_tol / r)
            n = max(2, int(np.ceil((th1 - th0) / dth)))
            th = th0 + (th1 - th0) * np.arange(1, n + 1) / n
            pts.append(c + r * np.c_[np.cos(th), np.sin(th)])
    return np.vstack(pts)


def write_planar():
    P = planar_points()
    lines = ["x,y,z,feed_mm_min"] + [f"{x:.6f},{y:.6f},0.000000,3000" for x, y in P]
    (HERE / "planar_corners.csv").write_text("\n".join(lines) + "\n")
    g = ["%", "(planar_corners: rounded rectangle, corner radii 2 4 6 10 mm)",
         "(for configs/thesis-2axis.yaml; made by samples/make_samples.py)",
         "G17 G21 G90 G94", "G0 X0.000 Y0.000 Z0.000", "G1 F3000"]
    for p in planar_geometry():
        if p[0] == "line":
            g.append(f"G1 X{p[2][0]:.4f} Y{p[2][1]:.4f}")
        else:
            a, b, c = p[1], p[2], p[3]
            g.append(f"G3 X{b[0]:.4f} Y{b[1]:.4f} I{c[0] - a[0]:.4f} J{c[1] - a[1]:.4f}")
    g += ["M30", "%"]
    (HERE / "planar_corners.ngc").write_text("\n".join(g) + "\n")


def blade_poses(n=61):
    t = np.linspace(0.0, 1.0, n)
    P = np.c_[50.0 * t - 25.0, 6.0 * np.sin(2 * np.pi * t), 4.0 * np.sin(np.pi * t)]
    tilt = np.radians(20.0 + 12.0 * np.sin(2 * np.pi * t))
    az = np.radians(30.0 + 120.0 * t)
    O = np.c_[np.sin(tilt) * np.cos(az), np.sin(tilt) * np.sin(az), np.cos(tilt)]
    return P, O


def write_blade():
    P, O = blade_poses()
    write_csv("ac5_blade.csv", P, O)
    q = Kinematics("ac-table", (0.0, 0.0)).inverse(P, O).q
    write_ngc("ac5_blade.ngc", q, ["(ac5_blade: 5-axis sweep, tool tilt 8-32 deg, for configs/thesis-5axis-ac.yaml)",
                                   "(machine axes X Y Z A C of the A-C table; made by samples/make_samples.py)"])
    apt = ["PARTNO/AC5 BLADE SAMPLE", "$$ made by samples/make_samples.py", "UNITS/MM", "MULTAX",
           "LOADTL/1", "SPINDL/12000,RPM,CLW", "RAPID",
           f"GOTO/{P[0, 0]:.6f},{P[0, 1]:.6f},{P[0, 2]:.6f},$",
           f"{O[0, 0]:.9f},{O[0, 1]:.9f},{O[0, 2]:.9f}", "FEDRAT/MMPM,3000.0000"]
    apt += [f"GOTO/{p[0]:.6f},{p[1]:.6f},{p[2]:.6f},{o[0]:.9f},{o[1]:.9f},{o[2]:.9f}"
            for p, o in zip(P[1:], O[1:])]
    apt += ["SPINDL/OFF", "END", "FINI"]
    (HERE / "ac5_blade.apt").write_text("\n".join(apt) + "\n")


def hemisphere_poses(n=241, radius=20.0, turns=2.0):
    """Spiral on a hemisphere from its top to its equator; tool axis = outward surface normal."""
    t = np.linspace(0.0, 1.0, n)
    phi = 0.5 * np.pi * t                    # tool axis angle from vertical: 0 -> 90 deg
    psi = 2.0 * np.pi * turns * t
    O = np.c_[np.sin(phi) * np.cos(psi), np.sin(phi) * np.sin(psi), np.cos(phi)]
    return radius * O, O


def write_csv(name, P, O, feed=3000):
    rows = ["x,y,z,i,j,k,feed_mm_min"] + [
        f"{p[0]:.6f},{p[1]:.6f},{p[2]:.6f},{o[0]:.9f},{o[1]:.9f},{o[2]:.9f},{feed}" for p, o in zip(P, O)]
    (HERE / name).write_text("\n".join(rows) + "\n")


def write_ngc(name, q, comments):
    """A G-code program of machine axes X Y Z A C (q in mm and rad), from 10 mm above the first
    point, at F3000."""
    g = ["%", *comments, "G21 G90 G94 G17", "T1 M6", "S12000 M3",
         f"G0 X{q[0, 0]:.6f} Y{q[0, 1]:.6f} Z{q[0, 2] + 10:.6f} A{np.degrees(q[0, 3]):.6f} C{np.degrees(q[0, 4]):.6f}",
         f"G0 Z{q[0, 2]:.6f}", "G1 F3000"]
    for r in q[1:]:
        g.append(f"X{r[0]:.6f} Y{r[1]:.6f} Z{r[2]:.6f} A{np.degrees(r[3]):.6f} C{np.degrees(r[4]):.6f}")
    g += ["M5", "M30", "%"]
    (HERE / name).write_text("\n".join(g) + "\n")


def write_hemisphere():
    P, O = hemisphere_poses()
    write_csv("ac5_hemisphere_head.csv", P, O)
    # machine axes of configs/demo-5axis-ac-head.yaml: pivot 120 mm above the tip
    kin = Kinematics("ac-head", chain=preset_chain("ac-head", tool_length_mm=120.0))
    q = kin.inverse(P, O).q
    write_ngc("ac5_hemisphere_head.ngc", q, [
        "(ac5_hemisphere_head: spiral over a 20 mm hemisphere, tool axis from vertical to horizontal)",
        "(machine axes X Y Z A C of configs/demo-5axis-ac-head.yaml, pivot 120 mm; made by samples/make_samples.py)"])


def write_cone():
    # a circle of radius 25 mm stepping down 4 mm, the tool leaning 25-35 deg outwards
    t = np.linspace(0.0, 1.0, 121)
    psi = 2.0 * np.pi * t
    beta = np.radians(30.0 + 5.0 * np.sin(2 * psi))
    P = np.c_[25.0 * np.cos(psi), 25.0 * np.sin(psi), -4.0 * t]
    O = np.c_[np.sin(beta) * np.cos(psi), np.sin(beta) * np.sin(psi), np.cos(beta)]
    write_csv("bc5_cone_head_table.csv", P, O)


def write_ab_blade():
    P, O = blade_poses()
    write_csv("ab5_blade.csv", P, O)


if __name__ == "__main__":
    write_planar()
    write_blade()
    write_hemisphere()
    write_cone()
    write_ab_blade()
