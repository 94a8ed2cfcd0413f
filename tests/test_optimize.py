"""The optimizer against independent references: the jerk-limited S-curve on a line, the
contour-limited feed on a circle, feasibility on the grid, and the written trajectory
re-evaluated by finite differences."""
from pathlib import Path

import numpy as np
import pytest
from scipy import integrate

from feedopt.feed import FEED_DEGREE, FeedSpline, feed_knots, feed_time_law, scurve_ramp
from feedopt.machine import parse_machine
from feedopt.refine import REFINE_TOL, optimize_segment
from feedopt.schedule import feed_cap_function
from feedopt.path import fit_path
from feedopt.pipeline import RunOptions, run

ROOT = Path(__file__).resolve().parents[1]


def xyz_machine(K=(0.0, 0.0, 0.0), axis_limits=(1e4, 1e6, 1e9), tangential=(50, 2500, 50000),
                contour_mm=0.02):
    v, a, j = axis_limits
    axes = "\n".join(f"  {n}:\n    tracking: {{K1: {K[0]}, K2: {K[1]}, K3: {K[2]}}}\n"
                     f"    limits: {{vmax: {v}, amax: {a}, jmax: {j}}}" for n in "XYZ")
    tv, ta, tj = tangential
    return parse_machine(f"kinematics: xyz\nservo_period_s: 1.0e-4\naxes:\n{axes}\n"
                         f"tangential: {{vmax: {tv}, amax: {ta}, jmax: {tj}}}\n"
                         f"contour: {{position_mm: {contour_mm}}}\n")


def test_straight_line_approaches_scurve_time():
    m = xyz_machine()
    path = fit_path(np.c_[np.linspace(0, 100, 11), np.zeros(11), np.zeros(11)])
    feed, prob = optimize_segment(path, m, spacing_mm=2.0)
    tj, ta = scurve_ramp(50.0, 2500.0, 50000.0)
    t_opt = 100.0 / 50.0 + 2 * tj + ta  # the time-optimal jerk-limited profile
    T = feed_time_law(feed, m.servo_period_s).duration_s
    assert prob.max_ratio(feed.coef) <= 1.0
    assert t_opt <= T <= 1.03 * t_opt
    assert feed.feed(np.array([50.0]))[0] == pytest.approx(50.0, rel=0.02)


def test_circle_contour_limited_feed():
    # matched axes, K2 only: the steady contour error is K2 v^2 / R, so v = sqrt(eps R / K2)
    K2, R, eps = 1e-4, 10.0, 0.02
    m = xyz_machine(K=(0.0, K2, 0.0), contour_mm=eps)
    th = np.linspace(0, 1.5 * np.pi, 301)
    path = fit_path(np.c_[R * np.cos(th), R * np.sin(th), np.zeros_like(th)], tol_mm=None)
    feed, prob = optimize_segment(path, m)
    v_star = np.sqrt(eps * R / K2)
    mid = feed.feed(np.linspace(0.4, 0.6, 21) * path.length_mm)
    assert np.all(mid <= v_star * 1.001)
    assert mid.min() >= 0.97 * v_star
    assert prob.max_ratio(feed.coef) <= 1.0


def test_programmed_feed_caps():
    m = xyz_machine()
    path = fit_path(np.c_[np.linspace(0, 60, 7), np.zeros(7), np.zeros(7)])
    # the program's F600 then F2400; at the block boundary the slower block applies
    cap = feed_cap_function(np.array([0.0, 30.0, path.length_mm]), np.array([600.0, 2400.0]))
    feed, prob = optimize_segment(path, m, feed_cap_mm_s=cap, spacing_mm=1.0)
    # on the grid, the block edge among its points, the caps hold exactly; between its
    # points to the refinement's tolerance
    g = prob.geom.s
    assert np.any(g == 30.0)
    assert np.all(feed.feed(g) <= cap(g) * (1 + 1e-9))
    s = np.linspace(0, path.length_mm, 6001)
    assert np.all(feed.feed(s) <= cap(s) * (1 + REFINE_TOL))
    assert feed.feed(np.array([45.0]))[0] > 30.0


