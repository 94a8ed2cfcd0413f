r"""Axis servo models: closed-loop transfer function, tracking-error coefficients, bandwidth.

PID position loop with velocity and acceleration feed-forward on a current-amplified motor
driving an inertia with viscous damping (docs/model.md section 4), with :math:`K = K_a K_t r_g` and
:math:`u = \mathrm{PID}(e) + K_{vff} \dot r + K_{aff} \ddot r`:

.. math::

    G(s) = \frac{K (K_{aff} s^3 + (K_d + K_{vff}) s^2 + K_p s + K_i)}
                {J s^3 + (B + K K_d) s^2 + K K_p s + K K_i},
    \qquad G_e(s) = 1 - G(s) = K_1 s + K_2 s^2 + K_3 s^3 + \dots

Polynomials are numpy coefficient arrays, highest power first (as in scipy.signal).
"""
from __future__ import annotations

import numpy as np
from scipy import optimize


def pid_closed_loop(Ka: float, Kt: float, rg: float, J: float, B: float,
                    Kp: float, Ki: float, Kd: float, Kvff: float = 0.0,
                    Kaff: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    r"""Numerator and denominator of G(s) = Y(s)/R(s) for the PID loop of docs/model.md section 4,
    with velocity and acceleration feed-forward of the reference (LinuxCNC's FF1 and FF2).

    The plant :math:`J \ddot y + B \dot y = K u` under
    :math:`u = (K_p + K_i/s + K_d s)(r - y) + K_{vff} s r + K_{aff} s^2 r` gives

    .. math::

        G(s) = \frac{K (K_{aff} s^3 + (K_d + K_{vff}) s^2 + K_p s + K_i)}
                    {J s^3 + (B + K K_d) s^2 + K K_p s + K K_i},
        \qquad
        1 - G(s) = \frac{s^2 ((J - K K_{aff}) s + (B - K K_{vff}))}{\mathrm{den}(s)}.

    Feed-forward leaves the denominator (the poles, stability) unchanged. Without
    acceleration feed-forward num has degree 2 (three coefficients, as without feed-forward);
    with it, num and den have equal degree (G is proper, not strictly proper).
    """
    K = Ka * Kt * rg
    num = [K * (Kd + Kvff), K * Kp, K * Ki]
    if Kaff != 0.0:
        num = [K * Kaff] + num
    den = np.array([J, B + K * Kd, K * Kp, K * Ki], dtype=float)
    return np.array(num, dtype=float), den


def error_polynomials(num: np.ndarray, den: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Numerator and denominator of the tracking-error transfer function Ge = 1 - G."""
    num = np.atleast_1d(np.asarray(num, dtype=float))
    den = np.atleast_1d(np.asarray(den, dtype=float))
    width = max(num.size, den.size)
    en = np.pad(den, (width - den.size, 0)) - np.pad(num, (width - num.size, 0))
    return en, den


def maclaurin(num: np.ndarray, den: np.ndarray, order: int = 3) -> np.ndarray:
    r"""Coefficients :math:`c_0 .. c_{order}` of the power series of num(s)/den(s) about s = 0.

    Solves :math:`den(s) \sum c_k s^k = num(s)` term by term (needs den(0) != 0).
    """
    a = np.asarray(den, dtype=float)[::-1]  # ascending powers
    b = np.asarray(num, dtype=float)[::-1]
    if a[0] == 0:
        raise ValueError("den(0) = 0: the loop has a pure integrator and no series about s = 0")
    c = np.zeros(order + 1)
    for k in range(order + 1):
        acc = b[k] if k < b.size else 0.0
        for m in range(1, min(k, a.size - 1) + 1):
            acc -= a[m] * c[k - m]
        c[k] = acc / a[0]
    return c


def tracking_coefficients(num: np.ndarray, den: np.ndarray) -> tuple[float, float, float]:
    r"""K1, K2, K3 of :math:`e \approx K_1 \dot r + K_2 \ddot r + K_3 \dddot r` (Maclaurin series of Ge)."""
    c = maclaurin(*error_polynomials(num, den), order=3)
    return float(c[1]), float(c[2]), float(c[3])


def poles(den: np.ndarray) -> np.ndarray:
    """Closed-loop poles (roots of the denominator), sorted by real part."""
    r = np.roots(np.asarray(den, dtype=float))
    return r[np.argsort(r.real)]


def partial_fractions(numer, den) -> tuple[np.ndarray, np.ndarray, float]:
    r"""Poles :math:`p_i` of den and residues :math:`r_i` of a strictly proper numer/den,
    :math:`\mathrm{numer}/\mathrm{den} = \sum_i r_i / (s - p_i)` (simple poles), and the
    smallest distance between two poles relative to the largest pole (inf for one pole): where
    that is small the residues grow huge and of opposite signs, and callers refuse or fall back.
    """
    den = np.asarray(den, dtype=float)
    p = np.roots(den).astype(complex)
    gap = np.inf
    if p.size > 1:
        dist = np.abs(p[:, None] - p[None, :])[~np.eye(p.size, dtype=bool)]
        gap = float(dist.min() / max(float(np.abs(p).max()), 1e-300))
    numer = np.atleast_1d(np.asarray(numer, dtype=float))
    r = np.polyval(numer, p) / np.polyval(np.polyder(den), p) if numer.size else np.zeros_like(p)
    return p, r, gap


def is_stable(den: np.ndarray) -> bool:
    """True when every pole has a negative real part."""
    return bool(np.all(poles(den).real < 0))


def frequency_response(num: np.ndarray, den: np.ndarray, w_rad_s: np.ndarray) -> np.ndarray:
    """Complex G(j w) on the angular frequencies ``w_rad_s``."""
    from scipy import signal  # scipy.signal costs a second to import; most runs never need it
    _, h = signal.freqs(num, den, worN=np.asarray(w_rad_s, dtype=float))
    return h


def bandwidth(num: np.ndarray, den: np.ndarray) -> float:
    """-3 dB bandwidth [rad/s]: the lowest frequency where |G(j w)| falls to |G(0)|/sqrt(2).

    Found on a log grid and refined with Brent's method; inf if it never falls that low.
    """
    g0 = abs(np.polyval(num, 0.0) / np.polyval(den, 0.0))
    target = g0 / np.sqrt(2.0)
    w = np.logspace(-3, 7, 4001)
    mag = np.abs(frequency_response(num, den, w))
    below = np.flatnonzero(mag < target)
    if below.size == 0:
        return float("inf")
    k = int(below[0])
    if k == 0:
        return float(w[0])
    f = lambda x: abs(np.polyval(num, 1j * x) / np.polyval(den, 1j * x)) - target  # noqa: E731
    return float(optimize.brentq(f, w[k - 1], w[k], xtol=1e-10, rtol=1e-13))


def _abs2_in_w2(p: np.ndarray) -> np.polynomial.Polynomial:
    """|p(j w)|^2 as a polynomial in x = w^2 (p highest power first)."""
    a = np.asarray(p, dtype=float)[::-1]
    P = np.polynomial.Polynomial
    re = P(a[0::2] * (-1.0) ** np.arange(a[0::2].size))
    im = P(a[1::2] * (-1.0) ** np.arange(a[1::2].size)) if a.size > 1 else P([0.0])
    return re * re + P([0.0, 1.0]) * im * im


class MagnitudeDefect:
    r"""The steady circle's radial gain defect of one loop, for Dong's two-axis model.

    .. math::

        \phi(\omega) = \frac{1 - |G(j\omega)|}{\omega^2}
                     = \frac{(|D|^2 - |N|^2) / \omega^2}{|D|^2 + |D||N|}

    with :math:`|D(j\omega)|^2, |N(j\omega)|^2` polynomials in :math:`\omega^2`. For a unit DC
    gain the constant term of :math:`|D|^2 - |N|^2` is zero and is dropped exactly, so
    :math:`\phi` has no cancellation at low frequency, where it tends to :math:`-K_2` (for
    :math:`K_1 = 0`): a loop with :math:`|G| > 1` draws the circle larger than commanded.
    """

    def __init__(self, num, den):
        A, B = _abs2_in_w2(den), _abs2_in_w2(num)
        dc = abs(np.polyval(num, 0.0) / np.polyval(den, 0.0))
        if not abs(dc - 1.0) <= 1e-9:
            raise ValueError(f"the loop's DC gain is {dc:.6g}, not 1: a steady circle has no finite error")
        W = (A - B).coef
        self._A, self._B = A, B
        self._W = np.polynomial.Polynomial(W[1:] if W.size > 1 else [0.0])
        self._dA, self._dB, self._dW = A.deriv(), B.deriv(), self._W.deriv()

    def __call__(self, w_rad_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """phi(w) [s^2] and dphi/dw [s^3]."""
        w = np.asarray(w_rad_s, dtype=float)
        x = w * w
        A, B, W = self._A(x), self._B(x), self._W(x)
        AB = np.sqrt(np.maximum(A * B, 0.0))
        S = A + AB
        dS = self._dA(x) + (self._dA(x) * B + A * self._dB(x)) / (2 * np.maximum(AB, 1e-300))
        phi = W / S
        dphi_dx = (self._dW(x) * S - W * dS) / (S * S)
        return phi, 2 * w * dphi_dx
