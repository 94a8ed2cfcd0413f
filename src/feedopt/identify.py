"""Servo identification from logged runs: tracking coefficients K1..K3 and a closed-loop G(s).

The run to log comes from :mod:`feedopt.excitation`.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy import linalg, signal

from . import servo
from .excitation import excitation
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
