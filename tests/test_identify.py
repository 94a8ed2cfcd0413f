"""Servo identification: K1..K3 and G(s) from logs, the identified machine file, the excitation program.

The log is simulated here with scipy.signal (ZOH + lfilter of the thesis X axis's G(s)) from the
excitation feedopt writes; the models are judged by how well they predict the tracking error of
a different trajectory (S-curve moves and a burst of sines), as the closing note of issue 6 asks.
"""
import json
import re
from pathlib import Path

import numpy as np
import pytest
import yaml
from click.testing import CliRunner
from scipy import signal

from feedopt import excitation as exm
from feedopt import identify as idf
from feedopt.cli import main
from feedopt.errors import InputError
from feedopt.machine import load_machine, parse_machine

ROOT = Path(__file__).resolve().parents[1]
AC = ROOT / "configs" / "thesis-5axis-ac.yaml"
BASE = AC.read_text()
DT = 1e-3      # log sample period [s]
NOISE = 1e-3   # 1 um measurement noise on y

# Measured (this repository, thesis X axis, 10 s excitation at 1 ms): RMS prediction error /
# RMS tracking error on the validation trajectory is 0.52 for the least-squares K1..K3 (0.30 is
# the best any K1..K3 achieves on that trajectory: the series is structurally poor, MODEL.md
# section 3), 4e-9 (noise-free) and 3.3e-4 (1 um noise) for the fitted G(s), and 2.07 for the
# Maclaurin K1..K3 of the plant model. The thresholds leave margin above these.
SERIES_RATIO_MAX = 0.7
TF_RATIO_MAX = {0.0: 1e-4, NOISE: 5e-3}


def rms(x):
    return float(np.sqrt(np.mean(np.square(x))))


def zoh_response(num, den, r, dt=DT):
    numd, dend, _ = signal.cont2discrete((np.asarray(num), np.asarray(den)), dt, method="zoh")
    return signal.lfilter(np.ravel(numd), dend, r - r[0]) + r[0]


def septic(t, T, D):
    u = np.clip(t / T, 0.0, 1.0)
    return D * u ** 4 * (35 - 84 * u + 70 * u ** 2 - 20 * u ** 3)


@pytest.fixture(scope="module")
def machine():
    return load_machine(AC)


@pytest.fixture(scope="module")
def xlog(machine):
    """Excitation of X at the log rate, through the thesis X loop, with a 1 s rest at the end."""
    exc = exm.excitation(machine, axes=["X"], block_period_s=DT)
    r = np.r_[exc.q[:, 0], np.full(1000, exc.q[-1, 0])]
    t = np.arange(r.size) * DT
    ax = machine.axis("X")
    y = zoh_response(ax.num, ax.den, r)
    noisy = y + NOISE * np.random.default_rng(6).standard_normal(y.size)
    return t, r, {0.0: y, NOISE: noisy}


@pytest.fixture(scope="module")
def validation(machine):
    """A different trajectory: S-curve point-to-point moves, then a windowed burst of 3 + 11 Hz."""
    t = np.arange(0, 7.0, DT)
    r = septic(t, 0.35, 20.0) - septic(t - 1.5, 0.25, 12.0) + septic(t - 3.0, 0.5, -30.0)
    w = septic(t - 4.0, 0.3, 1.0) - septic(t - 5.2, 0.3, 1.0)
    r = r + w * (0.4 * np.sin(2 * np.pi * 3 * t) + 0.05 * np.sin(2 * np.pi * 11 * t))
    lim = machine.axis("X").limits
    for k, bound in ((1, lim.vmax), (2, lim.amax), (3, lim.jmax)):
        assert np.abs(np.diff(r, k) / DT ** k).max() < bound
    ax = machine.axis("X")
    return t, r, r - zoh_response(ax.num, ax.den, r)


