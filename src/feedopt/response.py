r"""The servo's own response as a contour-error model: each loop's tracking error is a causal
filter of its commanded motion, run along the optimizer's time law on its grid in s.

For a closed loop G(s) with unit DC gain the error transfer function factors as

.. math::

    E(s) = (1 - G(s)) Q(s) = H(s)\,[s^m Q(s)], \qquad
    H(s) = \frac{(\mathrm{den}(s) - \mathrm{num}(s)) / s^m}{\mathrm{den}(s)}
         = \sum_i \frac{r_i}{s - p_i},

with m = 2 for type-2 loops (plant + PID: the error is a filtered acceleration) and m = 1
otherwise (a filtered velocity). Each mode obeys :math:`\dot x_i = p_i x_i + u(t)`,
:math:`e = \sum_i \mathrm{Re}\, r_i x_i`. Between two grid points the input u is the cubic
Hermite interpolant in time of u and :math:`\dot u` (axis acceleration and jerk from the chain
rule), and the interval is integrated exactly:

.. math::

    x_{l+1} = e^{z} x_l + Δ\,[W_{00}(z) u_l + W_{01}(z) u_{l+1}]
              + Δ^2 [W_{10}(z) \dot u_l + W_{11}(z) \dot u_{l+1}], \qquad z = p Δ,

where Δ is the interval's duration, from the feed (Hermite quadrature of dt/ds = 1/f) and
the W are combinations of :math:`I_k(z) = \int_0^1 e^{z(1-θ)} θ^k dθ`. Forward-mode
sensitivities of every state with respect to the feed spline's control points follow the same
recursion, so the optimizer's linearisation is exact for this discretisation.
"""
from __future__ import annotations

from dataclasses import dataclass
from math import factorial

import numpy as np

from .errors import FeedoptError
from .servo import error_polynomials, partial_fractions

#: |Re p| * duration per chunk of the linear scan (keeps exp() within float range)
_CHUNK_DECAY = 500.0
#: below this |z| the phi functions come from the backward recurrence (no cancellation)
_PHI_TAYLOR = 1.0
_H_FLOOR = 1e-12
#: times after a segment's stop at which the model looks at the loops' overshoot
TAIL_POINTS = 192


@dataclass(frozen=True)
class AxisModes:
    """Modal form of one axis's error filter: poles, residues, input order, static term."""

    poles: np.ndarray
    residues: np.ndarray
    order: int
    static: float


def axis_modes(num, den) -> AxisModes:
    """Partial fractions of H(s) for the closed loop num/den (highest power first)."""
    en, den = error_polynomials(num, den)
    den = np.asarray(den, dtype=float)
    width = den.size
    en = np.pad(en, (width - en.size, 0))
    scale = float(np.max(np.abs(en))) or 1.0
    static = en[-1] / den[-1]
    en = en - static * den
    en[-1] = 0.0
    order = 1
    p = en[:-1]
    if abs(p[-1]) <= 1e-12 * scale:
        order, p = 2, p[:-1]
    poles, residues, gap = partial_fractions(p, den)
    if gap <= 1e-7:
        raise FeedoptError("the closed loop has a repeated pole: the response model needs distinct "
                           "poles (use --tracking-model series)")
    return AxisModes(poles, residues.astype(complex), order, float(static))


def _real_if_close(z: np.ndarray) -> np.ndarray:
    """Real dtype when every imaginary part is round-off (real poles: the scan then runs in
    real arithmetic, several times cheaper than complex)."""
    if z.size and np.all(np.abs(z.imag) <= 1e-9 * np.maximum(np.abs(z), 1e-300)):
        return z.real.copy()
    return z


