r"""What follows a segment's first solve, and the segment's whole optimisation in order.

The limits between the grid points (peaks found between them join the grid, the feed is made
feasible there and re-optimised) and the second solve on knots split by time.
"""
from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from .errors import FeedoptError
from .feed import FEED_DEGREE, FeedSpline, basis_matrices
from .geometry import grid_geometry
from .halves import halved
from .knots import split_by_time
from .machine import Machine
from .optimize import _GL_X, Problem, _support_min, rebuilt, setup
from .slp import solve
from .workers import Shared, share, sharing
from .start import _spread_min, initial_feed, lift
from .path import PathSpline

#: grid intervals checked at once for peaks between the grid points, and every how many grid
#: points a check keeps the response model's state (for the next check to start from)
BETWEEN_PIECE, ENTRY_EVERY = 4096, 256
#: grid intervals a piece's geometry reaches past its ends (more than a tracking lag)
BETWEEN_MARGIN = 64
#: points per grid interval (less one) that look for ratios peaking between grid points, the
#: excess tolerated there, and the rounds of adding such peaks to the grid
REFINE_SUB, REFINE_TOL, REFINE_ROUNDS = 4, 2e-3, 3
#: the second solve runs when the first leaves more than this share of its time with no
#: predicted ratio within FREE_MARGIN of its limit (the verifier's free time, on the grid)
SPLIT_FREE_SHARE, FREE_MARGIN = 0.10, 0.10
#: the taper's later rounds (:func:`_taper_down`): round k lowers h by r^(-3/4 (1 + HARDEN k)),
#: by no more than FLOOR beyond r^(-3/4), with a flat bottom WIDEN k control points wider
TAPER_HARDEN, TAPER_WIDEN, TAPER_FLOOR = 4.0, 4, 0.97
#: the taper's flank widths in control points, tried in turn: on the knots split by time a
#: span is a fraction of the first solve's, and the public boat's slowest segment needed 64
#: (with 4 and 8 alone it was scaled as a whole, twice, and every window solved again)
TAPERS = (4, 8, 16, 32, 64)
#: a check between the grid points after a change looks this many loop memories past it
#: (Problem.memory_s leaves e^-5 of a change's effect on the state, this e^-10)
CHECK_MEMORY = 2.0


@dataclass(frozen=True)
class BetweenCheck:
    """What a check between the grid points saw, so that the next one can look again only
    where the feed has changed since (:func:`between_grid_peaks`)."""

    coef: np.ndarray
    #: the grid checked and, per grid interval, the largest ratio between its ends
    s: np.ndarray
    worst: np.ndarray
    #: the response model's state at every ENTRY_EVERY-th grid point and where a piece of the
    #: check started (grid s -> state; None at the segment's start, which starts from rest)
    entries: dict


def between_grid_peaks(prob: Problem, coef: np.ndarray, sub: int = REFINE_SUB, tol: float = REFINE_TOL,
                       last: BetweenCheck | None = None) -> tuple[np.ndarray, BetweenCheck]:
    """Points between the grid points where a ratio exceeds 1 + tol (the largest in each
    interval), and what the check saw.

    The limits are imposed on the grid; ratios with sharp features (axis jerk and the contour
    error where the curvature steps) can peak between its points. ``sub - 1`` points in each
    interval find those peaks. ``last`` is the check of the same segment before its grid
    gained points and the feed changed around them: then only the stretches where the feed
    or the grid differs, each with the loops' memory after it, are checked again
    (:func:`_changed`), each from the response model's state where the last check passed its
    start; the intervals outside them keep what the last check found there (no peak: every
    peak it found is a point of this grid, inside a stretch).
    """
    s0 = prob.geom.s
    n_int = s0.size - 1
    stretches = _changed(prob, coef, last, tol) if last is not None else None
    worst = np.empty(n_int)
    entries: dict = {}
    if stretches is None:
        stretches = [(0, n_int, None)]
    else:
        # outside the stretches the intervals and the states are the last check's
        worst[:] = _last_worst(last, s0)
        entries = dict(last.entries)
        for i0, i1, _ in stretches:
            entries = {k: x for k, x in entries.items() if not s0[i0] < k <= s0[i1]}
    peaks = []
    for (i0, i1, _), (vals, found) in zip(stretches, _between(prob, coef, stretches, sub)):
        entries.update(found)
        if not vals.size:
            continue
        worst[i0:i1] = vals.max(axis=1)
        k = vals.argmax(axis=1)
        rows = np.flatnonzero(vals[np.arange(k.size), k] > 1.0 + tol)
        idx = i0 + rows
        peaks.append(s0[idx] + (s0[idx + 1] - s0[idx]) * ((k[rows] + 1) / sub))
    prob.stats["_between_max"] = float(worst.max()) if worst.size else 0.0
    peaks = np.concatenate(peaks) if peaks else np.zeros(0)
    return peaks, BetweenCheck(coef.copy(), s0.copy(), worst, entries)


