"""Tests of the APT CLDATA reader: motion, feeds, units, arcs, cycles, statements, bad input.

Small files are written in tmp_path; the shared SOLIDWORKS CAM file is read through ``shared_data``.
"""
from __future__ import annotations

import math
import re

import numpy as np
import pytest

from feedopt.errors import FeedoptError, InputError
from feedopt.io.apt import arc_points, read_apt
from feedopt.toolpath import FEED, RAPID, START

TILT = (-0.173648, 0.0, 0.984808)


def write(tmp_path, text: str, name: str = "path.apt", newline: str = "\n", bom: bool = False):
    p = tmp_path / name
    data = text.replace("\n", newline).encode("utf-8")
    p.write_bytes((b"\xef\xbb\xbf" if bom else b"") + data)
    return p


def apt(tmp_path, *lines: str, **kw):
    return read_apt(write(tmp_path, "\n".join(lines) + "\n"), **kw)


def assert_error(tmp_path, line: int, lines: list[str], *parts: str) -> None:
    p = write(tmp_path, "\n".join(lines) + "\n", name="bad.apt")
    with pytest.raises(InputError) as info:
        read_apt(p)
    msg = str(info.value)
    assert msg.startswith(f"{p}:{line}: "), msg
    for part in parts:
        assert part in msg, msg


def texts(tp) -> list[str]:
    return [s.text for s in tp.statements]


# ---------------------------------------------------------------- motion and modal state

def test_goto_feeds_rapids_and_statements(tmp_path):
    tp = apt(tmp_path,
             "PARTNO/DEMO",
             "RAPID",
             "GOTO/0,0,50,0,0,1",
             "GOTO/0,0,5",
             "FEDRAT/200,MMPM",
             "GOTO/10,0,5",
             "SPINDL/1000,RPM,CLW",
             "GOTO/10,10,5",
             "RAPID/",
             "GOTO/10,10,50",
             "FINI")
    assert tp.fmt == "apt" and tp.units == "mm"
    np.testing.assert_allclose(tp.P_mm, [[0, 0, 50], [0, 0, 5], [10, 0, 5], [10, 10, 5],
                                         [10, 10, 50]])
    assert tp.move.tolist() == [RAPID, FEED, FEED, FEED, RAPID]
    # Feed moves before any FEDRAT have no programmed feed; FEDRAT is modal; rapids have none.
    f = tp.feed_mm_min
    assert math.isnan(f[0]) and math.isnan(f[1]) and math.isnan(f[4])
    assert f[2] == 200 and f[3] == 200
    assert tp.line.tolist() == [3, 4, 6, 8, 10]
    assert [(s.index, s.line, s.text) for s in tp.statements] == [
        (0, 1, "PARTNO/DEMO"), (3, 7, "SPINDL/1000,RPM,CLW"), (5, 11, "FINI")]


def test_first_feed_move_is_the_start_point(tmp_path):
    tp = apt(tmp_path, "GOTO/0,0,0", "FEDRAT/100", "GOTO/1,0,0")
    assert tp.move.tolist() == [START, FEED]
    assert math.isnan(tp.feed_mm_min[0]) and tp.feed_mm_min[1] == 100


def test_three_value_goto_without_any_axis_is_vertical(tmp_path):
    tp = apt(tmp_path, "GOTO/0,0,0", "GOTO/1,0,0")
    assert not tp.has_orientation
    np.testing.assert_array_equal(tp.O, [[0, 0, 1], [0, 0, 1]])


def test_three_value_goto_takes_tlaxis(tmp_path):
    tp = apt(tmp_path, "MULTAX", "TLAXIS/0,-0.6,0.8", "GOTO/0,0,0", "GOTO/1,0,0")
    assert tp.has_orientation
    np.testing.assert_allclose(tp.O, [[0, -0.6, 0.8], [0, -0.6, 0.8]])
    assert texts(tp) == ["MULTAX", "TLAXIS/0,-0.6,0.8"]


