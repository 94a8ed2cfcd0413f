"""Orientation-only feed moves (the tool axis turning about a still tip), run as rotary-limited
S-curves in the tool-axis angle: split out of the cutting segments, written as G93 blocks,
simulated and verified."""
from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from feedopt.cli import main
from feedopt.machine import load_machine

ROOT = Path(__file__).resolve().parents[1]
AC = ROOT / "configs" / "thesis-5axis-ac.yaml"
TURN = math.radians(20.0)


def swivel_csv(tmp_path, tip_yz=(0.0, 0.0), middle=1, name="swivel.csv"):
    """Two passes along X (vertical tool, then tilted 20 deg about X), joined at x = 20 by rows
    that keep the tip there while the tool axis turns (``middle`` steps of the turn)."""
    y, z = tip_yz
    rows = ["x,y,z,i,j,k"]
    rows += [f"{x},{y},{z},0,0,1" for x in range(0, 21, 2)]
    for m in range(1, middle + 1):
        t = TURN * m / middle
        rows.append(f"20,{y},{z},0,{-math.sin(t):.15f},{math.cos(t):.15f}")
    rows += [f"{x},{y},{z},0,{-math.sin(TURN):.15f},{math.cos(TURN):.15f}" for x in range(22, 41, 2)]
    p = tmp_path / name
    p.write_text("\n".join(rows) + "\n")
    return p


def run(tmp_path, src, *extra):
    out = tmp_path / "out"
    r = CliRunner().invoke(main, ["run", str(src), "-m", str(AC), "-o", str(out), "-q", "--trajectory",
                                  *map(str, extra)], catch_exceptions=False)
    stem = src.stem
    summary = json.loads((out / f"{stem}.summary.json").read_text())
    with open(out / f"{stem}.blocks.csv") as f:
        blocks = list(csv.DictReader(f))
    traj = np.genfromtxt(out / f"{stem}.traj.csv", delimiter=",", names=True)
    return r, summary, blocks, traj, (out / f"{stem}.nc").read_text().splitlines()


def rotary_rows(blocks, segment=2):
    rows = [b for b in blocks if b["segment"] == str(segment)]
    t0 = sum(float(b["time_s"]) for b in blocks if int(b["segment"]) < segment)
    return rows, t0, t0 + sum(float(b["time_s"]) for b in rows)


def scurve_time(d, v, a, j):
    """Rest-to-rest time of a jerk-limited S-curve over distance d, worked out by cases: no
    constant-acceleration or cruise phase, acceleration phase, cruise phase."""
    tj = (d / (2 * j)) ** (1 / 3)
    if j * tj <= a and j * tj * tj <= v:
        return 4 * tj                       # d = 2 j tj^3
    tj = a / j
    vp = (-a * a / j + math.sqrt((a * a / j) ** 2 + 4 * a * d)) / 2   # d = vp (vp / a + a / j)
    if vp <= v:
        return 2 * (vp / a + a / j)
    return 2 * (v / a + a / j) + (d - v * (v / a + a / j)) / v


def test_pure_a_turn_on_the_a_axis_runs_verified_at_the_s_curve_time(tmp_path):
    r, summary, blocks, traj, nc = run(tmp_path, swivel_csv(tmp_path))
    assert r.exit_code == 0, r.output
    ver = summary["verified"]
    assert ver["ok"] and ver["max_drive_ratio"] <= 1.01
    assert ver["max_contour_position_mm"] <= 0.020 and ver["max_contour_orientation_rad"] <= 1e-3
    assert summary["spans"] == 3  # pass, turn, pass
    rows, t0, t1 = rotary_rows(blocks)
    # tip on the A axis (y = z = 0, no offsets): only A moves, dA/dtheta = 1, so the turn runs
    # at A's own limits (3 rad/s, 35 rad/s^2, 450 rad/s^3): no acceleration phase for 20 deg
    T = scurve_time(TURN, 3.0, 35.0, 450.0)
    assert T == pytest.approx(4 * (TURN / 900.0) ** (1 / 3))
    # (the bound is taken on a quintic through the inverse kinematics: its q'' and q''' carry
    # round-off of ~1e-4, which lowers the limits by ~1e-5)
    assert t1 - t0 == pytest.approx(T, rel=1e-4)
    # the summary's cycle time holds the turn: the three spans' block times add up to it
    assert summary["cycle_time_s"] == pytest.approx(sum(float(b["time_s"]) for b in blocks), rel=1e-9)
    assert all(b["binding"].startswith("A.") for b in rows) and any(b["binding"] == "A.jerk" for b in rows)
    assert all(float(b["length_mm"]) == 0.0 for b in rows)
    # the written rotary blocks are G93, move A alone (from 0 to 20 deg) and last the law's time
    q, dt, modes = turn_blocks(nc, rows)
    assert set(modes) == {"G93"}
    assert np.ptp(q[:, [0, 1, 2, 4]], axis=0).max() == 0.0
    assert math.degrees(q[0, 3]) == 0.0 and math.degrees(q[-1, 3]) == pytest.approx(20.0, abs=1e-9)
    assert dt.sum() == pytest.approx(T, rel=1e-4)


