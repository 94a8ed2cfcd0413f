"""Path fitting against analytic curves: circle length and curvature, unit speed, derivatives."""
import numpy as np
import pytest

from feedopt import jets
from feedopt.path import corner_indices, fit_path, grade_points, polyline_deviation


def circle(n, r=10.0, turns=1.0, z=0.0):
    th = np.linspace(0, 2 * np.pi * turns, n + 1)
    return np.c_[r * np.cos(th), r * np.sin(th), np.full_like(th, z)]


@pytest.mark.parametrize("n,tol", [(120, None), (200, None), (200, 0.005)])
def test_closed_circle_length_and_radius(n, tol):
    # 200 points: chord sag 1.2 um, inside the default path tolerance, so no points are added
    path = fit_path(circle(n), tol_mm=tol)
    assert path.length_mm == pytest.approx(2 * np.pi * 10, rel=1e-6)
    s = np.linspace(0, path.length_mm, 5001)
    assert np.abs(path.radius_of_curvature(s) - 10).max() < 1e-4 * 10


def test_open_arc_length_and_radius():
    th = np.linspace(0, np.pi, 201)
    P = np.c_[10 * np.cos(th), 10 * np.sin(th), np.zeros_like(th)]
    path = fit_path(P)
    assert path.length_mm == pytest.approx(np.pi * 10, rel=1e-6)
    s = np.linspace(0, path.length_mm, 5001)
    assert np.abs(path.radius_of_curvature(s) - 10).max() < 1e-4 * 10


def test_parameter_is_arc_length():
    th = np.linspace(0, 4, 30)
    P = np.c_[40 * np.cos(th), 25 * np.sin(1.7 * th), 8 * th ** 2]
    path = fit_path(P, tol_mm=None)
    s = np.linspace(0, path.length_mm, 3001)
    J = path.position(s)
    assert np.abs(np.linalg.norm(J[1], axis=-1) - 1).max() < 1e-6
    # independent arc length: a dense polyline of the spline itself
    u = np.linspace(path.breaks_u[0], path.breaks_u[-1], 400001)
    X = path.pos(u)
    assert np.linalg.norm(np.diff(X, axis=0), axis=1).sum() == pytest.approx(path.length_mm, rel=1e-8)
    # the spline passes through the CL points at their arc lengths
    assert np.abs(path.position(path.s_cl_mm)[0] - P).max() < 1e-9


def test_arc_length_against_adaptive_quadrature_on_every_span():
    """s(u) inside each knot span against scipy's adaptive quadrature of the speed, on a
    path whose speed varies (long chords beside short ones, a kink), and s(breaks) against
    the cumulative span lengths."""
    from scipy.integrate import quad

    P = np.array([[0, 0, 0], [30, 0, 0], [30.5, 0.2, 0], [31, 1, 0.1], [31.2, 6, 0.5], [20, 25, 2],
                  [19.9, 25.1, 2.0], [5, 30, 4], [0, 31, 4.2]], dtype=float)
    path = fit_path(P, tol_mm=None)
    speed = lambda x: float(np.linalg.norm(path.pos(np.array([x]), 1)))
    rng = np.random.default_rng(3)
    for a, b, s_a in zip(path.breaks_u[:-1], path.breaks_u[1:], path.breaks_s[:-1]):
        u = np.sort(rng.uniform(a, b, 4))
        ref = s_a + np.array([quad(speed, a, x, epsabs=1e-13, epsrel=1e-13, limit=200)[0] for x in u])
        assert np.abs(path.arc_length(u) - ref).max() <= 1e-11 * max(1.0, path.length_mm)
    assert np.abs(path.arc_length(path.breaks_u) - path.breaks_s).max() <= 1e-12 * path.length_mm


def test_derivatives_by_finite_differences():
    th = np.linspace(0, 3, 40)
    P = np.c_[30 * np.cos(th), 20 * np.sin(2 * th), 5 * th]
    O = np.c_[0.3 * np.sin(th), 0.2 * np.cos(th), np.ones_like(th)]
    O /= np.linalg.norm(O, axis=1, keepdims=True)
    path = fit_path(P, O, tol_mm=None)
    s = np.linspace(1, path.length_mm - 1, 80)
    h = 1e-3
    for f in (path.position, path.orientation):
        J, Jp, Jm = f(s), f(s + h), f(s - h)
        for k in range(3):
            fd = (Jp[k] - Jm[k]) / (2 * h)
            assert np.abs(fd - J[k + 1]).max() < 1e-5 * np.abs(J[k + 1]).max()
    assert np.abs(np.linalg.norm(path.orientation(s)[0], axis=-1) - 1).max() < 1e-12
    assert np.abs(path.orientation(path.s_cl_mm)[0] - O).max() < 1e-9


