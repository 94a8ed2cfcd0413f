"""The path and its machine axes sampled on the optimizer's grid: what every constraint reads.

Tooltip and tool-axis jets, axis jets and kinematic Jacobians at the grid points, the tool
axis's turn direction and cusps, and how both paths bend (for contour errors to second order
in the lag).
"""
from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from .branches import BranchPlan
from .kinematics import axes_jet
from .machine import Machine
from .path import PathSpline

#: a tool axis turning slower than this [rad/mm] is taken as still (its turn direction is noise)
_STILL_TURN = 1e-6
#: a grid point whose turn rate is below this share of both its neighbours' sits at a cusp of
#: the tool-axis path: its rate is what is left of the turn there (a lateral drift, the
#: fit's third-order terms), so its direction is not the path's
_TURN_DIP = 0.1


@dataclass(frozen=True)
class GridGeometry:
    """Everything the constraints need from the path, on the evaluation grid.

    ``q1..q3`` are dq/ds, d2q/ds2, d3q/ds3 (n, k); ``JP``/``JO`` the forward-kinematics
    Jacobians (n, 3, k); ``tangent`` the unit path tangent P'; ``turn`` the unit direction
    in which the tool axis turns (O' normalised, zero where it does not turn);
    ``feed_cap_mm_s`` the programmed feed (inf where none).
    """

    s: np.ndarray
    q: np.ndarray
    q1: np.ndarray
    q2: np.ndarray
    q3: np.ndarray
    JP: np.ndarray
    JO: np.ndarray
    tangent: np.ndarray
    turn: np.ndarray
    feed_cap_mm_s: np.ndarray
    #: per-point factors on the contour limits (1 = as in the machine file); the guarantee
    #: loop lowers them where the servo simulation finds the analytic model optimistic
    scale_position: np.ndarray | None = None
    scale_orientation: np.ndarray | None = None
    scale_drive: np.ndarray | None = None
    #: where the tool axis stops turning and turns back (a cusp of O(s), as when C reverses):
    #: the direction it turned in before the nearest cusp, and how far (rad, <= 0) each
    #: point's axis stands behind the cusp's along that direction; zeros where there is none
    cusp_u: np.ndarray | None = None
    cusp_off: np.ndarray | None = None
    #: how the tooltip path and the tool-axis path bend, on the whole grid (a subset keeps the
    #: whole): (x, k, dk/dx), x (N,) their arc lengths (s, mm; the tool axis's own, rad), k (N, 3)
    #: their curvature vectors (P'', mm^-1; dt/dsigma tangent to the unit sphere, rad^-1, zero
    #: where the axis is still) and its slope on each interval (N - 1, 3); and each point's x (n,)
    bend_position: tuple | None = None
    bend_orientation: tuple | None = None
    arc_orientation: np.ndarray | None = None
    #: (n, 2) each: the arc lengths before and after each point over which the path's
    #: tangent turns by BEND_REACH_RAD: its bend is integrated within them alone (past a
    #: sharper turn the nearest point is no longer where the lag reaches, and at a cusp the
    #: path folds back: the cusp term measures the lead past it)
    reach_position: np.ndarray | None = None
    reach_orientation: np.ndarray | None = None

    #: fields that describe the whole grid, not its points
    _WHOLE = ("bend_position", "bend_orientation")

    def subset(self, idx: np.ndarray) -> "GridGeometry":
        """The same geometry at a subset of the grid points."""
        from dataclasses import fields

        def part(name):
            v = getattr(self, name)
            return v if v is None or name in self._WHOLE else v[idx]

        return GridGeometry(**{f.name: part(f.name) for f in fields(self)})

    def rows(self, a: int, b: int) -> "GridGeometry":
        """The geometry at grid points a..b as views of this one's arrays (:meth:`subset`
        copies them): for reading alone, as the evaluation of the ratios along a grid does."""
        from dataclasses import fields

        def part(name):
            v = getattr(self, name)
            return v if v is None or name in self._WHOLE else v[a:b + 1]

        return GridGeometry(**{f.name: part(f.name) for f in fields(self)})


