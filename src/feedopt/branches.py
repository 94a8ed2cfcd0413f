r"""Inverse-kinematics branches along a segment: which of a rotary table's two solutions holds
where (pole crossings, flips of C), fixed once per segment as a function of the arc length.
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

# A rotary table reaches every tool axis off the pole in two ways: (T, C) and (-T, C + pi).
# Off the pole either branch is smooth; where the tool axis passes *through* the pole (tilt
# exactly zero, C undefined) a fixed branch makes C jump by pi there, while switching the
# sign of the tilt at the crossing keeps both axes continuous and smooth (the tilt passes
# through zero, C does not move). A plan fixes, once per segment and as a function of the
# arc length s, which branch holds where, so that every caller's sampling of the segment
# (optimizer grid, simulation table, NC blocks) sees the same q(s).

#: a flip of C at a pole crossing the travel forbids to switch at is spread over a window
#: in s where the commanded tool axis stays within this fraction of the orientation limit
FLIP_ORIENTATION_SHARE = 0.25
#: max over x in [-1, 1] of |x| sin(pi step7((x + 1) / 2)): the commanded tool axis leaves a
#: straight pole crossing of rate |O'| by at most this x |O'| x half-width during a flip
_FLIP_DEVIATION = 0.17642


def _step7(x: np.ndarray) -> np.ndarray:
    """Smooth step 0 -> 1 on [0, 1] and its first three derivatives (zero at both ends), (4, n)."""
    x = np.clip(x, 0.0, 1.0)
    v = x ** 4 * (35 - 84 * x + 70 * x ** 2 - 20 * x ** 3)
    d1 = 140 * x ** 3 * (1 - x) ** 3
    d2 = 420 * x ** 2 * (1 - x) ** 2 * (1 - 2 * x)
    d3 = 840 * x * (1 - x) * (1 - 5 * x + 5 * x ** 2)
    return np.stack([v, d1, d2, d3])


@dataclass(frozen=True)
class PoleCrossing:
    """Where a segment's tool axis passes through the pole (tilt zero), and what the plan does.

    ``flip``: False switches the tilt sign there (C continuous); True keeps the sign (travel
    forbids the other one) and turns C by ``direction`` * pi smoothly over ``s_mm`` +- ``half_width_mm``.
    """

    s_mm: float
    flip: bool = False
    half_width_mm: float = 0.0
    direction: int = 1
    #: C at the pole (the limit of the switched branch, on the plan's turn) and the half-width
    #: in s within which C is blended into it (atan2 of a near-zero O_xy has noisy derivatives)
    c_pole: float = 0.0
    hold_mm: float = 0.0
    #: first and second s-derivative of C at the pole (C is blended into this Taylor model)
    c_rate: float = 0.0
    c_curv: float = 0.0


@dataclass(frozen=True)
class BranchPlan:
    """A segment's inverse-kinematics branch as a function of arc length (see :func:`plan_branches`).

    Passed as ``c_start`` to :meth:`kinematics.Kinematics.inverse` and :func:`kinematics.axes_jet`.
    ``sign0``: the tilt sign at s = 0; ``c0``: C at s = 0; ``crossings``: pole crossings in
    order of s; ``s_tab``/``c_tab``: C along the segment (unwrapped, flips not included), which
    picks C's turn at any s; ``travel_ok``: False when no branch keeps the tilt inside its travel.
    """

    sign0: int
    c0: float
    crossings: tuple = ()
    s_tab: np.ndarray = field(default=None, repr=False, compare=False)
    c_tab: np.ndarray = field(default=None, repr=False, compare=False)
    path: object = field(default=None, repr=False, compare=False)
    travel_ok: bool = True

    @property
    def events(self) -> bool:
        return bool(self.crossings)

    @property
    def flips(self) -> tuple:
        return tuple(c for c in self.crossings if c.flip)

    @property
    def end_sign(self) -> int:
        """The tilt sign at the end of the segment."""
        sg = self.sign0
        for c in self.crossings:
            if not c.flip:
                sg = -sg
        return sg

    def sign_eff(self, s: np.ndarray) -> np.ndarray:
        """Sign of the branch that is continuous through every crossing (flips aside)."""
        cs = np.array([c.s_mm for c in self.crossings])
        n_passed = np.searchsorted(cs, s, side="right") if cs.size else np.zeros(np.shape(s), dtype=int)
        return self.sign0 * np.where(n_passed % 2 == 0, 1, -1)

    def phi_jet(self, s: np.ndarray) -> np.ndarray:
        """Jet (4, n) of the C added by forced flips along s."""
        out = np.zeros((4, np.size(s)))
        for c in self.flips:
            w = 2.0 * c.half_width_mm
            st = _step7((s - (c.s_mm - c.half_width_mm)) / w)
            out += c.direction * np.pi * st / (w ** np.arange(4))[:, None]
        return out

    @property
    def feature_s(self) -> np.ndarray:
        """Arc lengths that resolve the flips (for tables of q(s) that interpolate between samples)."""
        if not self.flips:
            return np.zeros(0)
        return np.concatenate([np.linspace(c.s_mm - c.half_width_mm, c.s_mm + c.half_width_mm, 257)
                               for c in self.flips])

    def s_of(self, P: np.ndarray, O: np.ndarray) -> np.ndarray:
        """Arc length of poses on this segment's path (nearest tabulated pose, then Newton)."""
        from scipy.spatial import cKDTree

        path = self.path
        s_t = self.s_tab
        key = np.column_stack([path.point(s_t), 100.0 * path.axis(s_t)])
        _, idx = cKDTree(key).query(np.column_stack([P, 100.0 * O]))
        s = s_t[idx]
        for _ in range(4):
            J = path.position(s)
            d = J[0] - P
            g = np.einsum("ni,ni->n", d, J[1])
            h = np.einsum("ni,ni->n", J[1], J[1]) + np.einsum("ni,ni->n", d, J[2])
            s = np.clip(s - g / np.where(np.abs(h) > 1e-12, h, 1.0), 0.0, path.length_mm)
        return s


