"""Where the feed spline's knots go: graded along a segment by its geometry and the limits,
and split by time where a first solve finds the feed slow.
"""
from __future__ import annotations

import numpy as np

from .feed import FEED_DEGREE
from .machine import Machine
from .path import PathSpline, graded

#: a span takes at most this share of the shortest length over which the path turns or an
#: axis changes its rate there
FACTOR = 0.5
#: knot spans per jerk-limited tangential ramp (a_max / j_max of time at v_max): the feed has
#: to be able to bend about as fast as the tangential limits let it
RAMP_SPANS = 2.5
#: spans a segment gets at least (two of the response model's optimizer windows): on a short
#: segment finer knots cost little, and its ramps are much of its time
MIN_SPANS = 120
MIN_SPACING_MM = 0.25
#: graded knots: a span is at most this many times as long as the one before it
KNOT_GROWTH = 1.1
#: a change of the programmed feed by more than this share is a step the feed has to follow
CAP_STEP = 0.05
#: a fine stretch reaches this many jerk-limited ramps at full feed (v_max a_max / j_max) to
#: each side before the spans grow: the feed falls into a sharp feature and rises out of it there
KNOT_REACH = 1.0
#: knots by time: spans that take longer than SPAN_TIME_S at the first solve's feed, in the
#: stretches where no limit is near binding, are split into spans of about that time (none
#: shorter than MIN_SPLIT_MM); the feed can then bend where it is slow (a dip to a few mm/s at
#: a sharp corner spans 0.1 mm, a tenth of the graded knots' finest)
SPAN_TIME_S, MIN_SPLIT_MM, MAX_SPLIT = 5e-3, 0.01, 16


def default_spacing(path: PathSpline, machine: Machine, c_start: float | None = None) -> float:
    """Control-point spacing from the path's length and curvature (the finest of
    :func:`default_knots`' spacings: the whole segment at the spacing its sharpest stretch needs).

    The feed has to follow the geometry: half the smallest length over which the path turns
    (radius of curvature) or an axis changes its rate (|q'| / |q''| of every axis, rotaries
    included); and the limits: RAMP_SPANS spans in the distance a jerk-limited tangential
    ramp takes at full feed (v_max a_max / j_max), so that the feed can fall and rise again
    about as steeply as the tangential limits let it (a smooth path's geometry alone would
    allow spans of millimetres, over which the feed cannot shape itself to a contour limit).
    At least MIN_SPANS spans per segment, between MIN_SPACING_MM and 5 mm.
    """
    s, want = _local_spacing(path, machine, c_start)
    return float(want.min())


def _local_spacing(path: PathSpline, machine: Machine, c_start=None, feed_cap_mm_s=None
                   ) -> tuple[np.ndarray, np.ndarray]:
    """The spacing each stretch of the path asks for (see :func:`default_spacing`), at s;
    every step of the programmed feed asks for MIN_SPACING_MM (the feed changes there as fast
    as the limits let it)."""
    from .kinematics import axes_jet

    L = path.length_mm
    fit = path.s_fit_mm if path.s_fit_mm is not None else path.s_cl_mm
    # The fitted points and the midpoints between them see features narrower than 1/2000 of L.
    s = np.unique(np.concatenate([np.linspace(0.0, L, 2001), fit, 0.5 * (fit[1:] + fit[:-1])]))
    Pj = path.position(s)
    with np.errstate(divide="ignore"):
        scale = 1.0 / np.linalg.norm(Pj[2], axis=1)
        qj, _ = axes_jet(machine.kinematics, Pj, path.orientation(s), c_start=c_start, s=s)
        for k in range(qj.shape[-1]):
            # an axis's largest rate over its local rate of change: where it turns round (q' = 0)
            # it is not changing fast, so the rate is the segment's, not the point's
            q1 = np.abs(qj[1][:, k]).max()
            if q1 > 0:
                scale = np.minimum(scale, q1 / np.abs(qj[2][:, k]))
    t = machine.tangential
    ramp = t.vmax * t.amax / t.jmax / RAMP_SPANS if t.jmax > 0 and np.isfinite(t.jmax) else np.inf
    want = np.clip(np.minimum(FACTOR * scale, min(ramp, L / MIN_SPANS)), MIN_SPACING_MM, 5.0)
    if callable(feed_cap_mm_s):
        cap = np.minimum(feed_cap_mm_s(s), t.vmax)
        with np.errstate(divide="ignore", invalid="ignore"):
            step = np.flatnonzero(np.abs(np.diff(np.log(cap))) > np.log(1.0 + CAP_STEP))
        want[step] = want[step + 1] = MIN_SPACING_MM
    return s, want


