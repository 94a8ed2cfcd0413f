r"""Path geometry: quintic B-splines through CL points, parametrised by tooltip arc length s.

P(u) is a quintic spline in a chord-length parameter u; s(u) = ∫|P_u| du is integrated per
knot span (the speed's Chebyshev interpolant) and inverted by Newton's method, so |dP/ds| = 1
to round-off. The tool axis O(s) is a quintic spline in s through the CL points, normalised.
All derivatives in s come as jets (value, ', '', ''') from :mod:`feedopt.jets`.
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
from numpy.polynomial import chebyshev as C
from scipy import interpolate

from . import jets

#: Chebyshev points per knot span of the speed's interpolant (degree 19: the degree 10-point
#: Gauss-Legendre quadrature integrates exactly, and that took the arc length before)
_SPEED_NODES = 20
_SPEED_K = np.arange(_SPEED_NODES)
#: the points (first kind, in [-1, 1]) and the cosine transform that interpolates at them
_SPEED_T = np.cos(np.pi * (_SPEED_K + 0.5) / _SPEED_NODES)
_SPEED_DCT = np.cos(np.pi * np.outer(_SPEED_K + 0.5, _SPEED_K) / _SPEED_NODES) * (2.0 / _SPEED_NODES)
#: default bound on how far the spline may leave the CL polyline [mm]
DEFAULT_PATH_TOL_MM = 0.005
#: a chord between two points of a smoothly curving stretch may also bulge by its sagitta, up to
#: this much [mm] (a CAM finishing chordal tolerance; see :func:`chord_allowance`)
SAGITTA_CAP_MM = 0.010
#: slack on the sagitta for the spline's own departure from the circle through the points
SAGITTA_SLACK = 1.25
#: a run of chords shorter than this many path tolerances, between chords at least
#: 1 / TINY_RATIO times as long, is a tiny block: not fitted through (see :func:`fit_mask`)
TINY_CHORDS_TOL = 4.0
TINY_RATIO = 0.25
#: a tiny block's dropped point may sit this many path tolerances off the chord that replaces it
TINY_OFFSET_TOL = 0.5
#: ... and its tool axis this far from the axis interpolated along that chord [rad]
AXIS_TOL_RAD = 1.0e-4
_NEWTON_ITERS = 8


@dataclass(frozen=True)
class PathSpline:
    """Quintic position and orientation splines of one cutting segment.

    Attributes
    ----------
    pos : BSpline, P(u) [mm] in the chord-length parameter u.
    ori : BSpline or None, unnormalised O(s) (None: the tool stays vertical).
    breaks_u, breaks_s : knot-span boundaries of ``pos`` in u and in arc length s.
    s_cl_mm : arc length at each CL point.
    length_mm : total arc length.
    s_fit_mm : arc length at every point the spline was fitted through (CL points and the
        points :func:`grade_points` inserted); ``s_fit_mm[cl_index] == s_cl_mm``.
    """

    pos: interpolate.BSpline
    ori: interpolate.BSpline | None
    breaks_u: np.ndarray
    breaks_s: np.ndarray
    s_cl_mm: np.ndarray
    length_mm: float
    s_fit_mm: np.ndarray | None = None
    cl_index: np.ndarray | None = None

    # -- arc length -------------------------------------------------------------------
    def arc_length(self, u: np.ndarray) -> np.ndarray:
        r"""s(u): the integral of the speed :math:`|P_u|` from the start of u's knot span.

        Within a span the speed is smooth (the norm of a quintic's derivative) and is taken as
        its Chebyshev interpolant through _SPEED_NODES points, whose integral is a Chebyshev
        series: one Clenshaw sum per point instead of a quadrature's ten spline evaluations
        from the span's start, and as accurate (on the boat program's worst span 2e-12 mm
        off an adaptive quadrature, where 10-point Gauss-Legendre was 5e-10 mm off).
        """
        u = np.asarray(u, dtype=float)
        span = np.clip(np.searchsorted(self.breaks_u, u, side="right") - 1, 0, self.breaks_u.size - 2)
        a, b = self.breaks_u[span], self.breaks_u[span + 1]
        t = (2.0 * (u - a) / (b - a) - 1.0).ravel()
        coef = self._arc_cheb[span.ravel()]
        # Clenshaw's recurrence, every point with its own span's coefficients
        b1 = b2 = np.zeros(t.size)
        for k in range(coef.shape[1] - 1, 0, -1):
            b1, b2 = coef[:, k] + 2.0 * t * b1 - b2, b1
        integral = (coef[:, 0] + t * b1 - b2).reshape(u.shape)
        return self.breaks_s[span] + 0.5 * (b - a) * integral

    @cached_property
    def _arc_cheb(self) -> np.ndarray:
        return _arc_chebyshev(self.pos, self.breaks_u)

    def u_of_s(self, s_mm: np.ndarray) -> np.ndarray:
        """Invert s(u): cubic Hermite guess from the knot spans, then safeguarded Newton."""
        s = np.clip(np.asarray(s_mm, dtype=float), 0.0, self.length_mm)
        span = np.clip(np.searchsorted(self.breaks_s, s, side="right") - 1, 0, self.breaks_s.size - 2)
        lo, hi = self.breaks_u[span], self.breaks_u[span + 1]
        slo, shi = self.breaks_s[span], self.breaks_s[span + 1]
        ds = np.where(shi > slo, shi - slo, 1.0)
        x = np.where(shi > slo, (s - slo) / ds, 0.0)
        # du/ds = 1/|P_u| at both ends of the span gives a Hermite guess good to ~h^4.
        m0, m1 = self._inv_speed_breaks[span] * ds, self._inv_speed_breaks[span + 1] * ds
        h00, h10 = 2 * x ** 3 - 3 * x ** 2 + 1, x ** 3 - 2 * x ** 2 + x
        h01, h11 = -2 * x ** 3 + 3 * x ** 2, x ** 3 - x ** 2
        u = np.clip(h00 * lo + h10 * m0 + h01 * hi + h11 * m1, lo, hi)
        tol = 1e-13 * max(self.breaks_u[-1] - self.breaks_u[0], 1.0)
        active = np.arange(u.size)
        for _ in range(_NEWTON_ITERS):
            ua = u[active]
            d1 = self.pos(ua, 1)
            speed = np.linalg.norm(d1, axis=-1)
            step = (self.arc_length(ua) - s[active]) / speed
            u[active] = np.clip(ua - step, lo[active], hi[active])
            # Newton's error after this step is about |s''| / (2 s') step^2 (s' = |P_u|):
            # points whose next step would fall below the tolerance are done.
            curv = np.abs(np.einsum("ni,ni->n", d1, self.pos(ua, 2))) / speed ** 2
            active = active[0.5 * curv * step ** 2 >= tol]
            if not active.size:
                break
        return u

    @cached_property
    def _inv_speed_breaks(self) -> np.ndarray:
        return 1.0 / np.linalg.norm(self.pos(self.breaks_u, 1), axis=-1)

    # -- evaluation -------------------------------------------------------------------
    def position(self, s_mm: np.ndarray) -> np.ndarray:
        """Jet of P(s): array (4, n, 3) of P, P', P'', P''' [mm, 1, 1/mm, 1/mm^2]."""
        u = self.u_of_s(s_mm)
        d = [self.pos(u, k) for k in range(4)]
        sig = np.linalg.norm(d[1], axis=-1)
        # u(s) from |P_u| du/ds = 1, with sigma = |P_u| and its u-derivatives.
        sig_u = np.einsum("ni,ni->n", d[1], d[2]) / sig
        sig_uu = (np.einsum("ni,ni->n", d[2], d[2]) + np.einsum("ni,ni->n", d[1], d[3])) / sig - sig_u ** 2 / sig
        u1 = 1.0 / sig
        u2 = -sig_u / sig ** 3
        u3 = -sig_uu / sig ** 4 + 3 * sig_u ** 2 / sig ** 5
        ujet = np.stack([u, u1, u2, u3])[..., None]
        return jets.compose(tuple(d), ujet)

    def orientation(self, s_mm: np.ndarray) -> np.ndarray:
        """Jet of the unit tool axis O(s): array (4, n, 3)."""
        s = np.clip(np.asarray(s_mm, dtype=float), 0.0, self.length_mm)
        if self.ori is None:
            out = np.zeros((4, s.size, 3))
            out[0, :, 2] = 1.0
            return out
        v = np.stack([self.ori(s, k) for k in range(4)])
        return jets.normalize(v)

    def point(self, s_mm: np.ndarray) -> np.ndarray:
        """P(s) alone, (n, 3) [mm]: what :meth:`position` gives as its value, without the jet."""
        return self.pos(self.u_of_s(s_mm))

    def axis(self, s_mm: np.ndarray) -> np.ndarray:
        """The unit tool axis O(s) alone, (n, 3)."""
        s = np.clip(np.asarray(s_mm, dtype=float), 0.0, self.length_mm)
        if self.ori is None:
            return np.broadcast_to([0.0, 0.0, 1.0], (s.size, 3)).copy()
        v = self.ori(s)
        return v / np.linalg.norm(v, axis=-1, keepdims=True)

    def radius_of_curvature(self, s_mm: np.ndarray) -> np.ndarray:
        """Radius of curvature 1/|P''(s)| [mm] (inf on straight pieces)."""
        P2 = self.position(s_mm)[2]
        k = np.linalg.norm(P2, axis=-1)
        with np.errstate(divide="ignore"):
            return np.where(k > 0, 1.0 / k, np.inf)


def _arc_chebyshev(pos: interpolate.BSpline, breaks_u: np.ndarray) -> np.ndarray:
    """Per knot span of ``pos``, the Chebyshev coefficients (spans, _SPEED_NODES + 1) in
    t = 2 (u - a) / (b - a) - 1 of the integral of the speed |P_u| from the span's start."""
    a, b = breaks_u[:-1], breaks_u[1:]
    nodes = a[:, None] + 0.5 * (b - a)[:, None] * (_SPEED_T + 1.0)
    speed = np.linalg.norm(pos(nodes, 1), axis=-1)
    coef = speed @ _SPEED_DCT
    coef[:, 0] *= 0.5
    return C.chebint(coef, axis=1, lbnd=-1.0)