def test_three_value_goto_keeps_the_last_six_value_axis(tmp_path):
    tp = apt(tmp_path, "TLAXIS/0,0,1", "GOTO/0,0,0,0,0.6,0.8", "GOTO/1,0,0",
             "TLAXIS/1,0,0", "GOTO/2,0,0")
    np.testing.assert_allclose(tp.O, [[0, 0.6, 0.8], [0, 0.6, 0.8], [1, 0, 0]])


def test_from_is_the_start_point(tmp_path):
    tp = apt(tmp_path, "FROM/0,0,100", "FEDRAT/50", "GOTO/0,0,10", "FROM/5,5,100",
             "GOTO/5,5,10")
    assert tp.move.tolist() == [START, FEED, RAPID, FEED]
    np.testing.assert_allclose(tp.P_mm[0], [0, 0, 100])


def test_godlta_is_incremental(tmp_path):
    tp = apt(tmp_path, "TLAXIS/0,0.6,0.8", "GOTO/1,2,3", "GODLTA/1,1,-1", "GODLTA/-10")
    np.testing.assert_allclose(tp.P_mm, [[1, 2, 3], [2, 3, 2], [2, -3, -6]])


@pytest.mark.parametrize("rapid", ["RAPID", "RAPID/", "rapid", "RAPID /"])
def test_rapid_applies_to_the_next_motion_only(tmp_path, rapid):
    tp = apt(tmp_path, "GOTO/0,0,0", rapid, "COOLNT/ON", "GOTO/0,0,10", "GOTO/5,0,10")
    assert tp.move.tolist() == [START, RAPID, FEED]
    assert texts(tp) == ["COOLNT/ON"]


@pytest.mark.parametrize("fedrat,feed", [("FEDRAT/300", 300), ("FEDRAT/300.,MMPM", 300),
                                         ("FEDRAT/MMPM,300.0000", 300),
                                         ("FEDRAT/ 300.000, mmpm", 300),
                                         ("FEDRAT/10,IPM", 254), ("FEDRAT/IPM,10", 254)])
def test_fedrat_forms(tmp_path, fedrat, feed):
    tp = apt(tmp_path, "GOTO/0,0,0", fedrat, "GOTO/1,0,0")
    assert tp.feed_mm_min[1] == pytest.approx(feed, rel=1e-12)
    assert "FEDRAT" not in " ".join(texts(tp))


def test_statements_are_kept_in_order_with_raw_text(tmp_path):
    lines = ["PARTNO/TEST", "UNITS/MM", "MACHIN/MILL,1", "CUTTER/10.0,5.0", "LOAD/TOOL,4",
             "LOADTL/3", "SELECT/TOOL,6", "SPINDL/10156,RPM,CLW", "COOLNT/FLOOD",
             "TRNTYP/WORLD,0,0,0", "CSYS/1,0,0,0,0,1,0,0,0,0,1,0", "INSERT/Stock Size X45.",
             "CSI_SET_FLUTE_LENGTH/32.", "PPRINT/ROUGH $$ NOT A COMMENT $",
             "TOOL PATH/ZLEVEL,TOOL,MILL", "GOTO/0,0,0", "GOTO/1,0,0", "STOP", "END-OF-PATH",
             "END", "FINI"]
    tp = apt(tmp_path, *lines)
    assert texts(tp) == [ln for ln in lines if not ln.startswith("GOTO")]
    assert [s.index for s in tp.statements] == [0] * 15 + [2] * 4


def test_dollar_continuation_joins_lines(tmp_path):
    tp = apt(tmp_path,
             "CUTTER/ 10.000000,  0.000000,  0.000000,  0.000000,  0.000000, $",
             " 0.000000, 100.000000",
             "GOTO/1,2,$",
             "   3,0,0,$",
             "   1",
             "GOTO/4,5,6")
    assert texts(tp) == ["CUTTER/ 10.000000,  0.000000,  0.000000,  0.000000,  0.000000,"
                         "0.000000, 100.000000"]
    assert tp.statements[0].line == 1
    np.testing.assert_allclose(tp.P_mm[0], [1, 2, 3])
    assert tp.line.tolist() == [3, 6]  # a statement's line is its first line