def test_helix_curvature():
    # helix of radius a and pitch 2 pi b: curvature a / (a^2 + b^2)
    a, b = 8.0, 2.0
    t = np.linspace(0, 4 * np.pi, 300)
    P = np.c_[a * np.cos(t), a * np.sin(t), b * t]
    path = fit_path(P, tol_mm=None)
    s = np.linspace(2, path.length_mm - 2, 2000)
    assert np.abs(path.radius_of_curvature(s) - (a * a + b * b) / a).max() < 1e-4 * (a * a + b * b) / a
    assert path.length_mm == pytest.approx(4 * np.pi * np.hypot(a, b), rel=1e-6)


def test_two_points_is_a_line():
    path = fit_path(np.array([[0.0, 0, 0], [3.0, 4.0, 0]]))
    assert path.length_mm == pytest.approx(5.0)
    assert np.isinf(path.radius_of_curvature(np.array([2.5]))).all()


def test_grading_keeps_spline_on_long_lines():
    # a long CAM line meeting a densely sampled 0.5 mm arc
    th = np.linspace(-np.pi / 2, 0, 26)
    arc = np.c_[20 + 0.5 * np.cos(th), 0.5 + 0.5 * np.sin(th), np.zeros_like(th)]
    up = np.c_[np.full(5, 20.5), np.linspace(0.5, 20, 6)[1:], np.zeros(5)]
    P = np.vstack([[0.0, 0.0, 0.0], arc, up])
    graded = fit_path(P)
    raw = fit_path(P, grade=False)
    assert polyline_deviation(graded, P).max() < 2e-3
    assert polyline_deviation(raw, P).max() > 10 * polyline_deviation(graded, P).max()
    Q, _, orig = grade_points(P, None)
    assert np.array_equal(Q[orig], P)
    assert np.abs(graded.position(graded.s_cl_mm)[0] - P).max() < 1e-9


def test_corner_indices():
    P = np.array([[0, 0, 0], [1, 0, 0], [2, 0, 0], [2, 1, 0], [2.1, 2, 0], [2.2, 3, 0]], float)
    assert corner_indices(P, np.radians(20)).tolist() == [2]


def test_smoothing_spline_stays_within_tolerance():
    rng = np.random.default_rng(0)
    P = circle(300, turns=0.75) + rng.normal(scale=0.002, size=(301, 3)) * [1, 1, 0]
    smooth = fit_path(P, smoothing_mm=0.002)
    s = np.linspace(0, smooth.length_mm, 4000)
    r = np.linalg.norm(smooth.position(s)[0][:, :2], axis=1)
    assert np.abs(r - 10).max() < 0.004
    assert smooth.length_mm == pytest.approx(1.5 * np.pi * 10, rel=1e-3)


def test_jet_rules():
    x = np.linspace(0.1, 0.9, 7)
    # x(s) = s^2 jets: (s^2, 2s, 2, 0)
    X = np.stack([x ** 2, 2 * x, 2 * np.ones_like(x), 0 * x])
    y = jets.sin(X)
    # d^3/ds^3 sin(s^2) = -8 s^3 cos(s^2) - 12 s sin(s^2)
    assert np.allclose(y[3], -8 * x ** 3 * np.cos(x ** 2) - 12 * x * np.sin(x ** 2))
    z = jets.atan2(X, jets.constant(np.ones_like(x)))
    assert np.allclose(z[1], 2 * x / (1 + x ** 4))
    w = jets.arccos(jets.mul(X, jets.constant(np.full_like(x, 0.5))))
    assert np.allclose(w[1], -x / np.sqrt(1 - x ** 4 / 4))


