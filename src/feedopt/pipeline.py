"""The feedopt pipeline as library calls: read, fit, schedule, write; used by the CLI and tests.

Each stage lives in its own module; this one only wires them together in pipeline order.
"""
from __future__ import annotations

import bisect
import json
import math
import time
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from . import __version__
from .progress import note
from .errors import InputError
from .io import read_toolpath
from .blocks import BlockOptions, SegmentBlocks
from .io.nc import Event, FeedRun, NcOptions, apt_statement
from .io.reports import write_outputs
from .scheduling import schedule_all, segment_blocks
from .workers import resolve_jobs, start_workers, stop_workers
from .verify import block_maxima, guarantee
from .branches import plan_branches
from .kinematics import axes_jet
from .machine import Machine, load_machine, with_contour_model, with_tracking_model
from .path import PathSpline, corner_indices, fit_path, polyline_deviation
from .toolpath import FEED, Toolpath


#: polyline turns sharper than this [deg] are treated as corners: the feed stops there
DEFAULT_CORNER_DEG = 20.0


@dataclass(frozen=True)
class Segment:
    """Geometry of one cutting segment: its points, splines and machine axes at the CL points."""

    points: slice
    path: PathSpline
    q_cl: np.ndarray
    singular_lines: tuple[int, ...]
    deviation_mm: float
    deviation_line: int
    c_start: float | None = None


def load(input_path: str | Path, machine_path: str | Path, fmt: str | None = None,
         tcp: bool | None = None, start_z_mm: float | None = None,
         ignore_words=(), initial_motion: str | None = None) -> tuple[Toolpath, Machine]:
    """Read the machine file, then the toolpath through that machine's kinematics."""
    machine = load_machine(machine_path)
    tp = read_toolpath(input_path, fmt=fmt, kinematics=machine.kinematics, tcp=tcp,
                       start_z_mm=start_z_mm, ignore_words=ignore_words, initial_motion=initial_motion)
    check_compatible(tp, machine)
    return tp, machine


def check_compatible(tp: Toolpath, machine: Machine) -> None:
    """Refuse toolpaths the machine cannot cut as given (e.g. Z motion on a planar machine)."""
    if machine.kinematics.kind == "xy":
        z = tp.P_mm[:, 2]
        bad = np.flatnonzero(np.abs(z - z[0]) > 1e-6)
        if bad.size:
            k = int(bad[0])
            raise InputError(tp.source, int(tp.line[k]), f"Z changes to {z[k]:g} (from {z[0]:g}) but "
                             f"machine {machine.name} is planar (kinematics xy)")


def _rotary_reference(tp: Toolpath, machine: Machine, index: int) -> float | None:
    """The programmed C of point ``index`` (keeps the program's table turn), if known."""
    if tp.axes is None or not machine.kinematics.five_axis:
        return None
    names = tp.axis_names or ()
    c = machine.kinematics.rotary_names[1]
    return float(tp.axes[index, names.index(c)]) if c in names else None


def orientation_only_steps(tp: Toolpath) -> np.ndarray:
    """Points i whose feed move from point i - 1 turns the tool axis about a still tip (tip
    within DUP_TOL_MM, axis turning by more than DUP_TOL_RAD): an orientation-only move."""
    from .io.common import DUP_TOL_MM, DUP_TOL_RAD

    if len(tp) < 2 or not tp.has_orientation:
        return np.zeros(0, dtype=int)
    dP = np.linalg.norm(np.diff(tp.P_mm, axis=0), axis=1)
    dO = np.arccos(np.clip(np.einsum("ij,ij->i", tp.O[1:], tp.O[:-1]), -1.0, 1.0))
    return np.flatnonzero((dP <= DUP_TOL_MM) & (dO > DUP_TOL_RAD) & (tp.move[1:] == FEED)) + 1


def split_spans(tp: Toolpath, corner_angle_deg: float = DEFAULT_CORNER_DEG) -> list[tuple[slice, bool]]:
    """Cutting segments, split at sharp corners and around orientation-only moves (the pieces
    share their end points); each with whether it is an orientation-only (rotary) move."""
    swivel = np.zeros(len(tp), dtype=bool)
    swivel[orientation_only_steps(tp)] = True
    out = []
    for sl in tp.segments():
        # runs of orientation-only steps: the rotary move a-1..b stands on its own
        pieces, a = [], sl.start
        k = sl.start + 1
        while k < sl.stop:
            if swivel[k]:
                b = k
                while b + 1 < sl.stop and swivel[b + 1]:
                    b += 1
                if k - 1 > a:
                    pieces.append((slice(a, k), False))
                pieces.append((slice(k - 1, b + 1), True))
                a, k = b, b + 1
            else:
                k += 1
        if sl.stop - 1 > a:
            pieces.append((slice(a, sl.stop), False))
        for piece, rot in pieces:
            if rot:
                out.append((piece, True))
                continue
            cuts = corner_indices(tp.P_mm[piece], math.radians(corner_angle_deg)) + piece.start
            edges = [piece.start, *cuts.tolist(), piece.stop - 1]
            out += [(slice(a0, b0 + 1), False) for a0, b0 in zip(edges[:-1], edges[1:])]
    return out


