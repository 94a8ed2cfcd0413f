"""G-code reader: interprets ISO/Fanuc/LinuxCNC NC programs into a feedopt Toolpath.

Motion blocks become CL points (mm, rad, arcs linearised); everything else is kept as statements.
"""
from __future__ import annotations

import dataclasses
import math
import re
from pathlib import Path

import numpy as np

from ..errors import FeedoptError, InputError
from ..kinematics import Kinematics
from ..toolpath import FEED, RAPID, Toolpath
from .common import PointBuilder, iter_lines, parse_float
from .arcs import MM_PER_INCH, _PLANES, arc_centre_from_radius, linearise_arc
from .gcode_words import _G_GROUP, _PROGRAM_END, _PROGRAM_NAME, _Block, _g_key, _g_name, _parse_block, _raw

__all__ = ["read_gcode"]

#: letters ``ignore_words`` may not name: they number, select or shape the motion itself
NEVER_IGNORED = frozenset("NGMOFSTXYZABCIJKR")
#: words that only mean something to some codes, and the codes (LinuxCNC's, Fanuc's) they
#: belong to; on a block with none of them the control refuses the word (LinuxCNC: "Q word
#: with no G code that uses it")
_WORD_USERS = {
    "P": "G2/G3 turns, G4, G5/G8 look-ahead, G10, G54.1, G64, canned cycles, M50-M53, M62-M66, "
         "M99 and M100-M199",
    "Q": "G5.1 look-ahead, G64, canned cycles, M66-M68 and M100-M199",
    "L": "G10, canned cycles and M66",
    "H": "tool length offsets G43, G43.4, G43.5, G234, and G10",
    "D": "cutter radius compensation G41/G42, G96, a T word, and blocks without motion",
}
_LINEAR = ("X", "Y", "Z")
_CENTRE_LETTER = {"X": "I", "Y": "J", "Z": "K"}
#: words that describe motion or how to read it; the reader resolves them into absolute mm and
#: the writer regenerates them, so statements drop them (a passed-through G20 or G91 would make
#: the control misread every block the writer emits after it)
_MOTION_LETTERS = frozenset("FXYZABCIJKRN")
_MOTION_G = frozenset({0, 10, 20, 30, 200, 210, 900, 910, 930, 940})

_CYCLES = frozenset({730, 740, 760, 810, 820, 830, 840, 850, 860, 870, 880, 890})
# Blocks kept verbatim because their axis words are not a move in program coordinates:
# homing (the named axes end at home), frame shifts and frame resets.
_HOMING = frozenset({280, 300})
_FRAME_SHIFT = frozenset({100, 520, 920})
_FRAME_RESET = frozenset({921, 922, 923})
_PLANE_NAME = {170: "G17 (XY)", 180: "G18 (ZX)", 190: "G19 (YZ)"}
_TCP_ON_G = frozenset({434, 435, 2340})
_TCP_OFF_G = frozenset({430, 431, 440, 490})
_PROGRAM_END_M = frozenset({2, 30})
#: M codes that act at the end of their block, after its motion (program stop and end, pallet
#: change end, spindle stop, coolant off): on a motion block their statement stands after the
#: block's point(s). M3/M4/M7/M8 and the rest act before the motion and stay before it.
_AFTER_MOTION_M = frozenset({0.0, 1.0, 2.0, 30.0, 60.0, 5.0, 9.0})


# -- interpretation --------------------------------------------------------------------------

