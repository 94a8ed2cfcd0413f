"""The toolpath as read from CAM output: CL points (tooltip P, tool axis O) with moves and feeds.

Every reader produces a :class:`Toolpath`; every later stage consumes one.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

#: ``move`` codes: how the tool arrived at a CL point.
START, RAPID, FEED = 0, 1, 2


@dataclass(frozen=True)
class Statement:
    """A non-motion statement of the input, kept so the writer can pass it through in order.

    ``index`` is the CL point it stands before (``len(points)`` for trailing statements);
    ``text`` is the statement as the writer should emit it (for G-code: the block with its
    motion words removed; for APT: the raw statement, which the NC writer turns into a comment).
    """

    index: int
    line: int
    text: str


@dataclass(frozen=True)
class Toolpath:
    """CL points in the part frame, in mm, with their moves and programmed feeds.

    Attributes
    ----------
    source : str
        Path of the input file (used in messages).
    fmt : str
        ``"csv"``, ``"apt"`` or ``"gcode"``.
    P_mm : (n, 3) float array
        Tooltip positions in the part frame [mm].
    O : (n, 3) float array
        Unit tool-axis vectors (tip towards spindle) in the part frame.
    move : (n,) int8 array
        How the tool arrived at each point: :data:`START`, :data:`RAPID` or :data:`FEED`.
    feed_mm_min : (n,) float array
        Programmed tooltip feed of the move arriving at each point [mm/min]; NaN where
        none applies (start points, rapids, a CSV without a feed column).
    line : (n,) int array
        Source line (1-based) of the statement that produced each point.
    statements : tuple of Statement
        Non-motion statements in input order.
    has_orientation : bool
        False when the input gave no tool axis (the tool is then vertical, +Z).
    axes : (n, k) float array or None
        Machine-axis values as the program gave them (G-code only) [mm, rad], so the writer can
        keep the program's rotary turns; ``axis_names`` names the columns.
    tcp : bool
        True when X Y Z of a G-code program were the tooltip (tool-centre-point control).
    units : str
        Units of the source file, ``"mm"`` or ``"inch"``; coordinates here are always mm.
    warnings : tuple of str
        Things the reader fixed and the user should know about.
    tape_marks : (str or None, str or None)
        G-code only: the program's opening and closing ``%`` tape-mark lines as written, None
        where it had none (the NC writer frames its output the same way).
    """

    source: str
    fmt: str
    P_mm: np.ndarray
    O: np.ndarray
    move: np.ndarray
    feed_mm_min: np.ndarray
    line: np.ndarray
    statements: tuple[Statement, ...] = ()
    has_orientation: bool = True
    axes: np.ndarray | None = None
    axis_names: tuple[str, ...] | None = None
    tcp: bool = False
    units: str = "mm"
    warnings: tuple[str, ...] = field(default=())
    tape_marks: tuple[str | None, str | None] = (None, None)

    def __len__(self) -> int:
        return int(self.P_mm.shape[0])

    def segments(self) -> list[slice]:
        """Cutting segments: slices of points joined by feed moves, separated by rapids.

        A segment starts at the point the tool stood on when the first feed move began.
        """
        feed = self.move == FEED
        out = []
        n = len(self)
        i = 0
        while i < n:
            if feed[i]:
                j = i
                while j + 1 < n and feed[j + 1]:
                    j += 1
                out.append(slice(max(i - 1, 0), j + 1))
                i = j + 1
            else:
                i += 1
        return out
