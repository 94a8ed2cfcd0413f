"""CSV toolpath reader: one CL point per row, in columns named by a header (x, y, z, i, j, k, feed).

Every row is a feed move of one cutting segment; without i, j, k the tool is vertical (+Z).
"""
from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..toolpath import FEED, START, Toolpath
from .common import AXIS_LENGTH_TOL, PointBuilder, check_axis, iter_lines, parse_float

INCH_MM = 25.4
_SEPARATORS = (",", ";", "\t")
_VERTICAL = (0.0, 0.0, 1.0)

_ALIASES = {
    "x": ("x", "px"), "y": ("y", "py"), "z": ("z", "pz"),
    "i": ("i", "ox"), "j": ("j", "oy"), "k": ("k", "oz"),
    "feed": ("feedrate", "feed_rate", "feed rate", "feed", "f"),
}
# Longest names first, so "feed" is not read as "f" + unit "eed".
_NAMES = sorted(((name, role) for role, names in _ALIASES.items() for name in names),
                key=lambda nr: -len(nr[0]))
_ROTARY = ("a", "b", "c")
_LENGTH_UNITS = {"": ("mm", 1.0), "mm": ("mm", 1.0),
                 "in": ("inch", INCH_MM), "inch": ("inch", INCH_MM), "inches": ("inch", INCH_MM)}
_FEED_UNITS = {"": 1.0, "mmmin": 1.0, "mmpm": 1.0, "mms": 60.0, "mmsec": 60.0,
               "inmin": INCH_MM, "ipm": INCH_MM, "ins": 60.0 * INCH_MM, "ips": 60.0 * INCH_MM}
_UNIT_PUNCT = re.compile(r"[\s_\-/\[\](){}.]")
_NUMBERISH = re.compile(r"[+-]?(?:(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?|nan|inf|infinity)$",
                        re.IGNORECASE)
_DECIMAL_COMMA = re.compile(r"[+-]?\d*,\d+(?:[eE][+-]?\d+)?$")


@dataclass
class _Layout:
    """Where each quantity sits in a row, and how to scale it to mm and mm/min."""

    sep: str | None
    ncols: int
    index: dict[str, int]
    scale: dict[str, float]
    label: dict[str, str]
    header_line: int | None
    units: str = "mm"
    warnings: list[str] = field(default_factory=list)

    @property
    def has_orientation(self) -> bool:
        return "i" in self.index