def _changed(prob: Problem, coef: np.ndarray, last: BetweenCheck, tol: float):
    """The stretches of grid intervals (i0, i1) whose check can differ from ``last``'s, each
    with the response state at grid point i0, in order of s; None when the shortcut does not
    apply (other knots, a grid point lost, a peak of the last check outside them).

    A stretch covers a run of control points that changed (their supports) or a point the
    grid gained, and CHECK_MEMORY loop memories after it (:attr:`Problem.memory_s`). It
    starts at the last grid point before it where the last check kept the state it found,
    along the same feed as now; stretches that meet are joined."""
    s0, knots = prob.geom.s, prob.knots
    if last.coef.shape != coef.shape or not np.all(np.isin(last.s, s0)):
        return None
    n_int = s0.size - 1
    moved = np.flatnonzero(last.coef != coef)
    runs = np.split(moved, np.flatnonzero(np.diff(moved) > 1) + 1) if moved.size else []
    ranges = [(knots[r[0]], knots[min(r[-1] + FEED_DEGREE + 1, knots.size - 1)]) for r in runs]
    ranges += [(x, x) for x in s0[~np.isin(s0, last.s)]]
    if not ranges:
        return []
    kept = np.array(sorted(last.entries))
    out = []
    for lo, hi in sorted(ranges):
        start = float(kept[np.searchsorted(kept, lo, side="right") - 1])
        i0 = int(np.searchsorted(s0, start))
        g = min(int(np.searchsorted(s0, hi, side="left")), n_int)
        end = prob.index_after(coef, g, CHECK_MEMORY * prob.memory_s) if prob.memory_s > 0 else g
        i1 = min(max(end, g) + 1, n_int)
        if out and i0 <= out[-1][1]:
            out[-1] = (out[-1][0], max(out[-1][1], i1), out[-1][2])
        else:
            out.append((i0, i1, last.entries[start]))
    # the last check's peaks all lie inside (it found them, and they joined this grid)
    inside = np.zeros(n_int, dtype=bool)
    for i0, i1, _ in out:
        inside[i0:i1] = True
    if np.any(_last_worst(last, s0)[~inside] > 1.0 + tol):
        return None
    return out


def _last_worst(last: BetweenCheck, s0: np.ndarray) -> np.ndarray:
    """The last check's largest ratio in each interval of the grid s0 (that grid with points
    added: an interval split since gets the value of the one it was split from)."""
    return last.worst[np.minimum(np.searchsorted(last.s, s0[:-1], side="right") - 1, last.worst.size - 1)]