def test_double_dollar_comments_are_kept(tmp_path):
    tp = apt(tmp_path, "$$ CATIA0", "$$ OPERATION NAME : Sweeping.1",
             "GOTO/0,0,0 $$ approach", "GOTO/1,$ $$ split",
             "0,0")
    np.testing.assert_allclose(tp.P_mm, [[0, 0, 0], [1, 0, 0]])
    assert [(s.index, s.line, s.text) for s in tp.statements] == [
        (0, 1, "$$ CATIA0"), (0, 2, "$$ OPERATION NAME : Sweeping.1"), (1, 3, "$$ approach"),
        (2, 4, "$$ split")]


def test_catia_spacing_before_the_slash(tmp_path):
    tp = apt(tmp_path,
             "GOTO  /   20.00000,  -20.00000,   50.00000,  0.000000,  0.000000,  1.000000",
             "FEDRAT/  300.0000,MMPM", "GOTO  /   20.00000,  20.00000,   50.00000")
    np.testing.assert_allclose(tp.P_mm[1], [20, 20, 50])
    assert tp.feed_mm_min[1] == 300


def test_bom_and_crlf(tmp_path):
    p = write(tmp_path, "PARTNO/X\nGOTO/0,0,0,$\n0,0,1\nGOTO/1,0,0\nFINI\n", newline="\r\n",
              bom=True)
    tp = read_apt(p)
    assert texts(tp) == ["PARTNO/X", "FINI"]
    assert tp.line.tolist() == [2, 4]


# ---------------------------------------------------------------- units

@pytest.mark.parametrize("unit", ["UNITS/INCHES", "UNIT/INCH", "units/inch"])
def test_inch_files_are_converted_to_mm(tmp_path, unit):
    tp = apt(tmp_path, unit, "GOTO/1,2,3", "FEDRAT/10", "GOTO/2,2,3", "FEDRAT/IPM,20",
             "GOTO/2,3,3", "FEDRAT/100,MMPM", "GODLTA/0,0,1", "GOTO/2,3,4,0,0,1")
    assert tp.units == "inch"
    np.testing.assert_allclose(tp.P_mm[:4], np.array([[1, 2, 3], [2, 2, 3], [2, 3, 3],
                                                      [2, 3, 4]]) * 25.4)
    np.testing.assert_allclose(tp.feed_mm_min[1:4], [254, 508, 100])
    np.testing.assert_allclose(tp.O[-1], [0, 0, 1])  # a direction is not scaled


def test_mm_units_statement(tmp_path):
    tp = apt(tmp_path, "UNIT/MM", "GOTO/1,2,3", "GOTO/2,2,3")
    assert tp.units == "mm"
    np.testing.assert_allclose(tp.P_mm[0], [1, 2, 3])
    assert texts(tp) == ["UNIT/MM"]


# ---------------------------------------------------------------- CIRCLE arcs

def _arc_file(tmp_path, centre, axis, r, start, end, extra=""):
    c = ",".join(f"{v:.10g}" for v in (*centre, *axis, r))
    return write(tmp_path, f"GOTO/{start[0]:.10g},{start[1]:.10g},{start[2]:.10g}\n"
                 f"FEDRAT/MMPM,500\nCIRCLE/{c}{extra}\n"
                 f"GOTO/{end[0]:.10g},{end[1]:.10g},{end[2]:.10g}\nFINI\n")


def _chord_deviation(P, centre, r):
    mid = (P[1:] + P[:-1]) / 2
    return r - np.linalg.norm(mid - centre, axis=1)


