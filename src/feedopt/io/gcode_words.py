"""G-code words: the address letters and G-code groups feedopt knows, and a block's tokens.

Splits a line into typed words (letter, value) with clear errors for what a control refuses;
:mod:`feedopt.io.gcode` interprets the blocks with the program's modal state.
"""
from __future__ import annotations

import re
from dataclasses import dataclass, field

from ..errors import InputError
from .common import parse_float

#: address letters feedopt understands (others, e.g. E, U, V, W, are errors)
ALLOWED_LETTERS = frozenset("NGMTSFXYZABCIJKRHDPQLO")
# G codes are keyed by 10 * value (G43.4 -> 434) so that G1, G01 and G1.0 are one code.
_G_GROUP = {
    0: "motion", 10: "motion", 20: "motion", 30: "motion",
    40: "nonmodal", 100: "nonmodal", 280: "nonmodal", 281: "nonmodal", 300: "nonmodal",
    301: "nonmodal", 520: "nonmodal", 530: "nonmodal", 920: "nonmodal", 921: "nonmodal",
    922: "nonmodal", 923: "nonmodal",
    50: "smoothing", 51: "smoothing", 80: "smoothing", 90: "exactstop",
    150: "polar",
    170: "plane", 180: "plane", 190: "plane",
    200: "units", 210: "units",
    400: "comp", 410: "comp", 411: "comp", 420: "comp", 421: "comp",
    430: "length", 431: "length", 432: "length", 434: "length", 435: "length", 440: "length",
    490: "length", 2340: "length",
    500: "scaling", 501: "mirror", 690: "rotation",
    540: "offset", 541: "offset", 550: "offset", 560: "offset", 570: "offset", 580: "offset",
    590: "offset", 591: "offset", 592: "offset", 593: "offset",
    610: "pathmode", 611: "pathmode", 620: "pathmode", 630: "pathmode", 640: "pathmode",
    730: "motion", 740: "motion", 760: "motion", 800: "cancel",
    810: "motion", 820: "motion", 830: "motion", 840: "motion", 850: "motion", 860: "motion",
    870: "motion", 880: "motion", 890: "motion",
    900: "distance", 910: "distance", 901: "arcdistance", 911: "arcdistance",
    930: "feedmode", 940: "feedmode",
    960: "spindle", 970: "spindle", 980: "retract", 990: "retract",
}
_UNSUPPORTED_G = {
    160: "polar coordinate programming (G16)", 510: "scaling (G51)",
    511: "mirror imaging (G51.1)", 680: "coordinate rotation (G68)",
    682: "tilted working plane (G68.2)", 683: "tilted working plane (G68.3)",
    684: "tilted working plane (G68.4)", 950: "feed per revolution (G95)",
}

_WORD = re.compile(r"([A-Za-z])[ \t]*([-+0-9.]*)")
_NONFINITE = re.compile(r"[ \t]*([-+]?(?:nan|inf(?:inity)?))(?![a-z])", re.IGNORECASE)
_KEYWORD = re.compile(r"(traori|trafoof)(?![a-z])", re.IGNORECASE)
#: a program name heading the program: O and a letter (Sinumerik's ORI... and OFFN are
#: keywords, not names); O with a number is an ordinary O word
_PROGRAM_NAME = re.compile(r"(?:N\d+[ \t]*)?O[ \t]*(?!RI|FFN)[A-Za-z]", re.IGNORECASE)
_PROGRAM_END = re.compile(r"(?<![A-Z])M[ \t]*0*(?:2|30)(?![0-9.])", re.IGNORECASE)
_O_CONTROL = re.compile(r"[ \t]*(?:<|(sub|endsub|call|return|if|elseif|else|endif|do|while|"
                        r"endwhile|repeat|endrepeat|break|continue)(?![a-z]))", re.IGNORECASE)


@dataclass
class _Block:
    """One block split into words and comments, in source order."""

    line: int
    raw: str
    items: list[tuple[str, str]] = field(default_factory=list)
    g: list[int] = field(default_factory=list)
    m: list[float] = field(default_factory=list)
    words: dict[str, float] = field(default_factory=dict)
    keywords: list[str] = field(default_factory=list)
    delete: bool = False
    #: words dropped at reading because ``ignore_words`` named their unknown letter
    ignored: list[str] = field(default_factory=list)

    def has(self, letters) -> bool:
        return any(a in self.words for a in letters)


