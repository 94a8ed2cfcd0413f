r"""Time-domain verification: axis commands through each closed loop G(s), true contour errors.

Commands are sampled at the servo period and held (zero-order hold, as a servo drive sees
them), filtered by the ZOH discretisation of G(s) from rest, followed by a settling tail.
The actual tool pose comes from forward kinematics; the contour error is the distance to the
closest point of the reference spline near the commanded one (a local search, then Newton's
method), and past either end only the part normal to the end tangent counts; the tangential
part is the end overshoot. Every servo sample is simulated, chunk by chunk; what is kept are
the maxima over bins of about BIN_S, so memory does not grow with the servo rate.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .machine import Machine
from .closest import Reference, closest_orientation_near, closest_points_near, split_orientation_ends
from .path import PathSpline
from .loops import _Loops, settling_time_s
from .workers import SharedSlots, lent, shared_arrays, shared_object


@dataclass(frozen=True)
class Simulation:
    """Simulated signals of one segment, as maxima over bins of ``bin_samples`` servo periods
    (tail included).

    Every sample is simulated; a bin keeps its largest contour error (with the arc length
    ``s_ref`` of the closest reference point at that sample), its largest orientation error,
    overshoot and drive ratio, so the maxima are those of the full-rate simulation.
    ``t_s`` / ``s_cmd`` belong to each bin's first sample; ``n_samples`` is the number of
    servo samples simulated. ``q_cmd`` / ``q_act`` (every sample) only when asked for.
    """

    t_s: np.ndarray
    s_cmd: np.ndarray
    s_ref: np.ndarray
    contour_mm: np.ndarray
    orientation_rad: np.ndarray
    overshoot_mm: np.ndarray
    drive_ratio: dict
    q_cmd: np.ndarray | None = None
    q_act: np.ndarray | None = None
    drive_s: np.ndarray | None = None
    drive_samples: np.ndarray | None = None
    #: the tool axis's overshoot past the end orientations (along its last turn), rad
    overshoot_orientation_rad: np.ndarray | None = None
    #: per bin of the motion (tail excluded), the largest axis ratio of each kind
    #: (velocity, acceleration, jerk; backward differences of the commands)
    axis_ratio: dict | None = None
    bin_samples: int = 1
    n_samples: int = 0
    #: per bin, the largest ratio of any limit family (verify.simulate_schedule), for free time
    ratios: dict | None = None
    #: with :class:`PathLimits`, per bin of the motion the largest ratio of the commands' limits
    #: (axis and tangential v/a/j, the programmed feed), in place of ``axis_ratio``
    motion_ratio: np.ndarray | None = None


@dataclass(frozen=True)
class PathLimits:
    """The limits of the path's own motion that a simulation rates its commands against, besides
    the axes': tangential velocity, acceleration and jerk (mm/s, mm/s^2, mm/s^3) and the
    programmed feed as a function of s [mm/s] (None: no cap)."""

    tangential: tuple
    feed_cap: object = None


#: servo samples simulated at once: memory stays bounded at any program length
CHUNK_SAMPLES = 1 << 16
#: chunks of a simulation waiting for each lent worker at most (simulate_segment)
CHUNKS_WAITING = 4
#: the duration of the bins a simulation keeps its maxima in
BIN_S = 5e-4
#: bins whose middle sample's error is within this share of a chunk's largest are measured at
#: every sample (the others keep their middle sample's)
PROBE_NEAR_MAX = 0.02
#: the commanded axes' table per mm of path (quintic Hermite of q, q', q'', plus the path's own
#: points and quarter points between them)
AXES_PER_MM = 20.0
#: how far along the path (beyond the position's search) the closest tool axis is sought
_ORI_REACH_MM = 2.0
_KINDS = (("velocity", "vmax"), ("acceleration", "amax"), ("jerk", "jmax"))


def bin_samples(dt_s: float) -> int:
    """Servo samples per bin of about BIN_S."""
    return max(1, int(round(BIN_S / dt_s)))


def pool_max(x: np.ndarray, B: int) -> np.ndarray:
    """Largest value of x (n, ...) in each run of B samples (the last run may be shorter)."""
    x = np.asarray(x)
    if B == 1 or x.shape[0] == 0:
        return x
    return np.maximum.reduceat(x, np.arange(0, x.shape[0], B), axis=0)


def pool_argmax(x: np.ndarray, B: int) -> np.ndarray:
    """Index of the largest value of x (n,) in each run of B samples."""
    n = x.shape[0]
    if B == 1:
        return np.arange(n)
    nb = -(-n // B)
    xp = np.full(nb * B, -np.inf)
    xp[:n] = x
    return np.minimum(np.argmax(xp.reshape(nb, B), axis=1) + B * np.arange(nb), n - 1)


def axes_table(machine: Machine, path: PathSpline, c_start=None, per_mm: float = 50.0):
    """q(s) as a function: quintic Hermite through q, q', q'' tabulated on a dense s grid.

    Evaluating the splines and inverse kinematics at every servo sample is the cost of a
    simulation; the table makes it a few multiplications (error ~ (Δs)^6 q^(6)). The table is
    built piece by piece, where the samples asked for lie (a simulation asks in order of s),
    so that its memory does not grow with the path's length.
    """
    return _AxesTable(machine, path, c_start, per_mm)


class _AxesTable:
    #: table rows built at once (at least the stretch asked for)
    PIECE_ROWS = 40_000

    def __init__(self, machine: Machine, path: PathSpline, c_start, per_mm: float):
        from .branches import BranchPlan

        self.kin, self.path, self.c_start = machine.kinematics, path, c_start
        self.s_all = table_points(path, c_start, per_mm)
        self.plan = c_start if isinstance(c_start, BranchPlan) else None
        self.piece = None  # (first row, last row, s, jets)

    def _build(self, i0: int, i1: int):
        from dataclasses import replace

        from .kinematics import axes_jet

        s = self.s_all[i0:i1 + 1]
        kin, c0 = self.kin, self.c_start
        if self.plan is not None and not self.plan.events:
            # one branch all along: the C turn at this piece's start continues the last piece's
            kin, c0 = replace(kin, tilt_sign=self.plan.sign0), self.plan.c0
        pc = self.piece
        if (self.plan is None or not self.plan.events) and pc is not None and pc[0] <= i0 <= pc[1]:
            c0 = float(self(np.array([s[0]]))[0, -1])
        if self.plan is not None and self.plan.events:
            qj, _ = axes_jet(kin, self.path.position(s), self.path.orientation(s), c_start=self.plan, s=s)
        else:
            qj, _ = axes_jet(kin, self.path.position(s), self.path.orientation(s), c_start=c0)
        self.piece = (i0, i1, s, qj[:3].copy())

    def __call__(self, s, s_lo=None, split: bool = False):
        """q at s (+ s_lo); with ``split``, as hi + lo, what the float loses to rounding apart
        (a C axis wound through tens of turns holds hundreds of radians, whose last digit's
        third difference at the servo period is a jerk of a percent of its limit)."""
        from .feed import quintic_hermite, quintic_hermite_split

        s = np.clip(np.asarray(s, dtype=float), 0.0, self.path.length_mm)
        n = self.s_all.size
        i0 = int(np.clip(np.searchsorted(self.s_all, s.min(), side="right") - 1, 0, n - 2))
        i1 = int(np.clip(np.searchsorted(self.s_all, s.max(), side="left"), i0 + 1, n - 1))
        pc = self.piece
        if pc is None or i0 < pc[0] or i1 > pc[1]:
            # (a new piece overlaps the last one, whose C it continues)
            start = i0 if pc is None or i0 < pc[0] else max(pc[0], min(i0, pc[1] - 1))
            self._build(start, min(n - 1, max(i1, start + self.PIECE_ROWS)))
            pc = self.piece
        _, _, st, qj = pc
        # (every axis at once: one search of the table and one set of weights)
        if split:
            return quintic_hermite_split(st, qj[0], qj[1], qj[2], s, s_lo)
        return quintic_hermite(st, qj[0], qj[1], qj[2], s, s_lo)


def table_points(path: PathSpline, c_start=None, per_mm: float = 50.0) -> np.ndarray:
    """A dense s grid with the path's own points and quarter points between them (a short
    chord with a large rotary step is a feature far narrower than the grid step)."""
    n = int(max(200, min(2_000_000, path.length_mm * per_mm)))
    s_tab = np.linspace(0.0, path.length_mm, n)
    fit = path.s_fit_mm if path.s_fit_mm is not None else path.s_cl_mm
    if fit is not None and fit.size > 1:
        quarters = fit[:-1, None] + np.diff(fit)[:, None] * np.array([0.0, 0.25, 0.5, 0.75])
        s_tab = np.unique(np.concatenate([s_tab, quarters.ravel(), fit[-1:],
                                          getattr(c_start, "feature_s", np.zeros(0))]))
    return s_tab


class _Poses:
    """Actual and commanded tool poses of a chunk's samples, by forward kinematics of the
    samples asked for alone, the probes' (which both error kinds measure) kept.
    ``at(i)`` is (P_act, O_act, P_cmd, O_cmd, r_pos): r_pos the closest point's search
    radius along the path, four times the tooltip's tracking error (plus 1 um)."""

    def __init__(self, kin, q_act: np.ndarray, q_cmd: np.ndarray, probes: np.ndarray):
        self.kin, self.q_act, self.q_cmd = kin, q_act, q_cmd
        self.probes = probes
        self.at_probes = self._at(probes)

    def _at(self, i: np.ndarray) -> tuple:
        P_act, O_act = self.kin.forward(self.q_act[i])
        P_cmd, O_cmd = self.kin.forward(self.q_cmd[i])
        return P_act, O_act, P_cmd, O_cmd, 4.0 * np.linalg.norm(P_act - P_cmd, axis=1) + 1e-3

    def at(self, i: np.ndarray) -> tuple:
        return self.at_probes if i is self.probes else self._at(i)

    def actual(self, i: np.ndarray) -> np.ndarray:
        """The actual tooltips alone (n, 3)."""
        return self.kin.forward(self.q_act[i])[0]