def turn_blocks(nc, rows):
    """Machine axes [mm, rad] at the start and end of the NC blocks of ``rows`` (blocks.csv
    numbers the feed blocks in program order) and the blocks' durations 1/F [s], with their
    feed modes."""
    first, last = int(rows[0]["block"]), int(rows[-1]["block"])
    pos = dict.fromkeys("XYZAC", 0.0)
    q, dt, modes, mode, n = [], [], [], None, 0
    for ln in nc:
        if ln.startswith("("):
            continue
        words = dict((w[0], float(w[1:])) for w in ln.split() if w[0] in "XYZACF")
        mode = "G93" if "G93" in ln else "G94" if "G94" in ln else mode
        before = [pos[a] for a in "XYZAC"]
        pos.update({a: v for a, v in words.items() if a != "F"})
        if "F" not in words:
            continue
        n += 1
        if first <= n <= last:
            if not q:
                q.append(before)
            q.append([pos[a] for a in "XYZAC"])
            dt.append(60.0 / words["F"])
            modes.append(mode)
    q = np.array(q)
    q[:, 3:] = np.radians(q[:, 3:])
    return q, np.array(dt), modes


def test_turn_off_the_a_axis_keeps_the_tip_still_and_obeys_the_limits(tmp_path):
    tip = np.array([20.0, 10.0, 5.0])
    src = swivel_csv(tmp_path, tip_yz=tip[1:], middle=4, name="off_axis.csv")
    r, summary, blocks, traj, nc = run(tmp_path, src)
    assert r.exit_code == 0, r.output
    m = load_machine(AC)
    kin = m.kinematics
    ver = summary["verified"]
    assert ver["ok"] and ver["max_contour_position_mm"] <= 0.020
    rows, t0, t1 = rotary_rows(blocks)
    assert rows and all(float(b["length_mm"]) == 0.0 for b in rows)
    # Y and Z move to keep the tip still, lagging otherwise than A: the tip's deviation binds
    # (the turn is slowed until the loops keep the tip within 20 um) or an axis limit does
    assert {b["binding"] for b in rows} <= {"contour_position"} | {f"{a}.{k}" for a in "XYZAC"
                                                                    for k in ("velocity", "acceleration", "jerk")}
    assert any(b["binding"] == "contour_position" for b in rows)

    # written program: forward kinematics of the axis words keeps the tip at the still point
    q_nc, dt_nc, modes = turn_blocks(nc, rows)
    assert len(dt_nc) == len(rows) and set(modes) == {"G93"}
    np.testing.assert_allclose(dt_nc, [float(b["time_s"]) for b in rows], rtol=1e-3)
    P_nc, _ = kin.forward(q_nc)
    # rounding of the words (1e-3 mm; 1e-3 deg at 11 mm from the A axis: 0.2 um) is all that moves it
    assert np.linalg.norm(P_nc - tip, axis=1).max() < 1.5e-3
    # and linear interpolation between the written words stays within the chord tolerance
    lam = np.linspace(0, 1, 9)[1:-1, None, None]
    P_mid, _ = kin.forward((q_nc[:-1] + lam * np.diff(q_nc, axis=0)).reshape(-1, 5))
    assert np.linalg.norm(P_mid - tip, axis=1).max() < 0.001 + 1.5e-3
    # every block's mean axis velocity (word steps over 1/F minutes) within the axis limits
    v = np.abs(np.diff(q_nc, axis=0)) / dt_nc[:, None] / m.limit_array("vmax")
    assert v.max() <= 1.0 + 1e-2
    # and the block-to-block changes of those velocities within the acceleration limits
    vel = np.diff(q_nc, axis=0) / dt_nc[:, None]
    acc = np.abs(np.diff(vel, axis=0)) / (0.5 * (dt_nc[1:] + dt_nc[:-1]))[:, None] / m.limit_array("amax")
    assert acc.max() <= 1.05

    # the --trajectory samples of the turn obey every axis's v/a/j limits (finite differences)
    t = traj["t_s"]
    sel = (t >= t0 - 1e-12) & (t <= t1 + 1e-12)
    names = [a.name for a in m.axes]
    q = np.column_stack([traj[f"{a.name}_{a.unit}"][sel] for a in m.axes])[:-1]  # last: off the period
    dt = m.servo_period_s
    for order, field in ((1, "vmax"), (2, "amax"), (3, "jmax")):
        ratio = np.abs(np.diff(q, order, axis=0)).max(axis=0) / dt ** order / m.limit_array(field)
        assert ratio.max() <= 1.0 + 1e-3, (field, dict(zip(names, ratio)))
    # linear axes did move (this is not the pure A case) and the tip's feed column is zero
    assert np.ptp(q[:, 1]) > 1.0 and np.ptp(q[:, 2]) > 0.1
    assert np.all(traj["feed_mm_s"][sel][1:-1] == 0.0)