@dataclass(frozen=True)
class ModalSystem:
    """All axes' modes stacked: mode i belongs to ``axis[i]``; axes without a G(s)
    (``series`` True) keep the K1..K3 series."""

    p: np.ndarray
    r: np.ndarray
    axis: np.ndarray
    order: np.ndarray
    static: np.ndarray
    series: np.ndarray
    K: np.ndarray
    n_axes: int

    @property
    def slowest_rate(self) -> float:
        """|Re p| of the slowest mode [1/s] (the loops' memory is about 5 / this)."""
        return float(np.min(np.abs(self.p.real))) if self.p.size else np.inf

    @property
    def R(self) -> np.ndarray:
        """(M, k) residues placed in their axis's column: e = Re(x @ R)."""
        out = np.zeros((self.p.size, self.n_axes), dtype=self.r.dtype)
        out[np.arange(self.p.size), self.axis] = self.r
        return out


def modal_system(machine) -> ModalSystem:
    """The response model of every axis of ``machine`` (G(s) where the file gives one)."""
    p, r, ax, order = [], [], [], []
    static = np.zeros(len(machine.axes))
    series = np.zeros(len(machine.axes), dtype=bool)
    for k, a in enumerate(machine.axes):
        if a.num is None:
            series[k] = True
            continue
        m = axis_modes(a.num, a.den)
        p.append(m.poles)
        r.append(m.residues)
        ax.append(np.full(m.poles.size, k))
        order.append(np.full(m.poles.size, m.order))
        static[k] = m.static
    cat = (lambda xs, dt: np.concatenate(xs) if xs else np.zeros(0, dtype=dt))  # noqa: E731
    poles, res = cat(p, complex), cat(r, complex)
    if np.isrealobj(_real_if_close(poles)):
        # real poles of a real loop have real residues
        poles, res = poles.real.copy(), res.real.copy()
    return ModalSystem(poles, res, cat(ax, int), cat(order, int), static, series,
                       machine.K_matrix, len(machine.axes))


# -- exact integration of a cubic-Hermite input over one interval ------------------------------

def _phi(z: np.ndarray, kmax: int = 5) -> np.ndarray:
    r""":math:`φ_0..φ_{kmax}` at z: :math:`φ_k(z) = \sum_n z^n / (n + k)!`, (kmax + 1, ...).

    Forward recurrence :math:`φ_k = (φ_{k-1} - 1/(k-1)!) / z` where |z| >= 1 (errors shrink by
    k/|z|); where |z| < 1 it cancels, and the backward recurrence
    :math:`φ_{k-1} = z φ_k + 1/(k-1)!` runs instead from a high order, where
    :math:`φ_K ≈ e^{z/(K+1)} / K!` is good to O(z^2/K^3) and that error shrinks by |z|/k a step.
    """
    z = np.asarray(z)
    out = np.empty((kmax + 1,) + z.shape, dtype=z.dtype)
    out[0] = np.exp(z)
    flat, zf = out.reshape(kmax + 1, -1), z.reshape(-1)
    small = np.abs(zf) < _PHI_TAYLOR
    # (each recurrence on its own entries: on a fine grid most are small, the slow poles')
    big = np.flatnonzero(~small)
    if big.size:
        zl, ph = zf[big], flat[0, big]
        for k in range(1, kmax + 1):
            ph = (ph - 1.0 / factorial(k - 1)) / zl
            flat[k, big] = ph
    every = big.size == 0
    idx = slice(None) if every else np.flatnonzero(small)
    zs = zf if every else zf[idx]
    if zs.size:
        top = kmax + 12
        ph = np.exp(zs / (top + 1)) / factorial(top)
        # (written as a slice where every entry is small, as on a fine grid)
        for k in range(top, 0, -1):
            ph = zs * ph + 1.0 / factorial(k - 1)   # now phi_{k-1}
            if 1 <= k - 1 <= kmax:
                flat[k - 1, idx] = ph
    return out


