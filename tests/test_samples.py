"""Bundled samples and the public toolpaths in ../shared/data, read and run end to end."""
import json
from pathlib import Path

import numpy as np
import pytest

from feedopt.io import read_toolpath
from feedopt.machine import load_machine
from feedopt.path import polyline_deviation
from feedopt.pipeline import RunOptions, fit_segments, inspect_report, load, run

ROOT = Path(__file__).resolve().parents[1]
SAMPLES = ROOT / "samples"
AC = ROOT / "configs" / "thesis-5axis-ac.yaml"
XY = ROOT / "configs" / "thesis-2axis.yaml"
BC = ROOT / "configs" / "linuxcnc-xyzbc-trt.yaml"


def test_gcode_axes_decode_to_csv_poses():
    # ac5_blade.ngc carries machine X Y Z A C (6 decimals); the CSV carries the poses.
    m = load_machine(AC)
    csv = read_toolpath(SAMPLES / "ac5_blade.csv")
    nc = read_toolpath(SAMPLES / "ac5_blade.ngc", kinematics=m.kinematics)
    feed = nc.move == 2
    start = int(np.argmax(feed)) - 1
    P, O = nc.P_mm[start:], nc.O[start:]
    assert P.shape == csv.P_mm.shape
    assert np.abs(P - csv.P_mm).max() < 1e-5      # 1e-6 mm words through the rotation
    assert np.abs(O - csv.O).max() < 1e-7         # 1e-6 deg words
    apt = read_toolpath(SAMPLES / "ac5_blade.apt")
    assert np.abs(apt.P_mm - csv.P_mm).max() < 1e-12
    assert np.abs(apt.O - csv.O).max() < 1e-9


def test_planar_gcode_arcs_match_csv_geometry():
    m = load_machine(XY)
    a, _ = load(SAMPLES / "planar_corners.ngc", XY)
    b, _ = load(SAMPLES / "planar_corners.csv", XY)
    ra, rb = inspect_report(a, m), inspect_report(b, m)
    assert ra["length_mm"] == pytest.approx(rb["length_mm"], rel=1e-5)
    # four corner radii; the smallest programmed radius is 2 mm
    assert 1.6 < ra["min_radius_of_curvature_mm"] <= 2.0 + 1e-3


def test_run_constant_feed_times(tmp_path):
    s = run(SAMPLES / "planar_corners.csv", XY, tmp_path, RunOptions(schedule="constant"))
    # constant 50 mm/s (the programmed 3000 mm/min) plus one S-curve ramp time
    from feedopt.feed import scurve_ramp

    tj, ta = scurve_ramp(50.0, 2500.0, 50000.0)
    assert s["cycle_time_s"] == pytest.approx(s["length_mm"] / 50.0 + 2 * tj + ta, rel=1e-6)
    rows = (tmp_path / "planar_corners.blocks.csv").read_text().splitlines()
    times = [float(r.split(",")[5]) for r in rows[1:]]
    assert sum(times) == pytest.approx(s["cycle_time_s"], rel=1e-9)
    assert s["cycle_time_programmed_s"] == pytest.approx(s["length_mm"] / 50.0, rel=1e-3)


def test_inverse_time_words_reproduce_block_times(tmp_path):
    s = run(SAMPLES / "ac5_blade.csv", AC, tmp_path)
    nc = (tmp_path / "ac5_blade.nc").read_text().splitlines()
    F = [float(w[1:]) for ln in nc if not ln.startswith("(") for w in ln.split() if w.startswith("F")]
    assert len(F) == s["blocks"]
    # G93: F = 1/minutes, so the program's own duration is the predicted cycle time
    assert sum(60.0 / f for f in F) == pytest.approx(s["cycle_time_s"], rel=1e-4)


def test_golden_program(tmp_path):
    """Whole-program golden file (FreeCAD-post style): structure exact, numbers within the
    optimizer's tolerance (tests/golden_nc.py says which and why); regenerate with
    FEEDOPT_UPDATE_GOLDEN=1."""
    from golden_nc import assert_golden

    src = tmp_path / "golden_part.csv"
    src.write_text("x,y,z,i,j,k,feed_mm_min\n"
                   "0,0,0,0,0.2588190,0.9659258,1200\n"
                   "5,0.5,0.2,0.05,0.2588190,0.9644,1200\n"
                   "10,2,0.5,0.1,0.25,0.96,1200\n"
                   "15,4.5,0.6,0.15,0.23,0.96,1200\n"
                   "20,8,0.5,0.2,0.2,0.958,1200\n"
                   "25,12,0.2,0.25,0.16,0.955,1200\n")
    # coarse block options keep the golden program short enough to review by eye
    run(src, AC, tmp_path / "out", RunOptions(feed_tolerance=0.3, min_block_time_s=0.02))
    text = (tmp_path / "out" / "golden_part.nc").read_text()
    text = "\n".join(ln for ln in text.splitlines() if not ln.startswith(("(machine:", "(input:")))
    assert_golden(text + "\n", ROOT / "tests" / "golden" / "golden_part.nc")