def _c_raw(kin, O: np.ndarray, sign: np.ndarray) -> np.ndarray:
    return kin.spin_of(O, sign)


def _tilt_from_c(kin, O: np.ndarray, c: np.ndarray) -> np.ndarray:
    """The tilt that, with this C, points the tool closest to O (exactly O where C is O's azimuth)."""
    return kin.tilt_from_spin(O, c)


#: around a pole crossing C is blended into its pole value where the tilt is below this
HOLD_TILT_RAD = 1e-3


def plan_c_jet(kin, plan: BranchPlan, O: np.ndarray, s: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray]:
    """C along s by the plan as a jet (4, n) from the unit tool-axis jet O (4, n, 3), and the
    indices where C is undefined (held)."""
    from . import jets

    o = kin.canon(O)
    r = np.hypot(o[0, :, 0], o[0, :, 1])
    singular = r < np.sin(kin.singular_tilt_rad)
    sgn = plan.sign_eff(s)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        c = jets.atan2(sgn * o[..., 0], -sgn * o[..., 1])
        if kin.frame.lam < 0:
            c = -c
    ref = np.interp(s, plan.s_tab, plan.c_tab)
    c[0] = np.where(singular, ref, c[0] + 2 * np.pi * np.round((ref - c[0]) / (2 * np.pi)))
    c[1:, singular] = 0.0
    for x in plan.crossings:
        if x.hold_mm <= 0:
            continue
        tt = np.abs(s - x.s_mm)
        near = tt < 2 * x.hold_mm
        if not near.any():
            continue
        w = _step7((tt[near] - x.hold_mm) / x.hold_mm)
        w[1] *= np.sign(s[near] - x.s_mm) / x.hold_mm
        w[2] /= x.hold_mm ** 2
        w[3] *= np.sign(s[near] - x.s_mm) / x.hold_mm ** 3
        d = s[near] - x.s_mm
        model = np.stack([x.c_pole + x.c_rate * d + 0.5 * x.c_curv * d ** 2, x.c_rate + x.c_curv * d,
                          np.full(d.size, x.c_curv), np.zeros(d.size)])
        cn = c[:, near]
        cn[:, singular[near]] = model[:, singular[near]]
        c[:, near] = model + jets.mul(w, cn - model)
    return c + plan.phi_jet(s), np.flatnonzero(singular)


def plan_rotaries(kin, plan: BranchPlan, O: np.ndarray, s: np.ndarray
                   ) -> tuple[np.ndarray, np.ndarray]:
    """Tilt and C (n, 2) at arc lengths s by the plan, and the indices where C is held."""
    from . import jets

    cj, singular = plan_c_jet(kin, plan, jets.constant(O), s)
    c = cj[0]
    return np.column_stack([_tilt_from_c(kin, O, c), c]), singular


