r"""Orientation-only feed moves: the tool axis turns about a still tip (rotary-limited motion).

Such a move has no tooltip arc length, so it is timed in the tool-axis angle θ [rad]: along
the great circle between two orientations, or through the CL points' orientations (a quintic
through the unit vectors at their cumulative angles) when several consecutive points turn
about the same tip. The machine axes q(θ) come from the inverse kinematics at the still tip,
with dq/dθ, d²q/dθ², d³q/dθ³ from the same jets as q(s) (docs/model.md section 3 with s -> θ):

    q̇ = q' θ̇,  q̈ = q'' θ̇² + q' θ̈,  q⃛ = q''' θ̇³ + 3 q'' θ̇ θ̈ + q' θ⃛.

The move runs a jerk-limited S-curve in θ from rest to rest (:func:`feed.constant_feed_law`)
whose limits (V, A, J) are the largest of the form (r V0, r² A0, r³ J0) (V0, A0, J0 from q'
alone, r in (0, 1]) for which the worst case of the sums above stays within every axis's
limits on a dense θ grid. Its contour error is the orientation error (the angle to the
closest commanded tool axis) and the tip's distance from its still point.
"""
from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from .feed import TimeLaw, constant_feed_law
from .path import _degree

#: θ grid points over which the rotary limits are bounded
GRID = 2001


@dataclass(frozen=True)
class StillPath:
    """What a rotary move offers where a cutting segment offers its PathSpline: no length."""

    s_cl_mm: np.ndarray
    length_mm: float = 0.0


class ToolAxisArc:
    """Unit tool axis O(θ) of a rotary move, θ in [0, length] [rad], with its θ-jet."""

    def __init__(self, O_cl: np.ndarray):
        O = np.asarray(O_cl, dtype=float)
        O = O / np.linalg.norm(O, axis=1, keepdims=True)
        # (atan2 of |cross| and dot keeps full precision for small steps, where arccos of the
        # dot product loses half the digits: the spline through the axes would ring on that)
        steps = np.arctan2(np.linalg.norm(np.cross(O[:-1], O[1:]), axis=1), np.einsum("ij,ij->i", O[1:], O[:-1]))
        self.theta_cl = np.concatenate([[0.0], np.cumsum(steps)])
        self.length_mm = float(self.theta_cl[-1])  # (named as PathSpline's: it is θ here, rad)
        self.O_cl = O
        if len(O) == 2:
            e1 = O[0]
            e2 = O[1] - (O[1] @ e1) * e1
            self._e = (e1, e2 / np.linalg.norm(e2))
            self._spline = None
        else:
            from scipy.interpolate import make_interp_spline

            self._spline = make_interp_spline(self.theta_cl, O, k=_degree(len(O)))

    def orientation(self, theta) -> np.ndarray:
        """Jet of O(θ): (4, n, 3) (normalised; exact great circle for two orientations)."""
        t = np.clip(np.asarray(theta, dtype=float), 0.0, self.length_mm)
        if self._spline is None:
            e1, e2 = self._e
            c, s = np.cos(t)[:, None], np.sin(t)[:, None]
            v = c * e1 + s * e2
            d = -s * e1 + c * e2
            return np.stack([v, d, -v, -d])
        from . import jets

        return jets.normalize(np.stack([self._spline(t, k) for k in range(4)]))

    def axis(self, theta) -> np.ndarray:
        return self.orientation(np.atleast_1d(theta))[0]


@dataclass(frozen=True)
class RotarySegment:
    """An orientation-only feed move: CL points ``points`` turning about the tip ``P``."""

    points: slice
    P: np.ndarray
    arc: ToolAxisArc
    kin: object                    # the kinematics with the branch (tilt sign) of this move
    c_start: float | None
    q_cl: np.ndarray
    path: StillPath
    deviation_mm: float = 0.0
    deviation_line: int = 0
    singular_lines: tuple = ()
    rotary: bool = True

    spline: object = None          # q(θ), a quintic through the inverse kinematics on a dense grid

    def axes_jet(self, theta: np.ndarray) -> np.ndarray:
        """q, dq/dθ, d²q/dθ², d³q/dθ³ at θ: (4, n, k)."""
        th = np.clip(np.asarray(theta, dtype=float), 0.0, self.arc.length_mm)
        return np.stack([self.spline(th, m) for m in range(4)])