# -- the models on the thesis X axis ---------------------------------------------------------------
@pytest.mark.parametrize("noise", [0.0, NOISE])
def test_transfer_function_matches_true_loop(machine, xlog, noise):
    t, r, ys = xlog
    ax = machine.axis("X")
    tf = idf.fit_transfer_function(t, r, ys[noise])
    # independent check of the frequency response, up to the -3 dB bandwidth
    w = np.logspace(-1, np.log10(ax.bandwidth_rad_s), 300)
    _, g_true = signal.freqs(ax.num, ax.den, w)
    _, g_fit = signal.freqs(tf.num, tf.den, w)
    err = np.abs(g_fit / g_true - 1).max()
    assert err < 0.02
    if noise == 0.0:
        assert err < 1e-6   # the ZOH loop is exactly an order-3 ARX model
    assert idf.frequency_match(tf.num, tf.den, ax.num, ax.den) == pytest.approx(
        np.abs(g_fit / g_true - 1)[w >= ax.bandwidth_rad_s / 1000].max(), rel=0.2, abs=1e-9)
    assert tf.num[-1] / tf.den[-1] == pytest.approx(1.0, abs=1e-9)
    assert np.sort(tf.poles.real) == pytest.approx(np.sort(np.roots(ax.den).real), rel=0.05)


@pytest.mark.parametrize("noise", [0.0, NOISE])
def test_prediction_of_another_trajectory(machine, xlog, validation, noise):
    t, r, ys = xlog
    tv, rv, ev = validation
    ax = machine.axis("X")
    y = ys[noise]
    fit = idf.fit_tracking(t, r, y)
    tf = idf.fit_transfer_function(t, r, y)
    series = rms(idf.predict_tracking(fit.K, tv, rv) - ev) / rms(ev)
    tfr = rms((rv - zoh_response(tf.num, tf.den, rv)) - ev) / rms(ev)
    maclaurin = rms(idf.predict_tracking(ax.K, tv, rv) - ev) / rms(ev)
    print(f"noise {noise * 1000:g} um: series {series:.4f}, tf {tfr:.3g}, plant Maclaurin {maclaurin:.3f}")
    assert series < SERIES_RATIO_MAX
    assert tfr < TF_RATIO_MAX[noise]
    assert maclaurin > 1.0 > series   # the Maclaurin K of the plant are worse than predicting 0
    assert fit.warning is None and fit.condition < 10
    assert 0.7 < fit.r2 < 0.99        # the series explains most, not all, of e
    assert np.all(fit.ci95 > 0)


def test_tracking_coefficients_recovered_exactly():
    """A log made from e = K1 r' + K2 r'' + K3 r''' with exact derivatives (jets) gives K back."""
    K = np.array([2.0e-3, 1.0e-4, -5.0e-6])
    t = np.arange(0, 10 + DT / 2, DT)
    x = exm.sweep_jet(t, 10.0, 0.5, 5.0, 5.0, (250.0, 2500.0, 50000.0))
    e = K @ x[1:]
    fit = idf.fit_tracking(t, x[0], x[0] - e)
    assert fit.K == pytest.approx(K, rel=2e-6)
    assert fit.r2 > 1 - 1e-12
    # the analytic reference: least squares on the exact derivatives is exact
    ref, *_ = np.linalg.lstsq(x[1:].T, e, rcond=None)
    assert ref == pytest.approx(K, rel=1e-9)


def test_poor_excitation_warns_condition():
    t = np.arange(0, 5, DT)
    r = np.sin(2 * np.pi * 2 * t)        # one frequency: r''' = -w^2 r', K1 and K3 inseparable
    y = r - 1e-3 * np.cos(2 * np.pi * 2 * t)
    fit = idf.fit_tracking(t, r, y)
    assert fit.condition > idf.CONDITION_WARN and "condition number" in fit.warning


def test_sweep_jet_limits_and_rest():
    lim = (250.0, 2500.0, 50000.0)
    t = np.linspace(0, 10, 20001)
    x = exm.sweep_jet(t, 10.0, 0.5, 50.0, 5.0, lim)
    for k in (1, 2, 3):
        assert np.abs(x[k]).max() <= 0.8 * lim[k - 1] * (1 + 1e-9)
        # the jet is consistent: derivatives integrate to the values
        assert np.gradient(x[k - 1], t) == pytest.approx(x[k], abs=1e-2 * np.abs(x[k]).max())
    assert np.abs(x[:, [0, -1]]).max() < 1e-12
    assert np.abs(x[0]).max() == pytest.approx(5.0, rel=0.01)


# -- CLI: identify -----------------------------------------------------------------------------------
def invoke(*args, env=None):
    return CliRunner().invoke(main, [str(a) for a in args], catch_exceptions=False, env=env)


def write_log(path, t, cols: dict, fmt="%.10g"):
    header = ",".join(["t"] + list(cols))
    np.savetxt(path, np.column_stack([t] + list(cols.values())), delimiter=",", header=header,
               comments="", fmt=fmt)
    return path