def _degree(n: int) -> int:
    # Quintic where the data allow; fewer points get the highest degree they support.
    return int(min(5, n - 1 - (n - 1) % 2 if n < 6 else 5)) if n > 2 else 1


def grade_points(P: np.ndarray, O: np.ndarray | None, growth: float = 1.3,
                 spacing_mm: np.ndarray | None = None
                 ) -> tuple[np.ndarray, np.ndarray | None, np.ndarray]:
    """Insert points on chords so the interpolating spline hugs the CL polyline.

    Two things make an interpolating spline leave the polyline: a long CAM line meeting
    densely sampled arcs (neighbouring chords differing a lot in length), and a kink between
    long chords (linear CAM output). The target spacing at each CL point is the shorter
    adjacent chord, or ``spacing_mm`` where smaller (the fit loop tightens it at kinks); it is
    graded to grow by at most ``growth`` per spacing away from each point. Points go on the
    chords themselves, so the spline stays on the programmed lines. Returns points, axes and
    the indices of the original points.
    """
    n = P.shape[0]
    if n < 3:
        return P, O, np.arange(n)
    d = np.diff(P, axis=0)
    L = np.linalg.norm(d, axis=1)
    x = np.concatenate([[0.0], np.cumsum(L)])
    h = np.minimum(np.concatenate([[L[0]], L]), np.concatenate([L, [L[-1]]]))
    if spacing_mm is not None:
        h = np.minimum(h, spacing_mm)
    h = graded(h, x, growth - 1.0)
    c = growth - 1.0
    need = L > growth * np.minimum(h[:-1], h[1:])
    if not need.any():
        return P, O, np.arange(n)
    pieces_P, pieces_O, counts = [P[:1]], [O[:1]] if O is not None else None, []
    for i in range(n - 1):
        if need[i]:
            # Equal steps of the integral of 1/h along the chord grade the points geometrically.
            t = np.linspace(0.0, L[i], 257)
            hh = np.minimum(h[i] + c * t, h[i + 1] + c * (L[i] - t))
            w = np.concatenate([[0.0], np.cumsum(np.diff(t) * 0.5 * (1 / hh[1:] + 1 / hh[:-1]))])
            m = max(1, int(np.ceil(w[-1])))
            frac = np.interp(np.arange(1, m + 1) / m * w[-1], w, t) / L[i]
        else:
            frac = np.ones(1)
        frac[-1] = 1.0
        pieces_P.append(P[i] + frac[:, None] * d[i])
        if O is not None:
            v = O[i] + frac[:, None] * (O[i + 1] - O[i])
            pieces_O.append(v / np.linalg.norm(v, axis=1, keepdims=True))
        counts.append(frac.size)
    orig = np.concatenate([[0], np.cumsum(counts)])
    return np.vstack(pieces_P), (np.vstack(pieces_O) if O is not None else None), orig