#: the Hermite weights W00, W01, W10, W11 and their z-derivatives as combinations of
#: phi_1..phi_5: :math:`I_k = k!\,φ_{k+1}`, W00 = I0 - 3 I2 + 2 I3, W01 = 3 I2 - 2 I3,
#: W10 = I1 - 2 I2 + I3, W11 = I3 - I2, and :math:`dI_k/dz = I_k - I_{k+1}`
_W_OF_I = np.array([[1, 0, -3, 2, 0], [0, 0, 3, -2, 0], [0, 1, -2, 1, 0], [0, 0, -1, 1, 0],
                    [1, -1, -3, 5, -2], [0, 0, 3, -5, 2], [0, 1, -3, 3, -1], [0, 0, -1, 2, -1]], dtype=float)
_W_OF_PHI = _W_OF_I * np.array([factorial(k) for k in range(5)], dtype=float)


def _weights(z: np.ndarray):
    """Hermite weights W00, W01, W10, W11 at z and their z-derivatives (one product with
    :data:`_W_OF_PHI`, not eight sums of arrays)."""
    ph = _phi(z, 5)
    w = np.tensordot(_W_OF_PHI.astype(ph.dtype), ph[1:], axes=1)
    return ph[0], w[:4], w[4:]


def linear_scan(pdt: np.ndarray, b: np.ndarray, x0: np.ndarray | None = None) -> np.ndarray:
    r"""States of :math:`x_{l+1} = e^{pΔ_l} x_l + b_l`, l = 0..n-1, as (n + 1, ...).

    ``pdt`` (n, M) holds :math:`p Δ_l` (or has b's shape, for a step per column); ``b``
    (n, ..., M) broadcasts against it over the middle axes. Vectorised: within chunks of bounded decay,
    :math:`x_i = E_i (x_c + \sum_{l<i} b_l / E_{l+1})` with :math:`E_i = e^{\sum_{l<i} pΔ_l}`.
    """
    n = pdt.shape[0]
    mid = b.ndim - 2
    P = pdt if pdt.ndim == b.ndim else pdt.reshape((n,) + (1,) * mid + (pdt.shape[1],))
    out = np.empty((n + 1,) + b.shape[1:], dtype=np.result_type(pdt, b))
    out[0] = 0.0 if x0 is None else x0
    if n == 0:
        return out
    decay = np.max(np.abs(P.real).reshape(n, -1), axis=1)
    cum = np.concatenate([[0.0], np.cumsum(decay)])
    a = 0
    while a < n:
        e = int(np.searchsorted(cum, cum[a] + _CHUNK_DECAY, side="right")) - 1
        e = min(max(e, a + 1), n)
        if e == a + 1:
            # one interval decaying past the budget on its own (the feed all but stops): the
            # plain step, whose e^z merely underflows
            out[a + 1] = np.exp(P[a]) * out[a] + b[a]
            a = e
            continue
        c = np.cumsum(P[a:e], axis=0)               # sum_{l<=i} p dt within the chunk
        E = np.exp(c)                                # E_{i+1} relative to the chunk start
        acc = np.cumsum(b[a:e] * np.exp(-c), axis=0)
        out[a + 1: e + 1] = E * (out[a] + acc)
        a = e
    return out


# -- the model along a grid ------------------------------------------------------------------

@dataclass
class Local:
    """Per-point quantities with their partials in (h, h', h''), shape (n, ...) each."""

    val: np.ndarray
    dh: np.ndarray
    dh1: np.ndarray
    dh2: np.ndarray


_GL_X, _GL_W = np.polynomial.legendre.leggauss(5)
_GL_X, _GL_W = 0.5 * (_GL_X + 1.0), 0.5 * _GL_W