@pytest.mark.parametrize("tol", [0.001, 0.01, 0.1])
def test_circle_is_linearised_within_the_chord_tolerance(tmp_path, tol):
    c, r = np.array([10.0, 20.0, -5.0]), 25.0
    start, end = c + [r, 0, 0], c + [0, r, 0]
    tp = read_apt(_arc_file(tmp_path, c, (0, 0, 1), r, start, end, ",0.0100,0.5,10,0"),
                  chord_tol_mm=tol)
    P = tp.P_mm
    np.testing.assert_array_equal(P[0], start)
    np.testing.assert_array_equal(P[-1], end)  # endpoint exact
    np.testing.assert_allclose(np.linalg.norm(P - c, axis=1), r, rtol=0, atol=1e-12)
    np.testing.assert_allclose(P[:, 2], c[2], rtol=0, atol=1e-12)
    dev = _chord_deviation(P, c, r)
    assert dev.max() <= tol * (1 + 1e-9)
    assert dev.max() > 0.5 * tol  # not needlessly fine
    # Counter-clockwise about +Z: the polar angle increases monotonically through 90 deg.
    ang = np.unwrap(np.arctan2(P[:, 1] - c[1], P[:, 0] - c[0]))
    assert (np.diff(ang) > 0).all() and ang[-1] - ang[0] == pytest.approx(math.pi / 2)
    assert (tp.move[1:] == FEED).all() and (tp.feed_mm_min[1:] == 500).all()
    assert tp.line[1:-1].tolist() == [3] * (len(P) - 2) and tp.line[-1] == 4
    assert texts(tp) == ["FINI"]


def test_circle_direction_follows_the_right_hand_rule(tmp_path):
    c, r = np.zeros(3), 10.0
    # Same endpoints, axis -Z: clockwise seen from +Z, the long way round (270 deg).
    tp = read_apt(_arc_file(tmp_path, c, (0, 0, -1), r, (r, 0, 0), (0, r, 0)))
    ang = np.unwrap(np.arctan2(tp.P_mm[:, 1], tp.P_mm[:, 0]))
    assert (np.diff(ang) < 0).all()
    assert ang[-1] - ang[0] == pytest.approx(-1.5 * math.pi)


def test_full_circle_and_tilted_axis(tmp_path):
    n = np.array([1.0, 2.0, 2.0]) / 3
    c, r = np.array([1.0, -2.0, 3.0]), 4.0
    e0 = np.cross(n, [1.0, 0, 0])
    e0 /= np.linalg.norm(e0)
    start = c + r * e0
    tp = read_apt(_arc_file(tmp_path, c, n, r, start, start), chord_tol_mm=0.005)
    P = tp.P_mm
    np.testing.assert_allclose((P - c) @ n, 0, atol=1e-9)
    np.testing.assert_allclose(np.linalg.norm(P - c, axis=1), r, atol=1e-9)
    assert _chord_deviation(P, c, r).max() <= 0.005 * (1 + 1e-9)
    b = np.cross(n, e0)
    ang = np.unwrap(np.arctan2((P - c) @ b, (P - c) @ e0))
    assert (np.diff(ang) > 0).all() and ang[-1] - ang[0] == pytest.approx(2 * math.pi)
    np.testing.assert_array_equal(P[-1], P[0])  # back exactly where it began


def test_helical_circle_spreads_the_height(tmp_path):
    tp = read_apt(_arc_file(tmp_path, (0, 0, 0), (0, 0, 1), 5, (5, 0, 0), (-5, 0, -2)))
    z = tp.P_mm[:, 2]
    assert (np.diff(z) < 0).all() and z[-1] == -2
    np.testing.assert_allclose(np.linalg.norm(tp.P_mm[:, :2], axis=1), 5, atol=1e-12)


def test_circle_after_rapid_is_all_rapid_and_inch_arcs_convert(tmp_path):
    tp = apt(tmp_path, "UNITS/INCHES", "GOTO/1,0,0", "RAPID", "CIRCLE/0,0,0,0,0,1,1",
             "GOTO/0,1,0", "GOTO/0,2,0")
    arc = slice(1, len(tp) - 1)
    assert (tp.move[arc] == RAPID).all() and tp.move[-1] == FEED
    np.testing.assert_allclose(np.linalg.norm(tp.P_mm[arc], axis=1), 25.4, atol=1e-9)


