r"""The feed optimizer: minimise cycle time :math:`T = \int ds / f` under every limit.

Sequential linear programming with HiGHS (lp.py, warm-started) on the control points of the
feed spline h = f^(3/2), from a feasible start (start.py), with a trust region and a
feasibility-keeping step acceptance: every accepted iterate satisfies all constraints on the
grid. What follows the first solve (the limits between grid points, knots split by time) is in
refine.py.
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np
from scipy import sparse

from .constraints import STATE_CHUNK, Constraint, Ratios, build_constraints, evaluate, kinematic
from .feed import FEED_DEGREE, basis_matrices, feed_knots, span_points
from .geometry import GridGeometry, grid_geometry
from .knots import default_knots
from .lp import WindowLP
from .machine import Machine
from .path import PathSpline

GRID_PER_SPAN = 6
ROW_THRESHOLD = 0.5
#: the response model's rows start at this ratio: a step of the trust region (h up by at most
#: RHO_MAX, the feed by 31%) raises an error growing like f^2 by at most 1.72x, so a point
#: further from its limit cannot reach it in one step (and a step that breaks one anyway
#: gets that point's row and is solved again)
NONLOCAL_THRESHOLD, NONLOCAL_STRIDE = 0.5, 3
RHO_START, RHO_MAX = 0.3, 0.5
RHO_GROW = 1.5
#: HiGHS meets a row to about 1e-7; an iterate resting on a limit then breaks it by that much
POLISH_TOL = 1e-6
#: share of the contour limits the servo-response model plans below: the model is the loops'
#: own response, but sampled on the optimizer's grid (a ratio may peak REFINE_TOL above it
#: between grid points) and continuous where the servo holds each command for a period
RESPONSE_MARGIN = 0.005
#: grid points whose ratios (with their partials) are evaluated at once along a whole segment
POINT_CHUNK = 32768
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
            geom = self.geom.subset(idx)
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
        """Every ratio's |value| on the grid, name -> (n,), evaluated POINT_CHUNK grid points at
        a time (the partials of every ratio of a long segment's grid at once would take
        gigabytes); the response model runs along the whole segment once."""
        h, h1, h2 = self.jet(coef)
        h = np.maximum(h, 0.0)
        n = h.size
        nl = self.nonlocal_constraints
        local = [c for c in self.constraints if not getattr(c, "nonlocal_", False)]
        if nl:
            e, x_last = nl[0].segment_errors(self.geom, h, h1, h2)
            tail = nl[0].response.tail(x_last, self.geom.q[-1] - self.geom.q[0])
        out: dict = {}
        for a in range(0, n, POINT_CHUNK):
            idx = np.arange(a, min(n, a + POINT_CHUNK))
            g = self.geom.subset(idx)
            kin = kinematic(g, h[idx], h1[idx], h2[idx])
            rs = [c.ratios(g, kin) for c in local]
            if nl:
                last = idx[-1] == n - 1
                rs += [c.map_errors(g, e[idx], tail=tail if last else None) for c in nl]
            for r in rs:
                for m, name in enumerate(r.names):
                    out.setdefault(name, []).append(np.abs(r.value[:, m]))
        return {k: np.concatenate(v) for k, v in out.items()}

    def pointwise_worst(self, coef) -> np.ndarray:
        """The largest |ratio| at every grid point."""
        return np.max(np.column_stack(list(self.ratio_values(coef).values())), axis=1)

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
    s = np.unique(np.concatenate([s, fit, 0.5 * (fit[1:] + fit[:-1])]))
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


class _Window:
    """The part of the problem that control points lo..hi-1 influence."""

    def __init__(self, prob: Problem, lo: int, hi: int, coef: np.ndarray | None = None,
                 entry: tuple | None = None):
        self.prob, self.lo, self.hi = prob, lo, hi
        w = FEED_DEGREE
        st = prob.band_start
        self.g = np.flatnonzero((st + w >= lo) & (st < hi))
        self.nonlocal_ = prob.nonlocal_constraints
        if self.nonlocal_:
            # The response model has memory: the window starts at the last grid point its
            # control points do not move (its state is fixed) and reaches past the last one
            # they move by the loops' memory, where the error they cause has died away.
            g0 = max(int(self.g[0]) - 1, 0)
            g1 = int(self.g[-1])
            g_end = prob.index_after(coef, g1, prob.memory_s)
            self.g = np.arange(g0, max(g_end, g1) + 1)
            self.x_entry = prob.response_entry(coef, g0, entry)
            #: the entry state, for the next window of a sweep to start from
            self.entry = (g0, self.x_entry)
            self.at_start, self.at_end = g0 == 0, self.g[-1] == prob.geom.s.size - 1
            self.q_start = prob.geom.q[0]
        self.geom = prob.geom.subset(self.g)
        #: the control points the window's grid points depend on (a cache key)
        self.cols = slice(int(st[self.g[0]]), int(st[self.g[-1]]) + w + 1)
        self._last = None
        self.band = tuple(B[self.g] for B in prob.band)
        self.start = st[self.g]
        qb, qs = prob.quad_band
        self.q = np.flatnonzero((qs + w >= lo) & (qs < hi))
        self.qband, self.qstart = qb[self.q], qs[self.q]
        self.qw = prob.quad_w[self.q]
        self.on_uniform = prob.on_uniform[self.g]
        self.coef_cap = prob.coef_cap[lo:hi]

    def ratios(self, coef, jac: bool = False):
        """Every constraint's ratios on the window's grid points; with ``jac`` the non-local
        ones carry their dense Jacobian over the window's control points."""
        from .constraints import kinematic

        h, h1, h2 = (_band_eval(B, self.start, coef) for B in self.band)
        h = np.maximum(h, 0.0)
        kin = kinematic(self.geom, h, h1, h2)
        out = [c.ratios(self.geom, kin) for c in self.prob.constraints if not getattr(c, "nonlocal_", False)]
        if self.nonlocal_:
            resp = self.nonlocal_[0].response
            # A trial that is accepted is linearised next: keep what its evaluation computed
            # (the states' partials cost little beside the states themselves).
            key = coef[self.cols].tobytes()
            if self._last is not None and self._last[0] == key:
                x, aux = self._last[1]
            else:
                x, aux = resp.states(self.geom.s, h, h1, kin, self.x_entry, self.at_start, self.at_end, want=True)
                self._last = (key, (x, aux))
            e = resp.errors(x, kin, self.geom.q, self.q_start)
            dE = resp.sensitivities(aux, x, kin, self.band, self.start, self.lo, self.hi - self.lo) if jac else None
            tail = None
            if self.at_end:
                tail = resp.tail(x[-1], self.geom.q[-1] - self.q_start,
                                 resp.last_state_sensitivity if jac else None)
            out += [c.map_errors(self.geom, e, dE, tail) for c in self.nonlocal_]
        return out

    def worst(self, coef) -> float:
        return max(float(np.abs(r.value).max()) if r.value.size else 0.0 for r in self.ratios(coef))

    def pointwise(self, coef) -> np.ndarray:
        """The largest |ratio| at every grid point of the window."""
        return np.max(np.column_stack([np.abs(r.value).max(axis=1) for r in self.ratios(coef)]), axis=1)

    def polish(self, coef, pointwise):
        """Lower the window's control points under grid points whose ratio exceeds 1 by no more
        than POLISH_TOL (the LP's own tolerance), by the ratio's h^(2/3) scaling."""
        over = pointwise > 1.0
        fac = np.ones(self.hi - self.lo)
        cols = self.start[over][:, None] + np.arange(FEED_DEGREE + 1) - self.lo
        vals = np.broadcast_to((pointwise[over] ** -1.5 * (1 - 1e-9))[:, None], cols.shape)
        inside = (cols >= 0) & (cols < fac.size)
        np.minimum.at(fac, cols[inside], vals[inside])
        out = coef.copy()
        out[self.lo:self.hi] *= fac
        return out

    def time(self, coef):
        h = np.maximum(_band_eval(self.qband, self.qstart, coef), 1e-12)
        T = float(self.qw @ h ** (-2 / 3))
        gq = self.qw * (-2 / 3) * h ** (-5 / 3)
        cols = self.qstart[:, None] + np.arange(FEED_DEGREE + 1)
        # (bincount sums in the order add.at does, at a fraction of its cost)
        grad = np.bincount(cols.ravel(), weights=(self.qband * gq[:, None]).ravel(), minlength=self.prob.n_coef)
        return T, grad[self.lo:self.hi]

    def rows(self, rs, threshold, forced):
        """Linearised rows of the limits near binding: at the uniform grid points, where a
        ratio peaks between them, and where an earlier step broke a limit (``forced``)."""
        vals, starts, rhs, keys = [], [], [], []
        dense, dense_rhs, dense_keys = [], [], []
        B0, B1, B2 = self.band
        #: grid points with a row in this LP (a step that breaks a limit elsewhere needs rows there)
        self.row_points = np.zeros(self.g.size, dtype=bool)
        for ci, r in enumerate(rs):
            p = 1.0 / r.degree
            for m in range(r.value.shape[1]):
                y = r.value[:, m]
                for sign in ((1.0, -1.0) if r.signed else (1.0,)):
                    key0 = ((ci * 256 + m) * 2 + (sign < 0)) << 32
                    z = sign * y
                    # Between the uniform points the path's own points only add a row where
                    # they peak: elsewhere their rows nearly repeat their neighbours'.
                    zp = np.concatenate([z[:1], z, z[-1:]])  # (np.pad costs 30x more)
                    peak = (z >= zp[:-2]) & (z >= zp[2:])
                    if r.jac is not None:
                        # A filtered error moves wherever a step changes the motion before it,
                        # so points further from their limit get rows too; it is smooth along
                        # the grid, so every NONLOCAL_STRIDE-th point and the peaks suffice.
                        every = np.arange(z.size) % NONLOCAL_STRIDE == 0
                        sel = np.flatnonzero((z > NONLOCAL_THRESHOLD) & (every | peak | forced))
                    else:
                        sel = np.flatnonzero((z > threshold) & (self.on_uniform | peak | forced))
                    self.row_points[sel] = True
                    if sel.size and r.jac is not None:
                        rows_ = sign * r.jac[sel]
                        keep = np.any(rows_ != 0.0, axis=1)
                        dense.append(rows_[keep])
                        dense_rhs.append(_room(z[sel][keep], p))
                        dense_keys.append(key0 + self.g[sel][keep])
                    elif sel.size:
                        vals.append(sign * (r.dh[sel, m][:, None] * B0[sel] + r.dh1[sel, m][:, None] * B1[sel]
                                            + r.dh2[sel, m][:, None] * B2[sel]))
                        starts.append(self.start[sel])
                        rhs.append(_room(z[sel], p))
                        keys.append(key0 + self.g[sel])
        blocks, rhs_all, keys_all = [], [], []
        if vals:
            V = np.vstack(vals)
            cols = np.concatenate(starts)[:, None] + np.arange(FEED_DEGREE + 1) - self.lo
            inside = (cols >= 0) & (cols < self.hi - self.lo)
            # rows the window's control points do not touch (its ends, and the stretch it
            # reaches past them for the response model's memory) constrain nothing
            touch = np.any(inside & (V != 0.0), axis=1)
            V, cols, inside = V[touch], cols[touch], inside[touch]
            V = np.where(inside, V, 0.0)
            cols = np.clip(cols, 0, self.hi - self.lo - 1)
            A = sparse.csr_matrix((V.ravel(), cols.ravel(), np.arange(0, V.size + 1, FEED_DEGREE + 1)),
                                  shape=(V.shape[0], self.hi - self.lo))
            A.sum_duplicates()
            blocks.append(A)
            rhs_all.append(np.concatenate(rhs)[touch])
            keys_all.append(np.concatenate(keys)[touch])
        if dense and sum(d.shape[0] for d in dense):
            blocks.append(sparse.csr_matrix(np.vstack(dense)))
            rhs_all.append(np.concatenate(dense_rhs))
            keys_all.append(np.concatenate(dense_keys))
        if not blocks:
            return None, None, None
        return sparse.vstack(blocks).tocsr(), np.concatenate(rhs_all), np.concatenate(keys_all)



