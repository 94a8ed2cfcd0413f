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
from .workers import SharedSlots, lent, shared_object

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


def _second_half(ref, coef: np.ndarray) -> np.ndarray:
    """The shared second half's largest ratio at every grid point (a worker's task)."""
    return shared_object(ref).pointwise_worst(coef)


def _rung_errors(part: Problem, which: list[int], f_mm_s: float) -> list[np.ndarray]:
    """The contour errors ``which`` (indices into the problem's constraints) along a part
    of the grid that does not start the segment, run from rest at the constant feed f."""
    cs = [part.constraints[i] for i in which]
    h = np.full(part.geom.s.size, f_mm_s ** 1.5)
    z = np.zeros_like(h)
    e, _ = cs[0].segment_errors(part.geom, h, z, z, at_start=False, at_end=part.grid_offset + h.size == part.n_grid,
                                q_start=part.first_q)
    return [c.normal(part.geom, e)[0] for c in cs]


def _second_half_rung(ref, which: list[int], f_mm_s: float) -> list[np.ndarray]:
    """:func:`_rung_errors` on the shared second half (a worker's task)."""
    return _rung_errors(shared_object(ref), which, f_mm_s)


class halved:
    """``with halved(prob) as worst:`` ``worst(coef)`` is :meth:`Problem.pointwise_worst`,
    in halves on a long grid (the module's text), and ``worst.rung`` the contour errors of
    the feed cap's ladder; the second half's problem goes to the worker once, each
    evaluation then sends only the feed."""

    def __init__(self, prob: Problem):
        self.prob, self.cut = prob, _split(prob)
        self.part = self.slots = self.ref = self.pool = None

    def __enter__(self):
        if self.cut is None:
            return self
        g_mid, w = self.cut
        self.part = self.prob.part(w, self.prob.geom.s.size - 1)
        pool, n_workers = lent() or (None, 0)
        if n_workers > 0:
            self.slots = SharedSlots(0, 0)
            self.ref = self.slots.put_object(self.part)
            if self.ref is not None:
                self.pool, self.part = pool, None
        return self

    def __call__(self, coef: np.ndarray) -> np.ndarray:
        if self.cut is None:
            return self.prob.pointwise_worst(coef)
        g_mid, w = self.cut
        fut = self.pool.submit(_second_half, self.ref, coef) if self.pool is not None else None
        first = self.prob._worst_rows(coef, 0, g_mid, None)[0]
        second = fut.result() if fut is not None else self.part.pointwise_worst(coef)
        return np.concatenate([first, second[g_mid - w + 1:] + WARMUP_BOUND])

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
            fut = self.pool.submit(_second_half_rung, self.ref, which, f_mm_s) if self.pool is not None else None
            h = np.full(g_mid + 1, f_mm_s ** 1.5)
            z = np.zeros_like(h)
            e, _ = constraints[0].segment_errors(first, h, z, z, at_end=False)
            head = [c.normal(first, e)[0] for c in constraints]
            tail = fut.result() if fut is not None else _rung_errors(self.part, which, f_mm_s)
            return [np.concatenate([a, b[g_mid - w + 1:] + WARMUP_BOUND * c.limit])
                    for a, b, c in zip(head, tail, constraints)]

        return run

    def __exit__(self, *exc):
        if self.slots is not None:
            self.slots.close()
        self.part = self.slots = self.ref = self.pool = None
        return False