def split_segments(tp: Toolpath, corner_angle_deg: float = DEFAULT_CORNER_DEG) -> list[slice]:
    """Cutting segments, split further at sharp corners (the pieces share the corner point)
    and around orientation-only moves (which :func:`split_spans` names)."""
    return [sl for sl, rot in split_spans(tp, corner_angle_deg) if not rot]


def fit_segments(tp: Toolpath, machine: Machine, smoothing_mm: float | None = None,
                 corner_angle_deg: float = DEFAULT_CORNER_DEG) -> list[Segment]:
    """Fit splines to every cutting segment and map its CL points to machine axes."""
    segs = []
    c_prev = sign_prev = stop_prev = None
    swivels = orientation_only_steps(tp)
    if swivels.size and not machine.kinematics.five_axis:
        k = int(swivels[0])
        P = tp.P_mm[k]
        dO = math.degrees(math.acos(min(1.0, max(-1.0, float(tp.O[k] @ tp.O[k - 1])))))
        raise InputError(tp.source, int(tp.line[k]), "orientation-only feed move: the tooltip stays at "
                         f"({P[0]:g}, {P[1]:g}, {P[2]:g}) while the tool axis turns {dO:.3g} deg, and "
                         f"machine {machine.name} ({machine.kinematics.kind}) has no rotary axes to turn "
                         "it. Program it as a rapid or add tip motion")
    for sl, rot in split_spans(tp, corner_angle_deg):
        if rot:
            from .rotary import PoleCrossingTurn, rotary_segment

            kin = machine.kinematics
            c_ref = _rotary_reference(tp, machine, sl.start)
            c_prev = c_ref if c_ref is not None else c_prev
            # a turn through a vertical tool axis at one of its CL points is two rotary moves:
            # C is held at the pole and the tilt changes sign there or not, whichever keeps C
            vertical = [i for i in range(sl.start + 1, sl.stop - 1)
                        if kin.pole_distance(tp.O[i])[0] < kin.singular_tilt_rad]
            edges = [sl.start, *vertical, sl.stop - 1]
            for a, b in zip(edges[:-1], edges[1:]):
                sub = slice(a, b + 1)
                options = [sign_prev] if a == sl.start else [sign_prev, -(sign_prev or kin.tilt_sign)]
                rs = None
                for sign in options:
                    try:
                        cand = rotary_segment(kin, tp.P_mm[a], tp.O[sub], sub, c_prev, sign)
                    except PoleCrossingTurn:
                        continue
                    if rs is None or abs(cand.q_cl[0, 4] - (c_prev or 0.0)) < abs(rs.q_cl[0, 4] - (c_prev or 0.0)):
                        rs = cand
                if rs is None:
                    raise InputError(tp.source, int(tp.line[b]), "orientation-only feed move through "
                                     "the vertical tool axis between CL points: the tilt would change "
                                     "sign about the still tip, which feedopt schedules only at a CL "
                                     "point; add one with the vertical axis, or tip motion")
                segs.append(rs)
                c_prev, stop_prev = float(rs.q_cl[-1, 4]), b + 1
                sign_prev = rs.kin.tilt_sign
            continue
        P = tp.P_mm[sl]
        O = tp.O[sl] if (tp.has_orientation and machine.kinematics.five_axis) else None
        path = fit_path(P, O, smoothing_mm=smoothing_mm)
        c_ref = _rotary_reference(tp, machine, sl.start)
        c_start = c_ref if c_ref is not None else c_prev
        if machine.kinematics.five_axis:
            # the segment's branch (tilt sign) along s, C continuous through pole crossings
            c_start = plan_branches(machine.kinematics, path, c_start, prefer=sign_prev,
                                    joined=stop_prev == sl.start + 1,
                                    orientation_tol_rad=machine.contour_orientation_rad)
            sign_prev, stop_prev = c_start.end_sign, sl.stop
        qj, singular = axes_jet(machine.kinematics, path.position(path.s_cl_mm),
                                path.orientation(path.s_cl_mm), c_start=c_start, s=path.s_cl_mm)
        q = qj[0]
        if machine.kinematics.five_axis:
            c_prev = float(q[-1, 4])
            crossing = [c.s_mm for c in c_start.crossings]
            singular = np.array([i for i in singular
                                 if not any(abs(path.s_cl_mm[i] - x) < 1e-6 for x in crossing)], dtype=int)
        lines = tuple(int(tp.line[sl][i]) for i in singular)
        dev = polyline_deviation(path, P)
        k = int(np.argmax(dev))
        segs.append(Segment(sl, path, q, lines, float(dev[k]), int(tp.line[sl][k + 1]), c_start))
    if not segs:
        raise InputError(tp.source, None, "no cutting moves: the toolpath has only rapids")
    return segs