# -- public toolpaths (../shared/data), skipped when absent --------------------------------

def within_chord_allowance(tp, segs) -> None:
    """Every chord of every segment within 5 um of the spline, plus its sagitta where the points
    curve smoothly (the sagitta from the circle through each end point and its neighbours,
    computed here on its own), and never more than 15 um."""
    for sg in segs:
        P = tp.P_mm[sg.points]
        if P.shape[0] < 3:
            continue
        dev = polyline_deviation(sg.path, P)
        kappa = np.zeros(P.shape[0])
        for i in range(1, P.shape[0] - 1):
            a, b, c = P[i - 1], P[i], P[i + 1]
            kappa[i] = 2 * np.linalg.norm(np.cross(b - a, c - b)) / (
                np.linalg.norm(b - a) * np.linalg.norm(c - b) * np.linalg.norm(c - a))
        kappa[0], kappa[-1] = kappa[1], kappa[-2]
        L = np.linalg.norm(np.diff(P, axis=0), axis=1)
        sag = L ** 2 * np.minimum(kappa[:-1], kappa[1:]) / 8
        assert np.all(dev <= 0.005 + np.minimum(1.25 * sag, 0.010) + 1e-9)
        assert dev.max() <= 0.015 + 1e-9

def test_shared_fan_csv(shared_data, tmp_path):
    tp, m = load(shared_data / "ijms2021_fan_shaped_5axis_toolposes.csv", AC)
    assert len(tp) == 25 and tp.has_orientation
    segs = fit_segments(tp, m)
    within_chord_allowance(tp, segs)   # corners rounded within tolerance
    s = run(shared_data / "ijms2021_fan_shaped_5axis_toolposes.csv", AC, tmp_path, RunOptions(verify_rounds=1))
    assert s["blocks_cl"] == 24 and s["blocks"] >= 24
    assert s["verified"]["ok"] and s["verified"]["max_contour_position_mm"] <= 0.020
    assert max(s["predicted"]["max_ratio"].values()) <= 1.0


def test_shared_apt_3plus2(shared_data, tmp_path):
    tp, m = load(shared_data / "aamorim_telemecanique_tilt_support1_3plus2.apt", AC)
    rep = inspect_report(tp, m)
    # 3+2: the tool axis is fixed at 10 deg, so A is 10 deg throughout
    assert rep["axis_ranges"]["A"]["min_deg"] == pytest.approx(10.0, abs=1e-3)
    assert rep["axis_ranges"]["A"]["max_deg"] == pytest.approx(10.0, abs=1e-3)
    s = run(shared_data / "aamorim_telemecanique_tilt_support1_3plus2.apt", AC, tmp_path,
            RunOptions(schedule="constant", verify=False))
    nc = (tmp_path / "aamorim_telemecanique_tilt_support1_3plus2.nc").read_text()
    assert "S10156 M03" in nc and "M08" in nc and "(CYCLE/DRILL" in nc
    assert s["segments"] == 9


def test_shared_boat_tcp(shared_data, tmp_path):
    tp, m = load(shared_data / "linuxcnc_boat_xyzbc_trt.ngc", BC)
    assert tp.tcp
    segs = fit_segments(tp, m)
    within_chord_allowance(tp, segs)
    # the constant schedule keeps this test fast; the optimizer runs on it in benchmarks/
    s = run(shared_data / "linuxcnc_boat_xyzbc_trt.ngc", BC, tmp_path,
            RunOptions(schedule="constant", verify=False))
    nc = (tmp_path / "linuxcnc_boat_xyzbc_trt.nc").read_text().splitlines()
    # every G1 block of the file is a feed point (the duplicate dropped is a G0 at line 1753)
    assert int((tp.move == 2).sum()) == 1720
    assert s["coordinates"] == "tcp" and s["blocks_cl"] == 1720
    assert "M428 ;TCP:xyzbc" in nc
    # the input is framed "%" ... "M30" "%" (lines 1, 1866, 1867): so is the output
    src = (shared_data / "linuxcnc_boat_xyzbc_trt.ngc").read_text().splitlines()
    assert (src[0], src[-2], src[-1]) == ("%", "M30", "%")
    assert nc[0] == "%" and nc[-2:] == ["M30", "%"] and nc.count("%") == 2 and nc.count("M30") == 1
    assert json.loads((tmp_path / "linuxcnc_boat_xyzbc_trt.summary.json").read_text())["blocks"] == s["blocks"]
    # programmed rotary words are kept at the CL points (multi-turn C up to 360 deg)
    assert any("C360.000" in ln for ln in nc)
