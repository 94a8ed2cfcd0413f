"""APT CLDATA reader for NX, CATIA and SOLIDWORKS CAM (CAMWorks) output: motion, feeds, units, arcs.

Motion becomes CL points; every other statement is kept in order for the NC writer to comment.
"""
from __future__ import annotations

import math
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator

import numpy as np

from ..errors import FeedoptError, InputError
from ..toolpath import FEED, RAPID, START, Toolpath
from .common import PointBuilder, check_axis, iter_lines, parse_float

INCH_MM = 25.4
#: a CIRCLE whose start or end lies farther than this from its radius is inconsistent
ARC_RADIUS_TOL_MM = 0.005
#: ... or this fraction of the radius, for big arcs written with few decimals
ARC_RADIUS_TOL_REL = 1e-4
#: longest arc step, whatever the chord tolerance: a chord over more than 90 deg is no arc
ARC_MAX_STEP_RAD = math.pi / 2
#: most chords one CIRCLE may become; more means a bogus radius or tolerance, not a real arc
ARC_MAX_CHORDS = 100_000

_XYZIJK = ("x", "y", "z", "i", "j", "k")
#: statements whose text is free text, so '$' and '$$' in them are not continuation or comment
_LITERAL = re.compile(r"(PPRINT|PARTNO|INSERT|TPRINT)\b", re.IGNORECASE)
#: APT-source contouring motion: the geometry it follows is not in the file as CL points
_CONTOURING = {"GO", "GOFWD", "GOBACK", "GOLFT", "GORGT", "GOUP", "GODOWN"}
_UNITS = {"MM": ("mm", 1.0), "MILLIMETERS": ("mm", 1.0), "INCH": ("inch", INCH_MM),
          "INCHES": ("inch", INCH_MM)}
_FEED_UNITS = {"MMPM": 1.0, "IPM": INCH_MM}
_PER_REV = {"MMPR", "IPR"}
_NONFINITE = {"NAN", "INF", "INFINITY"}


@dataclass(frozen=True)
class _Stmt:
    """One APT statement: its first line, major word, argument fields and raw text."""

    line: int
    major: str
    args: tuple[str, ...]
    text: str


@dataclass(frozen=True)
class _Circle:
    line: int
    centre: np.ndarray
    axis: np.ndarray
    radius: float


