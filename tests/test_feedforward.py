"""Velocity and acceleration feed-forward: G(s) from the control law, the error transfer
function against scipy.signal, K2 -> 0 at Kvff = B/K in the series and the response model,
the simulation of a proper (not strictly proper) G, the loader's checks and what it shows."""
from __future__ import annotations

import json
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from click.testing import CliRunner
from scipy import signal

from feedopt import servo
from feedopt.cli import main
from feedopt.errors import InputError
from feedopt.machine import load_machine, parse_machine
from feedopt.response import Response, modal_system
from feedopt.loops import axis_response

ROOT = Path(__file__).resolve().parents[1]
# the thesis X axis (MODEL.md section 3)
PLANT = dict(Ka=6.57, Kt=0.48, rg=1.59, J=7.00e-3, B=2.36e-2)
PID = dict(Kp=10.0, Ki=50.0, Kd=0.3)
K = PLANT["Ka"] * PLANT["Kt"] * PLANT["rg"]
J, B = PLANT["J"], PLANT["B"]
GAIN_SETS = [(0.0, 0.0), (0.5 * B / K, 0.0), (B / K, 0.0), (B / K, 0.5 * J / K), (0.002, 0.003),
             (1.3 * B / K, 1.2 * J / K)]


def closed_loop(Kvff, Kaff):
    return servo.pid_closed_loop(*PLANT.values(), *PID.values(), Kvff, Kaff)


def block_diagram(Kvff, Kaff):
    """G = P (C + F) / (1 + P C) by polynomial arithmetic from the blocks: plant
    P = K / (J s^2 + B s), PID C = (Kd s^2 + Kp s + Ki) / s, feed-forward F = Kvff s + Kaff s^2."""
    Pn, Pd = np.array([K]), np.array([J, B, 0.0])
    Cn, Cd = np.array([PID["Kd"], PID["Kp"], PID["Ki"]]), np.array([1.0, 0.0])
    Fn = np.polyadd(np.polymul([Kaff, Kvff, 0.0], Cd), Cn)   # (C + F) * s
    num = np.polymul(Pn, Fn)
    den = np.polyadd(np.polymul(Pd, Cd), np.polymul(Pn, Cn))
    return num, den


def error_tf(Kvff, Kaff):
    """The issue's E/R = s^2 ((J - K Kaff) s + (B - K Kvff)) / den(s)."""
    _, den = closed_loop(Kvff, Kaff)
    return np.array([J - K * Kaff, B - K * Kvff, 0.0, 0.0]), den


@pytest.mark.parametrize("Kvff,Kaff", GAIN_SETS)
def test_closed_loop_is_the_block_diagram(Kvff, Kaff):
    w = np.logspace(-1, 4, 60)
    num, den = closed_loop(Kvff, Kaff)
    _, g = signal.freqresp((num, den), w)
    _, ref = signal.freqresp(block_diagram(Kvff, Kaff), w)
    assert np.allclose(g, ref, rtol=1e-10, atol=1e-13)
    # feed-forward leaves the poles alone
    assert np.allclose(den, closed_loop(0.0, 0.0)[1], rtol=0, atol=0)


@pytest.mark.parametrize("Kvff,Kaff", GAIN_SETS)
def test_error_transfer_function_against_scipy(Kvff, Kaff):
    num, den = closed_loop(Kvff, Kaff)
    w = np.logspace(-1, 4, 60)
    _, g = signal.freqresp((num, den), w)
    _, e = signal.freqresp(error_tf(Kvff, Kaff), w)
    assert np.allclose(1 - g, e, rtol=1e-9, atol=1e-12)
    # and in time: r - y of the closed loop against the error filter, on a smooth move
    t = np.linspace(0.0, 1.5, 3001)
    r = 5.0 * (1 - np.cos(2 * np.pi * t / 1.5)) + 20.0 * t ** 2
    _, y, _ = signal.lsim((num, den), r, t)
    _, e_t, _ = signal.lsim(error_tf(Kvff, Kaff), r, t)
    assert np.allclose(r - y, e_t, rtol=0, atol=1e-9 * np.max(np.abs(r)))


def test_series_coefficients_by_hand():
    # E/R = s^2 (a s + b) / (K Ki + K Kp s + ...): K2 = b/(K Ki), K3 = a/(K Ki) - b Kp/(K Ki^2)
    Kp, Ki = PID["Kp"], PID["Ki"]
    for Kvff, Kaff in GAIN_SETS:
        a, b = J - K * Kaff, B - K * Kvff
        K1, K2, K3 = servo.tracking_coefficients(*closed_loop(Kvff, Kaff))
        assert K1 == pytest.approx(0.0, abs=1e-15)
        assert K2 == pytest.approx(b / (K * Ki), rel=1e-9, abs=1e-15)
        assert K3 == pytest.approx(a / (K * Ki) - b * Kp / (K * Ki ** 2), rel=1e-9, abs=1e-15)