def test_programmed_feed_step_down_is_met_late():
    # F600 then F120 at s = 30: the jerk-limited fall from 10 to 2 mm/s takes
    # (10 + 2) / 2 * 2 sqrt(8 / 50000) = 0.15 mm, so the feed may stay near 10 mm/s until a
    # couple of knot spans (at most 0.5 mm each there) before the step; a cap imposed through
    # every control point's support would hold it to 2 mm/s from three spans out
    m = xyz_machine()
    path = fit_path(np.c_[np.linspace(0, 60, 7), np.zeros(7), np.zeros(7)])
    cap = feed_cap_function(np.array([0.0, 30.0, path.length_mm]), np.array([600.0, 120.0]))
    feed, prob = optimize_segment(path, m, feed_cap_mm_s=cap)
    inner = np.unique(prob.knots)
    assert np.diff(inner)[(inner[:-1] > 27.0) & (inner[:-1] < 32.0)].max() <= 0.5
    s = np.linspace(0, 60, 60001)
    assert np.all(feed.feed(s) <= cap(s) * (1 + 1e-9))
    assert feed.feed(np.array([29.0]))[0] > 8.0
    # against the time-optimal profile: S-curves 0 -> 10, 10 -> 2 (ending at s = 30), 2 -> 0
    t_up, d_up = 2 * np.sqrt(10 / 5e4), 10 * np.sqrt(10 / 5e4)
    t_mid, d_mid = 2 * np.sqrt(8 / 5e4), 6 * 2 * np.sqrt(8 / 5e4)
    t_end, d_end = 2 * np.sqrt(2 / 5e4), 2 * np.sqrt(2 / 5e4)
    t_opt = t_up + (30 - d_up - d_mid) / 10 + t_mid + (30 - d_end) / 2 + t_end
    assert t_opt <= feed_time_law(feed, m.servo_period_s).duration_s <= 1.03 * t_opt


def test_graded_knots_fine_at_a_sharp_bend_and_the_ends_coarse_between():
    # 100 mm, a quarter arc of R 0.3 mm, 100 mm: half the radius asks for 0.15 mm spans
    # (clipped to MIN_SPACING_MM), the tangential ramp (50 * 2500 / 50000 = 2.5 mm) for 1 mm
    # spans elsewhere; the fine spans reach one ramp to each side of the bend, the ends (ramps
    # from rest) are fine too, and no span is more than KNOT_GROWTH times its neighbour
    from feedopt import knots as kn
    from feedopt import optimize as opt

    R = 0.3
    th = np.linspace(0.0, np.pi / 2, 16)[1:-1]
    P = np.vstack([np.c_[np.linspace(-100.0, 0.0, 21), np.zeros(21)],
                   np.c_[R * np.sin(th), R - R * np.cos(th)],
                   np.c_[np.full(21, R), R + np.linspace(0.0, 100.0, 21)]])
    path = fit_path(np.c_[P, np.zeros(len(P))])
    m = xyz_machine()
    knots = kn.default_knots(path, m)
    inner = np.unique(knots)
    span, mid = np.diff(inner), 0.5 * (inner[1:] + inner[:-1])
    bend = (100.0, 100.0 + np.pi * R / 2)
    near = (mid > bend[0] - 2.5) & (mid < bend[1] + 2.5)
    assert span[near].max() <= kn.MIN_SPACING_MM * 1.02
    far = (np.abs(mid - 50.0) < 10.0) | (np.abs(mid - (path.length_mm - 50.0)) < 10.0)
    assert span[far] == pytest.approx(1.0, rel=0.02)
    # (a span grows within itself too: 10% per mm)
    assert span[0] <= kn.MIN_SPACING_MM * 1.1 and span[-1] <= kn.MIN_SPACING_MM * 1.1
    ratio = span[1:] / span[:-1]
    assert np.maximum(ratio, 1 / ratio).max() <= kn.KNOT_GROWTH * 1.03
    assert kn.default_spacing(path, m) == pytest.approx(kn.MIN_SPACING_MM)
    # a step of the programmed feed is a feature too; a given spacing stays uniform
    cap = feed_cap_function(np.array([0.0, 50.0, path.length_mm]), np.array([3000.0, 600.0]))
    inner_cap = np.unique(kn.default_knots(path, m, feed_cap_mm_s=cap))
    at_step = np.diff(inner_cap)[np.abs(0.5 * (inner_cap[1:] + inner_cap[:-1]) - 50.0) < 2.5]
    assert at_step.max() <= kn.MIN_SPACING_MM * 1.02
    assert np.ptp(np.diff(np.unique(opt.setup(path, m, spacing_mm=0.8).knots))) < 1e-9


