r"""The feasible start's evaluations along a long grid in two halves, the second in a lent
worker of ``--jobs`` where there is one idle (start.py's rounds are each one evaluation).

The response model's states carry along the whole grid, so the second half runs its loops
from rest a warm-up before its first point: a stretch the loops take at least
``WARMUP_MEMORIES`` memories (:attr:`Problem.memory_s`) to cross at the highest feed the
segment allows, after which :math:`e^{-5 \cdot 6} \approx 10^{-13}` of the true state's effect
is left. Every ratio of the second half is raised by ``WARMUP_BOUND`` (more than that), so a
feed this finds within its limits is within them on the exact evaluation too. How the grid is
cut depends on the problem alone, so the start is the same for any number of processes.
"""
from __future__ import annotations

import numpy as np

from .optimize import Problem
from .workers import Shared, lent, sharing

#: grids of at least this many points are evaluated in halves (the 8k wound path: 28k)
HALVES_MIN_GRID = 16_000
#: loop memories of warm-up before the second half, and what its ratios are raised by
WARMUP_MEMORIES, WARMUP_BOUND = 6.0, 1e-12


def _split(prob: Problem) -> tuple[int, int] | None:
    """(first grid point of the second half, first of its warm-up), or None for one piece."""
    n = prob.geom.s.size
    if n < HALVES_MIN_GRID or not prob.nonlocal_constraints or prob.grid_size is not None:
        return None
    s = prob.geom.s
    g_mid = n // 2
    top_mm_s = min(float(prob.machine.tangential.vmax), float(np.max(prob.geom.feed_cap_mm_s)))
    reach_mm = WARMUP_MEMORIES * prob.memory_s * top_mm_s
    w = int(np.searchsorted(s, s[g_mid] - reach_mm, side="right")) - 1
    if w <= 0:
        return None
    return g_mid, w


def _second_half(part: Shared, coef: np.ndarray) -> np.ndarray:
    """The second half's largest ratio at every grid point (a worker's task, or this
    process's)."""
    return part.obj.pointwise_worst(coef)


def _second_half_rung(part: Shared, which: list[int], f_mm_s: float) -> list[np.ndarray]:
    """The contour errors ``which`` (indices into the problem's constraints) along the second
    half, which does not start the segment, run from rest at the constant feed f (a worker's
    task, or this process's)."""
    half = part.obj
    cs = [half.constraints[i] for i in which]
    return cs[0].constant_feed_errors(half.geom, f_mm_s, cs, at_start=False,
                                      at_end=half.grid_offset + half.geom.s.size == half.n_grid,
                                      q_start=half.first_q)


class halved:
    """``with halved(prob) as worst:`` ``worst(coef)`` is :meth:`Problem.pointwise_worst`,
    in halves on a long grid (the module's text), and ``worst.rung`` the contour errors of
    the feed cap's ladder; the second half's problem goes to the worker once, each
    evaluation then sends only the feed."""

    def __init__(self, prob: Problem):
        self.prob, self.cut = prob, _split(prob)
        self.part = self.sharing = self.pool = None

    def __enter__(self):
        if self.cut is None:
            return self
        g_mid, w = self.cut
        self.sharing = sharing(self.prob.part(w, self.prob.geom.s.size - 1))
        self.part = self.sharing.__enter__()
        if self.part.desc is not None:
            # the worker evaluates the second half from its file; this process needs none of it
            self.pool, self.part.obj = lent()[0], None
        return self

    def _second(self, fn, *args):
        """``fn(the second half, *args)``, on the worker from now where it holds that half, else
        here when the result is asked for: a function giving the result."""
        if self.pool is not None:
            return self.pool.submit(fn, self.part, *args).result
        return lambda: fn(self.part, *args)

    def __call__(self, coef: np.ndarray) -> np.ndarray:
        if self.cut is None:
            return self.prob.pointwise_worst(coef)
        g_mid, w = self.cut
        second = self._second(_second_half, coef)
        first = self.prob._worst_rows(coef, 0, g_mid, None)[0]
        return np.concatenate([first, second()[g_mid - w + 1:] + WARMUP_BOUND])

    def rung(self, constraints: list):
        """For ResponseContour.feed_cap: the errors of ``constraints`` along the grid at a
        constant feed, in halves as the ratios are (None on a grid of one piece)."""
        if self.cut is None:
            return None
        g_mid, w = self.cut
        prob = self.prob
        which = [next(i for i, c in enumerate(prob.constraints) if c is x) for x in constraints]
        first = prob.geom.rows(0, g_mid)

        def run(f_mm_s: float) -> list[np.ndarray]:
            second = self._second(_second_half_rung, which, f_mm_s)
            head = constraints[0].constant_feed_errors(first, f_mm_s, constraints, at_end=False)
            return [np.concatenate([a, b[g_mid - w + 1:] + WARMUP_BOUND * c.limit])
                    for a, b, c in zip(head, second(), constraints)]

        return run

    def __exit__(self, *exc):
        if self.sharing is not None:
            self.sharing.__exit__(*exc)
        self.part = self.sharing = self.pool = None
        return False
