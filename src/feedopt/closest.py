"""Closest points of the reference path: the tooltip and the tool axis nearest an actual pose,
by seeded local searches and Newton's method on Hermite tables of the path's jets.

The servo simulation (simulate.py) measures its contour errors against these; the whole-path
searches (a KD-tree seeds them) check it.
"""
from __future__ import annotations

import numpy as np

from .path import PathSpline

#: candidates per sample along the path for its closest reference point (then Newton)
_SEEDS = 5
#: reference tables per mm of path
TABLE_PER_MM = 20.0


class _Hermite:
    """Cubic Hermite interpolation of several tabulated signals and their derivatives at once:
    one search of the table per query (scipy's splines each search on their own)."""

    def __init__(self, x: np.ndarray, y: np.ndarray, dy: np.ndarray):
        # y, dy: (m, c) values and s-derivatives of c signals at the m table points
        self.x = x
        h = np.diff(x)[:, None]
        d = np.diff(y, axis=0)
        # per interval: y0 + u (h y0') + u^2 (3 d - h (2 y0' + y1')) + u^3 (h (y0' + y1') - 2 d)
        # (m - 1, 4, c): one gather per query fetches an interval's four coefficients
        self.c = np.ascontiguousarray(np.stack([y[:-1], h * dy[:-1], 3 * d - h * (2 * dy[:-1] + dy[1:]),
                                                h * (dy[:-1] + dy[1:]) - 2 * d], axis=1))
        self.values = np.ascontiguousarray(self.c[:, :, :3])  # the first three signals alone

    def __call__(self, xq: np.ndarray, first3: bool = False) -> np.ndarray:
        x = self.x
        i = np.clip(np.searchsorted(x, xq, side="right") - 1, 0, x.size - 2)
        u = (xq - x[i]) / (x[i + 1] - x[i])
        U = np.empty((u.size, 4))
        U[:, 0], U[:, 1] = 1.0, u
        U[:, 2] = u * u
        U[:, 3] = U[:, 2] * u
        # (one contraction over the gathered coefficients: Horner's rule on their strided
        # columns takes five times as long)
        return np.einsum("nk,nkc->nc", U, (self.values if first3 else self.c)[i])


class Reference:
    """The reference spline's tooltip and tool axis near a stretch of path, as cubic Hermite
    tables of each jet order (value, first and second derivative in s) on a dense s grid:
    closest-point searches evaluate them instead of the splines."""

    def __init__(self, path: PathSpline, s_lo: float, s_hi: float, five_axis: bool,
                 per_mm: float = TABLE_PER_MM, extra_s: np.ndarray | None = None, positions: bool = True):
        s_lo, s_hi = max(0.0, s_lo), min(path.length_mm, s_hi)
        n = int(max(16, np.ceil((s_hi - s_lo) * per_mm) + 1))
        s = np.linspace(s_lo, s_hi, n)
        if extra_s is not None and extra_s.size:
            s = np.unique(np.concatenate([s, extra_s[(extra_s > s_lo) & (extra_s < s_hi)]]))
            s = s[np.concatenate([[True], np.diff(s) > 1e-9 * max(1.0, s_hi)])]
        if s.size < 2:
            s = np.array([s_lo, max(s_hi, s_lo + 1e-9)])
        self.lo, self.hi = float(s[0]), float(s[-1])
        self.P = self.O = None
        if positions:
            J = path.position(s)
            self.P = _Hermite(s, np.concatenate(J[:3], axis=1), np.concatenate(J[1:4], axis=1))
        if five_axis:
            Oj = path.orientation(s)
            self.O = _Hermite(s, np.concatenate(Oj[:3], axis=1), np.concatenate(Oj[1:4], axis=1))

    @staticmethod
    def split(v: np.ndarray):
        """Value, first and second derivative (n, 3) each, from one evaluation."""
        return v[:, 0:3], v[:, 3:6], v[:, 6:9]


def _local_closest(f0, x: np.ndarray, seed: np.ndarray, radius: np.ndarray, lo: float, hi: float
                   ) -> np.ndarray:
    """The arc length in [seed - radius, seed + radius] whose value is nearest to x (n, 3), on
    _SEEDS candidates (for Newton's method to refine)."""
    u = np.linspace(-1.0, 1.0, _SEEDS)
    cand = np.clip(seed[:, None] + radius[:, None] * u, lo, hi)
    d = f0(cand.ravel(), first3=True).reshape(cand.shape + (3,)) - x[:, None, :]
    k = np.argmin(np.einsum("nkj,nkj->nk", d, d), axis=1)
    return cand[np.arange(seed.size), k]


def closest_points_near(ref: Reference, X: np.ndarray, seed: np.ndarray, radius: np.ndarray | None,
                        start: np.ndarray | None = None) -> np.ndarray:
    """Arc length of the closest reference point to every row of X, near ``seed`` (from
    _SEEDS candidates), or Newton's method from ``start`` alone where that is a neighbouring
    sample's closest point."""
    s = _local_closest(ref.P, X, seed, radius, ref.lo, ref.hi) if start is None else np.clip(start, ref.lo, ref.hi)
    # (quadratic convergence from a seed within a tracking error: three steps reach round-off;
    # from a neighbour's closest point, a few um off, two)
    for _ in range(3 if start is None else 2):
        P, P1, P2 = ref.split(ref.P(s))
        d = X - P
        num = np.einsum("ij,ij->i", d, P1)
        den = np.einsum("ij,ij->i", P1, P1) - np.einsum("ij,ij->i", d, P2)
        s = np.clip(s + num / np.where(np.abs(den) > 1e-9, den, 1e-9), ref.lo, ref.hi)
    return s