def _scan(text: str, path: str, n: int, ignore: frozenset = frozenset()
          ) -> tuple[list[tuple[str, str]], bool]:
    """Split a block into ``("w", "X-1.5")``, ``("k", "TRAORI")`` and ``("c", "(note)")`` items."""
    items: list[tuple[str, str]] = []
    i, end = 0, len(text)
    while i < end and text[i].isspace():
        i += 1
    delete = i < end and text[i] == "/"
    if delete:
        i += 1
    while i < end:
        ch = text[i]
        if ch.isspace():
            i += 1
        elif ch == "(":
            j = text.find(")", i + 1)
            if j < 0:
                raise InputError(path, n, "unclosed comment: '(' without ')'")
            items.append(("c", text[i:j + 1]))
            i = j + 1
        elif ch == ";":
            # A bare ';' is how Fanuc listings show the end-of-block code, not a comment.
            if text[i + 1:].strip():
                items.append(("c", text[i:].rstrip()))
            break
        elif ch.isascii() and ch.isalpha():
            i = _scan_word(text, i, items, path, n, ignore)
        else:
            raise InputError(path, n, _bad_char_message(text, i))
    return items, delete


def _scan_word(text: str, i: int, items: list, path: str, n: int,
               ignore: frozenset = frozenset()) -> int:
    """Append the word starting at ``text[i]`` (a letter) to ``items``; return where it ends."""
    m = _KEYWORD.match(text, i)
    if m:
        items.append(("k", m.group(1).upper()))
        return m.end()
    m = _WORD.match(text, i)
    letter, value = m.group(1).upper(), m.group(2)
    stop = m.end()
    if letter not in ALLOWED_LETTERS:
        shown = text[i:stop].replace(" ", "").replace("\t", "") or letter
        if letter in ignore:
            items.append(("x", shown))
            return stop
        raise InputError(path, n, f"unknown word {shown!r}: feedopt reads the addresses "
                         f"{' '.join(sorted(ALLOWED_LETTERS))} (--ignore-word {letter} drops "
                         f"{letter} words)")
    if letter == "O" and _O_CONTROL.match(text, stop):
        raise InputError(path, n, f"O-word subroutines and control flow ({text.strip()!r}) are "
                         "not supported; post the program without subroutines")
    if not value:
        if stop < len(text) and text[stop] in "#[":
            raise InputError(path, n, _bad_char_message(text, stop))
        nf = _NONFINITE.match(text, stop)
        if nf:
            parse_float(nf.group(1), path, n, f"word {letter}")
        raise InputError(path, n, f"truncated word {letter!r}: the address has no number")
    items.append(("w", letter + value))
    return stop


def _bad_char_message(text: str, i: int) -> str:
    ch = text[i]
    if ch == "#":
        return "LinuxCNC parameters ('#') are not supported; post the program with plain numbers"
    if ch in "[]":
        return "expressions ('[ ]') are not supported; post the program with plain numbers"
    if ch == ")":
        return "')' without '('"
    if ch in "+-.0123456789":
        num = re.match(r"[-+0-9.]+", text[i:]).group(0)
        return f"number {num!r} without an address letter"
    return f"unexpected character {ch!r}"


def _g_key(value: str, path: str, n: int) -> int:
    v = parse_float(value, path, n, f"word G{value}")
    if not 0 <= v < 1e6:  # round(v * 10) overflows for v near the float maximum
        raise InputError(path, n, f"unknown G code G{value}")
    key = round(v * 10)
    if abs(v * 10 - key) > 1e-6 or key < 0:
        raise InputError(path, n, f"unknown G code G{value}")
    return key


def _g_name(key: int) -> str:
    return f"G{key // 10}" + (f".{key % 10}" if key % 10 else "")


def _parse_block(text: str, path: str, n: int, ignore: frozenset = frozenset()) -> _Block | None:
    """Tokenise and type one block; None for a block with nothing in it."""
    items, delete = _scan(text, path, n, ignore)
    ignored = [tok for kind, tok in items if kind == "x"]
    if ignored:
        items = [it for it in items if it[0] != "x"]
    if not items:
        return None
    b = _Block(line=n, raw=_raw(items, delete) if ignored else text.strip(), items=items,
               delete=delete, ignored=ignored)
    for kind, tok in items:
        if kind == "k":
            b.keywords.append(tok)
        elif kind == "w":
            _type_word(b, tok[0], tok[1:], path, n)
    return b


def _raw(items: list[tuple[str, str]], delete: bool) -> str:
    """The block's text rebuilt from its items (after words were dropped from it)."""
    return ("/" if delete else "") + " ".join(tok for _, tok in items)


def _type_word(b: _Block, letter: str, value: str, path: str, n: int) -> None:
    if letter == "G":
        key = _g_key(value, path, n)
        if key in _UNSUPPORTED_G:
            raise InputError(path, n, f"{_UNSUPPORTED_G[key]} is not supported")
        if key not in _G_GROUP:
            raise InputError(path, n, f"unknown G code G{value} (not supported by feedopt's "
                             "G-code reader)")
        b.g.append(key)
    elif letter == "M":
        b.m.append(parse_float(value, path, n, f"word M{value}"))
    else:
        if letter in b.words:
            raise InputError(path, n, f"word {letter} appears twice in the block")
        b.words[letter] = parse_float(value, path, n, f"word {letter}{value}")