def graded(h: np.ndarray, x: np.ndarray, rate: float) -> np.ndarray:
    """The largest spacing <= h (n,) at the sorted positions x that grows by at most ``rate``
    per unit length: h(x) <= h(x') + rate |x - x'| (a 1-D Lipschitz envelope, two sweeps)."""
    for _ in range(2):
        h = np.minimum(h, np.minimum.accumulate(h - rate * x) + rate * x)
        h = np.minimum(h, (np.minimum.accumulate((h + rate * x)[::-1]))[::-1] - rate * x)
    return h


def fit_path(P_mm: np.ndarray, O: np.ndarray | None = None, smoothing_mm: float | None = None,
             grade: bool = True, tol_mm: float | None = DEFAULT_PATH_TOL_MM) -> PathSpline:
    """Fit quintic splines through CL points of one cutting segment.

    Parameters
    ----------
    P_mm : (n, 3) tooltip points, n >= 2, consecutive points distinct.
    O : (n, 3) unit tool axes, or None for a vertical tool.
    smoothing_mm : None interpolates; a positive value fits a smoothing spline whose RMS
        distance from the points is about this tolerance (for noisy CAM output).
    grade : insert points on chords so the spline stays within ``tol_mm`` of the CL polyline
        (see :func:`grade_points`); where a first fit still leaves it, the spacing there is
        halved and the fit repeated (at most three times).
    tol_mm : how far the spline may leave the CL polyline, beyond the sagitta of chords on a
        smoothly curving stretch (:func:`chord_allowance`); None only grades chord lengths.
    """
    P = np.asarray(P_mm, dtype=float)
    if O is not None:
        O = np.asarray(O, dtype=float)
    if not grade or smoothing_mm:
        return _fit(P, O, np.arange(P.shape[0]), smoothing_mm)
    keep = fit_mask(P, O, tol_mm) if tol_mm else np.ones(P.shape[0], dtype=bool)
    Pk, Ok = P[keep], (O[keep] if O is not None else None)
    # Kept chord that contains each original chord: (kk[i], kk[i] + 1).
    kk = np.cumsum(keep)[:-1] - 1
    spacing = np.full(Pk.shape[0], np.inf)
    allowed = chord_allowance(P, tol_mm) if tol_mm else None
    for _ in range(4):
        Pg, Og, orig = grade_points(Pk, Ok, spacing_mm=spacing)
        path = _fit(Pg, Og, orig, None, dropped=(P, keep))
        if not tol_mm or P.shape[0] < 3:
            return path
        dev = polyline_deviation(path, P)
        bad = dev > allowed
        if not bad.any():
            return path
        # Off the line at a kink the deviation scales with the local spacing (about
        # 0.2 h theta), so shrink the spacing at both ends of each bad chord by tol/dev.
        shrink_cl = np.where(bad, np.clip(0.7 * allowed / np.maximum(dev, 1e-300), 0.02, 0.7), np.inf)
        shrink = np.full(Pk.shape[0] - 1, np.inf)
        np.minimum.at(shrink, kk, shrink_cl)
        gaps = np.linalg.norm(np.diff(Pg, axis=0), axis=1)
        local = np.minimum(gaps[np.maximum(orig - 1, 0)], gaps[np.minimum(orig, gaps.size - 1)])
        factor = np.full(Pk.shape[0], np.inf)
        factor[:-1] = shrink
        factor[1:] = np.minimum(factor[1:], shrink)
        spacing = np.minimum(spacing, local * factor)
    return path


