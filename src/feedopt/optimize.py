r"""The feed problem of one segment on its grid: the feed spline h = f^(3/2), the grid and its
geometry, every constraint's ratios along it, the cycle time :math:`T = \int ds / f`.

slp.py improves a feasible feed on it (start.py finds one); refine.py follows the first solve.
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np
from scipy import sparse

from .constraints import STATE_CHUNK, Constraint, Ratios, build_constraints, evaluate, kinematic
from .feed import FEED_DEGREE, basis_matrices, feed_knots, span_points
from .geometry import GridGeometry, grid_geometry
from .knots import default_knots
from .machine import Machine
from .path import PathSpline

GRID_PER_SPAN = 6
#: a path chord shorter than this many uniform grid intervals puts its ends and midpoint on
#: the grid (a short chord with a large rotary step is a feature narrower than a knot span)
SHORT_CHORD = 3.0
#: share of the contour limits the servo-response model plans below: the model is the loops'
#: own response, but sampled on the optimizer's grid (a ratio may peak REFINE_TOL above it
#: between grid points) and continuous where the servo holds each command for a period
RESPONSE_MARGIN = 0.005
#: every how many grid points :meth:`Problem.worst_since` keeps the response model's state, and
#: how many loop memories after a change of the feed it evaluates the ratios again
ENTRY_EVERY, SINCE_MEMORIES = 256, 6.0
_GL_X, _GL_W = np.polynomial.legendre.leggauss(6)


@dataclass
class Problem:
    """One cutting segment's feed problem: grid, basis matrices, constraints."""

    path: PathSpline
    machine: Machine
    knots: np.ndarray
    geom: GridGeometry
    constraints: list[Constraint]
    quad_B: sparse.csr_matrix
    quad_w: np.ndarray
    n_coef: int
    band: tuple = ()
    band_start: np.ndarray | None = None
    stats: dict = field(default_factory=dict)
    #: grid points whose rows the LP always takes (the rest only where a ratio peaks)
    on_uniform: np.ndarray | None = None
    #: dense band of the quadrature design matrix and its first columns
    quad_band: tuple = ()
    #: upper bounds on the control points from the programmed and tangential feed caps
    coef_cap: np.ndarray | None = None
    #: what ``setup`` was called with, so the refinement can rebuild the grid
    setup_args: tuple = ()
    #: points added to the grid where a ratio peaked between grid points
    extra_s: np.ndarray = field(default_factory=lambda: np.zeros(0))
    #: for a :meth:`part`: its first grid point's index on the segment's grid, that grid's
    #: size and the axes at the segment's start (the response model's static terms)
    grid_offset: int = 0
    grid_size: int | None = None
    q_first: np.ndarray | None = None

    @property
    def n_grid(self) -> int:
        """Grid points of the whole segment (of which a part holds a stretch)."""
        return self.geom.s.size if self.grid_size is None else self.grid_size

    @property
    def first_q(self) -> np.ndarray:
        """The machine axes at the segment's start."""
        return self.geom.q[0] if self.q_first is None else self.q_first

    def part(self, g_a: int, g_b: int) -> "Problem":
        """The problem on grid points g_a..g_b alone, for a stretch of windows solved in another
        process (slp.py): its grid indices count from g_a; the control points, the quadrature
        and the feed caps stay the segment's."""
        idx = np.arange(g_a, g_b + 1)
        return replace(self, path=None, geom=self.geom.subset(idx), quad_B=None, stats={}, setup_args=(),
                       band=tuple(B[idx] for B in self.band), band_start=self.band_start[idx],
                       on_uniform=self.on_uniform[idx], extra_s=np.zeros(0), grid_offset=self.grid_offset + g_a,
                       grid_size=self.n_grid, q_first=self.first_q)

    def jet(self, coef):
        """h, h', h'' on the whole grid."""
        return tuple(_band_eval(B, self.band_start, coef) for B in self.band)

    def compact(self) -> None:
        """Keep of the grid's geometry only what the verification and the block reports read
        (the grid, its limit scales and feed caps): the rest of a long segment's geometry is
        hundreds of megabytes, and it is made again (:meth:`expand`) when anything asks for it,
        as a repair of the guarantee loop does."""
        if isinstance(self.geom, GridGeometry):
            g = self.geom
            self.geom = _LeanGrid(self, g.s, g.feed_cap_mm_s, g.scale_position, g.scale_orientation,
                                  g.scale_drive)

    def expand(self) -> None:
        """The whole geometry again after :meth:`compact` (the same grid: :func:`setup`
        with the same arguments), with the limit scales as they are now."""
        lean = self.geom
        if not isinstance(lean, _LeanGrid):
            return
        full = rebuilt(self).geom
        self.geom = replace(full, scale_position=lean.scale_position, scale_orientation=lean.scale_orientation,
                            scale_drive=lean.scale_drive)

    def release(self) -> None:
        """Free the grid's arrays (a long segment's problem holds hundreds of megabytes) before
        the next problem of the segment is built; :func:`rebuilt` makes this one again."""
        self.geom = self.quad_B = self.band_start = self.on_uniform = self.coef_cap = None
        self.band = self.quad_band = ()

    @property
    def nonlocal_constraints(self) -> list:
        """The constraints a window evaluates from its entry state (the response model)."""
        return [c for c in self.constraints if getattr(c, "nonlocal_", False)]

    @property
    def memory_s(self) -> float:
        """How long [s] a change of the motion shows in the response model's errors: five time
        constants of its slowest mode (e^-5 of it is left); 0 without the model."""
        nl = self.nonlocal_constraints
        return 5.0 / max(nl[0].response.sys.slowest_rate, 1e-9) if nl else 0.0

    def _rows_jet(self, coef, idx: np.ndarray):
        """h, h', h'' at the grid points idx alone (a window's share of :meth:`jet`)."""
        st = self.band_start[idx]
        return tuple(_band_eval(B[idx], st, coef) for B in self.band)

    def response_entry(self, coef, g0: int, known: tuple | None = None) -> np.ndarray:
        """The response model's modal state at grid point g0, from rest at the segment start,
        or from a state ``known = (g, x)`` at an earlier grid point g (the feed before g0 must
        be the one that state was found with): a window's entry costs the stretch since the
        last window's entry, not the whole path before it."""
        g, x0 = known if known is not None and known[0] <= g0 else (0, None)
        c = self.nonlocal_constraints[0]
        if g == g0:
            return x0 if x0 is not None else np.zeros(c.response.sys.p.size, dtype=c.response.sys.p.dtype)
        # in pieces of STATE_CHUNK points (the first window of a partial sweep starts from
        # rest at the segment's start: its modal states at once would take gigabytes)
        while g < g0:
            b = min(g0, g + STATE_CHUNK)
            idx = np.arange(g, b + 1)
            h, h1, h2 = self._rows_jet(coef, idx)
            h = np.maximum(h, 0.0)
            geom = self.geom.rows(g, b)
            x, _ = c.response.states(geom.s, h, h1, kinematic(geom, h, h1, h2), x0, g == 0, False)
            x0, g = x[-1], b
        return x0

    def index_after(self, coef, g1: int, span_s: float) -> int:
        """The first grid point more than ``span_s`` seconds after grid point g1 along the
        feed (the last one if the segment ends sooner)."""
        from .response import _interval_times

        n = self.geom.s.size
        a, acc, step = g1, 0.0, 256
        while a < n - 1:
            b = min(n - 1, a + step)
            idx = np.arange(a, b + 1)
            h, h1, _ = self._rows_jet(coef, idx)
            dt, _ = _interval_times(self.geom.s[idx], np.maximum(h, 0.0), h1, a == 0, b == n - 1)
            c = acc + np.cumsum(dt)
            k = int(np.searchsorted(c, span_s, side="right"))
            if k < dt.size:
                return a + k + 1
            acc, a, step = float(c[-1]), b, step * 2
        return n - 1

    def ratios(self, coef) -> list[Ratios]:
        h, h1, h2 = self.jet(coef)
        return evaluate(self.constraints, self.geom, np.maximum(h, 0.0), h1, h2)

    def ratio_values(self, coef) -> dict:
        """Every ratio's |value| on the grid, name -> (n,), evaluated STATE_CHUNK grid points at
        a time (the partials of every ratio of a long segment's grid at once would take
        gigabytes); the response model runs along the whole segment once."""
        out: dict = {}
        for g, _, rs, _ in self._pieces(coef, 0, self.geom.s.size - 1, None):
            skip = 0 if g == 0 else 1  # (a piece's first row is the last one's last)
            for r in rs:
                for m, name in enumerate(r.names):
                    out.setdefault(name, []).append(np.abs(r.value[skip:, m]))
        return {k: np.concatenate(v) for k, v in out.items()}

    def pointwise_worst(self, coef) -> np.ndarray:
        """The largest |ratio| at every grid point."""
        # (each constraint's largest as it comes: a quarter faster than every ratio kept)
        return self._worst_rows(coef, 0, self.geom.s.size - 1, None)[0]

    def worst_since(self, coef, seen: tuple | None = None) -> tuple:
        """:meth:`pointwise_worst` as ``seen = (coef, worst, states)``, the states of the
        response model at every ENTRY_EVERY-th grid point; given the ``seen`` of an earlier
        feed, only the grid points whose ratios the change can move are evaluated again.

        Those run from the first entry before the changed control points' supports to
        SINCE_MEMORIES loop memories (:attr:`memory_s`) after them, from the state kept there:
        past that, e^-30 of the change's effect is left (the largest ratio moves by 1e-13 of the
        change there). A repair that lowers the feed at a few places costs the stretches around
        them, not the whole segment.
        """
        n = self.geom.s.size
        if seen is None or seen[0].shape != coef.shape or seen[1].size != n:
            worst, states = self._worst_rows(coef, 0, n - 1, None)
            return coef.copy(), worst, states
        last, worst, states = seen
        moved = np.flatnonzero(last != coef)
        if not moved.size:
            return seen
        s, knots = self.geom.s, self.knots
        span = SINCE_MEMORIES * self.memory_s
        stretches: list = []
        for run in np.split(moved, np.flatnonzero(np.diff(moved) > 1) + 1):
            lo = int(np.searchsorted(s, knots[run[0]], side="left"))
            hi = min(int(np.searchsorted(s, knots[min(run[-1] + FEED_DEGREE + 1, knots.size - 1)], side="right")),
                     n - 1)
            a = (lo // ENTRY_EVERY) * ENTRY_EVERY if self.nonlocal_constraints else lo
            b = self.index_after(coef, hi, span) if span > 0 else hi
            if stretches and a <= stretches[-1][1]:
                stretches[-1][1] = max(stretches[-1][1], b)
            else:
                stretches.append([a, b])
        worst, states = worst.copy(), dict(states)
        for a, b in stretches:
            w, found = self._worst_rows(coef, a, b, states.get(a) if a > 0 else None)
            worst[a:b + 1] = w
            states.update(found)
        return coef.copy(), worst, states

    def _worst_rows(self, coef, a: int, b: int, x0) -> tuple[np.ndarray, dict]:
        """The largest |ratio| at grid points a..b, the response model run from the state x0
        at a (rest at the segment's start); and its states at the ENTRY_EVERY-th grid points
        among them."""
        worst = np.empty(b - a + 1)
        states: dict = {}
        for g, e, rs, x in self._pieces(coef, a, b, x0):
            worst[g - a:e - a + 1] = np.max(np.column_stack([np.abs(r.value).max(axis=1) for r in rs]), axis=1)
            if x is not None:
                for k in range(-(-g // ENTRY_EVERY) * ENTRY_EVERY, e + 1, ENTRY_EVERY):
                    states[k] = x[k - g].copy()
        return worst, states

    def _pieces(self, coef, a: int, b: int, x0):
        """Every constraint's ratios at grid points a..b, STATE_CHUNK points a piece: yields
        (g, e, ratios, modal states or None) for grid points g..e, the response model run from
        the state x0 at a (rest at the segment's start). A piece's first row is the last
        piece's last (the state carries over there)."""
        # (a part's ends are the segment's only where they meet them, its static terms count
        # from the segment's first axes)
        off, n = self.grid_offset, self.n_grid
        q0 = self.first_q
        nl = self.nonlocal_constraints
        local = [c for c in self.constraints if not getattr(c, "nonlocal_", False)]
        g = a
        while True:
            e = min(b, g + STATE_CHUNK)
            idx = np.arange(g, e + 1)
            h, h1, h2 = self._rows_jet(coef, idx)
            h = np.maximum(h, 0.0)
            geom = self.geom.rows(g, e)
            kin = kinematic(geom, h, h1, h2)
            rs = [c.ratios(geom, kin) for c in local]
            x = None
            if nl:
                resp = nl[0].response
                end = off + e == n - 1
                x, _ = resp.states(geom.s, h, h1, kin, x0, off + g == 0, end)
                err = resp.errors(x, kin, geom.q, q0)
                tail = resp.tail(x[-1], self.geom.q[-1] - q0) if end else None
                rs += [c.map_errors(geom, err, tail=tail) for c in nl]
                x0 = x[-1]
            yield g, e, rs, x
            if e >= b:
                return
            g = e

    def max_ratio(self, coef) -> float:
        return float(self.pointwise_worst(coef).max())

    def time(self, coef) -> tuple[float, np.ndarray]:
        """Cycle time by Gauss quadrature inside every knot span, and its gradient."""
        h = np.maximum(self.quad_B @ coef, 1e-12)
        T = float(self.quad_w @ h ** (-2 / 3))
        grad = self.quad_B.T @ (self.quad_w * (-2 / 3) * h ** (-5 / 3))
        return T, grad


class _LeanGrid:
    """A compacted problem's grid (:meth:`Problem.compact`): s, the feed caps and the limit
    scales (the arrays the guarantee loop scales in place); asking for anything else makes
    the whole geometry again, and hands it that."""

    def __init__(self, owner: Problem, s, feed_cap_mm_s, scale_position, scale_orientation, scale_drive):
        self.owner, self.s, self.feed_cap_mm_s = owner, s, feed_cap_mm_s
        self.scale_position, self.scale_orientation, self.scale_drive = scale_position, scale_orientation, scale_drive

    def __getattr__(self, name):
        # (only for what the instance lacks; never for special names, which copying and
        # pickling look up before the instance is whole)
        if name.startswith("__") or "owner" not in self.__dict__:
            raise AttributeError(name)
        self.owner.expand()
        return getattr(self.owner.geom, name)


def setup(path: PathSpline, machine: Machine, feed_cap_mm_s=np.inf, spacing_mm: float | None = None,
          c_start: float | None = None, programmed_feed: bool = True,
          extra_s: np.ndarray | None = None) -> Problem:
    """Build the feed problem of one segment (grid of GRID_PER_SPAN points per knot span, plus
    ``extra_s``: points where a ratio peaked between the grid points of an earlier solve)."""
    if spacing_mm is None:
        knots = default_knots(path, machine, c_start, feed_cap_mm_s)
    elif np.ndim(spacing_mm):
        knots = np.asarray(spacing_mm, dtype=float)  # a knot vector (refine sets up again)
    else:
        knots = feed_knots(path.length_mm, float(spacing_mm))
    inner = np.unique(knots)
    s = span_points(inner, GRID_PER_SPAN)
    # The path's own points and the midpoints between them join the grid: a short CL chord
    # with a large rotary step is a feature far narrower than the knot spacing.
    fit = path.s_fit_mm if path.s_fit_mm is not None else path.s_cl_mm
    # Starting from rest, the ratios change on the scale of the distance from the end: the
    # first and last spans get points crowding toward the ends too.
    crowd = (np.arange(1, 16) / 16.0) ** 2
    s = np.unique(np.concatenate([s, (inner[1] - inner[0]) * crowd, path.length_mm - (inner[-1] - inner[-2]) * crowd]))
    if extra_s is not None and extra_s.size:
        s = np.unique(np.concatenate([s, extra_s]))
    # A forced C flip (kinematics.BranchPlan) turns C by pi over a fraction of a knot span:
    # the points that resolve it join the grid, so the limits and the response model's input
    # see the flip's rotary motion.
    feature = getattr(c_start, "feature_s", None)
    if feature is not None and feature.size:
        s = np.unique(np.concatenate([s, np.clip(feature, 0.0, path.length_mm)]))
    uniform = s
    s = np.unique(np.concatenate([s, *_short_chords(fit, inner), _feed_steps(feed_cap_mm_s, path.length_mm)]))
    cap = feed_cap_mm_s(s) if callable(feed_cap_mm_s) else np.broadcast_to(feed_cap_mm_s, s.shape)
    geom = grid_geometry(path, machine, s, cap, c_start=c_start)
    a, b = inner[:-1], inner[1:]
    xq = (0.5 * (a + b)[:, None] + 0.5 * (b - a)[:, None] * _GL_X).ravel()
    wq = (0.5 * (b - a)[:, None] * _GL_W).ravel()
    Bq = basis_matrices(knots, xq)[0]
    has_cap = bool(np.isfinite(cap).any())
    cons = build_constraints(machine, programmed_feed=programmed_feed and has_cap)
    if any(getattr(c, "nonlocal_", False) for c in cons):
        geom.scale_position[:] = geom.scale_orientation[:] = 1.0 - RESPONSE_MARGIN
    n = knots.size - FEED_DEGREE - 1
    # Each grid row touches FEED_DEGREE + 1 consecutive control points: keep the three design
    # matrices as dense bands, so linearised constraint rows are assembled with numpy alone.
    start = np.clip(np.searchsorted(knots, s, side="right") - 1 - FEED_DEGREE, 0, n - FEED_DEGREE - 1)
    # (the sparse matrices only to take the bands from: the bands are all the problem keeps)
    band = tuple(_band(M, start) for M in basis_matrices(knots, s))
    qstart = np.clip(np.searchsorted(knots, xq, side="right") - 1 - FEED_DEGREE, 0, n - FEED_DEGREE - 1)
    prob = Problem(path, machine, knots, geom, cons, Bq, wq, n, band, start,
                   on_uniform=np.isin(s, uniform), quad_band=(_band(Bq, qstart), qstart),
                   setup_args=(path, machine, feed_cap_mm_s, knots, c_start, programmed_feed),
                   extra_s=np.zeros(0) if extra_s is None else np.asarray(extra_s, dtype=float))
    # The programmed and tangential feed caps are constraints on the grid (and between its
    # points, refine); a control point may not pass the largest cap over its support. The
    # least cap there would hold the feed to the slower block for six spans around every
    # change of F: G93 programs change F at every block, and lost half their time to it.
    vcap = np.minimum(cap, machine.tangential.vmax)
    prob.coef_cap = (-_support_min(prob, -vcap)) ** 1.5
    return prob


def _feed_steps(feed_cap_mm_s, length_mm: float) -> np.ndarray:
    """Where the programmed feed steps (:meth:`~feedopt.schedule.FeedCap.steps`; none for a
    cap without steps): the slower block's F holds at the edge itself, and only a grid point
    there holds it exactly (between grid points the refinement's tolerance applies)."""
    steps = getattr(feed_cap_mm_s, "steps", None)
    if steps is None:
        return np.zeros(0)
    inner = steps()
    return inner[(inner > 0.0) & (inner < length_mm)]


def _short_chords(fit: np.ndarray, inner: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The path points at the ends of chords shorter than SHORT_CHORD uniform grid intervals of
    their knot span, and those chords' midpoints.

    Along a longer chord the uniform grid already has SHORT_CHORD points or more, and the
    check between grid points (refine.py) looks four times finer still: its points would
    only add grid (the 8k wound path's grid was 38% path points).
    """
    if fit.size < 2:
        return fit, fit[:0]
    chord = np.diff(fit)
    mid = 0.5 * (fit[1:] + fit[:-1])
    span = np.clip(np.searchsorted(inner, mid, side="right") - 1, 0, inner.size - 2)
    short = chord < SHORT_CHORD * np.diff(inner)[span] / GRID_PER_SPAN
    ends = np.zeros(fit.size, dtype=bool)
    ends[:-1] |= short
    ends[1:] |= short
    return fit[ends], mid[short]


def rebuilt(prob: Problem) -> Problem:
    """The problem ``prob`` was set up as (after :meth:`Problem.release`), with its stats."""
    out = setup(*prob.setup_args, prob.extra_s)
    out.stats = prob.stats
    return out


def _band(M, start: np.ndarray) -> np.ndarray:
    """Dense (rows, FEED_DEGREE + 1) band of a design matrix whose row r starts at start[r]."""
    cols = start[:, None] + np.arange(FEED_DEGREE + 1)
    rows = np.arange(start.size)[:, None]
    return np.asarray(M[rows, cols].todense() if hasattr(M[rows, cols], "todense") else M[rows, cols])


# -- sequential linear programming -------------------------------------------------------------

def _support_min(prob: Problem, values: np.ndarray) -> np.ndarray:
    """For every control point, the least grid value over its support."""
    k = prob.knots
    n = prob.n_coef
    s = prob.geom.s
    lo = np.searchsorted(s, k[:n], side="left")
    hi = np.searchsorted(s, k[FEED_DEGREE + 1: FEED_DEGREE + 1 + n], side="right")
    return np.asarray([values[a:max(b, a + 1)].min() for a, b in zip(lo, hi)])


def restore(prob: Problem, coef: np.ndarray, rounds: int = 6) -> tuple[np.ndarray, float]:
    """Make a slightly infeasible iterate feasible by lowering the feed only where it is.

    Every ratio scales at least like h^(2/3), so dividing h by r^(3/2) around a violation
    fixes it; a few local rounds, then a global scale as the guarantee.
    """
    for _ in range(rounds):
        worst = prob.pointwise_worst(coef)
        r = float(worst.max())
        if r <= 1.0:
            return coef, r
        fac = np.where(worst > 1.0, worst ** -1.5 * 0.995, 1.0)
        coef = coef * _support_min(prob, fac)
    r = prob.max_ratio(coef)
    if r > 1.0:
        coef = coef * r ** -1.5 * 0.999
        r = prob.max_ratio(coef)
    return coef, r


def _band_eval(band: np.ndarray, start: np.ndarray, coef: np.ndarray) -> np.ndarray:
    return (band * coef[start[:, None] + np.arange(FEED_DEGREE + 1)]).sum(axis=1)
