r"""Verification: every schedule simulated through the servo loops, checked against the limits,
and the guarantee loop that repairs a schedule where the simulation breaks a limit.

The figures reported are the simulation's (true contour errors, drive signals of the sampled
commands), and the free time: the share of cycle time in which no limit is within
FREE_MARGIN of binding (docs/model.md section 8), near 0 for a time-optimal schedule.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .machine import Machine
from .simulate import PathLimits, simulate_segment

#: a limit counts as binding at an instant when its ratio is at least 1 - FREE_MARGIN
FREE_MARGIN = 0.10
#: servo samples of a time law taken at once
CHUNK = 1 << 18


def limit_ratios(sim, law, machine: Machine, feed_cap=None, largest: bool = False) -> dict:
    """Per bin of the simulation's motion (tail excluded; ``sim.bin_samples`` servo samples a
    bin), the largest ratio value/limit of every limit family in it: axis v/a/j (largest over
    the axes), tangential v/a/j, the programmed-feed cap, simulated contour and orientation
    errors. Differences of order k are taken backward, so sample i sees the motion up to i.
    With ``largest``, only the largest over the families (``{"largest": ...}``), kept in one
    table: a long program's nine tables of bins at once would take hundreds of megabytes."""
    from .simulate import pool_max

    dt = machine.servo_period_s
    B = sim.bin_samples
    m = max(law.size - 1, 1)  # the last sample sits at the exact end time, off the period
    nb = -(-m // B)
    out: dict = {"largest": np.zeros(nb)} if largest else {}

    def put(name, bins, x):
        # the bins of a family (a slice of its table), or in place into the one table
        if largest:
            view = out["largest"][bins]
            np.maximum(view, x, out=view)
        else:
            out.setdefault(name, np.zeros(nb))[bins] = x

    def whole(x):
        return slice(0, min(nb, x.size)), x[:nb]

    if largest and sim.motion_ratio is not None:
        # the simulation rated its commands against the axes' and the path's limits already
        put("motion", *whole(sim.motion_ratio))
        return _contour_ratios(sim, machine, put, whole, out)
    for kind in ("velocity", "acceleration", "jerk"):
        put(f"axis.{kind}", *whole(sim.axis_ratio[kind]))
    t = machine.tangential
    # in chunks of whole bins (with the three samples before each for the differences): the
    # law holds every servo sample, and a long program has tens of millions of them
    step = max(B, (CHUNK // B) * B)
    for a in range(0, m, step):
        b = min(m, a + step)
        pre = min(3, a)
        _, s, s_lo, f = law.window(a - pre, b, feed=feed_cap is not None)
        bins = slice(a // B, a // B + -(-(b - a) // B))
        for k, (kind, lim) in enumerate((("velocity", t.vmax), ("acceleration", t.amax), ("jerk", t.jmax)),
                                        start=1):
            r = np.zeros(s.size)
            if s.size > k:
                d = np.diff(s, k) + np.diff(s_lo, k)
                r[k:] = np.abs(d) / dt ** k / lim
            if a == 0:
                r[:k] = 0.0
            put(f"tangential.{kind}", bins, pool_max(r[pre:], B))
        if feed_cap is not None:
            sc = s[pre:]
            cap = feed_cap(sc) if callable(feed_cap) else np.broadcast_to(feed_cap, sc.shape)
            with np.errstate(divide="ignore", invalid="ignore"):
                r = np.where(np.isfinite(cap) & (cap > 0), f[pre:] / cap, 0.0)
            put("programmed_feed", bins, pool_max(r, B))
    return _contour_ratios(sim, machine, put, whole, out)


def _contour_ratios(sim, machine: Machine, put, whole, out: dict) -> dict:
    put("contour_position", *whole(sim.contour_mm / machine.contour_position_mm))
    if np.isfinite(machine.contour_orientation_rad):
        put("contour_orientation", *whole(sim.orientation_rad / machine.contour_orientation_rad))
    return out


def rotary_limit_ratios(sim, sched, machine: Machine) -> dict:
    """Per bin of an orientation-only move's motion (rotary.py), the ratios of the limits that
    apply to it: those of :func:`limit_ratios` but the tangential ones (its tooltip stands)."""
    out = limit_ratios(sim, sched.law, machine, None)
    return {k: v for k, v in out.items() if not k.startswith("tangential")}


def free_time(ratios: dict) -> tuple[int, int]:
    """Bins in which no limit is within FREE_MARGIN of binding, and all bins."""
    stack = np.max(np.column_stack(list(ratios.values())), axis=1)
    return int(np.sum(stack < 1.0 - FREE_MARGIN)), int(stack.size)


@dataclass
class Verification:
    """Simulated figures of a whole run, per segment and overall."""

    sims: list
    grid_ratio_position: list      # per segment: simulated contour / limit on the optimizer grid
    grid_ratio_orientation: list
    summary: dict
    grid_ratio_drive: list = None


def _grid_max(grid_s: np.ndarray, s: np.ndarray, v: np.ndarray, per: float = 1.0) -> np.ndarray:
    """The largest ``v / per`` at each grid point's nearest bins, CHUNK bins at a time (a
    long program's bins, with the indices and distances of every one at once, would take
    hundreds of megabytes)."""
    out = np.zeros(grid_s.size)
    for a in range(0, s.size, CHUNK):
        sa = s[a:a + CHUNK]
        idx = np.clip(np.searchsorted(grid_s, sa), 0, grid_s.size - 1)
        left = np.clip(idx - 1, 0, grid_s.size - 1)
        idx = np.where(np.abs(grid_s[left] - sa) < np.abs(grid_s[idx] - sa), left, idx)
        np.maximum.at(out, idx, v[a:a + CHUNK] / per)
    return out


def simulate_schedule(machine: Machine, sc):
    """The servo simulation of one schedule (a cutting segment's or an orientation-only
    move's), with the ratios of its limits per bin (``Simulation.ratios``)."""
    from dataclasses import replace

    if getattr(sc, "rotary", False):
        from .rotary import simulate_rotary

        sim = simulate_rotary(machine, sc)
        return replace(sim, ratios=_largest(rotary_limit_ratios(sim, sc, machine)))
    law = sc.servo_law
    cap = sc.problem.setup_args[2] if sc.problem.setup_args else None
    t = machine.tangential
    sim = simulate_segment(machine, sc.segment.path, law, sc.segment.c_start,
                           limits=PathLimits((t.vmax, t.amax, t.jmax), cap))
    return replace(sim, ratios=limit_ratios(sim, law, machine, cap, largest=True))


def _largest(ratios: dict) -> dict:
    """Per bin, the largest ratio of any limit family (all that free time needs, one array)."""
    return {"largest": np.max(np.column_stack(list(ratios.values())), axis=1)}


def verify_schedules(machine: Machine, schedules: list, end_overshoot_limit_mm: float | None = None,
                     sims_given: list | None = None) -> Verification:
    """Simulate every scheduled segment and compare with the limits and the predictions
    (``sims_given``: the schedules' simulations where already made, None where not)."""
    sims, rp, ro, rd = [], [], [], []
    free_n = total_n = 0
    worst = {"position": 0.0, "orientation": 0.0, "overshoot": 0.0, "overshoot_orientation": 0.0}
    drive = {"velocity": 0.0, "acceleration": 0.0, "jerk": 0.0}
    fid_max, fid_sq, fid_n, fid_where = 0.0, 0.0, 0, None
    s_off = 0.0
    for i, sc in enumerate(schedules):
        sim = sims_given[i] if sims_given is not None and sims_given[i] is not None \
            else simulate_schedule(machine, sc)
        fn, tn = free_time(sim.ratios)
        if getattr(sc, "rotary", False):
            # an orientation-only move (rotary.py): its own commanded q(t), no optimizer grid
            lim_o = machine.contour_orientation_rad
            rp.append(np.array([sim.contour_mm.max() / machine.contour_position_mm]))
            ro.append(np.array([sim.orientation_rad.max() / lim_o if np.isfinite(lim_o) else 0.0]))
            rd.append(np.array([sim.drive_samples.max()]))
        else:
            g = sc.problem.geom.s
            rp.append(_grid_max(g, sim.s_ref, sim.contour_mm, machine.contour_position_mm))
            lim_o = machine.contour_orientation_rad
            ro.append(_grid_max(g, sim.s_ref, sim.orientation_rad, lim_o) if np.isfinite(lim_o)
                      else np.zeros(g.size))
            rd.append(_grid_max(g, sim.drive_s, sim.drive_samples))
        sims.append(sim)
        free_n, total_n = free_n + fn, total_n + tn
        worst["position"] = max(worst["position"], float(sim.contour_mm.max()))
        worst["orientation"] = max(worst["orientation"], float(sim.orientation_rad.max()))
        worst["overshoot"] = max(worst["overshoot"], float(sim.overshoot_mm.max()))
        if sim.overshoot_orientation_rad is not None:
            worst["overshoot_orientation"] = max(worst["overshoot_orientation"],
                                                 float(sim.overshoot_orientation_rad.max()))
        for k, v in sim.drive_ratio.items():
            drive[k] = max(drive[k], float(np.max(v)))
        # model fidelity: predicted (analytic) against simulated contour error along the path
        pred = sc.predictions().get("contour_position")
        if pred is not None and not getattr(sc, "rotary", False):
            # (ratios are against the limits the optimizer used: their local factors back in)
            pred_mm = pred * sc.problem.geom.scale_position * machine.contour_position_mm
            sim_grid = rp[-1] * machine.contour_position_mm
            hit = sim_grid > 0
            diff = sim_grid[hit] - pred_mm[hit]
            if diff.size:
                k = int(np.argmax(diff))
                if diff[k] > fid_max or fid_where is None:
                    fid_max, fid_where = float(diff[k]), float(g[hit][k] + s_off)
                fid_sq += float(np.sum(diff ** 2))
                fid_n += diff.size
        s_off += sc.segment.path.length_mm
    ok = (worst["position"] <= machine.contour_position_mm * (1 + 1e-9)
          and worst["orientation"] <= machine.contour_orientation_rad * (1 + 1e-9)
          and max(drive.values()) <= 1.01
          and (end_overshoot_limit_mm is None or worst["overshoot"] <= end_overshoot_limit_mm))
    summary = {
        "max_contour_position_mm": worst["position"],
        "max_contour_orientation_rad": worst["orientation"],
        "max_drive_ratio": max(drive.values()),
        "drive_ratio": drive,
        "end_overshoot_mm": worst["overshoot"],
        "end_overshoot_orientation_rad": worst["overshoot_orientation"],
        "limits": {"contour_position_mm": machine.contour_position_mm,
                   "contour_orientation_rad": machine.contour_orientation_rad
                   if np.isfinite(machine.contour_orientation_rad) else None},
        "end_overshoot_limit_mm": end_overshoot_limit_mm,
        "model_fidelity": {
            "largest_underprediction_mm": fid_max,
            "at_s_mm": fid_where,
            "rms_difference_mm": float(np.sqrt(fid_sq / fid_n)) if fid_n else 0.0,
        },
        "ok": bool(ok),
        "free_time_fraction": free_n / total_n if total_n else 0.0,
    }
    return Verification(sims, rp, ro, summary, rd)


def _snapshot(scheds: list) -> list:
    return [(sc.feed.coef.copy() if sc.feed is not None else None, sc.problem.geom.scale_position.copy(),
             sc.problem.geom.scale_orientation.copy(), sc.problem.geom.scale_drive.copy())
            if sc.problem is not None else ("rotary", sc.limits, sc.slowed, sc.law) for sc in scheds]


def _restore_snapshot(scheds: list, snap: list) -> None:
    from .feed import FeedSpline

    for sc, saved in zip(scheds, snap):
        if isinstance(saved[0], str):   # an orientation-only move: its S-curve as it was
            sc.limits, sc.slowed, sc.law = saved[1:]
            continue
        coef, sp, so, sd = saved
        g = sc.problem.geom
        g.scale_position[:], g.scale_orientation[:], g.scale_drive[:] = sp, so, sd
        sc.__dict__.pop("_predicted", None)  # (made with the scales just replaced)
        if coef is not None:
            sc.set_feed(FeedSpline(sc.problem.knots, coef, sc.feed.length_mm))


def block_maxima(t_edges: np.ndarray, sim) -> tuple[np.ndarray, np.ndarray]:
    """Simulated contour and orientation errors, the largest in each block (the settling
    tail counts for the last block)."""
    pos = np.zeros(t_edges.size - 1)
    ori = np.zeros_like(pos)
    for a in range(0, sim.t_s.size, CHUNK):  # (in chunks of bins, as in _grid_max)
        k = np.clip(np.searchsorted(t_edges, sim.t_s[a:a + CHUNK], side="right") - 1, 0, t_edges.size - 2)
        np.maximum.at(pos, k, sim.contour_mm[a:a + CHUNK])
        np.maximum.at(ori, k, sim.orientation_rad[a:a + CHUNK])
    return pos, ori


def guarantee(machine: Machine, scheds: list, rounds_max: int = 6,
              end_overshoot_limit_mm: float | None = None, first_sims: list | None = None
              ) -> tuple[dict, list]:
    """Make the schedule hold on the servo simulation, and as fast as the simulation allows.

    Simulate; where the true contour error (or a drive signal) exceeds its limit, tighten that
    limit locally by the measured ratio and re-optimise only the windows concerned. Where the
    analytic model proves pessimistic (simulated error well inside the limit where the model
    binds), relax its limit locally by the measured slack, at most 2x a round, and re-optimise.
    Repeat for ``rounds_max`` rounds (``first_sims``: the first round's simulations, already
    made); the fastest schedule the simulation accepted is
    kept (the optimised one, if none passed, is reported as failing). Returns the verified
    figures and the simulations of the schedule kept.
    """
    from .feed import FeedSpline
    from .optimize import GRID_PER_SPAN, _support_min, restore
    from .slp import solve

    unverified = float(sum(sc.duration_s for sc in scheds))
    ver = verify_schedules(machine, scheds, end_overshoot_limit_mm, first_sims)
    first_ok = bool(ver.summary["ok"])
    best = (unverified, _snapshot(scheds), ver) if first_ok else None
    # whether the schedules are the best kept as they stand (nothing to restore: a restore
    # sets every feed again, and their predictions, a run of the model along each segment,
    # would be made again)
    at_best = best is not None
    rounds = tightened = relaxed = 0
    span = GRID_PER_SPAN

    def spread(fac, op):
        padded = np.pad(fac, span, mode="edge")
        return op.reduce([padded[i: i + fac.size] for i in range(2 * span + 1)])

    while rounds < rounds_max:
        ok = ver.summary["ok"]
        if not ok:
            from .progress import note

            note(f"guarantee round {rounds + 1} of {rounds_max}: repairing where the simulation exceeds a limit",
                 rounds, rounds_max)
        changed = False
        # only the segments a round changes are simulated again
        held = list(ver.sims)
        for k, sc in enumerate(scheds):
            if getattr(sc, "rotary", False):
                # an orientation-only move over a limit runs slower (its S-curve time-scaled)
                over = max(float(ver.grid_ratio_position[k].max()), float(ver.grid_ratio_orientation[k].max()),
                           float(ver.grid_ratio_drive[k].max()) / 1.005)
                if over > 1.0:
                    sc.slow(0.97 / over)
                    tightened += 1
                    changed, at_best = True, False
                    held[k] = None
                continue
            if sc.feed is None:
                continue
            prob = sc.problem
            rp, ro = ver.grid_ratio_position[k], ver.grid_ratio_orientation[k]
            rd = np.where(ver.grid_ratio_drive[k] > 1.005, ver.grid_ratio_drive[k], 0.0)
            bad = (rp > 1.0) | (ro > 1.0) | (rd > 1.0)
            if bad.any():
                pred = sc.predictions()
                for ratio, scale, keep, name in ((rp, prob.geom.scale_position, 0.97, "contour_position"),
                                                 (ro, prob.geom.scale_orientation, 0.97, "contour_orientation"),
                                                 (rd, prob.geom.scale_drive, 0.995, None)):
                    fac = keep / np.maximum(ratio, 1e-12)
                    if name in pred:
                        # Where the model predicts less than its limit, the limit must come down
                        # to the prediction first, or the tightened limit would not bind at all.
                        fac = fac * np.clip(pred[name], 0.5, 1.0)
                    scale *= spread(np.where(ratio > 1.0, fac, 1.0), np.minimum)
                coef, _ = restore(prob, sc.feed.coef)
                # re-optimise the windows around the violations and wherever the repair had
                # to lower the feed (its last resort scales the whole segment down)
                only = (_support_min(prob, (~bad).astype(float)) == 0.0) | (coef < sc.feed.coef * (1 - 1e-9))
                tightened += 1
            elif ok and not prob.nonlocal_constraints:
                # (the response model is the servo's own: where the simulation shows slack the
                # model shows it too, and relaxing would only trade the limit for round-off)
                pred = sc.predictions()
                mark = np.zeros(prob.geom.s.size, dtype=bool)
                for ratio, scale, name in ((rp, prob.geom.scale_position, "contour_position"),
                                           (ro, prob.geom.scale_orientation, "contour_orientation")):
                    if name not in pred:
                        continue
                    binding = pred[name] > 0.9
                    slack = binding & (ratio < 0.9)
                    if not slack.any():
                        continue
                    # the smallest slack around each point, so a relaxed limit never reaches
                    # into a neighbourhood the simulation found tight
                    fac = spread(np.clip(0.95 / np.maximum(ratio, 1e-3), 1.0, 2.0), np.minimum)
                    fac = np.where(slack, fac, 1.0)
                    scale *= fac
                    np.minimum(scale, 20.0, out=scale)
                    mark |= fac > 1.0
                if not mark.any():
                    continue
                coef = sc.feed.coef
                only = _support_min(prob, (~mark).astype(float)) == 0.0
                relaxed += 1
            else:
                continue
            at_best = False  # (the limit scales have changed, whatever becomes of the feed)
            coef = solve(prob, coef, only=only)
            before = (sc.feed, sc.duration_s)
            sc.set_feed(FeedSpline(prob.knots, coef, sc.feed.length_mm))
            if not np.isfinite(sc.duration_s) or sc.duration_s > 2.0 * before[1]:
                # a repair that collapses the feed is worse than the fault it repairs: keep the
                # segment as it was and leave it to the report
                sc.set_feed(before[0])
                continue
            changed = True
            held[k] = None
        if not changed:
            break
        rounds += 1
        # (the replaced simulations go before the new ones are made: a long program's bins
        # are hundreds of megabytes)
        ver = None
        ver = verify_schedules(machine, scheds, end_overshoot_limit_mm, held)
        T = float(sum(sc.duration_s for sc in scheds))
        if ver.summary["ok"] and (best is None or T < best[0]):
            best = (T, _snapshot(scheds), ver)
            at_best = True
    if best is not None:
        if not at_best:
            _restore_snapshot(scheds, best[1])
        ver = best[2]
    out = dict(ver.summary)
    out.update(rounds=rounds, tightened=tightened, relaxed=relaxed, first_simulation_ok=first_ok,
               cycle_time_unverified_s=unverified,
               loop_cost_s=float(sum(sc.duration_s for sc in scheds)) - unverified)
    return out, ver.sims
