"""NC program writer: feed-scheduled blocks in ISO/Fanuc/LinuxCNC G-code, passed-through statements.

Input is a list of events (statements, rapids, feed blocks) built by the pipeline; output text.
"""
from __future__ import annotations

import re
from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class NcOptions:
    """Formatting choices shared by every post (FreeCAD's post-processors use the same set)."""

    axis_precision: int | None = None   # default 3 decimals for mm, 4 for inch
    feed_precision: int | None = None
    line_numbers: bool = False
    header: bool = True
    comments: bool = True
    #: "input": keep the input's own program end (M2/M30), M30 when it has none (APT FINI
    #: is M30); "M30" or "M2": that end instead; "none": no program end
    program_end: str = "input"


#: choices of ``--program-end``
PROGRAM_ENDS = ("input", "M30", "M2", "none")


@dataclass
class Event:
    """One output item: ``kind`` is "statement", "comment", "rapid" or "feed".

    For moves ``values`` holds the axis words (name -> value in mm or rad) and ``feed`` the F
    value (1/min in inverse-time mode, mm/min otherwise).
    """

    kind: str
    text: str = ""
    values: dict = field(default_factory=dict)
    feed: float | None = None
    #: a feed block's own feed mode: True writes it in G93 whatever the program's mode (an
    #: orientation-only move has no tooltip feed); None follows the program's
    inverse_time: bool | None = None
    #: kind "feeds": a run of feed blocks (:class:`FeedRun`) in place of ``values`` and ``feed``
    run: "FeedRun | None" = None


@dataclass(frozen=True)
class FeedRun:
    """Consecutive feed blocks as arrays, a row per block: written exactly as the same blocks
    given one "feed" :class:`Event` each, without making a Python object per block."""

    names: tuple[str, ...]
    #: (blocks, len(names)) axis values in mm or rad
    values: np.ndarray
    #: (blocks,) F as for :attr:`Event.feed`
    feed: np.ndarray
    inverse_time: bool | None = None


_APT_MAP = (
    (re.compile(r"^SPINDL\s*/\s*([\d.]+)\s*,\s*RPM\s*,\s*(CLW|CCLW)", re.I),
     lambda m: f"S{float(m[1]):.0f} {'M03' if m[2].upper() == 'CLW' else 'M04'}"),
    (re.compile(r"^SPINDL\s*/\s*OFF", re.I), lambda m: "M05"),
    (re.compile(r"^COOLNT\s*/\s*(ON|FLOOD)", re.I), lambda m: "M08"),
    (re.compile(r"^COOLNT\s*/\s*MIST", re.I), lambda m: "M07"),
    (re.compile(r"^COOLNT\s*/\s*OFF", re.I), lambda m: "M09"),
    (re.compile(r"^(?:LOADTL\s*/\s*|LOAD\s*/\s*TOOL\s*,\s*)(\d+)", re.I), lambda m: f"T{int(m[1])} M06"),
    (re.compile(r"^FINI\s*$", re.I), lambda m: "M30"),
)


def comment(text: str) -> str:
    """An NC comment; parentheses inside would end it early, so they become brackets."""
    return "(" + text.replace("(", "[").replace(")", "]").strip() + ")"


def apt_statement(text: str) -> list[str]:
    """Lines for an APT post statement: a comment, plus the NC words it maps to, if any."""
    out = [comment(text)]
    for pat, fn in _APT_MAP:
        m = pat.match(text.strip())
        if m:
            out.append(fn(m))
            break
    return out


_AXIS_WORD = re.compile(r"[XYZABCUVW]\s*[-+.\d]|G\s*0*(?:28|30|53)\b")


def moves_axes(text: str) -> bool:
    """True when an NC block (comments aside) may move an axis or change the motion mode."""
    code = re.sub(r"\([^)]*\)|;.*$", "", text.upper())
    return bool(_AXIS_WORD.search(code)) or bool(re.search(r"\bG\s*0*[0-3]\b", code))


