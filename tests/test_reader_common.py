"""Hostile files, the same for every reader: empty, binary, absurd lines, too few points."""
import math
from pathlib import Path
import time

import numpy as np
import pytest

from feedopt.errors import InputError
from feedopt.io import read_toolpath
from feedopt.io.common import MAX_LINE_CHARS, PointBuilder
from feedopt.kinematics import Kinematics
from feedopt.toolpath import FEED, RAPID, START

FORMATS = {"csv": ".csv", "apt": ".apt", "gcode": ".ngc"}


def read(path, fmt):
    return read_toolpath(path, fmt=fmt, kinematics=Kinematics("xyz"))


@pytest.mark.parametrize("fmt", FORMATS)
def test_empty_and_blank_files(tmp_path, fmt):
    for content in (b"", b"\n\n  \r\n"):
        p = tmp_path / f"empty{FORMATS[fmt]}"
        p.write_bytes(content)
        with pytest.raises(InputError, match="empty file") as e:
            read(p, fmt)
        assert str(p) in str(e.value)


@pytest.mark.parametrize("fmt", FORMATS)
def test_binary_data(tmp_path, fmt):
    p = tmp_path / f"blob{FORMATS[fmt]}"
    p.write_bytes(bytes(range(256)) * 64)
    with pytest.raises(InputError, match="binary") as e:
        read(p, fmt)
    assert f"{p}:1:" in str(e.value)


@pytest.mark.parametrize("fmt", FORMATS)
def test_absurdly_long_line_fails_fast_in_bounded_memory(tmp_path, fmt):
    p = tmp_path / f"long{FORMATS[fmt]}"
    with open(p, "wb") as f:  # 200 MB on one line: must be refused after reading ~16 kB
        f.write({"csv": b"x,y,z\n", "apt": b"UNITS/MM\n", "gcode": b"G21\n"}[fmt])
        chunk = b"1" * (1 << 20)
        for _ in range(200):
            f.write(chunk)
    t0 = time.perf_counter()
    with pytest.raises(InputError, match="longer than") as e:
        read(p, fmt)
    assert time.perf_counter() - t0 < 2.0
    assert f"{p}:2:" in str(e.value) and str(MAX_LINE_CHARS) in str(e.value)


@pytest.mark.parametrize("fmt,text", [
    ("csv", "x,y,z\n1,2,3\n"),
    ("apt", "GOTO/1,2,3\n"),
    ("gcode", "G0 X1 Y2 Z3\n"),
    ("csv", "x,y,z\n1,2,3\n1,2,3\n"),
])
def test_fewer_than_two_distinct_points(tmp_path, fmt, text):
    p = tmp_path / f"one{FORMATS[fmt]}"
    p.write_text(text)
    with pytest.raises(InputError, match="fewer than two distinct"):
        read(p, fmt)


def test_latin1_comments_are_text(tmp_path):
    p = tmp_path / "latin.ngc"
    p.write_bytes(b"(Bohrung \xd8 6 mm)\nG0 X0 Y0 Z0\nG1 X1 F100\n")
    tp = read(p, "gcode")
    assert len(tp) == 2


def test_missing_file_and_directory(tmp_path):
    with pytest.raises(InputError, match="no such file"):
        read(tmp_path / "nope.csv", "csv")
    with pytest.raises(InputError, match="directory"):
        read(tmp_path, "csv")


def test_builder_duplicates_and_swivel():
    b = PointBuilder("t.csv", "csv")
    for i, x in enumerate([0, 1, 1, 1, 2]):
        if i == 3:
            b.add_statement(4, "kept")  # stands before the second duplicate
        b.add_point((x, 0, 0), (0, 0, 1), FEED, 100.0, i + 2)
    b.add_statement(7, "trailing")
    tp = b.build()
    assert tp.P_mm[:, 0].tolist() == [0, 1, 2]
    assert tp.move.tolist() == [START, FEED, FEED]
    assert len(tp.warnings) == 1 and "2 consecutive duplicate points" in tp.warnings[0]
    assert tp.statements[0].index == 2  # moved from the dropped point to the next kept one
    assert tp.statements[1].index == 3  # trailing statements stay trailing
    b = PointBuilder("t.csv", "csv")
    b.add_point((0, 0, 0), (0, 0, 1), FEED, 100.0, 2)
    b.add_point((0, 0, 0), (0, 0.6, 0.8), FEED, 100.0, 3)
    assert len(b.build()) == 2  # an orientation-only feed move is kept (rotary.py times it)
    b = PointBuilder("t.csv", "csv")  # a swivel as a rapid is fine
    b.add_point((0, 0, 0), (0, 0, 1), FEED, 100.0, 2)
    b.add_point((0, 0, 0), (0, 0.6, 0.8), RAPID, np.nan, 3)
    b.add_point((1, 0, 0), (0, 0.6, 0.8), FEED, 100.0, 4)
    assert len(b.build()) == 3


