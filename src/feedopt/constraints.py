r"""Constraint evaluation on a grid in s: drive, tangential and predicted contour-error limits.

One class per constraint kind behind one interface (as toppra does). Each returns, for the
feed variable h = f^(3/2) and its s-derivatives, the ratio value/limit (|ratio| <= 1 is
feasible) and its partial derivatives with respect to h, h', h''. The optimizer turns those
into sparse rows through the feed spline's design matrices. With f = h^(2/3):

.. math::

    \dot q = q' h^{2/3}, \quad
    \ddot q = q'' h^{4/3} + \tfrac23 q' h^{1/3} h', \quad
    \dddot q = q''' h^2 + 2 q'' h h' + q' (\tfrac29 h'^2 + \tfrac23 h h'')

and the predicted tracking error per axis is :math:`e = K_1 \dot q + K_2 \ddot q + K_3 \dddot q`.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .geometry import GridGeometry, bend_offset
from .machine import Machine

#: h is clipped here in derivatives that contain negative powers of h (only the path ends)
_H_FLOOR = 1e-12
@dataclass
class Kinematic:
    """f, f f', f(f'^2 + f f'') and axis v, a, j with their partials in (h, h', h'')."""

    f: np.ndarray
    df: np.ndarray
    at: tuple
    jt: tuple
    v: tuple
    a: tuple
    j: tuple
    #: the feed jet itself (the response model times the grid intervals from it)
    h: np.ndarray | None = None
    h1: np.ndarray | None = None
    h2: np.ndarray | None = None


def kinematic(geom: GridGeometry, h, h1, h2) -> Kinematic:
    """Drive signals along the grid for the feed jet (h, h', h'') and their partials."""
    hc = np.maximum(h, _H_FLOOR)
    c13, c23 = np.cbrt(h), np.cbrt(h) ** 2
    inv13, inv23 = 1.0 / np.cbrt(hc), 1.0 / np.cbrt(hc) ** 2
    zero = np.zeros_like(h)
    f = c23
    df = (2 / 3) * inv13
    at = ((2 / 3) * c13 * h1, (2 / 9) * inv23 * h1, (2 / 3) * c13, zero)
    jt = ((2 / 9) * h1 ** 2 + (2 / 3) * h * h2, (2 / 3) * h2, (4 / 9) * h1, (2 / 3) * h)
    q1, q2, q3 = geom.q1, geom.q2, geom.q3
    C = lambda x: x[:, None]  # noqa: E731
    v = (q1 * C(f), q1 * C(df), 0 * q1, 0 * q1)
    a = (q2 * C(c13 * h) + q1 * C(at[0]),
         (4 / 3) * q2 * C(c13) + q1 * C(at[1]),
         q1 * C(at[2]), 0 * q1)
    j = (q3 * C(h * h) + 2 * q2 * C(h * h1) + q1 * C(jt[0]),
         2 * q3 * C(h) + 2 * q2 * C(h1) + q1 * C(jt[1]),
         2 * q2 * C(h) + q1 * C(jt[2]),
         q1 * C(jt[3]))
    return Kinematic(f, df, at, jt, v, a, j, np.asarray(h), np.asarray(h1), np.asarray(h2))


@dataclass(frozen=True)
class Ratios:
    """A constraint kind's ratios (n, m) and partials with respect to h, h', h'' (n, m)."""

    names: tuple[str, ...]
    value: np.ndarray
    dh: np.ndarray
    dh1: np.ndarray
    dh2: np.ndarray
    signed: bool
    #: for non-local constraints (the response model): d value / d coef over a window's
    #: control points, (n, nw), in place of the pointwise partials
    jac: np.ndarray | None = None
    #: how the ratios scale with the feed spline, r(lambda h) = lambda^degree r(h) (Constraint)
    degree: float = 4.0 / 3.0


class Constraint:
    """Interface: ``ratios(geom, kin) -> Ratios``; |ratio| <= 1 (or ratio <= 1) is feasible."""

    family = ""
    #: r(lambda h) = lambda^degree r(h): velocity ~ h^(2/3); acceleration ~ h^(1/3) h'; jerk ~
    #: h'^2, h h''; a contour error ~ f^2 like the acceleration it follows (optimize's rows)
    degree = 4.0 / 3.0

    def ratios(self, geom: GridGeometry, kin: Kinematic) -> Ratios:  # pragma: no cover
        raise NotImplementedError


#: the degree of a velocity, acceleration or jerk ratio (Constraint.degree)
KIND_DEGREE = {"velocity": 2.0 / 3.0, "acceleration": 4.0 / 3.0, "jerk": 2.0}


def _r(names, tup, limit, signed, degree) -> Ratios:
    lim = np.asarray(limit, dtype=float)
    val, dh, dh1, dh2 = (np.atleast_2d(np.asarray(x).T).T / lim for x in tup)
    return Ratios(tuple(names), val, dh, dh1, dh2, signed, degree=degree)


class TangentialLimit(Constraint):
    """Tooltip velocity, acceleration or jerk along the path against the tangential limit."""

    def __init__(self, kind: str, limit: float):
        self.kind, self.limit = kind, limit
        self.family = f"tangential.{kind}"
        self.degree = KIND_DEGREE[kind]

    def ratios(self, geom, kin):
        if self.kind == "velocity":
            z = np.zeros_like(kin.f)
            return _r([self.family], (kin.f, kin.df, z, z), self.limit, False, self.degree)
        tup = kin.at if self.kind == "acceleration" else kin.jt
        return _r([self.family], tup, self.limit, True, self.degree)


class ProgrammedFeed(Constraint):
    """The program's F / FEDRAT caps the feed (unless --ignore-programmed-feed)."""

    family = "programmed_feed"
    degree = KIND_DEGREE["velocity"]

    def ratios(self, geom, kin):
        z = np.zeros_like(kin.f)
        return _r([self.family], (kin.f, kin.df, z, z), geom.feed_cap_mm_s[:, None], False, self.degree)


class AxisLimit(Constraint):
    """Every machine axis's velocity, acceleration or jerk against its limit (chain rule)."""

    def __init__(self, kind: str, machine: Machine):
        self.kind = kind
        self.names = [f"{a.name}.{kind}" for a in machine.axes]
        field = {"velocity": "vmax", "acceleration": "amax", "jerk": "jmax"}[kind]
        self.limit = machine.limit_array(field)
        self.family = f"axis.{kind}"
        self.degree = KIND_DEGREE[kind]

    def ratios(self, geom, kin):
        tup = {"velocity": kin.v, "acceleration": kin.a, "jerk": kin.j}[self.kind]
        lim = self.limit if geom.scale_drive is None else self.limit[None, :] * geom.scale_drive[:, None]
        return _r(self.names, tup, lim, True, self.degree)


class ContourError(Constraint):
    r"""Predicted contour error (docs/model.md section 6), position or orientation.

    Position: :math:`ε_p = |(I - t t^T) J_P e|`; orientation: the part of
    :math:`J_O e` orthogonal to the direction the tool axis turns.
    """

    def __init__(self, kind: str, machine: Machine):
        self.kind = kind
        self.K = machine.K_matrix  # (k, 3)
        self.limit = machine.contour_position_mm if kind == "position" else machine.contour_orientation_rad
        self.family = f"contour_{kind}"

    def frame(self, geom):
        """The Jacobian and the direction whose part of the error is not contour error."""
        return (geom.JP, geom.tangent) if self.kind == "position" else (geom.JO, geom.turn)

    def static_eps(self, geom: GridGeometry, f: np.ndarray) -> np.ndarray:
        r"""Predicted error at constant feed f (n,): :math:`|N J (K_1 q_s f + K_2 q_{ss} f^2 + K_3 q_{sss} f^3)|`."""
        K = self.K
        J, d = self.frame(geom)
        F = f[:, None]
        e = np.einsum("nik,nk->ni", J, K[:, 0] * geom.q1 * F + K[:, 1] * geom.q2 * F ** 2
                      + K[:, 2] * geom.q3 * F ** 3)
        e = e - np.einsum("ni,ni->n", e, d)[:, None] * d
        return np.linalg.norm(e, axis=1)

    def ratios(self, geom, kin):
        K1, K2, K3 = (self.K[:, i] for i in range(3))
        parts = [K1 * kin.v[m] + K2 * kin.a[m] + K3 * kin.j[m] for m in range(4)]  # (n, k) each
        J, d = self.frame(geom)
        E = [np.einsum("nik,nk->ni", J, p) for p in parts]  # workpiece-frame error (n, 3)
        N0 = E[0] - np.einsum("ni,ni->n", E[0], d)[:, None] * d
        eps = np.linalg.norm(N0, axis=1)
        u = np.where(eps[:, None] > 0, N0 / np.where(eps > 0, eps, 1.0)[:, None], 0.0)
        # d|N e| = u . (N de) = u . de, since u already lies in the normal plane
        dd = [np.einsum("ni,ni->n", u, Em) for Em in E[1:]]
        scale = geom.scale_position if self.kind == "position" else geom.scale_orientation
        lim = self.limit if scale is None else (self.limit * scale)[:, None]
        return _r([self.family], (eps, *dd), lim, False, self.degree)


class TwoAxisContourError(Constraint):
    r"""Dong's two-axis contour model (thesis chapter 3; docs/model.md section 6), for xy/xyz machines.

    Every point is taken as a steady circle of radius :math:`R = 1/\kappa` run at
    :math:`\omega = f \kappa`; each axis draws its share of the circle with gain
    :math:`|G_k(j\omega)|` (phase neglected, as in the thesis), so the radial error at the
    point, along the principal normal n, is

    .. math::

        \varepsilon = R \,\Big|\sum_k n_k^2 \big(1 - |G_k(j\omega)|\big)\Big|
                     = \kappa f^2 \Big|\sum_k n_k^2 \phi_k(f\kappa)\Big|,

    that is :math:`R (1 - |G(j f/R)|)` for matched axes. :math:`\phi_k` is
    servo.MagnitudeDefect, so straight lines need no division by a vanishing curvature. The
    error depends on the feed alone, not on its derivatives: the model sees no transients
    (the servo simulation does).
    """

    family = "contour_position"
    kind = "position"

    def __init__(self, machine: Machine):
        from .servo import MagnitudeDefect

        self.defects = [MagnitudeDefect(a.num, a.den) for a in machine.axes]
        self.limit = machine.contour_position_mm

    def _eps(self, geom: GridGeometry, f: np.ndarray):
        P2 = geom.q2  # xy/xyz: the axes are the tooltip, so q'' is the curvature vector
        k2 = np.einsum("nk,nk->n", P2, P2)
        kappa = np.sqrt(k2)
        n2 = np.where(k2[:, None] > 0, P2 * P2 / np.where(k2 > 0, k2, 1.0)[:, None], 0.0)
        w = f * kappa
        Phi = np.zeros_like(f)
        dPhi = np.zeros_like(f)
        for k, D in enumerate(self.defects):
            phi, dphi = D(w)
            Phi += n2[:, k] * phi
            dPhi += n2[:, k] * dphi
        e = kappa * f * f * Phi
        de_df = kappa * (2 * f * Phi + f * f * kappa * dPhi)
        return np.abs(e), np.sign(e) * de_df

    def static_eps(self, geom: GridGeometry, f: np.ndarray) -> np.ndarray:
        """Predicted error at constant feed f (n,)."""
        return self._eps(geom, f)[0]

    def ratios(self, geom, kin):
        eps, de_df = self._eps(geom, kin.f)
        z = np.zeros_like(eps)
        lim = self.limit if geom.scale_position is None else (self.limit * geom.scale_position)[:, None]
        return _r([self.family], (eps, de_df * kin.df, z, z), lim, False, self.degree)


#: the constant feeds the response model's feasible start tries: top * ratio**k (0.65 runs
#: about a third fewer rungs than 0.8 did, the 8k wound path's start 1.09 -> 0.79 s, for the
#: same LPs and cycle times within 1e-5 on the bundled and public inputs: the lift and the
#: SLP shape the start anyway)
FEED_LADDER_RATIO = 0.65
FEED_LADDER_STEPS = 16
#: grid points whose modal states are computed at once along a whole segment
STATE_CHUNK = 8192


def _ladder_cap(ladder: np.ndarray, eps: np.ndarray, limit: float, cap: np.ndarray) -> np.ndarray:
    """Per point, the highest feed of the ladder (K,) below which every lower rung's error
    eps (K, n) holds the limit, interpolated log-linearly to it (see ResponseContour.feed_cap)."""
    good = eps <= limit
    # the highest rung from which every lower one holds as well
    ok_below = np.flip(np.logical_and.accumulate(np.flip(good, 0), 0), 0)
    k = np.argmax(ok_below, axis=0)  # first (highest) such rung, 0 if none holds
    cols = np.arange(cap.size)
    none = ~ok_below[k, cols]
    f_ok = ladder[k]
    # between the rung that holds and the one above it: log-linear to the limit
    up = np.maximum(k - 1, 0)
    e_lo, e_hi = eps[k, cols], eps[up, cols]
    with np.errstate(divide="ignore", invalid="ignore"):
        w = np.log(limit / e_lo) / np.log(e_hi / e_lo)
        f_int = f_ok * (ladder[up] / f_ok) ** np.clip(w, 0.0, 1.0)
    f = np.where((k > 0) & np.isfinite(f_int) & (e_hi > e_lo), f_int, f_ok)
    # below the ladder's lowest rung the error scales at least like f^2
    low = ladder[-1] * np.sqrt(limit / np.maximum(eps[-1], 1e-300))
    f = np.where(none, np.minimum(low, ladder[-1]), f)
    return np.minimum(f, cap)


class ResponseContour(ContourError):
    r"""Contour error from the loops' own response (response.py), position or orientation.

    The axis tracking errors :math:`e_q` are the servo model's response to the commanded
    motion along the time law, from rest at the segment start; the contour error is their
    part normal to the path (or to the tool axis's turn) through the Jacobians, as in
    :class:`ContourError`. Not pointwise: a window of the optimizer evaluates it from the
    state at its entry, with a dense Jacobian (``Ratios.jac``) over its control points.
    """

    nonlocal_ = True

    def __init__(self, kind: str, machine: Machine, response):
        super().__init__(kind, machine)
        self.response = response

    def normal(self, geom: GridGeometry, e: np.ndarray):
        r"""Contour error (n,) of axis errors e (n, k), its gradient with respect to the
        workpiece-frame error (n, 3), and the Jacobian.

        Position: the part of the error normal to the path. Orientation: the part normal to
        the direction the tool axis turns, and near a cusp of the tool-axis path (see
        :func:`orientation_cusps`) also the lead past the cusp,
        :math:`\sqrt{|w|^2 + \max(0, (O - O_c) \cdot u - E \cdot u)^2}` (the actual axis is O - E).
        Both to second order in the lag :math:`\ell = E \cdot d` along the path, which bends
        away from its tangent d (:func:`bend_offset`): :math:`w = N E + D(\ell)`, with
        :math:`D = \tfrac12 \ell^2 k` where the curvature vector k is constant.
        """
        J, d = self.frame(geom)
        E = np.einsum("nik,nk->ni", J, e)
        ell = np.einsum("ni,ni->n", E, d)
        N0 = E - ell[:, None] * d
        g = N0
        bend = geom.bend_position if self.kind == "position" else geom.bend_orientation
        if bend is not None:
            # The path bends away from its tangent: an actual point lagging by ell along it
            # lies D off the path even with no normal error (1/2 ell^2 k at a constant bend k),
            # r = -(N E + D). d|w| = (N w - (w . dD/dx1) d) . dE / |w|, as x1 = x0 - E . d.
            if self.kind == "position":
                D, dD = bend_offset(bend, geom.s, ell, geom.reach_position)
            else:
                D, dD = bend_offset(bend, geom.arc_orientation, ell, geom.reach_orientation)
            N0 = N0 + D
            g = N0 - np.einsum("ni,ni->n", N0, d)[:, None] * d \
                - np.einsum("ni,ni->n", N0, dD)[:, None] * d
        eps2 = np.einsum("ni,ni->n", N0, N0)
        if self.kind == "orientation" and geom.cusp_u is not None:
            # the actual axis is O - E (e = command - actual): ahead of the cusp by -E.u
            ahead = np.maximum(geom.cusp_off - np.einsum("ni,ni->n", E, geom.cusp_u), 0.0)
            eps2 = eps2 + ahead * ahead
            g = g - ahead[:, None] * geom.cusp_u
        eps = np.sqrt(eps2)
        return eps, np.where(eps[:, None] > 0, g / np.where(eps > 0, eps, 1.0)[:, None], 0.0), J

    def map_errors(self, geom: GridGeometry, e: np.ndarray, dE: np.ndarray | None = None,
                   tail: tuple | None = None, normal: tuple | None = None) -> Ratios:
        """Ratios from axis errors e (n, k) and, if given, their sensitivities dE (n, nw, k).

        ``tail`` (errors (T, k), sensitivities (T, nw, k) or None) are the axis errors after
        the segment's stop: the last grid point (the end, at rest) takes the largest of its
        own error and theirs, seen in the end point's frame as the simulation sees them.
        ``normal``: :meth:`normal` of these errors, where the caller has it already."""
        eps, N0, J = self.normal(geom, e) if normal is None else normal
        jac = None
        if dE is not None:
            jac = self._jac(eps, N0, J, dE)
        if tail is not None:
            e_t, dE_t = tail
            eps_t, N0_t, J_t = self.normal(geom.subset(np.full(e_t.shape[0], eps.size - 1)), e_t)
            k = int(np.argmax(eps_t))
            if eps_t[k] > eps[-1]:
                eps = eps.copy()  # (a caller's ``normal`` stays as it was)
                eps[-1] = eps_t[k]
                if jac is not None:
                    jac[-1] = self._jac(eps_t[k:k + 1], N0_t[k:k + 1], J_t[k:k + 1], dE_t[k:k + 1])[0]
        scale = geom.scale_position if self.kind == "position" else geom.scale_orientation
        lim = self.limit if scale is None else self.limit * scale
        if jac is not None:
            jac = jac / np.broadcast_to(lim, eps.shape)[:, None]
        z = np.zeros((eps.size, 1))
        return Ratios((self.family,), (eps / lim)[:, None], z, z, z, False, jac, self.degree)

    @staticmethod
    def _jac(eps, grad, J, dE):
        # d eps = grad . dE_workpiece = (grad J) . de_axes
        w = np.einsum("ni,nik->nk", grad, J)
        return (dE @ w[:, :, None])[..., 0]

    def segment_errors(self, geom: GridGeometry, h, h1, h2, kin=None, at_start: bool = True,
                       at_end: bool = True, q_start: np.ndarray | None = None):
        """Axis errors (n, k) along the whole segment from rest, and the last modal state.

        The grid runs in pieces of STATE_CHUNK points, each from the last one's final state:
        the modal arrays of a long segment's grid at once would take gigabytes. A stretch of
        a segment's grid (halves.py) says whether it starts or ends the segment and gives the
        axes at the segment's start (its static terms count from them)."""
        n = geom.s.size
        q0 = geom.q[0] if q_start is None else q_start
        if n <= STATE_CHUNK + 1:
            kin = kinematic(geom, h, h1, h2) if kin is None else kin
            x, _ = self.response.states(geom.s, h, h1, kin, None, at_start, at_end)
            return self.response.errors(x, kin, geom.q, q0), x[-1]
        e = np.empty((n, geom.q.shape[1]))
        x0, a = None, 0
        while a < n - 1:
            b = min(n - 1, a + STATE_CHUNK)
            idx = np.arange(a, b + 1)
            g = geom.rows(a, b)
            kp = kinematic(g, h[idx], h1[idx], h2[idx])
            x, _ = self.response.states(g.s, h[idx], h1[idx], kp, x0, at_start and a == 0, at_end and b == n - 1)
            e[idx] = self.response.errors(x, kp, g.q, q0)
            x0, a = x[-1], b
        return e, x0

    def constant_feed_errors(self, geom: GridGeometry, f_mm_s: float, constraints: list, at_start: bool = True,
                             at_end: bool = True, q_start: np.ndarray | None = None) -> list[np.ndarray]:
        """The errors (n,) of ``constraints``, contour errors of these loops, where the grid
        runs at the constant feed f (one run of the loops gives them all; the flags and
        ``q_start`` as for :meth:`segment_errors`): a rung of :meth:`feed_cap`'s ladder."""
        h = np.full(geom.s.size, f_mm_s ** 1.5)
        z = np.zeros_like(h)
        e, _ = self.segment_errors(geom, h, z, z, at_start=at_start, at_end=at_end, q_start=q_start)
        return [c.normal(geom, e)[0] for c in constraints]

    def static_eps(self, geom: GridGeometry, f: np.ndarray) -> np.ndarray:
        """Predicted error (n,) where every point runs at its own feed f as if it were constant
        (no feed-change terms), filtered along the path from rest: the feasible start's cap."""
        h = np.maximum(f, 0.0) ** 1.5
        z = np.zeros_like(h)
        e, _ = self.segment_errors(geom, h, z, z)
        return self.normal(geom, e)[0]

    def feed_cap(self, geom: GridGeometry, cap: np.ndarray, limit: float, also=(), rung=None) -> np.ndarray:
        r"""Largest feed <= cap (n,) at every grid point whose error stays within ``limit``
        when the whole segment runs at that feed.

        The response at a point depends on the motion over the loop's memory before it, so a
        pointwise bisection of :meth:`static_eps` (each point at its own feed) is not monotone:
        lowering the feed around a point lengthens the stretch of path its memory sees. The
        segment is run instead at a ladder of constant feeds :math:`f_k = f_{max} r^k`, down
        to the second rung in a row at which every point holds, and each point takes the
        highest feed of the ladder below which every lower one holds, interpolated in
        :math:`\log \varepsilon` against :math:`\log f` to the limit.
        ``also``: (constraint, limit) pairs of the other contour errors of the same loops
        (orientation beside position): each rung's run gives theirs too, and the cap holds them.
        ``rung``: given the constraints, a function of the feed giving their errors along the
        grid at it, or None (halves.halved.rung); by default, and for None, the grid is run
        here as a whole.
        """
        cap = np.asarray(cap, dtype=float)
        top = float(np.max(cap)) if cap.size else 0.0
        if not top > 0.0:
            return np.zeros_like(cap)
        ladder = top * FEED_LADDER_RATIO ** np.arange(FEED_LADDER_STEPS)
        pairs = [(self, limit)] + list(also)
        eps = [[] for _ in pairs]
        cs = [c for c, _ in pairs]
        run = (rung(cs) if rung is not None else None) or (lambda f: self.constant_feed_errors(geom, f, cs))
        in_a_row = 0  # rungs in a row at which every point holds
        for f in ladder:
            for k, ek in enumerate(run(f)):
                eps[k].append(ek)
            holds = all(bool(np.all(ek[-1] <= lim)) for ek, (_, lim) in zip(eps, pairs))
            in_a_row = in_a_row + 1 if holds else 0
            if in_a_row == 2:
                # Every point holds at two rungs in a row: the rungs below are taken to hold
                # as well (the error falls with the feed but for a loop's resonance, and no
                # bundled or public input has had a point break a lower rung after two).
                # The start built on these caps is checked on the grid all the same.
                break
        ladder = ladder[:len(eps[0])]
        for (c, lim), ek in zip(pairs, eps):
            cap = np.minimum(cap, _ladder_cap(ladder, np.stack(ek), lim, cap))
        return cap

    def ratios(self, geom, kin):
        # the whole segment from rest: the states are shared by position and orientation
        cached = getattr(kin, "_response_errors", None)
        if cached is None:
            e, x_last = self.segment_errors(geom, kin.h, kin.h1, kin.h2, kin)
            cached = (e, self.response.tail(x_last, geom.q[-1] - geom.q[0]))
            kin._response_errors = cached
        return self.map_errors(geom, cached[0], tail=cached[1])


def build_constraints(machine: Machine, programmed_feed: bool = True) -> list[Constraint]:
    """Every constraint kind that applies to this machine."""
    out: list[Constraint] = [TangentialLimit(k, getattr(machine.tangential, f))
                             for k, f in (("velocity", "vmax"), ("acceleration", "amax"), ("jerk", "jmax"))]
    if programmed_feed:
        out.append(ProgrammedFeed())
    out += [AxisLimit(k, machine) for k in ("velocity", "acceleration", "jerk")]
    kinds = ["position"]
    if machine.kinematics.five_axis and np.isfinite(machine.contour_orientation_rad):
        kinds.append("orientation")
    if machine.contour_model == "two-axis":
        out.append(TwoAxisContourError(machine))
        kinds.remove("position")
    if machine.tracking_model == "response" and any(a.num is not None for a in machine.axes):
        from .response import Response, modal_system

        resp = Response(modal_system(machine))
        out += [ResponseContour(k, machine, resp) for k in kinds]
    else:
        out += [ContourError(k, machine) for k in kinds]
    return out


def evaluate(constraints: list[Constraint], geom: GridGeometry, h, h1, h2) -> list[Ratios]:
    """All ratios on the grid for one feed jet."""
    kin = kinematic(geom, h, h1, h2)
    return [c.ratios(geom, kin) for c in constraints]
