"""Tests of the G-code reader against hand-computed geometry, kinematics round trips and a real
LinuxCNC program."""
from __future__ import annotations

import math
import re
import textwrap
import time

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from feedopt.errors import FeedoptError, InputError
from feedopt.io.gcode import read_gcode
from feedopt.kinematics import Kinematics
from feedopt.toolpath import FEED, RAPID, START

AC = Kinematics("ac-table", (70.0, 120.0))
BC = Kinematics("bc-table", (50.0, 80.0))


def write(tmp_path, text: str, name: str = "t.ngc"):
    p = tmp_path / name
    p.write_text(textwrap.dedent(text).lstrip("\n"))
    return p


def read(tmp_path, text: str, **kw):
    return read_gcode(write(tmp_path, text), **kw)


def texts(tp):
    return [s.text for s in tp.statements]


# -- syntax ----------------------------------------------------------------------------------

def test_word_syntax_variants(tmp_path):
    tp = read(tmp_path, """
        %
        O0001 (SYNTAX)
        n10 g21 g90
        N20 G 0 X .5 Y-.5 Z1.
        G1X-1.5Y2F100
        /G01 X -1.5 Y 3 (two) (comments) ; and a tail
        g1 x+2 y3 z1
        %
        G1 X99 (after the closing tape mark: ignored)
        """)
    np.testing.assert_allclose(tp.P_mm, [[0.5, -0.5, 1.0], [-1.5, 2.0, 1.0], [-1.5, 3.0, 1.0],
                                         [2.0, 3.0, 1.0]], atol=0)
    assert tp.move.tolist() == [RAPID, FEED, FEED, FEED]
    np.testing.assert_array_equal(tp.feed_mm_min[1:], [100.0, 100.0, 100.0])
    assert tp.line.tolist() == [4, 5, 6, 7]
    assert texts(tp) == ["O0001 (SYNTAX)", "/(two) (comments) ; and a tail"]
    assert any("block delete" in w and ":6:" in w for w in tp.warnings)
    assert tp.fmt == "gcode" and tp.units == "mm"


def test_statements_and_their_places(tmp_path):
    tp = read(tmp_path, """
        (first comment)
        G17  G40   G90 G94
        T1 M6
        N10 G0 X0 Y0 S1000 M3
        G43 H1 Z5. M8
        G1 Z-1 F100 (plunge)
        N30
        M5
        M30
        """)
    got = [(s.index, s.line, s.text) for s in tp.statements]
    assert got == [
        (0, 1, "(first comment)"),
        (0, 2, "G17 G40"),              # spacing normalised, G90 G94 dropped
        (0, 3, "T1 M6"),
        (0, 4, "N10 G0 X0 Y0 S1000 M3"),  # before Z is known: verbatim
        (0, 5, "G43 H1 M8"),            # mixed block: statement before its point
        (1, 6, "(plunge)"),
        (2, 8, "M5"),
        (2, 9, "M30"),
    ]
    np.testing.assert_array_equal(tp.P_mm, [[0, 0, 5], [0, 0, -1]])
    assert tp.line.tolist() == [5, 6]


def test_end_of_block_m_codes_stand_after_their_move(tmp_path):
    # M0 M1 M2 M30 M60 M5 M9 act after the block's motion; M3 M4 M7 M8, S and T before it
    tp = read(tmp_path, """
        G0 X0 Y0 Z0
        G1 X10 F100 S2000 M3 M8
        G1 Y10 M5 M9
        G2 X0 Y0 I-5 J-5 M0
        G1 X0 Y10 M30
        """)
    got = [(s.index, s.line, s.text) for s in tp.statements]
    n = len(tp)
    arc_end = n - 1  # the arc's points end at the point before the last move
    assert got == [(1, 2, "S2000 M3 M8"), (3, 3, "M5 M9"), (arc_end, 4, "M0"), (n, 5, "M30")]
    np.testing.assert_allclose(tp.P_mm[-1], [0, 10, 0])
    assert tp.line[-1] == 5


def test_lines_after_program_end_are_kept_verbatim(tmp_path):
    tp = read(tmp_path, """
        G0 X0 Y0 Z0
        G1 X1 F10
        M30
        G1 X5 Y5
        (tail)
        """)
    assert len(tp) == 2
    assert texts(tp)[-2:] == ["G1 X5 Y5", "(tail)"]
    assert any(":3:" in w and "2 lines after the program end" in w for w in tp.warnings)


def test_fanuc_end_of_block_marks_are_not_comments(tmp_path):
    tp = read(tmp_path, "G17;\nG0 X0 Y0 Z0 ;\nG1 X1 F100; cut\n")
    assert texts(tp) == ["G17", "; cut"]
    assert len(tp) == 2


def test_non_motion_axis_words_are_not_moves(tmp_path):
    # Fanuc dwell G4 X is seconds; G92 re-labels the position, so X is unknown afterwards.
    tp = read(tmp_path, """
        G0 X0 Y0 Z10
        G4 X1.5
        G1 Y1 F100
        G92 X0
        G0 Y2
        G0 X5
        G1 Y3
        """)
    assert texts(tp) == ["G4 X1.5", "G92 X0", "G0 Y2"]
    np.testing.assert_array_equal(tp.P_mm, [[0, 0, 10], [0, 1, 10], [5, 2, 10], [5, 3, 10]])
    assert tp.move.tolist() == [RAPID, FEED, RAPID, FEED]


BAD_WORDS = [
    ("G1 X1.2.3", "X1.2.3"),
    ("G1 X--1", "X--1"),
    ("G1 Xnan", "nan"),
    ("G1 X inf", "inf"),
    ("G1 X1" + "0" * 400, "finite"),
    ("G1 X", "'X'"),
    ("G1 X1 Y", "'Y'"),
    ("G1 E5", "E5"),
    ("G0 U3", "U3"),
    ("G7 X1", "G7"),
    ("G95 G1 X1 F0.1", "G95"),
    ("G51 X0 Y0 P2", "G51"),
    ("G68 X0 Y0 R30", "G68"),
    ("#1 = 5", "'#'"),
    ("G1 X[1+2]", "'[ ]'"),
    ("o100 sub", "o100 sub"),
    ("O100 CALL", "O100 CALL"),
    ("o<probe> call", "o<probe> call"),
    ("M98 P1000", "M98"),
    ("G1 X1 (unclosed", "'('"),
    ("G1 X1 )", "')'"),
    ("G1 X1 5", "'5'"),
    ("G1 X1 = 2", "'='"),
    ("G0 G1 X1", "G0 and G1"),
    ("G1 X1 X2", "X appears twice"),
    ("G1 X1 I2", "I J K"),
    ("G1 X1 R2", "R word"),
    ("G1 X1 F-5", "F-5"),
    ("O12 G1 X1", "O word"),
    ("I5", "I J K R words"),
    ("G5.1 X1 Y1 I1 J1", "G5.1 spline"),
]


