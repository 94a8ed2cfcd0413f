"""Readers of CAM toolpaths (CSV, APT CLDATA, G-code) and writers of NC programs and reports."""
from __future__ import annotations

from pathlib import Path

from ..errors import InputError
from ..toolpath import Toolpath

_EXT = {
    ".csv": "csv", ".txt": None,
    ".apt": "apt", ".cl": "apt", ".cls": "apt", ".cldata": "apt", ".aptsource": "apt",
    ".nc": "gcode", ".ngc": "gcode", ".gcode": "gcode", ".tap": "gcode", ".cnc": "gcode",
    ".mpf": "gcode", ".spf": "gcode", ".eia": "gcode", ".h": None, ".iso": "gcode", ".gc": "gcode",
}


def detect_format(path: str | Path) -> str:
    """Guess the toolpath format from the file name, then from its first statements."""
    p = Path(path)
    fmt = _EXT.get(p.suffix.lower())
    if fmt:
        return fmt
    from .common import sniff_format

    return sniff_format(p)


def read_toolpath(path: str | Path, fmt: str | None = None, kinematics=None,
                  tcp: bool | None = None, start_z_mm: float | None = None,
                  ignore_words=(), initial_motion: str | None = None) -> Toolpath:
    """Read a toolpath file.

    Parameters
    ----------
    path : path of the CSV, APT or G-code file.
    fmt : ``"csv"``, ``"apt"`` or ``"gcode"``; guessed from the file when None.
    kinematics : machine kinematics (needed for G-code with rotary words).
    tcp : force (True) or forbid (False) tool-centre-point interpretation of G-code;
        None detects it from the program (G43.4, G43.5, G234, TRAORI, M428).
    start_z_mm : G-code that never programs Z, on an xy/xyz machine: its Z [mm] (default 0).
    ignore_words : G-code address letters whose unknown or unused words are dropped with a
        warning instead of refused (``--ignore-word``).
    initial_motion : G-code: the control's power-on motion mode, ``"G0"`` or ``"G1"``, for axis
        words before any G0/G1 (``--initial-motion``); None refuses them.
    """
    from .gcode import check_ignore_words

    check_ignore_words(ignore_words)
    fmt = fmt or detect_format(path)
    if fmt == "csv":
        from .csv import read_csv

        return read_csv(path)
    if fmt == "apt":
        from .apt import read_apt

        return read_apt(path)
    if fmt == "gcode":
        from .gcode import read_gcode

        return read_gcode(path, kinematics=kinematics, tcp=tcp, start_z_mm=start_z_mm,
                          ignore_words=ignore_words, initial_motion=initial_motion)
    raise InputError(str(path), None, f"unknown toolpath format {fmt!r} (use csv, apt or gcode)")
