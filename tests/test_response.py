"""The servo-response contour model (response.py): against a scipy.signal simulation of each
G(s), its sensitivities against finite differences, and against the servo simulation on the
blade, where the truncated K1..K3 series is several times off."""
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from scipy import signal

from feedopt import optimize as opt
from feedopt import slp
from feedopt.constraints import kinematic
from feedopt.feed import FeedSpline, feed_knots, feed_time_law
from feedopt.machine import load_machine
from feedopt.pipeline import RunOptions, compute, fit_segments, load
from feedopt.response import Response, _phi, axis_modes, linear_scan, modal_system
from feedopt.servo import pid_closed_loop
from feedopt.start import initial_feed
from feedopt.verify import verify_schedules

ROOT = Path(__file__).resolve().parents[1]
AC = ROOT / "configs" / "thesis-5axis-ac.yaml"
BLADE = ROOT / "samples" / "ac5_blade.csv"


def test_phi_functions_against_their_integrals():
    # phi_k(z) = int_0^1 e^{z(1-t)} t^(k-1)/(k-1)! dt, on both sides of the Taylor switch
    from math import factorial

    t = np.linspace(0.0, 1.0, 200001)
    for z in (-1e-6, -0.3, -0.49, -0.51, -2.0, -40.0, 0.2 + 0.4j):
        ph = _phi(np.array([z]))[:, 0]
        for k in range(1, 6):
            f = np.exp(z * (1 - t)) * t ** (k - 1) / factorial(k - 1)
            ref = np.trapezoid(f, t) if hasattr(np, "trapezoid") else np.trapz(f, t)
            assert abs(ph[k] - ref) <= 1e-9 * max(1.0, abs(ref)), (z, k)


def test_linear_scan_matches_the_recursion():
    rng = np.random.default_rng(1)
    p = np.array([-6.1, -180.0, -33.0])
    dt = rng.uniform(1e-4, 0.05, 3000)  # total decay far beyond one chunk
    b = rng.standard_normal((dt.size, 4, p.size))
    x = linear_scan(dt[:, None] * p, b, np.ones((4, p.size)))
    ref = np.ones((4, p.size))
    for i in range(dt.size):
        ref = np.exp(p * dt[i]) * ref + b[i]
        if i in (0, 999, dt.size - 1):
            assert np.allclose(x[i + 1], ref, rtol=1e-10, atol=1e-12)


def test_modes_reproduce_the_error_transfer_function():
    # H(s) s^2 = 1 - G(s) for plant + PID; residues against scipy.signal.freqs
    num, den = pid_closed_loop(6.57, 0.48, 1.59, 7.0e-3, 2.36e-2, 10.0, 50.0, 0.3)
    m = axis_modes(num, den)
    assert m.order == 2 and abs(m.static) < 1e-12
    w = np.logspace(-1, 4, 50)
    s = 1j * w
    H = (m.residues[None, :] / (s[:, None] - m.poles[None, :])).sum(axis=1)
    _, G = signal.freqs(num, den, worN=w)
    assert np.allclose(H * s ** 2, 1 - G, rtol=1e-9, atol=1e-12)