@pytest.mark.parametrize("bad, word", BAD_WORDS)
def test_malformed_blocks_are_errors_naming_line_and_word(tmp_path, bad, word):
    p = write(tmp_path, f"G21 G90\nG0 X0 Y0 Z0\n{bad}\nG0 X9\n")
    with pytest.raises(InputError) as exc:
        read_gcode(p)
    msg = str(exc.value)
    assert msg.startswith(f"{p}:3: ")
    assert word.lower() in msg.lower()


def test_tape_leader_before_the_first_percent_is_skipped(tmp_path):
    """NX writes an information listing, then '%', then the program named by an O word with
    letters; the control skips the leader up to the first '%'."""
    p = write(tmp_path, "Information listing created by\tuser\n"
                        "Date\tMon Dec 15 10:00:00 2025\n"
                        "\n"
                        "%\n"
                        "OFinal ToolPath\n"
                        "G21 G90 G17\n"
                        "G0 X0 Y0 Z5\n"
                        "G1 Z0 F100\n"
                        "G1 X10 Y2\n"
                        "M30\n"
                        "%\n")
    tp = read_gcode(p)
    np.testing.assert_array_equal(tp.P_mm, [[0, 0, 5], [0, 0, 0], [10, 2, 0]])
    assert tp.line.tolist() == [7, 8, 9]
    # the name is a statement (as a comment, so any control takes it), not a word or motion
    assert texts(tp) == ["(OFinal ToolPath)", "G17", "M30"]
    leader = [w for w in tp.warnings if "leader" in w]
    assert len(leader) == 1 and leader[0].startswith(f"{p}:1: skipped 2 lines")


def test_format_is_sniffed_past_a_tape_leader(tmp_path):
    from feedopt.io import detect_format

    p = write(tmp_path, "Information listing created by\tuser\n%\nOFinal ToolPath\nG0 X0 Y0 Z0\n",
              name="t.ptp")
    assert detect_format(p) == "gcode"
    q = write(tmp_path, "hello\nworld\n", name="u.ptp")
    with pytest.raises(InputError, match="cannot tell the format"):
        detect_format(q)


def test_text_before_a_percent_is_the_program_when_nothing_follows(tmp_path):
    # a closing '%' only (no leader): the text before it is the program, read as today
    tp = read(tmp_path, "G0 X0 Y0 Z0\nG1 X1 F10\n%\n")
    assert len(tp) == 2 and not tp.warnings
    # a program with its end (M30) before a '%' and a note after it is not a leader either
    tp = read(tmp_path, "G0 X0 Y0 Z0\nG1 X1 F10\nM30\n%\n(note)\n")
    assert len(tp) == 2 and texts(tp) == ["M30"]


def test_without_a_percent_a_leader_is_read_as_program_text(tmp_path):
    """No '%' line: nothing is skipped, so the listing is an error on its first line, as today."""
    p = write(tmp_path, "Information listing created by\tuser\nG0 X0 Y0 Z0\nG1 X1 F10\n")
    with pytest.raises(InputError, match=rf"^{re.escape(str(p))}:1: "):
        read_gcode(p)


def test_program_names(tmp_path):
    # a program number is an O word, as before; a name (O and letters) heads the program
    tp = read(tmp_path, "O1234 (BRACKET)\nG0 X0 Y0 Z0\nG1 X1 F10\n")
    assert texts(tp) == ["O1234 (BRACKET)"] and len(tp) == 2
    tp = read(tmp_path, "(header)\nN5 OPart (side 1)\nG0 X0 Y0 Z0\nG1 X1 F10\n")
    assert texts(tp) == ["(header)", "(N5 OPart [side 1])"] and len(tp) == 2
    # not the first block: O and letters is no name there, but a bad word, as before
    with pytest.raises(InputError, match=r":2: truncated word 'O'"):
        read(tmp_path, "G0 X0 Y0 Z0\nOFinal\nG1 X1 F10\n")
    # Sinumerik orientation keywords are not names
    with pytest.raises(InputError, match=r":1: "):
        read(tmp_path, "ORIWKS\nG0 X0 Y0 Z0\nG1 X1 F10\n")


def test_not_a_program(tmp_path):
    with pytest.raises(InputError, match="no CL points"):
        read(tmp_path, "(only a comment)\nM30\n")
    with pytest.raises(FeedoptError, match="chord tolerance"):
        read(tmp_path, "G0 X0 Y0 Z0\nG0 X1\n", chord_tol_mm=0.0)


_TOKENS = st.sampled_from(["G0", "G1", "G2", "G3", "G17", "G18", "G19", "G20", "G21", "G53",
                           "G81", "G80", "G90", "G91", "G93", "G94", "G43.4", "G49", "M428",
                           "M30", "X", "Y", "Z", "I", "J", "K", "R", "F", "A", "C", "B", "(", ")",
                           ";", "#", "%", "/", " ", "-", ".", "1", "5", "0", "nan", "\n"])


@settings(max_examples=150, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.lists(_TOKENS, min_size=1, max_size=60))
def test_any_text_gives_a_toolpath_or_an_input_error(tmp_path, tokens):
    p = tmp_path / "fuzz.ngc"
    p.write_text("G0 X0 Y0 Z0\n" + "".join(tokens) + "\n")
    try:
        tp = read_gcode(p, kinematics=AC)
    except InputError:
        return
    assert np.isfinite(tp.P_mm).all() and np.isfinite(tp.O).all()
    feed = tp.feed_mm_min[tp.move == FEED]
    assert np.all(feed >= 0)


# -- modal state -----------------------------------------------------------------------------

def test_inch_program_is_read_in_mm(tmp_path):
    tp = read(tmp_path, """
        G20 G90 G17
        G0 X1 Y2 Z0.5
        G1 X2 F10
        G3 X3 Y3 R1
        """)
    assert tp.units == "inch"
    assert texts(tp) == ["G17"]  # G20 G90 are resolved here, not passed to the writer
    np.testing.assert_allclose(tp.P_mm[:2], [[25.4, 50.8, 12.7], [50.8, 50.8, 12.7]], rtol=1e-15)
    np.testing.assert_allclose(tp.P_mm[-1], [76.2, 76.2, 12.7], rtol=1e-15)
    np.testing.assert_allclose(tp.feed_mm_min[1:], 254.0, rtol=1e-12)
    # The R1 (inch) arc from (2, 2) to (3, 3) centres on (2, 3): every point 25.4 mm from it.
    arc = tp.P_mm[tp.line == 4]
    np.testing.assert_allclose(np.hypot(arc[:, 0] - 50.8, arc[:, 1] - 76.2), 25.4, atol=1e-9)