def test_identify_writes_machine_file(tmp_path, machine, xlog):
    t, r, ys = xlog
    log = write_log(tmp_path / "log.csv", t, {"X_ref": r, "X_act": ys[NOISE]})
    out = tmp_path / "identified.yaml"
    res = invoke("identify", log, "-m", AC, "-o", out, "--json")
    assert res.exit_code == 0, res.output
    rep = json.loads(res.stdout)
    x = rep["axes"]["X"]
    assert list(rep["axes"]) == ["X"] and rep["sample_period_s"] == pytest.approx(DT)
    assert x["model_K"] == pytest.approx(list(machine.axis("X").K))
    assert x["transfer_function"]["model_match"] < 0.02
    # the tables are the result without --json (stdout; --json replaces them)
    assert res.stdout.lstrip().startswith("{")  # the JSON alone, no table
    table = invoke("identify", log, "-m", AC, env={"COLUMNS": "80"})
    assert "K1" in table.stdout and "[s^2]" in table.stdout and "± 95%" in table.stdout
    # both tables fit 80 columns (headers on two lines: name, then unit)
    assert max(len(ln) for ln in table.stdout.splitlines()) <= 80
    text = out.read_text()
    assert text.startswith("# Identified by feedopt") and "log.csv" in text.splitlines()[0]
    m = load_machine(out)
    X = m.axis("X")
    assert X.K == tuple(x["K"])                                 # tracking overrides the plant's
    assert X.num == tuple(x["transfer_function"]["num"])        # closed_loop replaces plant + pid
    assert X.den == tuple(x["transfer_function"]["den"])
    assert X.gain == machine.axis("X").gain                     # plant + pid kept
    assert m.axis("Y") == machine.axis("Y")                     # other axes untouched
    assert m.servo_period_s == machine.servo_period_s and m.kinematics == machine.kinematics
    # round trip: the written file re-parses to the same machine; the same log gives the same file
    assert parse_machine(text, str(out)).axes == m.axes
    assert invoke("identify", log, "-m", AC, "-o", out, "-q").exit_code == 0
    assert out.read_text() == text
    assert not list(tmp_path.glob(".*.tmp"))


@pytest.mark.parametrize("model,has_tracking,has_closed_loop", [("series", True, False), ("tf", False, True)])
def test_identify_model_option(tmp_path, machine, xlog, model, has_tracking, has_closed_loop):
    t, r, ys = xlog
    log = write_log(tmp_path / "log.csv", t[:4000], {"X_ref": r[:4000], "X_act": ys[0.0][:4000]})
    out = tmp_path / "m.yaml"
    res = invoke("identify", log, "-m", AC, "-o", out, "--model", model, "-q")
    assert res.exit_code == 0, res.output
    assert res.output == ""
    node = yaml.safe_load(out.read_text())["axes"]["X"]
    assert ("tracking" in node) == has_tracking and ("closed_loop" in node) == has_closed_loop
    assert "plant" in node and "tracking" not in yaml.safe_load(out.read_text())["axes"]["Y"]
    m = load_machine(out)
    if model == "tf":
        assert m.axis("X").K != machine.axis("X").K and m.axis("X").num != machine.axis("X").num


def test_identify_rotary_axis_in_degrees(tmp_path, machine):
    exc = exm.excitation(machine, axes=["A"], block_period_s=DT, duration_s=4.0)
    r = exc.q[:, 3]
    ax = machine.axis("A")
    y = zoh_response(ax.num, ax.den, r)
    t = np.arange(r.size) * DT
    log = write_log(tmp_path / "a.csv", t, {"A_ref": np.degrees(r), "A_act": np.degrees(y)}, fmt="%.12g")
    res = invoke("identify", log, "-m", AC, "--json", "-q")
    assert res.exit_code == 0, res.output
    a = json.loads(res.stdout)["axes"]["A"]
    assert a["unit"] == "rad" and a["transfer_function"]["model_match"] < 0.02
    deg = invoke("identify", log, "-m", AC, "--json", "-q", "--rotary-unit", "rad")
    b = json.loads(deg.stdout)["axes"]["A"]
    assert b["K"] == pytest.approx(a["K"], rel=1e-6)   # ratios do not depend on the unit
    assert b["rms_residual"] == pytest.approx(np.degrees(a["rms_residual"]), rel=1e-6)


def _short_log(tmp_path, n=400, name="bad.csv"):
    t = np.arange(n) * DT
    r = septic(t, n * DT, 3.0)
    return t, r, tmp_path / name