def read_csv(path: str | Path) -> Toolpath:
    """Read a CSV of tool poses into a :class:`~feedopt.toolpath.Toolpath`.

    Parameters
    ----------
    path : str or Path
        The CSV file. See the module docstring for the accepted header forms.

    Returns
    -------
    Toolpath
        ``fmt="csv"``; the first row is the START point, every later row a FEED move of one
        cutting segment. Feeds are NaN without a feed column (and always at the start point).

    Raises
    ------
    InputError
        ``file:line: message`` for a missing, duplicate or partial column set, a row with the
        wrong number of fields, a non-finite or malformed number (naming its column), a tool
        vector whose length is off 1 by more than 1%, and paths of fewer than two distinct points.

    Notes
    -----
    * Columns may come in any order; names are case-insensitive and may carry a unit
      decoration: ``x_mm``, ``X [mm]``, ``x (mm)``, ``x-mm``, ``feed_mm_min``, ``F [mm/s]``.
    * Accepted names: ``x y z`` (or ``px py pz``), ``i j k`` (or ``ox oy oz``, feedopt's O) and a
      feed column ``feed``, ``f``, ``feedrate`` or ``feed_rate``. ``nx``, ``tx``, ``u`` and the
      like are not accepted: they often mean a surface normal or something else.
    * Length units: none or ``mm``; ``in``/``inch`` is converted to mm (``Toolpath.units`` is then
      ``"inch"``). Feed units: none or ``mm/min`` (``mmpm``), ``mm/s``, ``in/min`` (``ipm``),
      ``in/s``.
    * Columns named ``a``, ``b`` or ``c`` (rotary angles) are an error, since ignoring them would
      lose the tool orientation; other unknown columns are ignored with a warning.
    * The separator is the one among ``,``, ``;`` and tab that the header uses most; a header with
      none of them is split on whitespace. With a ``;``, tab or whitespace separator a decimal
      comma (``113,56``) is accepted.
    * When the first line is numeric, the last ``#`` comment before it is taken as the header if
      it names x, y or z (``numpy.savetxt`` writes headers that way). A file with no header at
      all is accepted when it has 3 (x, y, z) or 6 (x, y, z, i, j, k) numeric columns, in mm,
      with a warning.
    """
    src = str(path)
    builder = PointBuilder(path, "csv")
    layout: _Layout | None = None
    comment: tuple[int, str] | None = None
    block: list[tuple[int, str]] = []   # data rows not yet parsed (ROW_BLOCK at a time)
    try:
        for n, text in iter_lines(path):
            s = text.strip()
            if not s:
                continue
            if s.startswith("#"):
                if layout is None:
                    comment = (n, s[1:].strip())
                continue
            if layout is None:
                layout = _first_layout(src, n, s, comment)
                builder.warnings.extend(layout.warnings)
                if layout.header_line == n:
                    continue
            block.append((n, s))
            if len(block) >= ROW_BLOCK:
                _add_rows(builder, layout, block)
                block = []
    except InputError:
        # (a row before the line the file broke at is reported first, as it comes first)
        if block:
            _add_rows(builder, layout, block)
        raise
    if block:
        _add_rows(builder, layout, block)
    if layout is None:
        raise InputError(src, None, "no header and no data rows (only comments)")
    return builder.build(has_orientation=layout.has_orientation, units=layout.units)


def _first_layout(src: str, n: int, s: str, comment: tuple[int, str] | None) -> _Layout:
    """Decide from the first non-comment line whether it is a header, or data without one."""
    sep = _detect_separator(s)
    if not _is_numeric_row(_split(s, sep), sep):
        return _header_layout(src, n, _split(s, sep), sep)
    if comment is not None:
        csep = _detect_separator(comment[1])
        names = _split(comment[1], csep)
        if any(_role(name)[0] in ("x", "y", "z") for name in names):
            # The data rows set the separator; the comment header may be spaced differently.
            return _header_layout(src, comment[0], names, sep)
    return _headerless_layout(src, n, len(_split(s, sep)), sep)


def _detect_separator(s: str) -> str | None:
    """The separator the line uses most among comma, semicolon and tab; None for whitespace."""
    counts = [(s.count(c), -k, c) for k, c in enumerate(_SEPARATORS)]
    best = max(counts)
    return best[2] if best[0] > 0 else None


def _split(s: str, sep: str | None) -> list[str]:
    fields = s.split() if sep is None else s.split(sep)
    return [f.strip().strip("\"'").strip() for f in fields]


def _number_text(text: str, sep: str | None) -> str:
    # A decimal comma cannot be confused with the separator unless the separator is a comma.
    if sep != "," and _DECIMAL_COMMA.match(text):
        return text.replace(",", ".")
    return text


def _is_numeric_row(fields: list[str], sep: str | None) -> bool:
    return all(_NUMBERISH.match(_number_text(f, sep)) for f in fields)


def _role(raw: str) -> tuple[str | None, str]:
    """Map a header name to its role (``"x"`` ... ``"feed"``, None if unknown) and unit text.

    The unit text is lower-case with brackets and separators removed: ``"feed [mm/min]"`` gives
    ``("feed", "mmmin")``.
    """
    s = raw.strip().lower()
    for name, role in _NAMES:
        if s == name:
            return role, ""
        if s.startswith(name) and s[len(name)] in " _-.([{":
            return role, _UNIT_PUNCT.sub("", s[len(name):])
    return None, ""


def _is_rotary(raw: str) -> bool:
    s = raw.strip().lower()
    return any(s == a or (s.startswith(a) and s[1] in " _-.([{") for a in _ROTARY)


