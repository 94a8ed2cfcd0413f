"""Every segment of a program scheduled on its own, from rest to rest: optimised, first
simulated and blocked, in this process and, with ``--jobs``, in worker processes beside it.
"""
from __future__ import annotations

import time

import numpy as np

from .blocks import BlockOptions, SegmentBlocks, block_report, plan_blocks
from .machine import Machine
from .progress import note
from .schedule import Schedule, schedule_segment
from .toolpath import Toolpath
from .verify import block_maxima
from .workers import lend, lent, start_workers, worker_env

# (``opts`` is a pipeline.RunOptions and ``sg`` a pipeline.Segment: the pipeline imports this
# module, which reads their fields alone)


def _schedule_one(sg, machine: Machine, prog: np.ndarray, lines: np.ndarray, opts,
                  simulate: bool = False, bopts: BlockOptions | None = None):
    """One segment's schedule (and, with ``simulate``, its first simulation): the unit of work
    of ``--jobs``, a plain function of picklable arguments. Also returns the seconds each
    part took, and with ``bopts`` the segment's blocks and their report as planned for this
    feed and simulation (None for an orientation-only move): ``(feed, blocks, report)``."""
    t0 = time.perf_counter()
    if getattr(sg, "rotary", False):
        from .rotary import schedule_rotary

        sc = schedule_rotary(sg, machine)
    else:
        def line_of(s):
            k = int(np.clip(np.searchsorted(sg.path.s_cl_mm, s), 0, lines.size - 1))
            return int(lines[k])

        sc = schedule_segment(sg, machine, prog, optimized=opts.schedule == "optimized",
                              spacing_mm=opts.knot_spacing_mm, use_programmed=not opts.ignore_programmed_feed,
                              line_of=line_of)
    if getattr(sc, "problem", None) is not None:
        # (the verification and the block reports both read them: made where the schedule is)
        sc.predictions()
        # what they read besides is the grid alone: a long segment's geometry is made again
        # only if a round of the guarantee loop repairs the segment
        sc.problem.compact()
    t1 = time.perf_counter()
    sim = ahead = None
    blocks_here = bopts is not None and not getattr(sc, "rotary", False)
    if simulate:
        from .verify import simulate_schedule

        helpers = lent()
        if blocks_here and sc.feed is not None and helpers is not None:
            # the blocks follow from the feed alone: a lent worker plans them while this process
            # simulates (the simulation's chunks go to it as well, and wait in turn)
            ahead = helpers[0].submit(_plan_ahead, sc.segment, sc.feed, sc.period_s, machine, lines, bopts)
        sim = simulate_schedule(machine, sc)
        if hasattr(sc, "release_law"):
            sc.release_law()  # (not worth its bytes through a pipe, nor its memory until asked for)
    t2 = time.perf_counter()
    planned = None
    if blocks_here:
        # (the blocks too are the segment's alone: planned where it is, kept where the guarantee
        # loop leaves the segment as it was)
        planned = (sc.feed, *segment_blocks(sc, machine, lines, bopts, sim,
                                            blocks=ahead.result() if ahead is not None else None))
    return sc, sim, (t1 - t0, t2 - t1, time.perf_counter() - t2), planned


def _plan_ahead(segment, feed, period_s: float, machine: Machine, lines: np.ndarray, bopts: BlockOptions
                ) -> SegmentBlocks:
    """:func:`blocks.plan_blocks` of an optimised feed (a task for a worker: the schedule's
    segment and feed, without its problem)."""
    return plan_blocks(Schedule(segment, None, None, feed=feed, period_s=period_s), machine, lines, bopts)


def segment_blocks(sc, machine: Machine, lines: np.ndarray, bopts: BlockOptions, sim=None,
                   blocks: SegmentBlocks | None = None) -> tuple[SegmentBlocks, dict]:
    """A schedule's NC blocks (``blocks``: planned already) and their report (an
    orientation-only move's too), with the simulation's own per-block maxima beside the
    model's (NaN: not verified)."""
    if getattr(sc, "rotary", False):
        from .rotary import plan_rotary_blocks, rotary_report

        bl = plan_rotary_blocks(sc, machine, lines, bopts)
        rep = rotary_report(sc, bl, machine)
    else:
        bl = plan_blocks(sc, machine, lines, bopts) if blocks is None else blocks
        rep = block_report(sc, bl)
    pos, ori = block_maxima(bl.t_edges, sim) if sim is not None else (np.full(bl.t_edges.size - 1, np.nan),) * 2
    rep["sim_contour_position_um"], rep["sim_contour_orientation_mrad"] = pos * 1000, ori * 1000
    return bl, rep