def _interval_times(s: np.ndarray, h: np.ndarray, h1: np.ndarray, at_start: bool, at_end: bool):
    r"""Durations of the grid intervals, :math:`Δ = \int ds / f = \int h^{-2/3} ds`, and their
    partials in h and h' at both ends.

    h between two grid points is the cubic Hermite interpolant of (h, h') at its ends, and the
    integral is taken by 5-point Gauss-Legendre; an interval touching a path end, where h = 0
    and the integrand is singular, substitutes s = a + d u^3 (at the start; mirrored at the
    end), which makes it smooth. Returns dt (n-1,) and a dict ``(side, var) -> (n-1,)``.
    """
    d = np.diff(s)
    m = d.size
    x = np.broadcast_to(_GL_X, (m, _GL_X.size))
    th = x.copy()
    jac = d[:, None] * np.ones_like(x)
    if at_start and m:
        th[0] = x[0] ** 3
        jac[0] = 3 * d[0] * x[0] ** 2
    if at_end and m:
        th[-1] = 1 - (1 - x[-1]) ** 3
        jac[-1] = 3 * d[-1] * (1 - x[-1]) ** 2
    t2, t3 = th * th, th * th * th
    H00, H10, H01, H11 = 1 - 3 * t2 + 2 * t3, th - 2 * t2 + t3, 3 * t2 - 2 * t3, t3 - t2
    D = d[:, None]
    hq = (H00 * h[:-1, None] + D * H10 * h1[:-1, None] + H01 * h[1:, None] + D * H11 * h1[1:, None])
    hq = np.maximum(hq, _H_FLOOR)
    w = _GL_W[None, :] * jac
    dt = (w * hq ** (-2 / 3)).sum(axis=1)
    g = w * (-2 / 3) * hq ** (-5 / 3)
    parts = {
        ("a", "h"): (g * H00).sum(axis=1), ("a", "h1"): (g * D * H10).sum(axis=1),
        ("b", "h"): (g * H01).sum(axis=1), ("b", "h1"): (g * D * H11).sum(axis=1),
    }
    return dt, parts