def fit_mask(P_mm: np.ndarray, O: np.ndarray | None, tol_mm: float) -> np.ndarray:
    """Which CL points the spline is fitted through: all but the far ends of tiny blocks.

    Posted programs are full of blocks a few um long (a CAM system's start and end of a
    move, a G93 block that only finishes a rotation), written with the same 1 um (or 0.001
    deg) resolution as every other block. Interpolating both ends of such a block bends the
    spline and its third derivative by about resolution / length^3: a spike in the axes' jerk
    that holds the feed near zero for half a millimetre around it. A run of chords together
    shorter than ``TINY_CHORDS_TOL * tol_mm``, flanked by chords at least 1 / TINY_RATIO times
    its length, is fitted through its first point only (the last, at a segment's end), if the
    points it drops lie within ``TINY_OFFSET_TOL * tol_mm`` of the chord that replaces the run
    and their tool axes within AXIS_TOL_RAD of the axis interpolated along it. The spline is
    still held to every original chord (:func:`fit_path`).
    """
    P = np.asarray(P_mm, dtype=float)
    n = P.shape[0]
    keep = np.ones(n, dtype=bool)
    if n < 4:
        return keep
    d = np.linalg.norm(np.diff(P, axis=0), axis=1)
    tiny = d < TINY_CHORDS_TOL * tol_mm
    if not tiny.any():
        return keep
    # Runs of consecutive tiny chords: chords j0..j1 join points j0..j1 + 1.
    edges = np.diff(np.concatenate([[0], tiny.astype(np.int8), [0]]))
    j0, j1 = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1) - 1
    csum = np.concatenate([[0.0], np.cumsum(d)])
    run = csum[j1 + 1] - csum[j0]
    before = np.where(j0 > 0, d[np.maximum(j0 - 1, 0)], np.inf)
    after = np.where(j1 + 1 < d.size, d[np.minimum(j1 + 1, d.size - 1)], np.inf)
    ok = (run < TINY_CHORDS_TOL * tol_mm) & (run < TINY_RATIO * np.minimum(before, after))
    ok &= np.isfinite(np.minimum(before, after))          # not the whole segment
    at_end = j1 + 1 == n - 1
    # The run keeps its first point, or its last at the segment's end.
    first = np.where(at_end, j0, j0 + 1)
    last = np.where(at_end, j1, j1 + 1)
    # Chord replacing the run: from the point before it to the point after it.
    a = np.where(at_end, j0 - 1, j0)
    b = np.where(at_end, j1 + 1, j1 + 2)
    for r in np.flatnonzero(ok):
        idx = np.arange(first[r], last[r] + 1)
        A, B = P[a[r]], P[b[r]]
        ab = B - A
        lam = np.clip((P[idx] - A) @ ab / max(float(ab @ ab), 1e-300), 0.0, 1.0)
        off = np.linalg.norm(P[idx] - (A + lam[:, None] * ab), axis=1)
        if off.max() > TINY_OFFSET_TOL * tol_mm:
            continue
        if O is not None:
            w = O[a[r]] + lam[:, None] * (O[b[r]] - O[a[r]])
            w /= np.linalg.norm(w, axis=1, keepdims=True)
            if np.linalg.norm(O[idx] - w, axis=1).max() > AXIS_TOL_RAD:
                continue
        keep[idx] = False
    return keep


