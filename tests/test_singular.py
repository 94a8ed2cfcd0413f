"""Tool axes through the pole (A = 0, C undefined): branch switching, forced flips, verification.

Checks are made from the written files (.traj.csv, .nc) by finite differences, independently
of the optimizer's own chain-rule figures.
"""
import json
from pathlib import Path

import numpy as np
import pytest

from feedopt.branches import plan_branches
from feedopt.kinematics import Kinematics, axes_jet
from feedopt.machine import load_machine
from feedopt.path import fit_path
from feedopt.pipeline import RunOptions, run

ROOT = Path(__file__).resolve().parents[1]
AC = ROOT / "configs" / "thesis-5axis-ac.yaml"
TOL = 1.01  # the guarantee loop's drive-ratio tolerance (simulate.verify_schedules)


def pole_csv(path: Path, tilt_deg: float = 20.0, n: int = 101, length: float = 40.0, y: float = 10.0):
    """A line whose tool axis tilts in the YZ plane from (0,-sin a,cos a) through (0,0,1) to (0,sin a,cos a)."""
    a = np.radians(tilt_deg) * np.linspace(-1, 1, n)
    x = np.linspace(0, length, n)
    lines = ["x,y,z,i,j,k"] + [f"{xi:.6f},{y:.6f},5.000000,0.0,{np.sin(g):.12f},{np.cos(g):.12f}"
                               for xi, g in zip(x, a)]
    path.write_text("\n".join(lines) + "\n")
    return path


def machine_with_a_travel(tmp_path: Path, travel: str) -> Path:
    text = AC.read_text()
    old = "    limits: {vmax: 3, amax: 35, jmax: 450}                            # rad/s, rad/s^2, rad/s^3\n"
    assert old in text
    p = tmp_path / "ac-travel.yaml"
    p.write_text(text.replace(old, old + f"    travel_deg: {travel}\n"))
    return p


def check_outputs(out: Path, stem: str, machine):
    """Every written NC block and the servo-period trajectory keep each rotary within its limits."""
    s = json.loads((out / f"{stem}.summary.json").read_text())
    v = s["verified"]
    assert v["ok"] is True
    assert v["max_drive_ratio"] <= TOL
    assert v["max_contour_position_mm"] <= machine.contour_position_mm * (1 + 1e-9)
    assert v["max_contour_orientation_rad"] <= machine.contour_orientation_rad * (1 + 1e-9)
    # .traj.csv: servo-period samples, finite differences of every axis
    d = np.genfromtxt(out / f"{stem}.traj.csv", delimiter=",", names=True)
    dt = np.diff(d["t_s"])
    for a in machine.axes:
        q = d[f"{a.name}_{a.unit}"]
        v1 = np.diff(q) / dt
        assert np.abs(v1).max() <= a.limits.vmax * TOL, a.name
        assert np.abs(np.diff(q, 2)).max() / dt.max() ** 2 <= a.limits.amax * TOL * 1.05, a.name
    # .nc: G93 blocks, F = 1/min; C words in degrees. No block turns C faster than its vmax
    # allows, and none by more than a rest-to-rest move within amax could in its duration.
    c_lim = machine.axis("C").limits
    c_prev, worst = None, 0.0
    for ln in (out / f"{stem}.nc").read_text().splitlines():
        if ln.startswith(("(", "%")):
            continue
        words = {w[0]: float(w[1:]) for w in ln.split()
                 if w[:1].isalpha() and w[1:].replace(".", "", 1).lstrip("-").isdigit()}
        if "C" in words and c_prev is not None and "F" in words and ln.startswith(("G93", "X", "Y", "Z", "A", "C")):
            T = 60.0 / words["F"]
            dc = abs(np.radians(words["C"] - c_prev))
            assert dc <= c_lim.vmax * T * TOL + 1e-5, ln
            assert dc <= max(c_lim.amax * T ** 2 / 4 + c_lim.vmax * T, 1e-5), ln
            worst = max(worst, dc)
        if "C" in words:
            c_prev = words["C"]
    return s, d


def test_pole_crossing_switches_branch_and_verifies(tmp_path):
    src = pole_csv(tmp_path / "pole.csv")
    m = load_machine(AC)
    s = run(src, AC, tmp_path / "out", RunOptions(trajectory=True))
    s, d = check_outputs(tmp_path / "out", "pole", m)
    # C does not move at all: A goes through zero instead
    assert np.ptp(d["C_rad"]) < 1e-9
    A = d["A_rad"]
    assert A[0] == pytest.approx(np.radians(20), abs=1e-6) and A[-1] == pytest.approx(-np.radians(20), abs=1e-6)
    assert np.abs(np.diff(A)).max() < 1e-3
    assert not any("180 deg" in w or "C held" in w for w in s["warnings"])
    assert s["cycle_time_s"] < 1.5