def test_K2_falls_to_zero_as_Kvff_approaches_B_over_K():
    fracs = np.array([0.0, 0.5, 0.9, 0.99, 0.999, 1.0])
    K2 = np.array([servo.tracking_coefficients(*closed_loop(f * B / K, 0.0))[1] for f in fracs])
    assert np.all(np.diff(K2) < 0)
    # linear in Kvff, zero at B/K: K2 = (1 - f) * K2(0)
    assert np.allclose(K2, (1 - fracs) * K2[0], rtol=1e-9, atol=1e-15)
    assert abs(K2[-1]) < 1e-12 * K2[0]


def _machine(Kvff=0.0, Kaff=0.0, extra=""):
    ff = f", Kvff: {Kvff!r}, Kaff: {Kaff!r}"
    axis = (f"    plant: {{Ka: 6.57, Kt: 0.48, rg: 1.59, J: 7.00e-3, B: 2.36e-2}}\n"
            f"    pid: {{Kp: 10, Ki: 50, Kd: 0.3{ff}}}\n"
            f"    limits: {{vmax: 250, amax: 2500, jmax: 50000}}\n")
    return ("kinematics: xy\nservo_period_s: 1.0e-4\naxes:\n  X:\n" + axis + "  Y:\n" + axis
            + "tangential: {vmax: 50, amax: 2500, jmax: 50000}\ncontour: {position_mm: 0.02}\n" + extra)


def _response_error(machine, accel_mm_s2=400.0, feed_mm_s=10.0, length_mm=40.0, n=801):
    """The response model's X error along a constant-feed grid whose X acceleration is
    constant (X = A t^2 / 2), from rest: (t, e)."""
    s = np.linspace(0.0, length_mm, n)
    h = np.full(n, feed_mm_s ** 1.5)
    z = np.zeros((n, 2))
    a = z.copy()
    a[:, 0] = accel_mm_s2
    part = lambda v: [v, z, z, z]  # noqa: E731 (value and its partials; the partials are unused here)
    kin = SimpleNamespace(v=part(z), a=part(a), j=part(z))
    model = Response(modal_system(machine))
    x, (dt,) = model.states(s, h, np.zeros(n), kin, at_start=False, at_end=False)
    e = model.errors(x, kin, z, z[0])
    return np.concatenate([[0.0], np.cumsum(dt)]), e[:, 0]


def test_response_model_error_matches_lsim_with_feedforward():
    for Kvff, Kaff in GAIN_SETS:
        m = parse_machine(_machine(Kvff, Kaff))
        t, e = _response_error(m)
        # the same error by scipy: E = H(s) [s^2 X] with H = ((J - K Kaff) s + (B - K Kvff)) / den,
        # fed the constant acceleration from rest (r - y itself would cancel 3 m of travel)
        num, den = error_tf(Kvff, Kaff)
        _, ref, _ = signal.lsim((num[:2], den), np.full(t.size, 400.0), t)
        assert np.allclose(e, ref, rtol=0, atol=1e-6 * np.max(np.abs(ref)) + 1e-12)


def test_response_model_error_falls_to_zero_as_Kvff_approaches_B_over_K():
    # after the loops settle (4 s at 10 mm/s, the slow pole is -6.1 rad/s) the error of a
    # constant acceleration A is K2 A: it falls linearly to 0 at Kvff = B/K
    fracs = [0.0, 0.5, 0.9, 0.99, 1.0]
    ends = []
    for f in fracs:
        m = parse_machine(_machine(f * B / K))
        _, e = _response_error(m)
        ends.append(e[-1])
        assert e[-1] == pytest.approx(m.axis("X").K[1] * 400.0, rel=1e-3, abs=1e-9)
    ends = np.array(ends)
    assert np.all(np.diff(ends) < 0) and ends[0] > 1e-3
    assert abs(ends[-1]) < 1e-6 * ends[0]


@pytest.mark.parametrize("Kvff,Kaff", [(B / K, 0.0), (0.002, 0.003), (B / K, J / K)])
def test_simulation_of_a_proper_loop_is_exact_zoh(Kvff, Kaff):
    # equal degrees of num and den (Kaff > 0): the ZOH discretisation is exact at the samples for
    # a held input, so it must agree with scipy's continuous lsim of the held (stepwise) input
    m = parse_machine(_machine(Kvff, Kaff))
    dt = 1e-3
    t = np.arange(0.0, 0.6, dt)
    r = 10.0 * np.sin(2 * np.pi * 3 * t) ** 2
    q = np.stack([r, 0.5 * r], axis=1)
    y = axis_response(m, q, dt)
    _, ref, _ = signal.lsim(closed_loop(Kvff, Kaff), r, t, interp=False)
    assert np.allclose(y[:, 0], ref, rtol=0, atol=1e-9 * np.max(np.abs(r)))


def test_two_axis_defect_follows_the_feedforward_loop():
    for Kvff, Kaff in GAIN_SETS:
        num, den = closed_loop(Kvff, Kaff)
        w = np.logspace(0, 3, 40)
        phi, _ = servo.MagnitudeDefect(num, den)(w)
        _, g = signal.freqresp((num, den), w)
        assert np.allclose(phi, (1 - np.abs(g)) / w ** 2, rtol=1e-6, atol=1e-14)


# -- the machine file ------------------------------------------------------------------------

