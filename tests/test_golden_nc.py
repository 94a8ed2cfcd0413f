"""The golden-program comparison (tests/golden_nc.py) passes what it should and fails what it must."""
import re
from pathlib import Path

import pytest
from golden_nc import CYCLE_REL_TOL, SLP_TOL, assert_golden, compare_programs

GOLDEN = Path(__file__).resolve().parent / "golden" / "golden_part.nc"

#: a small program with a rapid, G93 feed blocks and a program end; block times 0.1, 0.2, 0.1 s
#: (F = 600, 300, 600 per minute), total T = 0.4 s
PROGRAM = """(feedopt 0.1.0)
(predicted cycle time: 0.400 s [feed moves; programmed 0.300 s])
(feed schedule: optimized; blocks 2 CL -> 3)
G21 G90 G94
G0 X0.000 Y0.000 Z0.000 A15.000 C180.000
G93 G1 X1.000 Y0.100 F600.000
X3.000 Y0.300 A15.010 F300.000
X4.000 C179.000 F600.000
G94
M30
"""
T = 0.4


def sub(text, old, new):
    assert old in text
    return text.replace(old, new, 1)


def test_derived_tolerance():
    # 5 * tol per solve, 1 + 3 refine rounds + 6 guarantee rounds of solves
    assert SLP_TOL == 2e-4
    assert CYCLE_REL_TOL == pytest.approx(5 * 2e-4 * 10)


def test_identical_and_within_tolerance_pass():
    assert compare_programs(PROGRAM, PROGRAM) == []
    # a block lasting CYCLE_REL_TOL * T / 2 longer: F = 60 / (0.1 + 0.002)
    slower = 60.0 / (0.1 + CYCLE_REL_TOL * T / 2)
    assert compare_programs(sub(PROGRAM, "X1.000 Y0.100 F600.000", f"X1.000 Y0.100 F{slower:.3f}"), PROGRAM) == []
    # an axis word one unit off in its last digit (rounding on another machine)
    assert compare_programs(sub(PROGRAM, "X4.000 C179.000", "X4.001 C179.000"), PROGRAM) == []
    # the header's predicted time within the relative tolerance
    t = 0.400 * (1 + CYCLE_REL_TOL / 2)
    assert compare_programs(sub(PROGRAM, "cycle time: 0.400 s", f"cycle time: {t:.3f} s"), PROGRAM) == []


@pytest.mark.parametrize("old,new", [
    ("G94\nM30\n", "G94\n"),                                   # a line fewer
    ("M30", "M2"),                                             # another program end
    ("G93 G1 X1.000", "G94 G1 X1.000"),                        # another feed mode
    ("G93 G1 X1.000", "G93 G2 X1.000"),                        # another motion mode
    ("X1.000 Y0.100", "Y0.100 X1.000"),                        # word order
    ("X4.000 C179.000", "X4.000 A15.010 C179.000"),            # a modal word repeated
    ("X3.000 Y0.300 A15.010", "X3.000 Y0.300"),                # a word missing
    ("X4.000 C179.000", "X4.0000 C179.000"),                   # other decimals
    ("(feed schedule: optimized;", "(feed schedule: constant;"),  # comment text
    ("blocks 2 CL -> 3", "blocks 2 CL -> 4"),                  # an integer in a comment
    ("G21 G90 G94", "G20 G90 G94"),                            # a non-motion line
])
def test_structural_changes_fail(old, new):
    assert compare_programs(sub(PROGRAM, old, new), PROGRAM)


def test_numeric_changes_beyond_tolerance_fail():
    # a block lasting 2 * CYCLE_REL_TOL * T longer than expected (total time off by as much)
    slower = 60.0 / (0.1 + 2 * CYCLE_REL_TOL * T)
    d = compare_programs(sub(PROGRAM, "X1.000 Y0.100 F600.000", f"X1.000 Y0.100 F{slower:.3f}"), PROGRAM)
    assert any("line 6: F" in m for m in d) and any("total feed time" in m for m in d)
    # two blocks trading time (the total unchanged): each off by 2 * CYCLE_REL_TOL * T
    dt = 2 * CYCLE_REL_TOL * T
    text = sub(PROGRAM, "X1.000 Y0.100 F600.000", f"X1.000 Y0.100 F{60 / (0.1 + dt):.3f}")
    text = sub(text, "X4.000 C179.000 F600.000", f"X4.000 C179.000 F{60 / (0.1 - dt):.3f}")
    d = compare_programs(text, PROGRAM)
    assert len(d) == 2 and not any("total" in m for m in d)
    # an axis word off by more than its rate (X: 10 mm/s over its blocks) times CYCLE_REL_TOL * T
    x = 3.0 + 10.0 * CYCLE_REL_TOL * T + 0.002
    assert compare_programs(sub(PROGRAM, "X3.000 Y0.300", f"X{x:.3f} Y0.300"), PROGRAM)
    # a rapid's words are CL points: one unit of the last digit, no more
    assert compare_programs(sub(PROGRAM, "G0 X0.000", "G0 X0.002"), PROGRAM)
    # the header's predicted time off by twice the tolerance
    t = 0.400 * (1 + 2 * CYCLE_REL_TOL) + 0.001
    assert compare_programs(sub(PROGRAM, "cycle time: 0.400 s", f"cycle time: {t:.3f} s"), PROGRAM)


def test_golden_file_against_mutations_of_itself():
    text = GOLDEN.read_text()
    assert compare_programs(text, text) == []
    # one F word doubled (its block takes half the time: far more than the tolerance)
    line = next(ln for ln in text.splitlines() if re.search(r" F\d", ln) and "G93" not in ln)
    f = float(line.rsplit("F", 1)[1])
    assert compare_programs(text.replace(line, line.rsplit("F", 1)[0] + f"F{f / 2:.3f}", 1), text)
    assert compare_programs(text.replace("G93 G1", "G1", 1), text)


def test_update_golden_rewrites_the_file(tmp_path, monkeypatch):
    g = tmp_path / "g.nc"
    g.write_text(PROGRAM)
    changed = sub(PROGRAM, "M30", "M2")
    with pytest.raises(AssertionError, match="FEEDOPT_UPDATE_GOLDEN"):
        assert_golden(changed, g)
    monkeypatch.setenv("FEEDOPT_UPDATE_GOLDEN", "1")
    assert_golden(changed, g)
    assert g.read_text() == changed
    monkeypatch.delenv("FEEDOPT_UPDATE_GOLDEN")
    assert_golden(changed, g)
