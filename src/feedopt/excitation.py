"""Excitation for identification: a band-limited sweep per axis within its drive limits.

Written as an NC program (or CSV) to run on the machine and log for ``feedopt identify``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from . import jets
from .errors import FeedoptError

#: fraction of each axis's velocity, acceleration and jerk limits an excitation sweep uses
EXCITE_FRACTION = 0.8


def _ramp_jet(u: np.ndarray, length: float, sign: float) -> np.ndarray:
    """Jet (in t) of the septic smoothstep of u / length on [0, 1] (0 before, 1 after)."""
    c = np.array([-20.0, 70.0, -84.0, 35.0, 0.0, 0.0, 0.0, 0.0])
    x = np.clip(u / length, 0.0, 1.0)
    inside = (u > 0) & (u < length)
    out = np.stack([np.polyval(np.polyder(c, k) if k else c, x) * (sign / length) ** k for k in range(4)])
    out[1:] *= inside
    return out


def sweep_jet(t_s: np.ndarray, duration_s: float, f_min_hz: float, f_max_hz: float, amplitude: float,
              limits, fraction: float = EXCITE_FRACTION) -> np.ndarray:
    r"""Position, velocity, acceleration and jerk (a jet (4, n)) of a band-limited sweep.

    A logarithmic chirp from ``f_min_hz`` to ``f_max_hz`` over ``duration_s`` (equal time per
    octave) whose amplitude follows the frequency: a smooth minimum (4-norm) of the amplitude
    bound :math:`a` and of what ``fraction`` of the limits allows at the instantaneous angular
    frequency :math:`\omega(t)`,

    .. math::

        x(t) = w(t)\, A(\omega)\, \sinarphi(t), \qquad
        A(\omega) pprox \min\left(a, rac{f v_{max}}{\omega}, rac{f a_{max}}{\omega^2},
        rac{f j_{max}}{\omega^3}
ight),

    with septic-smoothstep ramps :math:`w(t)` (in over a period of f_min, out over ten periods of
    f_max, at most a tenth of the duration each) so that it starts and ends at rest to the
    jerk; scaled down, if need be, so that none of :math:`|\dot x|/v_{max}`,
    :math:`|\ddot x|/a_{max}`, :math:`|\dddot x|/j_{max}` exceeds ``fraction``. Derivatives are
    exact (jets). ``t_s`` is relative to the sweep start; outside [0, duration_s] the jet is 0.
    """
    t = np.asarray(t_s, dtype=float)
    vmax, amax, jmax = limits
    T = float(duration_s)
    c = math.log(f_max_hz / f_min_hz) / T
    w0 = 2.0 * math.pi * f_min_hz
    tc = np.clip(t, 0.0, T)
    om = w0 * np.exp(c * tc)
    phi = np.stack([w0 / c * (np.exp(c * tc) - 1.0), om, c * om, c * c * om])
    u = np.stack([np.log(om), np.full_like(tc, c), np.zeros_like(tc), np.zeros_like(tc)])
    p = 4.0
    S = np.zeros_like(phi)
    for k, bound in enumerate((amplitude, fraction * vmax, fraction * amax, fraction * jmax)):
        q = p * k
        E = bound ** -p * np.exp(q * u[0])
        S = S + jets.compose((E, q * E, q * q * E, q ** 3 * E), u)
    g = -1.0 / p
    s0 = S[0]
    A = jets.compose((s0 ** g, g * s0 ** (g - 1), g * (g - 1) * s0 ** (g - 2),
                      g * (g - 1) * (g - 2) * s0 ** (g - 3)), S)
    ramp_in = min(0.1 * T, 1.0 / f_min_hz)
    ramp_out = min(0.1 * T, 10.0 / f_max_hz)
    win = jets.mul(_ramp_jet(t, ramp_in, 1.0), _ramp_jet(T - t, ramp_out, -1.0))
    x = jets.mul(jets.mul(A, jets.sin(phi)), win)
    x = x * ((t >= 0) & (t <= T))
    peak = max(float(np.abs(x[k]).max()) / lim for k, lim in ((1, vmax), (2, amax), (3, jmax)))
    return x * (min(1.0, fraction / peak) if peak > 0 else 1.0)


@dataclass(frozen=True)
class Sweep:
    """One axis's sweep in an excitation: samples ``first..last`` of the run, times from its start."""

    axis: str
    first: int
    last: int
    t_start_s: float
    t_end_s: float
    f_min_hz: float
    f_max_hz: float
    amplitude: float          # mm or rad
    peak_ratio: tuple         # (velocity, acceleration, jerk) of the rounded samples / limits