def test_incremental_mode_moves_every_axis_incl_rotary(tmp_path):
    tp = read(tmp_path, """
        G90 G0 X10 Y10 Z10 A0 C350
        G91 G1 X1 Y-2 Z0.5 C10 F100
        X1 A5 C370
        G90 G1 X0 F100
        """, kinematics=AC)
    np.testing.assert_allclose(tp.axes[:, :3], [[10, 10, 10], [11, 8, 10.5], [12, 8, 10.5],
                                                [0, 8, 10.5]], atol=1e-12)
    np.testing.assert_allclose(np.degrees(tp.axes[:, 3:]), [[0, 350], [0, 360], [5, 730],
                                                            [5, 730]], atol=1e-9)
    assert tp.axis_names == ("X", "Y", "Z", "A", "C")
    assert tp.statements == ()


def test_incremental_from_unknown_position_is_an_error(tmp_path):
    with pytest.raises(InputError, match=r":2: incremental \(G91\) Z"):
        read(tmp_path, "G0 X0 Y0\nG91 G0 Z1\n")


def test_g94_feed_is_modal_and_g0_has_none(tmp_path):
    tp = read(tmp_path, """
        G0 X0 Y0 Z0
        G1 X1 F250
        Y1
        G0 X5
        G1 X6
        F300
        X7
        """)
    assert tp.move.tolist() == [RAPID, FEED, FEED, RAPID, FEED, FEED]
    np.testing.assert_array_equal(tp.feed_mm_min[[1, 2, 4, 5]], [250, 250, 250, 300])
    assert np.isnan(tp.feed_mm_min[[0, 3]]).all()


def test_feed_move_needs_a_feed(tmp_path):
    with pytest.raises(InputError, match=r":2: feed move without a feed rate"):
        read(tmp_path, "G0 X0 Y0 Z0\nG1 X1\n")
    with pytest.raises(InputError, match=r":2: feed move with zero feed"):
        read(tmp_path, "G0 X0 Y0 Z0\nG1 X1 F0\n")
    # A change of feed mode clears F, as in LinuxCNC.
    with pytest.raises(InputError, match=r":5: feed move without a feed rate"):
        read(tmp_path, "G0 X0 Y0 Z0\nG1 X1 F100\nG93 G1 X2 F5\nG94\nG1 X3\n")


def test_g93_inverse_time_feed_is_tooltip_length_times_f(tmp_path):
    tp = read(tmp_path, """
        G0 X0 Y0 Z0
        G93 G1 X3 Y4 F20
        G1 Z-1 F6
        G2 X13 Y4 I5 J0 F0.5
        G94 G1 X11 F700
        """)
    assert tp.move.tolist()[:3] == [RAPID, FEED, FEED]
    np.testing.assert_allclose(tp.feed_mm_min[1:3], [5 * 20, 1 * 6], rtol=1e-14)
    # Half circle of radius 5 (exact length 5*pi), whatever its linearisation.
    arc = tp.line == 4
    np.testing.assert_allclose(tp.feed_mm_min[arc], 5 * math.pi * 0.5, rtol=1e-12)
    assert tp.feed_mm_min[-1] == 700.0


def test_g93_needs_f_on_every_feed_block(tmp_path):
    with pytest.raises(InputError, match=r":3: G93 inverse-time feed move without F"):
        read(tmp_path, "G0 X0 Y0 Z0\nG93 G1 X1 F10\nG1 X2\n")


def test_g93_non_tcp_uses_the_tooltip_chord(tmp_path):
    tp = read(tmp_path, """
        G0 X0 Y0 Z0 A10 C20
        G93 G1 X5 A20 C40 F3
        """, kinematics=AC)
    chord = np.linalg.norm(tp.P_mm[1] - tp.P_mm[0])
    assert chord > 20  # the rotaries swing the tooltip far more than the 5 mm of X
    assert tp.feed_mm_min[1] == pytest.approx(3 * chord, rel=1e-12)


def test_cutter_compensation_is_warned(tmp_path):
    tp = read(tmp_path, "G0 X0 Y0 Z0\nG41 D1 G1 X5 F100\nG40 G0 X0\n")
    assert "G41 D1" in texts(tp)
    assert any(":2: cutter radius compensation" in w for w in tp.warnings)


# -- arcs ------------------------------------------------------------------------------------

# The arc plane's right-handed frame (e1, e2, n): G2 turns clockwise seen from +n.
PLANES = {
    "G17": (np.array([1.0, 0, 0]), np.array([0, 1.0, 0]), "IJ"),
    "G18": (np.array([0, 0, 1.0]), np.array([1.0, 0, 0]), "KI"),
    "G19": (np.array([0, 1.0, 0]), np.array([0, 0, 1.0]), "JK"),
}
R_ARC = 5.0
C2 = np.array([3.0, -2.0])
S2 = C2 + R_ARC * np.array([math.cos(math.radians(30)), math.sin(math.radians(30))])
E2 = C2 + R_ARC * np.array([math.cos(math.radians(120)), math.sin(math.radians(120))])
H = 7.0  # the normal coordinate of the arc


def to_xyz(plane: str, a: float, b: float, h: float = H) -> np.ndarray:
    e1, e2, _ = PLANES[plane]
    return a * e1 + b * e2 + h * np.cross(e1, e2)


def words(p: np.ndarray) -> str:
    # repr round-trips, so the reader sees exactly these floats
    return " ".join(f"{k}{float(v)!r}" for k, v in zip("XYZ", p))


def signed_angles(pts: np.ndarray, centre: np.ndarray, n: np.ndarray) -> np.ndarray:
    a, b = pts[:-1] - centre, pts[1:] - centre
    return np.arctan2(np.cross(a, b) @ n, np.einsum("ij,ij->i", a, b))