def grid_geometry(path: PathSpline, machine: Machine, s: np.ndarray, feed_cap_mm_s: np.ndarray,
                  c_start: float | None = None) -> GridGeometry:
    """Sample the path, its machine axes and their derivatives at the grid points s (in
    pieces of GEOM_CHUNK points: the kinematic chain's temporaries are several times the
    geometry's own memory)."""
    pieces, c0 = [], c_start
    for a in range(0, s.size, GEOM_CHUNK):
        pc = _point_geometry(path, machine, s[a:a + GEOM_CHUNK], c0)
        pieces.append(pc)
        if not (isinstance(c_start, BranchPlan) and c_start.events):
            # the next piece's C continues this one's (as the simulation's axes table does)
            c0 = float(pc[2][0][-1, -1])
            if isinstance(c_start, BranchPlan):
                c0 = replace(c_start, c0=c0)
    Pj, Oj, qj, JP, JO = (pieces[0][i] if len(pieces) == 1 else
                          np.concatenate([p[i] for p in pieces], axis=1 if i in (0, 1, 2) else 0)
                          for i in range(5))
    del pieces
    O1 = Oj[1]
    n1 = np.linalg.norm(O1, axis=1, keepdims=True)
    turn = np.where(n1 > 1e-12, O1 / np.where(n1 > 0, n1, 1.0), 0.0)
    # Where the tool axis all but stops turning (a cusp falling on a grid point), O' has no
    # direction worth the name: such points take the direction it last turned in.
    still = n1[:, 0] < _STILL_TURN
    if s.size > 2:
        # At a cusp the reference path lies along the direction the axis arrived in on both
        # sides (it turns back along it): the error along that direction is lag, not contour
        # error, however its residual rate points at the cusp itself.
        still[1:-1] |= n1[1:-1, 0] < _TURN_DIP * np.minimum(n1[:-2, 0], n1[2:, 0])
    if still.any() and not still.all():
        last = np.maximum.accumulate(np.where(still, -1, np.arange(s.size)))
        first = int(np.argmax(~still))
        turn = turn[np.where(last < 0, first, last)]
    cusp_u, cusp_off = orientation_cusps(s, Oj[0], O1, turn)
    # d turn / d sigma = (O'' - (O'' . t) t) / |O'|^2, tangent to the sphere; none at a point
    # that takes its direction from a neighbour (the cusp term handles the fold there)
    O2 = Oj[2]
    with np.errstate(divide="ignore", invalid="ignore"):
        k_o = (O2 - np.einsum("ni,ni->n", O2, turn)[:, None] * turn) / np.where(still, np.inf, n1[:, 0] ** 2)[:, None]
    k_o = k_o - np.einsum("ni,ni->n", k_o, Oj[0])[:, None] * Oj[0]
    k_o = np.where(np.isfinite(k_o), k_o, 0.0)
    sigma = np.concatenate([[0.0], np.cumsum(0.5 * (n1[1:, 0] + n1[:-1, 0]) * np.diff(s))])
    P1, P2 = Pj[0], Pj[1]
    return GridGeometry(s, qj[0], qj[1], qj[2], qj[3], JP, JO, P1, turn,
                        np.broadcast_to(np.asarray(feed_cap_mm_s, dtype=float), s.shape).copy(),
                        np.ones(s.shape), np.ones(s.shape), np.ones(s.shape), cusp_u, cusp_off,
                        _bend(s, P2), _bend(sigma, k_o), sigma, _turn_reach(s, P2, P1), _turn_reach(sigma, k_o, turn))


def _bend(x: np.ndarray, k: np.ndarray) -> tuple:
    """(x, k, dk/dx per interval) of a path's curvature vectors k (n, 3) at its arc lengths x."""
    dx = np.diff(x)
    return x, k, np.diff(k, axis=0) / np.where(dx > 0, dx, np.inf)[:, None]


#: the turn of the path's tangent [rad] within which a lag's bend is integrated (a chord of
#: directions 2 sin(t/2) against the nearest point's sin t: 3.5% apart at 0.5 rad)
BEND_REACH_RAD = 0.5


def _turn_reach(x: np.ndarray, k: np.ndarray, d: np.ndarray) -> np.ndarray:
    """(n, 2): the arc lengths before and after each point where the tangent d has turned by
    BEND_REACH_RAD (the path's ends where it turns less). Between two grid points it turns
    by its bend or by the angle between their tangents, whichever is more: at a cusp the
    bend is far narrower than the grid, and the tangent reverses."""
    kn = np.linalg.norm(k, axis=1)
    step = np.maximum(0.5 * (kn[1:] + kn[:-1]) * np.diff(x),
                      np.arccos(np.clip(np.einsum("ni,ni->n", d[1:], d[:-1]), -1.0, 1.0)))
    theta = np.concatenate([[0.0], np.cumsum(step)])
    # (strictly increasing for the inverse: straight stretches turn by nothing)
    theta = theta + 1e-12 * np.arange(theta.size)
    return np.column_stack([np.interp(theta - BEND_REACH_RAD, theta, x),
                            np.interp(theta + BEND_REACH_RAD, theta, x)])


#: how far the tangent of the tool-axis path may turn from a cusp [rad] for a point to count
#: its lead past the cusp (:func:`orientation_cusps`; within it, the path behind the cusp
#: still lies behind it along the direction the axis arrived in)
CUSP_REACH_RAD = BEND_REACH_RAD

#: grid points whose kinematic chain is evaluated at once
GEOM_CHUNK = 32768


def _point_geometry(path: PathSpline, machine: Machine, s: np.ndarray, c_start):
    """Path jets (P', P''; O, O', O''), axis jets and Jacobians at the points s."""
    Pj = path.position(s)
    Oj = path.orientation(s)
    qj, _ = axes_jet(machine.kinematics, Pj, Oj, c_start=c_start)
    JP, JO = machine.kinematics.jacobian(qj[0])
    k = qj.shape[-1]
    return np.asarray(Pj)[1:3], np.asarray(Oj)[:3], np.asarray(qj)[:4], JP[:, :, :k], JO[:, :, :k]