def _one_line_error(res, path, line=None):
    assert res.exit_code == 1, res.output
    msg = res.output.strip()
    assert len(msg.splitlines()) == 1 and msg.startswith("feedopt: error: ")
    assert str(path) in msg
    if line is not None:
        assert f"{path}:{line}:" in msg
    return msg


def test_bad_logs_exit_1_with_file_and_line(tmp_path):
    t, r, p = _short_log(tmp_path)
    y = r - 1e-3
    # missing column: named, on the header line
    write_log(p, t, {"X_ref": r, "Y_act": y})
    msg = _one_line_error(invoke("identify", p, "-m", AC, "--axes", "X"), p, 1)
    assert "X_act" in msg
    # non-numeric cell: its line and column
    write_log(p, t, {"X_ref": r, "X_act": y})
    lines = p.read_text().splitlines()
    lines[57] = lines[57].rsplit(",", 1)[0] + ",abc"
    p.write_text("\n".join(lines) + "\n")
    msg = _one_line_error(invoke("identify", p, "-m", AC), p, 58)
    assert "column 3 (X_act)" in msg and "'abc'" in msg
    # NaN
    lines[57] = lines[57].rsplit(",", 1)[0] + ",nan"
    p.write_text("\n".join(lines) + "\n")
    assert "finite" in _one_line_error(invoke("identify", p, "-m", AC), p, 58)
    # non-monotone time
    tb = t.copy()
    tb[100] = tb[98]
    write_log(p, tb, {"X_ref": r, "X_act": y})
    msg = _one_line_error(invoke("identify", p, "-m", AC), p, 102)
    assert "does not increase" in msg and "column 1 (t)" in msg
    # non-uniform time (a dropped sample)
    write_log(p, np.r_[t[:200], t[201:] + 0.0], {"X_ref": np.r_[r[:200], r[201:]], "X_act": np.r_[y[:200], y[201:]]})
    assert "uniform" in _one_line_error(invoke("identify", p, "-m", AC), p, 202)
    # constant reference
    write_log(p, t, {"X_ref": np.full(t.size, 2.5), "X_act": np.full(t.size, 2.5)})
    msg = _one_line_error(invoke("identify", p, "-m", AC), p, 1)
    assert "constant" in msg and "X_ref" in msg
    # too short
    t2, r2, p2 = _short_log(tmp_path, n=50, name="short.csv")
    write_log(p2, t2, {"X_ref": r2, "X_act": r2})
    assert "at least" in _one_line_error(invoke("identify", p2, "-m", AC), p2)
    # a row with too few fields, no time column, no axis columns, missing file
    write_log(p, t, {"X_ref": r, "X_act": y})
    lines = p.read_text().splitlines()
    lines[10] = lines[10].rsplit(",", 1)[0]
    p.write_text("\n".join(lines) + "\n")
    assert "field" in _one_line_error(invoke("identify", p, "-m", AC), p, 11)
    assert "--time-column" in _one_line_error(invoke("identify", p, "-m", AC, "--time-column", "time"), p, 1)
    assert "'X.cmd'" in _one_line_error(invoke("identify", p, "-m", AC, "--ref-suffix", ".cmd"), p, 1)
    assert "no axis columns" in _one_line_error(invoke("identify", p, "-m", AC, "--ref-suffix", ".cmd",
                                                       "--act-suffix", ".fb"), p, 1)
    assert "not found" in _one_line_error(invoke("identify", tmp_path / "none.csv", "-m", AC), tmp_path / "none.csv")
    # an axis the machine does not have, and usage errors
    assert invoke("identify", p, "-m", AC, "--axes", "Q").exit_code == 1
    assert invoke("identify", p, "-m", AC, "--model", "cubic").exit_code == 2
    assert invoke("identify", p).exit_code == 2
    assert not list(tmp_path.glob("*.yaml"))


@pytest.mark.parametrize("cmd", ["identify", "excite"])
def test_help_has_example(cmd):
    res = invoke(cmd, "--help")
    assert res.exit_code == 0 and "Example" in res.output and f"feedopt {cmd}" in res.output


# -- machine file: closed_loop and tracking ----------------------------------------------------------
def _edit(old, new, text=BASE):
    assert old in text
    return text.replace(old, new, 1)


X_PID = "    pid: {Kp: 10, Ki: 50, Kd: 0.3}\n"