@pytest.mark.parametrize("graded", [False, True])
def test_time_law_against_quadrature(graded):
    L = 20.0
    t = feed_knots(L, 1.0)
    if graded:  # spans from 1.6 mm at the ends to 0.4 mm in the middle (knots graded along s)
        x = np.linspace(-1.0, 1.0, t.size - 2 * FEED_DEGREE)
        t[FEED_DEGREE:-FEED_DEGREE] = L / 2 * (1 + np.sign(x) * (0.35 * np.abs(x) + 0.65 * x ** 2))
    c = np.full(t.size - 6, 120.0)
    c[0] = c[-1] = 0.0
    c[8] = 40.0
    fs = FeedSpline(t, c, L)
    law = feed_time_law(fs, 1e-4)
    sp = fs.spline
    # substitution s = u^3 near both ends removes the integrable singularity of h^(-2/3)
    f = lambda s: max(sp(s), 1e-300) ** (-2 / 3)  # noqa: E731
    ref = (integrate.quad(lambda u: f(u ** 3) * 3 * u * u, 0, 1)[0]
           + integrate.quad(f, 1, L - 1, limit=200)[0]
           + integrate.quad(lambda u: f(L - u ** 3) * 3 * u * u, 0, 1)[0])
    assert law.duration_s == pytest.approx(ref, rel=1e-7)
    v = np.diff(law.s_mm[:-1]) / 1e-4
    mid = 0.5 * (law.s_mm[1:-1] + law.s_mm[:-2])
    assert np.abs(v - fs.feed(mid)).max() < 1e-3 * fs.feed(mid).max()


@pytest.mark.parametrize("sample,machine", [("planar_corners.csv", "thesis-2axis.yaml"),
                                            ("ac5_blade.csv", "thesis-5axis-ac.yaml")])
def test_trajectory_finite_differences_match_reported_ratios(tmp_path, sample, machine):
    mfile = ROOT / "configs" / machine
    s = run(ROOT / "samples" / sample, mfile, tmp_path, RunOptions(trajectory=True))
    data = np.loadtxt(tmp_path / (Path(sample).stem + ".traj.csv"), delimiter=",", skiprows=1)
    from feedopt.machine import load_machine

    m = load_machine(mfile)
    dt = m.servo_period_s
    q = data[:-1, 3:]  # the last sample sits at the exact end time, off the grid
    fd = {"velocity": np.diff(q, axis=0) / dt, "acceleration": np.diff(q, 2, axis=0) / dt ** 2,
          "jerk": np.diff(q, 3, axis=0) / dt ** 3}
    for kind, field in (("velocity", "vmax"), ("acceleration", "amax"), ("jerk", "jmax")):
        ratio = float((np.abs(fd[kind]) / m.limit_array(field)).max())
        reported = s["predicted"]["max_ratio"][f"axis.{kind}"]
        assert ratio == pytest.approx(reported, rel=0.02, abs=0.005), kind
    header = (tmp_path / (Path(sample).stem + ".traj.csv")).read_text().splitlines()[0]
    assert header.startswith("t_s,s_mm,feed_mm_s,X_mm,Y_mm")
    assert np.allclose(np.diff(data[:-1, 0]), dt)


