"""Feed schedules of cutting segments: optimised (or constant) feed, its time law and reports.

A Schedule answers what the writers need: time and feed at any s, and per-grid predictions.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import FeedoptError
from .feed import FeedSpline, TimeLaw, _interval_times, constant_feed_law, feed_time_law, law_nodes
from .machine import Machine
from .optimize import Problem, setup
from .refine import optimize_segment


@dataclass
class Schedule:
    """A timed cutting segment.

    ``feed`` is the optimised spline (None for a constant schedule); ``law`` the time law
    sampled at the servo period; ``problem`` holds the evaluation grid for predictions.
    """

    segment: object
    sampled: TimeLaw | None
    problem: Problem
    feed: FeedSpline | None = None
    constant_mm_s: float | None = None
    period_s: float = 1e-3

    def set_feed(self, feed: FeedSpline) -> None:
        """Replace the feed; the time law and time table follow it."""
        self.feed = feed
        self.sampled = None
        self.__dict__.pop("_cache", None)
        self.__dict__.pop("_predicted", None)

    def release_law(self) -> None:
        """Forget an optimised feed's sampled time law (every servo sample: the largest array
        of a long segment); it is computed again, the same, if asked for."""
        if self.feed is not None:
            self.sampled = None

    @property
    def law(self) -> TimeLaw:
        """The time law at the servo period, computed when first asked for (it is long)."""
        if self.sampled is None:
            self.sampled = feed_time_law(self.feed, self.period_s)
        return self.sampled

    @property
    def servo_law(self):
        """The time law at the servo period for a pass over its samples: an optimised feed's
        as Hermite nodes evaluated a window at a time (:class:`feed.NodeLaw`; a long program's
        samples would take hundreds of megabytes), a constant feed's as sampled."""
        if self.feed is None:
            return self.law
        if self.sampled is not None:
            return self.sampled
        return law_nodes(self.feed, self.period_s)

    @property
    def duration_s(self) -> float:
        if self.feed is None:
            return self.law.duration_s
        return float(self._nodes[1][-1])

    def time_at(self, s_mm: np.ndarray) -> np.ndarray:
        """t(s) [s]: exact integral for an optimised feed, the sampled law otherwise."""
        s = np.asarray(s_mm, dtype=float)
        if self.feed is None:
            return self.law.time_at(s)
        nodes, t_nodes = self._nodes
        idx = np.clip(np.searchsorted(nodes, s, side="right") - 1, 0, nodes.size - 2)
        last = idx == nodes.size - 2
        out = np.where(last, t_nodes[idx + 1] - _interval_times(self.feed, s, nodes[idx + 1]),
                       t_nodes[idx] + _interval_times(self.feed, nodes[idx], s))
        return np.clip(out, 0.0, t_nodes[-1])

    def feed_at(self, s_mm: np.ndarray) -> np.ndarray:
        """Tangential feed [mm/s] at s."""
        if self.feed is None:
            return np.interp(s_mm, self.law.s_mm, self.law.feed_mm_s)
        return self.feed.feed(s_mm)

    @property
    def _nodes(self):
        if not hasattr(self, "_cache"):
            nodes = np.linspace(0.0, self.feed.length_mm, 16 * (self.feed.knots.size - 11) + 1)
            t_nodes = np.concatenate([[0.0], np.cumsum(_interval_times(self.feed, nodes[:-1], nodes[1:]))])
            self._cache = (nodes, t_nodes)
        return self._cache

    def predictions(self) -> dict:
        """Ratios on the grid for the final feed: name -> (n,) |value/limit|, plus contour errors.

        Kept until the feed changes (:meth:`set_feed`): the guarantee loop, the fidelity figures
        and the block reports all ask, and on a long segment each evaluation runs the response
        model along it. (Whoever changes the problem's limit scales sets a feed after.)"""
        if "_predicted" not in self.__dict__:
            self._predicted = self._predictions()
        return self._predicted

    def _predictions(self) -> dict:
        prob = self.problem
        if self.feed is None:
            # A constant schedule is evaluated on the same grid through its sampled feed, with
            # derivatives of h by differences (its S-curve is not a spline in s).
            h = self.feed_at(prob.geom.s) ** 1.5
            h1 = np.gradient(h, prob.geom.s)
            h2 = np.gradient(h1, prob.geom.s)
            from .constraints import evaluate

            rs = evaluate(prob.constraints, prob.geom, h, h1, h2)
        else:
            return prob.ratio_values(self.feed.coef)
        out = {}
        for r in rs:
            for m, name in enumerate(r.names):
                out[name] = np.abs(r.value[:, m])
        return out