def _with(extra):
    return _edit(X_PID, X_PID + extra)


def _line(text, needle):
    return next(i for i, ln in enumerate(text.splitlines(), 1) if needle in ln)


def test_machine_tracking_with_plant_overrides():
    m = parse_machine(_with("    tracking: {K1: 1.0e-3, K2: 2.0e-4, K3: -3.0e-6}\n"))
    X = m.axis("X")
    assert X.K == (1.0e-3, 2.0e-4, -3.0e-6)
    assert X.num == load_machine(AC).axis("X").num and X.bandwidth_rad_s == pytest.approx(244.2386, rel=1e-4)


def test_machine_closed_loop():
    cl = "    closed_loop: {num: [200.0, 7000.0, 35000.0], den: [1.0, 210.0, 7000.0, 35000.0]}\n"
    m = parse_machine(_with(cl))
    X = m.axis("X")
    assert X.num == (200.0, 7000.0, 35000.0) and X.den == (1.0, 210.0, 7000.0, 35000.0)
    # K from the Maclaurin series of the given G: Ge = (s^3 + 10 s^2) / den
    assert X.K == pytest.approx((0.0, 10 / 35000, 1 / 35000 - 10 * 7000 / 35000 ** 2))
    # closed_loop alone (no plant) is a complete servo model
    only = _edit("    plant: {Ka: 6.57, Kt: 0.48, rg: 1.59, J: 7.00e-3, B: 2.36e-2}   # A/V, Nm/A, mm/rad, kg m^2, kg m^2/s\n"
                 + X_PID, cl)
    Xo = parse_machine(only).axis("X")
    assert Xo.num == X.num and Xo.gain is None and Xo.K == X.K


@pytest.mark.parametrize("value,needle", [
    ("{num: 5, den: [1.0, 2.0]}", "list of numbers"),
    ("{num: [1.0, abc], den: [1.0, 1.0]}", "list of numbers"),
    ("{num: [1.0], den: [1.0, .nan]}", "finite"),
    ("{num: [1.0], den: [1.0, -1.0]}", "unstable"),
    ("{num: [2.0], den: [1.0, 1.0]}", "G(0)"),
    ("{num: [1.0, 1.0, 1.0], den: [1.0, 1.0]}", "proper"),
    ("{num: [1.0], den: [1.0]}", "degree 1"),
    ("{num: [1.0]}", "missing 'den'"),
    ("{num: [1.0], den: [1.0, 1.0], gain: 3}", "unknown key"),
])
def test_machine_bad_closed_loop_has_line(value, needle):
    text = _with(f"    closed_loop: {value}\n")
    with pytest.raises(InputError) as e:
        parse_machine(text, "m.yaml")
    msg = str(e.value)
    assert needle in msg and "axes.X.closed_loop" in msg
    assert msg.startswith(f"m.yaml:{_line(text, 'closed_loop')}:")


def test_machine_needs_some_servo_model():
    text = _edit("    plant: {Ka: 6.57, Kt: 0.48, rg: 1.59, J: 7.00e-3, B: 2.36e-2}   # A/V, Nm/A, mm/rad, kg m^2, kg m^2/s\n"
                 + X_PID, "")
    with pytest.raises(InputError, match="closed_loop"):
        parse_machine(text)


# -- excite ------------------------------------------------------------------------------------------
_WORD = re.compile(r"([XYZAC])(-?\d+\.\d+)")


def _parse_program(text, names):
    """Per G1 block: the modal axis values (NC units) and the block's duration [s] from G93 F."""
    pos = {}
    rows, dur = [], []
    for ln in text.splitlines():
        if ln.startswith("("):
            continue
        words = dict((a, float(v)) for a, v in _WORD.findall(ln))
        pos.update(words)
        f = re.search(r"F(\d+\.\d+)", ln)
        if f:
            assert "G93" in ln or dur, "feed blocks are inverse time"
            rows.append([pos[a] for a in names])
            dur.append(60.0 / float(f.group(1)))
    return np.array(rows), np.array(dur)