@dataclass(frozen=True)
class Excitation:
    """An excitation run: every machine axis sampled at ``block_period_s`` (mm, rad).

    Sample 0 is the start position; each later sample is the end of one NC block.
    """

    t_s: np.ndarray
    q: np.ndarray
    axis_names: tuple[str, ...]
    rotary: tuple[bool, ...]
    sweeps: tuple[Sweep, ...]
    block_period_s: float
    axis_precision: int
    warnings: tuple[str, ...] = ()


def excitation(machine, axes=None, duration_s: float = 10.0, f_min_hz: float | None = None,
               f_max_hz: float | None = None, amplitude_mm: float = 5.0, amplitude_deg: float = 10.0,
               start=None, block_period_s: float = 0.002, fraction: float = EXCITE_FRACTION,
               axis_precision: int = 6) -> Excitation:
    """One sweep per axis in turn (:func:`sweep_jet`), the other axes held at ``start``.

    Samples are rounded to the program's ``axis_precision`` (mm, deg); the flat ends of each
    sweep, where the rounded position equals the start, are left out (no zero-length blocks).

    Parameters
    ----------
    machine : Machine
    axes : sequence of str, optional
        Axes to excite, in order (default all).
    duration_s : float
        Length of each axis's sweep [s].
    f_min_hz, f_max_hz : float, optional
        Band [Hz]; defaults 0.5 Hz and 1.5 times the axis's -3 dB bandwidth (50 Hz without a
        model), at most a tenth of the block rate.
    amplitude_mm, amplitude_deg : float
        Largest excursion from the start position of linear and rotary axes; reduced to stay
        inside the axis's travel when the machine file gives one.
    start : dict, optional
        Axis name -> start position [mm, rad]; default 0.
    block_period_s : float
        Sample (block) period [s].
    fraction : float
        Fraction of each drive limit the sweep may use.
    axis_precision : int
        Decimals of the program's axis words.

    Returns
    -------
    Excitation

    Raises
    ------
    FeedoptError
        For an unknown axis, an empty band, a start outside the travel, or when rounding to
        ``axis_precision`` alone would push the sampled jerk over its limit.
    """
    names = machine.axis_names
    axes = list(names if axes is None else axes)
    for a in axes:
        if a not in names:
            raise FeedoptError(f"axis {a} is not an axis of {machine.name} ({', '.join(names)})")
    if not (duration_s > 0 and block_period_s > 0 and 0 < fraction <= 1):
        raise FeedoptError("the duration and block period must be positive and the limit fraction in (0, 1]")
    start = dict(start or {})
    for a in start:
        if a not in names:
            raise FeedoptError(f"start position for {a}, which is not an axis of {machine.name}")
    q0 = np.array([float(start.get(a, 0.0)) for a in names])
    n_sweep = int(round(duration_s / block_period_s))
    if n_sweep < 100:
        raise FeedoptError(f"a {duration_s:g} s sweep has only {n_sweep} blocks of {block_period_s:g} s")
    t = np.arange(n_sweep + 1) * block_period_s
    warnings, columns, sweeps = [], [], []
    first = 1
    for a in axes:
        ax = machine.axis(a)
        j = names.index(a)
        lo = 0.5 if f_min_hz is None else float(f_min_hz)
        if f_max_hz is None:
            bw = ax.bandwidth_rad_s
            hi = 1.5 * bw / (2 * math.pi) if bw is not None and math.isfinite(bw) else 50.0
            hi = min(hi, 0.1 / block_period_s)
        else:
            hi = float(f_max_hz)
        if not 0 < lo < hi:
            raise FeedoptError(f"axis {a}: the sweep band needs 0 < f_min < f_max, got {lo:g} to {hi:g} Hz")
        if hi > 0.2 / block_period_s:
            raise FeedoptError(f"axis {a}: a sweep to {hi:g} Hz needs blocks of {0.2 / hi:.3g} s or shorter "
                               f"(5 per period); the block period is {block_period_s:g} s")
        unit = "deg" if ax.rotary else "mm"
        to_nc = math.degrees if ax.rotary else float
        amp = math.radians(amplitude_deg) if ax.rotary else float(amplitude_mm)
        if not amp > 0:
            raise FeedoptError("the sweep amplitude must be positive")
        if ax.travel is not None:
            lo_t, hi_t = ax.travel
            if not lo_t < q0[j] < hi_t:
                raise FeedoptError(f"axis {a}: start {to_nc(q0[j]):g} {unit} is not inside its travel "
                                   f"[{to_nc(lo_t):g}, {to_nc(hi_t):g}] {unit}; choose one with --start, "
                                   f"e.g. {a}={to_nc((lo_t + hi_t) / 2):g}")
            room = min(q0[j] - lo_t, hi_t - q0[j])
            if room < amp:
                warnings.append(f"axis {a}: amplitude reduced to {to_nc(room):.6g} {unit} to stay inside "
                                "its travel")
                amp = room
        lim = (ax.limits.vmax, ax.limits.amax, ax.limits.jmax)
        scale = 180.0 / math.pi if ax.rotary else 1.0
        # rounding to the program's decimals adds up to 2^(k-1) resolution / dt^k to the k-th
        # difference: design the sweep under the limits less that, so the written blocks keep
        # within ``fraction`` of them
        res = 10.0 ** -axis_precision / scale
        room_k = [fraction * L - 2 ** (k - 1) * res / block_period_s ** k for k, L in zip((1, 2, 3), lim)]
        if min(rk / (fraction * L) for rk, L in zip(room_k, lim)) < 0.5:
            raise FeedoptError(f"axis {a}: rounding the axis words to {axis_precision} decimals at a "
                               f"{block_period_s:g} s block period leaves too little of the jerk limit for a "
                               "sweep; use a longer --block-period-s or a larger --axis-precision")
        x = sweep_jet(t, t[-1], lo, hi, amp, [rk / fraction for rk in room_k], fraction)[0]
        words = np.round((q0[j] + x) * scale, axis_precision)
        moving = np.flatnonzero(words != np.round(q0[j] * scale, axis_precision))
        if moving.size == 0:
            raise FeedoptError(f"axis {a}: the sweep rounds to no motion at {axis_precision} decimals")
        col = words[moving[0]: moving[-1] + 2] / scale   # back to the start word at the end
        full = np.r_[q0[j], col]
        ratio = tuple(float(np.abs(np.diff(full, k) / block_period_s ** k).max() / lim[k - 1])
                      for k in (1, 2, 3))
        if max(ratio) > fraction * (1 + 1e-6):  # cannot happen (divided differences <= derivatives)
            raise AssertionError(f"excitation of {a} exceeds its limits: {ratio}")
        columns.append((j, col))
        last = first + col.size - 1
        sweeps.append(Sweep(a, first, last, (first - 1) * block_period_s, last * block_period_s, lo, hi,
                            amp, ratio))
        first = last + 1
    n = first
    Q = np.repeat(q0[None, :], n, axis=0)
    for (j, col), sw in zip(columns, sweeps):
        Q[sw.first: sw.last + 1, j] = col
    return Excitation(np.arange(n) * block_period_s, Q, tuple(names),
                      tuple(machine.axis(a).rotary for a in names), tuple(sweeps), float(block_period_s),
                      int(axis_precision), tuple(warnings))