def _axes_samples(kin, P: np.ndarray, O: np.ndarray, c_start) -> np.ndarray:
    """Inverse kinematics at the still tip for the tool axes O (a sequence), with the tilt as
    atan2(|O_xy|, O_z), accurate to round-off at a vertical tool axis (arccos(O_z) loses half
    the digits there, which a third derivative would magnify), and the linear axes from it."""
    q = kin.inverse(np.broadcast_to(P, O.shape), O, c_start=c_start).q
    if kin.five_axis:
        q[:, 3] = kin.tilt_of(O, kin.tilt_sign)
        rot = q[:, 3:5]
        q[:, :3] = np.einsum("nij,j->ni", kin.rotation(rot), P) + kin._offset(rot)
    return q


def rotary_segment(kin, P, O_cl, points: slice, c_prev: float | None, sign_prev: int | None
                   ) -> RotarySegment:
    """The rotary move through ``O_cl`` about tip ``P``, on the branch the path is on."""
    from scipy.interpolate import make_interp_spline

    k = kin if sign_prev is None else replace(kin, tilt_sign=int(sign_prev))
    arc = ToolAxisArc(O_cl)
    P = np.asarray(P, dtype=float)
    # the CL points' angles join the grid; grid points closer to one than a tenth of a step
    # go (near-coincident knots would make the spline ring)
    grid = np.linspace(0.0, arc.length_mm, GRID)
    near = np.abs(grid[:, None] - arc.theta_cl[None, :]).min(axis=1) < 0.1 * grid[1]
    th = np.unique(np.concatenate([grid[~near], arc.theta_cl]))
    q = _axes_samples(k, P, arc.orientation(th)[0], c_prev)
    if kin.five_axis and q.shape[0] > 1 and np.abs(np.diff(q[:, 4])).max() > 0.5 * np.pi:
        # the tool axis passes through vertical: on one tilt branch C turns half a turn there
        raise PoleCrossingTurn(points)
    spline = make_interp_spline(th, q, k=5)
    return RotarySegment(points, P, arc, k, c_prev, spline(arc.theta_cl),
                         StillPath(np.zeros(len(O_cl))), spline=spline)


class PoleCrossingTurn(Exception):
    """An orientation-only move whose tool axis passes through vertical (not supported: the
    tilt would have to change sign at the pole, or C turn half a turn about the still tip)."""

    def __init__(self, points: slice):
        super().__init__(points)
        self.points = points


@dataclass
class RotarySchedule:
    """The S-curve in θ of a rotary move, its limits and the axes along it."""

    segment: RotarySegment
    law: TimeLaw                   # s_mm holds θ [rad], feed_mm_s holds θ̇ [rad/s]
    limits: tuple                  # (V, A, J) in rad/s, rad/s², rad/s³
    binding: str                   # the axis limit that sets r (e.g. "A.jerk")
    period_s: float = 1e-3
    feed = None                    # not an optimised feed: the guarantee loop leaves it alone
    problem = None
    rotary = True

    #: how much the S-curve was slowed from the rotary limits (time scale 1/slowed) to keep
    #: the contour errors within their limits
    slowed: float = 1.0

    @property
    def duration_s(self) -> float:
        return self.law.duration_s

    def slow(self, factor: float) -> None:
        """Run the S-curve ``factor`` (< 1) times as fast: (V, A, J) -> (f V, f^2 A, f^3 J)."""
        f = float(factor)
        V, A, J = self.limits
        self.limits = (V * f, A * f * f, J * f ** 3)
        self.slowed *= f
        self.law = constant_feed_law(self.segment.arc.length_mm, *self.limits, self.period_s)

    def time_at(self, theta) -> np.ndarray:
        return self.law.time_at(np.asarray(theta, dtype=float))

    def feed_at(self, theta) -> np.ndarray:
        return np.zeros(np.size(theta))   # the tooltip stands still

    def rate_at(self, theta) -> np.ndarray:
        return np.interp(theta, self.law.s_mm, self.law.feed_mm_s)

    def predictions(self) -> dict:
        return {}

    def axes(self, theta) -> np.ndarray:
        """Machine axes at θ (any order)."""
        return self.segment.axes_jet(theta)[0]


