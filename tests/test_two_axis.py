"""Dong's two-axis contour model (thesis chapter 3): against the frequency response, the
series at low frequency, finite differences, the servo simulation, and a circle's optimum."""
import dataclasses
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from scipy import optimize as sopt
from scipy import signal

from feedopt import servo
from feedopt.cli import main
from feedopt.constraints import TwoAxisContourError, evaluate
from feedopt.geometry import grid_geometry
from feedopt.errors import FeedoptError, InputError
from feedopt.feed import constant_feed_law
from feedopt.machine import load_machine, parse_machine, with_contour_model
from feedopt.refine import optimize_segment
from feedopt.path import fit_path
from feedopt.simulate import simulate_segment

ROOT = Path(__file__).resolve().parents[1]
XY = ROOT / "configs" / "thesis-2axis.yaml"
AC = ROOT / "configs" / "thesis-5axis-ac.yaml"


def matched_xy():
    m = load_machine(XY)
    x = m.axis("X")
    return dataclasses.replace(m, axes=(x, dataclasses.replace(x, name="Y")))


def circle(R, turns=1.0, n=721):
    th = np.linspace(0, 2 * np.pi * turns, n)
    return fit_path(np.c_[R * np.cos(th), R * np.sin(th), np.zeros_like(th)], tol_mm=None)


@pytest.mark.parametrize("axis", ["X", "Y", "Z", "A", "C"])
def test_magnitude_defect_against_freqs_and_the_series(axis):
    a = load_machine(AC).axis(axis)
    D = servo.MagnitudeDefect(a.num, a.den)
    w = np.logspace(-1, 3, 41)
    _, g = signal.freqs(a.num, a.den, worN=w)
    phi, dphi = D(w)
    assert phi == pytest.approx((1 - np.abs(g)) / w ** 2, rel=1e-8)
    # towards w = 0 the defect is -K2 (MODEL.md section 3 table, K1 = 0 for these loops)
    K2 = {"X": 9.413e-05, "Y": 1.465e-04, "Z": 1.178e-04, "A": 3.818e-04, "C": 3.722e-04}[axis]
    assert D(np.array([1e-6]))[0][0] == pytest.approx(-K2, rel=1e-3)
    h = 1e-5 * w
    fd = (D(w + h)[0] - D(w - h)[0]) / (2 * h)
    assert dphi == pytest.approx(fd, rel=1e-5, abs=1e-12)


def test_magnitude_defect_refuses_a_loop_without_unit_dc_gain():
    with pytest.raises(ValueError, match="DC gain"):
        servo.MagnitudeDefect([1.0, 2.0], [1.0, 4.0])


@pytest.mark.parametrize("R,feed", [(2.0, 20.0), (10.0, 50.0)])
def test_circle_prediction_is_R_times_gain_defect_and_matches_the_simulation(R, feed):
    m = with_contour_model(matched_xy(), "two-axis")
    path = circle(R, turns=3.0, n=3 * 720 + 1)
    s = np.linspace(0.3, 0.7, 9) * path.length_mm
    geom = grid_geometry(path, m, s, np.full(s.shape, np.inf))
    eps = TwoAxisContourError(m).static_eps(geom, np.full(s.shape, feed))
    ax = m.axis("X")
    expected = R * abs(1 - abs(servo.frequency_response(ax.num, ax.den, [feed / R])[0]))
    assert eps == pytest.approx(expected, rel=1e-4)
    # the time-domain simulation of the loops: the middle turn, after the slow pole settled
    law = constant_feed_law(path.length_mm, feed, 1e5, 1e7, m.servo_period_s)
    sim = simulate_segment(m, path, law, tail_s=0.0)
    sel = np.abs(sim.t_s - law.duration_s / 2) < (np.pi * R / feed)
    assert sim.contour_mm[sel].max() == pytest.approx(expected, rel=0.02)


def test_unmatched_axes_weight_each_axis_by_its_share_of_the_normal():
    m = with_contour_model(load_machine(XY), "two-axis")
    R, feed = 5.0, 30.0
    path = circle(R)
    L = path.length_mm
    s = np.array([0.0, 0.125, 0.25]) * L  # normal along -x, along -x/-y at 45 deg, along -y
    geom = grid_geometry(path, m, s, np.full(s.shape, np.inf))
    eps = TwoAxisContourError(m).static_eps(geom, np.full(s.shape, feed))
    d = [1 - abs(servo.frequency_response(a.num, a.den, [feed / R])[0]) for a in m.axes]
    assert eps == pytest.approx(R * np.abs([d[0], 0.5 * (d[0] + d[1]), d[1]]), rel=1e-4)