def check_arc(pts, centre, n, start, end, sweep, tol):
    """The points are a polyline along the circle through start..end turning by ``sweep``."""
    full = np.vstack([start, pts])
    rel = full - centre
    np.testing.assert_allclose(rel @ n, 0.0, atol=1e-9)
    np.testing.assert_allclose(np.linalg.norm(rel, axis=1), R_ARC, atol=1e-9)
    assert np.array_equal(pts[-1], end)
    assert signed_angles(full, centre, n).sum() == pytest.approx(sweep, abs=1e-9)
    half = np.linalg.norm(np.diff(full, axis=0), axis=1) / 2
    sagitta = R_ARC - np.sqrt(R_ARC ** 2 - half ** 2)
    assert sagitta.max() <= tol * (1 + 1e-9)
    assert sagitta.max() >= tol / 4  # and not needlessly dense


# (code, R sign or None for I J K) -> centre is C2 or its mirror image over the chord, sweep
ARC_CASES = {
    ("G3", None): (False, 90), ("G2", None): (False, -270),
    ("G3", +1): (False, 90), ("G2", -1): (False, -270),
    ("G3", -1): (True, 270), ("G2", +1): (True, -90),
}


@pytest.mark.parametrize("plane", list(PLANES))
@pytest.mark.parametrize("code, rsign", list(ARC_CASES))
def test_arc_geometry(tmp_path, plane, code, rsign):
    mirrored, sweep_deg = ARC_CASES[(code, rsign)]
    tol = 0.001
    start, end = to_xyz(plane, *S2), to_xyz(plane, *E2)
    if rsign is None:
        ci, cj = C2 - S2
        centre_words = f"{PLANES[plane][2][0]}{float(ci)!r} {PLANES[plane][2][1]}{float(cj)!r}"
    else:
        centre_words = f"R{rsign * R_ARC:g}"
    c2 = S2 + E2 - C2 if mirrored else C2
    tp = read(tmp_path, f"{plane}\nG0 {words(start)}\n{code} {words(end)} {centre_words} F100\n",
              chord_tol_mm=tol)
    pts = tp.P_mm[tp.line == 3]
    assert (tp.move[tp.line == 3] == FEED).all()
    n = np.cross(PLANES[plane][0], PLANES[plane][1])
    check_arc(pts, to_xyz(plane, *c2), n, start, end, math.radians(sweep_deg), tol)


@pytest.mark.parametrize("tol", [0.1, 1e-4])
def test_full_circle(tmp_path, tol):
    start = to_xyz("G17", *S2)
    ci, cj = C2 - S2
    prog = f"G17 G0 {words(start)}\nG2 {words(start)} I{float(ci)!r} J{float(cj)!r} F50\n"
    tp = read(tmp_path, prog, chord_tol_mm=tol)
    check_arc(tp.P_mm[1:], to_xyz("G17", *C2), np.array([0, 0, 1.0]), start, start,
              -2 * math.pi, tol)


def test_helix_and_turns(tmp_path):
    start, end = to_xyz("G18", *S2, h=0.0), to_xyz("G18", *E2, h=-9.0)
    ck, ci = C2 - S2
    prog = f"G18 G0 {words(start)}\nG3 {words(end)} I{float(ci)!r} K{float(ck)!r} P2 F50\n"
    tp = read(tmp_path, prog)
    pts = np.vstack([start, tp.P_mm[1:]])
    n = np.array([0, 1.0, 0])
    centre = to_xyz("G18", *C2, h=0.0)
    height = (pts - centre) @ n
    flat = pts - np.outer(height, n)
    np.testing.assert_allclose(np.linalg.norm(flat - centre, axis=1), R_ARC, atol=1e-9)
    turned = np.concatenate([[0.0], np.cumsum(signed_angles(flat, centre, n))])
    sweep = math.radians(360 + 90)
    assert turned[-1] == pytest.approx(sweep, abs=1e-9)
    # The normal axis (Y) moves in proportion to the angle turned.
    np.testing.assert_allclose(height, -9.0 * turned / sweep, atol=1e-9)
    assert np.array_equal(tp.P_mm[-1], end)


def test_absolute_arc_centre_g90_1(tmp_path):
    tp = read(tmp_path, "G90.1 G0 X10 Y0 Z0\nG3 X0 Y10 I0 J0 F100\n")
    np.testing.assert_allclose(np.hypot(tp.P_mm[:, 0], tp.P_mm[:, 1]), 10.0, atol=1e-12)
    assert np.all(tp.P_mm[1:, 0] < 10) and np.all(tp.P_mm[1:, 1] > 0)


@pytest.mark.parametrize("block, message", [
    ("G2 X10 Y0 I5.1 J0", "inconsistent arc"),
    ("G2 X10 Y0 R4.9", "too small"),
    ("G2 X0 Y0 R5", "full circle"),
    ("G2 X10 Y0", "arc without I J or R"),
    ("G2 X10 Y0 I5 K1", "K word on a G17"),
    ("G2 X10 Y0 I5 R5", "both R and I J K"),
    ("G2 X10 Y0 I5 P1.5", "P1.5"),
])
def test_bad_arcs(tmp_path, block, message):
    with pytest.raises(InputError) as exc:
        read(tmp_path, f"G0 X0 Y0 Z0\n{block} F100\n")
    assert ":2: " in str(exc.value) and message in str(exc.value)


def test_slightly_inconsistent_arc_radius_is_accepted(tmp_path):
    # CAM output rounded to 3 decimals: the end radius is 0.0015 mm off.
    tp = read(tmp_path, "G0 X0 Y0 Z0\nG2 X10.0015 Y0 I5 J0 F100\n")
    assert np.array_equal(tp.P_mm[-1], [10.0015, 0, 0])


def _spiral_check(tp, line, start, centre, r0, r1, sweep, tol):
    """The points of ``line`` start after ``start``, end exactly at its end, lie on the spiral
    r = r0 + (r1 - r0) * turned / sweep about ``centre`` (XY) and stay within ``tol`` of it."""
    k = np.flatnonzero(tp.line == line)
    np.testing.assert_array_equal(tp.P_mm[k[0] - 1], start)  # the arc starts where the tool is
    pts = tp.P_mm[np.concatenate([[k[0] - 1], k])]
    rel = pts[:, :2] - centre
    turned = np.concatenate([[0.0], np.cumsum(signed_angles(
        np.column_stack([pts[:, :2], np.zeros(len(pts))]), np.append(centre, 0.0),
        np.array([0, 0, 1.0])))])
    assert turned[-1] == pytest.approx(sweep, abs=1e-9)
    np.testing.assert_allclose(np.linalg.norm(rel, axis=1), r0 + (r1 - r0) * turned / sweep,
                               rtol=0, atol=1e-9)
    # each chord stays within tol of the spiral between its ends (sampled densely)
    worst = 0.0
    for a, b, ta, tb in zip(pts[:-1, :2], pts[1:, :2], turned[:-1], turned[1:]):
        th = np.linspace(ta, tb, 201)
        a0 = math.atan2(*(rel[0][::-1]))
        r = r0 + (r1 - r0) * th / sweep
        q = centre + np.column_stack([r * np.cos(a0 + th), r * np.sin(a0 + th)])
        d = b - a
        u = np.clip((q - a) @ d / (d @ d), 0, 1)
        worst = max(worst, float(np.linalg.norm(q - a - np.outer(u, d), axis=1).max()))
    assert worst <= tol * (1 + 1e-6)
    return pts


