r"""Time-domain verification: axis commands through each closed loop G(s), true contour errors.

Commands are sampled at the servo period and held (zero-order hold, as a servo drive sees
them), filtered by the ZOH discretisation of G(s) from rest, followed by a settling tail.
The actual tool pose comes from forward kinematics; the contour error is the distance to the
closest point of the reference spline (KD-tree seed, Newton refinement), and past either end
only the part normal to the end tangent counts; the tangential part is the end overshoot.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import signal
from scipy.spatial import cKDTree

from .machine import Machine
from .path import PathSpline


@dataclass(frozen=True)
class Simulation:
    """Simulated signals of one segment, sampled at the servo period (tail included).

    ``s_ref`` is the arc length of the closest reference point of each actual sample,
    ``contour_mm`` / ``orientation_rad`` the true contour errors, ``overshoot_mm`` the
    tangential deviation past the path's ends (0 inside), ``t_s`` time from the segment start.
    """

    t_s: np.ndarray
    s_cmd: np.ndarray
    s_ref: np.ndarray
    contour_mm: np.ndarray
    orientation_rad: np.ndarray
    overshoot_mm: np.ndarray
    drive_ratio: dict
    q_cmd: np.ndarray
    q_act: np.ndarray
    drive_s: np.ndarray | None = None
    drive_samples: np.ndarray | None = None
    #: the tool axis's overshoot past the end orientations (along its last turn), rad
    overshoot_orientation_rad: np.ndarray | None = None


def settling_time_s(machine: Machine) -> float:
    """Tail long enough for the slowest closed-loop pole to decay (5 time constants)."""
    from .servo import poles

    slow = [min(abs(p.real) for p in poles(a.den)) for a in machine.axes if a.den is not None]
    return 5.0 / min(slow) if slow else 0.0


def axis_response(machine: Machine, q_cmd: np.ndarray, dt: float) -> np.ndarray:
    """Actual axis positions for commands q_cmd (n, k) held at the servo period, from rest."""
    q0 = q_cmd[0]
    out = np.empty_like(q_cmd)
    for j, ax in enumerate(machine.axes):
        u = q_cmd[:, j] - q0[j]
        if ax.num is not None:
            numd, dend, _ = signal.cont2discrete((np.asarray(ax.num), np.asarray(ax.den)), dt, method="zoh")
            out[:, j] = signal.lfilter(np.ravel(numd), dend, u) + q0[j]
        else:
            # only identified K1..K3: y = r - (K1 r' + K2 r'' + K3 r''') with central differences
            d1 = np.gradient(u, dt)
            d2 = np.gradient(d1, dt)
            d3 = np.gradient(d2, dt)
            K1, K2, K3 = ax.K
            out[:, j] = u - (K1 * d1 + K2 * d2 + K3 * d3) + q0[j]
    return out


def _hermite3(x, y, dy, xq):
    """Cubic Hermite interpolation of (y, y') tabulated at x."""
    i = np.clip(np.searchsorted(x, xq, side="right") - 1, 0, x.size - 2)
    h = (x[i + 1] - x[i])[:, None]
    u = ((xq - x[i]) / (x[i + 1] - x[i]))[:, None]
    h00, h10 = 2 * u ** 3 - 3 * u ** 2 + 1, u ** 3 - 2 * u ** 2 + u
    h01, h11 = -2 * u ** 3 + 3 * u ** 2, u ** 3 - u ** 2
    return h00 * y[i] + h10 * h * dy[i] + h01 * y[i + 1] + h11 * h * dy[i + 1]


def closest_points(path: PathSpline, X: np.ndarray, samples_per_mm: float = 50.0) -> np.ndarray:
    """Arc length of the closest point of the spline to every row of X (n, 3).

    A KD-tree over a dense table of the spline seeds each point; Newton's method on the
    squared distance refines it, with P, P', P'' interpolated from the table (Hermite), which
    is far cheaper than inverting arc length for every sample.
    """
    n = int(max(200, min(2_000_000, path.length_mm * samples_per_mm)))
    s_grid = np.linspace(0.0, path.length_mm, n)
    J = path.position(s_grid)
    _, idx = cKDTree(J[0]).query(X)
    s = s_grid[idx]
    for _ in range(4):
        P = _hermite3(s_grid, J[0], J[1], s)
        P1 = _hermite3(s_grid, J[1], J[2], s)
        P2 = _hermite3(s_grid, J[2], J[3], s)
        d = X - P
        num = np.einsum("ij,ij->i", d, P1)
        den = np.einsum("ij,ij->i", P1, P1) - np.einsum("ij,ij->i", d, P2)
        s = np.clip(s + num / np.where(np.abs(den) > 1e-9, den, 1e-9), 0.0, path.length_mm)
    return s


def closest_orientation(path: PathSpline, O: np.ndarray, samples_per_mm: float = 50.0,
                        split_ends: bool = False):
    """Angle [rad] from every tool axis in O (n, 3) to the closest reference tool axis.

    With ``split_ends``, returns (contour, overshoot): where the closest reference axis is
    that of an end of the path, only the part of the deviation normal to the direction in
    which the tool axis turns there is contour error; the part along it is end overshoot
    (the loops overshoot the final orientation as they do the end point).
    """
    n = int(max(200, min(2_000_000, path.length_mm * samples_per_mm)))
    s_grid = np.linspace(0.0, path.length_mm, n)
    O_grid = path.orientation(s_grid)[0]
    _, idx = cKDTree(O_grid).query(O)
    # The table seeds the search; where the tool axis turns fast, one table step is many
    # mrad, so Newton's method on d/ds (O . O_ref(s)) = 0 finds the closest axis between.
    lo = s_grid[np.maximum(idx - 1, 0)]
    hi = s_grid[np.minimum(idx + 1, n - 1)]
    s = s_grid[idx]
    for _ in range(4):
        jet = path.orientation(s)
        g1 = np.einsum("ni,ni->n", O, jet[1])
        g2 = np.einsum("ni,ni->n", O, jet[2])
        # g2 < 0 near a maximum of the dot product; elsewhere step halfway toward it
        step = np.where(g2 < 0, -g1 / np.where(g2 < 0, g2, -1.0), 0.0)
        s = np.clip(s + step, lo, hi)
    jet = path.orientation(s)
    O_ref = jet[0]
    cross = np.linalg.norm(np.cross(O, O_ref), axis=1)
    ang = np.arctan2(cross, np.einsum("ni,ni->n", O, O_ref))
    # never worse than the table's own nearest axis
    chord = np.linalg.norm(O - O_grid[idx], axis=1)
    ang = np.minimum(ang, 2.0 * np.arcsin(np.clip(chord / 2.0, 0.0, 1.0)))
    if not split_ends:
        return ang
    at_end = (s <= 0.0) | (s >= path.length_mm)
    over = np.zeros_like(ang)
    if at_end.any():
        turn = jet[1][at_end]
        norm = np.linalg.norm(turn, axis=1, keepdims=True)
        turn = np.where(norm > 1e-12, turn / np.maximum(norm, 1e-300), 0.0)
        dev = O[at_end] - O_ref[at_end]
        along = np.einsum("ni,ni->n", dev, turn)
        normal = np.linalg.norm(dev - along[:, None] * turn, axis=1)
        ang[at_end] = np.minimum(ang[at_end], 2.0 * np.arcsin(np.clip(normal / 2.0, 0.0, 1.0)))
        over[at_end] = np.abs(along)
    return ang, over


def axes_table(machine: Machine, path: PathSpline, c_start=None, per_mm: float = 50.0):
    """q(s) as a function: quintic Hermite through q, q', q'' tabulated on a dense s grid.

    Evaluating the splines and inverse kinematics at every servo sample is the cost of a
    simulation; the table makes it a few multiplications (error ~ (Δs)^6 q^(6)).
    """
    from .feed import quintic_hermite
    from .kinematics import axes_jet

    n = int(max(200, min(2_000_000, path.length_mm * per_mm)))
    s_tab = np.linspace(0.0, path.length_mm, n)
    fit = path.s_fit_mm if path.s_fit_mm is not None else path.s_cl_mm
    if fit is not None and fit.size > 1:
        # A short chord with a large rotary step is a feature far narrower than the table
        # step: the path's own points and quarter points between them join the table.
        quarters = fit[:-1, None] + np.diff(fit)[:, None] * np.array([0.0, 0.25, 0.5, 0.75])
        s_tab = np.unique(np.concatenate([s_tab, quarters.ravel(), fit[-1:],
                                          getattr(c_start, "feature_s", np.zeros(0))]))
    qj, _ = axes_jet(machine.kinematics, path.position(s_tab), path.orientation(s_tab), c_start=c_start)

    def q_of_s(s):
        s = np.clip(np.asarray(s, dtype=float), 0.0, path.length_mm)
        return np.column_stack([quintic_hermite(s_tab, qj[0][:, k], qj[1][:, k], qj[2][:, k], s)
                                for k in range(qj.shape[-1])])

    return q_of_s


def simulate_segment(machine: Machine, path: PathSpline, law, c_start=None, tail_s: float | None = None
                     ) -> Simulation:
    """Simulate one segment's time law through the servo loops and measure true errors."""
    dt = machine.servo_period_s
    kin = machine.kinematics
    s_cmd = law.s_mm
    q_cmd = axes_table(machine, path, c_start)(s_cmd)
    tail = settling_time_s(machine) if tail_s is None else tail_s
    n_tail = int(np.ceil(tail / dt))
    t = np.concatenate([law.t_s, law.t_s[-1] + dt * np.arange(1, n_tail + 1)])
    q_hold = np.vstack([q_cmd, np.repeat(q_cmd[-1:], n_tail, axis=0)])
    s_hold = np.concatenate([s_cmd, np.full(n_tail, s_cmd[-1])])
    q_act = axis_response(machine, q_hold, dt)
    P_act, O_act = kin.forward(q_act)
    s_ref = closest_points(path, P_act)
    s_tab = np.linspace(0.0, path.length_mm, int(max(200, min(2_000_000, path.length_mm * 50.0))))
    Jt = path.position(s_tab)
    P_ref = _hermite3(s_tab, Jt[0], Jt[1], s_ref)
    T_ref = _hermite3(s_tab, Jt[1], Jt[2], s_ref)
    T_ref /= np.linalg.norm(T_ref, axis=1, keepdims=True)
    dev = P_act - P_ref
    along = np.einsum("ij,ij->i", dev, T_ref)
    at_end = (s_ref <= 0.0) | (s_ref >= path.length_mm)
    normal = dev - along[:, None] * T_ref
    contour = np.where(at_end, np.linalg.norm(normal, axis=1), np.linalg.norm(dev, axis=1))
    overshoot = np.where(at_end, np.abs(along), 0.0)
    if kin.five_axis:
        ori, ori_over = closest_orientation(path, O_act, split_ends=True)
    else:
        ori = ori_over = np.zeros(t.size)
    ratios, drive_s, per_sample = drive_ratios(machine, q_cmd, s_cmd)
    return Simulation(t, s_hold, s_ref, contour, ori, overshoot, ratios, q_hold, q_act, drive_s, per_sample,
                      ori_over)


def drive_ratios(machine: Machine, q_cmd: np.ndarray, s_cmd: np.ndarray):
    """Drive signals of sampled commands, by finite differences at the servo period: per kind
    the largest ratio of each axis, the arc length each sample's ratios belong to, and the
    largest ratio per sample."""
    dt = machine.servo_period_s
    ratios = {}
    qc = q_cmd[:-1]  # the last sample sits at the exact end time, off the period grid
    per_sample = np.zeros(max(qc.shape[0] - 3, 1))
    for order, field in ((1, "vmax"), (2, "amax"), (3, "jmax")):
        name = {"vmax": "velocity", "amax": "acceleration", "jmax": "jerk"}[field]
        if qc.shape[0] > order + 1:
            r = np.abs(np.diff(qc, order, axis=0) / dt ** order) / machine.limit_array(field)
            ratios[name] = r.max(axis=0)
            m = r.max(axis=1)[: per_sample.size]
            per_sample[: m.size] = np.maximum(per_sample[: m.size], m)
        else:
            ratios[name] = np.zeros(qc.shape[1])
    # the sample a difference of order 3 is centred on
    drive_s = s_cmd[1: 1 + per_sample.size] if s_cmd.size > 1 else s_cmd[:1]
    return ratios, drive_s, per_sample