def machine_axes_all(tp: Toolpath, machine: Machine, segs: list[Segment]) -> np.ndarray:
    """Machine axes at every point of the program (rapids too), C continuous throughout."""
    kin = machine.kinematics
    if tp.axes is not None and tp.axis_names == kin.axis_names and not tp.tcp:
        return tp.axes.copy()
    c0 = _rotary_reference(tp, machine, 0)
    q = kin.inverse(tp.P_mm, tp.O if tp.has_orientation else None if not kin.five_axis else tp.O,
                    c_start=c0).q
    for sg in segs:
        q[sg.points] = sg.q_cl
    if tp.axes is not None and kin.five_axis and tp.axis_names == kin.axis_names:
        # TCP programs keep their programmed rotary turns at the CL points.
        q[:, 3:] = tp.axes[:, 3:]
    return q


def fit_warnings(segs: list[Segment], machine: Machine) -> list[str]:
    """Warnings where the spline leaves the CL polyline by more than the contour limit."""
    out = []
    for sg in segs:
        if sg.deviation_mm > machine.contour_position_mm:
            out.append(f"the spline leaves the CL polyline by {sg.deviation_mm * 1000:.3g} um near line "
                       f"{sg.deviation_line} (more than the {machine.contour_position_mm * 1000:g} um "
                       "contour limit): a kink there? lower --corner-angle to stop at it")
    for sg in segs:
        if sg.singular_lines:
            out.append(f"tool axis vertical (A/B = 0 singularity) near line {sg.singular_lines[0]}: "
                       "C held there (where a segment starts or ends on the pole, C follows the "
                       "direction the tool axis leaves or reaches it)")
    return out


def _flip_warnings(machine: Machine, segs: list[Segment], blocks: list) -> list[str]:
    """One warning per C flip at a pole crossing no branch could avoid, naming block and line."""
    out, n = [], 0
    kin = machine.kinematics
    for sg, bl in zip(segs, blocks):
        plan = sg.c_start
        for c in getattr(plan, "flips", ()):
            b = int(np.clip(np.searchsorted(bl.s_edges, c.s_mm, side="right") - 1, 0, bl.s_edges.size - 2))
            why = (f"kinematics.tilt_branch fixes the {'positive' if kin.tilt_sign > 0 else 'negative'} branch"
                   if kin.branch_fixed else f"the {kin.rotary_names[0]} travel forbids the other sign")
            out.append(f"block {n + b + 1} (line {int(bl.lines[b])}): the tool axis passes through vertical and "
                       f"{why}: C turns 180 deg there, over {2 * c.half_width_mm * 1000:.3g} um of path, "
                       "and the feed slows down for it")
        if plan is not None and not getattr(plan, "travel_ok", True):
            out.append(f"no branch keeps {kin.rotary_names[0]} inside its travel in the segment ending at line "
                       f"{int(bl.lines[-1])}")
        n += bl.s_edges.size - 1
    return out


def inspect_report(tp: Toolpath, machine: Machine, corner_angle_deg: float = DEFAULT_CORNER_DEG) -> dict:
    """Path and machine facts for ``feedopt inspect`` (plain JSON-able dict)."""
    segs = fit_segments(tp, machine, corner_angle_deg=corner_angle_deg)
    length = sum(s.path.length_mm for s in segs)
    rho_min, where = math.inf, None
    dev = max(sg.deviation_mm for sg in segs)
    for sg in segs:
        if getattr(sg, "rotary", False):
            continue
        s = np.linspace(0.0, sg.path.length_mm, max(200, 20 * (sg.points.stop - sg.points.start)))
        rho = sg.path.radius_of_curvature(s)
        k = int(np.argmin(rho))
        if rho[k] < rho_min:
            rho_min = float(rho[k])
            i = int(np.searchsorted(sg.path.s_cl_mm, s[k]))
            where = int(tp.line[sg.points][min(i, sg.points.stop - sg.points.start - 1)])
    q = machine_axes_all(tp, machine, segs)
    ranges = {}
    for j, a in enumerate(machine.axes):
        lo, hi = float(q[:, j].min()), float(q[:, j].max())
        if a.rotary:
            ranges[a.name] = {"min_deg": math.degrees(lo), "max_deg": math.degrees(hi)}
        else:
            ranges[a.name] = {"min_mm": lo, "max_mm": hi}
    axes = {}
    for a in machine.axes:
        bw = a.bandwidth_rad_s
        axes[a.name] = {"bandwidth_rad_s": bw, "K1": a.K[0], "K2": a.K[1], "K3": a.K[2],
                        "Kvff": a.Kvff, "Kaff": a.Kaff, "unit": a.unit}
    singular = sorted({ln for sg in segs for ln in sg.singular_lines})
    return {
        "input": tp.source, "format": tp.fmt, "machine": machine.source, "kinematics": machine.kinematics.kind,
        "points": len(tp), "feed_points": int((tp.move == FEED).sum()),
        "segments": len(tp.segments()), "spans": len(segs), "corner_angle_deg": corner_angle_deg,
        "rapids": int((tp.move == 1).sum()), "statements": len(tp.statements), "tcp": tp.tcp,
        "length_mm": length, "min_radius_of_curvature_mm": rho_min, "min_radius_line": where,
        "fit_deviation_mm": dev, "axis_ranges": ranges, "axes": axes,
        "singular_lines": singular, "warnings": list(machine.warnings) + list(tp.warnings)
        + fit_warnings(segs, machine),
    }