@pytest.mark.parametrize("key,value,message", [
    ("Kvff", "-0.001", "axes.X.pid.Kvff: must be >= 0, got -0.001"),
    ("Kaff", "-1", "axes.X.pid.Kaff: must be >= 0, got -1"),
    ("Kvff", ".nan", "axes.X.pid.Kvff: must be finite"),
    ("Kaff", ".inf", "axes.X.pid.Kaff: must be finite"),
    ("Kvff", "fast", "axes.X.pid.Kvff: expected a number"),
])
def test_bad_feedforward_gains_are_refused_with_their_line(key, value, message):
    text = _machine().replace(f"{key}: 0.0", f"{key}: {value}", 1)
    with pytest.raises(InputError) as exc:
        parse_machine(text, "m.yaml")
    assert exc.value.line == 6 and message in exc.value.message


def test_no_feedforward_is_the_thesis_loop_exactly():
    m0 = parse_machine(_machine().replace(", Kvff: 0.0, Kaff: 0.0", ""))
    m1 = parse_machine(_machine())
    assert m0.axis("X").num == m1.axis("X").num and m0.axis("X").den == m1.axis("X").den
    assert m1.warnings == ()


def test_over_compensation_warns_but_loads():
    m = parse_machine(_machine(1.2 * B / K, 1.5 * J / K), "m.yaml")
    assert len(m.warnings) == 4      # X and Y, both gains
    w = m.warnings[0]
    assert "axes.X.pid.Kvff" in w and "exceeds B/K" in w and "20.0%" in w
    assert any("axes.X.pid.Kaff" in w and "exceeds J/K" in w for w in m.warnings)
    assert m.axis("X").K[1] < 0      # the axis leads a ramp
    # within 1% of full compensation is what tuning gives: no warning
    assert parse_machine(_machine(1.005 * B / K, J / K)).warnings == ()


def test_bundled_feedforward_machine():
    m = load_machine(ROOT / "configs" / "thesis-5axis-ac-ff.yaml")
    ref = load_machine(ROOT / "configs" / "thesis-5axis-ac.yaml")
    assert m.warnings == ()
    for a, b in zip(m.axes, ref.axes):
        assert a.den == b.den and a.limits == b.limits and a.Kaff == 0.0
        # near B/K: K2 is a small fraction of the thesis loop's
        assert 0 <= a.K[1] < 0.01 * b.K[1]


def test_validate_and_inspect_show_the_gains(tmp_path):
    path = tmp_path / "ff.yaml"
    path.write_text(_machine(1.2 * B / K, 0.0005), encoding="utf-8")
    r = CliRunner().invoke(main, ["validate", str(path), "--json"])
    assert r.exit_code == 0, r.output
    info = json.loads(r.stdout)
    x = info["axes"][0]
    assert x["Kvff"] == pytest.approx(1.2 * B / K) and x["Kaff"] == 0.0005
    assert any("Kvff" in w for w in info["warnings"])
    assert "warning" in r.stderr and "exceeds B/K" in r.stderr
    r = CliRunner().invoke(main, ["validate", str(path)])
    assert "Kvff" in r.stdout and "Kaff" in r.stdout   # the tables go to stdout
    r = CliRunner().invoke(main, ["inspect", str(ROOT / "samples" / "planar_corners.ngc"), "-m", str(path),
                                  "--json"])
    assert r.exit_code == 0, r.output
    rep = json.loads(r.stdout)
    assert rep["axes"]["X"]["Kvff"] == pytest.approx(1.2 * B / K) and rep["axes"]["Y"]["Kaff"] == 0.0005
    assert any("exceeds B/K" in w for w in rep["warnings"])
    # without feed-forward the validate table keeps its columns
    r = CliRunner().invoke(main, ["validate", str(ROOT / "configs" / "thesis-5axis-ac.yaml")])
    assert r.exit_code == 0 and "Kvff" not in r.stdout


def test_planar_run_with_acceleration_feedforward_predicts_the_simulation(tmp_path):
    # end to end with a proper (num and den of equal degree) G: the response model along the
    # optimizer's time law against the ZOH simulation of the written schedule
    from feedopt.pipeline import RunOptions, compute

    text = (ROOT / "configs" / "thesis-2axis.yaml").read_text(encoding="utf-8")
    for old, ff in (("Kd: 0.3}", "Kd: 0.3, Kvff: 0.0047, Kaff: 0.0007}"),
                    ("Kd: 0.3670}", "Kd: 0.3670, Kvff: 0.009, Kaff: 0.00086}")):
        assert text.count(old) == 1
        text = text.replace(old, ff)
    path = tmp_path / "ff.yaml"
    path.write_text(text, encoding="utf-8")
    m = load_machine(path)
    assert all(len(a.num) == len(a.den) for a in m.axes)
    res = compute(ROOT / "samples" / "planar_corners.ngc", path, RunOptions(contour_model="series"))
    v, p = res.summary["verified"], res.summary["predicted"]
    assert v["ok"] and v["rounds"] == 0
    assert p["max_contour_position_mm"] == pytest.approx(v["max_contour_position_mm"], rel=0.01)