def rotary_limits(machine, seg: RotarySegment) -> tuple[tuple[float, float, float], str]:
    """The largest (V, A, J) = (r V0, r² A0, r³ J0) keeping every axis within its limits.

    V0, A0, J0 are the limits q' alone allows; r in (0, 1] is found by bisection on the
    worst-case chain-rule sums over a dense θ grid. Returns the limits and the binding axis
    limit's name.
    """
    th = np.linspace(0.0, seg.arc.length_mm, GRID)
    qj = seg.axes_jet(th)
    d1, d2, d3 = (np.abs(qj[m]).max(axis=0) for m in (1, 2, 3))
    names = [a.name for a in machine.axes]
    lim = [machine.limit_array(f) for f in ("vmax", "amax", "jmax")]
    with np.errstate(divide="ignore"):
        v0 = np.where(d1 > 0, lim[0] / d1, np.inf)
        a0 = np.where(d1 > 0, lim[1] / d1, np.inf)
        j0 = np.where(d1 > 0, lim[2] / d1, np.inf)
    kv, ka, kj = int(np.argmin(v0)), int(np.argmin(a0)), int(np.argmin(j0))
    V0, A0, J0 = float(v0[kv]), float(a0[ka]), float(j0[kj])
    if not np.isfinite(V0):
        # no axis moves to first order (cannot happen for a real turn); crawl on the tilt axis
        V0, A0, J0 = float(lim[0][3]), float(lim[1][3]), float(lim[2][3])

    def worst(r):
        V, A, J = r * V0, r * r * A0, r ** 3 * J0
        g = np.stack([np.abs(qj[1]) * V / lim[0],
                      (np.abs(qj[2]) * V * V + np.abs(qj[1]) * A) / lim[1],
                      (np.abs(qj[3]) * V ** 3 + 3 * np.abs(qj[2]) * V * A + np.abs(qj[1]) * J) / lim[2]])
        return g.max(axis=1)  # (3 kinds, k axes)

    r = 1.0
    if worst(1.0).max() > 1.0 + 1e-12:
        lo, hi = 0.0, 1.0
        for _ in range(60):
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if worst(mid).max() <= 1.0 else (lo, mid)
        r = lo
    w = worst(r)
    kind, axis = np.unravel_index(int(np.argmax(w)), w.shape)
    binding = f"{names[axis]}.{('velocity', 'acceleration', 'jerk')[kind]}"
    return (r * V0, r * r * A0, r ** 3 * J0), binding


def schedule_rotary(seg: RotarySegment, machine) -> RotarySchedule:
    """The S-curve at the rotary limits, slowed (time scaled) until the K1..K3 prediction of the
    tip's deviation and of the orientation error is within the contour limits."""
    (V, A, J), binding = rotary_limits(machine, seg)
    law = constant_feed_law(seg.arc.length_mm, V, A, J, machine.servo_period_s)
    sc = RotarySchedule(seg, law, (V, A, J), binding, machine.servo_period_s)
    for _ in range(8):
        ratio = contour_ratio(*predicted_errors(sc, machine), machine)
        if ratio <= 1.0:
            break
        sc.slow(0.97 / ratio)
    return sc


