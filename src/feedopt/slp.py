r"""The feed optimizer: minimise cycle time :math:`T = \int ds / f` under every limit, by
sequential linear programming on the control points of the feed spline h = f^(3/2).

Windows of control points in order of s, each an SLP with HiGHS (lp.py, warm-started) inside
a relative trust region, from a feasible start (start.py), with a feasibility-keeping step
acceptance: every accepted iterate satisfies all constraints on the grid (optimize.py's
problem).
"""
from __future__ import annotations

import numpy as np
from scipy import sparse

from .feed import FEED_DEGREE
from .lp import WindowLP
from .optimize import Problem, _band_eval
from .workers import share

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
            off = prob.grid_offset
            self.at_start, self.at_end = off + g0 == 0, off + self.g[-1] == prob.n_grid - 1
            self.q_start = prob.first_q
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

        # A trial that is accepted is linearised next: keep what its evaluation computed (the
        # local ratios carry their partials anyway, and the states' partials cost little
        # beside the states themselves), so the linearisation adds only the Jacobians.
        key = coef[self.cols].tobytes()
        if self._last is not None and self._last[0] == key:
            _, kin, local, model = self._last
        else:
            h, h1, h2 = (_band_eval(B, self.start, coef) for B in self.band)
            h = np.maximum(h, 0.0)
            kin = kinematic(self.geom, h, h1, h2)
            local = [c.ratios(self.geom, kin) for c in self.prob.constraints if not getattr(c, "nonlocal_", False)]
            model = None
            if self.nonlocal_:
                resp = self.nonlocal_[0].response
                x, aux = resp.states(self.geom.s, h, h1, kin, self.x_entry, self.at_start, self.at_end, want=True)
                e = resp.errors(x, kin, self.geom.q, self.q_start)
                model = (x, aux, e, [c.normal(self.geom, e) for c in self.nonlocal_])
            self._last = (key, kin, local, model)
        out = list(local)
        if model is not None:
            resp = self.nonlocal_[0].response
            x, aux, e, normals = model
            dE = resp.sensitivities(aux, x, kin, self.band, self.start, self.lo, self.hi - self.lo) if jac else None
            tail = None
            if self.at_end:
                tail = resp.tail(x[-1], self.geom.q[-1] - self.q_start,
                                 resp.last_state_sensitivity if jac else None)
            out += [c.map_errors(self.geom, e, dE, tail, nm) for c, nm in zip(self.nonlocal_, normals)]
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
        ratio peaks between them, and where an earlier step broke a limit (``forced``).
        Returns A (csr), b and each row's key (its constraint, component, sign and grid point:
        the window's LPs match their rows by it, lp.py), or three Nones without a row."""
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
                    # (a ratio has fewer than 256 components, a grid fewer than 2^32 points)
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
    A long segment's sweep runs in parts (:func:`_sweep_in_parts`), a partial one (``only``)
    too where it has windows enough.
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
    windows = _windows(0, n, window, overlap)
    if only is not None:
        # re-optimise just the windows that contain a control point marked in ``only``
        windows = [(lo, hi) for lo, hi in windows if only[lo:hi].any()]
    n_parts = (_part_count(len(windows), None if only is None else PARTIAL_PART_WINDOWS)
               if prob.nonlocal_constraints else 1)
    for sweep in range(sweeps):
        parts, seams = (_plan_parts(prob, coef, n_parts, window, overlap, None if only is None else windows)
                        if n_parts > 1 else ([], []))
        if len(parts) > 1:
            coef = _sweep_in_parts(prob, coef, parts, seams, window, overlap, max_iter, tol, margin, only)
        else:
            coef, _ = _sweep(prob, coef, windows, None, max_iter, tol, margin, stats)
        T = prob.time(coef)[0]
        history.append(T)
        if (history[-2] - T) / history[-2] < tol * 5:
            break
    stats.update(iterations=stats.get("lp", 0), history=history, sweeps=sweep + 1)
    return coef


def _windows(a: int, b: int, window: int, overlap: int) -> list[tuple[int, int]]:
    """Windows (lo, hi) of control points covering a..b-1, ``overlap`` shared by neighbours."""
    stride = max(window - overlap, 1)
    return [(st, min(b, st + window)) for st in range(a, max(b - overlap, a + 1), stride)]


def _sweep(prob: Problem, coef: np.ndarray, windows: list, entry, max_iter: int, tol: float,
           margin: float, stats: dict) -> tuple[np.ndarray, tuple | None]:
    """The windows' SLPs in order of s; returns the feed and the last window's entry state."""
    for lo, hi in windows:
        # Windows go in order of s and a window moves nothing before its entry: each entry
        # state follows from the last one's (the response model's memory, carried along).
        win = _Window(prob, lo, hi, coef, entry)
        entry = getattr(win, "entry", None)
        coef = _solve_window(win, coef, max_iter, tol, margin, stats)
    return coef, entry


#: a segment's sweep runs in parts of at least this many windows (a power of two of them)
PART_WINDOWS = 24


#: ... and a partial sweep's (only its windows that hold a marked control point) of this many
#: of those: they lie apart, and a part costs what its own grid costs to send
PARTIAL_PART_WINDOWS = 6


def _part_count(n_windows: int, least: int | None = None) -> int:
    """Parts of a sweep over ``n_windows`` windows: a power of two (two or four processes
    share them evenly), each of at least ``least`` (PART_WINDOWS); one for a short segment."""
    least = PART_WINDOWS if least is None else least
    k = 1
    while n_windows >= 2 * k * least:
        k *= 2
    return k


