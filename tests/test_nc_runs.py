"""The NC writer's runs of feed blocks (io.nc.FeedRun) against one event per block, the
writer's own per-block path, on hand-made edge cases and on a real run with statements."""
import re
from pathlib import Path

import numpy as np
import pytest

from feedopt.io.nc import Event, FeedRun, NcOptions, format_program
from feedopt.pipeline import RunOptions, _statement_events, compute

ROOT = Path(__file__).resolve().parents[1]


def _per_block(events):
    """Each run as one "feed" event per block, as the writer's per-block path takes them."""
    out = []
    for ev in events:
        if ev.kind != "feeds":
            out.append(ev)
            continue
        r = ev.run
        out += [Event("feed", values=dict(zip(r.names, row)), feed=f, inverse_time=r.inverse_time)
                for row, f in zip(r.values, r.feed)]
    return out


def _cases():
    rng = np.random.default_rng(7)
    names = ("X", "Y", "Z", "A", "C")
    # values that round to -0 (also -0.0 itself), that round to the previous block's word on
    # every axis (the block still needs one word), and ordinary ones
    edge = np.array([[0.0, -0.0, -0.0004, 1e-9, 0.0],
                     [0.0, -0.0, -0.0004, 2e-9, 0.0],
                     [-0.0004, 0.0004, 0.0, -0.0, 1e-5],
                     [12.3456, -12.3454, 0.5, -0.5, 3.0]])
    rand = np.round(rng.normal(0, 20, (300, 5)), rng.integers(1, 5))
    rand[rng.random((300, 5)) < 0.4] = 0.0
    rand[50:60] = rand[49]       # ten blocks that repeat the last one
    return names, [edge, rand, rand[::-1].copy()]


@pytest.mark.parametrize("inch", [False, True])
@pytest.mark.parametrize("inverse_time", [False, True])
@pytest.mark.parametrize("opts", [NcOptions(), NcOptions(axis_precision=1, feed_precision=0, line_numbers=True)])
def test_a_run_of_blocks_writes_what_one_event_per_block_writes(inch, inverse_time, opts):
    names, tables = _cases()
    events = [Event("rapid", values={"X": 0.0, "Y": 0.0, "Z": 5.0})]
    for k, tab in enumerate(tables):
        feed = np.abs(np.sin(np.arange(len(tab)) + k)) * 3000 + 1e-4
        # a run in the program's mode, one in G93 of its own, then a passed-through move
        # (everything restated after it) and a run split by a statement
        events.append(Event("feeds", run=FeedRun(names, tab, feed)))
        events.append(Event("feeds", run=FeedRun(names, tab[:3], feed[:3], True)))
        events.append(Event("statement", "G91 G28 Z0" if k == 1 else "M8"))
        events.append(Event("feeds", run=FeedRun(names[:3], tab[:, :3], feed)))
        events.append(Event("feeds", run=FeedRun(names, tab[:0], feed[:0])))  # empty: nothing
        events.append(Event("comment", f"pass {k}"))
    want = format_program(_per_block(events), ["h"], opts, ("A", "C"), inverse_time, inch)
    got = format_program(events, ["h"], opts, ("A", "C"), inverse_time, inch)
    assert got == want
    # no word says -0 (the edge rows have them)
    assert not re.search(r"[A-Z]-0\.?0*(?= |$)", got, re.M) and len(got.splitlines()) > 600


def _reference_events(tp, machine, q_all, segs, blocks, tcp_out, inverse_time, opts):
    """build_events block by block, one event each (what it made before runs)."""
    kin = machine.kinematics
    n = len(tp)
    seg_start = {sg.points.start: k for k, sg in enumerate(segs)}
    owned = np.zeros(n, dtype=bool)
    for sg in segs:
        owned[sg.points.start + 1: sg.points.stop] = True
    stmts_at = {}
    for st in tp.statements:
        stmts_at.setdefault(st.index, []).append(st)

    def values(P, q):
        if tcp_out:
            v = dict(zip(("X", "Y", "Z"), P))
            v.update(zip(kin.rotary_names, q[3:]))
            return v
        return dict(zip(kin.axis_names, q))

    events, clamped, i = [], 0, 0
    while i < n:
        events += _statement_events(tp, stmts_at.get(i, ()))
        if not owned[i]:
            events.append(Event("rapid", values=values(tp.P_mm[i], q_all[i])))
        k = seg_start.get(i)
        while k is not None:
            sg, bl = segs[k], blocks[k]
            chord = 0
            for b in range(bl.s_edges.size - 1):
                if bl.owner[b] != chord:
                    for j in range(chord + 1, int(bl.owner[b]) + 1):
                        events += _statement_events(tp, stmts_at.get(sg.points.start + j, ()))
                    chord = int(bl.owner[b])
                dt = float(bl.t_edges[b + 1] - bl.t_edges[b])
                length = float(bl.s_edges[b + 1] - bl.s_edges[b])
                rot = bool(getattr(sg, "rotary", False))
                if inverse_time or rot:
                    F = 60.0 / max(dt, 1e-12)
                    if F > opts.max_inverse_time:
                        F, clamped = opts.max_inverse_time, clamped + 1
                else:
                    F = length * 60.0 / max(dt, 1e-12)
                events.append(Event("feed", values=values(bl.P_end[b], bl.q_end[b]), feed=F,
                                    inverse_time=True if rot else None))
            i = sg.points.stop - 1
            k = seg_start.get(i)
        i += 1
    events += _statement_events(tp, stmts_at.get(n, ()))
    return events, clamped


@pytest.mark.parametrize("run_opts", [RunOptions(jobs=1), RunOptions(jobs=1, coordinates="tcp", max_inverse_time=2000.0)])
def test_the_events_of_a_run_with_statements_between_its_moves(tmp_path, monkeypatch, run_opts):
    import feedopt.pipeline as pipeline

    lines = (ROOT / "samples" / "ac5_blade.ngc").read_text().splitlines()
    # statements between cutting moves: one, two in a row, and one before the last move
    for at, text in ((40, "M9"), (25, "(second half)"), (25, "M8"), (14, "(start)"), (len(lines) - 3, "M7")):
        lines.insert(at, text)
    src = tmp_path / "blade.ngc"
    src.write_text("\n".join(lines) + "\n")
    seen = {}
    real = pipeline.build_events

    def spy(*args):
        seen["args"] = args
        return real(*args)

    monkeypatch.setattr(pipeline, "build_events", spy)
    res = compute(src, ROOT / "configs" / "thesis-5axis-ac.yaml", run_opts)
    want, clamped = _reference_events(*seen["args"])
    assert res.summary["inverse_time_clamped"] == clamped
    assert (clamped > 0) == (run_opts.max_inverse_time < 99999)
    assert sum(ev.kind == "feeds" for ev in res.events) >= 5   # split at the statements
    rot = res.machine.kinematics.rotary_names
    for inch in (False, True):
        assert (format_program(res.events, [], NcOptions(), rot, res.inverse_time, inch)
                == format_program(want, [], NcOptions(), rot, res.inverse_time, inch))