#: nodes of the composite Simpson rule (4 pieces) that integrates the bend over a lag
_BEND_T = np.linspace(0.0, 1.0, 5)
_BEND_W = np.array([1.0, 4.0, 2.0, 4.0, 1.0]) / 12.0


def bend_offset(bend: tuple, x0: np.ndarray, lag: np.ndarray, reach: np.ndarray | None = None):
    r"""How far the path at arc length :math:`x_1 = x_0 - \ell` lies off its tangent line at x0
    (n, 3), :math:`D = \int_{x_0}^{x_1} (x_1 - t)\, k(t)\, dt`, and :math:`dD/dx_1` (about
    :math:`\int_{x_0}^{x_1} k\, dt`; exactly the derivative of the D returned).

    A point lagging by :math:`\ell` along the tangent is nearest the path near x1 (to first
    order); k varies along the path (a corner's bend is often shorter than the lag), so it
    is integrated, not taken at x0: composite Simpson on 4 pieces of the curvature
    interpolated on the whole grid. x1 stays on the path, and within ``reach`` (n, 2).
    """
    x_all, k_all, slope_all = bend
    lo, hi = (x_all[0], x_all[-1]) if reach is None else (reach[:, 0], reach[:, 1])
    x1 = np.clip(x0 - lag, lo, hi)
    h = x1 - x0
    # (the last node, t = 1, has weight 0 in D and in dD)
    t = x0[:, None] + h[:, None] * _BEND_T[:-1]
    # k linear between the grid points (np.interp's), and its slope there
    i = np.clip(np.searchsorted(x_all, t, side="right") - 1, 0, x_all.size - 2)
    slope = slope_all[i]
    k = k_all[i] + slope * (t - x_all[i])[..., None]                       # (n, 4, 3)
    c = (_BEND_W * (1.0 - _BEND_T))[:-1]
    hh = h * h
    D = np.einsum("np,npc->nc", hh[:, None] * c, k)
    # the derivative of this D in x1 (= in h): its weights and its nodes move with h
    dD = (2.0 / np.where(h != 0, h, 1.0))[:, None] * D \
        + np.einsum("np,npc->nc", hh[:, None] * (c * _BEND_T[:-1]), slope)
    dD[x1 != x0 - lag] = 0.0  # (held at the path's ends)
    return D, dD


def orientation_cusps(s: np.ndarray, O: np.ndarray, O1: np.ndarray, turn: np.ndarray):
    r"""Cusps of the tool-axis path O(s) and each grid point's standing behind the nearest one.

    Between grid points where the turn direction flips (:math:`t_i \cdot t_{i+1} < 0`) the
    tool axis stops and turns back; with u the direction it arrived in, the reference path
    near the cusp lies behind it, :math:`(O(s) - O_c) \cdot u \le 0`, so an actual axis ahead
    of :math:`O_c` along u is that far off the path whatever its closest point: a lead that
    the normal projection of the error would drop. Returns u (n, 3) and
    :math:`(O_i - O_c) \cdot u` (n,) of the nearest cusp in s (zeros without one, and where the
    tangent has turned by more than CUSP_REACH_RAD since the cusp).
    """
    n = s.size
    flip = np.flatnonzero(np.einsum("ni,ni->n", turn[:-1], turn[1:]) < 0)
    u = np.zeros((n, 3))
    off = np.zeros(n)
    if flip.size == 0:
        return u, off
    ui = turn[flip]
    g0 = np.einsum("ni,ni->n", O1[flip], ui)          # d(O.u)/ds on both sides of the cusp
    g1 = np.einsum("ni,ni->n", O1[flip + 1], ui)
    d = s[flip + 1] - s[flip]
    frac = np.clip(g0 / np.where(g0 - g1 != 0, g0 - g1, 1.0), 0.0, 1.0)
    s_c = s[flip] + frac * d
    top = np.einsum("ni,ni->n", O[flip], ui) + 0.5 * g0 * frac * d   # O_c . u (trapezoid of g)
    nearest = np.clip(np.searchsorted(s_c, s), 0, s_c.size - 1)
    left = np.maximum(nearest - 1, 0)
    nearest = np.where(np.abs(s - s_c[left]) < np.abs(s - s_c[nearest]), left, nearest)
    # The path behind a cusp lies behind it along u only while its tangent stays near u: a
    # point past which the tangent has turned by more than CUSP_REACH_RAD gets no cusp term
    # (O . u can grow again along a tool-axis path that curves round, while the closest point
    # of the path to an axis lagging there is its own neighbourhood's, not the cusp's).
    # The tangent's turn between grid points, the reversal at the cusp itself not counted:
    theta = np.concatenate([[0.0], np.cumsum(np.arccos(np.clip(
        np.abs(np.einsum("ni,ni->n", turn[:-1], turn[1:])), 0.0, 1.0)))])
    theta_c = theta[flip] + frac * (theta[flip + 1] - theta[flip])
    near = np.abs(theta - theta_c[nearest]) <= CUSP_REACH_RAD
    u = np.where(near[:, None], ui[nearest], 0.0)
    off = np.where(near, np.minimum(np.einsum("ni,ni->n", O, u) - top[nearest], 0.0), 0.0)
    return u, off
