"""Identification benchmark: how well identified servo models predict another trajectory's tracking error.

For each axis of the thesis machine, a log is simulated from the sweep `feedopt excite` writes (ZOH
of the axis's closed loop G(s) at 1 kHz, 1 s of rest after it), with 0 and 1 um (1 mdeg on rotary
axes) of Gaussian measurement noise on the actual position. K1..K3 and a third-order G(s) are
fitted to it (feedopt.identify) and used to predict the tracking error of a validation trajectory
(S-curve moves and a burst of 3 Hz + 11 Hz, scaled to the axis's limits). Printed: RMS prediction
error / RMS tracking error for the least-squares K1..K3 series, the fitted G(s), the Maclaurin
K1..K3 of the plant model, and the best any K1..K3 can do on that trajectory (least squares on the
validation trajectory itself); and the fitted G(s)'s largest relative deviation from the true
G(j w) up to the -3 dB bandwidth.

    python benchmarks/identify.py [--machine configs/thesis-5axis-ac.yaml] [--axes X,A]
"""
from __future__ import annotations

import argparse
import math
import time
from pathlib import Path

import numpy as np
from scipy import signal

from feedopt import excitation as exm
from feedopt import identify as idf
from feedopt.machine import load_machine

ROOT = Path(__file__).resolve().parents[1]
DT = 1e-3


def zoh(num, den, r):
    numd, dend, _ = signal.cont2discrete((np.asarray(num), np.asarray(den)), DT, method="zoh")
    return signal.lfilter(np.ravel(numd), dend, r - r[0]) + r[0]


def septic(t, T, D):
    u = np.clip(t / T, 0.0, 1.0)
    return D * u ** 4 * (35 - 84 * u + 70 * u ** 2 - 20 * u ** 3)


def validation(ax):
    """S-curve moves and a windowed burst of sines, scaled so that its largest drive ratio is 0.8."""
    t = np.arange(0, 7.0, DT)
    r = septic(t, 0.35, 20.0) - septic(t - 1.5, 0.25, 12.0) + septic(t - 3.0, 0.5, -30.0)
    w = septic(t - 4.0, 0.3, 1.0) - septic(t - 5.2, 0.3, 1.0)
    r = r + w * (0.4 * np.sin(2 * np.pi * 3 * t) + 0.05 * np.sin(2 * np.pi * 11 * t))
    peak = [np.abs(np.diff(r, k) / DT ** k).max() / lim
            for k, lim in ((1, ax.limits.vmax), (2, ax.limits.amax), (3, ax.limits.jmax))]
    return t, r * (0.8 / max(peak))


def rms(x):
    return float(np.sqrt(np.mean(np.square(x))))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--machine", default=str(ROOT / "configs" / "thesis-5axis-ac.yaml"))
    ap.add_argument("--axes", default=None, help="comma-separated (default: all)")
    ap.add_argument("--seed", type=int, default=6)
    args = ap.parse_args()
    m = load_machine(args.machine)
    axes = args.axes.split(",") if args.axes else list(m.axis_names)
    print(f"machine {m.name}; log at {DT * 1000:g} ms from `feedopt excite` defaults (10 s sweep per axis)")
    print("RMS prediction error / RMS tracking error on the validation trajectory "
          "(0 = perfect, 1 = no better than predicting e = 0)\n")
    head = (f"{'axis':4} {'noise':>8} | {'K1..K3 LS':>9} {'G(s) fit':>9} {'plant K':>8} {'best K':>7} | "
            f"{'|dG/G| <= bw':>12} | {'K1 [s]':>10} {'K2 [s^2]':>10} {'K3 [s^3]':>10} | {'fit s':>5}")
    print(head)
    print("-" * len(head))
    for name in axes:
        ax = m.axis(name)
        exc = exm.excitation(m, axes=[name], block_period_s=DT)
        j = m.axis_names.index(name)
        r = np.r_[exc.q[:, j], np.full(1000, exc.q[-1, j])]
        t = np.arange(r.size) * DT
        y0 = zoh(ax.num, ax.den, r)
        tv, rv = validation(ax)
        ev = rv - zoh(ax.num, ax.den, rv)
        best, *_ = np.linalg.lstsq(idf.derivatives(rv, DT, idf.savgol_window(DT)), ev, rcond=None)
        best_ratio = rms(idf.predict_tracking(best, tv, rv) - ev) / rms(ev)
        plant_ratio = rms(idf.predict_tracking(ax.K, tv, rv) - ev) / rms(ev)
        unit_noise = math.radians(1e-3) if ax.rotary else 1e-3
        for noise in (0.0, unit_noise):
            y = y0 + noise * np.random.default_rng(args.seed).standard_normal(y0.size)
            t0 = time.perf_counter()
            fit = idf.fit_tracking(t, r, y)
            tf = idf.fit_transfer_function(t, r, y)
            el = time.perf_counter() - t0
            series = rms(idf.predict_tracking(fit.K, tv, rv) - ev) / rms(ev)
            tfr = rms((rv - zoh(tf.num, tf.den, rv)) - ev) / rms(ev)
            match = idf.frequency_match(tf.num, tf.den, ax.num, ax.den)
            label = "0" if noise == 0 else ("1 mdeg" if ax.rotary else "1 um")
            print(f"{name:4} {label:>8} | {series:9.4f} {tfr:9.2e} {plant_ratio:8.3f} {best_ratio:7.4f} | "
                  f"{match:12.2e} | {fit.K[0]:10.3e} {fit.K[1]:10.3e} {fit.K[2]:10.3e} | {el:5.2f}")
        print(f"{'':4} {'plant':>8} | {'':9} {'':9} {'':8} {'':7} | {'':12} | "
              f"{ax.K[0]:10.3e} {ax.K[1]:10.3e} {ax.K[2]:10.3e} |")


if __name__ == "__main__":
    main()