def _dense_worst(prob, coef, per_interval=10):
    """Largest ratio on a grid ten times finer than the problem's (evaluated afresh)."""
    from feedopt.constraints import evaluate
    from feedopt.geometry import grid_geometry
    from feedopt.feed import basis_matrices

    s0 = prob.geom.s
    s = np.unique((s0[:-1, None] + np.diff(s0)[:, None] * np.linspace(0, 1, per_interval + 1)).ravel())
    geom = grid_geometry(prob.path, prob.machine, s, np.full(s.shape, np.inf))
    h, h1, h2 = (M @ coef for M in basis_matrices(prob.knots, s))
    return max(float(np.abs(r.value).max()) for r in evaluate(prob.constraints, geom, np.maximum(h, 0), h1, h2))


def test_limits_hold_between_grid_points_after_refinement():
    from feedopt.io.csv import read_csv
    from feedopt.optimize import setup
    from feedopt.slp import solve
    from feedopt.start import initial_feed
    from feedopt.refine import refine
    from feedopt.pipeline import fit_segments
    from feedopt.machine import load_machine

    m = load_machine(ROOT / "configs" / "thesis-2axis.yaml")
    seg = fit_segments(read_csv(ROOT / "samples" / "planar_corners.csv"), m)[0]
    prob = setup(seg.path, m, programmed_feed=False)
    coef = solve(prob, initial_feed(prob))
    # on the grid the limits hold; between its points the axis jerk at the arcs' curvature
    # steps does not
    assert prob.max_ratio(coef) <= 1.0
    assert _dense_worst(prob, coef) > 1.003
    T = prob.time(coef)[0]
    prob2, coef2 = refine(prob, coef)
    assert prob2.max_ratio(coef2) <= 1.0
    assert _dense_worst(prob2, coef2) <= 1.003
    assert prob2.time(coef2)[0] <= 1.01 * T


