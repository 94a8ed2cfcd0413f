"""Tests of the CSV reader: header forms, units, separators, every rejected input, the shared file.

Small files are written in tmp_path; the shared benchmark is read through ``shared_data``.
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from feedopt.errors import InputError
from feedopt.io.csv import read_csv
from feedopt.toolpath import FEED, START

S = 1 / math.sqrt(2)


def write(tmp_path, text: str, name: str = "path.csv", newline: str = "\n", bom: bool = False):
    p = tmp_path / name
    data = text.replace("\n", newline).encode("utf-8")
    p.write_bytes((b"\xef\xbb\xbf" if bom else b"") + data)
    return p


def error_of(p) -> str:
    with pytest.raises(InputError) as info:
        read_csv(p)
    return str(info.value)


def assert_error(p, line: int, *parts: str) -> None:
    msg = error_of(p)
    assert msg.startswith(f"{p}:{line}: "), msg
    for part in parts:
        assert part in msg, msg


# ---------------------------------------------------------------- accepted inputs

def test_basic_pose_file(tmp_path):
    p = write(tmp_path, "x,y,z,i,j,k\n0,0,0,0,0,1\n1,2,3,0,0.7071068,0.7071068\n4,5,6,1,0,0\n")
    tp = read_csv(p)
    assert tp.fmt == "csv" and tp.source == str(p) and tp.units == "mm"
    assert tp.has_orientation
    np.testing.assert_allclose(tp.P_mm, [[0, 0, 0], [1, 2, 3], [4, 5, 6]])
    np.testing.assert_allclose(tp.O, [[0, 0, 1], [0, S, S], [1, 0, 0]])
    assert tp.move.tolist() == [START, FEED, FEED]
    assert tp.line.tolist() == [2, 3, 4]
    assert np.isnan(tp.feed_mm_min).all()
    assert tp.segments() == [slice(0, 3)]
    assert tp.warnings == ()


def test_columns_in_any_order_any_case_with_unit_decorations(tmp_path):
    p = write(tmp_path, "K,j,I,Z [mm],Y (mm),x_mm\n1,0,0,3,2,1\n0,1,0,6,5,4\n")
    tp = read_csv(p)
    np.testing.assert_allclose(tp.P_mm, [[1, 2, 3], [4, 5, 6]])
    np.testing.assert_allclose(tp.O, [[0, 0, 1], [0, 1, 0]])


@pytest.mark.parametrize("header", ["px,py,pz,ox,oy,oz", "X-mm,y.mm,z(mm),i,j,k",
                                    "x {mm},y [ mm ],Z_MM,i [-],j [1],k"])
def test_header_aliases(tmp_path, header):
    tp = read_csv(write(tmp_path, f"{header}\n1,2,3,0,0,1\n4,5,6,0,0,1\n"))
    np.testing.assert_allclose(tp.P_mm[1], [4, 5, 6])
    assert tp.has_orientation


def test_without_tool_vector_the_tool_is_vertical(tmp_path):
    tp = read_csv(write(tmp_path, "x,y,z\n0,0,0\n1,0,0\n1,1,0\n"))
    assert not tp.has_orientation
    np.testing.assert_array_equal(tp.O, np.tile([0.0, 0.0, 1.0], (3, 1)))


@pytest.mark.parametrize("name,factor", [("feed", 1.0), ("f", 1.0), ("F", 1.0),
                                         ("feed_mm_min", 1.0), ("feed [mm/min]", 1.0),
                                         ("feedrate", 1.0), ("feed_mm_s", 60.0),
                                         ("F (mm/s)", 60.0), ("feed_ipm", 25.4)])
def test_feed_column_and_its_units(tmp_path, name, factor):
    tp = read_csv(write(tmp_path, f"x,y,z,{name}\n0,0,0,100\n1,0,0,200\n2,0,0,300\n"))
    assert math.isnan(tp.feed_mm_min[0])  # nothing arrives at the start point
    np.testing.assert_allclose(tp.feed_mm_min[1:], [200 * factor, 300 * factor])


@pytest.mark.parametrize("sep", [";", "\t"])
def test_semicolon_and_tab_separators(tmp_path, sep):
    text = sep.join("xyzijk") + "\n" + sep.join("0 0 0 0 0 1".split()) + "\n" \
        + sep.join("1 2 3 0 0 1".split()) + "\n"
    tp = read_csv(write(tmp_path, text))
    np.testing.assert_allclose(tp.P_mm[1], [1, 2, 3])


def test_semicolon_file_with_decimal_commas(tmp_path):
    tp = read_csv(write(tmp_path, "X [mm];Y [mm];Z [mm]\n0,5;1,25;-2,0\n3,5;4;5\n"))
    np.testing.assert_allclose(tp.P_mm, [[0.5, 1.25, -2.0], [3.5, 4, 5]])


def test_whitespace_separated_file(tmp_path):
    tp = read_csv(write(tmp_path, "x y z\n0 0 0\n1.5   2\t3\n"))
    np.testing.assert_allclose(tp.P_mm[1], [1.5, 2, 3])


def test_quoted_header_names(tmp_path):
    tp = read_csv(write(tmp_path, '"x","y","z"\n0,0,0\n1,2,3\n'))
    np.testing.assert_allclose(tp.P_mm[1], [1, 2, 3])


def test_blank_and_comment_lines_are_skipped_and_lines_counted(tmp_path):
    text = "# exported by hand\n\nx,y,z\n# first\n0,0,0\n\n   \n# second\n1,0,0\n2,0,0\n"
    tp = read_csv(write(tmp_path, text))
    assert len(tp) == 3
    assert tp.line.tolist() == [5, 9, 10]


def test_commented_header_as_numpy_savetxt_writes_it(tmp_path):
    tp = read_csv(write(tmp_path, "# x,y,z,i,j,k\n0,0,0,0,0,1\n1,1,1,0,1,0\n"))
    assert tp.has_orientation
    np.testing.assert_allclose(tp.O[1], [0, 1, 0])
    assert tp.warnings == ()


@pytest.mark.parametrize("ncols", [3, 6])
def test_headerless_file_of_3_or_6_columns_warns(tmp_path, ncols):
    rows = ["0,0,0,0,0,1", "1,2,3,1,0,0"]
    tp = read_csv(write(tmp_path, "\n".join(r[: 2 * ncols - 1] for r in rows) + "\n"))
    np.testing.assert_allclose(tp.P_mm[1], [1, 2, 3])
    assert tp.has_orientation == (ncols == 6)
    assert len(tp.warnings) == 1 and "no header" in tp.warnings[0] and ":1:" in tp.warnings[0]


def test_inch_columns_are_converted(tmp_path):
    tp = read_csv(write(tmp_path, "x [in],y [in],z [in],feed [in/min]\n0,0,0,1\n1,2,-1,10\n"))
    assert tp.units == "inch"
    np.testing.assert_allclose(tp.P_mm[1], [25.4, 50.8, -25.4])
    np.testing.assert_allclose(tp.feed_mm_min[1], 254.0)


def test_tool_vector_within_one_percent_is_renormalised(tmp_path):
    tp = read_csv(write(tmp_path, "x,y,z,i,j,k\n0,0,0,0,0,1.009\n1,0,0,0.6,0,0.796\n"))
    np.testing.assert_allclose(np.linalg.norm(tp.O, axis=1), 1.0, rtol=0, atol=1e-15)
    np.testing.assert_allclose(tp.O[1], np.array([0.6, 0, 0.796]) / math.hypot(0.6, 0.796))


def test_bom_and_crlf(tmp_path):
    p = write(tmp_path, "x,y,z\n0,0,0\n1,2,3\n", newline="\r\n", bom=True)
    tp = read_csv(p)
    np.testing.assert_allclose(tp.P_mm[1], [1, 2, 3])
    assert tp.line.tolist() == [2, 3]


def test_unknown_columns_are_ignored_with_a_warning(tmp_path):
    tp = read_csv(write(tmp_path, "id,x,y,z,time\n1,0,0,0,0.0\n2,1,0,0,0.1\n"))
    np.testing.assert_allclose(tp.P_mm[1], [1, 0, 0])
    assert any("'id'" in w and "'time'" in w for w in tp.warnings)


def test_consecutive_duplicates_are_dropped_with_one_warning(tmp_path):
    tp = read_csv(write(tmp_path, "x,y,z\n0,0,0\n1,0,0\n1,0,0\n2,0,0\n"))
    assert len(tp) == 3 and len(tp.warnings) == 1 and "line 4" in tp.warnings[0]


# ---------------------------------------------------------------- rejected inputs

@pytest.mark.parametrize("header,missing", [("y,z,i,j,k", "no x column"),
                                            ("x_mm,z_mm", "no y column"),
                                            ("x,y,feed", "no z column"),
                                            ("a1,b1,c1", "no x, y, z column")])
def test_missing_coordinate_column(tmp_path, header, missing):
    p = write(tmp_path, f"# poses\n{header}\n1,2,3,4,5\n")
    assert_error(p, 2, missing)


@pytest.mark.parametrize("header", ["x,y,z,X", "x,px,y,z", "x,y,z,f,feed_mm_s"])
def test_duplicate_column(tmp_path, header):
    role = "feed" if "f," in header else "x"
    assert_error(write(tmp_path, f"{header}\n1,2,3,4\n"), 1, f"duplicate column {role}")


@pytest.mark.parametrize("header,present,absent", [("x,y,z,i,j", "i,j", "k"),
                                                   ("x,y,z,k", "k", "i,j")])
def test_partial_tool_vector_columns(tmp_path, header, present, absent):
    p = write(tmp_path, f"{header}\n" + ",".join(["0"] * header.count(",")) + ",1\n")
    assert_error(p, 1, f"has {present} but no {absent}")


@pytest.mark.parametrize("row,nfields", [("1,2", 2), ("1,2,3,4", 4), ("1,2,3,", 4)])
def test_wrong_field_count(tmp_path, row, nfields):
    p = write(tmp_path, f"x,y,z\n0,0,0\n\n{row}\n")
    assert_error(p, 4, f"row has {nfields} fields", "header has 3 columns")


@pytest.mark.parametrize("value,text", [("nan", "y_mm is nan"), ("-inf", "y_mm is -inf"),
                                        ("Infinity", "y_mm is Infinity"),
                                        ("1.2.3", "y_mm: '1.2.3' is not a number"),
                                        ("", "y_mm is missing"),
                                        ("0x10", "y_mm: '0x10' is not a number")])
def test_bad_numbers_name_their_column(tmp_path, value, text):
    p = write(tmp_path, f"x_mm,y_mm,z_mm\n0,0,0\n1,{value},3\n")
    assert_error(p, 3, f"column {text}")


def test_bad_feed_value(tmp_path):
    assert_error(write(tmp_path, "x,y,z,feed\n0,0,0,1\n1,0,0,nan\n"), 3, "column feed is nan")
    assert_error(write(tmp_path, "x,y,z,feed\n0,0,0,1\n1,0,0,0\n", "z.csv"), 3,
                 "feed 0 must be positive")


def test_tool_vector_off_unit_length(tmp_path):
    p = write(tmp_path, "x,y,z,i,j,k\n0,0,0,0,0,1\n1,0,0,0,0,1.02\n")
    assert_error(p, 3, "tool axis (0, 0, 1.02)", "length 1.02")


def test_zero_tool_vector(tmp_path):
    assert_error(write(tmp_path, "x,y,z,i,j,k\n0,0,0,0,0,0\n1,0,0,0,0,1\n"), 2, "length 0")


@pytest.mark.parametrize("header,text", [("x [m],y [m],z [m]", "'x [m]': unknown length unit 'm'"),
                                         ("x,y,z,feed [m/min]", "unknown feed unit 'mmin'"),
                                         ("x [mm],y [in],z [mm]", "different units")])
def test_bad_units(tmp_path, header, text):
    assert_error(write(tmp_path, f"{header}\n0,0,0,1\n"), 1, text)


@pytest.mark.parametrize("header", ["x,y,z,a,c", "x,y,z,B [deg]"])
def test_rotary_angle_columns_are_refused(tmp_path, header):
    assert_error(write(tmp_path, f"{header}\n0,0,0,0,0\n"), 1, "rotary-axis angle")


def test_headerless_file_of_4_columns(tmp_path):
    assert_error(write(tmp_path, "\n1,2,3,4\n5,6,7,8\n"), 2, "no header and 4 numeric columns")


def test_fewer_than_two_distinct_points(tmp_path):
    assert_error(write(tmp_path, "x,y,z\n1,2,3\n1,2,3\n"), 2, "fewer than two distinct")


def test_header_without_rows(tmp_path):
    msg = error_of(write(tmp_path, "x,y,z\n"))
    assert msg.startswith(f"{tmp_path / 'path.csv'}: ") and "no CL points" in msg


def test_comments_only(tmp_path):
    assert "no data rows" in error_of(write(tmp_path, "# nothing here\n"))


# ---------------------------------------------------------------- the shared benchmark

def test_shared_fan_shaped_toolposes(shared_data):
    path = shared_data / "ijms2021_fan_shaped_5axis_toolposes.csv"
    tp = read_csv(path)
    raw = np.loadtxt(path, delimiter=",", skiprows=1)
    assert raw.shape == (25, 6) and len(tp) == 25
    assert tp.has_orientation and tp.units == "mm" and tp.warnings == ()
    np.testing.assert_array_equal(tp.P_mm, raw[:, :3])
    # The file rounds the vectors to 4 decimals; the reader must hand on unit vectors.
    assert np.abs(np.linalg.norm(raw[:, 3:], axis=1) - 1).max() > 1e-6
    np.testing.assert_allclose(np.linalg.norm(tp.O, axis=1), 1.0, rtol=0, atol=1e-15)
    np.testing.assert_allclose(tp.O, raw[:, 3:] / np.linalg.norm(raw[:, 3:], axis=1)[:, None])
    assert tp.move[0] == START and (tp.move[1:] == FEED).all()
    assert tp.segments() == [slice(0, 25)]
    assert tp.line.tolist() == list(range(2, 27))
    tilt = np.degrees(np.arccos(tp.O[:, 2]))
    assert 10.1 < tilt.min() < 10.3 and 41.4 < tilt.max() < 41.6


def _csv_variants():
    rng = np.random.default_rng(3)
    n = 40
    t = np.linspace(0, 1, n)
    P = np.c_[10 * np.cos(t), 10 * np.sin(t), t]
    O = np.c_[0.1 * np.sin(3 * t), 0.1 * np.cos(3 * t), np.ones(n)]
    O *= (1 + rng.uniform(-0.004, 0.004, n))[:, None] / np.linalg.norm(O, axis=1)[:, None]
    feed = rng.uniform(100, 3000, n)
    rows = lambda cols, fmt, sep: [sep.join(fmt.format(v) for v in r) for r in cols]
    yield "plain.csv", "x,y,z,i,j,k\n" + "\n".join(rows(np.c_[P, O], "{:.6f}", ",")) + "\n"
    yield "feed.csv", "X [mm],Y [mm],Z [mm],i,j,k,F [mm/s]\n" + "\n".join(rows(np.c_[P, O, feed], "{:.9g}", ",")) + "\n"
    yield "inch.csv", "x_in;y_in;z_in\n" + "\n".join(rows(P / 25.4, "{:+.5e}", ";")) + "\n"
    yield "tabs.csv", "k\ti\tj\tz\ty\tx\n" + "\n".join(rows(np.c_[O[:, [2, 0, 1]], P[:, ::-1]], " {:.4f} ", "\t")) + "\n"
    yield "headerless.csv", "\n".join(rows(np.c_[P, O], "{:.7f}", ",")) + "\n"
    yield "comment.csv", "# x y z i j k\n" + "\n".join(rows(np.c_[P, O], "{:.6e}", ",")) + "\n"
    # rows the whole-block reading leaves to the row-by-row one: a decimal comma, quotes, a
    # blank and a comment between rows, a feed column in ipm
    body = rows(np.c_[P, O], "{:.6f}", ";")
    body[5] = body[5].replace(".", ",", 1)
    body[7] = '"' + body[7].replace(";", '";"', 1) + '"'
    yield "mixed.csv", "x;y;z;i;j;k\n" + "\n".join(body[:10] + ["", "# half way"] + body[10:]) + "\n"
    yield "ipm.csv", "x,y,z,feed_ipm\n" + "\n".join(rows(np.c_[P, feed / 25.4], "{:.6f}", ",")) + "\n"


@pytest.mark.parametrize("block", [7, 8192])
def test_rows_read_at_once_are_those_read_one_by_one(tmp_path, monkeypatch, block):
    import feedopt.io.csv as C

    monkeypatch.setattr(C, "ROW_BLOCK", block)
    real, at_once = C._add_plain_rows, {}

    def seen(builder, layout, rows):
        ok = real(builder, layout, rows)
        at_once.setdefault(Path(builder.path).name, []).append(ok)
        return ok

    monkeypatch.setattr(C, "_add_plain_rows", seen)
    for name, text in _csv_variants():
        f = tmp_path / name
        f.write_text(text)
        fast = read_csv(f)
        with monkeypatch.context() as m:
            m.setattr(C, "_add_plain_rows", lambda *a: False)
            slow = read_csv(f)
        for k, v in vars(slow).items():
            w = getattr(fast, k)
            assert (np.array_equal(v, w, equal_nan=True) if isinstance(v, np.ndarray) else v == w), (name, k)
    # the plain files were read a block at a time; the mixed one's odd rows one by one
    assert all(all(v) for k, v in at_once.items() if k != "mixed.csv") and len(at_once) == 8
    assert not all(at_once["mixed.csv"])


def test_the_first_bad_row_is_named_though_the_file_breaks_later(tmp_path, monkeypatch):
    import feedopt.io.csv as C

    monkeypatch.setattr(C, "ROW_BLOCK", 16)
    rows = [f"{k * 0.5:.3f},{k * 0.25:.3f},0,0,0,1" for k in range(100)]
    rows[40] = "20.000,nan,0,0,0,1"         # line 42: in the third block of rows
    f = tmp_path / "bad.csv"
    f.write_bytes(("x,y,z,i,j,k\n" + "\n".join(rows[:90])).encode() + b"\n\x00\x01binary\n")
    with pytest.raises(InputError, match=r"bad\.csv:42: column y is nan"):
        read_csv(f)
    rows[40] = "20.000,10.000,0,0,0,1.2"    # a tool vector 20% long
    f.write_text("x,y,z,i,j,k\n" + "\n".join(rows) + "\n")
    with pytest.raises(InputError, match=r"bad\.csv:42: tool axis \(0, 0, 1\.2\) has length 1\.2"):
        read_csv(f)
