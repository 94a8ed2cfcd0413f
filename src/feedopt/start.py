"""The optimizer's feasible start: each grid point's quasi-static feed cap, graded from rest
at both ends, then lifted towards the limits where it runs far below them (slp.solve's
first iterate).
"""
from __future__ import annotations

import numpy as np

from .constraints import ContourError
from .feed import FEED_DEGREE
from .optimize import GRID_PER_SPAN, Problem, _support_min

#: the feasible start is lifted (:func:`lift`) until its ratios near this share of their
#: limits, in at most LIFT_ROUNDS rounds of at most LIFT_MAX_STEP in h each
LIFT_TARGET, LIFT_ROUNDS, LIFT_MAX_STEP = 0.85, 8, 2.0


def velocity_cap(prob: Problem, share: float = 0.5, rung=None) -> np.ndarray:
    """Pointwise feed limit [mm/s] from every constraint taken quasi-statically.

    Velocity limits in full; acceleration and jerk limits with only ``share`` of their
    budget spent on the path-curvature terms (q'' f^2, q''' f^3), the rest left for changing
    the feed; the predicted contour error at constant feed (``rung``: as for
    :func:`contour_feed_cap`).
    """
    g, m = prob.geom, prob.machine
    cap = np.full(g.s.shape, m.tangential.vmax)
    cap = np.minimum(cap, g.feed_cap_mm_s)
    with np.errstate(divide="ignore"):
        for arr, lim, p in ((g.q1, m.limit_array("vmax"), 1), (g.q2, share * m.limit_array("amax"), 2),
                            (g.q3, share * m.limit_array("jmax"), 3)):
            cap = np.minimum(cap, np.min((lim / np.abs(arr)) ** (1 / p), axis=1))
    cap = np.minimum(cap, contour_feed_cap(prob, cap, share, rung=rung))
    return np.maximum(cap, 0.0)


def contour_feed_cap(prob: Problem, cap: np.ndarray, share: float = 1.0, iterations: int = 50,
                     rung=None) -> np.ndarray:
    """Largest constant feed <= cap at every grid point whose predicted contour errors stay
    within ``share`` of their limits (bisection; each model's error grows with the feed).
    ``rung``: how the ladder of the response model runs the grid (halves.halved.rung)."""
    g = prob.geom
    # contour errors of the same loops (position and orientation) share each run of the ladder
    ladder = [c for c in prob.constraints if c.family.startswith("contour_") and hasattr(c, "feed_cap")]
    groups: dict = {}
    for c in ladder:
        groups.setdefault(id(getattr(c, "response", c)), []).append(c)
    for first, *rest in groups.values():
        cap = first.feed_cap(g, cap, share * first.limit, also=[(c, share * c.limit) for c in rest], rung=rung)
    for c in prob.constraints:
        if not c.family.startswith("contour_") or hasattr(c, "feed_cap"):
            continue
        lim = share * c.limit
        ok = c.static_eps(g, cap) <= lim
        lo, hi = np.zeros_like(cap), cap.copy()
        for _ in range(iterations):
            mid = 0.5 * (lo + hi)
            good = c.static_eps(g, mid) <= lim
            lo, hi = np.where(good, mid, lo), np.where(good, hi, mid)
        cap = np.where(ok, cap, lo)
    return cap


def _min_over_support(knots: np.ndarray, s: np.ndarray, target: np.ndarray) -> np.ndarray:
    """Control points = the least target value over each basis function's support.

    A B-spline is a convex combination of the control points whose supports contain s, so
    the spline then stays below the target everywhere on the grid.
    """
    n = knots.size - FEED_DEGREE - 1
    lo = np.searchsorted(s, knots[:n], side="left")
    hi = np.searchsorted(s, knots[FEED_DEGREE + 1: FEED_DEGREE + 1 + n], side="right")
    # running minimum over index ranges via a sparse table would be faster; supports are short
    coef = np.asarray([np.min(target[a:max(b, a + 1)]) for a, b in zip(lo, hi)])
    # Supports touching an end contain its zero; there the target rises linearly (the jerk-
    # limited start), which control points at the Greville abscissae reproduce exactly.
    greville = np.convolve(knots[1:-1], np.ones(FEED_DEGREE) / FEED_DEGREE, mode="valid")
    ends = (knots[:n] <= s[0]) | (knots[FEED_DEGREE + 1: FEED_DEGREE + 1 + n] >= s[-1])
    coef[ends] = np.interp(greville[ends], s, target)
    return coef


def _budgets(prob: Problem) -> tuple[np.ndarray, np.ndarray]:
    """Tangential acceleration and jerk budgets along the grid for the feasible start.

    Half of each drive limit as seen along the path, and a quarter of each contour limit:
    tangential acceleration and jerk move axes with different K2, K3, so they make contour
    error too, |N J (K2 o q')| f f' and |N J (K3 o q')| f (f'^2 + f f'').
    """
    g, m = prob.geom, prob.machine
    with np.errstate(divide="ignore"):
        a_eff = 0.5 * np.minimum(m.tangential.amax, np.min(m.limit_array("amax") / np.abs(g.q1), axis=1))
        j_eff = 0.5 * np.minimum(m.tangential.jmax, np.min(m.limit_array("jmax") / np.abs(g.q1), axis=1))
    K = m.K_matrix
    for c in prob.constraints:
        # (the two-axis model has no term in the tangential acceleration or jerk)
        if isinstance(c, ContourError):
            J, d = c.frame(g)
            for col in (1, 2):
                e = np.einsum("nik,nk->ni", J, K[:, col] * g.q1)
                e = e - np.einsum("ni,ni->n", e, d)[:, None] * d
                with np.errstate(divide="ignore"):
                    lim = 0.25 * c.limit / np.linalg.norm(e, axis=1)
                if col == 1:
                    a_eff = np.minimum(a_eff, lim)
                else:
                    j_eff = np.minimum(j_eff, lim)
    return a_eff, j_eff


