r"""Feed profiles along a segment and their time law: s(t), feed(t) sampled at the servo period.

Until the optimizer lands the profile is a constant feed with jerk-limited (S-curve) start
and stop: piecewise-constant jerk ±j, acceleration bounded by a, cruise at v.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class TimeLaw:
    """Arc length and feed sampled in time along one segment, from rest to rest.

    ``t_s`` starts at 0 and is uniform at the servo period, with the final sample at the
    exact end time ``duration_s`` (so ``s_mm[-1]`` is the segment length).
    """

    t_s: np.ndarray
    s_mm: np.ndarray
    feed_mm_s: np.ndarray
    duration_s: float
    #: what s_mm lost to rounding (s = s_mm + s_lo_mm): on a path tens of metres long a float's
    #: last digit of s is 1e-11 mm, and the third difference at a 10 kHz servo period makes
    #: that a jerk of some 50 mm/s^3 (times |q'(s)| on every axis), a percent of a rotary's limit
    s_lo_mm: np.ndarray | None = None

    def time_at(self, s_mm: np.ndarray) -> np.ndarray:
        """t(s) by monotone interpolation of the sampled law."""
        return np.interp(s_mm, self.s_mm, self.t_s)

    @property
    def size(self) -> int:
        return int(self.t_s.size)

    def times(self, a: int, b: int) -> np.ndarray:
        """t [s] of samples a..b-1."""
        return self.t_s[max(int(a), 0):int(b)]

    def window(self, a: int, b: int, feed: bool = True):
        """(t, s, s_lo, f) of samples a..b-1, as :meth:`NodeLaw.window` gives them."""
        a, b = max(int(a), 0), int(b)
        lo = self.s_lo_mm[a:b] if self.s_lo_mm is not None else np.zeros(self.s_mm[a:b].size, np.float32)
        return self.t_s[a:b], self.s_mm[a:b], lo, self.feed_mm_s[a:b] if feed else None


def scurve_ramp(v: float, a: float, j: float) -> tuple[float, float]:
    """Jerk and constant-acceleration phase lengths (t_j, t_a) [s] of a rest-to-v ramp."""
    if v <= 0:
        return 0.0, 0.0
    if v * j >= a * a:
        return a / j, v / a - a / j
    return float(np.sqrt(v / j)), 0.0


def ramp_distance(v: float, a: float, j: float) -> float:
    """Distance [mm] covered by an S-curve from rest to v (average speed v/2 over the ramp)."""
    tj, ta = scurve_ramp(v, a, j)
    return 0.5 * v * (2 * tj + ta)


def reachable_feed(length_mm: float, v: float, a: float, j: float) -> float:
    """Largest feed <= v that a segment of ``length_mm`` can reach and still stop at its end."""
    if 2 * ramp_distance(v, a, j) <= length_mm:
        return v
    lo, hi = 0.0, v
    for _ in range(80):
        mid = 0.5 * (lo + hi)
        if 2 * ramp_distance(mid, a, j) <= length_mm:
            lo = mid
        else:
            hi = mid
    return lo


def constant_feed_law(length_mm: float, feed_mm_s: float, amax: float, jmax: float,
                      period_s: float) -> TimeLaw:
    """Constant feed with S-curve start and stop, sampled at ``period_s``.

    The cruise feed is lowered when the segment is too short to reach ``feed_mm_s``.
    """
    v = reachable_feed(length_mm, feed_mm_s, amax, jmax)
    tj, ta = scurve_ramp(v, amax, jmax)
    ramp = ramp_distance(v, amax, jmax)
    tc = max(length_mm - 2 * ramp, 0.0) / v if v > 0 else 0.0
    jerk = np.array([jmax, 0.0, -jmax, 0.0, -jmax, 0.0, jmax])
    dur = np.array([tj, ta, tj, tc, tj, ta, tj])
    t0 = np.concatenate([[0.0], np.cumsum(dur)])
    # State at the start of every phase, by exact integration of piecewise-constant jerk.
    s0, v0, a0 = np.zeros(8), np.zeros(8), np.zeros(8)
    for k in range(7):
        d, jk = dur[k], jerk[k]
        s0[k + 1] = s0[k] + v0[k] * d + a0[k] * d ** 2 / 2 + jk * d ** 3 / 6
        v0[k + 1] = v0[k] + a0[k] * d + jk * d ** 2 / 2
        a0[k + 1] = a0[k] + jk * d
    total = float(t0[-1])
    n = int(np.floor(total / period_s))
    t = np.append(np.arange(n + 1) * period_s, total) if total > n * period_s else np.arange(n + 1) * period_s
    ph = np.clip(np.searchsorted(t0, t, side="right") - 1, 0, 6)
    tau = t - t0[ph]
    s = s0[ph] + v0[ph] * tau + a0[ph] * tau ** 2 / 2 + jerk[ph] * tau ** 3 / 6
    f = v0[ph] + a0[ph] * tau + jerk[ph] * tau ** 2 / 2
    # Round-off in the phase sums must not leave the path or run backwards.
    s = np.clip(s * (length_mm / s0[-1] if s0[-1] > 0 else 1.0), 0.0, length_mm)
    s = np.maximum.accumulate(s)
    s[-1] = length_mm
    return TimeLaw(t, s, np.maximum(f, 0.0), total)


# -- the optimised feed profile ------------------------------------------------------------
#
# The decision variable is the quintic B-spline h(s) = f(s)^(3/2), not f itself: a motion that
# starts from rest with zero acceleration and finite jerk has s ~ t^3, so f ~ s^(2/3) near the
# ends, which no polynomial spline in s can represent; h ~ s can. With f = h^(2/3):
#   f f'            = (2/3) h^(1/3) h'                       (tangential acceleration)
#   f (f'^2 + f f'') = (2/9) h'^2 + (2/3) h h''              (tangential jerk)
# and the cycle time T = ∫ h^(-2/3) ds is finite with h(0) = h(L) = 0.

FEED_DEGREE = 5


@dataclass(frozen=True)
class FeedSpline:
    """Feed profile of one segment: h(s) = f(s)^(3/2) as a clamped quintic B-spline.

    ``coef[0] = coef[-1] = 0``: at rest at both ends with zero tangential acceleration.
    """

    knots: np.ndarray
    coef: np.ndarray
    length_mm: float

    @property
    def spline(self):
        from scipy.interpolate import BSpline

        return BSpline(self.knots, self.coef, FEED_DEGREE, extrapolate=False)

    def h_jet(self, s_mm: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """h, h', h'' at s (clipped to [0, L]; h clipped at 0 against round-off)."""
        sp = self.spline
        s = np.clip(np.asarray(s_mm, dtype=float), 0.0, self.length_mm)
        return np.maximum(sp(s), 0.0), sp(s, 1), sp(s, 2)

    def feed(self, s_mm: np.ndarray) -> np.ndarray:
        """Tangential feed f(s) [mm/s]."""
        s = np.clip(np.asarray(s_mm, dtype=float), 0.0, self.length_mm)
        return np.maximum(self.spline(s), 0.0) ** (2.0 / 3.0)

    def tangential(self, s_mm: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Tooltip velocity, acceleration and jerk along the path [mm/s, mm/s^2, mm/s^3]."""
        h, h1, h2 = self.h_jet(s_mm)
        return h ** (2 / 3), (2 / 3) * np.cbrt(h) * h1, (2 / 9) * h1 ** 2 + (2 / 3) * h * h2


def feed_knots(length_mm: float, spacing_mm: float) -> np.ndarray:
    """Uniform clamped knot vector of a quintic on [0, L] with spans of about ``spacing_mm``."""
    # (a length that is a multiple of the spacing but for round-off gets that many spans)
    n_spans = max(4, int(np.ceil(length_mm / spacing_mm - 1e-9)))
    inner = np.linspace(0.0, length_mm, n_spans + 1)
    return np.concatenate([np.zeros(FEED_DEGREE), inner, np.full(FEED_DEGREE, length_mm)])


def span_points(breaks: np.ndarray, per_span: int) -> np.ndarray:
    """``per_span`` equally spaced points in every interval of the sorted breaks, and the last."""
    step = np.diff(breaks)[:, None] * (np.arange(per_span) / per_span)
    return np.concatenate([(breaks[:-1, None] + step).ravel(), breaks[-1:]])


def basis_matrices(knots: np.ndarray, s_mm: np.ndarray):
    """Sparse design matrices (B, B', B'') of the feed spline at s: h^(m)(s) = B^(m) @ coef.

    Derivatives use the B-spline derivative rule (degree k-1 basis times a difference matrix),
    so every row has the same six non-zeros: each control point touches six spans.
    """
    from scipy import sparse
    from scipy.interpolate import BSpline

    k = FEED_DEGREE
    s = np.clip(np.asarray(s_mm, dtype=float), knots[0], knots[-1])
    n = knots.size - k - 1
    out = [BSpline.design_matrix(s, knots, k).tocsr()]
    D = sparse.identity(n, format="csr")
    t = knots
    for m in range(1, 3):
        deg = k - m + 1
        # Coefficients of the derivative: deg (c_{i+1} - c_i) / (t_{i+deg+1} - t_{i+1}).
        nn = D.shape[0]
        span = t[m + deg: m + deg + nn - 1] - t[m: m + nn - 1]
        scale = np.where(span > 0, deg / np.where(span > 0, span, 1.0), 0.0)
        diff = sparse.diags([-scale, scale], [0, 1], shape=(nn - 1, nn), format="csr")
        D = diff @ D
        out.append((BSpline.design_matrix(s, t[m:-m], k - m).tocsr() @ D).tocsr())
    return tuple(out)


def feed_time_law(feed: FeedSpline, period_s: float, nodes_per_span: int = 16) -> TimeLaw:
    r"""Time law of an optimised feed: :math:`t(s) = \int_0^s h^{-2/3} ds`, sampled at the period
    (every sample of :func:`law_nodes`, held in memory)."""
    return law_nodes(feed, period_s, nodes_per_span).sampled()


def law_nodes(feed: FeedSpline, period_s: float, nodes_per_span: int = 16) -> NodeLaw:
    r"""Time law of an optimised feed, :math:`t(s) = \int_0^s h^{-2/3} ds`, as Hermite nodes that
    give its servo samples a window at a time (:class:`NodeLaw`).

    t(s) is integrated by Gauss-Legendre on a dense grid, with the substitution
    s = s_end ± Δ u^3 on the first and last intervals, where h -> 0 makes the integrand
    singular; s(t_k) is the quintic Hermite interpolant through s, f and f f' at the nodes.
    """
    L = feed.length_mm
    # nodes_per_span in every knot span (the knots may be graded: fine spans get as many)
    nodes = span_points(np.unique(feed.knots), nodes_per_span)
    # From rest s grows like t^3 and the Hermite pieces must carry the jerk there too:
    # the first and last node intervals are refined toward the ends (cubically).
    d = nodes[1]
    ends = d * (np.arange(1, 8) / 8.0) ** 3
    nodes = np.unique(np.concatenate([nodes, ends, L - ends]))
    t_nodes = np.concatenate([[0.0], np.cumsum(_interval_times(feed, nodes[:-1], nodes[1:]))])
    total = float(t_nodes[-1])
    if not np.isfinite(total) or total / period_s > 2e8:
        from .errors import FeedoptError

        k = int(np.argmax(np.diff(t_nodes)))
        raise FeedoptError(f"the feed almost stops near s = {nodes[k]:.3f} mm (segment time {total:.3g} s): "
                           "a limit there cannot be met at any useful feed")
    n = int(np.floor(total / period_s))
    size = n + 2 if total - n * period_s > 1e-12 else n + 1
    v, acc, _ = feed.tangential(nodes)
    return NodeLaw(feed, float(period_s), t_nodes, nodes, v, acc, total, size)


@dataclass(frozen=True)
class NodeLaw:
    """The time law of an optimised feed as its Hermite nodes (t, s, ds/dt, d2s/dt2), evaluated
    at the servo samples a window at a time: a long program has tens of millions of samples,
    and a simulation needs only the window it is at.

    The samples are those of :class:`TimeLaw`: uniform at ``period_s`` from 0, with the last
    at the exact end time ``duration_s``; ``size`` of them.
    """

    feed: FeedSpline
    period_s: float
    t_nodes: np.ndarray
    s_nodes: np.ndarray
    v_nodes: np.ndarray
    a_nodes: np.ndarray
    duration_s: float
    size: int

    def times(self, a: int, b: int) -> np.ndarray:
        """t [s] of samples a..b-1."""
        t = np.arange(a, b) * self.period_s
        if b == self.size and b > a and (self.size - 1) * self.period_s > self.duration_s:
            t[-1] = self.duration_s  # (the last sample, off the period)
        return t

    def window(self, a: int, b: int, feed: bool = True):
        """(t, s, s_lo, f) of samples a..b-1 (``feed=False``: f is None).

        s(t) between the nodes is the quintic Hermite through s, ds/dt = f and d2s/dt2 = f f'
        at the node times (exact where s ~ t^3 at the ends, smooth to the third derivative
        elsewhere), as hi + lo (``s_lo``: what s loses to rounding, float32 holds it to 1e-19 mm).
        """
        a, b = max(int(a), 0), min(int(b), self.size)
        # s is made monotone (a running maximum, which drops the lo part where it acts) from
        # _MONO_BACK samples before the window: the Hermite pieces never dip by more than the
        # rounding of s, and a dip over so many samples would be a wrong law, not round-off
        a0 = max(a - _MONO_BACK, 0)
        t = self.times(a0, b)
        out_s = np.empty(b - a0)
        out_lo = np.empty(b - a0)
        # in chunks: the interpolants' temporaries are many times the samples' own memory
        for c in range(0, t.size, _LAW_CHUNK):
            d = min(t.size, c + _LAW_CHUNK)
            out_s[c:d], out_lo[c:d] = quintic_hermite_split(self.t_nodes, self.s_nodes, self.v_nodes,
                                                            self.a_nodes, t[c:d])
        if a0 == 0:
            out_s[0], out_lo[0] = 0.0, 0.0
        if b == self.size:
            out_s[-1], out_lo[-1] = self.feed.length_mm, 0.0
        mono = np.maximum.accumulate(out_s)
        out_lo[mono != out_s] = 0.0
        s, s_lo = mono[a - a0:], out_lo[a - a0:].astype(np.float32)
        f = None
        if feed:
            f = np.empty_like(s)
            for c in range(0, s.size, _LAW_CHUNK):
                d = min(s.size, c + _LAW_CHUNK)
                f[c:d] = self.feed.feed(s[c:d])
        return t[a - a0:], s, s_lo, f

    def sampled(self) -> TimeLaw:
        """Every sample, held in memory."""
        t, s, s_lo, f = self.window(0, self.size)
        return TimeLaw(t, s, f, self.duration_s, s_lo)


#: servo samples of a time law evaluated at once
_LAW_CHUNK = 1 << 18
#: samples before a window from which its running maximum of s starts (NodeLaw.window)
_MONO_BACK = 64


def _hermite_basis(x: np.ndarray, xq: np.ndarray, xq_lo: np.ndarray | None = None):
    """Interval i of every xq, its width h, and the quintic Hermite weights (h0..h5) at xq."""
    i = np.clip(np.searchsorted(x, xq, side="right") - 1, 0, x.size - 2)
    h = x[i + 1] - x[i]
    dx = xq - x[i] if xq_lo is None else (xq - x[i]) + xq_lo
    u = np.where(h > 0, dx / np.where(h > 0, h, 1.0), 0.0)
    u2, u3 = u * u, u * u * u
    u4, u5 = u3 * u, u3 * u2
    return (i, h, 1 - 10 * u3 + 15 * u4 - 6 * u5, u - 6 * u3 + 8 * u4 - 3 * u5,
            0.5 * (u2 - 3 * u3 + 3 * u4 - u5), 0.5 * (u3 - 2 * u4 + u5),
            -4 * u3 + 7 * u4 - 3 * u5, 10 * u3 - 15 * u4 + 6 * u5)


def _columns(y: np.ndarray, basis: tuple) -> tuple:
    """The basis of :func:`_hermite_basis` shaped to weigh every column of y (m, k) at once."""
    return basis if y.ndim == 1 else (basis[0],) + tuple(b[:, None] for b in basis[1:])


def quintic_hermite(x: np.ndarray, y: np.ndarray, dy: np.ndarray, d2y: np.ndarray,
                    xq: np.ndarray, xq_lo: np.ndarray | None = None) -> np.ndarray:
    """Evaluate the C2 quintic Hermite interpolant of (y, y', y'') at the nodes x, at xq
    (plus ``xq_lo``, what xq lost to rounding: added after the exact xq - x[i]); y, y', y''
    (m,) or (m, k), k signals on the same nodes."""
    i, h, h0, h1, h2, h3, h4, h5 = _columns(y, _hermite_basis(x, xq, xq_lo))
    return (h0 * y[i] + h1 * h * dy[i] + h2 * h * h * d2y[i]
            + h3 * h * h * d2y[i + 1] + h4 * h * dy[i + 1] + h5 * y[i + 1])


def quintic_hermite_split(x: np.ndarray, y: np.ndarray, dy: np.ndarray, d2y: np.ndarray,
                          xq: np.ndarray, xq_lo: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """:func:`quintic_hermite` as a float and what it loses to rounding (hi + lo): the value
    is y[i] plus small terms (h0 = 1 - h5), summed exactly onto y[i] (two-sum)."""
    i, h, _, h1, h2, h3, h4, h5 = _columns(y, _hermite_basis(x, xq, xq_lo))
    a = y[i]
    d = (h5 * (y[i + 1] - y[i]) + h1 * h * dy[i] + h2 * h * h * d2y[i]
         + h3 * h * h * d2y[i + 1] + h4 * h * dy[i + 1])
    hi = a + d
    bb = hi - a
    return hi, (a - (hi - bb)) + (d - bb)


_GL8_X, _GL8_W = np.polynomial.legendre.leggauss(8)


def _interval_times(feed: FeedSpline, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """∫_a^b h^(-2/3) ds per interval; u^3 substitution at the path's two ends."""
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    L = feed.length_mm
    x = 0.5 * (_GL8_X + 1.0)  # nodes on [0, 1]
    w = 0.5 * _GL8_W
    d = b - a
    # generic intervals
    s = a[:, None] + d[:, None] * x
    # intervals starting at 0: s = a + d u^3, ds = 3 d u^2 du
    start = a <= 0.0
    end = b >= L
    s = np.where(start[:, None], a[:, None] + d[:, None] * x ** 3, s)
    s = np.where(end[:, None] & ~start[:, None], b[:, None] - d[:, None] * (1 - x) ** 3, s)
    jac = np.where(start[:, None], 3 * d[:, None] * x ** 2,
                   np.where(end[:, None], 3 * d[:, None] * (1 - x) ** 2, d[:, None]))
    h = np.maximum(feed.spline(np.clip(s, 0.0, L)), 1e-300)
    return (h ** (-2.0 / 3.0) * jac) @ w