@dataclass(frozen=True)
class RunOptions:
    """Options of ``feedopt run`` that reach the pipeline."""

    fmt: str | None = None
    tcp: bool | None = None
    #: reader options: Z [mm] of a G-code program that never programs Z (``--start Z=``), and
    #: address letters whose unknown or unused words are dropped (``--ignore-word``)
    start_z_mm: float | None = None
    ignore_words: tuple[str, ...] = ()
    #: G-code: the control's power-on motion mode ("G0" or "G1", ``--initial-motion``) for axis
    #: words before any G0/G1; None refuses them
    initial_motion: str | None = None
    smoothing_mm: float | None = None
    corner_angle_deg: float = DEFAULT_CORNER_DEG
    nc: NcOptions = NcOptions()
    ignore_programmed_feed: bool = False
    schedule: str = "optimized"
    knot_spacing_mm: float | None = None
    feed_mode: str | None = None          # "inverse-time" or "tcp" (5-axis); xyz: always G94
    coordinates: str | None = None        # "machine" or "tcp"
    feed_tolerance: float = 0.02
    chord_tolerance_mm: float = 0.001
    max_inverse_time: float = 99999.9
    min_block_time_s: float = 0.001
    trajectory: bool = False
    verify: bool = True
    verify_rounds: int = 6
    end_overshoot_limit_mm: float | None = None
    #: "response": each loop's own response along the time law (response.py); "series" (or
    #: "maclaurin"): K1..K3 from the series of each G(s) at s = 0 (docs/model.md section 5); "fitted": K1..K3
    #: fitted over the band of an excitation simulated through G(s) (identify.band_fitted_machine)
    tracking_model: str = "response"
    #: analytic contour model: None keeps the machine file's ``contour.model``; "series"
    #: (K1..K3 through the Jacobians) or "two-axis" (Dong's steady circle, xy/xyz machines)
    contour_model: str | None = None
    #: processes for the segments of one program (between rapids and corners each segment is
    #: its own problem) and the parts of a long one; the files written are the same for any
    #: number. "auto": the usable cores for a long toolpath, one for a short one
    #: (:func:`workers.resolve_jobs`)
    jobs: int | str = 1
    #: put the run's wall time (``runtime_s``) and a UTC time stamp into the written summary;
    #: without it, the same inputs and options give byte-identical files
    stamp: bool = False


@dataclass
class Result:
    """Everything a run computed, before it is written (the writers only format this)."""

    toolpath: Toolpath
    machine: Machine
    segments: list
    schedules: list
    blocks: list
    reports: list
    events: list
    summary: dict
    tcp_out: bool
    inverse_time: bool
    #: wall time of each stage [s] (read_fit, schedule_verify, blocks, summary); never written
    timings: dict = None
    #: the processes the run used (``opts.jobs`` resolved); never written
    jobs: int = 1


def _statement_events(tp: Toolpath, st_list) -> list[Event]:
    events = []
    for st in st_list:
        text = st.text.strip()
        if tp.fmt == "apt":
            lines = apt_statement(text)
            events.append(Event("comment", lines[0][1:-1]))
            events.extend(Event("statement", ln) for ln in lines[1:])
        elif text.startswith("(") and text.endswith(")") and text.count("(") == 1:
            events.append(Event("comment", text[1:-1]))
        else:
            events.append(Event("statement", text))
    return events


