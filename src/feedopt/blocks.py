"""NC blocks of a scheduled segment: CL points, split where the feed or the chord needs it,
merged where a block would be shorter than the control can run; plus each block's report.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .machine import Machine
from .schedule import Schedule

_REFINE_ROUNDS = 14
_FRACTIONS = np.array([0.25, 0.5, 0.75])


@dataclass(frozen=True)
class BlockOptions:
    """How segments become blocks (the CLI's --feed-tolerance, --chord-tolerance, ...)."""

    feed_tolerance: float = 0.02
    chord_tolerance_mm: float = 0.001
    min_block_time_s: float = 0.001
    tcp: bool = False
    min_length_mm: float = 0.002


@dataclass(frozen=True)
class SegmentBlocks:
    """Blocks of one segment: edges in s, their times, source lines and end-point axes."""

    s_edges: np.ndarray
    t_edges: np.ndarray
    lines: np.ndarray
    q_end: np.ndarray
    P_end: np.ndarray
    cl_end: np.ndarray
    blocks_before: int
    owner: np.ndarray


def _axes_at(sched: Schedule, machine: Machine, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Machine axes and tooltip at any s (in any order): the rotary turn of C is unwrapped
    along the path, so s is sorted first and the result handed back in the order asked."""
    path = sched.segment.path
    su, back = np.unique(s, return_inverse=True)
    P = path.point(su)
    q = machine.kinematics.inverse(P, path.axis(su), c_start=sched.segment.c_start).q
    return q[back], P[back]


def _chord_error(sched: Schedule, machine: Machine, s0, s1, q0, q1, P0, P1, tcp: bool) -> np.ndarray:
    """Largest distance between the linearly interpolated block and the spline, per block."""
    path = sched.segment.path
    lam = _FRACTIONS
    s = (s0[:, None] + (s1 - s0)[:, None] * lam).ravel()
    P_ref = path.point(s).reshape(s0.size, lam.size, 3)
    if tcp or not machine.kinematics.five_axis:
        P_lin = P0[:, None, :] + lam[None, :, None] * (P1 - P0)[:, None, :]
    else:
        q_lin = (q0[:, None, :] + lam[None, :, None] * (q1 - q0)[:, None, :]).reshape(-1, q0.shape[1])
        P_lin = machine.kinematics.forward(q_lin)[0].reshape(s0.size, lam.size, 3)
    return np.linalg.norm(P_lin - P_ref, axis=-1).max(axis=1)


def split_edges(cl: np.ndarray, needs_split, time_at, duration_s: float, min_block_time_s: float
                ) -> tuple[np.ndarray, np.ndarray]:
    """Block edges in a segment's parameter (arc length, or the tool-axis angle of a rotary
    move) and their times: the CL chords, halved while ``needs_split(s0, s1)`` says so (at
    most _REFINE_ROUNDS times, never below twice ``min_block_time_s``), then merged so that no
    block lasts less than ``min_block_time_s``."""
    s0, s1 = cl[:-1].copy(), cl[1:].copy()
    added = []
    for _ in range(_REFINE_ROUNDS):
        if not s0.size:
            break
        # A block is not split below what the control can run.
        bad = needs_split(s0, s1) & (time_at(s1) - time_at(s0) > 2 * min_block_time_s)
        s0, s1 = s0[bad], s1[bad]
        mid = 0.5 * (s0 + s1)
        added.append(mid)
        s0, s1 = np.concatenate([s0, mid]), np.concatenate([mid, s1])
    edges = np.unique(np.concatenate([cl] + added))
    t = time_at(edges)
    t[0], t[-1] = 0.0, duration_s
    keep = _merge_short(t, min_block_time_s)
    return edges[keep], t[keep]


def plan_blocks(sched: Schedule, machine: Machine, cl_lines: np.ndarray, opts: BlockOptions
                ) -> SegmentBlocks:
    """Blocks of a segment: CL chords, split by bisection where the feed varies by more than
    ``feed_tolerance`` or the linear move leaves the spline by more than the chord tolerance,
    then merged so that no block lasts less than ``min_block_time_s``."""
    path = sched.segment.path
    cl = path.s_cl_mm
    n_before = cl.size - 1
    probe = np.linspace(0.0, 1.0, 9)

    def needs_split(s0, s1):
        f = sched.feed_at((s0[:, None] + (s1 - s0)[:, None] * probe).ravel()).reshape(s0.size, probe.size)
        fmax = f.max(axis=1)
        bad = (fmax - f.min(axis=1)) > opts.feed_tolerance * np.maximum(fmax, 1e-9)
        if opts.chord_tolerance_mm > 0:
            q, P = _axes_at(sched, machine, np.concatenate([s0, s1]))
            m = s0.size
            bad |= _chord_error(sched, machine, s0, s1, q[:m], q[m:], P[:m], P[m:], opts.tcp) \
                > opts.chord_tolerance_mm
        # nor below what the program can express
        return bad & ((s1 - s0) > 2 * opts.min_length_mm)

    edges, t = split_edges(cl, needs_split, sched.time_at, sched.duration_s, opts.min_block_time_s)
    cl_idx = np.searchsorted(path.s_cl_mm, edges, side="left")
    is_cl = np.isclose(path.s_cl_mm[np.clip(cl_idx, 0, path.s_cl_mm.size - 1)], edges, rtol=0, atol=1e-12)
    # The source line of a block is that of the CL point that ends its CL chord.
    owner = np.clip(np.searchsorted(path.s_cl_mm, edges[1:] - 1e-12, side="left"), 1, cl_lines.size - 1)
    q, P = _axes_at(sched, machine, edges)
    return SegmentBlocks(edges, t, cl_lines[owner], q[1:], P[1:], is_cl[1:], n_before, owner)


def _merge_short(t: np.ndarray, min_dt: float) -> np.ndarray:
    """Edges to keep so that every block lasts at least ``min_dt`` (first and last kept)."""
    keep = np.ones(t.size, dtype=bool)
    if min_dt <= 0 or t.size <= 2:
        return keep
    last = t[0]
    for i in range(1, t.size - 1):
        # drop an edge that would end a block shorter than min_dt (the next block absorbs it)
        if t[i] - last < min_dt:
            keep[i] = False
        else:
            last = t[i]
    # the final block may still be short: then drop the last interior edge kept
    kept = np.flatnonzero(keep)
    if kept.size > 2 and t[-1] - t[kept[-2]] < min_dt:
        keep[kept[-2]] = False
    return keep


def block_report(sched: Schedule, blocks: SegmentBlocks) -> dict:
    """Per-block predictions from the evaluation grid: feeds, contour errors, drive ratios."""
    s_edges = blocks.s_edges
    nb = s_edges.size - 1
    probe = np.linspace(0.0, 1.0, 9)
    s0, s1 = s_edges[:-1], s_edges[1:]
    f = sched.feed_at((s0[:, None] + (s1 - s0)[:, None] * probe).ravel()).reshape(nb, probe.size) * 60
    preds = sched.predictions()
    gs = sched.problem.geom.s
    idx = np.clip(np.searchsorted(s_edges, gs, side="right") - 1, 0, nb - 1)

    def per_block(v):
        out = np.zeros(nb)
        np.maximum.at(out, idx, v)
        # grid points on an edge count for both blocks
        on = np.isin(gs, s_edges[1:-1])
        np.maximum.at(out, np.maximum(idx[on] - 1, 0), v[on])
        return out

    m = sched.problem.machine
    geom = sched.problem.geom
    rep = {"feed_start": f[:, 0], "feed_min": f.min(axis=1), "feed_max": f.max(axis=1), "feed_end": f[:, -1]}
    # ratios are against the limits the optimizer used (locally relaxed or tightened by the
    # guarantee loop); the model's own figures multiply those factors back in
    rep["contour_position_um"] = per_block(preds.get("contour_position", np.zeros_like(gs))
                                           * geom.scale_position * m.contour_position_mm * 1000)
    if "contour_orientation" in preds:
        rep["contour_orientation_mrad"] = per_block(preds["contour_orientation"] * geom.scale_orientation
                                                    * m.contour_orientation_rad * 1000)
    else:
        rep["contour_orientation_mrad"] = np.zeros(nb)
    for kind in ("velocity", "acceleration", "jerk"):
        names = [f"{a.name}.{kind}" for a in m.axes]
        rep[f"axis_{kind}_ratio"] = per_block(np.max(np.column_stack([preds[n] for n in names]), axis=1))
    names = list(preds)
    stack = np.column_stack([per_block(preds[n]) for n in names])
    rep["binding"] = np.array(names)[np.argmax(stack, axis=1)]
    rep["family_max"] = {n: float(preds[n].max()) for n in names}
    return rep