def test_inch_arc_with_rounded_radii_runs_as_a_spiral(tmp_path):
    """CAM output rounded to 4 decimals in inches: the end radius is 2.6 um longer than the
    start radius (hand-computed below). LinuxCNC accepts up to 2 x 0.001 x sqrt 2 in; so does
    feedopt, and the arc becomes a spiral from one radius to the other."""
    tp = read(tmp_path, "G20 G17 G90 G94\nG0 X.7542 Y.9099 Z0\n"
                        "G03 X.8154 Y.8153 I.0932 J-.0067 F10\n", chord_tol_mm=0.001)
    s, e, c = np.array([.7542, .9099]), np.array([.8154, .8153]), np.array([.7542 + .0932,
                                                                             .9099 - .0067])
    r0, r1 = math.hypot(.0932, -.0067) * 25.4, math.hypot(*(e - c)) * 25.4
    assert 2.5e-3 < r1 - r0 < 2.7e-3  # mm: over today's 2 um / 0.1% window, under LinuxCNC's
    # counter-clockwise from the start's angle to the end's (both hand-computable from I J)
    sweep = (math.atan2(*(e - c)[::-1]) - math.atan2(*(s - c)[::-1])) % (2 * math.pi)
    pts = _spiral_check(tp, 3, np.array([.7542 * 25.4, .9099 * 25.4, 0.0]), c * 25.4, r0, r1,
                        sweep, 0.001)
    np.testing.assert_array_equal(pts[-1], np.array([.8154, .8153, 0.0]) * 25.4)


@pytest.mark.parametrize("units, r, dr, ok", [
    # mm program: 0.0283 mm absolute, or 0.1% of the radius up to 2.83 mm
    ("G21", 1.0, 0.028, True), ("G21", 1.0, 0.029, False),
    ("G21", 100.0, 0.099, True), ("G21", 100.0, 0.101, False),
    ("G21", 5000.0, 2.82, True), ("G21", 5000.0, 2.84, False),  # 0.06%, but over 100 x 0.0283
    # inch program, compared in inches: 0.00283 in absolute (0.0718 mm)
    ("G20", 0.5, 0.0028, True), ("G20", 0.5, 0.0029, False),
])
def test_centre_arc_radius_tolerance_is_linuxcncs(tmp_path, units, r, dr, ok):
    """A quarter turn about (0, 0) from radius r to r + dr, in program units."""
    prog = f"{units} G17 G90\nG0 X{r!r} Y0 Z0\nG3 X0 Y{r + dr!r} I{-r!r} J0 F10\n"
    if not ok:
        with pytest.raises(InputError, match=r":3: inconsistent arc.*LinuxCNC accepts"):
            read(tmp_path, prog)
        return
    tp = read(tmp_path, prog, chord_tol_mm=0.001)
    scale = 25.4 if units == "G20" else 1.0
    _spiral_check(tp, 3, np.array([r * scale, 0, 0]), np.zeros(2), r * scale, (r + dr) * scale,
                  math.pi / 2, 0.001)


def test_spiral_ending_on_the_start_ray_is_a_full_turn(tmp_path):
    tp = read(tmp_path, "G0 X10 Y0 Z0\nG2 X10.02 Y0 I-10 J0 F100\n", chord_tol_mm=0.001)
    _spiral_check(tp, 2, np.array([10.0, 0, 0]), np.zeros(2), 10.0, 10.02, -2 * math.pi, 0.001)


def test_huge_arc_is_refused(tmp_path):
    with pytest.raises(InputError, match=":2: arc would need"):
        read(tmp_path, "G0 X0 Y0 Z0\nG2 X0 Y0 I1000000 J0 F100\n", chord_tol_mm=1e-9)


def test_rotary_word_on_arc_is_an_error(tmp_path):
    with pytest.raises(InputError, match=":2: rotary words on an arc"):
        read(tmp_path, "G0 X0 Y0 Z0 A0 C0\nG2 X10 Y0 I5 C10 F100\n", kinematics=AC)


def test_arc_in_non_tcp_five_axis_mode_is_transformed(tmp_path):
    tp = read(tmp_path, "G0 X0 Y0 Z0 A30 C40\nG3 X10 Y0 I5 J0 F100\n", kinematics=AC)
    P, O = AC.forward(tp.axes)
    np.testing.assert_allclose(tp.P_mm, P, atol=1e-12)
    np.testing.assert_allclose(tp.O, np.broadcast_to(O[0], O.shape), atol=1e-15)
    # A rigid motion of the arc: the tooltip stays on a circle of radius 5.
    d = np.linalg.norm(tp.P_mm - AC.forward([[5, 0, 0, math.radians(30), math.radians(40)]])[0],
                       axis=1)
    np.testing.assert_allclose(d, 5.0, atol=1e-9)


# -- rotary axes and kinematics ----------------------------------------------------------------

def test_rotary_words_need_matching_kinematics(tmp_path):
    prog = "G0 X0 Y0 Z0\nG0 X1 B10\n"
    with pytest.raises(InputError, match=r":2: rotary word B10: .*machine file"):
        read(tmp_path, prog)
    with pytest.raises(InputError, match=r":2: rotary word B10: .*A and C"):
        read(tmp_path, prog, kinematics=AC)
    with pytest.raises(InputError, match=r":2: rotary word B10: .*no rotary axes"):
        read(tmp_path, prog, kinematics=Kinematics("xyz"))


def test_three_axis_program(tmp_path):
    tp = read(tmp_path, "G0 X0 Y0 Z0\nG1 X1 Y2 Z3 F100\n", kinematics=Kinematics("xyz"))
    assert not tp.has_orientation and not tp.tcp
    np.testing.assert_array_equal(tp.O, [[0, 0, 1], [0, 0, 1]])
    assert tp.axis_names == ("X", "Y", "Z")
    np.testing.assert_array_equal(tp.axes, tp.P_mm)