def _between(prob: Problem, coef: np.ndarray, stretches: list, sub: int) -> list:
    """For every stretch (i0, i1, x0) of grid intervals: the ratios (i1 - i0, sub - 1) at the
    points between grid points i..i+1, i0 <= i < i1, the response model run from the state x0
    at grid point i0 (rest where i0 = 0); and the states it passed at its pieces' starts and
    every ENTRY_EVERY-th grid point (grid s -> state).

    A stretch is checked in pieces of BETWEEN_PIECE intervals (the denser grid's geometry and
    ratios of a long segment at once would take gigabytes), each from the grid's own response
    state at its start: the pieces are independent, and the idle workers lent to this process
    take some (:func:`workers.share`), with the same result wherever a piece runs."""
    s0 = prob.geom.s
    path, machine, cap, _, c_start, _ = prob.setup_args
    local = [c for c in prob.constraints if not getattr(c, "nonlocal_", False)]
    nonlocal_ = prob.nonlocal_constraints
    scales = {name: getattr(prob.geom, name) for name in ("scale_position", "scale_orientation", "scale_drive")}
    tasks = []  # (stretch, a, b, state at grid point a)
    for j, (i0, i1, x0) in enumerate(stretches):
        known = None if x0 is None else (i0, x0)
        for a in range(i0, i1, BETWEEN_PIECE):
            x = x0 if a == i0 else (prob.response_entry(coef, a, known) if nonlocal_ else None)
            if a != i0 and nonlocal_:
                known = (a, x)
            tasks.append((j, a, min(i1, a + BETWEEN_PIECE), x))

    def args(k):
        _, a, b, x = tasks[k]
        # the geometry reaches BETWEEN_MARGIN intervals past the piece's ends, so that a point
        # near them sees the path's bend and turn beyond them as the whole grid's would
        ea, eb = max(a - BETWEEN_MARGIN, 0), min(b + BETWEEN_MARGIN, s0.size - 1)
        return (common, prob.knots, coef, s0[ea:eb + 1], a - ea, b - ea,
                {n: None if v is None else v[ea:eb + 1] for n, v in scales.items()},
                prob.geom.q[0], x, b == s0.size - 1, sub, a)

    # what every piece needs goes to a worker once (the path of a 60k-point segment is a
    # pickle of 17 MB), the rest with each piece
    with sharing((path, machine, cap, c_start, local, nonlocal_), len(tasks) > 1) as common:
        done = share(_between_task, len(tasks), args)
    out = [[np.empty((i1 - i0, sub - 1)), {}] for i0, i1, _ in stretches]
    for (j, a, b, _), (vals, found) in zip(tasks, done):
        i0 = stretches[j][0]
        out[j][0][a - i0:b - i0] = vals
        out[j][1].update(found)
    return [tuple(o) for o in out]


def _between_task(common: Shared, knots, coef, s_ext, a, b, scales, q_first, x0, at_end, sub, g0):
    """:func:`_between_piece` with the path, machine, feed cap, start branch and constraints
    that every piece shares (a task of :func:`_between`)."""
    path, machine, cap, c_start, local, nonlocal_ = common.obj
    return _between_piece(path, machine, cap, c_start, knots, coef, s_ext, a, b, scales, local, nonlocal_,
                          q_first, x0, at_end, sub, g0)