def chord_allowance(P_mm: np.ndarray, tol_mm: float) -> np.ndarray:
    r"""How far the spline may leave each chord of the CL polyline [mm].

    A CAM system writes points *on* the surface and accepts the chord between two of them
    within its chordal tolerance: where the points curve smoothly, the surface (and a smooth
    spline through the points) bulges from the chord by about its sagitta,

    .. math:: \delta_i = L_i^2 \kappa_i / 8,

    with :math:`\kappa_i` the smaller of the curvatures of the circles through the chord's end
    points and their neighbours. Pulling the spline onto the chord there would put a kink in
    the motion at every point (jerk spikes in the rotary axes) and take it *off* the surface.
    So each chord allows ``tol_mm`` plus ``SAGITTA_SLACK`` times its sagitta, the sagitta at
    most ``SAGITTA_CAP_MM``. A straight chord next to a bend (curvature 0 at one end: a CAM
    line meeting an arc, linear output with kinks) keeps ``tol_mm`` alone.
    """
    P = np.asarray(P_mm, dtype=float)
    n = P.shape[0]
    if n < 3:
        return np.full(max(n - 1, 0), tol_mm)
    a, b = P[1:-1] - P[:-2], P[2:] - P[1:-1]
    la, lb, lc = (np.linalg.norm(v, axis=1) for v in (a, b, P[2:] - P[:-2]))
    area2 = np.linalg.norm(np.cross(a, b), axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        kappa = np.nan_to_num(2.0 * area2 / (la * lb * lc))
    kappa = np.concatenate([kappa[:1], kappa, kappa[-1:]])  # the end points: their neighbour's
    L = np.linalg.norm(np.diff(P, axis=0), axis=1)
    sag = L ** 2 * np.minimum(kappa[:-1], kappa[1:]) / 8.0
    return tol_mm + np.minimum(SAGITTA_SLACK * sag, SAGITTA_CAP_MM)


def _fit(P: np.ndarray, O: np.ndarray | None, orig: np.ndarray, smoothing_mm: float | None,
         dropped: tuple[np.ndarray, np.ndarray] | None = None) -> PathSpline:
    """Splines through all of P (original CL points at ``orig``).

    ``dropped = (P_cl, keep)``: the segment's CL points and which of them P holds (at
    ``orig``); the others (tiny blocks' ends, :func:`fit_mask`) get the arc length of their
    distance from the kept point before them.
    """
    n = P.shape[0]
    chord = np.linalg.norm(np.diff(P, axis=0), axis=1)
    u = np.concatenate([[0.0], np.cumsum(chord)])
    closed = n >= 7 and chord.sum() > 0 and np.linalg.norm(P[-1] - P[0]) <= 1e-9 * max(1.0, u[-1])
    if O is not None:
        closed = closed and np.allclose(O[0], O[-1], atol=1e-12)
    k = _degree(n)
    if smoothing_mm and n > k + 1:
        tck, _ = interpolate.splprep(P.T, u=u, k=k, s=n * smoothing_mm ** 2, per=int(closed), quiet=2)
        pos = interpolate.BSpline(tck[0], np.asarray(tck[1]).T, tck[2])
    else:
        pos = _interp(u, P, k, closed)
    breaks_u = np.unique(np.clip(pos.t, u[0], u[-1]))
    # Arc length per knot span, as PathSpline.arc_length integrates it (the integral's
    # expansion at t = 1, where every T_k is 1); cumulative sums give s at the breaks.
    span_len = 0.5 * np.diff(breaks_u) * _arc_chebyshev(pos, breaks_u).sum(axis=1)
    breaks_s = np.concatenate([[0.0], np.cumsum(span_len)])
    tmp = PathSpline(pos, None, breaks_u, breaks_s, np.zeros(n), float(breaks_s[-1]))
    s_cl = tmp.arc_length(u)
    s_cl[0], s_cl[-1] = 0.0, tmp.length_mm
    ori = _interp(s_cl, O, k, closed) if O is not None else None
    if dropped is None or dropped[1].all():
        return PathSpline(pos, ori, breaks_u, breaks_s, s_cl[orig], tmp.length_mm, s_cl, np.asarray(orig))
    P_cl, keep = dropped
    prev = np.cumsum(keep) - 1                       # kept point at or before each CL point
    base = np.asarray(orig)[prev]
    out = np.flatnonzero(~keep)
    # u along the chord from the kept point before: the dropped points lie on it.
    u_out = u[base[out]] + np.linalg.norm(P_cl[out] - P_cl[np.flatnonzero(keep)[prev[out]]], axis=1)
    nxt = np.asarray(orig)[np.minimum(prev[out] + 1, orig.size - 1)]
    u_out = np.minimum(u_out, u[nxt])
    s_all_cl = s_cl[base].copy()
    s_all_cl[out] = tmp.arc_length(u_out)
    s_all_cl = np.maximum.accumulate(np.clip(s_all_cl, 0.0, tmp.length_mm))
    s_fit = np.concatenate([s_cl, s_all_cl[out]])
    order = np.argsort(s_fit, kind="stable")
    pos_in_fit = np.empty(order.size, dtype=int)
    pos_in_fit[order] = np.arange(order.size)
    cl_index = np.empty(keep.size, dtype=int)
    cl_index[keep] = pos_in_fit[np.asarray(orig)]
    cl_index[out] = pos_in_fit[n + np.arange(out.size)]
    return PathSpline(pos, ori, breaks_u, breaks_s, s_all_cl, tmp.length_mm, s_fit[order], cl_index)


def _interp(x: np.ndarray, y: np.ndarray, k: int, closed: bool) -> interpolate.BSpline:
    """Interpolating spline of degree k; periodic for closed paths (first point == last)."""
    if closed:
        y = y.copy()
        y[-1] = y[0]
        return interpolate.make_interp_spline(x, y, k=k, bc_type="periodic")
    return interpolate.make_interp_spline(x, y, k=k)


def polyline_deviation(path: PathSpline, P_mm: np.ndarray, samples: int = 6) -> np.ndarray:
    """Largest distance from the spline to each chord of the CL polyline [mm], one per chord.

    Sampled inside every interval between fitted points, so ringing on a long densified
    chord is not missed.
    """
    P = np.asarray(P_mm, dtype=float)
    s_fit = path.s_fit_mm if path.s_fit_mm is not None else path.s_cl_mm
    cl = path.cl_index if path.cl_index is not None else np.arange(P.shape[0])
    t = np.arange(1, samples) / samples
    s = (s_fit[:-1, None] + np.diff(s_fit)[:, None] * t).ravel()
    chord = np.repeat(np.searchsorted(cl, np.arange(s_fit.size - 1), side="right") - 1, t.size)
    X = path.point(s)  # (the value alone: the jet of four derivatives costs four evaluations)
    a, ab = P[chord], P[chord + 1] - P[chord]
    lam = np.clip(np.einsum("nk,nk->n", X - a, ab) / np.maximum(np.einsum("nk,nk->n", ab, ab), 1e-300), 0, 1)
    d = np.linalg.norm(X - (a + lam[:, None] * ab), axis=-1)
    out = np.zeros(P.shape[0] - 1)
    np.maximum.at(out, chord, d)
    return out


def corner_indices(P_mm: np.ndarray, angle_rad: float) -> np.ndarray:
    """Interior CL points where the polyline turns by more than ``angle_rad``.

    A spline through a sharp CAM corner overshoots it by about 0.2 x chord x angle, so the
    pipeline stops there (exact stop) and fits each side on its own.
    """
    d = np.diff(np.asarray(P_mm, dtype=float), axis=0)
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    turn = np.arccos(np.clip(np.einsum("ij,ij->i", d[1:], d[:-1]), -1.0, 1.0))
    return np.flatnonzero(turn > angle_rad) + 1