def test_travel_forbids_other_branch_slows_down_through_the_flip(tmp_path):
    src = pole_csv(tmp_path / "pole.csv")
    mp = machine_with_a_travel(tmp_path, "[0, 120]")
    m = load_machine(mp)
    s = run(src, mp, tmp_path / "out", RunOptions(trajectory=True))
    s, d = check_outputs(tmp_path / "out", "pole", m)
    A, C = d["A_rad"], d["C_rad"]
    assert A.min() >= -1e-9  # the travel holds
    assert abs(abs(C[-1] - C[0]) - np.pi) < 1e-6  # C did turn half a turn ...
    assert np.abs(np.diff(C)).max() < 1e-3  # ... continuously, at the servo period
    flips = [w for w in s["warnings"] if "C turns 180 deg" in w]
    assert len(flips) == 1 and "block " in flips[0] and "(line 5" in flips[0]
    blocks = (tmp_path / "out" / "pole.blocks.csv").read_text().splitlines()
    # a rotary drive limit binds through the flip (C's velocity or, as the tilt dips to zero, A's jerk)
    assert any(",C." in b or ",A." in b for b in blocks[1:])


def test_fixed_branch_flips_too():
    kin = Kinematics("ac-table", (50.0, 20.0), tilt_sign=1, branch_fixed=True)
    th = np.linspace(-0.3, 0.3, 41)
    O = np.c_[np.zeros_like(th), np.sin(th), np.cos(th)]
    P = np.c_[np.linspace(0, 20, 41), np.full(41, 5.0), np.zeros(41)]
    path = fit_path(P, O, tol_mm=None)
    plan = plan_branches(kin, path, orientation_tol_rad=1e-3)
    assert len(plan.crossings) == 1 and plan.crossings[0].flip
    free = plan_branches(Kinematics("ac-table", (50.0, 20.0)), path)
    assert len(free.crossings) == 1 and not free.crossings[0].flip


def crossing_path(curved: bool):
    # the tool axis passes through (0, 0, 1) at the middle CL point; curved: it turns while doing so
    th = np.linspace(-0.4, 0.4, 31)
    az = 0.3 + (0.8 * th if curved else 0.0)
    O = np.c_[np.sin(th) * np.cos(az), np.sin(th) * np.sin(az), np.cos(th)]
    P = np.c_[30 * np.cos(th), 20 * np.sin(2 * th), 5 * th]
    return fit_path(P, O, tol_mm=None)


@pytest.mark.parametrize("kin", [Kinematics("ac-table", (70.0, 120.0)), Kinematics("bc-table", (35.0, 80.0)),
                                 Kinematics("ac-table", (70.0, 120.0), tilt_travel_rad=(0.0, 2.0)),
                                 Kinematics("bc-table", (35.0, 80.0), tilt_sign=-1, branch_fixed=True)],
                         ids=["ac", "bc", "ac-flip", "bc-fixed-flip"])
@pytest.mark.parametrize("curved", [False, True], ids=["straight", "curved"])
def test_plan_derivatives_and_roundtrip(kin, curved, request):
    if curved and (kin.kind == "bc-table" or not kin.tilt_travel_rad):
        # known, unfinished: on a curved crossing the third derivative near the pole differs from
        # finite differences by up to ~1e-2 of its scale (the blend into C's Taylor model at the pole)
        request.applymarker(pytest.mark.xfail(reason="curved crossing: q3 near the pole", strict=False))
    path = crossing_path(curved)
    plan = plan_branches(kin, path, orientation_tol_rad=1e-3)
    assert len(plan.crossings) == 1
    flip = plan.crossings[0].flip
    L = path.length_mm
    s = np.sort(np.r_[np.linspace(0.5, L - 0.5, 301), plan.crossings[0].s_mm + np.linspace(-0.05, 0.05, 41)])
    h = 1e-5 if flip else 1e-4

    def q(s_):
        return axes_jet(kin, path.position(s_), path.orientation(s_), plan, s=s_)[0]

    J, Jp, Jm = q(s), q(s + h), q(s - h)
    # values equal the inverse, with and without s given (found from the poses)
    inv = kin.inverse(path.position(s)[0], path.orientation(s)[0], plan, s=s)
    assert np.abs(J[0] - inv.q).max() < 1e-9
    assert np.abs(kin.inverse(path.position(s)[0], path.orientation(s)[0], plan).q - inv.q).max() < 1e-7
    # C and the tilt continuous along s (a flip turns C by pi within its window)
    if not flip:
        assert np.abs(np.diff(J[0][:, 3:], axis=0)).max() < 0.05
    # derivatives against finite differences
    for k in range(3):
        fd = (Jp[k] - Jm[k]) / (2 * h)
        scale = np.abs(J[k + 1]).max(axis=0)
        err = np.abs(fd - J[k + 1])
        assert (err <= 2e-3 * scale + 1e-6).all(), (k, np.unravel_index(np.argmax(err - 1e-4 * scale), err.shape),
                                                     err.max(axis=0), scale)
    # forward(inverse) gives the pose back: exactly off the flip window, within the flip's budget in it
    P2, O2 = kin.forward(inv.q)
    assert np.abs(P2 - path.position(s)[0]).max() < 1e-9
    ang = np.linalg.norm(O2 - path.orientation(s)[0], axis=1)
    c = plan.crossings[0]
    inside = np.abs(s - c.s_mm) <= c.half_width_mm
    assert ang[~inside].max() < 1e-9
    if flip:
        # within the flip's share of the orientation limit (B-C: 0.74 mrad, more than its share)
        assert ang.max() < (1e-3 if kin.kind == "bc-table" else 0.3e-3)
        assert (kin.tilt_sign * inv.q[:, 3] >= -1e-12).all()
    else:
        # the tilt changes sign at the crossing, C does not jump
        assert np.sign(inv.q[0, 3]) == -np.sign(inv.q[-1, 3])