@pytest.mark.parametrize("chord,angle_deg", [(10.0, 5.0), (15.0, 20.0), (0.5, 10.0)])
def test_kinked_polyline_within_tolerance(chord, angle_deg):
    # linear CAM output: straight chords meeting at kinks; the spline must round each kink
    # within the path tolerance instead of swinging wide of the programmed lines
    a = np.radians(angle_deg)
    k = np.arange(8)
    heading = a * (k // 2)  # turns at every other point
    P = np.vstack([[0.0, 0.0, 0.0], np.cumsum(np.c_[np.cos(heading), np.sin(heading), 0 * k] * chord, axis=0)])
    raw = fit_path(P, tol_mm=None)
    fitted = fit_path(P, tol_mm=0.005)
    assert polyline_deviation(raw, P).max() > 0.005
    assert polyline_deviation(fitted, P).max() <= 0.005
    assert np.abs(fitted.position(fitted.s_cl_mm)[0] - P).max() < 1e-9


def test_smooth_points_keep_the_curve_not_the_chords():
    # CAM points on an R20 arc, 1 mm apart: each chord's sagitta (6 um) is past the 5 um path
    # tolerance but is the surface's own bulge, so no points go on the chords and the spline
    # stays on the circle (within 0.1 um), curving evenly (radius within 0.1%)
    R, n = 20.0, 32
    th = np.linspace(0.0, np.pi / 2, n + 1)
    P = np.c_[R * np.cos(th), R * np.sin(th), np.zeros_like(th)]
    sag = (R * th[1]) ** 2 / (8 * R)
    assert 0.005 < sag < 0.008
    path = fit_path(P)
    assert path.s_fit_mm.size == P.shape[0]
    s = np.linspace(0.0, path.length_mm, 4001)
    r = np.linalg.norm(path.position(s)[0][:, :2], axis=1)
    assert np.abs(r - R).max() < 1e-4
    inner = s[(s > 2.0) & (s < path.length_mm - 2.0)]
    assert np.abs(path.radius_of_curvature(inner) / R - 1).max() < 1e-3
    dev = polyline_deviation(path, P)
    assert dev.max() == pytest.approx(sag, rel=0.05)
    # the allowance: 5 um plus 1.25 sagittas on the arc; a chord meeting a straight line keeps 5 um
    from feedopt.path import chord_allowance

    allow = chord_allowance(P, 0.005)
    np.testing.assert_allclose(allow, 0.005 + 1.25 * sag, rtol=1e-3)
    line = np.vstack([P, P[-1] + np.c_[-np.arange(1.0, 4.0), np.zeros(3), np.zeros(3)]])  # on along the tangent
    assert chord_allowance(line, 0.005)[-3:] == pytest.approx([0.005] * 3)


def _quantised_arc_with_tiny_blocks(tiny_every=5, tiny_mm=0.008, R=20.0, step_mm=0.5):
    """CAM-like output on an R20 arc with a tilting tool: 1 um and 0.001 deg resolution, and
    after every ``tiny_every``-th point a block ``tiny_mm`` long (as posted programs have)."""
    th = np.arange(0.0, 1.2, step_mm / R)
    extra = th[tiny_every::tiny_every] + tiny_mm / R
    th = np.sort(np.concatenate([th, extra]))
    P = np.round(np.c_[R * np.cos(th), R * np.sin(th), 0.5 * th], 3)
    tilt = np.radians(np.round(np.degrees(0.3 * th), 3))
    O = np.c_[np.sin(tilt) * np.cos(th), np.sin(tilt) * np.sin(th), np.cos(tilt)]
    return P, O, np.isin(th, extra)


def test_tiny_blocks_are_not_fitted_through():
    # interpolating both ends of a block a few um long turns the 1 um resolution into a
    # spike in the third derivative (jerk); the fit drops such ends, holds every chord
    # (tiny ones included) to the tolerance, and gives the dropped points their arc length
    from feedopt import path as pathmod

    P, O, tiny = _quantised_arc_with_tiny_blocks()
    keep = pathmod.fit_mask(P, O, 0.005)
    np.testing.assert_array_equal(~keep, tiny)
    path = fit_path(P, O)
    ref = fit_path(P[~tiny], O[~tiny])          # the same arc without the tiny blocks
    s = np.linspace(0.0, path.length_mm, 20001)
    jerk = np.linalg.norm(path.position(s)[3], axis=1).max()
    jerk_o = np.linalg.norm(path.orientation(s)[3], axis=1).max()
    jerk_ref = np.linalg.norm(ref.position(s)[3], axis=1).max()
    jerk_o_ref = np.linalg.norm(ref.orientation(s)[3], axis=1).max()
    assert jerk < 1.5 * jerk_ref and jerk_o < 1.5 * jerk_o_ref
    assert (polyline_deviation(path, P) <= pathmod.chord_allowance(P, 0.005)).all()
    assert (np.diff(path.s_cl_mm) > 0).all()
    assert path.s_fit_mm[path.cl_index] == pytest.approx(path.s_cl_mm, abs=0)
    # a dropped point's arc length is its distance along the curve from the point before
    i = np.flatnonzero(tiny)
    assert np.abs(np.diff(path.s_cl_mm)[i - 1] - np.linalg.norm(P[i] - P[i - 1], axis=1)).max() < 1e-4
    assert np.abs(path.point(path.s_cl_mm[i]) - P[i]).max() < 0.0025
    # fitted through every point, the same data spike the jerk many times over
    raw = fit_path(P, O, tol_mm=None)
    assert np.linalg.norm(raw.position(s)[3], axis=1).max() > 10 * jerk_ref


def test_tiny_block_with_its_own_motion_is_kept():
    # a short block that turns the tool, or that leaves the line, is programmed motion
    P, O, tiny = _quantised_arc_with_tiny_blocks()
    from feedopt.path import fit_mask

    k = np.flatnonzero(tiny)
    turned = O.copy()
    turned[k[0]] = (O[k[0]] + [0.002, 0.0, 0.0]) / np.linalg.norm(O[k[0]] + [0.002, 0.0, 0.0])
    assert fit_mask(P, turned, 0.005)[k[0]] and not fit_mask(P, turned, 0.005)[k[1]]
    moved = P.copy()
    moved[k[1], 2] += 0.004
    assert fit_mask(moved, O, 0.005)[k[1]] and not fit_mask(moved, O, 0.005)[k[0]]
    # a path sampled as finely everywhere has no tiny blocks
    th = np.linspace(0.0, 0.05, 60)
    fine = np.c_[20 * np.cos(th), 20 * np.sin(th), 0 * th]
    assert fit_mask(fine, None, 0.005).all()
