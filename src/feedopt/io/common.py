"""Shared reader machinery: safe line iteration over untrusted files and Toolpath assembly.

Readers stream lines (bounded memory), collect raw CL points, then call :func:`build_toolpath`.
"""
from __future__ import annotations

import math
import re
from pathlib import Path
from typing import Iterator

import numpy as np

from ..errors import InputError
from ..toolpath import FEED, RAPID, START, Statement, Toolpath

#: longest line accepted; CAM output never comes near it, binary junk often does
MAX_LINE_CHARS = 16384
#: a tool vector whose length is off 1 by more than this is an error, below it is renormalised
AXIS_LENGTH_TOL = 0.01
#: largest coordinate magnitude accepted [mm]: beyond any machine, so a wrong number or unit
MAX_COORD_MM = 1e9
#: consecutive points whose tips agree within this [mm] and whose tool axes agree within
#: DUP_TOL_RAD are one pose written twice (rounding noise of CAM output), not a move
DUP_TOL_MM = 1e-6
DUP_TOL_RAD = 1e-6
#: a feed move whose tip moves less than this (relative to the coordinates' size) while the tool
#: axis turns by more than DUP_TOL_RAD is an orientation-only move
SWIVEL_TOL = 1e-9

_NUM = re.compile(r"[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?$")


def iter_lines(path: str | Path) -> Iterator[tuple[int, str]]:
    """Yield ``(line_number, text)`` for a text file, without line endings.

    Tolerates a UTF-8 BOM and CRLF/CR endings. Raises :class:`InputError` for a missing or
    empty file, binary data (NUL bytes or bytes that are not UTF-8/Latin-1 text) and lines
    longer than :data:`MAX_LINE_CHARS`, reading at most one such line into memory.
    """
    p = Path(path)
    try:
        f = open(p, "rb")
    except FileNotFoundError:
        raise InputError(str(p), None, "no such file") from None
    except IsADirectoryError:
        raise InputError(str(p), None, "is a directory, not a toolpath file") from None
    except OSError as exc:
        raise InputError(str(p), None, f"cannot open: {exc.strerror}") from None
    with f:
        n = 0
        any_text = False
        while True:
            raw = f.readline(MAX_LINE_CHARS + 2)
            if not raw:
                break
            n += 1
            if len(raw) > MAX_LINE_CHARS and not raw.endswith(b"\n"):
                raise InputError(str(p), n, f"line longer than {MAX_LINE_CHARS} characters "
                                 "(is this a toolpath file?)")
            if b"\x00" in raw:
                raise InputError(str(p), n, "binary data (NUL byte): not a text toolpath file")
            if n == 1 and raw.startswith(b"\xef\xbb\xbf"):
                raw = raw[3:]
            try:
                text = raw.decode("utf-8")
            except UnicodeDecodeError:
                # Older controls and CAM systems write Latin-1 comments; accept that, but not
                # control-character soup.
                text = raw.decode("latin-1")
                if sum(ch < " " and ch not in "\t\r\n\f" for ch in text) > 0:
                    raise InputError(str(p), n, "binary data: not a text toolpath file") from None
            # A lone CR is a line ending too (classic Mac, some DNC dumps).
            parts = text.rstrip("\n").rstrip("\r").split("\r")
            for part in parts:
                if part.strip():
                    any_text = True
                yield n, part
        if n == 0 or not any_text:
            raise InputError(str(p), None, "empty file: no toolpath in it")


def parse_float(text: str, path: str, line: int, what: str) -> float:
    """Parse one number strictly; NaN, inf and malformed text are errors naming ``what``."""
    t = text.strip()
    if not _NUM.match(t):
        low = t.lower().lstrip("+-")
        if low in ("nan", "inf", "infinity"):
            raise InputError(path, line, f"{what} is {t}: coordinates must be finite numbers")
        if not t:
            raise InputError(path, line, f"{what} is missing")
        raise InputError(path, line, f"{what}: {t!r} is not a number")
    v = float(t)
    if not math.isfinite(v):
        raise InputError(path, line, f"{what} is {t}: coordinates must be finite numbers")
    return v


def check_axis(v: tuple[float, float, float], path: str, line: int) -> tuple[float, float, float]:
    """Renormalise a tool-axis vector, refusing one whose length is off 1 by more than 1%."""
    n = math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
    if abs(n - 1.0) > AXIS_LENGTH_TOL:
        raise InputError(path, line, f"tool axis ({v[0]:g}, {v[1]:g}, {v[2]:g}) has length "
                         f"{n:.6g}; a unit vector is expected (within 1%)")
    return (v[0] / n, v[1] / n, v[2] / n)