def read_apt(path: str | Path, chord_tol_mm: float = 0.001) -> Toolpath:
    """Read an APT CLDATA file into a :class:`~feedopt.toolpath.Toolpath`.

    Parameters
    ----------
    path : str or Path
        The APT file (NX, CATIA or SOLIDWORKS CAM/CAMWorks dialect).
    chord_tol_mm : float
        Largest distance between a ``CIRCLE`` arc and the chords that replace it [mm].

    Returns
    -------
    Toolpath
        ``fmt="apt"``, coordinates in mm and feeds in mm/min whatever the file's units.

    Raises
    ------
    InputError
        ``file:line: message`` for non-finite or malformed numbers, a GOTO with other than 3 or 6
        values, a tool vector off unit length by more than 1%, an unknown or per-revolution
        FEDRAT unit, an inconsistent CIRCLE, a ``$`` continuation running into the end of file,
        and APT-source contouring motion (``GOFWD`` ...), which has no CL points.

    Notes
    -----
    * ``GOTO/x,y,z[,i,j,k]`` and ``FROM/...`` (the start point; later in the file it counts as a
      rapid positioning). A 3-value GOTO keeps the current tool axis: the most recent of
      ``TLAXIS/i,j,k`` and a 6-value GOTO, else +Z. ``GODLTA/dx,dy,dz`` or ``GODLTA/d`` (along
      the tool axis) is incremental.
    * ``RAPID`` (or ``RAPID/``) makes the next motion only a rapid. ``FEDRAT/f``, ``f,MMPM``,
      ``MMPM,f``, ``f,IPM``, ``IPM,f`` are modal; a bare ``f`` is in the file's units per minute.
      Feed moves before any FEDRAT get a NaN feed.
    * ``UNITS/MM|INCHES`` or ``UNIT/MM|INCH``: inch coordinates and feeds are converted;
      ``Toolpath.units`` is the unit in effect at the first CL point.
    * ``CIRCLE/xc,yc,zc,i,j,k,r[,...]`` then ``GOTO``: the arc runs counter-clockwise about
      (i, j, k) from the current position to the GOTO and is replaced by chords within
      ``chord_tol_mm``. Without ``r`` (SOLIDWORKS CAM / CAMWorks write
      ``CIRCLE/xc,yc,zc,i,j,k``) the radius is the current position's distance from the axis,
      in the arc's plane. An endpoint back at the start is a full circle; a change of height along
      the axis is spread evenly (a helix). The tool axis is interpolated along the arc.
    * ``CYCLE/<kind>,...`` (including ``CYCLE/INIT`` and ``CYCLE/ON``) to ``CYCLE/OFF``: the
      GOTOs are hole positions. They are kept as statements, still update the current position
      and tool axis, and the first motion after ``CYCLE/OFF`` is a rapid.
    * Statements are kept with their raw text, continuation lines joined, except the ones turned
      into points and feeds (GOTO, FROM, GODLTA, CIRCLE, RAPID, FEDRAT). ``$$`` comments are
      kept as statements of their own. ``CSYS``/``MSYS`` matrices are kept but not applied: the
      GOTOs are already in the frame the file is written in.
    """
    try:
        tol = float(chord_tol_mm)
    except (TypeError, ValueError):
        tol = math.nan
    if not (math.isfinite(tol) and tol > 0):
        raise FeedoptError(f"chord tolerance must be a positive number of mm, got {chord_tol_mm!r}")
    reader = _AptReader(str(path), tol)
    for stmt in _statements(path):
        reader.feed_statement(stmt)
    return reader.finish()


# --------------------------------------------------------------------------- statement stream

def _statements(path: str | Path) -> Iterator[_Stmt]:
    """Join ``$`` continuation lines and split off ``$$`` comments, yielding whole statements."""
    src = str(path)
    start: int | None = None
    parts: list[str] = []
    comments: list[_Stmt] = []
    for n, raw in iter_lines(path):
        s = raw.strip()
        if start is None:
            if not s:
                continue
            literal = _LITERAL.match(s)
            if s.startswith("$$") or literal:
                yield _Stmt(n, literal.group(1).upper() if literal else "$$", (), s)
                continue
        code, comment = _cut_comment(raw)
        if comment:
            comments.append(_Stmt(n, "$$", (), comment))
        continued = code.endswith("$")
        if continued:
            code = code[:-1].rstrip()
        if start is None:
            if not code and not continued:
                yield from comments
                comments = []
                continue
            start = n
        parts.append(code)
        if not continued:
            yield _parse(start, "".join(parts))
            yield from comments
            start, parts, comments = None, [], []
    if start is not None:
        raise InputError(src, start, "truncated statement: its '$' continuation runs into the "
                         "end of the file")


def _cut_comment(raw: str) -> tuple[str, str]:
    k = raw.find("$$")
    if k < 0:
        return raw.strip(), ""
    return raw[:k].strip(), raw[k:].strip()


def _major(text: str) -> tuple[str, str]:
    """Split a statement into its major word (upper case, blanks collapsed) and argument text."""
    if "/" in text:
        major, args = text.split("/", 1)
    else:
        major, args = text, ""
    return " ".join(major.split()).upper(), args


def _parse(line: int, text: str) -> _Stmt:
    major, args = _major(text)
    fields = tuple(f.strip() for f in args.split(",")) if args.strip() else ()
    return _Stmt(line, major, fields, text)


# --------------------------------------------------------------------------- interpretation