def test_g94_tooltip_feed_mode_still_writes_the_turn_in_g93(tmp_path):
    r, summary, blocks, traj, nc = run(tmp_path, swivel_csv(tmp_path), "--feed-mode", "tcp", "--no-verify")
    assert r.exit_code == 0, r.output
    rows, t0, t1 = rotary_rows(blocks)
    q, dt, modes = turn_blocks(nc, rows)
    assert set(modes) == {"G93"}   # the turn has no tooltip feed: inverse time
    np.testing.assert_allclose(dt.sum(), t1 - t0, rtol=1e-3)
    _, _, before = turn_blocks(nc, rotary_rows(blocks, 1)[0])
    assert set(before) == {"G94"}  # the cutting passes in G94 mm/min, as asked


def test_feedopt_reads_its_own_turn_back_as_one_rotary_move(tmp_path):
    """The written turn (many G93 blocks moving A about the still tip) is again one rotary move
    of about the same time: the spline through its many close axes does not ring."""
    from feedopt.pipeline import RunOptions, compute

    r, summary, blocks, traj, nc = run(tmp_path, swivel_csv(tmp_path), "--no-verify")
    rows, t0, t1 = rotary_rows(blocks)
    res = compute(tmp_path / "out" / "swivel.nc", AC, RunOptions(verify=False))
    rot = [sc for sc in res.schedules if getattr(sc, "rotary", False)]
    assert len(rot) == 1
    assert rot[0].duration_s == pytest.approx(t1 - t0, rel=0.01)


def _through_vertical(tmp_path, with_vertical_row: bool):
    t = math.radians(10)
    rows = ["x,y,z,i,j,k"] + [f"{x},0,0,0,{-math.sin(t):.15f},{math.cos(t):.15f}" for x in range(0, 11, 2)]
    if with_vertical_row:
        rows.append("10,0,0,0,0,1")
    rows += [f"{x},0,0,0,{math.sin(t):.15f},{math.cos(t):.15f}" for x in range(10, 21, 2)]
    p = tmp_path / "pole.csv"
    p.write_text("\n".join(rows) + "\n")
    return p


def test_turn_through_the_vertical_axis_at_a_cl_point_switches_the_tilt_sign(tmp_path):
    """+10 deg -> vertical -> -10 deg about the still tip: two rotary moves, the tilt A changing
    sign at the pole (C held there, as a cutting segment does), so C never turns."""
    r, summary, blocks, traj, nc = run(tmp_path, _through_vertical(tmp_path, True), "--no-verify")
    assert r.exit_code == 0, r.output
    moves = summary["rotary_moves"]
    assert [round(mv["angle_deg"], 9) for mv in moves] == [10.0, 10.0]
    assert all(mv["rotary_limit"].startswith("A.") for mv in moves)
    assert np.ptp(traj["C_rad"]) == 0.0
    assert traj["A_rad"][0] == pytest.approx(TURN / 2) and traj["A_rad"][-1] == pytest.approx(-TURN / 2)


def test_turn_through_the_vertical_axis_between_cl_points_is_refused(tmp_path):
    from feedopt.errors import InputError
    from feedopt.pipeline import fit_segments, load

    tp, m = load(_through_vertical(tmp_path, False), AC)
    with pytest.raises(InputError, match=r"pole.csv:8: orientation-only feed move through the vertical"):
        fit_segments(tp, m)