class Response:
    """Axis tracking errors along a grid from the servo model, values and sensitivities."""

    def __init__(self, sys: ModalSystem):
        self.sys = sys

    def _inputs(self, kin):
        """Mode inputs u and du/dt as Local (n, M): acceleration and jerk (type 2), or
        velocity and acceleration (type 1), of each mode's axis."""
        ax, two = self.sys.axis, self.sys.order == 2
        u = [np.where(two, kin.a[m][:, ax], kin.v[m][:, ax]) for m in range(4)]
        du = [np.where(two, kin.j[m][:, ax], kin.a[m][:, ax]) for m in range(4)]
        return Local(*u), Local(*du)

    def states(self, s, h, h1, kin, x0=None, at_start=True, at_end=True, want=False):
        """Modal states at every grid point (n, M), and the intervals' durations (first item
        of the second result) with, if ``want``, all that :meth:`sensitivities` needs."""
        p = self.sys.p
        dt, dparts = _interval_times(s, h, h1, at_start, at_end)
        u, du = self._inputs(kin)
        z = dt[:, None] * p[None, :]
        ez, W, dW = _weights(z)
        D = dt[:, None]
        a, b = slice(None, -1), slice(1, None)
        beta = D * (W[0] * u.val[a] + W[1] * u.val[b]) + D * D * (W[2] * du.val[a] + W[3] * du.val[b])
        x = linear_scan(z, beta, x0)
        if not want:
            return x, (dt,)
        # d beta / d dt (through z = p dt and the explicit dt factors) plus d(e^z) x / d dt
        dbeta_ddt = ((W[0] * u.val[a] + W[1] * u.val[b]) + D * p * (dW[0] * u.val[a] + dW[1] * u.val[b])
                     + 2 * D * (W[2] * du.val[a] + W[3] * du.val[b])
                     + D * D * p * (dW[2] * du.val[a] + dW[3] * du.val[b]) + p * ez * x[:-1])
        return x, (dt, dparts, u, du, W, D, dbeta_ddt, z)

    def errors(self, x: np.ndarray, kin, q: np.ndarray, q_start: np.ndarray) -> np.ndarray:
        """Axis tracking errors (n, k) from the modal states, series axes and static terms."""
        e = (x @ self.sys.R).real
        e = e + self.sys.static * (q - q_start)
        if self.sys.series.any():
            K = self.sys.K
            ser = K[:, 0] * kin.v[0] + K[:, 1] * kin.a[0] + K[:, 2] * kin.j[0]
            e = np.where(self.sys.series, ser, e)
        return e

    def sensitivities(self, aux, x, kin, band, start, lo: int, nw: int) -> np.ndarray:
        """d e_axis / d coef for the window's control points lo..lo+nw-1: (n, nw, k).

        ``band`` are the three (n, 6) design bands of h, h', h'' and ``start`` the first
        control point of each grid row; columns outside the window are fixed (dropped).
        """
        dt, dparts, u, du, W, D, dbeta_ddt, z = aux
        n, M = x.shape
        B0, B1, B2 = band
        a, b = slice(None, -1), slice(1, None)
        # per interval l and endpoint side: d beta / d (h, h', h'') of that endpoint, (n-1, M)
        coefs = []
        for side, sl, Wu, Wd in (("a", a, W[0], W[2]), ("b", b, W[1], W[3])):
            per = []
            for var, U, Ud in (("h", u.dh, du.dh), ("h1", u.dh1, du.dh1), ("h2", u.dh2, du.dh2)):
                c = D * Wu * U[sl] + D * D * Wd * Ud[sl]
                key = (side, var)
                if key in dparts:
                    c = c + dbeta_ddt * dparts[key][:, None]
                per.append(c)
            coefs.append((sl, per))
        # A control point forces the states only over the intervals next to the grid rows
        # whose band holds it; past them its sensitivity just decays, mode by mode. So the
        # scan runs per column over that stretch alone (length Lmax), and the decay after it
        # is a product of exponentials (one small matmul per block of rows).
        width = B0.shape[1]
        cols_local = np.arange(width)
        cid = np.arange(nw) + lo
        first_row = np.searchsorted(start, cid - (width - 1), side="left")
        last_row = np.searchsorted(start, cid, side="right") - 1
        l0 = np.clip(first_row - 1, 0, n - 2)
        l1 = np.clip(last_row, 0, n - 2)
        Lmax = max(int(np.max(l1 - l0)) + 1, 1)
        dtype = self.sys.p.dtype
        Floc = np.zeros((Lmax, nw, M), dtype=dtype)
        for sl, (ch, ch1, ch2) in coefs:
            st = start[sl]
            # (n-1, 6, M): each band column's weight on this interval's forcing
            val = (ch[:, None, :] * B0[sl][:, :, None] + ch1[:, None, :] * B1[sl][:, :, None]
                   + ch2[:, None, :] * B2[sl][:, :, None])
            cols = st[:, None] + cols_local[None, :] - lo
            ok = (cols >= 0) & (cols < nw)
            j = np.arange(n - 1)[:, None] - l0[np.clip(cols, 0, nw - 1)]
            # (an interval's six band columns are distinct control points, and a control
            # point's intervals distinct steps: no target repeats, so += adds like add.at)
            Floc[j[ok], cols[ok]] += val[ok]
        jj = np.arange(Lmax)
        lidx = l0[None, :] + jj[:, None]                     # (Lmax, nw) interval of each step
        inside = lidx <= n - 2
        zloc = np.where(inside[:, :, None], z[np.minimum(lidx, n - 2)], 0.0)
        Sloc = linear_scan(zloc, Floc)                       # rows l0 .. l0 + Lmax
        R = self.sys.R
        dE = np.zeros((n, nw, self.sys.n_axes))
        rows = l0[None, :] + np.arange(1, Lmax + 1)[:, None]
        ok = rows <= n - 1
        cols = np.broadcast_to(np.arange(nw)[None, :], rows.shape)
        dE[rows[ok], cols[ok]] = (Sloc[1:][ok] @ R).real
        # the decay after each column's stretch: S_i = exp(P_i - P_e) S_e, P the cumulative z
        P = np.concatenate([np.zeros((1, M), dtype=z.dtype), np.cumsum(z, axis=0)])
        e_row = l0 + Lmax
        S_e = Sloc[-1]                                       # (nw, M) at row e_row
        decay = np.concatenate([[0.0], np.cumsum(np.max(np.abs(z.real), axis=1))])
        r0 = int(min(e_row.min(), n))
        k = self.sys.n_axes
        while r0 < n:
            r1 = int(min(max(np.searchsorted(decay, decay[r0] + 300.0, side="right") - 1, r0 + 1), n))
            A = np.exp(P[r0:r1] - P[r0])[:, :, None] * R[None, :, :]           # (b, M, k)
            # where a column's stretch ends inside the block, ex <= the block's decay (300);
            # beyond it the entries are not used, so clipping only keeps them finite
            ex = P[r0][None, :] - P[np.minimum(e_row, n - 1)]
            ex = np.minimum(ex.real, 300.0) + 1j * ex.imag if np.iscomplexobj(ex) else np.minimum(ex, 300.0)
            Bm = np.exp(ex) * S_e                                                   # (nw, M)
            blk = (A.transpose(0, 2, 1).reshape(-1, M) @ Bm.T).real.reshape(r1 - r0, k, nw)
            use = np.arange(r0, r1)[:, None] > e_row[None, :]
            dE[r0:r1] = np.where(use[:, :, None], blk.transpose(0, 2, 1), dE[r0:r1])
            r0 = r1
        # the final state's sensitivity (for the overshoot after the stop)
        jn = (n - 1) - l0
        local_end = jn <= Lmax
        S_last = np.where(local_end[:, None], Sloc[np.minimum(jn, Lmax), np.arange(nw)],
                          np.exp(P[n - 1][None, :] - P[np.minimum(e_row, n - 1)]) * S_e)
        if self.sys.series.any():
            K = self.sys.K
            ser = [K[:, 0] * kin.v[m] + K[:, 1] * kin.a[m] + K[:, 2] * kin.j[m] for m in (1, 2, 3)]
            cols = start[:, None] + cols_local[None, :] - lo
            ok = (cols >= 0) & (cols < nw)
            Ds = np.zeros((n, nw, self.sys.n_axes))
            val = (ser[0][:, None, :] * B0[:, :, None] + ser[1][:, None, :] * B1[:, :, None]
                   + ser[2][:, None, :] * B2[:, :, None])
            rows = np.broadcast_to(np.arange(n)[:, None], cols.shape)
            Ds[rows[ok], cols[ok]] += val[ok]  # (one row's six columns are distinct)
            dE = np.where(self.sys.series[None, None, :], Ds, dE)
        self.last_state_sensitivity = S_last
        return dE

    def tail(self, x_end: np.ndarray, dq_end: np.ndarray, S_end: np.ndarray | None = None):
        """Axis errors (T, k) after the segment stops, at TAIL_POINTS times out to the loops'
        memory, and their sensitivities (T, nw, k) from those of the final state (nw, M).

        The commands hold still, so every mode decays on its own, :math:`x_i e^{p_i τ}`; the
        loops overshoot the end point (type 2) and that is what a stop's contour error is made
        of. Series axes stop with their command. ``dq_end`` is q(end) - q(start) (static term).
        """
        sys_ = self.sys
        tau = np.geomspace(1e-4, 5.0 / max(sys_.slowest_rate, 1e-9), TAIL_POINTS)
        decay = np.exp(tau[:, None] * sys_.p[None, :])
        e = ((decay * x_end[None, :]) @ sys_.R).real + sys_.static * dq_end
        e[:, sys_.series] = 0.0
        if S_end is None:
            return e, None
        dE = ((decay[:, None, :] * S_end[None, :, :]) @ sys_.R).real
        dE[:, :, sys_.series] = 0.0
        return e, dE