def _random_axes(rng, k):
    """Random smooth axis trajectories q(s) (sums of sines) with exact s-derivatives."""
    amp = rng.uniform(0.5, 5.0, (3, k)) * np.array([1, 1, 1, 0.02, 0.05])[None, :k]
    w = rng.uniform(0.05, 0.6, (3, k))
    ph = rng.uniform(0, 2 * np.pi, (3, k))

    def q(s, d=0):
        arg = w[None] * np.asarray(s)[:, None, None] + ph[None]
        return (amp[None] * w[None] ** d * np.sin(arg + d * np.pi / 2)).sum(axis=1)

    return q


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_response_against_scipy_simulation_of_each_loop(seed):
    """Tracking errors of every thesis loop along a random smooth motion from rest to rest,
    against scipy.signal.lsim of G(s) on a fine time grid: within 1e-4 of the peak error."""
    rng = np.random.default_rng(seed)
    machine = load_machine(AC)
    k = len(machine.axes)
    q = _random_axes(rng, k)
    L = 40.0
    knots = feed_knots(L, 1.0)
    n = knots.size - 6
    coef = rng.uniform(20.0, 60.0, n) ** 1.5 * np.sin(np.linspace(0, np.pi, n)) ** 0.3
    coef[0] = coef[-1] = 0.0
    feed = FeedSpline(knots, coef, L)
    # the optimizer's kind of grid: uniform, crowding toward the ends
    span = knots[6] - knots[5]
    ends = span * (np.arange(1, 16) / 16.0) ** 2
    s = np.unique(np.concatenate([np.linspace(0, L, 6 * (knots.size - 11) + 1), ends, L - ends]))
    sp = feed.spline
    h, h1, h2 = np.maximum(sp(s), 0.0), sp(s, 1), sp(s, 2)
    geom = SimpleNamespace(q1=q(s, 1), q2=q(s, 2), q3=q(s, 3))
    kin = kinematic(geom, h, h1, h2)
    resp = Response(modal_system(machine))
    x, _ = resp.states(s, h, h1, kin)
    e_model = resp.errors(x, kin, q(s), q(s[:1]))
    # reference: the commanded axes on a fine time grid through each continuous G(s)
    law = feed_time_law(feed, 5e-6)
    tt, ss = law.t_s[:-1], law.s_mm[:-1]  # lsim wants equal steps: drop the exact end sample
    qt = q(ss)
    t_at = np.interp(s, ss, tt)
    for j, ax in enumerate(machine.axes):
        u = qt[:, j] - qt[0, j]
        _, y, _ = signal.lsim((ax.num, ax.den), u, tt)
        e_ref = np.interp(t_at, tt, u - y)
        peak = np.abs(e_ref).max()
        assert np.abs(e_model[:, j] - e_ref).max() <= 1e-4 * peak, (ax.name, peak)


@pytest.fixture(scope="module")
def blade_problem():
    tp, m = load(BLADE, AC)
    seg = fit_segments(tp, m)[0]
    prob = opt.setup(seg.path, m, np.inf, None, seg.c_start, False)
    return prob, initial_feed(prob)