def test_circle_without_radius_takes_it_from_the_current_point(tmp_path):
    """SOLIDWORKS CAM / CAMWorks: CIRCLE/xc,yc,zc,i,j,k has no radius; the arc runs through the
    current point, so the radius is its distance from the axis (here 5 mm, in the XY plane, with
    the start 2 mm above the centre's height: only the in-plane distance counts)."""
    c = np.array([95.0, 44.249705, -3.0])
    start = c + [5.0, 0.0, 2.0]
    end = c + [0.0, -5.0, 2.0]  # a quarter turn clockwise seen from +Z (axis -Z)
    tp = apt(tmp_path, f"GOTO/{start[0]:.10g},{start[1]:.10g},{start[2]:.10g}", "FEDRAT/500",
             "CIRCLE/95.,44.249705,-3.,0,0,-1.",
             f"GOTO/{end[0]:.10g},{end[1]:.10g},{end[2]:.10g}", chord_tol_mm=0.001)
    P = tp.P_mm
    np.testing.assert_array_equal(P[0], start)
    np.testing.assert_array_equal(P[-1], end)
    np.testing.assert_allclose(np.linalg.norm(P[:, :2] - c[:2], axis=1), 5.0, rtol=0, atol=1e-9)
    np.testing.assert_allclose(P[:, 2], start[2], rtol=0, atol=1e-12)
    ang = np.unwrap(np.arctan2(P[:, 1] - c[1], P[:, 0] - c[0]))
    assert (np.diff(ang) < 0).all() and ang[-1] - ang[0] == pytest.approx(-math.pi / 2)
    mid = (P[1:, :2] + P[:-1, :2]) / 2
    assert (5.0 - np.linalg.norm(mid - c[:2], axis=1)).max() <= 0.001 * (1 + 1e-9)
    # the same arc with the radius written out gives the same points
    tp5 = apt(tmp_path, f"GOTO/{start[0]:.10g},{start[1]:.10g},{start[2]:.10g}", "FEDRAT/500",
              "CIRCLE/95.,44.249705,-3.,0,0,-1.,5",
              f"GOTO/{end[0]:.10g},{end[1]:.10g},{end[2]:.10g}", chord_tol_mm=0.001)
    np.testing.assert_allclose(tp5.P_mm, P, rtol=0, atol=1e-12)


def test_arc_points_function_is_exact_at_the_ends():
    pts, t = arc_points(np.array([3.0, 0, 0]), np.array([-3.0, 0, 0]), np.zeros(3),
                        np.array([0, 0, 1.0]), 0.01)
    assert t[-1] == 1.0 and (np.diff(t) > 0).all()
    np.testing.assert_array_equal(pts[-1], [-3, 0, 0])
    assert (pts[1:-1, 1] > 0).all()  # counter-clockwise half turn passes through +Y


def test_inconsistent_circle_endpoint(tmp_path):
    p = _arc_file(tmp_path, (0, 0, 0), (0, 0, 1), 10, (10, 0, 0), (0, 10.5, 0))
    with pytest.raises(InputError) as info:
        read_apt(p)
    msg = str(info.value)
    assert msg.startswith(f"{p}:4: ") and "inconsistent CIRCLE" in msg and "10.5 mm" in msg
    assert "CIRCLE at line 3" in msg


def test_inconsistent_circle_start(tmp_path):
    assert_error(tmp_path, 2, ["GOTO/11,0,0", "CIRCLE/0,0,0,0,0,1,10", "GOTO/0,10,0"],
                 "inconsistent CIRCLE", "arc start", "11 mm")