def plan_branches(kin, path, c_start: float | None = None, prefer: int | None = None,
                  joined: bool = False, orientation_tol_rad: float = 1e-3) -> BranchPlan:
    """Choose a segment's inverse-kinematics branch along its arc length (``kin``: the
    machine's :class:`kinematics.Kinematics`, ``path``: the segment's PathSpline).

    The rule: off the pole a branch (the sign of the tilt axis, A or B) is kept; where the
    tool axis passes through the pole (closer than ``singular_tilt_rad``, the trace of the
    tool axis crossing rather than touching it) the sign switches, so the tilt goes through
    zero and C stays continuous, wherever the tilt axis's travel allows the other sign.
    The sign at the start is ``prefer`` (the previous segment's end sign) or the machine's
    ``tilt_sign``, unless another choice avoids C flips or the travel needs it. Where no
    branch avoids a flip (travel, or ``branch_fixed``), C turns by pi as a smooth function
    of s over a window short enough that the commanded tool axis stays within
    ``FLIP_ORIENTATION_SHARE`` x ``orientation_tol_rad`` of O(s) (the tilt stays of one
    sign); the optimizer's axis limits then slow the feed down through it.
    ``joined``: the segment starts where the previous one ended, without a move between
    them (a corner), so a change of sign there would itself flip C.
    """
    from scipy.optimize import minimize_scalar

    L = float(path.length_mm)
    thr = np.sin(kin.singular_tilt_rad)
    fit = path.s_fit_mm if getattr(path, "s_fit_mm", None) is not None else path.s_cl_mm
    s = np.unique(np.concatenate([np.linspace(0.0, L, max(401, int(L * 20) + 1)), np.clip(fit, 0, L)]))
    # the pole is the tool axis on the spin axis: measured in the canonical spin/tilt frame
    O = kin.canon(path.axis(s))
    r = np.hypot(O[:, 0], O[:, 1])

    def r2(x):
        o = kin.canon(path.axis(np.array([x])))[0]
        return o[0] ** 2 + o[1] ** 2

    # -- pole events: local minima of the tilt that reach the pole
    # (a constant tilt, as in 3+2 work, is no minimum: the candidates must dip below a
    # neighbour, or lie on the pole already; and the grid, 1/20 mm, brackets a crossing
    # within |dr/ds| / 40 of the pole, so 0.05 leaves room for 2 rad/mm)
    mid, lo_n, hi_n = r[1:-1], r[:-2], r[2:]
    dip = (mid <= lo_n) & (mid <= hi_n) & ((mid < np.maximum(lo_n, hi_n)) | (mid < thr))
    # (only the pole itself, o_z > 0: the antipole, tool axis against the spin axis, is
    # reachable only on ab-table at A = -90 deg, and a branch switch there would turn the
    # tilt a full turn; there the spin rotary is held as at a touch)
    cand = np.flatnonzero(dip & (mid < 0.05) & (O[1:-1, 2] > 0)) + 1
    poles = []
    for i in cand:
        sm, rm = s[i], r[i]
        if rm > 0:
            res = minimize_scalar(r2, bounds=(s[i - 1], s[i + 1]), method="bounded",
                                  options={"xatol": 1e-12 * max(L, 1.0)})
            if res.success and np.sqrt(max(res.fun, 0.0)) < rm:
                sm, rm = float(res.x), float(np.sqrt(max(res.fun, 0.0)))
        if rm < thr and 1e-9 * L < sm < L * (1 - 1e-9) and (not poles or sm - poles[-1] > 1e-9 * L):
            poles.append(float(sm))
    crossings = []
    for sm in poles:
        # crossing or touch: does the azimuth on one branch turn by ~pi through the pole?
        eta = 1e-6 * max(L, 1.0)
        while True:
            lo, hi = max(sm - eta, 0.0), min(sm + eta, L)
            Ob = path.axis(np.array([lo, hi]))
            rb = kin.pole_distance(Ob)
            if rb.min() > 100 * thr or eta > 0.05 * L:
                break
            eta *= 2.0
        cb = _c_raw(kin, Ob, np.array([1, 1]))
        if abs(np.angle(np.exp(1j * (cb[1] - cb[0])))) > np.pi / 2:
            crossings.append(sm)

    # -- which sign each interval between crossings takes: fewest flips within travel
    edges = np.concatenate([[0.0], crossings, [L]])
    tilt = np.arctan2(r, O[:, 2])
    m = len(crossings) + 1
    signs = (kin.tilt_sign,) if kin.branch_fixed else (1, -1)
    pref = prefer if prefer in (1, -1) else kin.tilt_sign

    def feasible(j, mu, travel):
        if travel is None:
            return True
        sel = (s >= edges[j]) & (s <= edges[j + 1])
        a = mu * tilt[sel] + kin.tilt_zero
        return bool(np.all((a >= travel[0] - 1e-9) & (a <= travel[1] + 1e-9)))

    def solve(travel):
        inf = float("inf")
        cost = {mu: ((0.0 if mu == pref else (1.0 if joined else 0.01)) if feasible(0, mu, travel) else inf)
                for mu in signs}
        back = []
        for j in range(1, m):
            new, arg = {}, {}
            for mu in signs:
                best, bmu = inf, None
                for nu in signs:
                    cst = cost[nu] + (0.0 if mu == -nu else 1.0)
                    if cst < best:
                        best, bmu = cst, nu
                new[mu] = best if feasible(j, mu, travel) else inf
                arg[mu] = bmu
            back.append(arg)
            cost = new
        mu = min(cost, key=cost.get)
        if not np.isfinite(cost[mu]):
            return None
        seq = [mu]
        for arg in reversed(back):
            seq.append(arg[seq[-1]])
        return seq[::-1]

    travel_ok = True
    seq = solve(kin.tilt_travel_rad)
    if seq is None:
        travel_ok = False
        seq = solve(None)
    sign0 = int(seq[0])
    events = []
    for j, sm in enumerate(crossings):
        if seq[j + 1] == -seq[j]:
            events.append(PoleCrossing(sm))
            continue
        a = np.linalg.norm(path.orientation(np.array([sm]))[1, 0, :2])
        gap = min(sm, L - sm, *(abs(sm - o) for o in crossings if o != sm))
        half = min(FLIP_ORIENTATION_SHARE * orientation_tol_rad / (_FLIP_DEVIATION * max(a, 1e-12)),
                   0.25 * gap)
        events.append(PoleCrossing(sm, True, float(half), 1))

    # -- C along the segment, dense enough to tell C's turn at any s
    extra = [np.linspace(c.s_mm - 1.5 * c.half_width_mm, c.s_mm + 1.5 * c.half_width_mm, 201)
             for c in events if c.flip]
    s_tab = np.unique(np.clip(np.concatenate([s, *extra]), 0.0, L))
    plan = BranchPlan(sign0, 0.0, tuple(events))
    for _ in range(40):
        Ot = path.axis(s_tab)
        c = _c_raw(kin, Ot, plan.sign_eff(s_tab))
        held = kin.pole_distance(Ot) < thr
        if held.all():
            c = np.zeros_like(c)
        elif held.any():
            idx = np.where(~held, np.arange(c.size), -1)
            idx = np.maximum.accumulate(idx)
            idx[idx < 0] = int(np.argmax(~held))
            c = c[idx]
        jump = np.abs(np.angle(np.exp(1j * np.diff(c))))
        big = np.flatnonzero((jump > 0.5) & (np.diff(s_tab) > 1e-9 * max(L, 1.0)))
        if not big.size:
            break
        s_tab = np.unique(np.concatenate([s_tab, 0.5 * (s_tab[big] + s_tab[big + 1])]))
    c = np.unwrap(c)
    if c_start is not None:
        c = c + 2 * np.pi * np.round((c_start - c[0]) / (2 * np.pi))
    held = []
    for k, x in enumerate(events):
        a = np.linalg.norm(path.orientation(np.array([x.s_mm]))[1, 0, :2])
        gap = min(x.s_mm, L - x.s_mm, *(abs(x.s_mm - o.s_mm) for o in events if o is not x))
        hold = min(0.5 * HOLD_TILT_RAD / max(a, 1e-12), 0.2 * gap)
        if x.flip:
            hold = min(hold, 0.5 * x.half_width_mm)
        # C's Taylor model at the pole, from the switched branch a little away from it
        e = 2.0 * hold
        se = np.array([x.s_mm - 2 * e, x.s_mm - e, x.s_mm + e, x.s_mm + 2 * e])
        sgn = BranchPlan(sign0 * (-1) ** k, 0.0, (x,)).sign_eff(se)
        ce = np.unwrap(_c_raw(kin, path.axis(se), sgn))
        # cubic through the four points, evaluated at the pole
        cf = np.polyfit(se - x.s_mm, ce, 3)
        c0 = float(cf[3])
        c0 += 2 * np.pi * np.round((float(np.interp(x.s_mm, s_tab, c)) - c0) / (2 * np.pi))
        held.append(replace(x, c_pole=c0, hold_mm=float(hold), c_rate=float(cf[2]), c_curv=float(2 * cf[1])))
    return BranchPlan(sign0, float(c[0]), tuple(held), s_tab, c, path, travel_ok)