def build_events(tp: Toolpath, machine: Machine, q_all: np.ndarray, segs: list[Segment],
                 blocks: list[SegmentBlocks], tcp_out: bool, inverse_time: bool,
                 opts: RunOptions) -> tuple[list[Event], int]:
    """NC events in program order: statements, rapids and the feed blocks of every segment.

    Returns the events and the number of blocks whose inverse-time F had to be clamped.
    """
    kin = machine.kinematics
    n = len(tp)
    seg_start = {sg.points.start: k for k, sg in enumerate(segs)}
    owned = np.zeros(n, dtype=bool)
    for sg in segs:
        owned[sg.points.start + 1: sg.points.stop] = True
    stmts_at: dict[int, list] = {}
    for st in tp.statements:
        stmts_at.setdefault(st.index, []).append(st)

    def values(P, q) -> dict:
        if tcp_out:
            v = dict(zip(("X", "Y", "Z"), P))
            v.update(zip(kin.rotary_names, q[3:]))
            return v
        return dict(zip(kin.axis_names, q))

    def table(bl: SegmentBlocks) -> tuple[tuple[str, ...], np.ndarray]:
        """The blocks' axis words: the names and values ``values`` gives each block."""
        if tcp_out:
            rot = tuple(kin.rotary_names[:max(bl.q_end.shape[1] - 3, 0)])
            return ("X", "Y", "Z") + rot, np.column_stack([bl.P_end, bl.q_end[:, 3:3 + len(rot)]])
        names = tuple(kin.axis_names[:bl.q_end.shape[1]])
        return names, bl.q_end[:, :len(names)]

    held = sorted(stmts_at)
    events: list[Event] = []
    clamped = 0
    i = 0
    while i < n:
        events += _statement_events(tp, stmts_at.get(i, ()))
        if not owned[i]:
            events.append(Event("rapid", values=values(tp.P_mm[i], q_all[i])))
        k = seg_start.get(i)
        while k is not None:
            sg, bl = segs[k], blocks[k]
            # an orientation-only move has no tooltip feed: inverse time in any feed mode
            rot = bool(getattr(sg, "rotary", False))
            dt = np.maximum(np.diff(bl.t_edges), 1e-12)
            if inverse_time or rot:
                F = 60.0 / dt
                over = F > opts.max_inverse_time
                clamped += int(over.sum())
                F[over] = opts.max_inverse_time
            else:
                F = np.diff(bl.s_edges) * 60.0 / dt
            names, vals = table(bl)

            def feeds(a: int, b: int) -> Event:
                return Event("feeds", run=FeedRun(names, vals[a:b], F[a:b], True if rot else None))

            # statements standing before a CL point come before the first block of the chord
            # that ends there (all of them, where merging skipped points); owner is sorted
            start, cur = sg.points.start, 0
            top = start + int(bl.owner[-1]) if bl.owner.size else start
            for idx in held[bisect.bisect_right(held, start):bisect.bisect_right(held, top)]:
                b = int(np.searchsorted(bl.owner, idx - start, side="left"))
                if b > cur:
                    events.append(feeds(cur, b))
                    cur = b
                events += _statement_events(tp, stmts_at[idx])
            events.append(feeds(cur, F.size))
            i = sg.points.stop - 1
            k = seg_start.get(i)
        i += 1
    events += _statement_events(tp, stmts_at.get(n, ()))
    return events, clamped


def compute(input_path: str | Path, machine_path: str | Path, opts: RunOptions = RunOptions(),
            workers=None) -> Result:
    """Read, fit, schedule and block a toolpath; nothing is written. ``workers``: the
    ``opts.jobs - 1`` worker processes, already started (:func:`workers.start_workers`; the
    caller shuts them down); else they are started once the input is read and fitted
    (``opts.jobs`` "auto" then counts its points and segments), and shut down here."""
    t0 = time.perf_counter()
    note(f"reading {input_path}")
    tp, machine = load(input_path, machine_path, fmt=opts.fmt, tcp=opts.tcp,
                       start_z_mm=opts.start_z_mm, ignore_words=opts.ignore_words,
                       initial_motion=opts.initial_motion)
    machine = with_contour_model(machine, opts.contour_model)
    machine = with_tracking_model(machine, opts.tracking_model)
    note(f"fitting splines to {len(tp)} points")
    segs = fit_segments(tp, machine, smoothing_mm=opts.smoothing_mm,
                        corner_angle_deg=opts.corner_angle_deg)
    if workers is None:
        opts = replace(opts, jobs=resolve_jobs(opts.jobs, len(tp), len(segs)))
    pool = workers if workers is not None else start_workers(int(opts.jobs))
    done = False
    try:
        res = _compute(t0, tp, machine, segs, opts, pool)
        done = True
        return res
    finally:
        if workers is None:
            # (a failed or interrupted run ends its workers instead of waiting for them)
            stop_workers(pool, now=not done)