@pytest.mark.parametrize("lines,line,text", [
    (["GOTO/10,0,0", "CIRCLE/0,0,0,0,0,1,10"], 2, "not followed by its GOTO"),
    (["GOTO/10,0,0", "CIRCLE/0,0,0,0,0,1,10", "GODLTA/0,0,1"], 3, "not followed by its GOTO"),
    (["GOTO/10,0,0", "CIRCLE/0,0,0,0,0,1,10", "FROM/0,0,0"], 3, "CIRCLE at line 2"),
    (["CIRCLE/0,0,0,0,0,1,10", "GOTO/0,10,0"], 1, "no start point"),
    (["GOTO/10,0,0", "CIRCLE/0,0,0,0,0"], 2, "truncated CIRCLE"),
    (["GOTO/0,0,5", "CIRCLE/0,0,0,0,0,1", "GOTO/0,10,0"], 2, "radius would be zero"),
    (["GOTO/10,0,0", "CIRCLE/0,0,0,0,0,1", "GOTO/0,10.1,0"], 3, "inconsistent CIRCLE"),
    (["GOTO/10,0,0", "CIRCLE/0,0,0,0,0,1,-10"], 2, "radius -10 must be positive"),
    (["GOTO/10,0,0", "CIRCLE/0,0,0,0,0,2,10"], 2, "tool axis (0, 0, 2)"),
    (["GOTO/10,0,0", "CIRCLE/0,0,nan,0,0,1,10"], 2, "CIRCLE zc is nan"),
    (["GOTO/1e9,0,0", "CIRCLE/0,0,0,0,0,1,1e9", "GOTO/0,1e9,0"], 3, "chords (more than"),
    (["GOTO/0.004,0,0", "CIRCLE/0,0,0,0,0,1,0.001", "GOTO/0,0.001,0"], 2, "arc start"),
])
def test_bad_circles(tmp_path, lines, line, text):
    assert_error(tmp_path, line, lines, text)


# ---------------------------------------------------------------- canned cycles

def test_cycle_gotos_are_hole_positions(tmp_path):
    tp = apt(tmp_path,
             "FEDRAT/100",
             "GOTO/0,0,10",
             "GOTO/0,0,5",
             "CYCLE/DRILL,FEDTO,2.7,MMPM,731.52,RAPTO,3.,RTRCTO,10.",
             "GOTO/0,0,0",
             "GOTO/10,0,0",
             "CYCLE/OFF",
             "GOTO/10,0,20",
             "GOTO/20,0,20")
    # the feed move after the cycle starts from a rapid point RTRCTO (10) above the last hole
    np.testing.assert_allclose(tp.P_mm, [[0, 0, 10], [0, 0, 5], [10, 0, 10], [10, 0, 20], [20, 0, 20]])
    assert tp.move.tolist() == [START, FEED, RAPID, FEED, FEED]
    assert [(s.index, s.text) for s in tp.statements] == [
        (2, "CYCLE/DRILL,FEDTO,2.7,MMPM,731.52,RAPTO,3.,RTRCTO,10."), (2, "GOTO/0,0,0"),
        (2, "GOTO/10,0,0"), (2, "CYCLE/OFF")]
    assert tp.feed_mm_min[3] == 100  # the cycle's own feed does not replace the modal feed
    tp = apt(tmp_path, "GOTO/0,0,10", "CYCLE/DRILL,FEDTO,2.7,MMPM,731.52", "GOTO/0,0,0", "CYCLE/OFF",
             "RAPID", "GOTO/10,0,20", "GOTO/20,0,20")
    assert tp.move.tolist() == [START, RAPID, FEED]  # a programmed RAPID needs no extra point


def test_unterminated_cycle_warns(tmp_path):
    tp = apt(tmp_path, "GOTO/0,0,10", "GOTO/0,0,5", "CYCLE/INIT", "GOTO/0,0,0")
    assert len(tp) == 2 and any("no CYCLE/OFF" in w and ":3:" in w for w in tp.warnings)


# ---------------------------------------------------------------- rejected inputs