@pytest.mark.parametrize("kin", [Kinematics("ac-table", (70.0, 120.0)), Kinematics("bc-table", (35.0, 80.0))],
                         ids=["ac", "bc"])
def test_roundtrip_on_both_branches(kin):
    rng = np.random.default_rng(5)
    P = rng.uniform(-200, 200, size=(300, 3))
    tilt = rng.uniform(0.01, np.radians(100), 300)
    az = rng.uniform(-np.pi, np.pi, 300)
    O = np.c_[np.sin(tilt) * np.cos(az), np.sin(tilt) * np.sin(az), np.cos(tilt)]
    for sg in (1, -1):
        k = Kinematics(kin.kind, kin.offsets_mm, tilt_sign=sg)
        q = k.inverse(P, O).q
        assert (sg * q[:, 3] > 0).all()
        P2, O2 = k.forward(q)
        assert np.abs(P2 - P).max() < 1e-9 and np.abs(O2 - O).max() < 1e-9


def test_touching_the_pole_keeps_the_branch():
    # the tool axis comes up to vertical and goes back the way it came: no crossing, no switch
    kin = Kinematics("ac-table")
    th = 0.3 * np.linspace(-1, 1, 31) ** 2
    O = np.c_[np.zeros_like(th), -np.sin(th), np.cos(th)]
    P = np.c_[np.linspace(0, 30, 31), np.zeros(31), np.zeros(31)]
    path = fit_path(P, O, tol_mm=None)
    plan = plan_branches(kin, path)
    assert plan.crossings == ()


@pytest.mark.parametrize("at_end", [False, True])
def test_segment_ending_on_the_pole_takes_the_limit_of_c_and_the_tilt(at_end):
    # a tool axis that leaves the pole (or arrives on it) along a curve: at the pole C is
    # undefined, but its value and rate have limits from inside, which the jet must carry (a
    # held C jumps at the first servo sample). Checked against the inverse a little way off
    # the pole and finite differences there.
    m = load_machine(AC)
    th = np.linspace(0.0, 0.3, 31)            # tilt from 0 rad along a curving direction
    phi = 0.4 + 2.0 * th                      # the direction of the tilt turns as it grows
    O = np.c_[np.sin(th) * np.cos(phi), np.sin(th) * np.sin(phi), np.cos(th)]
    P = np.c_[np.linspace(0, 20, th.size), 5 + 3 * th, np.full(th.size, 5.0)]
    if at_end:
        P, O = P[::-1].copy(), O[::-1].copy()
    path = fit_path(P, O, tol_mm=None)
    L = path.length_mm
    s_pole = L if at_end else 0.0
    sign = -1.0 if at_end else 1.0
    h = 5e-3                                  # (closer in, the axis is within the pole's 1e-5 rad)
    s = s_pole + sign * h * np.arange(4)
    qj, singular = axes_jet(m.kinematics, path.position(s), path.orientation(s))
    assert singular.tolist() == [0]
    tilt, c = qj[:, :, 3], qj[:, :, 4]
    # the value: continuous with the points off the pole (extrapolated by a quadratic)
    assert c[0, 0] == pytest.approx(3 * c[0, 1] - 3 * c[0, 2] + c[0, 3], abs=1e-6)
    assert tilt[0, 0] == pytest.approx(0.0, abs=1e-9)
    # the rates: second-order one-sided differences
    for q in (c, tilt):
        fd = (4 * q[0, 1] - q[0, 2] - 3 * q[0, 0]) / (2 * sign * h)
        assert q[1, 0] == pytest.approx(fd, rel=1e-3, abs=1e-6)
    assert abs(tilt[1, 0]) > 0.01   # the tilt leaves zero at a rate: no kink at the pole