class _AptReader:
    """The modal state of an APT program as its statements are read in order."""

    def __init__(self, path: str, chord_tol_mm: float):
        self.path = path
        self.tol = chord_tol_mm
        self.b = PointBuilder(path, "apt")
        self.scale = 1.0
        self.unit = "mm"
        self.first_unit: str | None = None
        self.axis = (0.0, 0.0, 1.0)
        self.has_orientation = False
        self.pos: tuple[float, float, float] | None = None
        self.feed = math.nan
        self.rapid_next = False
        self.cycle_line: int | None = None
        self.after_cycle = False
        self.cycle_clear = 0.0
        self.circle: _Circle | None = None
        self.handlers = {
            "GOTO": self._goto, "FROM": self._from, "GODLTA": self._godlta,
            "CIRCLE": self._circle, "RAPID": self._rapid, "FEDRAT": self._fedrat,
            "TLAXIS": self._tlaxis, "UNITS": self._units, "UNIT": self._units,
            "CYCLE": self._cycle,
        }

    # ---- helpers

    def error(self, line: int, message: str) -> InputError:
        return InputError(self.path, line, message)

    def numbers(self, st: _Stmt, names: tuple[str, ...]) -> list[float]:
        return [parse_float(t, self.path, st.line, f"{st.major} {name}")
                for t, name in zip(st.args, names)]

    def motion_values(self, st: _Stmt, counts: tuple[int, ...], names: tuple[str, ...],
                      shape: str) -> list[float]:
        n = len(st.args)
        if n not in counts:
            allowed = " or ".join(str(c) for c in counts)
            raise self.error(st.line, f"truncated or malformed {st.major}: expected {allowed} "
                             f"values ({shape}), got {n}")
        return self.numbers(st, names)

    def pose(self, st: _Stmt) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
        """Tooltip (mm) and tool axis of a GOTO or FROM with 3 or 6 values."""
        v = self.motion_values(st, (3, 6), _XYZIJK, "x,y,z[,i,j,k]")
        P = (v[0] * self.scale, v[1] * self.scale, v[2] * self.scale)
        if len(v) == 6:
            self.has_orientation = True
            return P, check_axis((v[3], v[4], v[5]), self.path, st.line)
        return P, self.axis

    def keep(self, st: _Stmt) -> None:
        self.b.add_statement(st.line, st.text)

    def emit(self, P, O, line: int, move: int | None = None) -> None:
        """Append a CL point; the move is RAPID when one is pending, else FEED."""
        if move is None:
            move = RAPID if self.rapid_next else FEED
        if self.after_cycle and move == FEED and self.pos is not None:
            # A feed move after a cycle starts where the cycle left the tool (the clearance
            # above its last hole): a rapid point there keeps it a feed move from a known start.
            self.after_cycle = False
            start = tuple(p + self.cycle_clear * a for p, a in zip(self.pos, self.axis))
            self.b.add_point(start, self.axis, RAPID, math.nan, line)
        first = not self.b.P
        feed = self.feed if move == FEED and not first else math.nan
        self.b.add_point(P, O, move, feed, line)
        if first:
            self.first_unit = self.unit
        self.rapid_next = self.after_cycle = False
        self.pos, self.axis = tuple(P), tuple(O)

    def no_pending_circle(self, st: _Stmt) -> None:
        if self.circle is not None:
            raise self.error(st.line, f"CIRCLE at line {self.circle.line} is not followed by its "
                             f"GOTO endpoint ({st.major} comes first)")

    # ---- dispatch

    def feed_statement(self, st: _Stmt) -> None:
        if st.major == "$$":
            self.keep(st)
            return
        words = set(re.split(r"[\s,]+", st.major))
        if words & _CONTOURING:
            raise self.error(st.line, f"{st.major}/ is APT-source contouring motion, not CL data: "
                             "the path it follows is not in the file. Output CL points (GOTO) "
                             "from the CAM system instead")
        handler = self.handlers.get(st.major)
        if handler is None:
            self.keep(st)
        else:
            handler(st)

    def finish(self) -> Toolpath:
        if self.circle is not None:
            raise self.error(self.circle.line, "CIRCLE is not followed by its GOTO endpoint "
                             "(end of file)")
        if self.cycle_line is not None:
            self.b.warnings.append(f"{self.path}:{self.cycle_line}: CYCLE never turned off "
                                   "(no CYCLE/OFF); its GOTOs were taken as hole positions")
        return self.b.build(has_orientation=self.has_orientation,
                            units=self.first_unit or self.unit)

    # ---- motion

    def _goto(self, st: _Stmt) -> None:
        P, O = self.pose(st)
        if self.cycle_line is not None:
            self._hole(st, P, O)
        elif self.circle is not None:
            self._arc_to(st, P, O)
        else:
            self.emit(P, O, st.line)

    def _hole(self, st: _Stmt, P, O) -> None:
        # The cycle machines the hole; the feed scheduler never sees it, the writer passes it on.
        self.keep(st)
        self.pos, self.axis = P, O
        self.rapid_next = False

    def _from(self, st: _Stmt) -> None:
        self.no_pending_circle(st)
        P, O = self.pose(st)
        self.emit(P, O, st.line, START if not self.b.P else RAPID)

    def _godlta(self, st: _Stmt) -> None:
        self.no_pending_circle(st)
        if self.pos is None:
            raise self.error(st.line, "GODLTA before any position: nothing to move from")
        v = self.motion_values(st, (1, 3), ("dx", "dy", "dz"), "dx,dy,dz or d along the axis")
        d = [c * v[0] * self.scale for c in self.axis] if len(v) == 1 \
            else [c * self.scale for c in v]
        P = (self.pos[0] + d[0], self.pos[1] + d[1], self.pos[2] + d[2])
        if self.cycle_line is not None:
            self._hole(st, P, self.axis)
        else:
            self.emit(P, self.axis, st.line)

    def _circle(self, st: _Stmt) -> None:
        self.no_pending_circle(st)
        if self.cycle_line is not None:
            raise self.error(st.line, f"CIRCLE inside the CYCLE of line {self.cycle_line}")
        if self.pos is None:
            raise self.error(st.line, "CIRCLE before any position: the arc has no start point")
        if len(st.args) < 6:
            raise self.error(st.line, "truncated CIRCLE: expected xc,yc,zc,i,j,k[,r], got "
                             f"{len(st.args)} values")
        v = self.numbers(st, ("xc", "yc", "zc", "i", "j", "k", "r"))
        axis = np.array(check_axis((v[3], v[4], v[5]), self.path, st.line))
        centre = np.array(v[:3]) * self.scale
        if len(v) == 6:
            # SOLIDWORKS CAM / CAMWorks: centre and axis only; the arc runs through the current
            # position, so the radius is its distance from the axis.
            r = float(np.linalg.norm(_radial(self.pos, centre, axis)[0]))
            if r <= 0:
                raise self.error(st.line, "CIRCLE without a radius, and the current position is "
                                 "on its axis: the radius would be zero")
        else:
            r = v[6] * self.scale
            if r <= 0:
                raise self.error(st.line, f"CIRCLE radius {v[6]:g} must be positive")
        _check_radius(self.path, st.line, "the arc start (current position)", self.pos,
                      centre, axis, r)
        self.circle = _Circle(st.line, centre, axis, r)

    def _arc_to(self, st: _Stmt, P, O) -> None:
        c = self.circle
        _check_radius(self.path, st.line, f"the GOTO endpoint of the CIRCLE at line {c.line}", P,
                      c.centre, c.axis, c.radius)
        try:
            pts, t = arc_points(np.array(self.pos), np.array(P), c.centre, c.axis, self.tol)
        except ValueError as exc:
            raise self.error(st.line, f"CIRCLE at line {c.line}: {exc}") from None
        axes = _interpolate_axis(np.array(self.axis), np.array(O), t)
        if axes is None:
            raise self.error(st.line, f"the tool axis turns through 180 deg along the CIRCLE at "
                             f"line {c.line}")
        move = RAPID if self.rapid_next else FEED
        for k in range(len(pts) - 1):
            self.emit(tuple(pts[k]), tuple(axes[k]), c.line, move)
        self.emit(P, O, st.line, move)
        self.circle = None

    # ---- modal statements

    def _rapid(self, st: _Stmt) -> None:
        self.rapid_next = True

    def _fedrat(self, st: _Stmt) -> None:
        words = [a for a in st.args if re.match(r"[A-Za-z]", a) and a.upper() not in _NONFINITE]
        nums = [a for a in st.args if a not in words]
        if len(nums) != 1 or len(words) > 1:
            raise self.error(st.line, "FEDRAT: expected f, f,MMPM, MMPM,f, f,IPM or IPM,f; got "
                             f"{st.text.strip()!r}")
        f = parse_float(nums[0], self.path, st.line, "FEDRAT feed")
        unit = words[0].upper() if words else ("MMPM" if self.unit == "mm" else "IPM")
        if unit in _PER_REV:
            raise self.error(st.line, f"FEDRAT unit {words[0]}: per-revolution feeds are not "
                             "supported; have the CAM system write feeds per minute (MMPM/IPM)")
        if unit not in _FEED_UNITS:
            raise self.error(st.line, f"unknown FEDRAT unit {words[0]!r} (expected MMPM or IPM)")
        if f <= 0:
            raise self.error(st.line, f"FEDRAT feed {f:g} must be positive")
        self.feed = f * _FEED_UNITS[unit]

    def _tlaxis(self, st: _Stmt) -> None:
        if len(st.args) < 3:
            raise self.error(st.line, f"TLAXIS: expected i,j,k, got {len(st.args)} values")
        v = self.numbers(st, ("i", "j", "k"))
        self.axis = check_axis((v[0], v[1], v[2]), self.path, st.line)
        self.has_orientation = True
        self.keep(st)

    def _units(self, st: _Stmt) -> None:
        word = st.args[0].upper() if st.args else ""
        if word not in _UNITS:
            raise self.error(st.line, f"unknown unit {word!r} in {st.major} (expected MM or "
                             "INCH/INCHES)")
        self.unit, self.scale = _UNITS[word]
        self.keep(st)

    def _cycle(self, st: _Stmt) -> None:
        kind = st.args[0].upper() if st.args else ""
        if kind == "OFF":
            if self.cycle_line is not None:
                self.after_cycle = True
            self.cycle_line = None
        else:
            self.no_pending_circle(st)
            self.cycle_line = st.line
            # Where the tool stands after each hole: RTRCTO (else RAPTO) above the hole point.
            self.cycle_clear = 0.0
            up = [a.upper() for a in st.args]
            for word in ("RTRCTO", "RAPTO"):
                if word in up and up.index(word) + 1 < len(up):
                    try:
                        clear = float(st.args[up.index(word) + 1])
                    except ValueError:
                        continue
                    if not math.isfinite(clear):
                        raise self.error(st.line, f"CYCLE {word} is {st.args[up.index(word) + 1]}: "
                                         "the clearance must be a finite number")
                    self.cycle_clear = clear * self.scale
                    break
        self.keep(st)


