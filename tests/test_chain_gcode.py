"""G-code for chain machines: the head-head sample's C and A words read back, and the control's
power-on motion mode (--initial-motion) for dense ISO programs with axis words before any G0/G1."""
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from feedopt.cli import main
from feedopt.errors import InputError
from feedopt.io import read_toolpath
from feedopt.kinematics import Kinematics
from feedopt.machine import load_machine

ROOT = Path(__file__).resolve().parents[1]
HEAD = ROOT / "configs" / "demo-5axis-ac-head.yaml"
XYZ_MACHINE = ROOT / "configs" / "thesis-2axis.yaml"


def test_head_head_sample_reads_back_as_its_csv():
    # ac5_hemisphere_head.ngc carries the head's X Y Z A C; the CSV carries the poses
    m = load_machine(HEAD)
    csv = read_toolpath(ROOT / "samples" / "ac5_hemisphere_head.csv")
    nc = read_toolpath(ROOT / "samples" / "ac5_hemisphere_head.ngc", kinematics=m.kinematics)
    start = int(np.argmax(nc.move == 2)) - 1
    P, O = nc.P_mm[start:], nc.O[start:]
    assert P.shape == csv.P_mm.shape
    assert np.abs(P - csv.P_mm).max() < 1e-5        # 1e-6 mm and deg words, 120 mm lever
    assert np.abs(O - csv.O).max() < 1e-7
    # the tool axis sweeps from vertical to horizontal, A from 0 to 90 deg
    A = nc.axes[start:, 3]
    assert A[0] == pytest.approx(0.0, abs=1e-8) and A[-1] == pytest.approx(np.pi / 2, abs=1e-8)
    assert abs(O[-1, 2]) < 1e-7


def test_head_head_words_by_hand(tmp_path):
    # A 90 C 0 on the head: the tool points along -Y, the tip swings 120 mm (the pivot length)
    kin = load_machine(HEAD).kinematics
    f = tmp_path / "p.ngc"
    f.write_text("G21 G90\nG0 X0 Y0 Z0 A0 C0\nG1 F1000 X0 Y0 Z0 A90 C0\nX10 A90 C90\n")
    tp = read_toolpath(f, kinematics=kin)
    assert np.allclose(tp.P_mm[1], [0, 120, 120], atol=1e-9)
    assert np.allclose(tp.O[1], [0, -1, 0], atol=1e-12)
    # C 90 turns the fork about Z: the tool points along +X, the tip 120 mm to -X of the pivot
    assert np.allclose(tp.O[2], [1, 0, 0], atol=1e-12)
    assert np.allclose(tp.P_mm[2], [10 - 120, 0, 120], atol=1e-9)


DENSE = "%\nO0001\nN5G55X0.000Y0.00Z300.00\nN10X20.Y5.Z250.G1F1500\nN15X30.\nN20M30\n%\n"


def test_axis_words_before_a_motion_mode_are_refused_naming_the_option(tmp_path):
    f = tmp_path / "dense.nc"
    f.write_text(DENSE)
    with pytest.raises(InputError) as e:
        read_toolpath(f, kinematics=Kinematics("xyz"))
    msg = str(e.value)
    assert msg.startswith(f"{f}:3:") and "--initial-motion G0 or G1" in msg


@pytest.mark.parametrize("mode", ["G0", "G00", "g0"])
def test_initial_motion_is_the_power_on_mode(tmp_path, mode):
    f = tmp_path / "dense.nc"
    f.write_text(DENSE)
    tp = read_toolpath(f, kinematics=Kinematics("xyz"), initial_motion=mode)
    # N5 is a rapid in the power-on mode; N10 switches to G1 at its end, N15 feeds on
    assert np.allclose(tp.P_mm, [[0, 0, 300], [20, 5, 250], [30, 5, 250]])
    assert list(tp.move) == [1, 2, 2]


@pytest.mark.parametrize("mode", ["G1", "G01"])
def test_power_on_in_g1_still_needs_a_known_start(tmp_path, mode):
    # a feed move from an unknown position stays refused (nothing says where the tool is)
    f = tmp_path / "dense.nc"
    f.write_text(DENSE)
    with pytest.raises(InputError, match=":3: feed move from an unknown position"):
        read_toolpath(f, kinematics=Kinematics("xyz"), initial_motion=mode)
    f.write_text("G0 X0 Y0 Z300\nG90\nN5X10.Y0.00Z300.00\n")
    tp = read_toolpath(f, kinematics=Kinematics("xyz"), initial_motion=mode)
    assert list(tp.move) == [1, 1]           # G0 programmed: the power-on mode no longer counts


def test_initial_motion_bad_value(tmp_path):
    f = tmp_path / "dense.nc"
    f.write_text(DENSE)
    from feedopt.errors import FeedoptError

    with pytest.raises(FeedoptError, match="G0 or G1"):
        read_toolpath(f, kinematics=Kinematics("xyz"), initial_motion="G2")
    res = CliRunner().invoke(main, ["inspect", str(f), "-m", str(XYZ_MACHINE), "--initial-motion", "G2"])
    assert res.exit_code == 2 and "G0 or G1" in res.output


def test_initial_motion_reaches_run_and_its_summary(tmp_path):
    import json

    f = tmp_path / "dense.nc"
    f.write_text("N5G17G21G90X0.000Y0.00Z0.00\nN10X20.Y5.G1F1500\nN15X30.\nN20X30.Y20.\nN25M30\n")
    out = tmp_path / "out"
    res = CliRunner().invoke(main, ["run", str(f), "-m", str(XYZ_MACHINE), "-o", str(out), "-q"])
    assert res.exit_code == 1 and "--initial-motion" in res.output and not out.exists()
    res = CliRunner().invoke(main, ["run", str(f), "-m", str(XYZ_MACHINE), "-o", str(out), "-q",
                                    "--initial-motion", "G0", "--no-verify", "--schedule", "constant"])
    assert res.exit_code == 0, res.output
    s = json.loads((out / "dense.summary.json").read_text())
    assert s["options"]["initial_motion"] == "G0"
    # without the option the summary does not carry it, so older content hashes stay valid
    f2 = tmp_path / "plain.nc"
    f2.write_text("G17 G21 G90\nG0 X0 Y0 Z0\nG1 X20 Y5 F1500\nX30\nX30 Y20\nM30\n")
    res = CliRunner().invoke(main, ["run", str(f2), "-m", str(XYZ_MACHINE), "-o", str(out), "-q",
                                    "--no-verify", "--schedule", "constant"])
    assert res.exit_code == 0, res.output
    assert "initial_motion" not in json.loads((out / "plain.summary.json").read_text())["options"]


def test_verify_rereads_with_the_recorded_initial_motion(tmp_path):
    f = tmp_path / "dense.nc"
    f.write_text("N5G17G21G90X0.000Y0.00Z0.00\nN10X20.Y5.G1F1500\nN15X30.\nN20X30.Y20.\nN25M30\n")
    out = tmp_path / "out"
    res = CliRunner().invoke(main, ["run", str(f), "-m", str(XYZ_MACHINE), "-o", str(out), "-q",
                                    "--initial-motion", "G0"])
    assert res.exit_code == 0, res.output
    res = CliRunner().invoke(main, ["verify", str(out / "dense.summary.json"), "-q"])
    # the program is read again as run read it (a refusal would be an error naming the option)
    assert res.exit_code == 0 and "error" not in res.output, res.output