def test_excite_program_within_limits_and_band(tmp_path, machine):
    out, csv = tmp_path / "excite.nc", tmp_path / "excite.csv"
    res = invoke("excite", "-m", AC, "-o", out, "--csv", csv, "--axes", "X,A", "--duration-s", 6, "--json")
    assert res.exit_code == 0, res.output
    rep = json.loads(res.stdout)
    text = out.read_text()
    assert text.startswith("(feedopt") and "G21 G90" in text and "G93" in text and text.rstrip().endswith("M30")
    assert "X_ref, X_act, A_ref, A_act" in text and "CHECK BEFORE RUNNING" in text
    names = machine.axis_names
    data = np.loadtxt(csv, delimiter=",", skiprows=1)
    assert open(csv).readline().strip() == "t," + ",".join(f"{a}_ref" for a in names)
    t, Q = data[:, 0], data[:, 1:]
    dt = rep["block_period_s"]
    assert np.diff(t) == pytest.approx(np.full(t.size - 1, dt))
    # the program reproduces the CSV: each block ends on a CSV sample at the right time
    rows, dur = _parse_program(text, names)
    assert len(rows) == rep["blocks"]
    ends = np.rint(np.cumsum(dur) / dt).astype(int)
    assert np.cumsum(dur) == pytest.approx(ends * dt, abs=1e-6)
    assert rows == pytest.approx(Q[ends], abs=1e-6)
    assert np.all(Q[0] == 0.0) and np.all(Q[-1] == 0.0)
    # every axis within its limits (finite differences of the sampled trajectory, NC units -> mm, rad)
    for j, a in enumerate(names):
        ax = machine.axis(a)
        q = np.radians(Q[:, j]) if ax.rotary else Q[:, j]
        for k, bound in ((1, ax.limits.vmax), (2, ax.limits.amax), (3, ax.limits.jmax)):
            assert np.abs(np.diff(q, k) / dt ** k).max() <= 0.8 * bound * (1 + 1e-6)
    assert np.ptp(Q[:, names.index("Y")]) == 0 and np.ptp(Q[:, names.index("C")]) == 0
    # the frequency content covers the band: every octave of it carries a good share of the
    # energy of position, velocity, acceleration or jerk (whichever its limit makes largest there)
    for s in rep["sweeps"]:
        j = names.index(s["axis"])
        x = Q[int(round(s["t_start_s"] / dt)): int(round(s["t_end_s"] / dt)) + 1, j]
        f = np.fft.rfftfreq(x.size, dt)
        X = np.abs(np.fft.rfft(x - x.mean())) ** 2
        lows = s["f_min_hz"] * 2.0 ** np.arange(np.floor(np.log2(s["f_max_hz"] / s["f_min_hz"])))
        share = []
        for lo in lows:
            inside = (f >= lo) & (f < 2 * lo)
            per_k = [(X * (2 * np.pi * f) ** (2 * k))[inside].sum()
                     / max((X * (2 * np.pi * f) ** (2 * k))[(f >= l2) & (f < 2 * l2)].sum() for l2 in lows)
                     for k in range(4)]
            share.append(max(per_k))
        assert min(share) > 0.05, share
        assert X[f > 1.5 * s["f_max_hz"]].sum() < 1e-3 * X.sum()
        assert max(s["peak_ratio"].values()) <= 0.8 * (1 + 1e-6)
    # feedopt's own G-code reader accepts the program (linear axes: it refuses feed moves that
    # only turn the tool, which a rotary sweep on this table machine is)
    from feedopt.io.gcode import read_gcode

    res = invoke("excite", "-m", AC, "-o", out, "--axes", "X,Z", "--duration-s", 2, "--json", "-q")
    tp = read_gcode(out, machine.kinematics)
    # blocks of the chirp's smooth start and stop that move less than 1e-6 mm (one step of the
    # program's 6 decimals) are the same pose to the reader, which drops them with a warning
    dropped = sum(int(m.group(1)) for w in tp.warnings
                  for m in [re.search(r"dropped (\d+) consecutive duplicate", w)] if m)
    assert dropped < 0.01 * json.loads(res.stdout)["blocks"]
    assert tp.axes.shape[0] + dropped == json.loads(res.stdout)["blocks"] + 1
    assert np.abs(tp.axes[:, names.index("Y")]).max() == 0