def _compute(t0: float, tp: Toolpath, machine: Machine, segs: list, opts: RunOptions, pool) -> Result:
    kin = machine.kinematics
    five = kin.five_axis
    coordinates = opts.coordinates or ("tcp" if tp.tcp and five else "machine")
    tcp_out = coordinates == "tcp" and five
    feed_mode = opts.feed_mode or ("inverse-time" if five else "mm/min")
    inverse_time = five and feed_mode == "inverse-time"
    q_all = machine_axes_all(tp, machine, segs)
    clock = [("read_fit", time.perf_counter())]
    work_s: dict = {}
    prec = opts.nc.axis_precision if opts.nc.axis_precision is not None else (4 if tp.units == "inch" else 3)
    bopts = BlockOptions(opts.feed_tolerance, opts.chord_tolerance_mm, opts.min_block_time_s, tcp_out,
                         10.0 ** -prec * (25.4 if tp.units == "inch" else 1.0))
    scheds, first_sims, planned = schedule_all(tp, machine, segs, opts, simulate=opts.verify, timings=work_s,
                                               bopts=bopts, pool=pool)
    if opts.verify:
        note(f"servo simulation and guarantee loop (up to {opts.verify_rounds} rounds)")
    verified, sims = (guarantee(machine, scheds, opts.verify_rounds, opts.end_overshoot_limit_mm,
                                first_sims=first_sims)
                      if opts.verify else (None, None))
    # the blocks planned with the schedules hold where the guarantee loop left a segment as it
    # was: the same feed, its predictions kept, the same simulation
    kept = [p is not None and p[0] is sc.feed and "_predicted" in vars(sc)
            and (sims is None or sims[k] is first_sims[k]) for k, (sc, p) in enumerate(zip(scheds, planned))]
    del first_sims  # (the guarantee loop's first round: replaced where a round changed a segment)
    for sc in scheds:
        if hasattr(sc, "release_law"):
            sc.release_law()
    clock.append(("schedule_verify", time.perf_counter()))
    note("splitting blocks")
    blocks, reports = [], []
    for k, (sc, sg) in enumerate(zip(scheds, segs)):
        bl, rep = planned[k][1:] if kept[k] else segment_blocks(sc, machine, tp.line[sg.points], bopts,
                                                                sims[k] if sims else None)
        blocks.append(bl)
        reports.append(rep)
    # the simulations' bins are all read: a long program's are hundreds of megabytes, and the
    # NC events and the written files come next
    sims = planned = None
    flip_warnings = _flip_warnings(machine, segs, blocks)
    events, clamped = build_events(tp, machine, q_all, segs, blocks, tcp_out, inverse_time, opts)
    clock.append(("blocks", time.perf_counter()))

    cycle_s = float(sum(sc.duration_s for sc in scheds))
    programmed_s = 0.0
    n_programmed = n_moves = 0
    for sg in segs:
        prog = tp.feed_mm_min[sg.points][1:]
        given = np.isfinite(prog) & (prog > 0)
        n_programmed, n_moves = n_programmed + int(given.sum()), n_moves + given.size
        prog = np.where(given, prog, machine.tangential.vmax * 60.0)
        programmed_s += float(np.sum(np.diff(sg.path.s_cl_mm) / (prog / 60.0)))
    # an orientation-only move has no tooltip length for a feed to time: it counts at its own
    # (rotary-limited) duration in the reference too
    programmed_s += float(sum(sc.duration_s for sc in scheds if getattr(sc, "rotary", False)))
    # what cycle_time_programmed_s is the time of: moves without a programmed feed count at
    # the tangential feed limit
    reference = ("programmed_feed" if n_programmed == n_moves else
                 "tangential_limit" if n_programmed == 0 else "programmed_feed_else_tangential_limit")
    fam: dict[str, float] = {}
    for rep in reports:
        for name, v in rep["family_max"].items():
            family = name if "." not in name or name.startswith("tangential") else "axis." + name.split(".")[1]
            fam[family] = max(fam.get(family, 0.0), v)
    n_blocks = sum(bl.s_edges.size - 1 for bl in blocks)
    summary = {
        "input": str(tp.source), "machine": str(machine.source), "feedopt_version": __version__,
        "schedule": opts.schedule, "cycle_time_s": cycle_s, "cycle_time_programmed_s": programmed_s,
        "cycle_time_reference": reference,
        "saving": 1.0 - cycle_s / programmed_s if programmed_s > 0 else 0.0,
        "length_mm": float(sum(s.path.length_mm for s in segs)),
        "blocks": n_blocks, "blocks_cl": int(sum(bl.blocks_before for bl in blocks)),
        "inverse_time_clamped": clamped,
        "segments": len(tp.segments()), "spans": len(segs),
        "feed_mode": "G93" if inverse_time else "G94", "coordinates": "tcp" if tcp_out else "machine",
        "fit_deviation_mm": max(sg.deviation_mm for sg in segs),
        "predicted": {
            "max_contour_position_mm": max(float(r["contour_position_um"].max()) for r in reports) / 1000,
            "max_contour_orientation_rad": max(float(r["contour_orientation_mrad"].max()) for r in reports) / 1000,
            "max_ratio": fam,
        },
        "warnings": list(machine.warnings) + list(tp.warnings) + fit_warnings(segs, machine)
        + flip_warnings
        + ([f"{clamped} blocks had their inverse-time F clamped to {opts.max_inverse_time:g} 1/min"]
           if clamped else []),
    }
    if verified is not None:
        summary["verified"] = verified
        pred = summary["predicted"]
        for key, lim, unit, scale in (("max_contour_position_mm", machine.contour_position_mm, "um", 1000),
                                      ("max_contour_orientation_rad", machine.contour_orientation_rad, "mrad", 1000)):
            if pred[key] > lim * (1 + 1e-6) and verified[key] <= lim * (1 + 1e-9):
                # the guarantee loop relaxed a pessimistic analytic model where the loops were
                # found within the limit: say so rather than show a figure over a limit bare
                summary["warnings"].append(
                    f"the analytic model predicts {pred[key] * scale:.2f} {unit}, above the "
                    f"{lim * scale:g} {unit} limit, where the servo simulation finds "
                    f"{verified[key] * scale:.2f} {unit}: the guarantee loop relaxed the model's "
                    "limit there (blocks.csv has both figures per block)")
        if not verified["ok"]:
            summary["warnings"].append(
                f"the servo simulation still exceeds a limit after {verified['rounds']} rounds of the "
                f"guarantee loop (contour {verified['max_contour_position_mm'] * 1000:.2f} um, "
                f"drive ratio {verified['max_drive_ratio']:.3f}); see summary.verified")
    rot = [(sg, sc) for sg, sc in zip(segs, scheds) if getattr(sc, "rotary", False)]
    if rot:
        summary["rotary_moves"] = [{
            "lines": [int(tp.line[sg.points.start + 1]), int(tp.line[sg.points.stop - 1])],
            "angle_deg": math.degrees(sg.arc.length_mm), "duration_s": sc.duration_s,
            "limits_rad": {"velocity": sc.limits[0], "acceleration": sc.limits[1], "jerk": sc.limits[2]},
            "rotary_limit": sc.binding, "slowed_for_contour": sc.slowed} for sg, sc in rot]
    summary["contour_model"] = machine.contour_model
    summary["tracking"] = {"model": opts.tracking_model,
                           "K": {a.name: list(a.K) for a in machine.axes}}
    summary["options"] = _options_dict(opts)
    summary["runtime_s"] = time.perf_counter() - t0
    marks = [("start", t0)] + clock + [("summary", time.perf_counter())]
    timings = {name: b - a for (_, a), (name, b) in zip(marks[:-1], marks[1:])}
    # (with --jobs these three are the processes' seconds, summed)
    timings.update(work_s)
    return Result(tp, machine, segs, scheds, blocks, reports, events, summary, tcp_out, inverse_time, timings,
                  jobs=int(opts.jobs))


