"""Servo identification from logged runs: tracking coefficients K1..K3 and a closed-loop G(s).

Also the excitation (a band-limited sweep per axis within its drive limits) to log such a run with.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy import linalg, signal

from . import jets, servo
from .errors import FeedoptError, InputError

#: fewest log samples identify accepts
MIN_SAMPLES = 200
#: largest relative deviation of one time step from the median step
TIME_STEP_TOL = 0.01
#: condition number of the (column-scaled) regressor above which K1..K3 cannot be told apart
CONDITION_WARN = 1.0e3
#: Savitzky-Golay polynomial order (the third derivative needs at least 3)
SAVGOL_ORDER = 5
#: default Savitzky-Golay window length [s] (rounded to an odd number of samples)
SAVGOL_WINDOW_S = 0.01
#: fraction of each axis's velocity, acceleration and jerk limits an excitation sweep uses
EXCITE_FRACTION = 0.8


# -- log --------------------------------------------------------------------------------
@dataclass(frozen=True)
class ServoLog:
    """A logged run: reference and actual position per axis on a uniform time grid.

    ``ref``/``act`` are (n, k) in mm and rad (rotary columns converted from the log's unit),
    ``axis_names`` names their columns, ``columns`` the log columns they came from.
    """

    source: str
    t_s: np.ndarray
    axis_names: tuple[str, ...]
    ref: np.ndarray
    act: np.ndarray
    columns: dict = field(default_factory=dict)

    @property
    def sample_period_s(self) -> float:
        return float((self.t_s[-1] - self.t_s[0]) / (self.t_s.size - 1))

    def axis(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        """(reference, actual) of one axis."""
        j = self.axis_names.index(name)
        return self.ref[:, j], self.act[:, j]


def _split_fields(line: str, sep: str | None) -> list[str]:
    return [f.strip().strip('"').strip("'") for f in (line.split(sep) if sep else line.split())]


def read_log(path: str | Path, axes, time_col: str = "t", ref_suffix: str = "_ref",
             act_suffix: str = "_act", rotary=(), rotary_unit: str = "deg",
             require_all: bool = False, min_samples: int = MIN_SAMPLES) -> ServoLog:
    """Read a servo log CSV: a header row, then one row per sample.

    Parameters
    ----------
    path : str or Path
        Text file; fields separated by commas, semicolons, tabs or blanks (from the header);
        lines starting with ``#`` and blank lines are skipped.
    axes : sequence of str
        Candidate axis names; axis ``X`` reads columns ``X<ref_suffix>`` and ``X<act_suffix>``.
    time_col : str
        Name of the time column [s]; the time must increase in uniform steps.
    ref_suffix, act_suffix : str
        Column-name suffixes of the reference (commanded) and actual (measured) positions.
    rotary : sequence of str
        Axes whose columns are angles in ``rotary_unit`` (``"deg"`` or ``"rad"``); linear
        axes are in mm.
    require_all : bool
        Every axis in ``axes`` must have both columns (else only those with any column are
        read, and an axis with one of the two is an error).
    min_samples : int
        Fewest samples accepted.

    Returns
    -------
    ServoLog

    Raises
    ------
    InputError
        Naming the file, the line and the column: a missing column, a non-numeric, NaN or
        infinite cell, a row with too few fields, time that does not increase uniformly,
        too few samples, or an axis whose reference never moves.
    """
    src = str(path)
    if rotary_unit not in ("deg", "rad"):
        raise FeedoptError(f"rotary unit must be deg or rad, not {rotary_unit!r}")
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8-sig")
    except FileNotFoundError:
        raise InputError(src, None, "log file not found") from None
    except IsADirectoryError:
        raise InputError(src, None, "is a directory, not a log file") from None
    except UnicodeDecodeError as exc:
        line = exc.object[:exc.start].count(b"\n") + 1
        raise InputError(src, line, "not UTF-8 text (a servo log is a CSV text file)") from None
    except OSError as exc:
        raise InputError(src, None, f"cannot read log file: {exc.strerror or exc}") from None
    if "\x00" in text:
        raise InputError(src, text[:text.index("\x00")].count("\n") + 1,
                         "binary data (NUL byte): a servo log is a CSV text file")
    rows = [(n, ln) for n, ln in enumerate(text.splitlines(), 1)
            if ln.strip() and not ln.lstrip().startswith("#")]
    if not rows:
        raise InputError(src, None, "empty log: expected a header row and one row per sample")
    hline, header = rows[0]
    sep = next((c for c in (",", ";", "\t") if c in header), None)
    names = _split_fields(header, sep)
    index: dict[str, int] = {}
    for i, nm in enumerate(names):
        index.setdefault(nm, i)
    lower = {nm.lower(): i for i, nm in reversed(list(enumerate(names)))}

    def col(name):
        return index.get(name, lower.get(name.lower()))

    listing = ", ".join(names) if len(names) <= 20 else ", ".join(names[:20]) + ", ..."
    if col(time_col) is None:
        raise InputError(src, hline, f"no time column {time_col!r} in the header (columns: {listing}); "
                         "name it with --time-column")
    chosen, cols = [], {}
    for a in axes:
        rc, ac = col(a + ref_suffix), col(a + act_suffix)
        if rc is None and ac is None and not require_all:
            continue
        for c, nm in ((rc, a + ref_suffix), (ac, a + act_suffix)):
            if c is None:
                raise InputError(src, hline, f"no column {nm!r} for axis {a} in the header (columns: "
                                 f"{listing}); see --ref-suffix/--act-suffix")
        chosen.append(a)
        cols[a] = (rc, ac)
    if not chosen:
        want = ", ".join(f"{a}{ref_suffix}/{a}{act_suffix}" for a in axes)
        raise InputError(src, hline, f"no axis columns in the header (looked for {want}; columns: {listing})")
    take = [col(time_col)] + [c for a in chosen for c in cols[a]]
    data = rows[1:]
    if len(data) < min_samples:
        raise InputError(src, data[-1][0] if data else hline,
                         f"only {len(data)} samples; identification needs at least {min_samples}")
    lines = np.array([n for n, _ in data])
    fields = [_split_fields(ln, sep) for _, ln in data]
    widths = np.array([len(f) for f in fields])
    short = np.flatnonzero(widths <= max(take))
    if short.size:
        k = int(short[0])
        raise InputError(src, int(lines[k]), f"{widths[k]} field(s), but the header has {len(names)} "
                         f"(column {max(take) + 1}, {names[max(take)]!r}, is missing)")
    cells = [[f[c] for c in take] for f in fields]
    try:
        M = np.array(cells, dtype=float)
    except ValueError:
        M = None
    if M is None:
        for k, row in enumerate(cells):
            for c, v in zip(take, row):
                try:
                    float(v)
                except ValueError:
                    raise InputError(src, int(lines[k]), f"column {c + 1} ({names[c]}): {v!r} is not a "
                                     "number") from None
    bad = ~np.isfinite(M)
    if bad.any():
        k, j = (int(v) for v in np.argwhere(bad)[0])
        raise InputError(src, int(lines[k]), f"column {take[j] + 1} ({names[take[j]]}) is {cells[k][j]}: "
                         "every sample needs finite numbers")
    t = M[:, 0]
    dt = np.diff(t)
    back = np.flatnonzero(dt <= 0)
    if back.size:
        k = int(back[0]) + 1
        raise InputError(src, int(lines[k]), f"column {take[0] + 1} ({names[take[0]]}): time {t[k]:g} s "
                         f"does not increase (previous sample {t[k - 1]:g} s); the log must be in time order "
                         "without repeated samples")
    step = float(np.median(dt))
    off = np.flatnonzero(np.abs(dt - step) > TIME_STEP_TOL * step)
    if off.size:
        k = int(off[0]) + 1
        raise InputError(src, int(lines[k]), f"column {take[0] + 1} ({names[take[0]]}): time step "
                         f"{dt[k - 1]:.6g} s differs from the log's {step:.6g} s by more than "
                         f"{TIME_STEP_TOL:.0%}; identification needs uniform sampling (missing or "
                         "resampled rows?)")
    scale = np.array([math.pi / 180.0 if (a in rotary and rotary_unit == "deg") else 1.0 for a in chosen])
    ref = M[:, 1::2] * scale
    act = M[:, 2::2] * scale
    for j, a in enumerate(chosen):
        r = ref[:, j]
        if np.ptp(r) <= 1e-12 * max(1.0, float(np.abs(r).max())):
            c = cols[a][0]
            raise InputError(src, hline, f"column {c + 1} ({names[c]}): the reference of axis {a} is "
                             f"constant ({M[0, 1 + 2 * j]:g}): nothing to identify from; excite the axis "
                             "(feedopt excite) or leave it out with --axes")
    return ServoLog(src, t - t[0], tuple(chosen), ref, act,
                    {a: (names[cols[a][0]], names[cols[a][1]]) for a in chosen})


# -- derivatives and the tracking series -----------------------------------------------------
def sample_period(t_s: np.ndarray) -> float:
    """Mean step of a uniform time vector [s]."""
    t = np.asarray(t_s, dtype=float)
    if t.size < 2:
        raise FeedoptError("need at least two samples")
    return float((t[-1] - t[0]) / (t.size - 1))


def savgol_window(dt: float, window: int | None = None, polyorder: int = SAVGOL_ORDER) -> int:
    """The Savitzky-Golay window [samples]: ``window`` checked, or about 10 ms of samples, odd."""
    if window is None:
        w = int(round(SAVGOL_WINDOW_S / dt))
        w += 1 - w % 2
        return max(w, polyorder + 1 + (polyorder + 1) % 2)
    if window % 2 == 0 or window <= polyorder:
        raise FeedoptError(f"the Savitzky-Golay window must be an odd number of samples above "
                           f"{polyorder}, not {window}")
    return int(window)


def derivatives(r: np.ndarray, dt: float, window: int, polyorder: int = SAVGOL_ORDER) -> np.ndarray:
    r"""(n, 3) array of :math:`\dot r, \ddot r, \dddot r` by Savitzky-Golay differentiation."""
    return np.stack([signal.savgol_filter(r, window, polyorder, deriv=k, delta=dt) for k in (1, 2, 3)],
                    axis=1)


@dataclass(frozen=True)
class TrackingFit:
    r"""Least-squares tracking coefficients of one axis.

    Attributes
    ----------
    K : (3,) array
        :math:`K_1` [s], :math:`K_2` [s^2], :math:`K_3` [s^3].
    ci95 : (3,) array
        Half widths of 95% confidence intervals (normal approximation, residual variance
        inflated for its lag-1 autocorrelation). They describe noise only: when the series is
        a structurally poor model (``r2`` well below 1), judge it by prediction instead.
    r2 : float
        Coefficient of determination of the fit on e.
    rms_residual : float
        RMS of e minus the fitted series [mm or rad].
    condition : float
        Condition number of the column-scaled regressor :math:`[\dot r, \ddot r, \dddot r]`.
    warning : str or None
        Set when ``condition`` exceeds :data:`CONDITION_WARN`.
    window : int
        Savitzky-Golay window used [samples].
    """

    K: np.ndarray
    ci95: np.ndarray
    r2: float
    rms_residual: float
    condition: float
    warning: str | None
    window: int
    samples: int


def fit_tracking(t_s: np.ndarray, r: np.ndarray, y: np.ndarray, window: int | None = None,
                 polyorder: int = SAVGOL_ORDER) -> TrackingFit:
    r"""Fit the tracking series of docs/model.md section 4 to a log by least squares.

    .. math::

        e = r - y \approx K_1 \dot r + K_2 \ddot r + K_3 \dddot r

    The derivatives come from Savitzky-Golay filters (``window`` samples, ``polyorder``);
    ``window`` samples at each end are left out (the filters are least accurate there). For a
    loop with a slow pole (the thesis machine has one near -6.1 rad/s) the truncated series is
    not the Maclaurin series of :math:`1 - G(s)`: least squares returns what fits the
    excitation band, so judge the result by prediction.

    Parameters
    ----------
    t_s : (n,) array
        Uniform sample times [s].
    r, y : (n,) arrays
        Reference and actual position.
    window : int, optional
        Savitzky-Golay window [samples, odd]; default about 10 ms (:func:`savgol_window`).
    polyorder : int
        Savitzky-Golay polynomial order.

    Returns
    -------
    TrackingFit
    """
    r = np.asarray(r, dtype=float)
    y = np.asarray(y, dtype=float)
    dt = sample_period(t_s)
    W = savgol_window(dt, window, polyorder)
    if r.size < 2 * W + 10:
        raise FeedoptError(f"{r.size} samples are too few for a Savitzky-Golay window of {W}")
    D = derivatives(r, dt, W, polyorder)[W:-W]
    e = (r - y)[W:-W]
    scale = np.linalg.norm(D, axis=0)
    if not np.all(scale > 0):
        raise FeedoptError("the reference has no motion inside the fit window")
    U, S, Vt = np.linalg.svd(D / scale, full_matrices=False)
    Ks = Vt.T @ ((U.T @ e) / S)
    K = Ks / scale
    res = e - D @ K
    ssr = float(res @ res)
    m = e.size
    sst = float(np.sum((e - e.mean()) ** 2))
    r2 = 1.0 - ssr / sst if sst > 0 else float("nan")
    rho = float(res[1:] @ res[:-1]) / ssr if ssr > 0 else 0.0
    rho = min(max(rho, 0.0), 0.999)
    sigma2 = ssr / max(m - 3, 1) * (1 + rho) / (1 - rho)
    cov = (Vt.T / S ** 2) @ Vt * sigma2
    ci = 1.96 * np.sqrt(np.diag(cov)) / scale
    cond = float(S[0] / S[-1])
    warning = None
    if cond > CONDITION_WARN:
        warning = (f"K1, K2, K3 are poorly determined: the regressor's condition number is {cond:.3g} "
                   f"(> {CONDITION_WARN:g}), the excitation has too narrow a band to tell velocity, "
                   "acceleration and jerk apart; log a sweep (feedopt excite)")
    return TrackingFit(K, ci, float(r2), math.sqrt(ssr / m), cond, warning, W, m)


def predict_tracking(K, t_s: np.ndarray, r: np.ndarray, window: int | None = None,
                     polyorder: int = SAVGOL_ORDER) -> np.ndarray:
    r"""Tracking error :math:`K_1 \dot r + K_2 \ddot r + K_3 \dddot r` of a reference ``r``."""
    dt = sample_period(t_s)
    return derivatives(np.asarray(r, dtype=float), dt, savgol_window(dt, window, polyorder), polyorder) \
        @ np.asarray(K, dtype=float)


# -- the closed loop G(s) -----------------------------------------------------------------
def closed_loop_response(num, den, r: np.ndarray, dt: float) -> np.ndarray:
    """Actual position for a reference held at ``dt`` (ZOH of G(s), from rest at r[0])."""
    r = np.asarray(r, dtype=float)
    numd, dend, _ = signal.cont2discrete((np.asarray(num, float), np.asarray(den, float)), dt, method="zoh")
    return signal.lfilter(np.ravel(numd), dend, r - r[0]) + r[0]


@dataclass(frozen=True)
class TransferFit:
    r"""A fitted closed loop G(s) of one axis.

    Attributes
    ----------
    num, den : arrays
        Continuous-time :math:`G(s)`, highest power first, ``den`` monic.
    num_d, den_d : arrays
        The discrete model in :math:`z^{-1}` at ``sample_period_s`` it comes from.
    rms_residual : float
        RMS of the logged minus the simulated actual position [mm or rad].
    r2 : float
        Coefficient of determination of the simulated tracking error against the logged one.
    condition : float
        Condition number of the column-scaled regressor of the last iteration.
    iterations : int
        Steiglitz-McBride iterations run.
    converged : bool
        False when the iterations stopped without settling (poor excitation or noise).
    """

    num: np.ndarray
    den: np.ndarray
    num_d: np.ndarray
    den_d: np.ndarray
    sample_period_s: float
    rms_residual: float
    r2: float
    condition: float
    iterations: int
    converged: bool = True

    @property
    def poles(self) -> np.ndarray:
        return servo.poles(self.den)

    @property
    def bandwidth_rad_s(self) -> float:
        return servo.bandwidth(self.num, self.den)


def _arx_unit_gain(u: np.ndarray, v: np.ndarray, order: int) -> tuple[np.ndarray, np.ndarray, float]:
    """Least squares for v_k + a_1 v_{k-1} + ... = b_1 u_{k-1} + ... + b_n u_{k-n} with B(1) = A(1)."""
    n = order
    k = np.arange(n, u.size)
    V = np.stack([v[k - i] for i in range(1, n + 1)], axis=1)
    Uc = np.stack([u[k - j] for j in range(1, n + 1)], axis=1)
    last = Uc[:, -1:]
    X = np.hstack([last - V, Uc[:, :-1] - last])
    rhs = v[k] - last[:, 0]
    sc = np.linalg.norm(X, axis=0)
    sc[sc == 0] = 1.0
    th, _, _, sv = np.linalg.lstsq(X / sc, rhs, rcond=None)
    th /= sc
    a = th[:n]
    b = np.r_[th[n:], 1.0 + a.sum() - th[n:].sum()]
    cond = float(sv[0] / sv[-1]) if sv.size == X.shape[1] and sv[-1] > 0 else float("inf")
    return np.r_[0.0, b], np.r_[1.0, a], cond


def discrete_to_continuous(num_d, den_d, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """The G(s) whose zero-order-hold discretisation at ``dt`` is ``num_d/den_d`` (in z^-1).

    Inverts :func:`scipy.signal.cont2discrete` (``method="zoh"``) through the matrix logarithm
    of the augmented state matrix [[Ad, Bd], [0, 1]]; fails (FeedoptError) when a discrete pole
    lies on the negative real axis or at 0, where no real continuous-time model exists.
    """
    num_d = np.trim_zeros(np.asarray(num_d, float), "f")
    A, B, C, D = signal.tf2ss(num_d, np.asarray(den_d, float))
    n = A.shape[0]
    eig = np.linalg.eigvals(A)
    if np.any(np.abs(eig) < 1e-12) or np.any((np.abs(eig.imag) < 1e-9) & (eig.real < 0)):
        raise FeedoptError("the discrete model has a pole at z <= 0, which no continuous-time "
                           "loop sampled with a zero-order hold has")
    M = np.zeros((n + 1, n + 1))
    M[:n, :n], M[:n, n:] = A, B
    M[n, n] = 1.0
    L = linalg.logm(M) / dt
    if np.abs(L.imag).max() > 1e-6 * max(np.abs(L.real).max(), 1.0):
        raise FeedoptError("no real continuous-time model for the discrete fit (complex matrix logarithm)")
    L = L.real
    num, den = signal.ss2tf(L[:n, :n], L[:n, n:], C, D)
    num = np.ravel(num)
    big = np.abs(num).max()
    while num.size > 1 and abs(num[0]) <= 1e-9 * big:
        num = num[1:]
    return num / den[0], den / den[0]


def fit_transfer_function(t_s: np.ndarray, r: np.ndarray, y: np.ndarray, order: int = 3,
                          max_iter: int = 100, tol: float = 1e-9) -> TransferFit:
    r"""Fit a closed-loop G(s) of ``order`` poles with G(0) = 1 to a logged run.

    The zero-order-hold sampled loop is a discrete model with unit static gain,

    .. math::

        A(q^{-1})\, y_k = B(q^{-1})\, r_{k-1}, \qquad A(1) = B(1),

    of degree ``order`` in :math:`q^{-1}`. It is found by Steiglitz-McBride iterations: least
    squares on r and y prefiltered by :math:`1/A` of the previous iterate, starting from the
    plain ARX fit; for white measurement noise they converge to the output-error fit, where
    the ARX fit alone is badly biased. The stable iterate with the smallest simulated output
    error is kept and converted to the continuous-time G(s) whose ZOH discretisation it is
    (:func:`discrete_to_continuous`), so the simulator uses it unchanged. The log should
    start at rest.

    Parameters
    ----------
    t_s : (n,) array
        Uniform sample times [s]; the reference is taken as held between samples.
    r, y : (n,) arrays
        Reference and actual position.
    order : int
        Number of poles (and of discrete numerator coefficients).
    max_iter : int
        Most Steiglitz-McBride iterations.
    tol : float
        Stop when the denominator changes by less than this (largest coefficient change).

    Returns
    -------
    TransferFit

    Raises
    ------
    FeedoptError
        When no iterate is stable with a continuous-time equivalent (too poor an excitation).
    """
    dt = sample_period(t_s)
    r = np.asarray(r, dtype=float)
    y = np.asarray(y, dtype=float)
    if r.size < 10 * order:
        raise FeedoptError(f"{r.size} samples are too few for a model of order {order}")
    u = r - r[0]
    v = y - r[0]
    e = r - y
    sst = float(np.sum((e - e.mean()) ** 2))
    a_f = np.array([1.0])
    best = None
    it = 0
    converged = False
    for it in range(1, max_iter + 1):
        uf = signal.lfilter([1.0], a_f, u)
        vf = signal.lfilter([1.0], a_f, v)
        if not (np.all(np.isfinite(uf)) and np.all(np.isfinite(vf))):
            break
        nd, dd, cond = _arx_unit_gain(uf, vf, order)
        if not np.all(np.abs(np.roots(dd)) < 1.0):
            break  # an unstable iterate cannot prefilter the next one
        try:
            num, den = discrete_to_continuous(nd, dd, dt)
            ok = servo.is_stable(den)
        except (FeedoptError, ValueError, np.linalg.LinAlgError):
            ok = False
        if ok:
            vh = signal.lfilter(nd, dd, u)
            err = float(np.sqrt(np.mean((v - vh) ** 2)))
            if best is None or err < best[0]:
                best = (err, num, den, nd, dd, cond, it, vh)
        change = float(np.abs(dd - np.pad(a_f, (0, dd.size - a_f.size))).max())
        a_f = dd
        if change < tol:
            converged = True
            break
    if best is None:
        raise FeedoptError(f"no stable closed-loop model of order {order} fits the log (is the "
                           "excitation too poor, or the order wrong?)")
    err, num, den, nd, dd, cond, _, vh = best
    res_e = (u - vh) - (u - v)
    r2 = 1.0 - float(res_e @ res_e) / sst if sst > 0 else float("nan")
    return TransferFit(num, den, nd, dd, dt, err, r2, cond, it, converged)


def frequency_match(num, den, ref_num, ref_den, w_max: float | None = None, w_min: float | None = None,
                    points: int = 400) -> float:
    r"""Largest relative error :math:`|G(j\omega) / G_{ref}(j\omega) - 1|` for w_min <= w <= w_max.

    ``w_max`` defaults to the -3 dB bandwidth of the reference, ``w_min`` to w_max / 1000 [rad/s].
    """
    if w_max is None:
        w_max = servo.bandwidth(ref_num, ref_den)
    if w_min is None:
        w_min = w_max / 1000.0
    w = np.logspace(np.log10(w_min), np.log10(w_max), points)
    g = servo.frequency_response(num, den, w)
    g_ref = servo.frequency_response(ref_num, ref_den, w)
    return float(np.max(np.abs(g / g_ref - 1.0)))


# -- excitation ---------------------------------------------------------------------------------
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


# -- a whole identification ----------------------------------------------------------------------
@dataclass(frozen=True)
class AxisIdentification:
    """Everything identified for one axis, with the machine file's own figures to compare."""

    axis: str
    tracking: TrackingFit
    transfer: TransferFit | None
    model_K: tuple                  # Maclaurin K1..K3 of the machine file's G(s) (else its tracking)
    model_match: float | None       # max |G_fit / G_model - 1| up to the model's bandwidth
    warnings: tuple[str, ...]


def identify_axes(log: ServoLog, machine, window: int | None = None, tf_order: int = 3,
                  fit_tf: bool = True) -> list[AxisIdentification]:
    """Fit K1..K3 and (if ``fit_tf``) G(s) for every axis of ``log``."""
    out = []
    slow = log.sample_period_s > 0.005
    for a in log.axis_names:
        r, y = log.axis(a)
        ax = machine.axis(a)
        warnings = []
        if slow:
            warnings.append(f"axis {a}: the log is sampled at {1 / log.sample_period_s:.4g} Hz; servo "
                            "dynamics need 1 kHz or so (is the time column in seconds?)")
        tr = fit_tracking(log.t_s, r, y, window)
        if tr.warning:
            warnings.append(f"axis {a}: {tr.warning}")
        if tr.r2 < 0.9:
            warnings.append(f"axis {a}: the K1..K3 series explains only {tr.r2:.1%} of the tracking "
                            "error (R^2); the closed-loop model (closed_loop) predicts better")
        tf = None
        if fit_tf:
            try:
                tf = fit_transfer_function(log.t_s, r, y, tf_order)
            except FeedoptError as exc:
                warnings.append(f"axis {a}: no transfer function: {exc}")
            else:
                if not tf.converged:
                    warnings.append(f"axis {a}: the G(s) fit did not settle in {tf.iterations} iterations; "
                                    "it may be poor (too narrow an excitation, or much noise): log a sweep "
                                    "(feedopt excite)")
        model_K, match = tuple(ax.K), None
        if ax.num is not None:
            model_K = servo.tracking_coefficients(ax.num, ax.den)
            if tf is not None:
                match = frequency_match(tf.num, tf.den, ax.num, ax.den)
        out.append(AxisIdentification(a, tr, tf, model_K, match, tuple(warnings)))
    return out


def identified_machine_yaml(machine_text: str, results, model: str = "both", log_source: str = "",
                            machine_source: str = "") -> str:
    """The machine file with ``tracking`` (series/both) and ``closed_loop`` (tf/both) per axis.

    Other keys are kept (comments are not: the file is re-dumped, with a header saying where
    the values came from; no time stamp, so the same inputs give the same file). ``model="tf"`` drops a stale ``tracking`` so that K1..K3 then come
    from the identified G(s).
    """
    import yaml

    from . import __version__

    doc = yaml.safe_load(machine_text)
    for res in results:
        node = doc["axes"][res.axis]
        if model in ("series", "both"):
            node["tracking"] = {k: float(v) for k, v in zip(("K1", "K2", "K3"), res.tracking.K)}
        if model in ("tf", "both") and res.transfer is not None:
            node["closed_loop"] = {"num": [float(v) for v in res.transfer.num],
                                   "den": [float(v) for v in res.transfer.den]}
            if model == "tf":
                node.pop("tracking", None)
    head = [f"# Identified by feedopt {__version__} from {log_source or 'a servo log'}",
            f"# starting from {machine_source or 'a machine file'} (its comments are not kept).",
            "# tracking: least-squares K1..K3 [s, s^2, s^3] (used by the optimizer's contour-error model);",
            "# closed_loop: fitted G(s) num/den, highest power first (used by the servo simulation)."]
    body = yaml.safe_dump(doc, sort_keys=False, default_flow_style=None, width=100)
    return "\n".join(head) + "\n" + body


def report(log: ServoLog, results, machine, output: str | None = None) -> dict:
    """A JSON-ready summary of an identification."""
    from . import __version__

    axes = {}
    for res in results:
        tr, tf = res.tracking, res.transfer
        d = {"K": [float(v) for v in tr.K], "ci95": [float(v) for v in tr.ci95], "r2": tr.r2,
             "rms_residual": tr.rms_residual, "condition": tr.condition, "window": tr.window,
             "unit": machine.axis(res.axis).unit, "columns": list(log.columns[res.axis]),
             "model_K": None if res.model_K is None else [float(v) for v in res.model_K],
             "warnings": list(res.warnings)}
        if tf is not None:
            d["transfer_function"] = {
                "num": [float(v) for v in tf.num], "den": [float(v) for v in tf.den],
                "poles": [[float(p.real), float(p.imag)] for p in tf.poles],
                "bandwidth_rad_s": tf.bandwidth_rad_s, "rms_residual": tf.rms_residual, "r2": tf.r2,
                "iterations": tf.iterations, "converged": tf.converged, "model_match": res.model_match}
        else:
            d["transfer_function"] = None
        axes[res.axis] = d
    return {"log": log.source, "feedopt_version": __version__, "samples": int(log.t_s.size),
            "sample_period_s": log.sample_period_s, "axes": axes, "output": output,
            "warnings": [w for res in results for w in res.warnings]}


def band_fitted_machine(machine, period_s: float = 1e-3, rest_s: float = 1.0):
    r"""The machine with K1..K3 fitted over the band the loops are used in, not at s = 0.

    For every axis whose K come from its G(s) (not from the file's ``tracking``), the
    excitation sweep of :func:`excitation` is run through the ZOH discretisation of G(s) at
    ``period_s`` and :func:`fit_tracking` fits :math:`e = K_1 \dot r + K_2 \ddot r + K_3 \dddot r`
    to it: what ``feedopt excite`` + ``feedopt identify`` would give on a machine that
    behaves as its file says. The Maclaurin series of G converges only below the loops' slow
    pole (docs/model.md section 4); the fitted series predicts the error of other trajectories
    several times better (``benchmarks/identify.py``).
    """
    from dataclasses import replace

    axes = []
    for ax in machine.axes:
        if ax.num is None or ax.K_from_file:
            axes.append(ax)
            continue
        # nothing is written here: samples unrounded (12 decimals), the sweep in mid-travel
        start = {a.name: 0.5 * (a.travel[0] + a.travel[1]) for a in machine.axes if a.travel is not None}
        exc = excitation(machine, axes=[ax.name], block_period_s=period_s, axis_precision=12, start=start)
        j = machine.axis_names.index(ax.name)
        r = np.concatenate([exc.q[:, j], np.full(int(round(rest_s / period_s)), exc.q[-1, j])])
        y = closed_loop_response(ax.num, ax.den, r, period_s)
        fit = fit_tracking(np.arange(r.size) * period_s, r, y)
        axes.append(replace(ax, K=tuple(float(k) for k in fit.K)))
    return replace(machine, axes=tuple(axes))