@pytest.mark.parametrize("goto,text", [
    ("GOTO/1,nan,3", "GOTO y is nan"), ("GOTO/1,2,INF", "GOTO z is INF"),
    ("GOTO/1,2,-inf,0,0,1", "GOTO z is -inf"), ("GOTO/1.2.3,2,3", "GOTO x: '1.2.3' is not"),
    ("GOTO/1,2,3,0,0,1x", "GOTO k: '1x' is not"), ("GOTO/1,,3", "GOTO y is missing"),
])
def test_bad_goto_numbers_name_the_field(tmp_path, goto, text):
    assert_error(tmp_path, 3, ["PARTNO/X", "GOTO/0,0,0", goto], text)


@pytest.mark.parametrize("goto,count", [("GOTO/1,2", 2), ("GOTO/1,2,3,0", 4),
                                        ("GOTO/1,2,3,0,0", 5), ("GOTO/1,2,3,0,0,1,9", 7),
                                        ("GOTO", 0), ("GOTO/1,2,3,", 4)])
def test_goto_with_wrong_value_count(tmp_path, goto, count):
    assert_error(tmp_path, 2, ["GOTO/0,0,0", goto], "truncated", "expected 3 or 6 values",
                 f"got {count}")


def test_tool_vector_off_unit_length(tmp_path):
    assert_error(tmp_path, 2, ["GOTO/0,0,0,0,0,1", "GOTO/1,0,0,0,0,1.02"],
                 "tool axis (0, 0, 1.02)", "length 1.02")
    assert_error(tmp_path, 1, ["TLAXIS/0.5,0,0.5", "GOTO/1,0,0"], "tool axis (0.5, 0, 0.5)")


@pytest.mark.parametrize("fedrat,text", [
    ("FEDRAT/10,MMPR", "per-revolution"), ("FEDRAT/IPR,0.1", "per-revolution"),
    ("FEDRAT/10,FPM", "unknown FEDRAT unit 'FPM'"), ("FEDRAT/INVERS,10", "unknown FEDRAT unit"),
    ("FEDRAT/nan,MMPM", "FEDRAT feed is nan"), ("FEDRAT/1e400", "FEDRAT feed is 1e400"),
    ("FEDRAT/0", "must be positive"), ("FEDRAT/", "expected f, f,MMPM"),
    ("FEDRAT/10,20,MMPM", "expected f, f,MMPM"), ("FEDRAT/MMPM,IPM", "expected f, f,MMPM"),
])
def test_bad_fedrat(tmp_path, fedrat, text):
    assert_error(tmp_path, 2, ["GOTO/0,0,0", fedrat, "GOTO/1,0,0"], text)


def test_truncated_continuation(tmp_path):
    assert_error(tmp_path, 3, ["GOTO/0,0,0", "GOTO/1,0,0", "GOTO/2,$", "0,$"],
                 "truncated statement")


@pytest.mark.parametrize("lines,line,text", [
    (["UNITS/FEET", "GOTO/0,0,0"], 1, "unknown unit 'FEET'"),
    (["GODLTA/1,0,0", "GOTO/0,0,0"], 1, "GODLTA before any position"),
    (["GOTO/0,0,0", "GODLTA/1,0"], 2, "expected 1 or 3 values"),
    (["TLAXIS/0,0", "GOTO/0,0,0"], 1, "TLAXIS: expected i,j,k"),
    (["GOTO/0,0,0", "TLON,GOFWD/(CIRCLE/0,0,0,5),ON,(LINE/1,2,3,4,5,6)"], 2, "contouring"),
    (["GOTO/0,0,0", "GOTO/0,0,0"], 1, "fewer than two distinct"),
])
def test_other_bad_input(tmp_path, lines, line, text):
    assert_error(tmp_path, line, lines, text)


def test_no_motion_at_all(tmp_path):
    with pytest.raises(InputError, match="no CL points"):
        apt(tmp_path, "PARTNO/X", "FINI")


@pytest.mark.parametrize("tol", [0, -1, math.nan, math.inf])
def test_bad_chord_tolerance(tmp_path, tol):
    with pytest.raises(FeedoptError, match="chord tolerance"):
        apt(tmp_path, "GOTO/0,0,0", "GOTO/1,0,0", chord_tol_mm=tol)


# ---------------------------------------------------------------- the shared SOLIDWORKS CAM file

