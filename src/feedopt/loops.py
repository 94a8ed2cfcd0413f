r"""The axes' closed loops at the servo period: each G(s) discretised with a zero-order hold
(in modal form where its poles are distinct) and run chunk by chunk, the state carried over.
"""
from __future__ import annotations

import numpy as np

from .machine import Machine


def settling_time_s(machine: Machine) -> float:
    """Tail long enough for the slowest closed-loop pole to decay (5 time constants)."""
    from .servo import poles

    slow = [min(abs(p.real) for p in poles(a.den)) for a in machine.axes if a.den is not None]
    return 5.0 / min(slow) if slow else 0.0


def zoh_modes(num, den, dt: float):
    r"""Zero-order-hold discretisation of G(s) = num/den in modal form, or None where G has
    (nearly) repeated poles (then scipy.signal's transfer-function form is used).

    With the partial fractions :math:`G(s) = D + \sum_i r_i / (s - p_i)`, every mode obeys
    :math:`\dot x_i = p_i x_i + u`, and a command held over one period gives exactly

    .. math:: x_i[k+1] = e^{p_i Δt} x_i[k] + \frac{e^{p_i Δt} - 1}{p_i} u[k], \qquad
              y[k] = D u[k] + \sum_i \mathrm{Re}(r_i x_i[k]),

    the system ``scipy.signal.cont2discrete(..., method="zoh")`` gives, in a form that runs as
    a vectorised scan (and without importing scipy.signal, a second of every run).
    Returns (p Δt, input gains, residues, D).
    """
    num = np.atleast_1d(np.asarray(num, dtype=float))
    den = np.atleast_1d(np.asarray(den, dtype=float))
    num, den = num / den[0], den / den[0]
    D = 0.0
    if num.size == den.size:
        D = float(num[0])
        num = np.polysub(num, D * den)
    from .servo import partial_fractions

    p, r, gap = partial_fractions(np.trim_zeros(num, "f"), den)
    if gap <= 1e-3:
        return None  # (near-repeated poles: residues of opposite signs whose sum loses digits)
    z = p * dt
    small = np.abs(z) <= 1e-8
    gain = np.where(small, dt * (1 + 0.5 * z), np.expm1(z) / np.where(small, 1.0, p))
    return z, gain, r, D


#: |Re z| summed over one stretch of the constant-step scan (keeps exp() within float range)
_SCAN_DECAY = 600.0


class _ModalScan:
    """x[k+1] = e^z x[k] + b[k] for constant z (M,), run in stretches of bounded decay:
    within one, x[i] = E^i (x0 + sum_{l<i} b[l] E^-(l+1)), with the powers of E = e^z
    computed once."""

    def __init__(self, z: np.ndarray, length: int = 1 << 16):
        rate = float(np.max(np.abs(z.real))) if z.size else 0.0
        self.L = int(max(1, min(length, _SCAN_DECAY // max(rate, 1e-300))))
        k = np.arange(1, self.L + 1)[:, None]
        self.E, self.Einv = np.exp(z[None, :] * k), np.exp(-z[None, :] * k)

    def run(self, b: np.ndarray, x0: np.ndarray) -> np.ndarray:
        """States x[0..n] (n + 1, M) from x[0] = x0 for the inputs b (n, M)."""
        n = b.shape[0]
        out = np.empty((n + 1, b.shape[1]), dtype=np.result_type(b, self.E))
        out[0] = x0
        for a in range(0, n, self.L):
            m = min(self.L, n - a)
            acc = np.cumsum(b[a:a + m] * self.Einv[:m], axis=0)
            acc += out[a]
            np.multiply(self.E[:m], acc, out=out[a + 1:a + 1 + m])
        return out


class _Loops:
    """The axes' closed loops, ZOH-discretised at the servo period and run chunk by chunk
    from rest: the filter states carry over, so the chunks give what one long filter does."""

    def __init__(self, machine: Machine, q0: np.ndarray, dt: float | None = None):
        self.dt = machine.servo_period_s if dt is None else dt
        self.q0 = np.asarray(q0, dtype=float)
        self.filters = []
        for ax in machine.axes:
            if ax.num is None:
                self.filters.append(None)
                continue
            modes = zoh_modes(ax.num, ax.den, self.dt)
            if modes is None:
                from scipy import signal  # a repeated pole: the transfer-function form

                numd, dend, _ = signal.cont2discrete((np.asarray(ax.num), np.asarray(ax.den)), self.dt,
                                                     method="zoh")
                b = np.ravel(numd)
                self.filters.append(["tf", signal.lfilter, b, dend, np.zeros(max(b.size, dend.size) - 1)])
            else:
                from .response import _real_if_close

                z, gain, r, D = modes
                if np.isrealobj(_real_if_close(z)):
                    # real poles: the scan in real arithmetic, several times cheaper
                    z, gain, r = z.real.copy(), gain.real.copy(), r.real.copy()
                self.filters.append(["modal", _ModalScan(z), gain, r, D, np.zeros(z.size, dtype=z.dtype)])
        self.K = [ax.K for ax in machine.axes]

    def step(self, q: np.ndarray, pad_lo: int = 0, pad_hi: int = 0) -> np.ndarray:
        """Actual positions for the commands of rows [pad_lo, n - pad_hi) of q (n, k); the
        other rows are neighbours, for the differences of axes given only as K1..K3."""
        stop = q.shape[0] - pad_hi
        out = np.empty((stop - pad_lo, q.shape[1]))
        for j, f in enumerate(self.filters):
            u = q[:, j] - self.q0[j]
            if f is None:
                # only identified K1..K3: y = r - (K1 r' + K2 r'' + K3 r''') by central differences
                d1 = np.gradient(u, self.dt)
                d2 = np.gradient(d1, self.dt)
                d3 = np.gradient(d2, self.dt)
                K1, K2, K3 = self.K[j]
                out[:, j] = (u - (K1 * d1 + K2 * d2 + K3 * d3))[pad_lo:stop] + self.q0[j]
            elif f[0] == "tf":
                y, f[4] = f[1](f[2], f[3], u[pad_lo:stop], zi=f[4])
                out[:, j] = y + self.q0[j]
            else:
                _, scan, gain, r, D, x0 = f
                uu = u[pad_lo:stop]
                # x[k], k = 0..n (x[0] the state carried over): y[k] takes x[k]
                x = scan.run(uu[:, None] * gain, x0)
                # (a sum, not BLAS: its order, and so the last bits, must not depend on threads)
                out[:, j] = D * uu + (x[:-1] * r).real.sum(axis=1) + self.q0[j]
                f[5] = x[-1]
        return out


def axis_response(machine: Machine, q_cmd: np.ndarray, dt: float) -> np.ndarray:
    """Actual axis positions for commands q_cmd (n, k) held at the servo period, from rest."""
    return _Loops(machine, q_cmd[0], dt).step(q_cmd)