# --------------------------------------------------------------------------- arc geometry

def _radial(P, centre: np.ndarray, axis: np.ndarray) -> tuple[np.ndarray, float]:
    """The part of P - centre perpendicular to the axis, and the height along it."""
    u = np.asarray(P, dtype=float) - centre
    h = float(u @ axis)
    return u - h * axis, h


def _check_radius(path: str, line: int, what: str, P, centre, axis, r: float) -> None:
    rv, _ = _radial(P, centre, axis)
    d = float(np.linalg.norm(rv))
    # Capped at r/2 so that a point accepted is never on the axis, where the angle is undefined.
    if abs(d - r) > min(max(ARC_RADIUS_TOL_MM, ARC_RADIUS_TOL_REL * r), 0.5 * r):
        raise InputError(path, line, f"inconsistent CIRCLE: {what} ({P[0]:g}, {P[1]:g}, "
                         f"{P[2]:g}) is {d:.6g} mm from the arc axis, the radius is {r:.6g} mm")


def arc_points(start: np.ndarray, end: np.ndarray, centre: np.ndarray, axis: np.ndarray,
               chord_tol_mm: float) -> tuple[np.ndarray, np.ndarray]:
    """Points replacing an arc by chords, counter-clockwise about ``axis`` (right-hand rule).

    Parameters
    ----------
    start, end : (3,) arrays
        Arc start and end [mm]; both should lie at the same distance from the axis line through
        ``centre``. Any difference in that distance, or in height along the axis, is spread
        linearly over the sweep so both ends are met exactly.
    centre : (3,) array
        A point on the arc axis [mm].
    axis : (3,) unit array
        Arc axis; the arc turns counter-clockwise seen from its tip.
    chord_tol_mm : float
        Largest deviation of a chord from the arc [mm].

    Returns
    -------
    points : (m, 3) array
        The points after ``start``; the last one is ``end`` exactly.
    t : (m,) array
        Fraction of the sweep at each point, in (0, 1].

    Raises
    ------
    ValueError
        When the arc would need more than :data:`ARC_MAX_CHORDS` chords.
    """
    r0v, h0 = _radial(start, centre, axis)
    r1v, h1 = _radial(end, centre, axis)
    r0, r1 = float(np.linalg.norm(r0v)), float(np.linalg.norm(r1v))
    e0 = r0v / r0
    b0 = np.cross(axis, e0)
    sweep = math.atan2(float(r1v @ b0), float(r1v @ e0)) % (2 * math.pi)
    if sweep * max(r0, r1) < 1e-9:
        sweep = 2 * math.pi  # the endpoint is the start point: a full circle
    rmax = max(r0, r1)
    step = 2 * math.acos(1 - chord_tol_mm / rmax) if chord_tol_mm < rmax else math.pi
    step = min(step, ARC_MAX_STEP_RAD)
    # the step is 0 when chord_tol_mm / rmax is below the float resolution of 1
    chords = sweep / step if step > 0 else math.inf
    if not chords <= ARC_MAX_CHORDS:
        shown = math.ceil(chords) if math.isfinite(chords) else "infinitely many"
        raise ValueError(f"radius {rmax:.6g} mm at chord tolerance {chord_tol_mm:g} mm needs "
                         f"{shown} chords (more than {ARC_MAX_CHORDS}); check the radius or "
                         "loosen the tolerance")
    nseg = max(1, math.ceil(chords))
    t = np.arange(1, nseg + 1) / nseg
    ang = sweep * t
    rad = r0 + (r1 - r0) * t
    h = h0 + (h1 - h0) * t
    pts = (centre + h[:, None] * axis
           + rad[:, None] * (np.cos(ang)[:, None] * e0 + np.sin(ang)[:, None] * b0))
    pts[-1] = end
    return pts, t


def _interpolate_axis(O0: np.ndarray, O1: np.ndarray, t: np.ndarray) -> np.ndarray | None:
    """Tool axes along an arc, turning evenly from O0 to O1; None if they are opposite."""
    if np.allclose(O0, O1, rtol=0, atol=1e-12):
        return np.broadcast_to(O0, (len(t), 3))
    v = (1 - t)[:, None] * O0 + t[:, None] * O1
    n = np.linalg.norm(v, axis=1)
    if n.min() < 1e-6:
        return None
    return v / n[:, None]