#: an M2/M30 word (M02, M 30, m2 too; not M20, M300 or M2.5)
_END_WORD = re.compile(r"(?<![A-Z])M\s*0*(?:2|30)(?![\d.])", re.I)
_COMMENT = re.compile(r"\([^)]*\)|;.*$")


def _end_word(text: str) -> re.Match | None:
    """The program-end word of an NC block, comments aside (None when it has none)."""
    code = _COMMENT.sub(lambda m: " " * len(m[0]), text)
    return _END_WORD.search(code)


def program_end(events: list[Event], choice: str) -> tuple[list[Event], str | None]:
    """Apply ``--program-end``: the events with the input's end changed or removed, and the
    end block to append after the last move (None when the program keeps its own end).

    The input's end is its first statement with M2 or M30 (a G-code block, or the M30 an APT
    FINI maps to); what follows it stays where it was.
    """
    if choice not in PROGRAM_ENDS:
        raise ValueError(f"program end {choice!r}: expected one of {', '.join(PROGRAM_ENDS)}")
    k = next((i for i, ev in enumerate(events) if ev.kind == "statement" and _end_word(ev.text)), None)
    if k is None:
        return events, (None if choice == "none" else "M30" if choice == "input" else choice)
    if choice == "input":
        return events, None
    text = events[k].text
    m = _end_word(text)
    new = text[:m.start()] + ("" if choice == "none" else choice) + text[m.end():]
    new = " ".join(new.split())
    out = list(events)
    if re.fullmatch(r"(?:N\s*\d+)?", new, re.I):
        del out[k]   # nothing left but a sequence number
    else:
        out[k] = Event("statement", new)
    return out, None


def _fmt(v: float, prec: int) -> str:
    s = f"{v:.{prec}f}"
    if s.startswith("-") and float(s) == 0.0:
        s = s[1:]
    return s


def _fmt_column(values: np.ndarray, prec: int) -> list[str]:
    """:func:`_fmt` of every value ("%.nf" is the same conversion as an f-string's)."""
    pat = f"%.{prec}f"
    out = [pat % v for v in values.tolist()]
    zero = pat % 0.0
    neg = "-" + zero
    if np.any(np.signbit(values) & (values > -1.0)):
        out = [zero if w == neg else w for w in out]
    return out


def _run_lines(run: FeedRun, last: dict, scale: dict, lin: float, inv: bool, prefix: list[str],
               opts: NcOptions) -> list[str]:
    """The NC lines of a :class:`FeedRun`, modal against ``last`` (updated), the first one
    after ``prefix``; the same words as one "feed" event per block."""
    n = run.feed.size
    cols, changed = [], []
    for c, name in enumerate(run.names):
        w = np.array(_fmt_column(run.values[:, c] * scale.get(name, lin), opts.axis_precision), dtype=object)
        m = np.empty(n, dtype=bool)
        m[0] = last.get(name) != w[0]
        m[1:] = w[1:] != w[:-1]
        last[name] = w[-1]
        cols.append(name + w)
        changed.append(m)
    changed = np.array(changed)
    # a block whose axis words all round to the previous ones still takes time: its first word
    changed[0] |= ~changed.any(axis=0)
    for col, m in zip(cols, changed):
        col[~m] = ""
    feed = run.feed if inv else run.feed * lin
    fw = ["F" + w for w in _fmt_column(feed, opts.feed_precision)]
    lines = [" ".join(filter(None, t)) for t in zip(*(col.tolist() for col in cols), fw)]
    if prefix:
        lines[0] = " ".join(prefix) + " " + lines[0]
    return lines


def _feed_prefix(inv: bool, feed_mode: str, mode: str | None) -> tuple[list[str], str, str]:
    """The modal words a feed block starts with (G93/G94 where the feed mode changes, G1
    where the motion mode does), and the feed and motion modes after it."""
    want = "G93" if inv else "G94"
    prefix = [want] if feed_mode != want else []
    if mode != "G1":
        prefix.append("G1")
    return prefix, want, "G1"