def contour_ratio(pos: np.ndarray, ori: np.ndarray, machine) -> float:
    """The larger of tip deviation / position limit and orientation error / orientation limit."""
    r = float(pos.max()) / machine.contour_position_mm if pos.size else 0.0
    if np.isfinite(machine.contour_orientation_rad) and ori.size:
        r = max(r, float(ori.max()) / machine.contour_orientation_rad)
    return r


def predicted_errors(sched: RotarySchedule, machine) -> tuple[np.ndarray, np.ndarray]:
    """Per servo sample (settling tail included): the tip's distance from its still point and
    the orientation error, from the loops' own response to the commanded q(t) (as the default
    ``response`` tracking model predicts cutting segments; the K1..K3 series over-predicts a
    turn's jerk steps many times over)."""
    t, th, contour, ori, over, q_hold, q_act = _rotary_samples(machine, sched)
    return contour, ori


# -- blocks -----------------------------------------------------------------------------------

def _tip_error(sched: RotarySchedule, machine, q0, q1) -> np.ndarray:
    """Largest distance of the tip from its still point along the linearly interpolated blocks."""
    lam = np.array([0.125, 0.25, 0.375, 0.5, 0.625, 0.75, 0.875])
    q = (q0[:, None, :] + lam[None, :, None] * (q1 - q0)[:, None, :]).reshape(-1, q0.shape[1])
    P = machine.kinematics.forward(q)[0].reshape(q0.shape[0], lam.size, 3)
    return np.linalg.norm(P - sched.segment.P, axis=-1).max(axis=1)


def plan_rotary_blocks(sched: RotarySchedule, machine, cl_lines: np.ndarray, opts):
    """G93 blocks of a rotary move: its CL chords, split where the rate θ̇ varies by more than
    the feed tolerance or the linear interpolation of the axes leaves the still tip by more than
    the chord tolerance (not below twice the shortest block time), merged as other blocks are."""
    from .blocks import SegmentBlocks, split_edges

    seg = sched.segment
    cl = seg.arc.theta_cl
    probe = np.linspace(0.0, 1.0, 9)

    def needs_split(s0, s1):
        f = sched.rate_at((s0[:, None] + (s1 - s0)[:, None] * probe).ravel()).reshape(s0.size, probe.size)
        fmax = f.max(axis=1)
        bad = (fmax - f.min(axis=1)) > opts.feed_tolerance * np.maximum(fmax, 1e-12)
        if opts.chord_tolerance_mm > 0 and not opts.tcp:
            bad |= _tip_error(sched, machine, sched.axes(s0), sched.axes(s1)) > opts.chord_tolerance_mm
        return bad

    edges, t = split_edges(cl, needs_split, sched.time_at, sched.duration_s, opts.min_block_time_s)
    is_cl = np.isin(edges, cl)
    owner = np.clip(np.searchsorted(cl, edges[1:] - 1e-12, side="left"), 1, cl_lines.size - 1)
    q = sched.axes(edges)
    P = np.broadcast_to(seg.P, (edges.size - 1, 3)).copy()
    # s_edges: the tooltip does not move (zero length); the axes carry the move
    return SegmentBlocks(np.zeros(edges.size), t, cl_lines[owner], q[1:], P, is_cl[1:], cl.size - 1, owner)