def _header_layout(src: str, n: int, names: list[str], sep: str | None) -> _Layout:
    """Validate a header and build the column layout it describes."""
    index: dict[str, int] = {}
    label: dict[str, str] = {}
    unit: dict[str, str] = {}
    ignored = []
    for col, raw in enumerate(names):
        if not raw:
            continue  # an empty name, e.g. from a trailing separator
        role, u = _role(raw)
        if role is None:
            if _is_rotary(raw):
                raise InputError(src, n, f"column {raw!r} looks like a rotary-axis angle; the CSV "
                                 "reader needs the tool vector as i,j,k columns instead")
            ignored.append(raw)
            continue
        if role in index:
            raise InputError(src, n, f"duplicate column {role}: {label[role]!r} and {raw!r}")
        index[role], label[role], unit[role] = col, raw, u
    _check_roles(src, n, names, index)
    layout = _Layout(sep=sep, ncols=len(names), index=index, scale={}, label=label, header_line=n)
    _set_scales(src, n, layout, unit)
    if ignored:
        layout.warnings.append(f"{src}:{n}: ignored column{'s' if len(ignored) > 1 else ''} "
                               + ", ".join(repr(c) for c in ignored))
    return layout


def _check_roles(src: str, n: int, names: list[str], index: dict[str, int]) -> None:
    missing = [r for r in ("x", "y", "z") if r not in index]
    if missing:
        raise InputError(src, n, f"no {', '.join(missing)} column in the header "
                         f"(columns: {', '.join(repr(c) for c in names if c)})")
    vec = [r for r in ("i", "j", "k") if r in index]
    if vec and len(vec) < 3:
        absent = [r for r in ("i", "j", "k") if r not in index]
        raise InputError(src, n, f"the header has {','.join(vec)} but no {','.join(absent)}: "
                         "give all of the tool vector columns i,j,k or none")


def _set_scales(src: str, n: int, layout: _Layout, unit: dict[str, str]) -> None:
    """Turn unit decorations into factors to mm and mm/min; refuse unknown or mixed units."""
    length = {}
    for r in ("x", "y", "z"):
        if unit[r] not in _LENGTH_UNITS:
            raise InputError(src, n, f"column {layout.label[r]!r}: unknown length unit "
                             f"{unit[r]!r} (use mm or inch)")
        length[r], layout.scale[r] = _LENGTH_UNITS[unit[r]]
    if len(set(length.values())) > 1:
        raise InputError(src, n, "x, y, z columns are in different units: "
                         + ", ".join(f"{layout.label[r]!r} in {length[r]}" for r in "xyz"))
    layout.units = length["x"]
    for r in ("i", "j", "k"):
        if r in layout.index:
            layout.scale[r] = 1.0  # a direction has no unit, whatever the header decorates it with
    if "feed" in layout.index:
        if unit["feed"] not in _FEED_UNITS:
            raise InputError(src, n, f"column {layout.label['feed']!r}: unknown feed unit "
                             f"{unit['feed']!r} (use mm/min, mm/s, in/min or in/s)")
        layout.scale["feed"] = _FEED_UNITS[unit["feed"]]


def _headerless_layout(src: str, n: int, ncols: int, sep: str | None) -> _Layout:
    if ncols not in (3, 6):
        raise InputError(src, n, f"no header and {ncols} numeric columns; a headerless CSV must "
                         "have 3 (x,y,z) or 6 (x,y,z,i,j,k) columns. Add a header naming them")
    roles = ("x", "y", "z", "i", "j", "k")[:ncols]
    layout = _Layout(sep=sep, ncols=ncols, index={r: c for c, r in enumerate(roles)},
                     scale={r: 1.0 for r in roles}, label={r: f"column {c + 1} ({r})"
                                                           for c, r in enumerate(roles)},
                     header_line=None)
    layout.warnings.append(f"{src}:{n}: no header; columns taken as {','.join(roles)} in mm")
    return layout


def _shown(label: str) -> str:
    """A column name as messages show it: quoted if it has characters that break the line."""
    return label if label.isprintable() else repr(label)