def smooth_poses(n: int, seed: int):
    rng = np.random.default_rng(seed)
    t = np.linspace(0, 1, n)
    c = rng.uniform(0.5, 2, (3, 3))
    P = np.column_stack([40 * np.sin(c[0, 0] * 3 * t + c[0, 1]), 30 * np.cos(c[1, 0] * 2 * t),
                         5 * t + rng.uniform(-1, 1)])
    tilt = np.radians(15 + 30 * np.sin(np.pi * t) ** 2)
    az = np.radians(20) + c[2, 0] * 4 * t
    O = np.column_stack([np.sin(tilt) * np.cos(az), np.sin(tilt) * np.sin(az), np.cos(tilt)])
    return P, O


def program(q: np.ndarray, names: str, head: str = "", feed_mode: str = "G94") -> str:
    def block(row):
        lin = " ".join(f"{a}{v:.12f}" for a, v in zip("XYZ", row[:3]))
        rot = " ".join(f"{a}{math.degrees(v):.12f}" for a, v in zip(names, row[3:]))
        return f"{lin} {rot}"
    lines = [head, f"G21 G90 {feed_mode}", "G0 " + block(q[0])]
    lines += [f"G1 {block(r)} F1000" for r in q[1:]]
    return "\n".join(lines + ["M30"]) + "\n"


def test_round_trip_non_tcp_ac_table(tmp_path):
    P, O = smooth_poses(60, seed=1)
    q = AC.inverse(P, O).q
    tp = read(tmp_path, program(q, "AC"), kinematics=AC)
    assert not tp.tcp and tp.has_orientation
    np.testing.assert_allclose(tp.P_mm, P, atol=1e-9)
    np.testing.assert_allclose(tp.O, O, atol=1e-9)
    np.testing.assert_allclose(tp.axes, q, atol=1e-11)


@pytest.mark.parametrize("head", ["M428", "G43.4 H1"])
def test_round_trip_tcp_bc_table(tmp_path, head):
    kin = Kinematics("bc-table", (50.0, 80.0), tilt_sign=-1)
    P, O = smooth_poses(60, seed=2)
    rot = kin.inverse(P, O).q[:, 3:]
    tp = read(tmp_path, program(np.column_stack([P, rot]), "BC", head), kinematics=kin)
    assert tp.tcp
    np.testing.assert_allclose(tp.P_mm, P, atol=1e-9)
    np.testing.assert_allclose(tp.O, O, atol=1e-9)


def test_multi_turn_rotary_is_kept(tmp_path):
    tp = read(tmp_path, "G0 X1 Y2 Z3 A20 C5\nG1 X2 C725 F100\nG1 X3 C-400\n", kinematics=AC)
    np.testing.assert_allclose(np.degrees(tp.axes[:, 4]), [5, 725, -400], atol=1e-12)
    same = AC.forward([[2, 2, 3, math.radians(20), math.radians(5)]])
    np.testing.assert_allclose(tp.P_mm[1], same[0][0], atol=1e-9)
    np.testing.assert_allclose(tp.O[1], same[1][0], atol=1e-12)
    np.testing.assert_allclose(tp.O[2], AC.forward([[3, 2, 3, math.radians(20),
                                                     math.radians(-40)]])[1][0], atol=1e-12)


@pytest.mark.parametrize("on, off", [("G43.4 H1", "G49"), ("G43.4 H1", "G43 H2"),
                                     ("G43.5 H1", "G49"),
                                     ("G234 H1", "G49"), ("TRAORI", "TRAFOOF"),
                                     ("TRAORI(1)", "TRAFOOF"), ("M428", "M429")])
def test_tcp_detection(tmp_path, on, off):
    prog = f"G0 X1 Y2 Z3 B30 C40\n{on}\nG0 X4 Y5 Z6\n{off}\nG0 X7 Y8 Z9\n"
    q = np.array([[1, 2, 3], [4, 5, 6], [7, 8, 9.0]])
    rot = np.radians([[30, 40]] * 3)
    fwd_P, fwd_O = BC.forward(np.column_stack([q, rot]))
    tp = read(tmp_path, prog, kinematics=BC)
    assert tp.tcp
    np.testing.assert_allclose(tp.P_mm, [fwd_P[0], q[1], fwd_P[2]], atol=1e-12)
    np.testing.assert_allclose(tp.O, fwd_O, atol=1e-12)  # O depends on the rotaries only
    assert on.split("(")[0] in " ".join(texts(tp))
    forced = read(tmp_path, prog, kinematics=BC, tcp=True)
    np.testing.assert_allclose(forced.P_mm, q, atol=0)
    none = read(tmp_path, prog, kinematics=BC, tcp=False)
    assert not none.tcp
    np.testing.assert_allclose(none.P_mm, fwd_P, atol=1e-12)


def test_plain_g43_does_not_end_kinematic_tcp(tmp_path):
    # LinuxCNC's M428 switches kinematics; the tool-length G43 that follows keeps it.
    tp = read(tmp_path, "M428\nG0 X1 Y2 B10 C20\nG43 H1 Z5\nG1 X2 F100\n", kinematics=BC)
    np.testing.assert_allclose(tp.P_mm, [[1, 2, 5], [2, 2, 5]], atol=0)
    assert tp.move.tolist() == [RAPID, FEED]


# -- position bookkeeping --------------------------------------------------------------------

def test_points_wait_for_xyz_and_feed_before_is_an_error(tmp_path):
    tp = read(tmp_path, """
        G54 G0 X1 Y2 B-5 C64 S600 M3
        G43 H1 Z5 M8
        G1 Z3 F100
        """, kinematics=BC)
    assert texts(tp)[0] == "G54 G0 X1 Y2 B-5 C64 S600 M3"
    np.testing.assert_allclose(tp.axes[0], [1, 2, 5, math.radians(-5), math.radians(64)])
    assert tp.move.tolist() == [RAPID, FEED]
    with pytest.raises(InputError, match=r":2: feed move from an unknown position \(Z"):
        read(tmp_path, "G0 X0 Y0\nG1 Z0 F100\n")


def test_unprogrammed_rotaries_are_zero(tmp_path):
    tp = read(tmp_path, "G0 X1 Y2 Z3\nG1 X2 F100\n", kinematics=BC)
    np.testing.assert_array_equal(tp.axes[:, 3:], 0.0)