class _Interpreter:
    """Modal state of the control and the points and statements read so far."""

    def __init__(self, path: str, kinematics: Kinematics | None, tcp: bool | None,
                 chord_tol_mm: float, ignore: frozenset = frozenset(),
                 start_z_mm: float | None = None, initial_motion: int | None = None):
        self.path = path
        self.ignore = ignore
        self.start_z = start_z_mm
        #: None until the first motion block with Z unknown; then whether Z is in the program
        self.xy_only: bool | None = None
        #: letter -> [words dropped, first line] for the warning
        self.dropped: dict[str, list[int]] = {}
        self.kin = kinematics
        self.tcp_override = tcp
        self.tol = chord_tol_mm
        self.rot_names: tuple[str, ...] = kinematics.rotary_names if kinematics else ()
        self.names = _LINEAR + self.rot_names
        # Unprogrammed rotaries are at 0; linear axes are unknown until programmed.
        self.pos: dict[str, float | None] = {a: None for a in _LINEAR}
        self.pos.update({a: 0.0 for a in self.rot_names})
        self.inch = False
        self.units_seen: str | None = None
        self.absolute = True
        self.arc_absolute = False
        self.plane = 170
        self.inverse_time = False
        self.feed: float | None = None
        # the control's power-on motion mode (--initial-motion); None: axis words before the
        # first G0/G1/G2/G3 are refused
        self.motion: int | None = initial_motion
        self.motion_before_cycle: int | None = None
        self.cycle_initial: float | None = None
        self.cycle_r: float | None = None
        self.retract_to_r = False
        self.tcp_g = False
        self.tcp_k = False
        self.offset = 540
        self.comp_from: int | None = None
        self.comp_warned = False
        self.delete_warned = False
        self.broken = False
        self.ended: int | None = None
        self.after_end = 0
        # Point columns, filled block by block and turned into arrays at the end.
        self.q: list = []
        self.move: list[int] = []
        self.feeds: list[float] = []
        self.inv: list[float] = []
        self.arclen: list[float] = []
        self.lines: list[int] = []
        self.tcpflag: list[bool] = []
        self.statements: list[tuple[int, int, str]] = []
        self.warnings: list[str] = []
        self.first_units: str | None = None

    # -- helpers ---------------------------------------------------------------------------
    def error(self, line: int, msg: str) -> InputError:
        return InputError(self.path, line, msg)

    @property
    def scale(self) -> float:
        return MM_PER_INCH if self.inch else 1.0

    @property
    def tcp_active(self) -> bool:
        if self.tcp_override is not None:
            return self.tcp_override
        return self.tcp_g or self.tcp_k

    def known(self) -> bool:
        return all(self.pos[a] is not None for a in self.names)

    def unknown_axes(self) -> str:
        return " ".join(a for a in self.names if self.pos[a] is None)

    def forget(self, letters) -> None:
        for a in letters:
            if a in self.pos:
                self.pos[a] = None

    def statement(self, line: int, text: str) -> None:
        if text:
            self.statements.append((len(self.move), line, text))

    def verbatim(self, b: _Block) -> None:
        self.statement(b.line, b.raw)

    def stripped(self, b: _Block, extra: frozenset = frozenset(), split_after: bool = False
                 ) -> str | None:
        """Statement of the block with its motion words removed, spacing normalised.

        With ``split_after`` (a motion block), M codes that act after the motion
        (:data:`_AFTER_MOTION_M`: M0 M1 M2 M30 M60 M5 M9) are left out of the statement and
        returned as a second one, which the caller records after the block's points (a
        ``G1 X0 Y10 M30`` ends the program after its move, as the control runs it).
        """
        kept, after = [], []
        for kind, tok in b.items:
            if kind == "w":
                if tok[0] in _MOTION_LETTERS or tok[0] in extra:
                    continue
                if tok[0] == "G" and _g_key(tok[1:], self.path, b.line) in _MOTION_G:
                    continue
                if (split_after and tok[0] == "M"
                        and parse_float(tok[1:], self.path, b.line, f"word {tok}") in _AFTER_MOTION_M):
                    after.append(tok)
                    continue
            kept.append(tok)
        if kept:
            self.statement(b.line, ("/" if b.delete else "") + " ".join(kept))
        return (("/" if b.delete else "") + " ".join(after)) if after else None

    # -- per block -------------------------------------------------------------------------
    def block(self, b: _Block) -> None:
        for tok in b.ignored:
            self.drop(tok[0], b.line)
        self.check_words(b)
        self.apply_modes(b)
        self.apply_feed(b)
        nonmodal = [g for g in b.g if _G_GROUP[g] == "nonmodal"]
        axes = b.has(self.names)
        if axes and self.xy_only is None and self.pos["Z"] is None and not nonmodal:
            self.start_xy_only(b.line)
        if b.delete and axes and not self.delete_warned:
            self.delete_warned = True
            self.warnings.append(f"{self.path}:{b.line}: block delete '/' on a motion block: "
                                 "read as executed (block-delete switch off)")
        if nonmodal:
            kind = "nonmodal"
        elif self.motion in _CYCLES and (axes or "R" in b.words or any(g in _CYCLES for g in b.g)):
            kind = "cycle"
        elif self.motion in (20, 30) and (axes or b.has("IJKR")):
            kind = "arc"
        else:
            kind = "linear" if axes else "other"
        self.check_users(b, kind)
        if kind == "nonmodal":
            self.nonmodal(b, nonmodal[0])
        elif kind == "cycle":
            self.cycle(b)
        elif kind == "arc":
            self.arc(b)
        elif axes:
            if self.motion is None:
                raise self.error(b.line, "axis words without a motion mode (no G0/G1/G2/G3 "
                                 "programmed yet); if the control powers on in G0 or G1 (Fanuc: "
                                 "G00 by default), give --initial-motion G0 or G1")
            self.linear(b)
        else:
            if b.has("IJKR"):
                raise self.error(b.line, "I J K R words without an arc (G2/G3) or canned cycle")
            self.stripped(b)
        if any(m in _PROGRAM_END_M for m in b.m):
            self.ended = b.line

    def start_xy_only(self, line: int) -> None:
        """At the first motion with Z unknown: a program that never programs Z (a SheetCAM
        plasma profile) runs at Z = ``start_z`` (0) on an xy/xyz machine, with a warning."""
        self.xy_only = not _programs_z(self.path)
        if not self.xy_only:
            return
        if self.kin is not None and self.kin.five_axis:
            return  # Z sets where the rotaries swing the part: no guessing it
        z = 0.0 if self.start_z is None else self.start_z
        self.pos["Z"] = z
        how = "from --start" if self.start_z is not None else "set it with --start Z=..."
        self.warnings.append(f"{self.path}:{line}: the program never programs Z (an XY-only "
                             f"program): Z is taken as {z:g} mm ({how})")

    def xy_only_hint(self) -> str:
        if self.xy_only and self.pos["Z"] is None and self.kin is not None and self.kin.five_axis:
            return (f" (the program never programs Z; feedopt assumes a Z, from --start Z=..., "
                    f"only on xy/xyz machines, not on this {self.kin.kind} one)")
        return ""

    def drop(self, letter: str, line: int) -> None:
        count = self.dropped.setdefault(letter, [0, line])
        count[0] += 1

    def check_users(self, b: _Block, kind: str) -> None:
        """Refuse (or, when ``ignore`` names the letter, drop) a P Q L H D word that no code of
        the block uses, as LinuxCNC does ("Q word with no G code that uses it")."""
        if not b.has(_WORD_USERS):
            return
        gs = set(b.g)
        ms = [int(m) for m in b.m if m == int(m)]
        user_m = any(100 <= m <= 199 for m in ms)
        used = {
            "P": kind in ("arc", "cycle") or bool(gs & {40, 50, 80, 100, 541, 640}) or user_m
                 or any(50 <= m <= 53 or 62 <= m <= 66 or m == 99 for m in ms),
            "Q": kind == "cycle" or bool(gs & {51, 640}) or user_m
                 or any(66 <= m <= 68 for m in ms),
            "L": kind == "cycle" or 100 in gs or 66 in ms,
            "H": 100 in gs or any(_G_GROUP[g] == "length" and g != 490 for g in gs),
            "D": kind == "other" or "T" in b.words or bool(gs & {410, 411, 420, 421, 960}),
        }
        for letter, ok in used.items():
            if ok or letter not in b.words:
                continue
            tok = next(t for k, t in b.items if k == "w" and t[0] == letter)
            if letter not in self.ignore:
                raise self.error(b.line, f"word {tok} is used by no code in the block ({letter} "
                                 f"words belong to {_WORD_USERS[letter]}); the control would "
                                 f"refuse it. Remove it, or pass --ignore-word {letter} to drop "
                                 "such words")
            self.drop(letter, b.line)
            del b.words[letter]
            b.items = [it for it in b.items if not (it[0] == "w" and it[1][0] == letter)]
            b.raw = _raw(b.items, b.delete)

    def check_words(self, b: _Block) -> None:
        for a in "ABC":
            if a not in b.words:
                continue
            if self.kin is None:
                raise self.error(b.line, f"rotary word {a}{_fmt(b.words[a])}: reading rotary "
                                 "axes needs a machine file (kinematics)")
            if a not in self.rot_names:
                has = (" and ".join(self.rot_names) if self.rot_names else "no rotary axes")
                raise self.error(b.line, f"rotary word {a}{_fmt(b.words[a])}: the machine "
                                 f"({self.kin.kind}) has {has}")
        groups: dict[str, int] = {}
        for g in b.g:
            grp = _G_GROUP[g]
            if grp in groups and groups[grp] != g:
                raise self.error(b.line, f"{_g_name(groups[grp])} and {_g_name(g)} in one block "
                                 "(same modal group)")
            groups[grp] = g
        spline = [g for g in b.g if g in (50, 51)]
        if spline and b.has(_LINEAR + self.rot_names + ("I", "J", "K")):
            # Fanuc's G5/G5.1 (look-ahead modes) take no axis words; LinuxCNC's are splines.
            raise self.error(b.line, f"{_g_name(spline[0])} spline motion is not supported")
        for m in (97, 98):
            if m in b.m:
                raise self.error(b.line, f"subprogram call M{m} is not supported; post the "
                                 "program without subprograms")
        if "O" in b.words and any(k == "w" and t[0] != "O" and t[0] != "N" for k, t in b.items):
            raise self.error(b.line, "O word (program number) must stand alone in its block")

    def apply_modes(self, b: _Block) -> None:
        for g in b.g:
            grp = _G_GROUP[g]
            if grp == "plane":
                self.plane = g
            elif grp == "units":
                self.set_units(g == 200, b.line)
            elif grp == "distance":
                self.absolute = g == 900
            elif grp == "arcdistance":
                self.arc_absolute = g == 901
            elif grp == "feedmode":
                self.set_feed_mode(g == 930)
            elif grp == "retract":
                self.retract_to_r = g == 990
            elif grp == "length":
                if g in _TCP_ON_G:
                    self.tcp_g = True
                elif g in _TCP_OFF_G:
                    self.tcp_g = False
            elif grp == "comp":
                self.comp_from = None if g == 400 else b.line
            elif grp == "offset" and g != self.offset:
                # A new work offset moves the program frame: the tool's coordinates in it are
                # not known until programmed.
                self.offset = g
                self.forget(_LINEAR)
                self.broken = True
            elif grp in ("motion", "cancel"):
                self.set_motion(g)
        for m in b.m:
            if m == 428:
                self.tcp_k = True
            elif m == 429:
                self.tcp_k = False
        for k in b.keywords:
            self.tcp_k = k == "TRAORI"

    def set_units(self, inch: bool, line: int) -> None:
        units = "inch" if inch else "mm"
        if self.units_seen is not None and units != self.units_seen:
            self.warnings.append(f"{self.path}:{line}: the program switches units to {units}")
        self.units_seen = units
        self.inch = inch

    def set_feed_mode(self, inverse_time: bool) -> None:
        if inverse_time != self.inverse_time:
            # As in LinuxCNC, the feed rate is undefined after a change of feed mode.
            self.feed = None
        self.inverse_time = inverse_time

    def set_motion(self, g: int) -> None:
        if g == 800:
            if self.motion in _CYCLES:
                self.motion = self.motion_before_cycle
            return
        if g in _CYCLES:
            if self.motion not in _CYCLES:
                self.motion_before_cycle = self.motion
                self.cycle_initial = self.pos[_LINEAR[_PLANES[self.plane][2]]]
                self.cycle_r = None
            self.motion = g
            return
        self.motion = g

    def apply_feed(self, b: _Block) -> None:
        if "F" not in b.words:
            return
        f = b.words["F"]
        if f < 0:
            raise self.error(b.line, f"negative feed rate F{_fmt(f)}")
        if not self.inverse_time:
            self.feed = f * self.scale

    def feed_of(self, b: _Block) -> tuple[float, float]:
        """(feed [mm/min], inverse-time F [1/min]) of a feed block; one of them is NaN."""
        if self.inverse_time:
            f = b.words.get("F")
            if f is None:
                raise self.error(b.line, "G93 inverse-time feed move without F (inverse time "
                                 "needs F on every feed block)")
            if f <= 0:
                raise self.error(b.line, f"inverse-time feed F{_fmt(f)} must be positive")
            return math.nan, f
        if self.feed is None:
            raise self.error(b.line, "feed move without a feed rate: no F programmed in G94 "
                             "mode (a change of feed mode clears F)")
        if self.feed <= 0:
            raise self.error(b.line, "feed move with zero feed rate F0")
        return self.feed, math.nan

    def targets(self, b: _Block) -> dict[str, float]:
        """New axis values [mm, rad] of the block's axis words (G90/G91, G20/G21 applied)."""
        new = {}
        for a in self.names:
            if a not in b.words:
                continue
            v = b.words[a] * self.scale if a in _LINEAR else math.radians(b.words[a])
            if not self.absolute:
                cur = self.pos[a]
                if cur is None:
                    raise self.error(b.line, f"incremental (G91) {a} move from an unknown {a} "
                                     "position")
                v += cur
            new[a] = v
        return new

    # -- motion ----------------------------------------------------------------------------
    def linear(self, b: _Block) -> None:
        feed_move = self.motion == 10
        if b.has("IJK"):
            raise self.error(b.line, "I J K words on a linear move (G43.5 tool-vector "
                             "programming is not supported)")
        if b.has("R"):
            raise self.error(b.line, "R word without an arc (G2/G3) or canned cycle")
        if feed_move and not self.known():
            raise self.error(b.line, f"feed move from an unknown position ({self.unknown_axes()} "
                             "not programmed yet); program a G0 positioning move first"
                             + self.xy_only_hint())
        feed, inv = self.feed_of(b) if feed_move else (math.nan, math.nan)
        if feed_move:
            self.resume(b)
        self.pos.update(self.targets(b))
        if not self.known():
            self.verbatim(b)
            return
        after = self.stripped(b, split_after=True)
        self.add_points([self.current()], FEED if feed_move else RAPID, feed, inv, math.nan,
                        b.line)
        self.statement(b.line, after)

    def arc(self, b: _Block) -> None:
        cw = self.motion == 20
        if b.has(self.rot_names):
            raise self.error(b.line, "rotary words on an arc (G2/G3) block are not supported")
        if not self.known():
            raise self.error(b.line, f"arc from an unknown position ({self.unknown_axes()} not "
                             "programmed yet); program a G0 positioning move first"
                             + self.xy_only_hint())
        feed, inv = self.feed_of(b)
        self.resume(b)
        start = np.array([self.pos[a] for a in _LINEAR])
        self.pos.update(self.targets(b))
        end = np.array([self.pos[a] for a in _LINEAR])
        centre = self.arc_centre(b, start, end, cw)
        turns = self.arc_turns(b)
        pts, length = linearise_arc(start, end, centre, self.plane, cw, turns, self.tol,
                                    self.path, b.line, inch=self.inch)
        after = self.stripped(b, extra=frozenset("P"), split_after=True)
        rot = [self.pos[a] for a in self.rot_names]
        q = np.column_stack([pts, np.broadcast_to(rot, (len(pts), len(rot)))]) if rot else pts
        self.add_points(q.tolist(), FEED, feed, inv, length, b.line)
        self.statement(b.line, after)

    def arc_centre(self, b: _Block, start, end, cw: bool) -> np.ndarray:
        u, v, w = _PLANES[self.plane]
        cu, cv, cn = (_CENTRE_LETTER[_LINEAR[i]] for i in (u, v, w))
        if cn in b.words:
            raise self.error(b.line, f"{cn} word on a {_PLANE_NAME[self.plane]} arc")
        if "R" in b.words:
            if b.has((cu, cv)):
                raise self.error(b.line, "arc with both R and I J K")
            return arc_centre_from_radius(start[[u, v]], end[[u, v]], b.words["R"] * self.scale,
                                          cw, self.path, b.line)
        if not b.has((cu, cv)):
            raise self.error(b.line, f"arc without {cu} {cv} or R")
        if self.arc_absolute:
            if not (cu in b.words and cv in b.words):
                raise self.error(b.line, f"absolute arc centre (G90.1) needs both {cu} and {cv}")
            return np.array([b.words[cu], b.words[cv]]) * self.scale
        off = np.array([b.words.get(cu, 0.0), b.words.get(cv, 0.0)]) * self.scale
        return start[[u, v]] + off

    def arc_turns(self, b: _Block) -> int:
        p = b.words.get("P", 1.0)
        if p != int(p) or p < 1:
            raise self.error(b.line, f"arc turns P{_fmt(p)} must be a positive whole number")
        return int(p)

    def resume(self, b: _Block) -> None:
        """Before a feed move that follows a canned cycle or frame change, put a rapid point
        where the tool stands, so the move is cut as a feed move from a known start."""
        if self.broken and self.known():
            self.add_points([self.current()], RAPID, math.nan, math.nan, math.nan, b.line)

    def current(self) -> list[float]:
        return [self.pos[a] for a in self.names]

    def add_points(self, rows: list, move: int, feed: float, inv: float, arclen: float,
                   line: int) -> None:
        """Append the machine-axis rows (each X Y Z [rotaries]) of one block as points."""
        k = len(rows)
        moves = [move] * k
        feeds, invs = [feed] * k, [inv] * k
        if self.broken:
            if move == FEED:
                self.warnings.append(f"{self.path}:{line}: feed move right after a canned cycle "
                                     "or frame change is read as a rapid (its start is not on "
                                     "the toolpath)")
            moves[0], feeds[0], invs[0] = RAPID, math.nan, math.nan
            self.broken = False
        if self.comp_from is not None and not self.comp_warned:
            self.comp_warned = True
            self.warnings.append(f"{self.path}:{self.comp_from}: cutter radius compensation "
                                 "(G41/G42) is on: the points are the programmed contour, not "
                                 "the tool-centre path")
        if self.first_units is None:
            self.first_units = "inch" if self.inch else "mm"
        self.q.extend(rows)
        self.move.extend(moves)
        self.feeds.extend(feeds)
        self.inv.extend(invs)
        self.arclen.extend([arclen] * k)
        self.lines.extend([line] * k)
        self.tcpflag.extend([self.tcp_active] * k)

    # -- blocks kept verbatim --------------------------------------------------------------
    def nonmodal(self, b: _Block, g: int) -> None:
        self.verbatim(b)
        if g in _HOMING:
            # Without axis words the control homes every axis.
            named = [a for a in self.names if a in b.words] or list(self.names)
            self.forget(named)
            self.broken = True
        elif g == 530 or g in _FRAME_SHIFT:
            self.forget([a for a in self.names if a in b.words])
            self.broken = True
        elif g in _FRAME_RESET:
            self.forget(self.names)
            self.broken = True

    def cycle(self, b: _Block) -> None:
        """A canned-cycle block: kept verbatim, the position moves to the hole's retract point."""
        self.verbatim(b)
        u, v, w = (_LINEAR[i] for i in _PLANES[self.plane])
        reps = b.words.get("L", b.words.get("K", 1.0))
        if "R" in b.words:
            r = b.words["R"] * self.scale
            if not self.absolute:
                if self.cycle_initial is None:
                    raise self.error(b.line, f"incremental canned cycle from an unknown {w}")
                r += self.cycle_initial
            self.cycle_r = r
        if self.cycle_r is None:
            raise self.error(b.line, "canned cycle without an R plane")
        for a in (u, v) + self.rot_names:
            if a in b.words and reps > 0:
                step = b.words[a] * self.scale if a in _LINEAR else math.radians(b.words[a])
                if self.absolute:
                    self.pos[a] = step
                elif self.pos[a] is None:
                    raise self.error(b.line, f"incremental canned cycle from an unknown {a}")
                else:
                    self.pos[a] += reps * step
        init = self.cycle_initial
        if self.retract_to_r or init is None:
            self.pos[w] = self.cycle_r if self.retract_to_r else None
        else:
            self.pos[w] = max(init, self.cycle_r)
        self.broken = True

    # -- result ----------------------------------------------------------------------------
    def toolpath(self) -> Toolpath:
        builder = PointBuilder(self.path, "gcode")
        if not self.q:
            return builder.build()
        q = np.asarray(self.q, dtype=float)
        P, O = self.poses(q)
        feed = self.tooltip_feeds(P)
        k = 0
        for index, line, text in self.statements:
            for i in range(k, index):
                builder.add_point(P[i], O[i], self.move[i], feed[i], self.lines[i], q[i])
            k = max(k, index)
            builder.add_statement(line, text)
        for i in range(k, len(q)):
            builder.add_point(P[i], O[i], self.move[i], feed[i], self.lines[i], q[i])
        tp = builder.build(has_orientation=bool(self.kin and self.kin.five_axis),
                           axis_names=self.names, tcp=any(self.tcpflag),
                           units=self.first_units or "mm")
        for letter, (count, first) in sorted(self.dropped.items(), key=lambda i: i[1][1]):
            self.warnings.append(f"{self.path}:{first}: dropped {count} {letter} word"
                                 f"{'s' if count > 1 else ''} that no code uses "
                                 f"(--ignore-word {letter})")
        if self.after_end:
            self.warnings.append(f"{self.path}:{self.ended}: {self.after_end} line"
                                 f"{'s' if self.after_end > 1 else ''} after the program end "
                                 "kept verbatim, not read as motion")
        return dataclasses.replace(tp, warnings=tuple(self.warnings) + tp.warnings)

    def poses(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        P = q[:, :3].copy()
        O = np.zeros_like(P)
        O[:, 2] = 1.0
        if self.kin is None or not self.kin.five_axis:
            return P, O
        tcp = np.asarray(self.tcpflag, dtype=bool)
        if tcp.any():
            O[tcp] = self.kin.orientation(q[tcp, 3:5])
        if (~tcp).any():
            P[~tcp], O[~tcp] = self.kin.forward(q[~tcp])
        return P, O

    def tooltip_feeds(self, P: np.ndarray) -> np.ndarray:
        """Feeds [mm/min]; inverse-time blocks get tooltip length * F (arcs: their arc length)."""
        feed = np.asarray(self.feeds, dtype=float)
        inv = np.asarray(self.inv, dtype=float)
        arclen = np.asarray(self.arclen, dtype=float)
        chord = np.zeros(len(P))
        with np.errstate(over="ignore", invalid="ignore"):  # overflows: refused by the builder
            chord[1:] = np.linalg.norm(np.diff(P, axis=0), axis=1)
            length = np.where(np.isnan(arclen), chord, arclen)
            return np.where(np.isnan(inv), feed, length * inv)


def _fmt(v: float) -> str:
    return f"{v:g}"


def _programs_z(path: str) -> bool:
    """Whether the program has a Z word anywhere (comments and a tape leader aside).

    A file that cannot be read to its end counts as programming Z: the reading itself then
    reports the first thing wrong with it, in line order.
    """
    seen_text = False
    try:
        for _, text in _skip_leader(iter_lines(path), path, []):
            t = text.strip()
            if t.startswith("%"):
                if seen_text:
                    break
                continue
            seen_text = seen_text or bool(t)
            if "Z" in re.sub(r"\([^)]*\)|;.*", "", t).upper():
                return True
    except InputError:
        return True
    return False


def check_ignore_words(letters) -> frozenset:
    """Validate ``--ignore-word`` letters: single letters whose words motion does not need."""
    out = set()
    for w in letters or ():
        v = str(w).strip().upper()
        if len(v) != 1 or not ("A" <= v <= "Z"):
            raise FeedoptError(f"--ignore-word {w!r}: give one address letter, e.g. "
                               "--ignore-word Q")
        if v in NEVER_IGNORED:
            raise FeedoptError(f"--ignore-word {v}: {v} words number, select or shape the "
                               "motion and cannot be ignored; fix the program instead")
        out.add(v)
    return frozenset(out)


#: --initial-motion values -> the modal motion code (G0 = 0, G1 = 10, as the interpreter keeps them)
INITIAL_MOTIONS = {"G0": 0, "G00": 0, "G1": 10, "G01": 10}


def check_initial_motion(value: str | None) -> int | None:
    """The motion code of an ``--initial-motion`` value (G0/G00 or G1/G01), None for None."""
    if value is None:
        return None
    code = INITIAL_MOTIONS.get(str(value).strip().upper())
    if code is None:
        raise FeedoptError(f"--initial-motion must be G0 or G1, not {value!r}")
    return code


def read_gcode(path: str | Path, kinematics: Kinematics | None = None, tcp: bool | None = None,
               chord_tol_mm: float = 0.001, start_z_mm: float | None = None,
               ignore_words=(), initial_motion: str | None = None) -> Toolpath:
    """Read an ISO/Fanuc/LinuxCNC G-code program.

    Parameters
    ----------
    path : str or Path
        The NC program.
    kinematics : Kinematics, optional
        The machine; needed when the program has rotary words (A, B, C).
    tcp : bool, optional
        Force (True) or forbid (False) the tool-centre-point reading of X Y Z; None detects it
        from the program: G43.4, G43.5, G234 until G43/G44/G49; TRAORI until TRAFOOF; M428
        until M429.
    chord_tol_mm : float
        Largest distance between an arc (G2/G3) and the chords it is replaced by [mm].
    start_z_mm : float, optional
        Z [mm] of a program that never programs Z (an XY-only profile), on an xy/xyz machine
        (or without kinematics); default 0. Five-axis machines refuse such programs.
    ignore_words : iterable of str
        Address letters (not N G M O F S T X Y Z A B C I J K R) whose words are dropped, with a
        warning, where they would be refused: unknown letters (E, U, ...), and P Q L H D words
        no code of their block uses.
    initial_motion : ``"G0"`` or ``"G1"``, optional
        The control's power-on motion mode, for programs whose first blocks carry axis words
        before any G0/G1 (``N5G55X0.000Y0.00Z300.00``); None refuses such blocks.

    Returns
    -------
    Toolpath
        ``fmt="gcode"``, in mm and rad, with the programmed machine axes in ``axes``.

    Raises
    ------
    InputError
        For anything in the program feedopt cannot read faithfully, with its line number.
    """
    if not (isinstance(chord_tol_mm, (int, float)) and math.isfinite(chord_tol_mm)
            and chord_tol_mm > 0):
        raise FeedoptError(f"chord tolerance must be a positive number of mm, not {chord_tol_mm!r}")
    if start_z_mm is not None and not (isinstance(start_z_mm, (int, float))
                                       and math.isfinite(start_z_mm)):
        raise FeedoptError(f"--start Z must be a finite number of mm, not {start_z_mm!r}")
    ignore = check_ignore_words(ignore_words)
    motion0 = check_initial_motion(initial_motion)
    path_s = str(path)
    it = _Interpreter(path_s, kinematics, tcp, float(chord_tol_mm), ignore,
                      None if start_z_mm is None else float(start_z_mm), motion0)
    seen_text = False
    tape: list[str | None] = [None, None]
    named = False  # a program name may only head the program
    for n, text in _skip_leader(iter_lines(path), path_s, it.warnings):
        stripped = text.strip()
        if stripped.startswith("%"):
            # Tape marks: the first opens the program, a later one ends it. The writer
            # frames its output as the input was, so they are recorded.
            if seen_text:
                tape[1] = stripped
                break
            tape[0] = tape[0] or stripped
            continue
        if not stripped:
            continue
        seen_text = True
        if it.ended is not None:
            it.after_end += 1
            it.statement(n, stripped)
            continue
        if not named and _PROGRAM_NAME.match(stripped):
            # "OFinal ToolPath" (NX): the program's name, not a word. Kept as a comment, which
            # every control (and feedopt, reading its own output) takes anywhere in a program.
            it.statement(n, "(" + stripped.replace("(", "[").replace(")", "]") + ")")
            named = True
            continue
        block = _parse_block(text, path_s, n, ignore)
        if block is not None:
            named = named or any(kind == "w" for kind, _ in block.items)
            it.block(block)
    tp = it.toolpath()
    return dataclasses.replace(tp, tape_marks=tuple(tape)) if any(tape) else tp


def _skip_leader(lines, path: str, warnings: list[str]):
    """Yield the program's lines without a tape leader: text before the first ``%`` line.

    Punched tape and DNC files may start with a leader the control skips up to the first ``%``
    (Fanuc, Haas; NX writes an information listing there). Text before the first ``%`` is a
    leader only when program text follows that ``%`` and the text has no program end (M2,
    M30); otherwise the ``%`` is the program's end mark and the text before it the program. A
    file without ``%`` is yielded unchanged.
    """
    pending: list[tuple[int, str]] = []
    lines = iter(lines)
    for n, text in lines:
        if not text.strip().startswith("%"):
            pending.append((n, text))
            continue
        leader = [m for m, t in pending if t.strip()]
        if any(_PROGRAM_END.search(re.sub(r"\([^)]*\)|;.*", "", t)) for _, t in pending):
            leader = []  # a program with its end (M2/M30) before the '%': no leader
        after: list[tuple[int, str]] = []
        if leader:
            for m, t in lines:
                after.append((m, t))
                if t.strip() and not t.strip().startswith("%"):
                    break
            else:
                leader = []  # nothing after the '%': it ends the program
        if leader:
            warnings.append(f"{path}:{leader[0]}: skipped {len(leader)} line"
                            f"{'s' if len(leader) > 1 else ''} of text before the first '%' "
                            f"(lines {leader[0]}-{leader[-1]}): a tape leader, not part of the "
                            "program")
        else:
            yield from pending
        yield n, text
        yield from after
        yield from lines
        return
    yield from pending