def closest_orientation_near(ref: Reference, O: np.ndarray, seed: np.ndarray, radius: np.ndarray):
    """Angle [rad] from every tool axis in O (n, 3) to the closest reference axis near
    ``seed``, and that reference point's arc length and turn direction."""
    s = s0 = _local_closest(ref.O, O, seed, radius, ref.lo, ref.hi)
    lo, hi = s - radius / (_SEEDS - 1) * 2, s + radius / (_SEEDS - 1) * 2
    for _ in range(3):
        _, O1, O2 = ref.split(ref.O(s))
        g1 = np.einsum("ni,ni->n", O, O1)
        g2 = np.einsum("ni,ni->n", O, O2)
        # g2 < 0 near a maximum of the dot product; elsewhere keep the candidate
        step = np.where(g2 < 0, -g1 / np.where(g2 < 0, g2, -1.0), 0.0)
        s = np.clip(s + step, np.maximum(lo, ref.lo), np.minimum(hi, ref.hi))

    def angle(s):
        O_ref = ref.O(s, first3=True)
        O_ref /= np.linalg.norm(O_ref, axis=1, keepdims=True)
        return np.arctan2(np.linalg.norm(np.cross(O, O_ref), axis=1), np.einsum("ni,ni->n", O, O_ref))

    ang, ang0 = angle(s), angle(s0)
    # never worse than the best candidate (Newton's method can leave a flat maximum)
    s = np.where(ang0 < ang, s0, s)
    return np.minimum(ang, ang0), s, ref.O(s)[:, 3:6]


def closest_points(path: PathSpline, X: np.ndarray, samples_per_mm: float = TABLE_PER_MM) -> np.ndarray:
    """Arc length of the closest point of the whole spline to every row of X (n, 3)."""
    from scipy.spatial import cKDTree

    ref = Reference(path, 0.0, path.length_mm, False, samples_per_mm)
    grid = np.linspace(ref.lo, ref.hi, int(max(200, path.length_mm * samples_per_mm)))
    _, idx = cKDTree(ref.P(grid, first3=True)).query(X)
    step = np.full(X.shape[0], 2.0 * (grid[1] - grid[0]))
    return closest_points_near(ref, X, grid[idx], step)


def closest_orientation(path: PathSpline, O: np.ndarray, samples_per_mm: float = TABLE_PER_MM,
                        split_ends: bool = False):
    """Angle [rad] from every tool axis in O (n, 3) to the closest reference tool axis of the
    whole path (a table seeds the search).

    With ``split_ends``, returns (contour, overshoot): where the closest reference axis is
    that of an end of the path, only the part of the deviation normal to the direction in
    which the tool axis turns there is contour error; the part along it is end overshoot
    (the loops overshoot the final orientation as they do the end point).
    """
    from scipy.spatial import cKDTree

    ref = Reference(path, 0.0, path.length_mm, True, samples_per_mm, positions=False)
    grid = np.linspace(ref.lo, ref.hi, int(max(200, path.length_mm * samples_per_mm)))
    O = np.asarray(O, dtype=float)
    _, idx = cKDTree(ref.O(grid, first3=True)).query(O)
    step = np.full(O.shape[0], 2.0 * (grid[1] - grid[0]))
    ang, s, turn = closest_orientation_near(ref, O, grid[idx], step)
    if not split_ends:
        return ang
    return split_orientation_ends(ref, O, ang, s, turn, path.length_mm)


def split_orientation_ends(ref: Reference, O: np.ndarray, ang: np.ndarray, s: np.ndarray, turn: np.ndarray,
                           length_mm: float) -> tuple[np.ndarray, np.ndarray]:
    """(contour, overshoot) [rad] of the tool axes O whose closest reference axis (angle
    ``ang``, at arc length ``s``, turning along ``turn``) is that of an end of the path: the
    part of the deviation normal to the turn there, and the part along it."""
    at_end = (s <= 0.0) | (s >= length_mm)
    over = np.zeros_like(ang)
    if at_end.any():
        t = turn[at_end]
        norm = np.linalg.norm(t, axis=1, keepdims=True)
        t = np.where(norm > 1e-12, t / np.maximum(norm, 1e-300), 0.0)
        O_ref = ref.O(s[at_end], first3=True)
        O_ref /= np.linalg.norm(O_ref, axis=1, keepdims=True)
        dev = O[at_end] - O_ref
        along = np.einsum("ni,ni->n", dev, t)
        normal = np.linalg.norm(dev - along[:, None] * t, axis=1)
        ang = ang.copy()
        ang[at_end] = np.minimum(ang[at_end], 2.0 * np.arcsin(np.clip(normal / 2.0, 0.0, 1.0)))
        over[at_end] = np.abs(along)
    return ang, over