#: lines of a tape leader (text before the first '%') the format sniffer looks through
SNIFF_LEADER_LINES = 200


def sniff_format(path: Path) -> str:
    """Tell CSV, APT and G-code apart from the first meaningful lines.

    Text that fits no format but is followed by a ``%`` line within
    :data:`SNIFF_LEADER_LINES` lines is a tape leader (NX information listing): the G-code
    after the ``%`` decides.
    """
    in_leader = leader_seen = percent = False
    count = 0
    for _, text in iter_lines(path):
        t = text.strip().upper()
        if in_leader:
            count += 1
            if t.startswith("%"):
                in_leader, percent = False, True
            elif count > SNIFF_LEADER_LINES:
                break
            continue
        if not t or t.startswith(("$$", "%", "(", ";")):
            percent = percent or t.startswith("%")
            continue
        if re.match(r"^(PARTNO|GOTO|UNITS?|MULTAX|FEDRAT|RAPID|TLAXIS|CUTTER|LOADTL|LOAD/|"
                    r"SPINDL|COOLNT|FROM|INSERT|PPRINT|MACHIN|CLPRNT|NOPOLY|TRNTYP|CSYS)\b", t):
            return "apt"
        if re.match(r"^[A-Z_ ]*[XYZIJK][A-Z_]*\s*,", t) or re.match(r"^[-+.\d]", t) and "," in t:
            return "csv"
        if re.match(r"^(N\d+\s*)?([GMTSFXYZ]|O\s*\d)", t):
            return "gcode"
        if percent and re.match(r"^(N\d+\s*)?O\s*[A-Z]", t):
            continue  # a program name after the tape mark: the blocks after it decide
        if percent or leader_seen:
            break
        in_leader = leader_seen = True
    raise InputError(str(path), None, "cannot tell the format from the file name or contents; "
                     "use --format csv|apt|gcode")


class PointBuilder:
    """Collects raw CL points and statements in order, then validates them into a Toolpath."""

    def __init__(self, path: str | Path, fmt: str):
        self.path = str(path)
        self.fmt = fmt
        self.P: list[tuple[float, float, float]] = []
        self.O: list[tuple[float, float, float]] = []
        self.move: list[int] = []
        self.feed: list[float] = []
        self.line: list[int] = []
        self.axes: list[tuple[float, ...]] = []
        self.statements: list[Statement] = []
        self.warnings: list[str] = []

    def add_point(self, P, O, move: int, feed_mm_min: float, line: int, axes=None) -> None:
        self.P.append(tuple(P))
        self.O.append(tuple(O))
        # (the first point starts the path; len(), not a slice, which copied the list each time)
        self.move.append(START if len(self.P) == 1 and move != RAPID else move)
        self.feed.append(feed_mm_min)
        self.line.append(line)
        if axes is not None:
            self.axes.append(tuple(axes))

    def add_statement(self, line: int, text: str) -> None:
        self.statements.append(Statement(len(self.P), line, text))

    def build(self, *, has_orientation: bool = True, axis_names=None, tcp: bool = False,
              units: str = "mm") -> Toolpath:
        """Drop consecutive duplicates, check for degenerate paths, and freeze the result."""
        path = self.path
        if not self.P:
            raise InputError(path, None, "no CL points (no motion statements) in the file")
        P = np.asarray(self.P, dtype=float)
        O = np.asarray(self.O, dtype=float)
        move = np.asarray(self.move, dtype=np.int8)
        feed = np.asarray(self.feed, dtype=float)
        line = np.asarray(self.line, dtype=np.int64)
        axes = np.asarray(self.axes, dtype=float) if self.axes else None
        if move[0] == FEED:
            move[0] = START
        # Unit conversion (inch), inverse-time feeds and kinematics can overflow numbers that
        # parsed as finite; an infinite point would also pass for a duplicate below.
        with np.errstate(invalid="ignore"):
            bad_p = ~(np.abs(P) <= MAX_COORD_MM).all(axis=1)
        bad_o = ~np.isfinite(O).all(axis=1)
        if bad_p.any() or bad_o.any():
            k = int(np.argmax(bad_p | bad_o))
            what = (f"point ({P[k, 0]:g}, {P[k, 1]:g}, {P[k, 2]:g}) mm is out of range: "
                    f"coordinates must be finite and within +-{MAX_COORD_MM:g} mm") if bad_p[k] \
                else f"tool axis ({O[k, 0]:g}, {O[k, 1]:g}, {O[k, 2]:g}) is not finite"
            raise InputError(path, int(line[k]), f"{what} (check the number and its unit)")
        if np.isinf(feed).any():
            k = int(np.argmax(np.isinf(feed)))
            raise InputError(path, int(line[k]), f"feed {feed[k]:g} mm/min is not finite "
                             "(check the number and its unit)")

        dup, still_tip, same_axis, dO = _noise_duplicates(P, O, axes)
        # Orientation-only feed moves (tip fixed while the tool axis turns by more than the
        # noise) are kept: five-axis machines run them as rotary-limited moves (rotary.py);
        # the pipeline refuses them on machines without rotary axes (orientation_only_moves).
        keep = np.ones(len(P), dtype=bool)
        keep[1:] = ~dup
        ndup = int(dup.sum())
        if ndup:
            first = int(line[1:][dup][0])
            self.warnings.append(f"{path}: dropped {ndup} consecutive duplicate point"
                                 f"{'s' if ndup > 1 else ''} (first at line {first}; same pose "
                                 f"within {DUP_TOL_MM:g} mm and {DUP_TOL_RAD:g} rad)")
            # A statement standing before a dropped point moves to the next kept one:
            # its new index is the number of kept points before it.
            before = np.concatenate([[0], np.cumsum(keep)])
            self.statements = [Statement(int(before[s.index]), s.line, s.text) for s in self.statements]
            P, O, move, feed, line = P[keep], O[keep], move[keep], feed[keep], line[keep]
            if axes is not None:
                axes = axes[keep]
        if len(P) < 2:
            raise InputError(path, int(line[0]), "fewer than two distinct CL points: nothing to machine")
        return Toolpath(source=path, fmt=self.fmt, P_mm=P, O=O, move=move, feed_mm_min=feed,
                        line=line, statements=tuple(self.statements), has_orientation=has_orientation,
                        axes=axes, axis_names=tuple(axis_names) if axis_names else None, tcp=tcp,
                        units=units, warnings=tuple(self.warnings))