def test_g53_and_g28_make_axes_unknown(tmp_path):
    tp = read(tmp_path, """
        G0 X0 Y0 Z10
        G1 X5 F100
        G53 G0 Z0
        G0 X1 Y1
        G0 Z5
        G1 X2 F100
        G28 X0
        G0 X3
        G1 Y3
        M30
        """)
    assert texts(tp)[:3] == ["G53 G0 Z0", "G0 X1 Y1", "G28 X0"]
    np.testing.assert_array_equal(tp.P_mm, [[0, 0, 10], [5, 0, 10], [1, 1, 5], [2, 1, 5],
                                            [3, 1, 5], [3, 3, 5]])
    assert tp.move.tolist() == [RAPID, FEED, RAPID, FEED, RAPID, FEED]
    assert [s.index for s in tp.statements[:3]] == [2, 2, 4]
    with pytest.raises(InputError, match=r":3: feed move from an unknown position \(Z"):
        read(tmp_path, "G0 X0 Y0 Z10\nG53 Z0\nG1 X1 Y1 Z1 F100\n")


def test_work_offset_change_makes_xyz_unknown(tmp_path):
    with pytest.raises(InputError, match=":3: feed move from an unknown position"):
        read(tmp_path, "G54 G0 X0 Y0 Z10\nG55\nG1 X1 F100\n")
    tp = read(tmp_path, "G54 G0 X0 Y0 Z10\nG54 G1 X1 F100\n")
    assert tp.move.tolist() == [RAPID, FEED]


def test_canned_cycles(tmp_path):
    tp = read(tmp_path, """
        G0 X0 Y0 Z10
        G98 G81 X1 Y1 Z-5 R2 F100
        X2 Y2
        G80
        G0 X3
        G99 G83 X4 Y4 Z-5 R2 Q1
        G80
        G1 X5 F100
        G1 X6
        """)
    assert texts(tp)[:4] == ["G98 G81 X1 Y1 Z-5 R2 F100", "X2 Y2", "G80", "G99 G83 X4 Y4 Z-5 R2 Q1"]
    # G98 retracts to the initial Z 10, G99 to the R plane; the feed move after the cycle
    # starts from a rapid point where the cycle left the tool, and stays a feed move.
    np.testing.assert_array_equal(tp.P_mm, [[0, 0, 10], [3, 2, 10], [4, 4, 2], [5, 4, 2], [6, 4, 2]])
    assert tp.move.tolist() == [RAPID, RAPID, RAPID, FEED, FEED]
    assert tp.line.tolist()[2:] == [8, 8, 9]


def test_incremental_canned_cycle_with_repeats(tmp_path):
    tp = read(tmp_path, "G0 X0 Y0 Z10\nG91 G98 G81 X5 Z-3 R-8 L3\nG90 G80\nG0 Y1\n")
    np.testing.assert_array_equal(tp.P_mm[-1], [15, 1, 10])


# -- the real LinuxCNC program -----------------------------------------------------------------

def test_linuxcnc_boat(shared_data):
    path = shared_data / "linuxcnc_boat_xyzbc_trt.ngc"
    if not path.exists():
        pytest.skip("boat program not present")
    kin = Kinematics("bc-table", tilt_sign=-1)
    t0 = time.perf_counter()
    tp = read_gcode(path, kinematics=kin)
    assert time.perf_counter() - t0 < 1.0
    assert tp.tcp and tp.has_orientation and tp.units == "mm"
    dropped = sum(int(m.group(1)) for w in tp.warnings
                  for m in [re.search(r"dropped (\d+) consecutive duplicate", w)] if m)
    n_rapid, n_feed = int((tp.move == RAPID).sum()), int((tp.move == FEED).sum())
    # README: 1 819 motion blocks, 1 720 of them G1. One G0 (before Z is known) is a statement.
    assert n_rapid + n_feed + int((tp.move == START).sum()) + dropped == 1819 - 1
    assert n_feed + n_rapid == len(tp)
    assert 1720 - dropped <= n_feed <= 1720
    feed = tp.feed_mm_min[tp.move == FEED]
    assert np.all(np.isfinite(feed)) and np.all(feed > 0)
    T = texts(tp)
    assert "T1 M6" in T and T[-1] == "M30"
    assert tp.statements[-1].index == len(tp)
    deg = np.degrees(tp.axes[:, 3:])
    np.testing.assert_allclose([deg[:, 0].min(), deg[:, 1].max()], [-75.001, 360.0])
    np.testing.assert_allclose(np.linalg.norm(tp.O, axis=1), 1.0, atol=1e-12)
    # The README's tooltip ranges (Z -8.35..10.82) hold in the part frame.
    assert tp.P_mm[:, 2].min() == pytest.approx(-8.35)
    assert tp.P_mm[:, 2].max() == pytest.approx(10.818)


# -- words no code uses, --ignore-word ---------------------------------------------------------

def test_unused_word_on_a_motion_block_is_refused_with_file_line_and_word(tmp_path):
    """G1 modal, then a block with a Q word no code uses: LinuxCNC refuses it; so does feedopt
    (today it passed, and a block 'Q2.5' appeared in the output)."""
    p = write(tmp_path, "G21 G90 G94\nG0 X0 Y0 Z0 A0 C0\nG1 X1 F100\n"
                        "N120 Y19.9042 Z2.9903 C37.5388 Q2.5\nM30\n")
    with pytest.raises(InputError) as exc:
        read_gcode(p, kinematics=AC)
    msg = str(exc.value)
    assert msg.startswith(f"{p}:4: word Q2.5 is used by no code") and "--ignore-word Q" in msg
    assert "\n" not in msg


def test_ignore_word_drops_unused_words_with_one_warning(tmp_path):
    prog = ("G21 G90 G94\nG0 X0 Y0 Z0 A0 C0\nG1 X1 F100\nN120 Y19.9042 Z2.9903 C37.5388 Q2.5\n"
            "G1 X2 Q1 E0.3\nG0 Z5 E1\nG83 X3 Y3 Z-5 R1 Q2 F50\nG80\nM30\n")
    p = write(tmp_path, prog)
    tp = read_gcode(p, kinematics=AC, ignore_words=["Q", "e"])
    # the same program without the unused words reads to the same toolpath
    clean = write(tmp_path, prog.replace(" Q2.5", "").replace(" Q1", "").replace(" E0.3", "")
                  .replace(" E1", ""), name="clean.ngc")
    ref = read_gcode(clean, kinematics=AC)
    np.testing.assert_array_equal(tp.P_mm, ref.P_mm)
    np.testing.assert_array_equal(tp.axes, ref.axes)
    assert texts(tp) == texts(ref)
    assert not any(t.startswith("Q") for t in texts(tp))
    assert any("G83 X3 Y3 Z-5 R1 Q2 F50" in t for t in texts(tp))  # the cycle's Q is kept
    got = [w for w in tp.warnings if "--ignore-word" in w]
    assert got == [f"{p}:4: dropped 2 Q words that no code uses (--ignore-word Q)",
                   f"{p}:5: dropped 2 E words that no code uses (--ignore-word E)"]