def default_knots(path: PathSpline, machine: Machine, c_start: float | None = None, feed_cap_mm_s=None
                  ) -> np.ndarray:
    """Feed knots graded along the segment: each stretch at the spacing it asks for.

    The spacing of :func:`default_spacing` at every point (not its minimum over the segment),
    graded to grow by at most KNOT_GROWTH per span away from a fine stretch, so that the
    feed's fall into a sharp feature and its rise out of it get fine spans too; the knots sit
    at equal steps of the integral of 1/spacing.
    """
    s, want = _local_spacing(path, machine, c_start, feed_cap_mm_s)
    t = machine.tangential
    reach = KNOT_REACH * t.vmax * t.amax / t.jmax if t.jmax > 0 and np.isfinite(t.jmax) else 0.0
    h = _window_min(s, want, reach) if reach > 0 else want.copy()
    # from rest and back to rest the feed is slow: the ends get the finest spans too
    h[0] = h[-1] = MIN_SPACING_MM
    h = graded(h, s, KNOT_GROWTH - 1.0)
    w = np.concatenate([[0.0], np.cumsum(np.diff(s) * 0.5 * (1.0 / h[1:] + 1.0 / h[:-1]))])
    n_spans = max(4, int(np.ceil(w[-1] - 1e-9)))
    inner = np.interp(np.linspace(0.0, w[-1], n_spans + 1), w, s)
    inner[0], inner[-1] = 0.0, path.length_mm
    return np.concatenate([np.zeros(FEED_DEGREE), inner, np.full(FEED_DEGREE, path.length_mm)])


def _window_min(s: np.ndarray, v: np.ndarray, half_width: float) -> np.ndarray:
    """min of v over [s - half_width, s + half_width] at every s (sorted), by a sparse table."""
    lo = np.searchsorted(s, s - half_width, side="left")
    hi = np.searchsorted(s, s + half_width, side="right")      # exclusive
    table = [np.asarray(v, dtype=float)]
    while (1 << len(table)) <= s.size:
        prev, w = table[-1], 1 << (len(table) - 1)
        table.append(np.minimum(prev[:-w], prev[w:]) if prev.size > w else prev[:0])
    k = np.floor(np.log2(np.maximum(hi - lo, 1))).astype(int)
    out = np.empty(s.size)
    for level in np.unique(k):
        i = np.flatnonzero(k == level)
        a = table[level]
        out[i] = np.minimum(a[lo[i]], a[hi[i] - (1 << level)])
    return out


def split_by_time(knots: np.ndarray, span_t: np.ndarray, free: np.ndarray) -> np.ndarray | None:
    """The knots with every span of ``free`` (n_spans,) and its two neighbours that takes longer
    than SPAN_TIME_S (``span_t``, s) cut into equal pieces of about that time (at most
    MAX_SPLIT, none shorter than MIN_SPLIT_MM); None when no span is cut. The old knots stay
    (knot insertion): a spline of the old knots is exactly one of the new.
    """
    inner = np.unique(knots)
    near = free.copy()
    near[1:] |= free[:-1]
    near[:-1] |= free[1:]
    width = np.diff(inner)
    n = np.where(near, np.ceil(span_t / SPAN_TIME_S), 1.0)
    n = np.clip(np.minimum(n, np.floor(width / MIN_SPLIT_MM)), 1, MAX_SPLIT).astype(int)
    if not (n > 1).any():
        return None
    # every span cut in n equal pieces (n = 1 keeps it)
    pieces = inner[:-1, None] + width[:, None] * (np.arange(MAX_SPLIT) / n[:, None])
    new_inner = np.concatenate([pieces[np.arange(MAX_SPLIT) < n[:, None]], inner[-1:]])
    return np.concatenate([np.zeros(FEED_DEGREE), new_inner, np.full(FEED_DEGREE, inner[-1])])