def _blocks_phrase(periods: np.ndarray, block_period_s: float) -> str:
    """How many G93 blocks and how long: most last one period, and a sample whose words repeat
    the previous ones makes its block longer (a multiple of the period)."""
    n = int(periods.size)
    ms = block_period_s * 1000
    longer = int(np.sum(periods > 1))
    if not longer:
        return f"{n} G93 blocks of {ms:g} ms"
    lo, hi = ms * int(periods[periods > 1].min()), ms * int(periods.max())
    span = f"{lo:g} ms" if lo == hi else f"{lo:g} to {hi:g} ms"
    return (f"{n} G93 blocks of {ms:g} ms or a multiple of it ({longer} of them {span}, where the rounded "
            "words of a sample repeat the previous ones)")


def excitation_program(exc: Excitation, machine, source: str = "") -> str:
    """The G-code of an excitation: G21 G90, a rapid to the start, then G93 G1 blocks.

    Every block lasts one block period (inverse-time F = 60 / period, in 1/min); axis words in
    mm and, for rotary axes, degrees; a header comment says what to log.
    """
    from . import __version__
    from .io.nc import Event, NcOptions, format_program

    names = exc.axis_names
    rot = tuple(a for a, r in zip(names, exc.rotary) if r)
    unit = {a: ("deg" if r else "mm") for a, r in zip(names, exc.rotary)}
    swept = [s.axis for s in exc.sweeps]
    # a sample whose rounded words all equal the previous ones is no block of its own: its time
    # goes to the next block that moves (zero-length G93 blocks take no time on some controls)
    scale = np.where(np.array(exc.rotary), 180.0 / math.pi, 1.0)
    words = np.round(exc.q * scale, exc.axis_precision)
    ends = np.flatnonzero(np.any(words[1:] != words[:-1], axis=1)) + 1
    periods = np.diff(np.r_[0, ends])
    header = [f"feedopt {__version__} excitation program for {machine.name}"
              + (f" ({source})" if source else ""),
              "one band-limited sweep per axis in turn (logarithmic chirp, smooth start and stop), the "
              f"other axes held; {_blocks_phrase(periods, exc.block_period_s)}, "
              "within the machine file's velocity, acceleration and jerk limits",
              "CHECK BEFORE RUNNING: the start position (first block, a rapid) and that every axis has "
              "the travel listed below; no tool in the cut, spindle off",
              "log at the servo rate (1 kHz or faster) from before the first block to 1 s after the last: "
              "columns t [s], " + ", ".join(f"{a}_ref, {a}_act" for a in swept)
              + ": position command (_ref) and measured position (_act), mm, rotary axes in deg",
              "then: feedopt identify LOG.csv -m MACHINE.yaml -o IDENTIFIED.yaml",
              "start: " + " ".join(f"{a}{(np.degrees(v) if r else v):.{exc.axis_precision}g}"
                                   for a, v, r in zip(names, exc.q[0], exc.rotary))]
    for s in exc.sweeps:
        j = names.index(s.axis)
        f = np.degrees if exc.rotary[j] else (lambda v: v)
        lo, hi = f(exc.q[s.first: s.last + 1, j].min()), f(exc.q[s.first: s.last + 1, j].max())
        header.append(f"{s.axis}: t = {s.t_start_s:.3f} to {s.t_end_s:.3f} s, {s.f_min_hz:.3g} to "
                      f"{s.f_max_hz:.3g} Hz, travel {lo:.4f} to {hi:.4f} {unit[s.axis]}")
    events = [Event("rapid", values={a: float(exc.q[0, k]) for k, a in enumerate(names)})]
    starts = {}
    for s in exc.sweeps:
        starts[int(ends[np.searchsorted(ends, s.first)])] = s
    for i, k in zip(ends.tolist(), periods.tolist()):
        if i in starts:
            s = starts[i]
            events.append(Event("comment", f"sweep {s.axis}: {s.f_min_hz:.3g} to {s.f_max_hz:.3g} Hz from "
                                f"t = {s.t_start_s:.3f} s"))
        events.append(Event("feed", values={a: float(exc.q[i, j]) for j, a in enumerate(names)},
                            feed=60.0 / (k * exc.block_period_s)))
    opts = NcOptions(axis_precision=exc.axis_precision, feed_precision=3, header=True, comments=True,
                     program_end="M30")
    return format_program(events, header, opts, rot, inverse_time=True)


def excitation_csv(exc: Excitation) -> str:
    """The excitation's reference: t and one <axis>_ref column per axis (mm, deg), like a log."""
    import io

    q = exc.q.copy()
    for k, r in enumerate(exc.rotary):
        if r:
            q[:, k] = np.degrees(q[:, k])
    buf = io.StringIO()
    np.savetxt(buf, np.column_stack([exc.t_s, q]), fmt="%.12g", delimiter=",",
               header=",".join(["t"] + [f"{a}_ref" for a in exc.axis_names]), comments="")
    return buf.getvalue()