def _room(z: np.ndarray, p: float) -> np.ndarray:
    r"""Right-hand side of a linearised row :math:`J d \le (1 - z^p) / (p z^{p-1})`.

    The row linearises :math:`r^p \le 1` (p = 1 / degree) rather than :math:`r \le 1`:
    :math:`r^p` grows linearly along every ray of control points, so a step the LP takes
    towards a limit far from binding lands near it instead of past it (the jerk, which grows
    like h^2, got half steps at every other iterate) or short of it (the velocity). At the
    limit both rows are the same.
    """
    z = np.maximum(z, 1e-12)
    return (1.0 - z ** p) / (p * z ** (p - 1.0))


def _polished(win: _Window, trial: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The trial and its pointwise ratios, with LP-tolerance excesses polished away."""
    pointwise = win.pointwise(trial)
    for _ in range(2):
        if not (1.0 < pointwise.max() <= 1.0 + POLISH_TOL):
            break
        trial = win.polish(trial, pointwise)
        pointwise = win.pointwise(trial)
    return trial, pointwise


def _solve_window(win: _Window, coef: np.ndarray, max_iter: int, tol: float, margin: float,
                  stats: dict) -> np.ndarray:
    """SLP on one window; every accepted iterate is feasible on the window's grid points."""
    lo, hi = win.lo, win.hi
    T, grad = win.time(coef)
    rho = RHO_START
    scale = max(float(coef[lo:hi].max()), 1e-9)
    small = 0
    # grid points whose rows the LP needs although they are not peaks: those a step broke
    forced = np.zeros(win.g.size, dtype=bool)
    rs = None
    lp = WindowLP()
    for _ in range(max_iter):
        stats["lp"] = stats.get("lp", 0) + 1
        if rs is None:
            # linearised at the iterate: only an accepted step moves it (a rejected or broken
            # trial solves again from the same ratios and Jacobians)
            rs = win.ratios(coef, jac=True)
        A, b, keys = win.rows(rs, ROW_THRESHOLD, forced)
        c = coef[lo:hi]
        width = rho * np.maximum(c, 0.05 * scale)
        lower = np.maximum(-width, -c)
        bounds = np.column_stack([lower, np.maximum(np.minimum(width, win.coef_cap - c), lower)])
        if lo == 0:
            bounds[0] = 0.0
        if hi == coef.size:
            bounds[-1] = 0.0
        # The margin keeps steps off the limits, but never asks more than staying put does:
        # d = 0 is always feasible, since the iterate is.
        dx = lp.solve(grad, A, None if b is None else np.maximum(b - margin, 0.0), bounds, keys)
        if dx is None:
            stats["lp_failed"] = stats.get("lp_failed", 0) + 1
            rho *= 0.5
            if rho < 1e-3:
                break
            continue
        predicted = -float(grad @ dx)
        if predicted <= 0.1 * tol * T:
            stats["lp_converged"] = stats.get("lp_converged", 0) + 1
            # The linear model finds no descent in the trust region, and d = 0 stays feasible
            # in any smaller one: a smaller region cannot find one either.
            break
        accepted = False
        step = 1.0
        trial = coef.copy()
        trial[lo:hi] = np.maximum(c + dx, 0.0)
        trial, pointwise = _polished(win, trial)
        broken = (pointwise > 1.0) & ~forced & ~win.row_points
        if broken.any():
            # the LP did not see these points' rows: add them and solve again (where it saw
            # them, its linearisation is what failed, and a shorter step is the remedy)
            stats["lp_unseen"] = stats.get("lp_unseen", 0) + 1
            forced |= broken
            continue
        worst = float(pointwise.max())
        for attempt in range(4):  # backtrack until the true constraints hold
            if worst <= 1.0:
                T_new, grad_new = win.time(trial)
                if T_new < T:
                    accepted = True
                break
            if attempt == 3:
                break
            step *= 0.5
            trial = coef.copy()
            trial[lo:hi] = np.maximum(c + step * dx, 0.0)
            trial, pointwise = _polished(win, trial)
            worst = float(pointwise.max())
        stats["lp_accepted" if accepted else "lp_rejected"] = stats.get("lp_accepted" if accepted else "lp_rejected", 0) + 1
        if step < 1.0:
            stats["lp_halved"] = stats.get("lp_halved", 0) + 1
        if accepted:
            gain = (T - T_new) / max(T, 1e-300)
            coef, T, grad, rs = trial, T_new, grad_new, None
            rho = min(RHO_MAX, rho * (RHO_GROW if step == 1.0 else 1.0))
            small = small + 1 if gain < tol else 0
            if small >= 2:
                break
        else:
            rho *= 0.5
            if rho < 1e-3:
                break
            # a rejected step that promised less than tol counts as a small one: shrinking the
            # region further would only buy less than that (the tail of a converged window)
            small = small + 1 if predicted < tol * T else 0
            if small >= 2:
                break
    stats["lp_simplex_iterations"] = stats.get("lp_simplex_iterations", 0) + lp.iterations
    stats["lp_warm"] = stats.get("lp_warm", 0) + lp.warm
    return coef


def solve(prob: Problem, coef: np.ndarray, max_iter: int = 30, tol: float = 2e-4,
          margin: float = 0.01, window: int | None = None, overlap: int | None = None, sweeps: int = 3,
          only: np.ndarray | None = None) -> np.ndarray:
    """Improve a feasible feed by SLP over overlapping windows of control points.

    Each window's LP (HiGHS) is linearised at the iterate inside a relative trust region,
    with a small margin below every active limit, and a step is only taken when the true
    constraints hold on the window's grid points. Points outside the window stay fixed, so
    f, f', f'' stay continuous across windows and the cost grows linearly with path length.
    """
    n = prob.n_coef
    stats = prob.stats
    # The response model's rows are dense over a window and its grid reaches a loop memory
    # past it: smaller windows cost less per LP than they add in windows.
    if window is None:
        window, overlap = (60, 20) if prob.nonlocal_constraints else (120, 40)
    overlap = window // 3 if overlap is None else overlap
    T0 = prob.time(coef)[0]
    history = [T0]
    stride = max(window - overlap, 1)
    starts = list(range(0, max(n - overlap, 1), stride))
    if only is not None:
        # re-optimise just the windows that contain a control point marked in ``only``
        starts = [st for st in starts if only[st:min(n, st + window)].any()]
    for sweep in range(sweeps):
        # Windows go in order of s and a window moves nothing before its entry: each entry
        # state follows from the last one's (the response model's memory, carried along).
        entry = None
        for st in starts:
            win = _Window(prob, st, min(n, st + window), coef, entry)
            entry = getattr(win, "entry", None)
            coef = _solve_window(win, coef, max_iter, tol, margin, stats)
        T = prob.time(coef)[0]
        history.append(T)
        if (history[-2] - T) / history[-2] < tol * 5:
            break
    stats.update(iterations=stats.get("lp", 0), history=history, sweeps=sweep + 1)
    return coef