@pytest.fixture
def shared_apt(shared_data):
    path = shared_data / "aamorim_telemecanique_tilt_support1_3plus2.apt"
    return path, path.read_text().splitlines(), read_apt(path)


def test_shared_apt_path_points_and_hole_positions(shared_apt):
    _, lines, tp = shared_apt
    goto_lines = [n for n, t in enumerate(lines, 1) if t.startswith("GOTO/")]
    assert len(goto_lines) == 184
    holes = [324, 325, 344, 345]  # between CYCLE/DRILL|DEEP2 and CYCLE/OFF
    assert tp.line.tolist() == [n for n in goto_lines if n not in holes]
    assert len(tp) == 180 and tp.warnings == ()
    kept_gotos = [s for s in tp.statements if s.text.startswith("GOTO/")]
    assert [s.line for s in kept_gotos] == holes
    assert [s.text for s in kept_gotos] == [lines[n - 1] for n in holes]
    # after each cycle the tool leaves as a rapid, from the last path point before it
    for n in (328, 348):
        k = tp.line.tolist().index(n)
        assert tp.move[k] == RAPID and tp.line[k - 1] in (321, 341)


def test_shared_apt_moves_and_feeds(shared_apt):
    _, lines, tp = shared_apt
    assert sum(t == "RAPID/" for t in lines) == 36
    assert (tp.move == RAPID).sum() == 36 and (tp.move == FEED).sum() == 144
    assert tp.move[0] == RAPID  # the file starts with RAPID/
    feeds = tp.feed_mm_min[tp.move == FEED]
    assert not np.isnan(feeds).any()
    assert set(feeds.tolist()) == {125.0, 127.0, 6423.814368, 8565.085823}
    assert np.isnan(tp.feed_mm_min[tp.move == RAPID]).all()
    # FEDRAT/125 plunges; the first feed move of every pass is at 125 mm/min
    firsts = [s.start + 1 for s in tp.segments()]
    assert len(firsts) == 9 and all(tp.feed_mm_min[k] == 125.0 for k in firsts)


def test_shared_apt_statements_in_order(shared_apt):
    _, lines, tp = shared_apt
    motion = re.compile(r"(RAPID/|FEDRAT/)")
    expected = [(n, t) for n, t in enumerate(lines, 1)
                if not motion.match(t) and not (t.startswith("GOTO/") and n not in
                                                (324, 325, 344, 345))]
    assert [(s.line, s.text) for s in tp.statements] == expected
    assert tp.statements[0].text == "PARTNO/1" and tp.statements[-1].text == "FINI"
    assert tp.statements[-1].index == len(tp)
    assert sum(s.text.startswith("CSYS/") for s in tp.statements) == 3


def test_shared_apt_tool_axis_and_frame(shared_apt):
    _, lines, tp = shared_apt
    assert tp.has_orientation and tp.units == "mm"
    axis = np.array(TILT) / np.linalg.norm(TILT)
    np.testing.assert_allclose(tp.O, np.tile(axis, (len(tp), 1)), rtol=0, atol=1e-15)
    np.testing.assert_allclose(np.linalg.norm(tp.O, axis=1), 1.0, rtol=0, atol=1e-15)
    # The CSYS rotation's third column is the tool axis the GOTOs already carry, and the drill
    # approach runs along that axis in GOTO coordinates: the GOTOs are in the part frame, so
    # the reader must not apply CSYS again.
    csys = next(s.text for s in tp.statements if s.text.startswith("CSYS/"))
    M = np.array([float(v) for v in csys.split("/")[1].split(",")]).reshape(3, 4)[:, :3]
    np.testing.assert_allclose(M @ M.T, np.eye(3), atol=2e-6)
    np.testing.assert_allclose(M[:, 2], TILT)
    k = tp.line.tolist().index(321)
    d = tp.P_mm[k] - tp.P_mm[k - 1]
    np.testing.assert_allclose(-d / np.linalg.norm(d), axis, atol=1e-6)