def run(input_path: str | Path, machine_path: str | Path, outdir: str | Path,
        opts: RunOptions = RunOptions(), stem: str | None = None, workers=None) -> dict:
    """Schedule a toolpath and write ``<stem>.nc``, ``<stem>.blocks.csv``, ``<stem>.summary.json``
    (and ``<stem>.traj.csv`` with ``opts.trajectory``). Everything is computed before anything
    is written, and each file is written atomically. Returns the summary dict (with
    ``runtime_s`` always; the written summary has it only with ``opts.stamp``). ``workers``:
    as for :func:`compute`."""
    res = compute(input_path, machine_path, opts, workers)
    res.summary["content_hash"] = content_hash(input_path, machine_path, opts)
    note(f"writing {outdir}")
    return write_outputs(res, Path(outdir), stem or Path(input_path).stem, opts)


def content_hash(input_path: str | Path, machine_path: str | Path, opts: RunOptions) -> str:
    """SHA-256 over the input's and the machine file's bytes, the options and the version:
    equal hashes mean a rerun would write the same files (batch skips such files)."""
    import hashlib
    from dataclasses import replace

    h = hashlib.sha256()
    for label, path in (("input", input_path), ("machine", machine_path)):
        try:
            data = Path(path).read_bytes()
        except FileNotFoundError:
            raise InputError(str(path), None, f"no such {label} file") from None
        except OSError as exc:
            raise InputError(str(path), None, f"cannot read {label} file: {exc.strerror}") from None
        h.update(f"{label}:{len(data)}:".encode())
        h.update(data)
    h.update(json.dumps(_options_dict(replace(opts, stamp=False)), sort_keys=True, default=str).encode())
    h.update(f"feedopt {__version__}".encode())
    return "sha256:" + h.hexdigest()


def _options_dict(opts: RunOptions) -> dict:
    from dataclasses import asdict

    d = asdict(opts)
    d.pop("jobs", None)  # how many workers ran it changes nothing written
    if d.get("initial_motion") is None:
        # absent unless given, so summaries (and content hashes) from before the option stay valid
        d.pop("initial_motion", None)
    return d


def _options_from(d: dict) -> RunOptions:
    d = dict(d or {})
    nc = NcOptions(**d.pop("nc", {}))
    known = RunOptions.__dataclass_fields__
    return RunOptions(nc=nc, **{k: v for k, v in d.items() if k in known})