def _between_piece(path: PathSpline, machine: Machine, cap, c_start, knots: np.ndarray, coef: np.ndarray,
                   s_ext: np.ndarray, a: int, b: int, scales: dict, local: list, nonlocal_: list,
                   q_first: np.ndarray, x0, at_end: bool, sub: int, g0: int):
    """One piece of :func:`_between` (a task for a worker): grid points a..b of the stretch
    s_ext of the grid (g0 the grid index of a), the response model from the state x0 at a
    (from rest at the segment's start, g0 = 0)."""
    from .constraints import kinematic

    t = np.arange(1, sub) / sub
    between = s_ext[:-1, None] + np.diff(s_ext)[:, None] * t
    s_dense = np.concatenate([np.column_stack([s_ext[:-1], between]).ravel(), s_ext[-1:]])
    capv = cap(s_dense) if callable(cap) else np.broadcast_to(cap, s_dense.shape)
    geom = grid_geometry(path, machine, s_dense, capv, c_start=c_start).subset(np.arange(a * sub, b * sub + 1))
    s_piece = geom.s
    for name, scale in scales.items():
        # the guarantee loop's local scales hold between grid points as at their neighbours
        if scale is not None:
            getattr(geom, name)[:] = np.interp(s_piece, s_ext, scale)
    h, h1, h2 = (M @ coef for M in basis_matrices(knots, s_piece))
    h = np.maximum(h, 0.0)
    kin = kinematic(geom, h, h1, h2)
    rs = [c.ratios(geom, kin) for c in local]
    entries = {float(s_ext[a]): x0}
    if nonlocal_:
        resp = nonlocal_[0].response
        x, _ = resp.states(geom.s, h, h1, kin, x0, g0 == 0, at_end)
        e = resp.errors(x, kin, geom.q, q_first)
        tail = resp.tail(x[-1], geom.q[-1] - q_first) if at_end else None
        rs += [c.map_errors(geom, e, tail=tail) for c in nonlocal_]
        # (grid point g is row (g - g0) * sub of the piece's states, s_ext[a + g - g0])
        for g in range(-(-g0 // ENTRY_EVERY) * ENTRY_EVERY, g0 + b - a + 1, ENTRY_EVERY):
            entries[float(s_ext[a + g - g0])] = x[(g - g0) * sub].copy()
        entries[float(s_ext[b])] = x[-1].copy()
    w = np.max(np.column_stack([np.abs(r.value).max(axis=1) for r in rs]), axis=1)
    return w[:-1].reshape(-1, sub)[:, 1:], entries


def _taper_down(prob: Problem, coef: np.ndarray, rounds: int = 8, tapers: tuple = TAPERS) -> np.ndarray | None:
    """Feasible again after grid points were added, by lowering the feed around each violation
    with flanks a few control points wide (a sheer local dip would break the jerk limits, and
    the series model's jerk terms, on its flanks), wider flanks if that fails or a round makes
    the largest ratio worse (the flanks are then too steep for the knots). The first round
    lowers h by r^(-3/4), the exact fix for a ratio growing like f^2; later rounds lower what
    is still above harder and over a wider flat bottom (TAPER_HARDEN, TAPER_FLOOR,
    TAPER_WIDEN). None when it does not get there."""
    seen = None  # (each round evaluates again only around what the last one lowered)
    for taper in tapers:
        trial, last = coef, np.inf
        for k in range(rounds):
            seen = prob.worst_since(trial, seen)
            worst = seen[1]
            top = float(worst.max())
            if top <= 1.0:
                return trial
            if top > last:
                break
            last = top
            # What is still above its limit after a round is mostly the loops' response to a
            # dip's own flanks (the feed change before the point), which a deeper dip of the
            # same width only sharpens: the 60k-point wound path had three such points rise
            # 1.009 -> 1.029 over eight rounds of r^(-3/4), and the segment was scaled as a
            # whole instead (and all its windows solved again). Round k lowers by at most
            # TAPER_FLOOR more, over a flat bottom TAPER_WIDEN k control points wider.
            extra = np.maximum(worst ** (-0.75 * TAPER_HARDEN * k), TAPER_FLOOR)
            core = _support_min(prob, np.where(worst > 1.0, worst ** -0.75 * extra * 0.998, 1.0))
            core = _spread_min(core, TAPER_WIDEN * k)
            fac = core.copy()
            for d in range(1, taper + 1):
                ramp = 1.0 - (1.0 - core) * (1.0 - d / (taper + 1))
                fac[d:] = np.minimum(fac[d:], ramp[:-d])
                fac[:-d] = np.minimum(fac[:-d], ramp[d:])
            trial = trial * fac
    return None


def _scale_down(prob: Problem, coef: np.ndarray, rounds: int = 8) -> np.ndarray | None:
    """Feasible again by one scale on the whole segment (no new flanks anywhere), or None."""
    for _ in range(rounds):
        r = prob.max_ratio(coef)
        if r <= 1.0:
            return coef
        coef = coef * (r ** -0.75 * 0.999)
    return None


def refine(prob: Problem, coef: np.ndarray, rounds: int = REFINE_ROUNDS, max_iter: int = 8,
           max_loss: float = 0.05) -> tuple[Problem, np.ndarray]:
    """Exchange method for the limits between grid points: add the points where a ratio peaks
    above its limit to the grid, make the feed feasible there again and re-optimise; until no
    interval breaks a limit by more than REFINE_TOL, or the rounds run out.

    Feasibility comes from a local dip with tapered flanks (then only the windows the new
    points touch are re-optimised) or else from one scale on the segment (then all windows
    are). When neither costs less than ``max_loss`` of the cycle time the refinement stops
    there and keeps the last schedule, feasible on its own grid; ``stats`` records the
    largest ratio left between grid points either way.
    """
    stats = prob.stats
    peaks, check = between_grid_peaks(prob, coef)
    for _ in range(rounds):
        if peaks.size == 0:
            break
        T = prob.time(coef)[0]
        # the candidate's grid is built in the place of this one's (made again if kept)
        prob.release()
        cand = setup(*prob.setup_args, np.concatenate([prob.extra_s, peaks]))
        cand.stats = stats
        new = np.isin(cand.geom.s, peaks)
        only = _support_min(cand, (~new).astype(float)) == 0.0
        trial = _taper_down(cand, coef)
        if trial is None or cand.time(trial)[0] > (1 + max_loss) * T:
            trial, only = _scale_down(cand, coef), None
        if trial is None or cand.time(trial)[0] > (1 + max_loss) * T:
            stats["refine_gave_up"] = True
            del cand, trial
            prob = rebuilt(prob)
            break
        stats["refined_points"] = stats.get("refined_points", 0) + int(peaks.size)
        prob, coef = cand, solve(cand, trial, max_iter=max_iter, only=only, sweeps=1)
        peaks, check = between_grid_peaks(prob, coef, last=check)
    # what the last check found, on the schedule kept
    stats["between_grid_max_ratio"] = stats.pop("_between_max")
    return prob, coef


def free_spans(prob: Problem, coef: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """Per knot span, its time [s] at the feed and whether a grid interval in it has no
    predicted ratio within FREE_MARGIN of its limit; and that free share of the cycle time."""
    inner = np.unique(prob.knots)
    h = np.maximum(prob.quad_B @ coef, 1e-12)
    # quad points come span by span, _GL_X.size to a span
    span_t = (prob.quad_w * h ** (-2 / 3)).reshape(-1, _GL_X.size).sum(axis=1)
    s = prob.geom.s
    worst = prob.pointwise_worst(coef)
    mid = 0.5 * (s[1:] + s[:-1])
    # (midpoint rule: the ends' zero feed would make the trapezoid's time infinite)
    dt = np.diff(s) * np.maximum(basis_matrices(prob.knots, mid)[0] @ coef, 1e-12) ** (-2 / 3)
    free = (worst[1:] < 1.0 - FREE_MARGIN) & (worst[:-1] < 1.0 - FREE_MARGIN)
    span_of = np.clip(np.searchsorted(inner, mid, side="right") - 1, 0, inner.size - 2)
    free_span = np.bincount(span_of[free], minlength=inner.size - 1) > 0
    share = float((dt * free).sum() / max(dt.sum(), 1e-300))
    return span_t, free_span, share


def split_knots(prob: Problem, coef: np.ndarray) -> np.ndarray | None:
    """The feed's knots with the slow spans of the free stretches split by time
    (:func:`knots.split_by_time`), or None when the first solve leaves little free time
    (SPLIT_FREE_SHARE) or no span to split. The first feed is exactly a spline of the new
    knots, so the second solve starts from it and re-optimises only where knots were added.
    """
    span_t, free_span, share = free_spans(prob, coef)
    prob.stats["free_share_first"] = share
    if share <= SPLIT_FREE_SHARE:
        return None
    return split_by_time(prob.knots, span_t, free_span)


def resolve_split(prob: Problem, coef: np.ndarray, max_iter: int = 40) -> tuple[Problem, np.ndarray]:
    """Second solve on knots split by time (:func:`split_knots`), from the first's feed; the
    first is kept when there is nothing to split or the second is not faster."""
    knots = split_knots(prob, coef)
    if knots is None:
        return prob, coef
    path, machine, cap, _, c_start, programmed = prob.setup_args
    # the split knots' grid is built in the place of the first one's (made again if kept)
    prob.release()
    cand = setup(path, machine, cap, knots, c_start, programmed, prob.extra_s)
    cand.stats = prob.stats
    # exact: the old spline lies in the new knots' space, and the grid determines it
    from scipy.sparse.linalg import spsolve

    B = basis_matrices(knots, cand.geom.s)[0]
    h_old = basis_matrices(prob.knots, cand.geom.s)[0] @ coef
    start = spsolve((B.T @ B).tocsc(), B.T @ h_old)
    start = np.clip(start, 0.0, None)
    start[0] = start[-1] = 0.0
    # the first feed's time (on the new knots' quadrature: near the ends, where h -> 0, the
    # old one's differs), which the second solve has to beat
    T_old = cand.time(start)[0]
    if cand.max_ratio(start) > 1.0:
        # the new grid points see the old feed between the old ones
        start = _taper_down(cand, start)
        if start is None:
            del cand
            return rebuilt(prob), coef
    inner = np.unique(knots)
    added = inner[~np.isin(inner, prob.knots)]
    # the control points whose support holds an added knot are re-optimised
    first = np.searchsorted(knots, added, side="left") - FEED_DEGREE - 1
    only = np.zeros(cand.n_coef, dtype=bool)
    for d in range(FEED_DEGREE + 2):
        only[np.clip(first + d, 0, cand.n_coef - 1)] = True
    lp_before = cand.stats.get("lp", 0)
    new = solve(cand, start, max_iter=max_iter, only=only, sweeps=1)
    cand, new = refine(cand, new)
    cand.stats["split_lp"] = cand.stats.get("lp", 0) - lp_before
    cand.stats["split_spans"] = int(inner.size - 1)
    if cand.time(new)[0] >= T_old:
        del cand
        return rebuilt(prob), coef
    return cand, new


def optimize_segment(path: PathSpline, machine: Machine, feed_cap_mm_s=np.inf,
                     spacing_mm: float | None = None, c_start: float | None = None,
                     programmed_feed: bool = True, max_iter: int = 40) -> tuple[FeedSpline, Problem]:
    """Time-optimal feed (within the SLP tolerance) for one segment, feasible on the grid."""
    prob = setup(path, machine, feed_cap_mm_s, spacing_mm, c_start, programmed_feed)
    with halved(prob) as worst:
        coef0 = initial_feed(prob, worst=worst)
        if not np.any(coef0 > 0):
            raise FeedoptError("no feasible feed: some limit cannot be met even at a crawl")
        prob.stats["start_time_s"] = prob.time(coef0)[0]
        coef0 = lift(prob, coef0, worst=worst)
    prob.stats["initial_time_s"] = prob.time(coef0)[0]
    t0 = time.perf_counter()
    # One sweep: the windows overlap by a third, and a second sweep gained at most 1.2e-4 of
    # the cycle time on every bundled and public input and 2.9e-4 on a 60k-point wound path
    # (at about 15% of the solve's cost)
    coef = solve(prob, coef0, max_iter=max_iter, sweeps=1)
    prob, coef = refine(prob, coef)
    if spacing_mm is None and prob.nonlocal_constraints:
        # (with the servo-response model: under the series and two-axis models the guarantee
        # loop moves the limits afterwards, so their free time does not say where the feed is
        # slow, and split knots would multiply the cost of every round)
        prob, coef = resolve_split(prob, coef, max_iter)
    prob.stats["seconds"] = time.perf_counter() - t0
    return FeedSpline(prob.knots, coef, path.length_mm), prob
