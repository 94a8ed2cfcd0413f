"""Constant-feed time law: limits hold by finite differences, distance and duration are exact."""
import numpy as np
import pytest

from feedopt.feed import constant_feed_law, ramp_distance, reachable_feed, scurve_ramp


@pytest.mark.parametrize("length", [100.0, 3.0, 0.2])
def test_scurve_limits_by_finite_differences(length):
    v, a, j, dt = 50.0, 2500.0, 50000.0, 1e-4
    law = constant_feed_law(length, v, a, j, dt)
    s = law.s_mm[:-1]  # the last sample is at the exact end time, not on the grid
    assert law.s_mm[-1] == pytest.approx(length, abs=1e-12)
    assert np.all(np.diff(law.s_mm) >= 0)
    vel = np.diff(s) / dt
    acc = np.diff(s, 2) / dt ** 2
    jerk = np.diff(s, 3) / dt ** 3
    assert vel.max() <= v * (1 + 1e-9)
    assert np.abs(acc).max() <= a * 1.001
    assert np.abs(jerk).max() <= j * 1.001
    assert law.feed_mm_s[0] == 0 and law.feed_mm_s[-1] == pytest.approx(0, abs=1e-6)


def test_duration_long_segment():
    # cruise time plus one ramp time (two half ramps at average speed v/2)
    v, a, j, L = 50.0, 2500.0, 50000.0, 100.0
    tj, ta = scurve_ramp(v, a, j)
    law = constant_feed_law(L, v, a, j, 1e-4)
    assert law.duration_s == pytest.approx(L / v + (2 * tj + ta), rel=1e-12)


def test_short_segment_lowers_feed():
    v = reachable_feed(0.2, 50.0, 2500.0, 50000.0)
    assert v < 50
    assert 2 * ramp_distance(v, 2500.0, 50000.0) == pytest.approx(0.2, rel=1e-9)


def test_ramp_cases():
    # jerk-limited only (v j < a^2) and with a constant-acceleration phase
    assert scurve_ramp(10.0, 2500.0, 50000.0) == (pytest.approx(np.sqrt(10 / 50000)), 0.0)
    tj, ta = scurve_ramp(200.0, 2500.0, 50000.0)
    assert tj == pytest.approx(0.05) and ta == pytest.approx(200 / 2500 - 0.05)


def test_time_law_keeps_what_rounding_loses_on_a_long_path():
    # s(t) = 60000 + 30 t + 50 t^2 mm: a quadratic, which the quintic Hermite reproduces, so
    # its third difference at the servo period is zero; the float alone rounds s to 7e-12 mm,
    # and the third difference of that is a jerk of tens of mm/s^3 (a percent of a rotary
    # axis's limit through its q'(s)); with the low part it is gone
    from feedopt.feed import quintic_hermite, quintic_hermite_split

    x = np.linspace(0.0, 2.0, 41)
    y, dy, d2y = 60000.0 + 30 * x + 50 * x ** 2, 30 + 100 * x, np.full(x.size, 100.0)
    dt = 1e-4
    t = np.arange(0.0, 2.0, dt)
    hi, lo = quintic_hermite_split(x, y, dy, d2y, t)
    jerk_hi = np.abs(np.diff(hi, 3)).max() / dt ** 3
    jerk = np.abs(np.diff(hi, 3) + np.diff(lo, 3)).max() / dt ** 3
    assert jerk_hi > 10.0 and jerk < 0.02 * jerk_hi
    # the exact value, in two parts (60000 + 30 t + 50 t^2 with t a float: exact to 1e-18 here)
    exact_small = 30 * t + 50 * t ** 2
    assert np.abs((hi - 60000.0) + lo - exact_small).max() < 1e-12
    assert np.abs(hi - (60000.0 + exact_small)).max() <= np.spacing(60000.0)  # hi: the rounded value
    # a table looked up with the low part sees the same precision
    qq = quintic_hermite(np.array([59990.0, 60300.0]), np.array([0.0, 310.0]), np.ones(2), np.zeros(2), hi, lo)
    q_plain = quintic_hermite(np.array([59990.0, 60300.0]), np.array([0.0, 310.0]), np.ones(2), np.zeros(2), hi)
    assert np.abs(np.diff(qq, 3)).max() < 0.2 * np.abs(np.diff(q_plain, 3)).max()


def test_node_law_windows_are_the_sampled_law():
    # the law a simulation reads window by window (any boundaries) is the law sampled whole;
    # and the sampled law is the time integral of 1/f: t(s) at the samples against quadrature
    from scipy.integrate import quad

    from feedopt.feed import FEED_DEGREE, FeedSpline, feed_knots, law_nodes

    L = 40.0
    knots = feed_knots(L, 2.0)
    n = knots.size - FEED_DEGREE - 1
    x = np.linspace(0.0, 1.0, n)
    coef = (30.0 + 20.0 * np.sin(7 * x)) ** 1.5
    coef[0] = coef[-1] = 0.0
    feed = FeedSpline(knots, coef, L)
    nl = law_nodes(feed, 1e-4)
    law = nl.sampled()
    assert nl.size == law.t_s.size and law.t_s[-1] == nl.duration_s and law.s_mm[-1] == L
    rng = np.random.default_rng(3)
    cuts = np.unique(np.concatenate([[0, nl.size], rng.integers(1, nl.size, 40)]))
    parts = [nl.window(a, b) for a, b in zip(cuts[:-1], cuts[1:])]
    for k, whole in enumerate((law.t_s, law.s_mm, law.s_lo_mm, law.feed_mm_s)):
        assert np.array_equal(np.concatenate([p[k] for p in parts]), whole)
    assert np.array_equal(law.window(17, 4000)[1], law.s_mm[17:4000])
    inner = rng.integers(100, nl.size - 100, 20)
    for i in inner:
        t_ref = quad(lambda s: 1.0 / feed.feed(s), 0.0, law.s_mm[i] + law.s_lo_mm[i], limit=200)[0]
        assert abs(t_ref - law.t_s[i]) < 1e-7