def test_ratio_derivative_by_finite_differences():
    m = with_contour_model(load_machine(XY), "two-axis")
    path = fit_path(np.c_[np.linspace(0, 20, 41), 3 * np.sin(np.linspace(0, 20, 41) / 3), np.zeros(41)])
    s = np.linspace(0, path.length_mm, 50)[1:-1]
    geom = grid_geometry(path, m, s, np.full(s.shape, np.inf))
    c = [TwoAxisContourError(m)]
    h = np.linspace(50, 300, s.size)
    z = np.zeros_like(h)
    r = evaluate(c, geom, h, z, z)[0]
    dh = 1e-4 * h
    fd = (evaluate(c, geom, h + dh, z, z)[0].value - evaluate(c, geom, h - dh, z, z)[0].value) / (2 * dh[:, None])
    assert r.dh == pytest.approx(fd, rel=1e-5, abs=1e-12)
    assert np.all(r.dh1 == 0) and np.all(r.dh2 == 0)


def test_circle_optimum_is_the_feed_that_meets_the_limit():
    m = with_contour_model(matched_xy(), "two-axis")
    R = 4.0
    path = circle(R, turns=0.75, n=271)
    feed, prob = optimize_segment(path, m)
    ax = m.axis("X")

    def err(f):
        return R * abs(1 - abs(servo.frequency_response(ax.num, ax.den, [f / R])[0])) - m.contour_position_mm

    f_star = sopt.brentq(err, 1.0, 50.0)
    mid = feed.feed(np.linspace(0.4, 0.6, 21) * path.length_mm)
    assert np.all(mid <= f_star * 1.001)
    assert mid.min() >= 0.98 * f_star
    assert prob.max_ratio(feed.coef) <= 1.0


def test_machine_file_and_option_refuse_the_model_where_it_does_not_apply(tmp_path):
    text = AC.read_text().replace("orientation_rad: 1.0e-3", "orientation_rad: 1.0e-3\n  model: two-axis")
    bad = tmp_path / "ac.yaml"
    bad.write_text(text)
    with pytest.raises(InputError, match=r"ac\.yaml:\d+: contour\.model: the two-axis model needs an xy or xyz"):
        load_machine(bad)
    bad.write_text(XY.read_text().replace("model: two-axis", "model: dong"))
    with pytest.raises(InputError, match=r"contour\.model: expected one of series, two-axis, got 'dong'"):
        load_machine(bad)
    with pytest.raises(FeedoptError, match="needs an xy or xyz machine"):
        with_contour_model(load_machine(AC), "two-axis")
    tracked = parse_machine("kinematics: xy\nservo_period_s: 1.0e-3\naxes:\n"
                            + "".join(f"  {n}:\n    tracking: {{K1: 0, K2: 1.0e-4, K3: 0}}\n"
                                      "    limits: {vmax: 250, amax: 2500, jmax: 50000}\n" for n in "XY")
                            + "tangential: {vmax: 50, amax: 2500, jmax: 50000}\ncontour: {position_mm: 0.02}\n")
    with pytest.raises(FeedoptError, match="X has only tracking"):
        with_contour_model(tracked, "two-axis")
    out = tmp_path / "out"
    res = CliRunner().invoke(main, ["run", str(ROOT / "samples" / "ac5_blade.csv"), "-m", str(AC), "-o", str(out),
                                    "--contour-model", "two-axis", "-q"])
    assert res.exit_code == 1
    assert "two-axis model needs an xy or xyz machine" in res.output
    assert not out.exists() or not any(out.iterdir())


def test_run_records_the_model_and_the_option_overrides_the_file(tmp_path):
    from feedopt.pipeline import RunOptions, compute

    src = ROOT / "samples" / "planar_corners.csv"
    two = compute(src, XY, RunOptions(verify=False))
    series = compute(src, XY, RunOptions(verify=False, contour_model="series", tracking_model="series"))
    assert two.summary["contour_model"] == "two-axis"
    assert series.summary["contour_model"] == "series"
    assert two.summary["options"]["contour_model"] is None
    # the K series predicts far more error at the corners' curvature steps than the steady
    # circle does, so it runs the same path slower
    assert two.summary["cycle_time_s"] < 0.8 * series.summary["cycle_time_s"]