#: segments a worker process holds: the one it runs and one waiting (so that it does not idle
#: while this process, which runs segments too, is busy with one)
_AHEAD = 2


def _schedule_parallel(work: list, machine: Machine, opts, simulate: bool, jobs: int,
                       bopts: BlockOptions | None = None, pool=None) -> list:
    """:func:`_schedule_one` of every work item on ``jobs`` processes: ``jobs - 1`` workers (of
    ``pool``, or started here) and this one, each worker holding up to _AHEAD. All take the
    longest segment left first, so that the last to finish are short ones; but this process
    begins with the shortest (it starts at once, while the workers still import)."""
    import concurrent.futures as cf
    import contextlib

    order = sorted(range(len(work)), key=lambda k: -getattr(work[k][0].path, "length_mm", 0.0))
    todo = list(order)  # longest first
    out = [None] * len(work)
    done = 0
    with (contextlib.nullcontext(pool) if pool is not None else start_workers(jobs)) as ex:
        inflight: dict = {}

        def top_up():
            # a segment waiting behind a worker's is one this process could have begun: only
            # while more segments are left than workers does each worker hold one in waiting
            while todo and len(inflight) < (jobs - 1) * (_AHEAD if len(todo) > jobs - 1 else 1):
                k = todo.pop(0)
                inflight[ex.submit(_schedule_one, work[k][0], machine, work[k][1], work[k][2], opts, simulate,
                                   bopts)] = k

        def collect(futures):
            nonlocal done
            for f in futures:
                out[inflight.pop(f)] = f.result()
                done += 1
                note(f"scheduling segments: {done} of {len(work)} done ({jobs} processes)", done, len(work))

        note(f"scheduling segment 1 of {len(work)} ({jobs} processes)", 0, len(work))
        try:
            top_up()
            first = True
            while todo or inflight:
                if todo:
                    # (the public LinuxCNC boat, 67 segments: taking the shortest every time
                    # left this process idle for 4.4 s at the end while a worker finished a
                    # long one)
                    k = todo.pop() if first else todo.pop(0)
                    first = False
                    # this process's last segment may use the workers that have no segment left
                    idle = jobs - 1 - sum(not f.done() for f in inflight) if not todo else 0
                    with lend(ex, idle):
                        out[k] = _schedule_one(work[k][0], machine, work[k][1], work[k][2], opts, simulate, bopts)
                    done += 1
                    note(f"scheduling segments: {done} of {len(work)} done ({jobs} processes)", done, len(work))
                    collect([f for f in inflight if f.done()])
                else:
                    collect(cf.wait(inflight, return_when=cf.FIRST_COMPLETED).done)
                top_up()
        except BaseException:
            for f in inflight:
                f.cancel()
            raise
    return out


def schedule_all(tp: Toolpath, machine: Machine, segs: list, opts,
                 simulate: bool = False, timings: dict | None = None, bopts: BlockOptions | None = None,
                 pool=None) -> tuple[list[Schedule], list | None, list]:
    """Schedule every cutting segment on its own, from rest to rest; with ``simulate`` also
    simulate each (the guarantee loop's first round), and with ``bopts`` plan its blocks (see
    :func:`_schedule_one`; the third list). With ``opts.jobs`` > 1 the segments run in that
    many processes; each segment is computed as it would be alone, so the result does not
    depend on the number of processes (``pool``: workers already started, :func:`start_workers`)."""
    work = [(sg, tp.feed_mm_min[sg.points][1:], tp.line[sg.points]) for sg in segs]
    jobs = min(max(1, int(opts.jobs)), len(work))
    if jobs <= 1:
        out = []
        # (a program of one segment lends it the workers that ``--jobs`` started)
        with lend(pool, int(opts.jobs) - 1):
            for k, (sg, prog, lines) in enumerate(work):
                note(f"scheduling segment {k + 1} of {len(work)}", k, len(work))
                out.append(_schedule_one(sg, machine, prog, lines, opts, simulate, bopts))
    else:
        worker_env(jobs)
        out = _schedule_parallel(work, machine, opts, simulate, jobs, bopts, pool)
    if timings is not None:
        timings["optimize"] = float(sum(t[0] for _, _, t, _ in out))
        timings["simulate"] = float(sum(t[1] for _, _, t, _ in out))
        timings["plan_blocks"] = float(sum(t[2] for _, _, t, _ in out))
    scheds = [sc for sc, _, _, _ in out]
    return scheds, ([sim for _, sim, _, _ in out] if simulate else None), [p for *_, p in out]