def test_window_sensitivities_against_finite_differences(blade_problem):
    prob, coef = blade_problem
    rng = np.random.default_rng(3)
    coef = coef * (1 + 0.1 * rng.standard_normal(coef.size))
    coef[0] = coef[-1] = 0.0
    assert prob.nonlocal_constraints
    # the first window, one inside, and the last (its end carries the overshoot after the stop)
    for lo in (0, prob.n_coef // 2, prob.n_coef - 60):
        hi = min(lo + 60, prob.n_coef)
        win = slp._Window(prob, lo, hi, coef)
        rs = [r for r in win.ratios(coef, jac=True) if r.jac is not None]
        assert {r.names[0] for r in rs} == {"contour_position", "contour_orientation"}
        if hi == prob.n_coef:
            assert win.at_end
        for c in (1, 17, 40, 58):
            # (a central difference's error: the step's square against round-off over the
            # step; at 1e-6 of the point the round-off reached the tolerance, at 1e-4 both
            # are some 1e-11 of the largest derivative)
            d = 1e-4 * coef[lo + c]
            cp, cm = coef.copy(), coef.copy()
            cp[lo + c] += d
            cm[lo + c] -= d
            for r in rs:
                vp = [x for x in win.ratios(cp) if x.names == r.names][0].value[:, 0]
                vm = [x for x in win.ratios(cm) if x.names == r.names][0].value[:, 0]
                fd = (vp - vm) / (2 * d)
                assert np.abs(fd - r.jac[:, c]).max() <= 1e-5 * np.abs(fd).max() + 1e-12, (r.names, lo, c)


def test_window_values_continue_the_whole_segment(blade_problem):
    # a window started from the state at its entry gives the whole segment's values
    prob, coef = blade_problem
    full = {r.names[0]: r.value[:, 0] for r in prob.ratios(coef) if r.names[0].startswith("contour")}
    win = slp._Window(prob, prob.n_coef // 3, prob.n_coef // 3 + 60, coef)
    for r in win.ratios(coef):
        if r.names[0] in full:
            assert np.allclose(r.value[:, 0], full[r.names[0]][win.g], rtol=1e-9, atol=1e-12)


def machine_limit(res):
    return res.machine.contour_position_mm * (1 + 1e-9)


def test_blade_response_model_agrees_with_the_simulation_where_the_series_does_not():
    """On the bundled blade's schedule the response model's predicted contour error is within
    10% of the servo simulation of that schedule; the truncated series, evaluated on the same
    feed, over-predicts it several-fold (MODEL.md section 3)."""
    from feedopt.machine import with_tracking_model

    res = compute(BLADE, AC, RunOptions(verify=False))
    ver = verify_schedules(res.machine, res.schedules)
    sim = ver.summary["max_contour_position_mm"]
    pred = res.summary["predicted"]["max_contour_position_mm"]
    assert abs(pred / sim - 1) <= 0.10, (pred, sim)
    assert pred <= machine_limit(res) and sim <= machine_limit(res)
    sc = res.schedules[0]
    path, machine, cap, spacing, c_start, programmed = sc.problem.setup_args
    series = opt.setup(path, with_tracking_model(machine, "series"), cap, spacing, c_start, programmed,
                       sc.problem.extra_s)
    assert np.array_equal(series.knots, sc.feed.knots)
    ratio = [r for r in series.ratios(sc.feed.coef) if r.names == ("contour_position",)][0]
    pred_series = float(ratio.value.max()) * machine.contour_position_mm
    assert pred_series / sim >= 3.0, (pred_series, sim)


def test_blocks_csv_carries_the_simulated_block_maxima(tmp_path):
    """blocks.csv gives, beside the model's prediction, the simulation's largest contour error
    in each block: their maximum is the summary's verified figure; without verification the
    cells are empty."""
    from feedopt.pipeline import run

    src = ROOT / "samples" / "planar_corners.csv"
    xy = ROOT / "configs" / "thesis-2axis.yaml"
    s = run(src, xy, tmp_path / "v", RunOptions())
    rows = (tmp_path / "v" / "planar_corners.blocks.csv").read_text().splitlines()
    head = rows[0].split(",")
    col = head.index("sim_contour_position_um")
    sim = np.array([float(r.split(",")[col]) for r in rows[1:]])
    assert sim.max() == pytest.approx(s["verified"]["max_contour_position_mm"] * 1000, rel=1e-3)
    pred = np.array([float(r.split(",")[head.index("contour_position_um")]) for r in rows[1:]])
    # the two-axis model is pessimistic at some corners and the guarantee loop relaxes it
    # there: a prediction over the limit comes with the reason
    assert pred.max() > 20.0
    assert any("relaxed the model's limit" in w for w in s["warnings"])
    run(src, xy, tmp_path / "n", RunOptions(verify=False))
    rows = (tmp_path / "n" / "planar_corners.blocks.csv").read_text().splitlines()
    assert {r.split(",")[col] for r in rows[1:]} == {""}


def test_tool_axis_turning_back_counts_its_lead_past_the_cusp(tmp_path):
    """Where the tool axis stops turning and turns back (C reverses), the loops' lead along
    the turn is not absorbed by the path: the simulation measures it, and so must the model.
    On a sweep whose azimuth reverses twice, the predicted orientation error is within 10% of
    the simulated one, and the cusps are where the orientation limit binds."""
    s = np.linspace(0, 40, 81)
    tilt, az = np.radians(20.0), 0.6 * np.sin(2 * np.pi * s / 40)
    O = np.c_[np.sin(tilt) * np.cos(az), np.sin(tilt) * np.sin(az), np.full_like(s, np.cos(tilt))]
    P = np.c_[s, 5 * np.sin(2 * np.pi * s / 80), np.zeros_like(s)]
    src = tmp_path / "cusp.csv"
    src.write_text("x,y,z,i,j,k\n" + "".join(",".join(f"{v:.6f}" for v in np.r_[p, o]) + "\n"
                                             for p, o in zip(P, O)))
    res = compute(src, AC, RunOptions(verify=False))
    ver = verify_schedules(res.machine, res.schedules)
    pred = res.summary["predicted"]["max_contour_orientation_rad"]
    sim = ver.summary["max_contour_orientation_rad"]
    assert abs(pred / sim - 1) <= 0.10, (pred, sim)
    sc = res.schedules[0]
    g = sc.problem.geom
    cusps = g.s[np.flatnonzero(np.einsum("ni,ni->n", g.turn[:-1], g.turn[1:]) < 0)]
    # the azimuth turns back where x = 10 and x = 30 (in tooltip arc length a little later)
    assert cusps.size == 2
    assert np.allclose(sc.segment.path.position(cusps)[0][:, 0], [10.0, 30.0], atol=0.05)
    ori = sc.predictions()["contour_orientation"]
    assert abs(g.s[np.argmax(ori)] - cusps[np.argmin(np.abs(cusps - g.s[np.argmax(ori)]))]) < 0.2


def test_axes_given_only_as_tracking_keep_the_series_inside_the_response_model(blade_problem):
    """An axis with no G(s) (only tracking K1..K3 in its file) is predicted by the series
    while the others respond; values and sensitivities stay exact for that mix."""
    import dataclasses

    prob0, _ = blade_problem
    m = prob0.machine
    axes = list(m.axes)
    axes[4] = dataclasses.replace(axes[4], num=None, den=None, K_from_file=True)
    mixed = dataclasses.replace(m, axes=tuple(axes))
    path, _, cap, spacing, c_start, programmed = prob0.setup_args
    prob = opt.setup(path, mixed, cap, spacing, c_start, programmed)
    resp = prob.nonlocal_constraints[0].response
    assert list(resp.sys.series) == [False, False, False, False, True]
    coef = initial_feed(prob)
    # the series axis's error is K1 v + K2 a + K3 j of its own motion, pointwise
    h, h1, h2 = prob.jet(coef)
    kin = kinematic(prob.geom, np.maximum(h, 0.0), h1, h2)
    x, _ = resp.states(prob.geom.s, np.maximum(h, 0.0), h1, kin)
    e = resp.errors(x, kin, prob.geom.q, prob.geom.q[0])
    K = m.axes[4].K
    assert np.allclose(e[:, 4], K[0] * kin.v[0][:, 4] + K[1] * kin.a[0][:, 4] + K[2] * kin.j[0][:, 4])
    win = slp._Window(prob, 40, 100, coef)
    for r in (r for r in win.ratios(coef, jac=True) if r.jac is not None):
        for c in (3, 30):
            d = 1e-6 * coef[40 + c]
            cp, cm = coef.copy(), coef.copy()
            cp[40 + c] += d
            cm[40 + c] -= d
            vp = [x for x in win.ratios(cp) if x.names == r.names][0].value[:, 0]
            vm = [x for x in win.ratios(cm) if x.names == r.names][0].value[:, 0]
            fd = (vp - vm) / (2 * d)
            assert np.abs(fd - r.jac[:, c]).max() <= 1e-5 * np.abs(fd).max(), (r.names, c)


def test_whole_segment_errors_in_pieces_equal_one_piece(monkeypatch):
    # a long segment's response runs in pieces of the grid, each from the last one's state
    import feedopt.constraints as C
    from feedopt.pipeline import RunOptions, compute

    ROOT_ = Path(__file__).resolve().parents[1]
    res = compute(ROOT_ / "samples" / "ac5_blade.csv", ROOT_ / "configs" / "thesis-5axis-ac.yaml",
                  RunOptions(verify=False))
    prob = res.schedules[0].problem
    coef = res.schedules[0].feed.coef
    whole = {r.names[0]: r.value.copy() for r in prob.ratios(coef) if r.names[0].startswith("contour")}
    monkeypatch.setattr(C, "STATE_CHUNK", 97)
    assert prob.geom.s.size > 5 * 97
    pieces = {r.names[0]: r.value for r in prob.ratios(coef) if r.names[0].startswith("contour")}
    assert set(whole) == {"contour_position", "contour_orientation"}
    for k in whole:
        np.testing.assert_allclose(pieces[k], whole[k], rtol=1e-9, atol=1e-12)


def test_a_grid_point_at_a_cusp_takes_the_direction_the_axis_arrived_in(tmp_path):
    """At a cusp of the tool-axis path the reference lies along the direction the axis
    arrived in, on both sides. A grid point that falls on the cusp has a turn rate of only
    what is left there (here a slow tilt drift, sideways), so its own O' direction would
    count pure lag along the turn as contour error. A lag along the turn is no contour error
    at the cusp's grid point (before: the full lag there)."""
    from feedopt.constraints import ResponseContour
    from feedopt.geometry import grid_geometry

    s = np.linspace(0, 40, 81)
    tilt, az = np.radians(20.0) + 2e-5 * s, 0.6 * np.sin(2 * np.pi * s / 40)
    O = np.c_[np.sin(tilt) * np.cos(az), np.sin(tilt) * np.sin(az), np.cos(tilt)]
    P = np.c_[s, 5 * np.sin(2 * np.pi * s / 80), np.zeros_like(s)]
    src = tmp_path / "cusp.csv"
    src.write_text("x,y,z,i,j,k\n" + "".join(",".join(f"{v:.9f}" for v in np.r_[p, o]) + "\n"
                                             for p, o in zip(P, O)))
    res = compute(src, AC, RunOptions(verify=False))
    path, m = res.schedules[0].segment.path, res.machine
    # the first cusp: where the turn rate is least near x = 10
    fine = np.linspace(8.0, 12.0, 40001)
    s_c = fine[np.argmin(np.linalg.norm(path.orientation(fine)[1], axis=1))]
    grid = s_c + np.array([-0.3, -0.2, -0.1, 0.0, 0.1, 0.2, 0.3])
    g = grid_geometry(path, m, grid, np.full(grid.size, np.inf))
    rate = np.linalg.norm(path.orientation(grid)[1], axis=1)
    assert rate[3] > 1e-6 and rate[3] < 0.1 * min(rate[2], rate[4])  # not still, but a dip
    u = g.turn[2]
    assert abs(g.turn[3] @ u) > 0.999
    # axis errors whose tool-axis part is a pure lag of 0.5 mrad along u (command - actual = +u)
    E = np.tile(0.5e-3 * u, (grid.size, 1))
    e = np.einsum("nki,ni->nk", np.linalg.pinv(g.JO), E)
    c = ResponseContour("orientation", m, None)
    eps = c.normal(g, e)[0]
    assert eps[3] < 0.02 * 0.5e-3, eps
    # and what the cusp's point predicts is in line with its neighbours'
    assert eps[3] <= max(eps[2], eps[4]), eps


def test_a_lag_along_a_bending_path_is_off_it_by_half_the_lag_squared_times_the_curvature(tmp_path):
    """The reference bends away from its tangent: an actual tooltip (tool axis) lagging by
    ell along the tangent lies ell^2 / (2 R) off a circle of radius R, with no normal error
    at all. The model's contour errors of a pure lag, against the exact distances: to the
    circle of radius 5 mm (tooltip), and the angle to a small circle of 3 deg (tool axis,
    geodesic curvature cot 3 deg = 19 /rad) found by a dense search."""
    from feedopt.constraints import ResponseContour
    from feedopt.geometry import grid_geometry

    R, rho = 5.0, np.radians(3.0)
    s = np.linspace(0.0, 20.0, 201)
    phi = s / R
    P = np.c_[R * np.cos(phi), R * np.sin(phi), np.zeros_like(s)]
    O = np.c_[np.sin(rho) * np.cos(phi), np.sin(rho) * np.sin(phi), np.full_like(s, np.cos(rho))]
    src = tmp_path / "circle.csv"
    src.write_text("x,y,z,i,j,k\n" + "".join(",".join(f"{v:.9f}" for v in np.r_[p, o]) + "\n"
                                             for p, o in zip(P, O)))
    res = compute(src, AC, RunOptions(verify=False))
    path, m = res.schedules[0].segment.path, res.machine
    # (the grid covers the path: a lag reaches behind each point)
    whole = np.linspace(0.0, path.length_mm, 801)
    inner = (whole > 5.0) & (whole < 15.0)
    grid = whole[inner]
    g = grid_geometry(path, m, whole, np.full(whole.size, np.inf)).subset(np.flatnonzero(inner))

    def contour(kind, E):
        J = g.JP if kind == "position" else g.JO
        e = np.einsum("nki,ni->nk", np.linalg.pinv(J), E)
        return ResponseContour(kind, m, None).normal(g, e)[0]

    ell = 0.05
    eps = contour("position", ell * g.tangent)
    np.testing.assert_allclose(eps, np.hypot(R, ell) - R, rtol=2e-3)
    # the angle from the lagging axis to the small circle, by a dense search of the circle
    ell_o = 2e-3
    eps_o = contour("orientation", ell_o * g.turn)
    Oc = path.orientation(grid)[0]
    Oa = Oc - ell_o * g.turn
    Oa /= np.linalg.norm(Oa, axis=1, keepdims=True)
    fine = np.linspace(0.0, 20.0, 400001)
    Of = path.orientation(fine)[0]
    Of /= np.linalg.norm(Of, axis=1, keepdims=True)
    exact = np.array([np.arccos(np.clip((Of @ a).max(), -1.0, 1.0)) for a in Oa])
    assert 0.5 * ell_o ** 2 / np.tan(rho) == pytest.approx(exact.mean(), rel=0.02)
    np.testing.assert_allclose(eps_o, exact, rtol=0.02)


def test_grid_geometry_in_pieces_is_the_geometry_at_once(tmp_path, monkeypatch):
    """The grid geometry is built in pieces of GEOM_CHUNK points (bounded memory on long
    paths); on a helix whose C axis turns twice, pieces of 97 points give the same arrays as
    one piece, C included (each piece continues the last one's C)."""
    from dataclasses import fields

    from feedopt import geometry as cons

    t = np.linspace(0.0, 4 * np.pi, 301)
    P = np.c_[30 * np.cos(t), 30 * np.sin(t), 0.5 * t]
    tilt = np.radians(20.0)
    O = np.c_[np.sin(tilt) * np.cos(t), np.sin(tilt) * np.sin(t), np.full_like(t, np.cos(tilt))]
    src = tmp_path / "helix.csv"
    src.write_text("x,y,z,i,j,k\n" + "".join(",".join(f"{v:.9f}" for v in np.r_[p, o]) + "\n"
                                             for p, o in zip(P, O)))
    res = compute(src, AC, RunOptions(verify=False))
    sc = res.schedules[0]
    g = sc.problem.geom
    whole = cons.grid_geometry(sc.segment.path, res.machine, g.s, g.feed_cap_mm_s, c_start=sc.segment.c_start)
    assert np.ptp(whole.q[:, -1]) > 3 * np.pi   # C turns twice
    monkeypatch.setattr(cons, "GEOM_CHUNK", 97)
    parts = cons.grid_geometry(sc.segment.path, res.machine, g.s, g.feed_cap_mm_s, c_start=sc.segment.c_start)
    for f in fields(whole):
        a, b = getattr(whole, f.name), getattr(parts, f.name)
        for x, y in (zip(a, b) if isinstance(a, tuple) else [(a, b)]):
            np.testing.assert_allclose(y, x, rtol=0, atol=1e-12, err_msg=f.name)


def test_the_cusp_term_reaches_only_as_far_as_the_path_behind_the_cusp_lies_behind_it():
    """A tool-axis path that runs along u to a cusp, turns back and curves round a circle
    (radius r) comes level with the cusp again along u after half a turn: O . u there equals
    the cusp's, although the path is 2r away from it. An axis lagging along the path there
    is on it to second order; a cusp term would count the whole lag as a lead past the cusp.
    Near the cusp (the tangent turned by less than CUSP_REACH_RAD) the term stands behind the
    cusp by exactly (O - O_c) . u = -r sin(phi); past that there is none."""
    from feedopt.geometry import CUSP_REACH_RAD, orientation_cusps

    r = 0.2
    s = np.linspace(0.0, 1.0 + 1.5 * np.pi * r, 1201)
    phi = np.maximum(s - 1.0, 0.0) / r
    before = s <= 1.0
    O = np.where(before[:, None], np.c_[s, 0 * s, 1 + 0 * s],
                 np.c_[1.0 - r * np.sin(phi), r * (1.0 - np.cos(phi)), 1 + 0 * s])
    O1 = np.where(before[:, None], np.c_[1 + 0 * s, 0 * s, 0 * s],
                  np.c_[-np.cos(phi), np.sin(phi), 0 * s])
    turn = O1 / np.linalg.norm(O1, axis=1)[:, None]
    u, off = orientation_cusps(s, O, O1, turn)
    # the cusp (at s = 1, O = (1, 0, 1)) arrived along +x
    near = ~before & (phi <= CUSP_REACH_RAD - 0.01)
    far = ~before & (phi > CUSP_REACH_RAD + 0.01)
    assert np.allclose(u[near], [1.0, 0.0, 0.0])
    # (the reversal here is abrupt, O' jumps: the cusp is placed within the grid interval it
    # falls in; a CAM path's O' passes through zero, which locates it on a line)
    tol = s[1] - s[0]
    assert np.allclose(off[near], -r * np.sin(phi[near]), atol=tol)
    # behind it on the way in, by the distance still to go
    assert np.allclose(off[before & (s > 0.6)], s[before & (s > 0.6)] - 1.0, atol=tol)
    # half a turn round the circle O . u is back at the cusp's: no term there or anywhere past
    assert np.all(u[far] == 0.0) and np.all(off[far] == 0.0)
    assert np.any(far & (phi > np.pi))