def _graded(s: np.ndarray, cap: np.ndarray, a_eff: np.ndarray, j_eff: np.ndarray) -> np.ndarray:
    """h = f^(3/2) below the cap, reachable from rest at both ends under the budgets.

    Lipschitz envelopes (exact for a slope that varies along s): g = f^2 may change by 2 a
    per mm, and h by sqrt(4.5 j) per mm (a jerk-j start from rest has h = sqrt(4.5 j) s).
    """
    def envelope(v, slope):
        S = np.concatenate([[0.0], np.cumsum(0.5 * (slope[1:] + slope[:-1]) * np.diff(s))])
        v = np.minimum(v, np.minimum.accumulate(v - S) + S)
        return np.minimum(v, (np.minimum.accumulate((v + S)[::-1]))[::-1] - S)

    g2 = cap ** 2
    g2[0] = g2[-1] = 0.0
    g2 = envelope(g2, 2 * a_eff)
    h = envelope(np.maximum(g2, 0.0) ** 0.75, np.sqrt(4.5 * j_eff))
    return np.maximum(h, 0.0)


def initial_feed(prob: Problem, rounds: int = 16, worst=None) -> np.ndarray:
    """A feasible start: the quasi-static cap, graded by acceleration and jerk budgets.

    Where the result still breaks a limit, the cap is lowered there and the grading done
    again, so every dip keeps gentle flanks; a global scale is the last resort. ``worst``:
    :meth:`Problem.pointwise_worst` or a stand-in for it (halves.halved).
    """
    worst_of = prob.pointwise_worst if worst is None else worst
    s = prob.geom.s
    cap = velocity_cap(prob, rung=getattr(worst, "rung", None))
    a_eff, j_eff = _budgets(prob)
    span = GRID_PER_SPAN
    for _ in range(rounds):
        coef = _min_over_support(prob.knots, s, _graded(s, cap, a_eff, j_eff))
        coef[0] = coef[-1] = 0.0
        worst = worst_of(coef)
        if worst.max() <= 1.0:
            return coef
        # every ratio grows at least like f^2 away from pure velocity limits: f / sqrt(r)
        fac = np.where(worst > 1.0, 0.95 / np.sqrt(np.maximum(worst, 1.0)), 1.0)
        cap = cap * _spread_min(fac, span)
    r = prob.max_ratio(coef)
    return coef * (r ** -1.5 * 0.999 if r > 1.0 else 1.0)


def _spread_min(values: np.ndarray, span: int) -> np.ndarray:
    """The least value within ``span`` grid points of each point."""
    padded = np.pad(values, span, mode="edge")
    return np.minimum.reduce([padded[i: i + values.size] for i in range(2 * span + 1)])


def lift(prob: Problem, coef: np.ndarray, target: float = LIFT_TARGET, rounds: int = LIFT_ROUNDS,
         max_step: float = LIFT_MAX_STEP, worst=None) -> np.ndarray:
    r"""The feasible start raised where it runs far below every limit (feasible still).

    The start spends half of each acceleration and jerk budget on the feed's changes and
    holds the contour error to half its limit, so most of it runs at some 60% of the feed the
    optimizer ends at, and the first LPs of every window spend their trust region climbing.
    Along a ray of control points every ratio grows like :math:`h^{2d/3}` for a limit on the
    d-th derivative, at most like :math:`h^2` (the jerk), so the feed is raised by

    .. math::

        h \leftarrow h \cdot \min_{|j - i| \le w} \left(\frac{\rho}{r_j}\right)^{1/2}, \qquad
        \text{at least 1 and at most } c,

    with r the largest ratio at each grid point, ρ = ``target``, w a knot span's grid points
    and c = ``max_step``, and this repeated: the SLP still has room below the limits to give
    the feed its shape. A round that breaks a limit after all (the feed-change terms, the
    loops' memory) is taken back, and the target lowered around the break. ``worst``: as
    for :func:`initial_feed`.
    """
    worst_of = prob.pointwise_worst if worst is None else worst
    best, r_best = coef, worst_of(coef)
    if r_best.max() > 1.0:
        return coef
    goal = np.full(r_best.shape, float(target))
    r = r_best
    for _ in range(rounds):
        fac = _spread_min(np.clip((goal / np.maximum(r, 1e-6)) ** 0.5, 1.0, max_step), GRID_PER_SPAN)
        if fac.max() < 1.01:
            break
        trial = best * _support_min(prob, fac)
        trial[0] = trial[-1] = 0.0
        r = worst_of(trial)
        if r.max() > 1.0:
            broke = _spread_min(np.where(r > 1.0, 0.0, 1.0), 3 * GRID_PER_SPAN) == 0.0
            goal[broke] *= 0.8
            r = r_best
        else:
            best, r_best = trial, r
    return best