def summary_paths(summary: dict, summary_path: str | Path) -> tuple[str, str]:
    """The input and machine files a summary was made from, as found from any directory: the
    absolute paths it records (``input_abs``, ``machine_abs``), else the paths as given, taken
    from the current directory and then from the summary's own."""
    here = Path(summary_path).parent
    found = []
    for key in ("input", "machine"):
        given = Path(summary[key])
        tries = [Path(summary[f"{key}_abs"])] if summary.get(f"{key}_abs") else []
        tries += [given] + ([] if given.is_absolute() else [here / given])
        hit = next((t for t in tries if t.is_file()), None)
        if hit is None:
            raise InputError(str(summary_path), None, f"its {key} file {tries[0]} is gone"
                             + (f" (nor is it at {', '.join(map(str, tries[1:]))})" if tries[1:] else ""))
        found.append(str(hit))
    return found[0], found[1]


def check_same_machine_layout(run_machine: Machine, other: Machine, other_path: str | Path,
                              summary_path: str | Path) -> None:
    """Refuse to verify a program on a machine with other kinematics or other axes: its axis
    words would mean other motions there, so any verdict would be about another program."""
    a, b = run_machine.kinematics.kind, other.kinematics.kind
    if a != b or tuple(run_machine.axis_names) != tuple(other.axis_names):
        raise InputError(str(other_path), None,
                         f"kinematics {b} with axes {' '.join(other.axis_names)}, but the program of "
                         f"{summary_path} was made for {a} with axes {' '.join(run_machine.axis_names)}: "
                         "verify against a machine file of the same kinematics and axes")


def verify_run(summary_path: str | Path, machine_path: str | Path | None = None,
               end_overshoot_limit_mm: float | None = None) -> dict:
    """Re-create a run's schedule from its summary and simulate it; nothing is written.

    ``machine_path`` verifies against another machine file (say, a better servo model of
    the same machine) than the one the schedule was made for; it must have the same
    kinematics and axis names. Returns the summary with ``verified`` replaced by the new
    figures (the caller decides where they go: feedopt verify writes its own report).
    """
    from .verify import verify_schedules

    p = Path(summary_path)
    try:
        summary = json.loads(p.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise InputError(str(p), None, "no such summary file") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise InputError(str(p), None, f"not a feedopt summary: {exc}") from None
    if not isinstance(summary, dict):
        raise InputError(str(p), None, "not a feedopt summary: not a JSON object")
    for key in ("input", "machine"):
        if key not in summary:
            raise InputError(str(p), None, f"not a feedopt summary: no {key!r}")
    input_path, run_machine_path = summary_paths(summary, p)
    opts = _options_from(summary.get("options"))
    stored = summary.get("content_hash")
    if stored and content_hash(input_path, run_machine_path, opts) != stored:
        raise InputError(str(p), None, f"{input_path} or {run_machine_path} changed since this "
                         "summary was written: run feedopt run again")
    other = None
    if machine_path:
        other = load_machine(machine_path)
        check_same_machine_layout(load_machine(run_machine_path), other, machine_path, p)
    # The same inputs and options give the same schedule: the one the program was written from
    # (with its guarantee rounds, if it had them).
    res = compute(input_path, run_machine_path, opts)
    if abs(res.summary["cycle_time_s"] - summary.get("cycle_time_s", res.summary["cycle_time_s"])) > 1e-9 * max(
            1.0, res.summary["cycle_time_s"]):
        raise InputError(str(p), None, "the schedule re-created from this summary differs from the one it "
                         "describes (another feedopt version?): run feedopt run again")
    machine = other if other is not None else res.machine
    limit = end_overshoot_limit_mm if end_overshoot_limit_mm is not None else opts.end_overshoot_limit_mm
    ver = verify_schedules(machine, res.schedules, limit)
    blocks = []
    n = 0
    for sc, bl, sim in zip(res.schedules, res.blocks, ver.sims):
        worst, ori = block_maxima(bl.t_edges, sim)
        for b in range(worst.size):
            blocks.append((n + b + 1, int(bl.lines[b]), float(worst[b]), float(ori[b])))
        n += worst.size
    verified = dict(ver.summary)
    verified["machine"] = str(machine.source)
    verified["machine_abs"] = str(Path(machine.source).resolve())
    verified["rounds"] = summary.get("verified", {}).get("rounds", 0)
    verified["blocks_over_limit"] = [
        {"block": b, "source_line": ln, "contour_position_mm": c, "contour_orientation_rad": o}
        for b, ln, c, o in blocks if c > machine.contour_position_mm or o > machine.contour_orientation_rad]
    verified["worst_blocks"] = [
        {"block": b, "source_line": ln, "contour_position_mm": c, "contour_orientation_rad": o}
        for b, ln, c, o in sorted(blocks, key=lambda r: -r[2])[:10]]
    summary["verified"] = verified
    return summary