_AXES_TOL = min(DUP_TOL_MM, DUP_TOL_RAD)


def _noise_duplicates(P: np.ndarray, O: np.ndarray, axes: np.ndarray | None
                      ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Which points repeat the pose before them within :data:`DUP_TOL_MM` / :data:`DUP_TOL_RAD`.

    Returns ``(dup, same_tip, same_axis, dO)``, each of length ``n - 1`` for points 1..n-1:
    ``dup`` marks a point equal within noise to the last point kept before it (so a slow creep
    of sub-tolerance steps is not swallowed whole); ``still_tip`` (tip still within
    :data:`SWIVEL_TOL`) and ``same_axis`` compare each point with its predecessor and ``dO`` is
    the angle between their tool axes [rad]. Machine axes (G-code), when given, must agree
    within 1e-6 in their own unit (mm or rad) too: a rotary turning at a singular pose leaves
    tip and axis still but moves the machine.
    """
    dP = np.linalg.norm(np.diff(P, axis=0), axis=1)
    dO = np.arccos(np.clip(np.einsum("ij,ij->i", O[1:], O[:-1]), -1.0, 1.0))
    still_tip = dP <= SWIVEL_TOL * np.maximum(1.0, np.abs(P[1:]).max(axis=1))
    same_axis = dO <= DUP_TOL_RAD
    dup = (dP <= DUP_TOL_MM) & same_axis
    if axes is not None:
        dup &= np.all(np.abs(np.diff(axes, axis=0)) <= _AXES_TOL, axis=1)
    # Candidates are rare: confirm each against the last point kept before it.
    dropped = np.zeros(len(P), dtype=bool)
    last = 0
    for k in np.flatnonzero(dup) + 1:
        if not dropped[k - 1]:
            last = k - 1
        turn = math.acos(min(1.0, max(-1.0, float(O[k] @ O[last]))))
        if (float(np.linalg.norm(P[k] - P[last])) <= DUP_TOL_MM and turn <= DUP_TOL_RAD
                and (axes is None or bool(np.all(np.abs(axes[k] - axes[last]) <= _AXES_TOL)))):
            dropped[k] = True
        else:
            dup[k - 1] = False
    return dup, still_tip, same_axis, dO