# ---------------------------------------------------------------- duplicate poses within noise

@pytest.mark.parametrize("fmt", FORMATS)
def test_poses_repeated_within_noise_are_dropped_with_one_warning(tmp_path, fmt):
    """Rows that repeat a pose up to rounding noise (tip within 1e-6 mm, axis within 1e-6 rad)
    are one pose; each reader goes through the builder, so all three drop them alike."""
    # axis (0, 0.2588190, 0.9659258) and (0, 0.2588191, 0.9659258): 9.0e-8 rad apart
    # (hand-computed: the rows differ by 1e-7 in j; the normalised angle is ~1e-7 * 0.966)
    rows = [(0, 0, 0, "0.2588190"), (1, 0, 0, "0.2588190"), (1, 0, 0, "0.2588191"),
            (1.0000004, 0, 0, "0.2588190"), (2, 0, 0, "0.2588190")]
    if fmt == "csv":
        text = "x,y,z,i,j,k\n" + "".join(f"{x},{y},{z},0,{j},0.9659258\n" for x, y, z, j in rows)
    elif fmt == "apt":
        text = "FEDRAT/100\n" + "".join(f"GOTO/{x},{y},{z},0,{j},0.9659258\n" for x, y, z, j in rows)
    else:  # G-code has no tool vector on an xyz machine: noise in the tip only
        text = "G21 G90 G94 F100\nG0 X0 Y0 Z0\n" + "".join(f"G1 X{x} Y{y} Z{z}\n"
                                                            for x, y, z, _ in rows[1:])
    p = tmp_path / f"dup{FORMATS[fmt]}"
    p.write_text(text)
    tp = read(p, fmt)
    assert tp.P_mm[:, 0].tolist() == [0, 1, 2]
    dropped = [w for w in tp.warnings if "duplicate" in w]
    assert len(dropped) == 1 and "dropped 2 consecutive duplicate points" in dropped[0]


def test_noise_duplicates_compare_with_the_last_kept_point():
    """A creep of sub-noise steps is not swallowed: each point is compared with the last kept."""
    b = PointBuilder("t.csv", "csv")
    for i in range(6):
        b.add_point((0.6e-6 * i, 0, 0), (0, 0, 1), FEED, 100.0, i + 2)
    b.add_point((1, 0, 0), (0, 0, 1), FEED, 100.0, 8)
    tp = b.build()
    # kept: 0, 1.2e-6 (2 steps from 0), 2.4e-6, then 1: steps 1, 3 and 5 are dropped
    np.testing.assert_allclose(tp.P_mm[:, 0], [0, 1.2e-6, 2.4e-6, 1], rtol=0, atol=1e-15)
    assert "dropped 3 consecutive duplicate points" in tp.warnings[0]


def test_real_orientation_only_move_is_kept_not_dropped():
    """Tip fixed, tool axis turning by more than the noise (1e-6 rad): a move, not a duplicate
    (five-axis machines run it as a rotary move; machines without rotaries refuse it, below)."""
    b = PointBuilder("t.csv", "csv")
    b.add_point((0, 0, 0), (0, 0, 1), FEED, 100.0, 2)
    b.add_point((1, 0, 0), (0, 0, 1), FEED, 100.0, 3)
    t = 5e-6  # rad, five times the noise
    b.add_point((1, 0, 0), (0, math.sin(t), math.cos(t)), FEED, 100.0, 4)
    tp = b.build()
    assert len(tp) == 3 and not tp.warnings


def test_orientation_only_move_is_refused_without_rotary_axes(tmp_path):
    from feedopt.pipeline import fit_segments, load

    root = Path(__file__).resolve().parents[1]
    p = tmp_path / "t.csv"
    p.write_text("x,y,z,i,j,k\n0,0,0,0,0,1\n1,0,0,0,0,1\n1,0,0,0,0.6,0.8\n2,0,0,0,0.6,0.8\n")
    tp, m = load(p, root / "configs" / "thesis-2axis.yaml")
    with pytest.raises(InputError, match=r"t.csv:4: orientation-only feed move.*no rotary axes"):
        fit_segments(tp, m)


def test_machine_axes_turning_at_a_still_pose_are_not_duplicates():
    """G-code: C turning 180 deg with the tool vertical keeps tip and axis but moves the machine."""
    b = PointBuilder("t.ngc", "gcode")
    b.add_point((0, 0, 0), (0, 0, 1), FEED, 100.0, 2, axes=(0, 0, 0, 0, 0))
    b.add_point((1, 0, 0), (0, 0, 1), FEED, 100.0, 3, axes=(1, 0, 0, 0, 0))
    b.add_point((1, 0, 0), (0, 0, 1), RAPID, np.nan, 4, axes=(1, 0, 0, 0, math.pi))
    b.add_point((2, 0, 0), (0, 0, 1), FEED, 100.0, 5, axes=(2, 0, 0, 0, math.pi))
    tp = b.build()
    assert len(tp) == 4 and not tp.warnings