@pytest.mark.parametrize("block", [
    "G4 P0.5", "G10 L2 P1 X0 Y0 Z0", "G64 P0.01 Q0.005", "G54.1 P3", "G05.1 Q1", "G5 P10000",
    "G81 X1 Y1 Z-2 R1 L2 F50", "G82 X1 Y1 Z-2 R1 P0.2 F50", "G83 X1 Y1 Z-2 R1 Q0.5 F50",
    "G73 X1 Y1 Z-2 R1 Q0.5 K2 F50", "G43 H1 Z5", "G43.4 H2", "G41 D1 X1 Y1", "T1 M6 D1",
    "D2", "M66 P0 L3 Q5", "M62 P1", "M101 P1 Q2", "G3 X1 Y1 I0.5 J0.5 P2 F50", "G96 S200 D3000",
    "M3 S1000",
])
def test_words_used_by_their_codes_still_pass(tmp_path, block):
    tp = read(tmp_path, f"G21 G90 G94\nG0 X0 Y0 Z0\n{block}\nG80\nG0 X5 Y5 Z5\nG1 X6 F100\n")
    assert len(tp) >= 2 and not [w for w in tp.warnings if "--ignore-word" in w]


@pytest.mark.parametrize("block, word", [
    ("G1 X2 P3 F100", "P3"), ("G0 X2 L1", "L1"), ("G1 X2 H1 F100", "H1"),
    ("G1 X2 D1 F100", "D1"), ("G49 H1", "H1"), ("Q5", "Q5"), ("G4 Q1", "Q1"),
])
def test_unused_words_are_refused(tmp_path, block, word):
    with pytest.raises(InputError, match=rf":3: word {word} is used by no code"):
        read(tmp_path, f"G21 G90 G94\nG0 X0 Y0 Z0\n{block}\nG1 X6 F100\n")


def test_unknown_letter_error_names_the_escape_hatch(tmp_path):
    with pytest.raises(InputError, match=r":2: unknown word 'E5'.*--ignore-word E"):
        read(tmp_path, "G0 X0 Y0 Z0\nG1 X1 E5 F100\n")


@pytest.mark.parametrize("letter", ["X", "G", "N", "F", "I", "R", "QQ", "1", ""])
def test_ignore_word_refuses_letters_motion_needs(tmp_path, letter):
    with pytest.raises(FeedoptError, match="--ignore-word"):
        read(tmp_path, "G0 X0 Y0 Z0\nG1 X1 F100\n", ignore_words=[letter])


def test_subprogram_call_m97_is_refused(tmp_path):
    with pytest.raises(InputError, match=":2: subprogram call M97"):
        read(tmp_path, "G0 X0 Y0 Z0\nM97 P1000\n")


# -- XY-only programs --------------------------------------------------------------------------

SHEETCAM_LIKE = """
    G21 G90
    G0 X0 Y0
    M3
    G1 X10 Y0 F1500
    G3 X20 Y0 I5 J0
    G1 X20 Y-5
    M5
    M30
    """


@pytest.mark.parametrize("kin", [None, Kinematics("xyz"), Kinematics("xy")])
def test_xy_only_program_runs_at_z0_with_a_warning(tmp_path, kin):
    tp = read(tmp_path, SHEETCAM_LIKE, kinematics=kin)
    assert (tp.P_mm[:, 2] == 0).all()
    np.testing.assert_array_equal(tp.P_mm[0], [0, 0, 0])
    np.testing.assert_array_equal(tp.P_mm[-1], [20, -5, 0])
    assert tp.move[0] == RAPID and (tp.move[1:] == FEED).all()
    # the half circle is there, radius 5 about (15, 0)
    arc = tp.P_mm[tp.line == 5]
    np.testing.assert_allclose(np.linalg.norm(arc[:, :2] - [15, 0], axis=1), 5, atol=1e-9)
    w = [w for w in tp.warnings if "never programs Z" in w]
    assert len(w) == 1 and ":2: " in w[0] and "Z is taken as 0 mm" in w[0]


def test_xy_only_program_takes_z_from_start(tmp_path):
    tp = read(tmp_path, SHEETCAM_LIKE, kinematics=Kinematics("xyz"), start_z_mm=-1.5)
    assert (tp.P_mm[:, 2] == -1.5).all()
    assert any("Z is taken as -1.5 mm (from --start)" in w for w in tp.warnings)


def test_xy_only_program_on_a_five_axis_machine_is_refused(tmp_path):
    for start in (None, 2.0):
        with pytest.raises(InputError, match=r":4: feed move from an unknown position \(Z.*"
                                             r"never programs Z"):
            read(tmp_path, SHEETCAM_LIKE, kinematics=AC, start_z_mm=start)


def test_a_program_with_z_anywhere_is_not_xy_only(tmp_path):
    # Z comes later (after a feed move): the feed move from an unknown Z stays an error
    with pytest.raises(InputError, match=r":2: feed move from an unknown position \(Z"):
        read(tmp_path, "G0 X0 Y0\nG1 X1 F100\nG0 Z5\n", start_z_mm=0.0)
    # ... and a rapid before Z is known stays a statement; no warning
    tp = read(tmp_path, "G0 X0 Y0 (Z in a comment does not count)\nG0 Z5\nG1 X1 F100\n")
    assert texts(tp)[0].startswith("G0 X0 Y0") and len(tp) == 2
    assert not any("never programs Z" in w for w in tp.warnings)


def test_ignored_words_leave_verbatim_statements_too(tmp_path):
    # before Z is known the block is kept verbatim: the dropped words must not come back
    tp = read(tmp_path, "G0 X0 Y0 E5 (note)\nG0 Z5\nG81 X1 Y1 Z-2 R1 H3 F50\nG80\nG1 X2 F100\n",
              ignore_words="EH")
    assert texts(tp)[0] == "G0 X0 Y0 (note)"
    assert "G81 X1 Y1 Z-2 R1 F50" in texts(tp)
    assert [w.split(": ", 1)[1] for w in tp.warnings if "--ignore-word" in w] == [
        "dropped 1 E word that no code uses (--ignore-word E)",
        "dropped 1 H word that no code uses (--ignore-word H)"]