def _sweep_in_parts(prob: Problem, coef: np.ndarray, parts: list, seams: list, window: int, overlap: int,
                    max_iter: int, tol: float, margin: float, only: np.ndarray | None = None) -> np.ndarray:
    r"""One sweep of a long segment as independent sweeps of its ``parts`` and then of the
    ``seams`` between them (:func:`_plan_parts`); with ``only``, of their windows that hold
    a control point it marks.

    Between two parts a buffer of control points keeps its feed while the parts are solved:
    it lasts the loops' memory (:attr:`Problem.memory_s`) along that feed, so what the part
    before it changes has decayed to :math:`e^{-5}` in the state the part after it starts
    from, the same reach every window's grid has. Each part is its own problem (a stretch of
    the grid, :meth:`Problem.part`), solved here or by an idle worker of ``--jobs``
    (workers.lent); then the seams' windows optimise each buffer with its neighbours' last
    control points, each seam a problem of its own too, from the states along the parts'
    feed (a whole part lies between two seams: what one seam changes has died away long
    before the next). How the parts are cut depends on the segment alone, so the feed is the
    same for any number of processes.
    """
    n = prob.n_coef
    out = coef.copy()
    for stage in (parts, [(max(lo - overlap, 0), min(hi + overlap, n)) for lo, hi in seams]):
        todo, tasks = _part_tasks(prob, out, stage, window, overlap, max_iter, tol, margin, only)
        for (a, b), (piece, part_stats) in zip(todo, _run_parts(prob, tasks)):
            out[a:b] = piece[a:b]
            for k, v in part_stats.items():
                prob.stats[k] = prob.stats.get(k, 0) + v
    prob.stats["parts"] = prob.stats.get("parts", 0) + len(parts)
    return out


def _part_tasks(prob: Problem, coef: np.ndarray, ranges: list, window: int, overlap: int, max_iter: int,
                tol: float, margin: float, only: np.ndarray | None) -> tuple[list, list]:
    """The ranges of control points (a, b) that have windows to solve (all, or those holding
    a control point ``only`` marks), and their tasks for :func:`_run_parts`, in order of s.

    Each range's grid runs from its first window's entry to 1.5 memories past its last
    control point (its last window reaches one, along a feed its own steps barely change
    there); its problem is made when it is run (all of them at once would hold the grid
    twice), its entry state found along ``coef``."""
    st = prob.band_start
    todo, tasks, entry = [], [], None
    for a, b in ranges:
        wins = _windows(a, b, window, overlap)
        if only is not None:
            wins = [(lo, hi) for lo, hi in wins if only[lo:hi].any()]
        if not wins:
            continue
        g_a = max(int(np.searchsorted(st + FEED_DEGREE, a, side="left")) - 1, 0)
        g_b = prob.index_after(coef, _last_moved(st, b - 1), 1.5 * prob.memory_s)
        x = None
        if g_a > 0:
            entry = (g_a, prob.response_entry(coef, g_a, entry))
            x = entry[1]
        todo.append((a, b))
        tasks.append(((g_a, g_b), coef, wins, None if x is None else (0, x), max_iter, tol, margin))
    return todo, tasks


def _plan_parts(prob: Problem, coef: np.ndarray, n_parts: int, window: int, overlap: int,
                windows: list | None = None):
    """The parts' control points (a, b) and the buffers (lo, hi) between them: ``n_parts``
    of them, or half as many where a buffer (a loop memory along the feed: many control
    points on a fine grid) would leave a part less than a window. The parts are of equal
    length, or, given the ``windows`` a partial sweep solves, of as many of those each."""
    n, st = prob.n_coef, prob.band_start
    while n_parts > 1:
        seams = []
        cuts = ([round(j * n / n_parts) for j in range(1, n_parts)] if windows is None else
                [windows[round(j * len(windows) / n_parts)][0] for j in range(1, n_parts)])
        for c in cuts:
            lo = c - overlap // 2
            # the last grid point the part before moves, and the loops' memory after it
            g_need = prob.index_after(coef, _last_moved(st, lo - 1), prob.memory_s)
            seams.append((lo, max(int(st[g_need]) + FEED_DEGREE + 1, lo + 1)))
        bounds = [0] + [x for sm in seams for x in sm] + [n]
        parts = [(bounds[2 * k], bounds[2 * k + 1]) for k in range(n_parts)]
        if all(b - a >= window for a, b in parts):
            return parts, seams
        n_parts //= 2
    return [(0, n)], []


def _last_moved(band_start: np.ndarray, cp: int) -> int:
    """The last grid point whose band starts at or before control point ``cp``: the last one
    that ``cp`` moves."""
    return int(np.searchsorted(band_start, cp, side="right")) - 1


def _solve_part(prob: Problem, coef: np.ndarray, windows: list, entry, max_iter: int, tol: float,
                margin: float) -> tuple[np.ndarray, dict]:
    """One part's sweep (a task of :func:`_run_parts`): the feed and its stats."""
    stats: dict = {}
    coef, _ = _sweep(prob, coef, windows, entry, max_iter, tol, margin, stats)
    return coef, stats


def _run_parts(prob: Problem, tasks: list) -> list:
    """:func:`_solve_part` of every task ``((g_a, g_b), coef, ...)`` on its part of ``prob``
    (:meth:`Problem.part`), the idle workers lent to this process taking some
    (:func:`workers.share`)."""
    def args(k):
        (g_a, g_b), *rest = tasks[k]
        return (prob.part(g_a, g_b), *rest)

    return share(_solve_part, len(tasks), args)