#: data rows parsed at once
ROW_BLOCK = 8192
_PLAIN = frozenset("0123456789+-.eE \t")


def _add_rows(builder: PointBuilder, layout: _Layout, rows: list[tuple[int, str]]) -> None:
    """Parse data rows and append their CL points: all at once where every field is a plain
    number, a unit tool vector and a positive feed; else row by row (:func:`_add_row`, whose
    message names the first row that is not)."""
    if not _add_plain_rows(builder, layout, rows):
        for n, s in rows:
            _add_row(builder, layout, n, s)


def _add_plain_rows(builder: PointBuilder, layout: _Layout, rows: list[tuple[int, str]]) -> bool:
    """:func:`_add_rows`'s vectorised way, or False (nothing added) where it does not apply."""
    sep = layout.sep
    if sep is None or sep == " ":
        return False
    texts = [s for _, s in rows]
    if any(s.count(sep) != layout.ncols - 1 for s in texts):
        return False
    joined = sep.join(texts)
    # only digits, signs, points, exponents and blanks: float() then accepts what
    # parse_float's pattern does (no nan, inf, underscores, quotes or decimal commas)
    if not set(joined) <= _PLAIN | {sep}:
        return False
    try:
        vals = np.array([float(f) for f in joined.split(sep)]).reshape(len(rows), layout.ncols)
    except ValueError:
        return False
    if not np.isfinite(vals).all():
        return False
    # (a number times an inch may overflow, as row by row: build() names it out of range)
    with np.errstate(over="ignore", invalid="ignore"):
        ix = layout.index
        P = np.column_stack([vals[:, ix[r]] * layout.scale[r] for r in ("x", "y", "z")])
        if layout.has_orientation:
            v = np.column_stack([vals[:, ix[r]] * layout.scale[r] for r in ("i", "j", "k")])
            norm = np.sqrt(v[:, 0] * v[:, 0] + v[:, 1] * v[:, 1] + v[:, 2] * v[:, 2])
            if np.any(np.abs(norm - 1.0) > AXIS_LENGTH_TOL):
                return False
            O = v / norm[:, None]
        else:
            O = np.broadcast_to(np.asarray(_VERTICAL), P.shape)
        feed = np.full(len(rows), math.nan)
        if "feed" in ix:
            feed = vals[:, ix["feed"]] * layout.scale["feed"]
            if np.any(feed <= 0):
                return False
    if not builder.P:
        feed[0] = math.nan  # nothing arrives at the start point
    first = not builder.P
    builder.P.extend(map(tuple, P.tolist()))
    builder.O.extend(map(tuple, O.tolist()))
    builder.move.extend([FEED] * len(rows))
    if first and builder.move:
        builder.move[0] = START
    builder.feed.extend(feed.tolist())
    builder.line.extend(n for n, _ in rows)
    return True


def _add_row(builder: PointBuilder, layout: _Layout, n: int, s: str) -> None:
    """Parse one data row and append its CL point."""
    src = builder.path
    fields = _split(s, layout.sep)
    if len(fields) != layout.ncols:
        raise InputError(src, n, f"row has {len(fields)} field{'s' if len(fields) != 1 else ''}, "
                         f"the header has {layout.ncols} columns")

    def value(role: str) -> float:
        text = _number_text(fields[layout.index[role]], layout.sep)
        what = f"column {_shown(layout.label[role])}"
        return parse_float(text, src, n, what) * layout.scale[role]

    P = (value("x"), value("y"), value("z"))
    O = check_axis((value("i"), value("j"), value("k")), src, n) if layout.has_orientation \
        else _VERTICAL
    feed = math.nan
    if "feed" in layout.index:
        feed = value("feed")
        if feed <= 0:
            raise InputError(src, n, f"column {_shown(layout.label['feed'])}: feed {feed:g} must "
                             "be positive")
    if not builder.P:
        feed = math.nan  # nothing arrives at the start point
    builder.add_point(P, O, FEED, feed, n)