def test_excite_respects_travel_and_start(tmp_path):
    text = _edit("    limits: {vmax: 250, amax: 2500, jmax: 50000}                      # mm/s, mm/s^2, mm/s^3\n",
                 "    limits: {vmax: 250, amax: 2500, jmax: 50000}\n    travel_mm: [-1.0, 100.0]\n")
    mpath = tmp_path / "m.yaml"
    mpath.write_text(text)
    m = load_machine(mpath)
    exc = exm.excitation(m, axes=["X"], duration_s=3.0, start={"X": 1.0})
    x = exc.q[:, 0]
    assert x.min() >= -1.0 and x.max() <= 3.0 and "amplitude reduced" in exc.warnings[0]
    out = tmp_path / "e.nc"
    res = invoke("excite", "-m", mpath, "-o", out, "--axes", "X", "--start", "X=-5")
    assert res.exit_code == 1 and "travel" in res.output and not out.exists()
    assert invoke("excite", "-m", mpath, "-o", out, "--start", "X:5").exit_code == 2
    assert invoke("excite", "-m", mpath, "-o", out, "--axes", "Q").exit_code == 1
    # rounding alone would break the jerk limit at a 0.1 ms block period
    res = invoke("excite", "-m", AC, "-o", out, "--axes", "X", "--block-period-s", "0.0001", "--duration-s", 2)
    assert res.exit_code == 1 and "rounding" in res.output and not out.exists()


def test_identify_warns_on_poor_excitation(tmp_path, machine):
    t = np.arange(0, 6, DT)
    r = np.sin(2 * np.pi * 2 * t)   # one frequency: neither model can be told from it
    ax = machine.axis("X")
    y = zoh_response(ax.num, ax.den, r) + NOISE * np.random.default_rng(1).standard_normal(t.size)
    log = write_log(tmp_path / "sine.csv", t, {"X_ref": r, "X_act": y})
    res = invoke("identify", log, "-m", AC, "--json")
    assert res.exit_code == 0, res.output
    assert "condition number" in res.stderr and "feedopt: warning: axis X" in res.stderr
    assert "did not settle" in res.stderr   # the G(s) fit wanders too (it is far off here)
    rep = json.loads(res.stdout)
    assert rep["axes"]["X"]["condition"] > idf.CONDITION_WARN
    quiet = invoke("identify", log, "-m", AC, "-q")
    assert quiet.exit_code == 0 and quiet.output == ""


def test_band_fitted_machine_predicts_better_than_maclaurin(machine, validation):
    # the machine's own G(s), fitted over the excitation band: on another trajectory its
    # series predicts the simulated tracking error far better than the Maclaurin series
    tv, rv, ev = validation
    fitted = idf.band_fitted_machine(machine)
    kx = fitted.axis("X").K
    assert kx != machine.axis("X").K
    err = rms(idf.predict_tracking(kx, tv, rv) - ev) / rms(ev)
    assert err < SERIES_RATIO_MAX
    assert rms(idf.predict_tracking(machine.axis("X").K, tv, rv) - ev) / rms(ev) > 3 * err
    # identified K given in the file are kept as they are
    import dataclasses

    given = dataclasses.replace(machine, axes=tuple(dataclasses.replace(a, K_from_file=True)
                                                    for a in machine.axes))
    assert idf.band_fitted_machine(given).axis("X").K == machine.axis("X").K


def test_run_with_fitted_tracking_model(tmp_path):
    xy = str(Path(__file__).resolve().parents[1] / "configs" / "thesis-2axis.yaml")
    sample = str(Path(__file__).resolve().parents[1] / "samples" / "planar_corners.csv")
    out = {}
    for model in ("maclaurin", "fitted"):
        r = invoke("run", sample, "-m", xy, "-o", tmp_path / model, "--tracking-model", model,
                   "--contour-model", "series", "--json", "-q")
        assert r.exit_code == 0, r.output
        out[model] = json.loads(r.stdout)
    assert out["fitted"]["tracking"]["model"] == "fitted"
    assert out["fitted"]["tracking"]["K"]["X"] != out["maclaurin"]["tracking"]["K"]["X"]
    # less pessimistic, and still within the limits on the servo simulation
    assert out["fitted"]["verified"]["ok"] and out["maclaurin"]["verified"]["ok"]
    assert out["fitted"]["cycle_time_s"] < out["maclaurin"]["cycle_time_s"]


def test_band_fitted_machine_with_travel_and_low_jerk():
    # B travels [-110, 0] deg and the jerk limits are low: the internal sweep has to start
    # inside the travel and must not be rounded like NC words
    m = load_machine(Path(__file__).resolve().parents[1] / "configs" / "linuxcnc-xyzbc-trt.yaml")
    fitted = idf.band_fitted_machine(m)
    for a, b in zip(m.axes, fitted.axes):
        assert a.K != b.K and b.K[1] > 0
