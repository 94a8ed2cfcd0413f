"""The thesis's three-case comparison for any toolpath: uniform fast, uniform slow, optimised.

Every case is judged by the servo simulation, not by the analytic model.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from .feed import constant_feed_law
from .pipeline import RunOptions, compute
from .simulate import simulate_segment
from .verify import free_time, limit_ratios, rotary_limit_ratios, verify_schedules

#: a drive ratio up to this passes, as in the guarantee loop (finite differences of sampled
#: commands)
DRIVE_TOL = 1.01


def _uniform(res, feed_mm_s: float | None):
    """Simulate every segment at one constant feed (None: each segment's programmed feed)."""
    m = res.machine
    out = []
    for sc in res.schedules:
        if getattr(sc, "rotary", False):
            # an orientation-only move has no tooltip feed: every case runs its own S-curve
            from .rotary import simulate_rotary

            out.append((None, sc.law, simulate_rotary(m, sc), sc))
            continue
        if feed_mm_s is None:
            prog = res.toolpath.feed_mm_min[sc.segment.points][1:]
            prog = prog[np.isfinite(prog) & (prog > 0)]
            v = min(m.tangential.vmax, float(prog.min()) / 60.0) if prog.size else m.tangential.vmax
        else:
            v = feed_mm_s
        law = constant_feed_law(sc.segment.path.length_mm, v, m.tangential.amax, m.tangential.jmax,
                                m.servo_period_s)
        out.append((v, law, simulate_segment(m, sc.segment.path, law, sc.segment.c_start), _cap(sc)))
    return out


def _cap(sc):
    """The programmed-feed cap the schedule's problem was set up with (a rotary move: itself,
    for :func:`_ratios`)."""
    if getattr(sc, "rotary", False):
        return sc
    return sc.problem.setup_args[2] if sc.problem.setup_args else None


def _ratios(sim, law, machine, cap) -> dict:
    if getattr(cap, "rotary", False):
        return rotary_limit_ratios(sim, cap, machine)
    # (free time reads the largest ratio per bin alone; the run's own simulations rated
    # their commands as they ran, and keep only that)
    return limit_ratios(sim, law, machine, cap, largest=True)


def _figures(name: str, runs, machine) -> dict:
    """Simulated figures of one case. ``ok`` means within every limit: contour, orientation
    and the drives (the same 1% as the guarantee loop); ``contour_ok`` the contour limits only
    (what the uniform-slow bisection asks of a feed)."""
    t = float(sum(law.duration_s for _, law, _, _ in runs))
    pos = max(float(sim.contour_mm.max()) for _, _, sim, _ in runs)
    ori = max(float(sim.orientation_rad.max()) for _, _, sim, _ in runs)
    drive = max(float(max(v.max() for v in sim.drive_ratio.values())) for _, _, sim, _ in runs)
    over = max(float(sim.overshoot_mm.max()) for _, _, sim, _ in runs)
    feeds = [v for v, _, _, _ in runs if v is not None]
    free = [free_time(_ratios(sim, law, machine, cap)) for _, law, sim, cap in runs]
    contour_ok = pos <= machine.contour_position_mm and ori <= machine.contour_orientation_rad
    return {"case": name, "feed_mm_s": min(feeds) if feeds else None, "cycle_time_s": t,
            "max_contour_position_mm": pos, "max_contour_orientation_rad": ori,
            "max_drive_ratio": drive, "end_overshoot_mm": over,
            "free_time_fraction": sum(f for f, _ in free) / max(sum(n for _, n in free), 1),
            "contour_ok": contour_ok, "ok": contour_ok and drive <= DRIVE_TOL}


def compare(input_path: str | Path, machine_path: str | Path, opts: RunOptions = RunOptions(),
            rel_tol: float = 0.01) -> dict:
    """Cycle time and simulated errors of uniform fast, uniform slow and optimised feeds.

    Uniform slow is the largest single feed whose simulated contour errors meet the limits,
    by bisection to ``rel_tol``.
    """
    res = compute(input_path, machine_path, opts)
    m = res.machine
    fast_runs = _uniform(res, None)
    fast = _figures("uniform fast", fast_runs, m)
    lo, hi = 0.0, max(run[0] for run in fast_runs if run[0] is not None)
    best = None
    if fast["contour_ok"]:
        best, lo = fast_runs, hi
    else:
        while hi - lo > rel_tol * hi:
            mid = 0.5 * (lo + hi)
            runs = _uniform(res, mid)
            if _figures("", runs, m)["contour_ok"]:
                lo, best = mid, runs
            else:
                hi = mid
            if lo == 0.0 and hi < 1e-3:
                break
    slow = _figures("uniform slow", best, m) if best else {"case": "uniform slow", "ok": False}
    sims = []

    ver = verify_schedules(m, res.schedules, opts.end_overshoot_limit_mm)
    for sc, sim in zip(res.schedules, ver.sims):
        sims.append((None, sc.law, sim, _cap(sc)))
    opt = _figures("optimized", sims, m)
    opt["feed_mm_s"] = max(float(sc.law.feed_mm_s.max()) for sc in res.schedules
                           if not getattr(sc, "rotary", False))
    cases = [fast, slow, opt]
    for c in cases:
        if "cycle_time_s" in c:
            c["time_per_unit"] = c["cycle_time_s"] / fast["cycle_time_s"]
            c["error_per_unit"] = c["max_contour_position_mm"] / fast["max_contour_position_mm"]
    fid = ver.summary["model_fidelity"]
    return {"input": str(input_path), "machine": str(m.source), "cases": cases,
            "contour_limit_mm": m.contour_position_mm, "model_fidelity": fid,
            "_runs": {"uniform fast": fast_runs, "uniform slow": best, "optimized": sims}}


def plot(result: dict, png: Path) -> bool:
    """Feed and contour error against s for the three cases; False without matplotlib."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return False
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
    for name, runs in result["_runs"].items():
        if not runs:
            continue
        s_off = 0.0
        S, F, SE, E = [], [], [], []
        for _, law, sim, cap in runs:
            if getattr(cap, "rotary", False):
                continue  # no tooltip arc length: nothing to draw against s
            S.append(law.s_mm + s_off)
            F.append(law.feed_mm_s)
            SE.append(sim.s_ref + s_off)
            E.append(sim.contour_mm * 1000)
            s_off += law.s_mm[-1]
        a1.plot(np.concatenate(S), np.concatenate(F), label=name)
        a2.plot(np.concatenate(SE), np.concatenate(E), ".", ms=1, label=name)
    a2.axhline(result["contour_limit_mm"] * 1000, color="k", lw=0.8, ls="--", label="limit")
    a1.set_ylabel("feed [mm/s]")
    a2.set_ylabel("simulated contour error [um]")
    a2.set_xlabel("s [mm]")
    a1.legend()
    a2.legend(markerscale=8)
    fig.tight_layout()
    fig.savefig(png, dpi=110)
    plt.close(fig)
    return True