def test_between_grid_check_in_pieces_finds_what_one_piece_finds(monkeypatch):
    # the check between the grid points runs in pieces of the grid, each piece's response
    # model from the grid's own state at its start: the same peaks as in one piece, and the
    # same ratios to the difference between the grid's time law and the denser one's (the
    # intervals' durations integrate the feed's Hermite interpolant between the points each
    # has: some 1e-6 of the state)
    import feedopt.refine as O
    from feedopt.pipeline import RunOptions, compute

    root = Path(__file__).resolve().parents[1]
    res = compute(root / "samples" / "ac5_blade.csv", root / "configs" / "thesis-5axis-ac.yaml",
                  RunOptions(verify=False))
    sc = res.schedules[0]
    prob, coef = sc.problem, sc.feed.coef.copy()
    coef[coef.size // 3] *= 1.3  # a bump the grid sees only in part
    monkeypatch.setattr(O, "BETWEEN_PIECE", 10 ** 9)
    (whole, one), m_whole = O.between_grid_peaks(prob, coef), prob.stats["_between_max"]
    monkeypatch.setattr(O, "BETWEEN_PIECE", 37)
    (pieces, many), m_pieces = O.between_grid_peaks(prob, coef), prob.stats["_between_max"]
    assert whole.size > 0 and np.array_equal(whole, pieces)
    assert m_pieces == pytest.approx(m_whole, rel=1e-5)
    # every interval, the pieces' first and last too (their geometry reaches past their ends)
    assert many.worst == pytest.approx(one.worst, rel=1e-5)


@pytest.mark.parametrize("family,degree", [("axis.velocity", 2 / 3), ("tangential.acceleration", 4 / 3),
                                           ("axis.jerk", 2.0), ("programmed_feed", 2 / 3),
                                           ("contour_position", 4 / 3)])
def test_linearised_rows_reach_the_limit_along_a_ray(family, degree):
    # scaling the feed spline by lambda scales the ratio by lambda^degree (h = f^(3/2): the
    # velocity by lambda^(2/3), the jerk, made of h'^2 and h h'', by lambda^2), so the step
    # to the limit along the ray is lambda* = r^(-1/degree); the LP's row for that ratio,
    # J d <= room with J = degree * r the derivative along the ray, allows exactly that step
    from feedopt.constraints import build_constraints
    from feedopt.machine import load_machine
    from feedopt.slp import _room

    cons = build_constraints(load_machine(ROOT / "configs" / "thesis-5axis-ac.yaml"))
    assert {c.family: c.degree for c in cons}[family] == pytest.approx(degree)
    r = np.array([0.2, 0.5, 0.9, 0.999])
    lam = 1.0 + _room(r, 1.0 / degree) / (degree * r)
    np.testing.assert_allclose(lam, r ** (-1.0 / degree), rtol=1e-12)
    # at the limit the row is the plain linearisation's
    assert _room(np.array([1.0]), 1.0 / degree)[0] == pytest.approx(0.0, abs=1e-15)


def _corner_program(path):
    """Two 20 mm lines meeting at a right angle, the tool tilt swinging: the corner is a
    segment end, and the second segment starts with a tight turn the feed dips into."""
    a = np.linspace(0, 20, 41)
    P = np.r_[np.c_[a, np.zeros_like(a), np.zeros_like(a)], np.c_[np.full(40, 20.0), a[1:], np.zeros(40)]]
    tilt = np.radians(15 + 5 * np.sin(np.arange(P.shape[0]) / 10))
    O = np.c_[np.sin(tilt), np.zeros_like(tilt), np.cos(tilt)]
    path.write_text("x,y,z,i,j,k\n" + "".join(",".join(f"{v:.6f}" for v in np.r_[p, o]) + "\n"
                                              for p, o in zip(P, O)))
    return path


def test_knots_split_by_time_keep_the_first_feed_and_shorten_the_cycle(tmp_path, monkeypatch):
    """Knots by time: where the first solve leaves more than SPLIT_FREE_SHARE of its time with
    no limit near binding, its slow spans there are split and solved again. The old knots
    stay, so the first feed is exactly a spline of the new ones (its values at 2,000 points to
    1e-9 of its peak); the second schedule is no slower and, as the simulation finds, has less
    free time, within every limit."""
    from scipy.sparse.linalg import spsolve

    from feedopt import knots as kn
    from feedopt import refine as opt
    from feedopt.feed import basis_matrices
    from feedopt.pipeline import compute

    src = _corner_program(tmp_path / "corner.csv")
    machine = ROOT / "configs" / "thesis-5axis-ac.yaml"
    monkeypatch.setattr(opt, "SPLIT_FREE_SHARE", 2.0)   # first solves only
    first = compute(src, machine, RunOptions())
    monkeypatch.undo()
    sc = first.schedules[1]
    prob, coef = sc.problem, sc.feed.coef
    _, _, share = opt.free_spans(prob, coef)
    assert share > opt.SPLIT_FREE_SHARE
    knots = opt.split_knots(prob, coef)
    old, new = np.unique(prob.knots), np.unique(knots)
    assert np.isin(old, new).all() and new.size > old.size
    assert np.diff(new).min() >= kn.MIN_SPLIT_MM * (1 - 1e-9)
    s = np.linspace(0.0, prob.path.length_mm, 2000)
    grid = np.unique(np.r_[s, prob.geom.s])
    B = basis_matrices(knots, grid)[0]
    c_new = spsolve((B.T @ B).tocsc(), B.T @ (basis_matrices(prob.knots, grid)[0] @ coef))
    h_old = basis_matrices(prob.knots, s)[0] @ coef
    assert np.abs(basis_matrices(knots, s)[0] @ c_new - h_old).max() <= 1e-9 * h_old.max()

    second = compute(src, machine, RunOptions())
    v1, v2 = first.summary["verified"], second.summary["verified"]
    assert v1["ok"] and v2["ok"] and v2["first_simulation_ok"]
    assert second.summary["cycle_time_s"] < first.summary["cycle_time_s"]
    assert v2["free_time_fraction"] < v1["free_time_fraction"] - 0.02
    assert second.schedules[1].problem.stats["split_spans"] == new.size - 1
    p2 = second.schedules[1].problem
    assert p2.max_ratio(second.schedules[1].feed.coef) <= 1.0 + 1e-9


def test_a_released_problem_is_rebuilt_the_same():
    # refine and the split re-solve free a problem's grid before building the next one, and
    # build it again where they keep it: the same grid, limits and time as first set up; and
    # the whole-grid jet (from the bands the problem keeps) is the spline's own value
    import feedopt.optimize as O
    from feedopt.pipeline import RunOptions, compute

    res = compute(ROOT / "samples" / "ac5_blade.csv", ROOT / "configs" / "thesis-5axis-ac.yaml",
                  RunOptions(verify=False))
    sc = res.schedules[0]
    prob, coef = sc.problem, sc.feed.coef
    s, worst, T = prob.geom.s.copy(), prob.pointwise_worst(coef), prob.time(coef)[0]
    h = prob.jet(coef)[0]
    np.testing.assert_allclose(h, sc.feed.spline(s), rtol=1e-12, atol=1e-9 * h.max())
    prob.release()
    assert prob.geom is None and prob.band == ()
    again = O.rebuilt(prob)
    assert again.stats is prob.stats and np.array_equal(again.geom.s, s)
    assert np.array_equal(again.pointwise_worst(coef), worst) and again.time(coef)[0] == T


def test_a_compacted_problem_makes_its_geometry_again_when_asked():
    # a run keeps of each problem's geometry only the grid and its limit scales; anything else
    # asked of it makes the whole geometry again: the same ratios, and the scales the guarantee
    # loop changes in place stay the arrays it holds
    from feedopt.optimize import GridGeometry
    from feedopt.pipeline import RunOptions, compute

    res = compute(ROOT / "samples" / "ac5_blade.csv", ROOT / "configs" / "thesis-5axis-ac.yaml",
                  RunOptions(verify=False))
    sc = res.schedules[0]
    prob, coef = sc.problem, sc.feed.coef
    assert not isinstance(prob.geom, GridGeometry)  # (compute compacts it)
    lean = prob.geom
    scale = lean.scale_position
    prob.expand()
    full_q = prob.geom.q.copy()
    worst = prob.pointwise_worst(coef)
    assert np.allclose(worst, np.max(np.column_stack(list(sc.predictions().values())), axis=1), rtol=1e-12)
    scale *= 0.5  # as the guarantee loop tightens a limit
    prob.compact()
    assert not isinstance(prob.geom, GridGeometry)
    assert np.array_equal(prob.geom.q, full_q)  # (asked: made again)
    assert isinstance(prob.geom, GridGeometry) and prob.geom.scale_position is scale
    halved = prob.pointwise_worst(coef)
    assert np.all(halved >= worst) and halved.max() > worst.max()


def test_lifted_start_is_feasible_faster_and_leads_the_slp_to_the_same_time():
    # the feasible start runs most of the blade at half its ratio budget; the lift raises it
    # towards LIFT_TARGET, feasible on the grid and on a grid ten times finer, and the SLP
    # from it ends where the SLP from the start does, in fewer LPs
    from feedopt import optimize as opt
    from feedopt import slp
    from feedopt.io.csv import read_csv
    from feedopt.machine import load_machine
    from feedopt.pipeline import fit_segments
    from feedopt.start import initial_feed, lift

    m = load_machine(ROOT / "configs" / "thesis-5axis-ac.yaml")
    seg = fit_segments(read_csv(ROOT / "samples" / "ac5_blade.csv"), m)[0]
    prob = opt.setup(seg.path, m, np.inf, None, seg.c_start, False)
    start = initial_feed(prob)
    up = lift(prob, start)
    assert prob.time(up)[0] < 0.7 * prob.time(start)[0]
    assert prob.max_ratio(up) <= 1.0 and _dense_worst(prob, up) <= 1.0
    assert np.median(prob.pointwise_worst(up)) >= 0.7 > np.median(prob.pointwise_worst(start))
    a = slp.solve(prob, start, sweeps=1)
    lp_start = prob.stats["lp"]
    b = slp.solve(prob, up, sweeps=1)
    assert prob.stats["lp"] - lp_start < lp_start
    assert prob.time(b)[0] == pytest.approx(prob.time(a)[0], rel=1e-3)
    assert prob.max_ratio(b) <= 1.0


def test_contour_feed_cap_against_every_rung_run_in_full():
    # The ladder of constant feeds stops once every point holds at two rungs in a row. Each
    # point's cap must still be what the whole ladder gives: every rung at or below it holds
    # the limit at that point, and the rung above it breaks it (or the cap is the input cap).
    from feedopt import constraints as C
    from feedopt import optimize as opt
    from feedopt.io.csv import read_csv
    from feedopt.machine import load_machine
    from feedopt.pipeline import fit_segments
    from feedopt.start import contour_feed_cap

    m = load_machine(ROOT / "configs" / "thesis-5axis-ac.yaml")
    seg = fit_segments(read_csv(ROOT / "samples" / "ac5_blade.csv"), m)[0]
    prob = opt.setup(seg.path, m, np.inf, None, seg.c_start, False)
    g = prob.geom
    cap_in = np.full(g.s.shape, m.tangential.vmax)
    cap = contour_feed_cap(prob, cap_in)
    pos, ori = [c for c in prob.constraints if isinstance(c, C.ResponseContour)]
    ladder = m.tangential.vmax * C.FEED_LADDER_RATIO ** np.arange(C.FEED_LADDER_STEPS)
    z = np.zeros(g.s.shape)
    eps = {pos: [], ori: []}
    for f in ladder:  # every rung, run along the whole segment
        e, _ = pos.segment_errors(g, np.full(g.s.shape, f ** 1.5), z, z)
        for c in eps:
            eps[c].append(c.normal(g, e)[0])
    held = np.all([np.array(v) <= c.limit for c, v in eps.items()], axis=0)
    assert not held[0].all() and held[-1].all()  # the ladder's stop is not at its first rung
    full = cap_in
    for c, v in eps.items():
        full = np.minimum(full, C._ladder_cap(ladder, np.array(v), c.limit, full))
    assert cap == pytest.approx(full, rel=1e-12)
    below = ladder[:, None] <= cap[None, :] * (1 + 1e-12)
    assert np.all(held[below])
    k = np.argmax(below, axis=0)             # the highest rung at or below each cap
    above = k - 1
    limited = (cap < cap_in) & (above >= 0)
    assert limited.any()
    assert not np.any(held[above[limited], np.flatnonzero(limited)])


def _hemisphere_problem():
    """The hemisphere's optimised problem (its whole geometry) and feed."""
    from feedopt.pipeline import RunOptions, compute

    res = compute(ROOT / "samples" / "ac5_hemisphere_head.csv", ROOT / "configs" / "demo-5axis-ac-head.yaml",
                  RunOptions(verify=False))
    prob = res.schedules[0].problem
    prob.expand()
    return prob, res.schedules[0].feed.coef.copy()


def test_between_grid_check_again_only_where_the_feed_changed(monkeypatch):
    # after peaks join the grid and the feed changes around them, the check looks again only
    # at that stretch and the loops' memory after it: there it finds what a check of the
    # whole segment finds, and after it the whole check differs by the memory's remainder
    import feedopt.refine as O
    from feedopt.optimize import setup

    prob, coef = _hemisphere_problem()
    monkeypatch.setattr(O, "BETWEEN_PIECE", 37)
    _, last = O.between_grid_peaks(prob, coef)
    j = coef.size // 5
    bumped = coef.copy()
    bumped[j - 1:j + 2] *= 1.3                       # the feed changed around one place
    s_new = 0.5 * (prob.geom.s[3 * j] + prob.geom.s[3 * j + 1])
    cand = setup(*prob.setup_args, np.concatenate([prob.extra_s, [s_new]]))
    stretches = O._changed(cand, bumped, last, O.REFINE_TOL)
    assert stretches is not None and len(stretches) == 1
    i0, i1, _ = stretches[0]
    n_int = cand.geom.s.size - 1
    assert 0 < i0 and i1 < n_int and i1 - i0 < 0.8 * n_int
    again, check = O.between_grid_peaks(cand, bumped, last=last)
    m_again = cand.stats["_between_max"]
    whole, full = O.between_grid_peaks(cand, bumped)
    assert whole.size > 0 and np.array_equal(again, whole)
    assert m_again == cand.stats["_between_max"]
    assert np.array_equal(check.worst[i0:i1], full.worst[i0:i1])
    assert np.array_equal(check.worst[:i0], full.worst[:i0])
    after = np.abs(check.worst[i1:] - full.worst[i1:])
    assert after.max() < 1e-3 * np.abs(check.worst[i0:i1] - last.worst[np.searchsorted(last.s, cand.geom.s[i0:i1])]).max()


def test_taper_lowers_a_violation_that_outlives_a_round_harder_and_wider(monkeypatch):
    # a dip two control points deep in the blade's optimal feed: the loops' response to its
    # flanks keeps the contour error above its limit, and lowering the same points deeper
    # round after round only sharpens the flanks; later rounds lower harder and wider
    import feedopt.refine as O
    from feedopt.pipeline import RunOptions, compute

    res = compute(ROOT / "samples" / "ac5_blade.csv", ROOT / "configs" / "thesis-5axis-ac.yaml",
                  RunOptions(verify=False))
    sc = res.schedules[0]
    prob, coef = sc.problem, sc.feed.coef.copy()
    k = int(0.7 * coef.size)
    coef[k] *= 0.5
    coef[k + 1] *= 1.1
    assert prob.max_ratio(coef) > 2.0
    out = O._taper_down(prob, coef, tapers=(4,))
    assert out is not None and prob.max_ratio(out) <= 1.0
    assert prob.time(out)[0] < 1.25 * prob.time(coef)[0]
    # the same points lowered by r^(-3/4) alone every round: a round makes it worse, and the
    # taper gives up (without that stop it is not feasible in eight rounds either)
    monkeypatch.setattr(O, "TAPER_HARDEN", 0.0)
    monkeypatch.setattr(O, "TAPER_WIDEN", 0)
    monkeypatch.setattr(O, "TAPER_FLOOR", 1.0)
    assert O._taper_down(prob, coef, tapers=(4,)) is None


def test_worst_since_evaluates_again_only_around_a_change(monkeypatch):
    # the largest ratio at every grid point, evaluated again only from the last kept state
    # before each changed stretch to six loop memories after it, is the whole evaluation's
    # (e^-30 of a change is left past that); and the whole one is every ratio's largest
    import feedopt.optimize as O

    prob, coef = _hemisphere_problem()
    # (small pieces and entries: the hemisphere's grid holds many of each)
    monkeypatch.setattr(O, "STATE_CHUNK", 97)
    monkeypatch.setattr(O, "ENTRY_EVERY", 16)
    n = prob.geom.s.size
    every = np.max(np.column_stack(list(prob.ratio_values(coef).values())), axis=1)
    np.testing.assert_allclose(prob.pointwise_worst(coef), every, rtol=1e-12, atol=0)
    seen = prob.worst_since(coef)
    rows = []
    inner = O.Problem._worst_rows

    def counted(self, c, a, b, x0):
        rows.append(b - a + 1)
        return inner(self, c, a, b, x0)

    monkeypatch.setattr(O.Problem, "_worst_rows", counted)
    bumped = coef.copy()
    for j in (coef.size // 10, 3 * coef.size // 4):
        bumped[j - 1:j + 2] *= 0.8                       # the feed lowered at two places
    again = prob.worst_since(bumped, seen)
    assert len(rows) == 2 and sum(rows) < 0.8 * n  # (two stretches, the rows between them kept)
    whole = np.max(np.column_stack(list(prob.ratio_values(bumped).values())), axis=1)
    assert np.abs(whole - seen[1]).max() > 1e-3                      # (the change shows)
    np.testing.assert_allclose(again[1], whole, rtol=1e-12, atol=0)
    assert prob.worst_since(bumped, again) is again                  # nothing changed since