@dataclass(frozen=True)
class FeedCap:
    """Programmed feed [mm/s] as a function of s: block k (s_edges[k]..s_edges[k+1]) runs at
    its F (a plain object, so that schedules pickle for worker processes)."""

    s_edges: np.ndarray
    cap_mm_s: np.ndarray

    def __call__(self, s):
        s_edges, cap = self.s_edges, self.cap_mm_s
        k = np.clip(np.searchsorted(s_edges, s, side="right") - 1, 0, cap.size - 1)
        # at a block boundary the slower of the two blocks applies (the feed cannot jump)
        on_edge = np.isin(s, s_edges[1:-1])
        prev = cap[np.maximum(k - 1, 0)]
        return np.where(on_edge, np.minimum(cap[k], prev), cap[k])

    def steps(self) -> np.ndarray:
        """The block edges where the feed changes (between blocks of different F)."""
        return self.s_edges[1:-1][self.cap_mm_s[1:] != self.cap_mm_s[:-1]]


def feed_cap_function(s_edges: np.ndarray, feed_mm_min: np.ndarray) -> FeedCap:
    """Programmed feed as a function of s: block k (s_edges[k]..s_edges[k+1]) runs at its F."""
    cap = np.where(np.isfinite(feed_mm_min) & (feed_mm_min > 0), feed_mm_min / 60.0, np.inf)
    return FeedCap(np.asarray(s_edges, dtype=float), cap)


def schedule_segment(segment, machine: Machine, programmed_feed_mm_min: np.ndarray, *,
                     optimized: bool = True, spacing_mm: float | None = None,
                     use_programmed: bool = True, line_of=None) -> Schedule:
    """Optimise (or, with ``optimized=False``, run at constant feed) one cutting segment."""
    path = segment.path
    cap = feed_cap_function(path.s_cl_mm, programmed_feed_mm_min) if use_programmed else np.inf
    if not optimized:
        prob = setup(path, machine, cap, spacing_mm, segment.c_start, use_programmed)
        v = machine.tangential.vmax
        prog = programmed_feed_mm_min[np.isfinite(programmed_feed_mm_min) & (programmed_feed_mm_min > 0)]
        if use_programmed and prog.size:
            v = min(v, float(prog.min()) / 60.0)
        law = constant_feed_law(path.length_mm, v, machine.tangential.amax, machine.tangential.jmax,
                                machine.servo_period_s)
        return Schedule(segment, law, prob, None, v, machine.servo_period_s)
    feed, prob = optimize_segment(path, machine, cap, spacing_mm, segment.c_start, use_programmed)
    # (the schedule's predictions are these ratios: on a long segment one evaluation of the
    # response model along it costs a second)
    preds = prob.ratio_values(feed.coef)
    r = max((float(v.max()) for v in preds.values()), default=0.0)
    f_inner = feed.feed(prob.geom.s[1:-1])
    if r > 1.0 + 1e-9 or f_inner.size and f_inner.min() <= 1e-6 * machine.tangential.vmax:
        k = int(np.argmin(f_inner)) + 1
        s_bad = float(prob.geom.s[k])
        name = max(preds, key=lambda n: preds[n][k])
        where = f" near line {line_of(s_bad)}" if line_of else ""
        raise FeedoptError(f"no feasible feed{where} (s = {s_bad:.3f} mm): {name} cannot be met "
                           "even at a crawl; check that limit in the machine file")
    sc = Schedule(segment, None, prob, feed, period_s=machine.servo_period_s)
    sc._predicted = preds
    return sc