def _probes(n: int, B: int) -> np.ndarray:
    """The samples :func:`_by_bins` measures first: every bin's middle one (all of them for
    bins of one sample or a chunk of under two bins)."""
    if B <= 1 or n < 2 * B:
        return np.arange(n)
    return np.minimum(np.arange(0, n, B) + B // 2, n - 1)


def _by_bins(n: int, B: int, errors, near: float = PROBE_NEAR_MAX, probes: np.ndarray | None = None,
             near_errors=None) -> list[np.ndarray]:
    """``errors(idx)`` (a tuple of arrays, the first the error itself) at every one of n samples,
    measured at the middle sample of each bin of B, and at every sample of the bins whose
    probe comes within ``near`` of the largest probe and is a local maximum of the probes or
    next to one: each bin holds its probe's values, those bins their own. Those samples are
    measured by ``near_errors(idx, values)`` where given, with the probes' values to start from.

    The true errors are the loops' response, smooth over a bin (0.5 ms against loops of some
    tens of Hz at most), so a bin's maximum is its middle sample's to a few parts in 10^4
    near a peak, and the largest error of the chunk is found exactly: it lies in the bin of a
    local maximum of the probes or in one next to it.
    """
    probe = _probes(n, B) if probes is None else probes
    if B <= 1 or n < 2 * B:
        return list(errors(probe))
    vals = errors(probe)
    out = [np.repeat(v, B, axis=0)[:n] for v in vals]
    key = vals[0]
    top = float(key.max())
    if top > 0.0:
        # Around the probes' local maxima alone: a smooth error peaks in the bin of the
        # largest probe near it or in a bin next to that one. On an optimal schedule the
        # error stays within ``near`` of its largest along most of a chunk (87% of the 8k
        # wound path's bins), but it has a local maximum in 2% of them.
        peak = np.ones(key.size, dtype=bool)
        peak[1:] &= key[1:] >= key[:-1]
        peak[:-1] &= key[:-1] >= key[1:]
        around = peak.copy()
        around[1:] |= peak[:-1]
        around[:-1] |= peak[1:]
        hot = (key >= (1.0 - near) * top) & around
        idx = np.flatnonzero(np.repeat(hot, B)[:n])
        for o, v in zip(out, errors(idx) if near_errors is None else near_errors(idx, vals)):
            o[idx] = v
    return out


def _measure(kin, path: PathSpline, extra, B_probe: int, B: int, q_act: np.ndarray, q_cmd: np.ndarray,
             s_c: np.ndarray) -> tuple:
    """A chunk's errors per bin of B samples: the reference point where the contour error is
    largest, that error, and the largest orientation error and overshoots at the ends, from
    the actual and commanded axes q_act, q_cmd at the commanded s_c; measured at one probe a
    bin of ``B_probe`` samples and at every sample near the largest (:func:`_by_bins`). A
    plain function of picklable arguments: a worker's task, or this process's."""
    L = path.length_mm
    # The tool poses only where the errors are measured (the bins' probes and the samples
    # near the largest): forward kinematics at every sample cost a sixth of a simulation.
    # The closest reference point lies within the tracking error of the commanded one,
    # in space; along the path a few times that, as long as the path does not fold back.
    probes = _probes(s_c.size, B_probe)
    poses = _Poses(kin, q_act, q_cmd, probes)
    reach = float(poses.at_probes[4].max()) + _ORI_REACH_MM
    ref = Reference(path, float(s_c.min()) - reach, float(s_c.max()) + reach, kin.five_axis,
                     extra_s=extra)

    def position_errors(i):
        P_act, _, _, _, r_pos = poses.at(i)
        return contour_at(P_act, closest_points_near(ref, P_act, s_c[i], r_pos))

    def position_near(i, at_probes):
        # the samples near the largest error continue from their bin's probe: its closest
        # point, moved along as the command moved (0.2 ms away at most)
        k = np.minimum(i // B, probes.size - 1)
        start = at_probes[1][k] + (s_c[i] - s_c[probes[k]])
        P_act = poses.actual(i)
        return contour_at(P_act, closest_points_near(ref, P_act, s_c[i], None, start))

    def contour_at(P_act, s_ref):
        P_ref, T_ref, _ = ref.split(ref.P(s_ref))
        T_ref = T_ref / np.linalg.norm(T_ref, axis=1, keepdims=True)
        dev = P_act - P_ref
        along = np.einsum("ij,ij->i", dev, T_ref)
        at_end = (s_ref <= 0.0) | (s_ref >= L)
        normal = dev - along[:, None] * T_ref
        contour = np.where(at_end, np.linalg.norm(normal, axis=1), np.linalg.norm(dev, axis=1))
        return contour, s_ref, np.where(at_end, np.abs(along), 0.0)

    def orientation_errors(i):
        # the tool axis lags by about its angle over its turn rate along the path; where
        # it barely turns, any point nearby is about as close
        _, O_act, _, O_cmd, r_pos = poses.at(i)
        ang = np.arccos(np.clip(np.einsum("ni,ni->n", O_act, O_cmd), -1.0, 1.0))
        rate = np.linalg.norm(ref.O(s_c[i])[:, 3:6], axis=1)
        r_ori = np.minimum(4.0 * ang / np.maximum(rate, 1e-12) + 1e-3, r_pos + _ORI_REACH_MM)
        ang, s_o, turn = closest_orientation_near(ref, O_act, s_c[i], r_ori)
        return split_orientation_ends(ref, O_act, ang, s_o, turn, L)

    contour, s_ref, overshoot = _by_bins(s_c.size, B_probe, position_errors, probes=probes,
                                         near_errors=position_near)
    if kin.five_axis:
        ori, ori_over = _by_bins(s_c.size, B_probe, orientation_errors, probes=probes)
    else:
        ori = ori_over = np.zeros(s_c.size)
    k = pool_argmax(contour, B)
    return s_ref[k], contour[k], pool_max(ori, B), pool_max(overshoot, B), pool_max(ori_over, B)


def _motion_ratios(q_before: np.ndarray, lo_before: np.ndarray, q_chunk: np.ndarray, lo_chunk: np.ndarray,
                   mb: int, lim: dict, dt: float, B: int, path_motion: tuple | None = None) -> tuple:
    """The ratios to their limits of a chunk's commands at its first mb samples (its motion),
    by backward differences at the servo period: the commands (hi + lo) are the chunk's
    (q_chunk, lo_chunk) after the last ones of the chunk before (q_before, lo_before). Returns,
    per kind, the largest ratio of each axis (k,) and per bin of B samples the largest of any
    axis, then per bin the largest of all kinds; with ``path_motion`` = (s_before, s_lo_before,
    s, s_lo, tangential limits, feed cap, f, feed), also per bin the largest of those and
    of the tangential and programmed-feed ratios, else None. A plain function of picklable
    arguments: a worker's task, or this process's."""
    off = q_before.shape[0]
    q, q_lo = np.vstack([q_before, q_chunk[:mb]]), np.vstack([lo_before, lo_chunk[:mb]])
    # (axes as rows: the reductions over the axes and over the samples both run along memory)
    qT, loT = np.ascontiguousarray(q.T), np.ascontiguousarray(q_lo.T)
    worst = np.zeros(mb)
    axis_max, axis_bins = {}, {}
    for order, (kind, _) in enumerate(_KINDS, start=1):
        per = np.zeros(mb)
        top = np.zeros(q.shape[1])
        if q.shape[0] > order:
            # (differences of the hi parts are exact; the lo parts carry the rounding)
            d = np.abs(np.diff(qT, order, axis=1) + np.diff(loT, order, axis=1)) / dt ** order / lim[kind][:, None]
            # column i of d is the difference ending at sample i + order of q
            rows = d[:, max(off - order, 0):]
            if rows.shape[1]:
                per[mb - rows.shape[1]:] = rows.max(axis=0)
                top = np.maximum(top, rows.max(axis=1))
        axis_max[kind] = top
        axis_bins[kind] = pool_max(per, B)
        worst = np.maximum(worst, per)
    drive = pool_max(worst, B)
    if path_motion is None:
        return axis_max, axis_bins, drive, None
    s_before, s_lo_before, s, s_lo, lim_t, cap, f, feed = path_motion
    off_s = s_before.size
    s, s_lo = np.concatenate([s_before, s[:mb]]), np.concatenate([s_lo_before, s_lo[:mb]])
    largest = drive.copy()
    # (s_lo holds float32 values, whose differences are taken in float32, as the law's are)
    s_lo32 = s_lo.astype(np.float32)
    for k, lim_k in enumerate(lim_t, start=1):
        r = np.zeros(mb)
        if s.size > k:
            d = np.abs(np.diff(s, k) + np.diff(s_lo32, k)) / dt ** k / lim_k
            rows = d[max(off_s - k, 0):]
            r[mb - rows.size:] = rows
        np.maximum(largest, pool_max(r, B), out=largest)
    if cap is not None:
        sm = s[off_s:]
        c = cap(sm) if callable(cap) else np.broadcast_to(cap, sm.shape)
        f = feed.feed(sm) if f is None else f
        with np.errstate(divide="ignore", invalid="ignore"):
            r = np.where(np.isfinite(c) & (c > 0), f / c, 0.0)
        np.maximum(largest, pool_max(r, B), out=largest)
    return axis_max, axis_bins, drive, largest


def _chunk_of(arrays: tuple, small: tuple) -> tuple:
    """:func:`_measure` and :func:`_motion_ratios` of one chunk: ``arrays`` its actual and
    commanded axes, the commands' lo parts, s and its lo parts (q_act, q_cmd, q_lo, s, s_lo);
    ``small`` the rest of both calls' arguments ((kin, path, extra, B_probe, B), and None
    where the chunk has no motion, else (the commands and s before it, mb, the limits, dt,
    the path's limits or None))."""
    q_act, q_cmd, q_lo, s_c, s_lo = arrays
    (kin, path, extra, B_probe, B), motion = small
    measured = _measure(kin, path, extra, B_probe, B, q_act, q_cmd, s_c)
    if motion is None:
        return measured, None
    c_q, c_lo, mb, lim, dt, pm = motion
    if pm is not None:
        pm = (pm[0], pm[1], s_c, s_lo, *pm[2:])
    return measured, _motion_ratios(c_q, c_lo, q_cmd, q_lo, mb, lim, dt, B, pm)


def _chunk_shared(desc, ref, bins: tuple, motion) -> tuple:
    """:func:`_chunk_of` with the chunk's arrays in a shared slot and the segment's kinematics,
    path and extra reference points in a shared object (a worker's task; ``bins`` are
    (B_probe, B))."""
    return _chunk_of(shared_arrays(desc), (shared_object(ref) + tuple(bins), motion))


def simulate_segment(machine: Machine, path: PathSpline, law, c_start=None, tail_s: float | None = None,
                     keep_samples: bool = False, chunk_samples: int = CHUNK_SAMPLES,
                     probe: bool = True, limits: PathLimits | None = None) -> Simulation:
    """Simulate one segment's time law through the servo loops and measure true errors.

    The samples (the law's, then a settling tail holding the last command) run in chunks of
    ``chunk_samples``; ``keep_samples`` also returns the commanded and actual axes at every
    sample (memory grows with the servo rate then). The loops run at every servo sample; the
    contour and orientation errors (closest points on the reference path, the costly part)
    are measured once per bin and at every sample where they peak (:func:`_by_bins`);
    ``probe=False`` measures them at every sample. With ``limits``, the commands are also
    rated against the path's own limits (``Simulation.motion_ratio``).
    """
    dt = machine.servo_period_s
    kin = machine.kinematics
    B = bin_samples(dt)
    chunk = max(B, (int(chunk_samples) // B) * B)
    n_law = law.size
    m = max(n_law - 1, 1)  # motion samples: the last sits at the exact end time, off the period
    tail = settling_time_s(machine) if tail_s is None else tail_s
    n = n_law + int(np.ceil(tail / dt))
    q_of_s = axes_table(machine, path, c_start, AXES_PER_MM)
    extra = table_points(path, c_start, 0.0)
    t_end, s_end = float(law.times(n_law - 1, n_law)[0]), float(law.window(n_law - 1, n_law, feed=False)[1][0])

    from .feed import NodeLaw

    # the programmed feed along the law: an optimised feed's spline, evaluated where the
    # ratios are (a worker), else the sampled law's
    feed_spline = law.feed if limits is not None and isinstance(law, NodeLaw) else None
    want_f = limits is not None and limits.feed_cap is not None and feed_spline is None

    def s_at(a, b):
        # samples a..b-1 of the law's s (hi + lo), the last command held after its end; and
        # the feed at them where asked for (else None)
        out = np.full(b - a, s_end)
        lo = np.zeros(b - a)
        f = np.zeros(b - a) if want_f else None
        k = min(b, n_law)
        if k > a:
            _, out[: k - a], lo[: k - a], fk = law.window(a, k, feed=want_f)
            if want_f:
                f[: k - a] = fk
        return out, lo, f

    def t_at(a, b):
        # times of samples a, a + B, ... before b (the tail's continue at the period)
        idx = np.arange(a, b, B)
        inside = idx < n_law
        t = t_end + dt * (idx - n_law + 1)
        t[inside] = law.times(a, min(b, n_law))[::B]
        return t

    q_first = q_of_s(s_at(0, 1)[0])
    loops = _Loops(machine, q_first[0])
    series = any(f is None for f in loops.filters)
    lim = {kind: machine.limit_array(field) for kind, field in _KINDS}
    # the bins' maxima, filled chunk by chunk (a chunk holds whole bins): a long program has
    # millions of bins, and lists of pieces joined at the end would hold them twice
    nb, nb_m = -(-n // B), -(-m // B)
    parts = {k: np.zeros(nb) for k in ("t", "s_cmd", "s_ref", "pos", "ori", "over", "ori_over")}
    parts.update({k: np.zeros(nb_m) for k in ("drive", "drive_s")})
    if limits is not None:
        parts["motion"] = np.zeros(nb_m)
        axis_bins = None  # (the largest ratio of every kind is in "motion")
    else:
        axis_bins = {kind: np.zeros(nb_m) for kind, _ in _KINDS}
    drive_axis = {kind: np.zeros(len(machine.axes)) for kind, _ in _KINDS}
    carry = None  # the last three commands (and s) of the previous chunk, for backward differences
    kept_cmd, kept_act = [], []
    pool, n_workers = lent() or (None, 0)
    pending: dict = {}  # a chunk's first bin -> a worker's measurement of it

    def put(k0: int, measured: tuple, rated: tuple | None) -> None:
        for key, v in zip(("s_ref", "pos", "ori", "over", "ori_over"), measured):
            parts[key][k0: k0 + v.size] = v
        if rated is None:
            return
        axis_max, per_kind, drive, largest = rated
        for kind, _ in _KINDS:
            np.maximum(drive_axis[kind], axis_max[kind], out=drive_axis[kind])
            if axis_bins is not None:
                axis_bins[kind][k0: k0 + drive.size] = per_kind[kind]
        parts["drive"][k0: k0 + drive.size] = drive
        if largest is not None:
            parts["motion"][k0: k0 + largest.size] = largest

    slots = shared_ref = None  # (SharedSlots, made at the first chunk handed to a worker)
    try:
        for a in range(0, n, chunk):
            b = min(n, a + chunk)
            pad_lo, pad_hi = (min(3, a), min(3, n - b)) if series else (0, 0)
            s_c, s_lo, f_c = s_at(a - pad_lo, b + pad_hi)
            q_ext, q_ext_lo = q_of_s(s_c, s_lo, split=True)
            q_act = loops.step(q_ext, pad_lo, pad_hi)
            inner = slice(pad_lo, s_c.size - pad_hi)
            q_cmd, q_cmd_lo, s_c, s_lo = q_ext[inner], q_ext_lo[inner], s_c[inner], s_lo[inner]
            if keep_samples:
                kept_cmd.append(q_cmd)
                kept_act.append(q_act)
            bins = slice(a // B, a // B + -(-(b - a) // B))
            parts["t"][bins] = t_at(a, b)
            parts["s_cmd"][bins] = s_c[::B]
            # the ratios of the motion's commands (the samples before m) continue from the last
            # chunk's commands
            mb = min(b, m) - a
            motion = None
            if mb > 0:
                c_q, c_lo, c_s, c_slo = carry if carry is not None else (q_cmd[:0], q_cmd_lo[:0], s_c[:0], s_lo[:0])
                path_motion = None
                if limits is not None:
                    path_motion = (c_s, c_slo, limits.tangential, limits.feed_cap,
                                   f_c[inner][:mb] if want_f else None, feed_spline)
                motion = (c_q, c_lo, mb, lim, dt, path_motion)
                parts["drive_s"][a // B: a // B + -(-mb // B)] = s_c[:mb][::B]
                last = slice(max(0, mb - 3), mb)
                carry = (np.vstack([c_q, q_cmd[last]])[-3:], np.vstack([c_lo, q_cmd_lo[last]])[-3:],
                         np.concatenate([c_s, s_c[last]])[-3:], np.concatenate([c_slo, s_lo[last]])[-3:])
            # A chunk's errors and ratios are measured here or, where ``--jobs`` lends idle workers
            # to this segment, in one of them, while this process goes on with the next chunk's
            # commands and loops (only they carry from chunk to chunk). A worker gets the chunk's
            # arrays through a shared slot where there is one free, else through its pipe.
            # Up to CHUNKS_WAITING chunks wait for each worker: this process makes commands
            # unevenly (a new stretch of the axes table every few chunks costs two chunks'
            # worth), and a shorter queue left the worker idle meanwhile while this process
            # measured more chunks itself (60k wound path's simulation: a queue of two, 22-28 s;
            # of four, 19-24 s, the same bins).
            arrays = (q_act, q_cmd, q_cmd_lo, s_c, s_lo)
            small = ((kin, path, extra, B if probe else 1, B), motion)
            if sum(not f.done() for f, _ in pending.values()) < CHUNKS_WAITING * n_workers:
                if slots is None:
                    slots = SharedSlots(CHUNKS_WAITING * n_workers + 1, chunk * (3 * q_cmd.shape[1] + 2) * 8)
                    shared_ref = slots.put_object((kin, path, extra))
                slot = slots.put(arrays) if slots.ready and shared_ref is not None else None
                if slot is not None:
                    pending[bins.start] = (pool.submit(_chunk_shared, slot[1], shared_ref, small[0][3:], motion),
                                           slot[0])
                else:
                    pending[bins.start] = (pool.submit(_chunk_of, arrays, small), None)
            else:
                put(bins.start, *_chunk_of(arrays, small))
            for k0 in [k0 for k0, (f, _) in pending.items() if f.done()]:
                f, k = pending.pop(k0)
                put(k0, *f.result())
                if k is not None:
                    slots.release(k)
        for k0, (f, _) in pending.items():
            put(k0, *f.result())
    finally:
        if slots is not None:
            slots.close()
    return Simulation(parts["t"], parts["s_cmd"], parts["s_ref"], parts["pos"], parts["ori"], parts["over"], drive_axis,
                      np.vstack(kept_cmd) if keep_samples else None,
                      np.vstack(kept_act) if keep_samples else None,
                      parts["drive_s"], parts["drive"], parts["ori_over"], axis_bins, B, n,
                      motion_ratio=parts.get("motion"))


def pooled(t, s_cmd, s_ref, contour, ori, overshoot, ori_over, q_cmd, q_act, machine: Machine, n_motion: int,
           keep_samples: bool = False) -> Simulation:
    """A :class:`Simulation` from full-rate signals of a short move (rotary moves)."""
    dt = machine.servo_period_s
    B = bin_samples(dt)
    k = pool_argmax(contour, B)
    qm = q_cmd[:n_motion]
    drive_axis, axis_bins = {}, {}
    worst = np.zeros(qm.shape[0])
    for order, (kind, field) in enumerate(_KINDS, start=1):
        r = np.zeros(qm.shape)
        if qm.shape[0] > order:
            r[order:] = np.abs(np.diff(qm, order, axis=0)) / dt ** order / machine.limit_array(field)
        drive_axis[kind] = r.max(axis=0) if r.size else np.zeros(qm.shape[1])
        per = r.max(axis=1) if r.size else np.zeros(0)
        axis_bins[kind] = pool_max(per, B)
        worst = np.maximum(worst, per)
    return Simulation(np.asarray(t)[::B], np.asarray(s_cmd)[::B], np.asarray(s_ref)[k], contour[k],
                      pool_max(ori, B), pool_max(overshoot, B), drive_axis,
                      q_cmd if keep_samples else None, q_act if keep_samples else None,
                      np.asarray(s_cmd)[:n_motion][::B], pool_max(worst, B), pool_max(ori_over, B),
                      axis_bins, B, int(np.asarray(t).size))