def rotary_report(sched: RotarySchedule, blocks, machine) -> dict:
    """Per-block figures of a rotary move from its commanded law: axis ratios by differences at
    the servo period, predicted errors from the loops' response (tip deviation and orientation
    error; the settling tail counts for the last block), and the binding limit."""
    law = sched.law
    dt = machine.servo_period_s
    q = sched.axes(law.s_mm)
    nb = blocks.t_edges.size - 1
    k = np.clip(np.searchsorted(blocks.t_edges, law.t_s, side="right") - 1, 0, nb - 1)
    lim = [machine.limit_array(f) for f in ("vmax", "amax", "jmax")]
    rep = {n: np.zeros(nb) for n in ("feed_start", "feed_min", "feed_max", "feed_end")}
    preds = {}
    m = max(q.shape[0] - 1, 1)   # the last sample sits at the exact end time, off the period
    for order, kind in ((1, "velocity"), (2, "acceleration"), (3, "jerk")):
        r = np.zeros((m, q.shape[1]))
        if m > order:
            d = np.diff(q[:m], order, axis=0) / dt ** order
            r[order:order + d.shape[0]] = np.abs(d) / lim[order - 1]
        for j, a in enumerate(machine.axes):
            preds[f"{a.name}.{kind}"] = r[:, j]
    pos, ori = predicted_errors(sched, machine)
    # the servo samples of the move, each with the largest error from it to the next sample
    # (the tail's to the last one), so every name has one value per sample
    pos = np.concatenate([pos[:m - 1], [float(pos[m - 1:].max())]])
    ori = np.concatenate([ori[:m - 1], [float(ori[m - 1:].max())]])
    preds["contour_position"] = pos / machine.contour_position_mm
    if np.isfinite(machine.contour_orientation_rad):
        preds["contour_orientation"] = ori / machine.contour_orientation_rad
    kk = k[:m]

    def per_block(v):
        out = np.zeros(nb)
        np.maximum.at(out, kk, v)
        return out

    rep["contour_position_um"] = per_block(pos * 1000)
    rep["contour_orientation_mrad"] = per_block(ori * 1000)
    for kind in ("velocity", "acceleration", "jerk"):
        rep[f"axis_{kind}_ratio"] = per_block(np.max(np.column_stack(
            [preds[f"{a.name}.{kind}"] for a in machine.axes]), axis=1))
    names = list(preds)
    stack = np.column_stack([per_block(preds[n]) for n in names])
    rep["binding"] = np.array(names)[np.argmax(stack, axis=1)]
    rep["family_max"] = {n: float(preds[n].max()) for n in names}
    return rep


# -- simulation -------------------------------------------------------------------------------

def simulate_rotary(machine, sched: RotarySchedule, tail_s: float | None = None):
    """The rotary move's commanded q(t) through the servo loops: the tip's distance from its
    still point is the position error, the angle to the closest commanded tool axis the
    orientation error (its part along the turn past the final axis is end overshoot)."""
    from .simulate import pooled

    t, th_hold, contour, ori, over, q_hold, q_act = _rotary_samples(machine, sched, tail_s)
    zeros = np.zeros(t.size)
    return pooled(t, th_hold, zeros, contour, ori, zeros, over, q_hold, q_act, machine,
                  max(sched.law.s_mm.size - 1, 1))


def _rotary_samples(machine, sched: RotarySchedule, tail_s: float | None = None):
    """Every servo sample of the simulated move: t, θ, tip error, orientation error, its
    overshoot past the final axis, commanded and actual axes."""
    from .closest import closest_orientation
    from .loops import axis_response, settling_time_s

    dt = machine.servo_period_s
    law = sched.law
    q_cmd = sched.axes(law.s_mm)
    tail = settling_time_s(machine) if tail_s is None else tail_s
    n_tail = int(np.ceil(tail / dt))
    t = np.concatenate([law.t_s, law.t_s[-1] + dt * np.arange(1, n_tail + 1)])
    q_hold = np.vstack([q_cmd, np.repeat(q_cmd[-1:], n_tail, axis=0)])
    th_hold = np.concatenate([law.s_mm, np.full(n_tail, law.s_mm[-1])])
    q_act = axis_response(machine, q_hold, dt)
    P_act, O_act = machine.kinematics.forward(q_act)
    contour = np.linalg.norm(P_act - sched.segment.P, axis=1)
    ori, over = closest_orientation(sched.segment.arc, O_act, split_ends=True)
    return t, th_hold, contour, ori, over, q_hold, q_act