def format_program(events: list[Event], header_lines: list[str], opts: NcOptions,
                   rotary: tuple[str, ...], inverse_time: bool, inch: bool = False,
                   tape_marks: tuple[str | None, str | None] = (None, None)) -> str:
    """Render events as NC text; axis words are modal (unchanged values are not repeated).

    Values arrive in mm and rad; an inch program gets G20, inch words and in/min feeds.
    The program ends as ``opts.program_end`` says (see :func:`program_end`); ``tape_marks``
    are the input's opening and closing ``%`` lines (None where it had none), written as
    the first and the last line.
    """
    events, end_block = program_end(events, opts.program_end)
    units_word = "G20" if inch else "G21"
    lin = 1 / 25.4 if inch else 1.0
    # per-word scale: numpy's degrees() is x * (180 / pi), the same double as this product
    scale = {name: 180.0 / np.pi for name in rotary}
    from dataclasses import replace

    default = 4 if inch else 3
    opts = replace(opts, axis_precision=default if opts.axis_precision is None else opts.axis_precision,
                   feed_precision=default if opts.feed_precision is None else opts.feed_precision)
    lines: list[str] = []
    if opts.header:
        lines += [comment(h) for h in header_lines]
    lines.append(f"{units_word} G90 G94")
    last: dict[str, str] = {}
    mode = None
    feed_mode = "G94"
    restate = False
    for ev in events:
        if ev.kind == "feeds" and ev.run.feed.size == 0:
            continue
        if ev.kind == "statement":
            if feed_mode == "G93":
                lines.append("G94")
                feed_mode = "G94"
            lines.append(ev.text)
            if moves_axes(ev.text):
                # A passed-through move (G53, G91 G28, a positioning block) leaves the modal
                # state unknown here: the next block restates units, absolute mode, motion
                # mode and every axis word.
                last.clear()
                mode = None
                restate = True
            continue
        if ev.kind == "comment":
            if opts.comments:
                lines.append(comment(ev.text))
            continue
        if restate:
            lines.append(f"{units_word} G90")
            restate = False
        if ev.kind == "feeds":
            inv = inverse_time if ev.run.inverse_time is None else ev.run.inverse_time
            prefix, feed_mode, mode = _feed_prefix(inv, feed_mode, mode)
            lines += _run_lines(ev.run, last, scale, lin, inv, prefix, opts)
            continue
        words = []
        for name, val in ev.values.items():
            w = _fmt(val * scale.get(name, lin), opts.axis_precision)
            if last.get(name) != w:
                words.append(f"{name}{w}")
                last[name] = w
        if ev.kind == "rapid":
            if feed_mode == "G93":
                lines.append("G94")
                feed_mode = "G94"
            if not words:
                continue
            g = "G0" if mode != "G0" else ""
            mode = "G0"
            lines.append(" ".join(([g] if g else []) + words))
        else:
            inv = inverse_time if ev.inverse_time is None else ev.inverse_time
            prefix, feed_mode, mode = _feed_prefix(inv, feed_mode, mode)
            if not words:
                # A block whose axis words all round to the previous ones still takes time.
                name, val = next(iter(ev.values.items()))
                w = _fmt(val * scale.get(name, lin), opts.axis_precision)
                words.append(f"{name}{w}")
            feed = ev.feed if inv else ev.feed * lin
            lines.append(" ".join(prefix + words + [f"F{_fmt(feed, opts.feed_precision)}"]))
    if feed_mode == "G93":
        lines.append("G94")
    if end_block is not None:
        lines.append(end_block)
    if opts.line_numbers:
        lines = [f"N{10 * (i + 1)} {ln}" if not ln.startswith("(") else ln for i, ln in enumerate(lines)]
    opening, closing = tape_marks
    lines = ([opening] if opening else []) + lines + ([closing] if closing else [])
    return "\n".join(lines) + "\n"
