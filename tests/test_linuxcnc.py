"""feedopt machine from-linuxcnc: LinuxCNC's INI rules, the written machine file against the INI
(units converted), placeholders that validate refuses by key, options that fill them."""
from __future__ import annotations

import math
import os
import stat
from pathlib import Path

import numpy as np
import pytest
import yaml
from click.testing import CliRunner

from feedopt import machine as machine_mod
from feedopt.cli import main
from feedopt.errors import FeedoptError, InputError
from feedopt.io import linuxcnc
from feedopt.io.linuxcnc import machine_from_linuxcnc, parse_ini
from feedopt.machine import load_machine, parse_machine

ROOT = Path(__file__).resolve().parents[1]

# Shaped like LinuxCNC's configs/sim/axis/vismach/5axis/table-rotary-tilting/xyzac-trt.ini:
# aligned "KEY = VALUE" columns, comments, the kinematics pins set by the INI's own HALCMD lines
# (sets on signals net-ed to the pins), the tool length netted to motion.tooloffset.z.
XYZAC_TRT = """\
[EMC]
VERSION = 1.1
MACHINE = sim-xyzac-trt-kins (switchkins)

[KINS]
#NOTE: for backwrds compatibility !!!!!!!!!!!!!!!!!!!
#      default switchkins-type == 0 is xyzac-trt-kins
KINEMATICS = xyzac-trt-kins sparm=identityfirst
    JOINTS = 5

[HAL]
          HALUI = halui
        HALFILE = LIB:basic_sim.tcl
POSTGUI_HALFILE = switchkins_postgui.hal
HALCMD = loadusr -W xyzac-trt-gui
HALCMD = net  :tool-offset  motion.tooloffset.z
HALCMD = net  :tool-offset  xyzac-trt-kins.tool-offset xyzac-trt-gui.tool-offset
HALCMD = net  :y-offset     xyzac-trt-kins.y-offset    xyzac-trt-gui.y-offset
HALCMD = net  :z-offset     xyzac-trt-kins.z-offset    xyzac-trt-gui.z-offset
HALCMD = sets :y-offset     {dy}
HALCMD = sets :z-offset     {dz}

# not currently supported by xyzac-trt-gui:
HALCMD = setp xyzac-trt-kins.x-rot-point 0
HALCMD = setp xyzac-trt-kins.y-rot-point 0
HALCMD = setp xyzac-trt-kins.z-rot-point 0

[TRAJ]
                COORDINATES = XYZAC
               LINEAR_UNITS = mm
              ANGULAR_UNITS = deg
    DEFAULT_LINEAR_VELOCITY = 20
        MAX_LINEAR_VELOCITY = 35
    MAX_LINEAR_ACCELERATION = 400

[EMCMOT]
      EMCMOT = motmod
SERVO_PERIOD = 1000000

[AXIS_X]
       MIN_LIMIT = -200
       MAX_LIMIT =  200
    MAX_VELOCITY =   20
MAX_ACCELERATION =  300

[AXIS_Y]
       MIN_LIMIT = -100
       MAX_LIMIT =  100
    MAX_VELOCITY =   20
MAX_ACCELERATION =  300

[AXIS_Z]
       MIN_LIMIT = -120
       MAX_LIMIT =  120
    MAX_VELOCITY =   20
MAX_ACCELERATION =  300

[AXIS_A]
       MIN_LIMIT = -100
       MAX_LIMIT =   50
    MAX_VELOCITY =   30
MAX_ACCELERATION =   300

[AXIS_C]
       MIN_LIMIT = -36000
       MAX_LIMIT =  36000
    MAX_VELOCITY =     30
MAX_ACCELERATION =    300

[JOINT_0]
              TYPE = LINEAR
      MAX_VELOCITY =   20
  MAX_ACCELERATION =  300
         MIN_LIMIT = -200
         MAX_LIMIT =  200

[JOINT_1]
              TYPE = LINEAR
      MAX_VELOCITY =   20
  MAX_ACCELERATION =  250
         MIN_LIMIT = -100
         MAX_LIMIT =  100

[JOINT_2]
              TYPE = LINEAR
      MAX_VELOCITY =   20
  MAX_ACCELERATION =  300
         MIN_LIMIT = -120
         MAX_LIMIT =  110

[JOINT_3]
            TYPE = ANGULAR
    MAX_VELOCITY =   30
MAX_ACCELERATION =  300
       MIN_LIMIT = -100
       MAX_LIMIT =   50

[JOINT_4]
            TYPE = ANGULAR
    MAX_VELOCITY =     25
MAX_ACCELERATION =    300
       MIN_LIMIT = -36000
       MAX_LIMIT =  36000
"""

# Shaped like .../5axis/table-dual-rotary/xyzab-tdr.ini, but in inches (to check the unit
# conversion) and with the pivot set by setp, one [SECTION]KEY reference among them.
XYZAB_TDR = """\
[EMC]
MACHINE = sim-xyzab-tdr-kins (switchkins)

[KINS]
#NOTE:
#      switchkins-type == 1 is xyzab-tdr-kins

KINEMATICS = xyzab_tdr_kins
    JOINTS = 5

[HAL]
        HALFILE = LIB:basic_sim.tcl
POSTGUI_HALFILE = xyzab-tdr-postgui.hal
HALCMD = net  :tool-offset  motion.tooloffset.z        xyzab-tdr-gui.tool_length
HALCMD = net  :tool-offset  xyzab_tdr_kins.tool-offset-z
HALCMD = setp xyzab_tdr_kins.x-offset -0.8
HALCMD = setp xyzab_tdr_kins.z-offset [PIVOT]Z_OFFSET
HALCMD = setp xyzab_tdr_kins.y-rot-point 1.5

[PIVOT]
Z_OFFSET = -0.4

[TRAJ]
                COORDINATES = XYZAB
               LINEAR_UNITS = inch
              ANGULAR_UNITS = degree
        MAX_LINEAR_VELOCITY = 1.2
    MAX_LINEAR_ACCELERATION = 16

[EMCMOT]
SERVO_PERIOD = 500000

[AXIS_X]
       MIN_LIMIT = -8
       MAX_LIMIT =  8
    MAX_VELOCITY =  0.8
MAX_ACCELERATION =  12
        MAX_JERK =  400

[AXIS_Y]
       MIN_LIMIT = -8
       MAX_LIMIT =  8
    MAX_VELOCITY =  0.8
MAX_ACCELERATION =  12

[AXIS_Z]
       MIN_LIMIT = -12
       MAX_LIMIT =  12
    MAX_VELOCITY =  0.8
MAX_ACCELERATION =  12

[AXIS_A]
       MIN_LIMIT = -3600
       MAX_LIMIT =  3600
    MAX_VELOCITY =    30
MAX_ACCELERATION =   300

[AXIS_B]
       MIN_LIMIT =   -180
       MAX_LIMIT =    180
    MAX_VELOCITY =     30
MAX_ACCELERATION =    300
"""


def ini_file(tmp_path, text, name="config.ini"):
    p = tmp_path / name
    p.write_text(text, encoding="utf-8")
    return p


def invoke(*args):
    return CliRunner().invoke(main, [str(a) for a in args], catch_exceptions=False)


def identified_servo_file(tmp_path) -> Path:
    """A servo-model file in the format feedopt identify writes (yaml.safe_dump of the machine
    file with closed_loop and tracking per axis), here from the thesis loops."""
    m = load_machine(ROOT / "configs" / "thesis-5axis-ac.yaml")
    doc = yaml.safe_load((ROOT / "configs" / "thesis-5axis-ac.yaml").read_text(encoding="utf-8"))
    for a in m.axes:
        doc["axes"][a.name]["closed_loop"] = {"num": list(a.num), "den": list(a.den)}
        doc["axes"][a.name]["tracking"] = dict(zip(("K1", "K2", "K3"), map(float, a.K)))
        del doc["axes"][a.name]["plant"], doc["axes"][a.name]["pid"]
    p = tmp_path / "identified.yaml"
    p.write_text("# Identified by feedopt\n" + yaml.safe_dump(doc, sort_keys=False, default_flow_style=None),
                 encoding="utf-8")
    return p


# -- the INI rules ---------------------------------------------------------------------------

def test_ini_rules_follow_linuxcnc():
    text = (
        "; a comment\n"
        "[AXIS_X]   # LinuxCNC matches the section at the line's start\n"
        "  # an indented comment\n"
        "MAX_VELOCITY = 20\n"
        "MAX_VELOCITY = 99\n"            # repeated key: the first wins
        "max_acceleration = 5\n"         # keys are case-sensitive
        "MAX_ACCELERATION = 300 # mm/s^2\n"
        "NAME = a # b ; c\n"             # inside a value # and ; are text
        "EMPTY =\n"
        "LONG = one \\\n"
        "two\n"
        "[AXIS_X]\n"                     # a repeated section is not read
        "MIN_LIMIT = -5\n"
        "[HAL]\n"
        "HALCMD = first\n"
        "HALCMD = second\n")
    ini = parse_ini(text, "c.ini")
    assert ini.get("AXIS_X", "MAX_VELOCITY").value == "20" and ini.get("AXIS_X", "MAX_VELOCITY").line == 4
    assert ini.get("AXIS_X", "MAX_ACCELERATION").value == "300 # mm/s^2"
    assert ini.get("AXIS_X", "max_acceleration").value == "5"
    assert ini.get("AXIS_X", "NAME").value == "a # b ; c"
    assert ini.get("AXIS_X", "EMPTY") is None
    assert ini.get("AXIS_X", "LONG").value == "one two"
    assert ini.get("AXIS_X", "MIN_LIMIT") is None
    assert [v.value for v in ini.all("HAL", "HALCMD")] == ["first", "second"]
    assert any("c.ini:12: [AXIS_X] again (first at line 2)" in w for w in ini.warnings)
    warnings = []
    assert linuxcnc.ini_number(ini, "AXIS_X", "MAX_ACCELERATION", warnings) == 300.0
    assert "reads the number 300 and ignores '# mm/s^2'" in warnings[0]
    assert linuxcnc.ini_number(ini, "AXIS_X", "MAX_VELOCITY", warnings) == 20.0
    assert "[AXIS_X] MAX_VELOCITY again (first at line 4)" in warnings[1]


def test_ini_include_and_bad_lines(tmp_path):
    (tmp_path / "axes.inc").write_text("[AXIS_X]\nMAX_VELOCITY = 7\n", encoding="utf-8")
    ini = linuxcnc.read_ini(ini_file(tmp_path, "[EMC]\nMACHINE = m\n#INCLUDE axes.inc\n"))
    v = ini.get("AXIS_X", "MAX_VELOCITY")
    assert v.value == "7" and v.file.endswith("axes.inc") and v.line == 2
    with pytest.raises(InputError, match=r"config.ini:3: #INCLUDE missing.inc: cannot read"):
        linuxcnc.read_ini(ini_file(tmp_path, "[EMC]\nMACHINE = m\n#INCLUDE missing.inc\n"))
    with pytest.raises(InputError, match="carriage return"):
        parse_ini("[EMC]\rMACHINE = m\n", "c.ini")
    ini = parse_ini("[AXIS_X]\r\nMAX_VELOCITY = 3\r\n", "c.ini")    # DOS line ends are fine
    assert ini.get("AXIS_X", "MAX_VELOCITY").value == "3"
    with pytest.raises(InputError) as exc:
        linuxcnc.ini_number(parse_ini("[AXIS_X]\nMAX_VELOCITY = fast\n", "c.ini"), "AXIS_X",
                            "MAX_VELOCITY", [])
    assert exc.value.line == 2 and "'fast' is not a number" in exc.value.message


# -- xyzac-trt -------------------------------------------------------------------------------

def test_xyzac_trt_limits_match_the_ini(tmp_path):
    draft = machine_from_linuxcnc(ini_file(tmp_path, XYZAC_TRT.format(dy=20, dz=10)))
    doc = yaml.safe_load(draft.text)
    # LinuxCNC's senses of A and C: a chain (the thesis's ac-table reads C the other way)
    assert draft.kind == "chain" and doc["kinematics"]["type"] == "chain"
    assert doc["servo_period_s"] == pytest.approx(1e-3, rel=1e-15)
    deg = math.pi / 180
    # [AXIS_L] and [JOINT_n], the tighter of both: Y's joint accelerates at 250, C's joint runs at 25
    want = {"X": (20, 300, (-200, 200)), "Y": (20, 250, (-100, 100)), "Z": (20, 300, (-120, 110)),
            "A": (30 * deg, 300 * deg, (-100, 50)), "C": (25 * deg, 300 * deg, (-36000, 36000))}
    for name, (v, a, travel) in want.items():
        node = doc["axes"][name]
        assert node["limits"]["vmax"] == pytest.approx(v, rel=1e-15)
        assert node["limits"]["amax"] == pytest.approx(a, rel=1e-15)
        assert node["limits"]["jmax"] == "FILL_ME"
        assert node["travel_deg" if name in "AC" else "travel_mm"] == list(travel)
        assert node["plant"] == "FILL_ME" and node["pid"] == "FILL_ME"
    assert doc["tangential"] == {"vmax": 35, "amax": 400, "jmax": "FILL_ME"}
    # the geometry the INI's HALCMD lines set: sets on signals net-ed to the kinematics pins
    # A's axis through rot-point + (0, y-offset, z-offset), C's through the rot-point
    assert doc["kinematics"]["rotaries"] == [
        {"name": "A", "side": "table", "direction": [1, 0, 0], "point_mm": [0, 20, 10]},
        {"name": "C", "side": "table", "direction": [0, 0, 1], "point_mm": [0, 0, 0]}]
    assert any("motion.tooloffset.z" in w for w in draft.warnings)
    assert any("switchkins_postgui.hal" in w for w in draft.warnings)
    assert set(draft.placeholders) >= {"axes.X.plant", "axes.C.pid", "axes.A.limits.jmax", "tangential.jmax",
                                       "contour.position_mm", "contour.orientation_rad"}


def test_missing_servo_model_is_refused_by_validate(tmp_path):
    out = tmp_path / "m.yaml"
    r = invoke("machine", "from-linuxcnc", ini_file(tmp_path, XYZAC_TRT.format(dy=0, dz=0)), "-o", out,
               "--jerk-from-accel", "0.1", "--contour-um", "20", "--contour-mrad", "1")
    assert r.exit_code == 0, r.output
    assert "10 placeholder(s)" in r.stderr and "axes.X.plant" in r.stderr
    r = invoke("validate", out)
    assert r.exit_code == 1 and "Traceback" not in r.output
    line = [i for i, t in enumerate(out.read_text().splitlines(), 1) if t.startswith("    plant:")][0]
    assert f"{out}:{line}: axes.X.plant: placeholder, fill in the plant {{Ka, Kt, rg, J, B}}" in r.stderr
    assert "9 more placeholders" in r.stderr


def test_all_options_give_a_machine_that_validates_and_runs(tmp_path):
    out = tmp_path / "xyzac.yaml"
    servo = identified_servo_file(tmp_path)
    r = invoke("machine", "from-linuxcnc", ini_file(tmp_path, XYZAC_TRT.format(dy=0, dz=0)), "-o", out,
               "--jerk-from-accel", "0.1", "--contour-um", "20", "--contour-mrad", "1", "--servo-from", servo)
    assert r.exit_code == 0, r.output
    assert "placeholder" not in r.stderr
    m = load_machine(out)
    assert m.kinematics.kind == "chain" and m.servo_period_s == pytest.approx(1e-3)
    ref = load_machine(ROOT / "configs" / "thesis-5axis-ac.yaml")
    for a, b in zip(m.axes, ref.axes):
        assert np.allclose(a.num, b.num, rtol=1e-15) and np.allclose(a.den, b.den, rtol=1e-15)
        assert a.limits.jmax == pytest.approx(a.limits.amax / 0.1, rel=1e-15)
    assert m.contour_position_mm == pytest.approx(0.020) and m.contour_orientation_rad == pytest.approx(1e-3)
    assert m.tangential.jmax == pytest.approx(4000.0)
    assert stat.S_IMODE(os.stat(out).st_mode) == 0o666 & ~_umask()
    r = invoke("run", ROOT / "samples" / "ac5_blade.csv", "-m", out, "-o", tmp_path / "run", "--no-verify", "-q")
    assert r.exit_code == 0, r.output
    assert (tmp_path / "run" / "ac5_blade.nc").is_file()


def test_nonzero_geometry_loads_as_linuxcncs_chain(tmp_path):
    # the written chain against LinuxCNC's xyzac-trt forward transform (trtfuncs.c with
    # conventional directions off), written out: tip = R(A about X through the A pivot)
    # R(C about Z through the rot-point) applied to the part point, as the joints see it
    draft = machine_from_linuxcnc(ini_file(tmp_path, XYZAC_TRT.format(dy=20, dz=10)), 0.1, 20, 1,
                                  str(identified_servo_file(tmp_path)))
    m = parse_machine(draft.text, "xyzac.yaml")
    assert m.kinematics.kind == "chain" and m.kinematics.axis_names == ("X", "Y", "Z", "A", "C")
    P = np.array([[10.0, -5.0, 3.0], [0.0, 25.0, -8.0]])
    O = np.array([[0.0, 0.0, 1.0], [0.3, -0.2, 0.9]])
    O = O / np.linalg.norm(O, axis=1, keepdims=True)
    q = m.kinematics.inverse(P, O).q
    P2, O2 = m.kinematics.forward(q)
    assert np.abs(P2 - P).max() < 1e-9 and np.abs(O2 - O).max() < 1e-12


# -- xyzab-tdr (inch) ------------------------------------------------------------------------

def test_xyzab_tdr_in_inches_converts_units(tmp_path):
    # the ab-table preset arrives with issue 15 item 1: the content is checked, not loaded
    draft = machine_from_linuxcnc(ini_file(tmp_path, XYZAB_TDR), jerk_from_accel_s=0.05)
    doc = yaml.safe_load(draft.text)
    assert doc["kinematics"]["type"] == "ab-table"
    assert doc["kinematics"]["axis_offset_mm"] == pytest.approx([-0.8 * 25.4, 0, -0.4 * 25.4], rel=1e-15)
    assert doc["kinematics"]["rot_point_mm"] == pytest.approx([0, 1.5 * 25.4, 0], rel=1e-15)
    assert "# tool_length_mm: 0" in draft.text
    assert doc["servo_period_s"] == pytest.approx(5e-4, rel=1e-15)
    x = doc["axes"]["X"]
    assert x["limits"]["vmax"] == pytest.approx(0.8 * 25.4, rel=1e-15)
    assert x["limits"]["amax"] == pytest.approx(12 * 25.4, rel=1e-15)
    assert x["limits"]["jmax"] == pytest.approx(400 * 25.4, rel=1e-15)     # MAX_JERK beats the option
    assert x["travel_mm"] == pytest.approx([-8 * 25.4, 8 * 25.4], rel=1e-15)
    assert doc["axes"]["Y"]["limits"]["jmax"] == pytest.approx(12 * 25.4 / 0.05, rel=1e-15)
    for name, travel in (("A", [-3600, 3600]), ("B", [-180, 180])):
        node = doc["axes"][name]
        assert node["limits"]["vmax"] == pytest.approx(math.radians(30), rel=1e-15)
        assert node["limits"]["amax"] == pytest.approx(math.radians(300), rel=1e-15)
        assert node["travel_deg"] == travel
    assert doc["tangential"]["vmax"] == pytest.approx(1.2 * 25.4, rel=1e-15)
    assert doc["tangential"]["amax"] == pytest.approx(16 * 25.4, rel=1e-15)
    assert "C" not in doc["axes"]


def test_radian_and_numeric_units(tmp_path):
    text = XYZAB_TDR.replace("ANGULAR_UNITS = degree", "ANGULAR_UNITS = rad").replace(
        "LINEAR_UNITS = inch", "LINEAR_UNITS = 1.0")
    doc = yaml.safe_load(machine_from_linuxcnc(ini_file(tmp_path, text)).text)
    assert doc["axes"]["A"]["limits"]["vmax"] == pytest.approx(30.0, rel=1e-15)        # rad/s as given
    assert doc["axes"]["B"]["travel_deg"] == pytest.approx([-math.degrees(180), math.degrees(180)])
    assert doc["axes"]["X"]["limits"]["vmax"] == pytest.approx(0.8, rel=1e-15)         # 1 unit per mm


# -- refusals --------------------------------------------------------------------------------

@pytest.mark.parametrize("change,message", [
    (("xyzac-trt-kins sparm=identityfirst", "genserkins"),
     "KINEMATICS = genserkins: feedopt cannot determine the machine's geometry from the module genserkins"),
    (("xyzac-trt-kins sparm=identityfirst", "trivkins coordinates=XYZAC"),
     "trivkins maps joints to axes one to one"),
    (("LINEAR_UNITS = mm", "LINEAR_UNITS = furlong"), "[TRAJ] LINEAR_UNITS = 'furlong': expected one of"),
    (("               LINEAR_UNITS = mm\n", ""), "[TRAJ] LINEAR_UNITS is missing"),
    (("MAX_VELOCITY =   30\nMAX_ACCELERATION =   300", "MAX_VELOCITY = O3"),
     "[AXIS_A] MAX_VELOCITY = 'O3' is not a number"),
])
def test_refusals_name_the_line_and_write_nothing(tmp_path, change, message):
    text = XYZAC_TRT.format(dy=0, dz=0)
    assert change[0] in text
    out = tmp_path / "m.yaml"
    r = invoke("machine", "from-linuxcnc", ini_file(tmp_path, text.replace(change[0], change[1], 1)), "-o", out)
    assert r.exit_code == 1 and "Traceback" not in r.output
    assert message in r.stderr and r.stderr.count("\n") == 1 and "config.ini" in r.stderr
    assert not out.exists() and not list(tmp_path.glob(".m.yaml*"))


def test_axis_sections_missing(tmp_path):
    text = XYZAC_TRT.format(dy=0, dz=0)
    a = text.index("[AXIS_C]")
    text = text[:a] + text[text.index("[JOINT_0]"):text.index("[JOINT_4]")]
    with pytest.raises(InputError, match=r"axis C of xyzac-trt-kins: neither \[AXIS_C\] nor \[JOINT_4\]"):
        machine_from_linuxcnc(ini_file(tmp_path, text))


@pytest.mark.parametrize("option", ["--contour-um", "--contour-mrad", "--jerk-from-accel"])
@pytest.mark.parametrize("value", ["-1", "0", "inf", "nan"])
def test_bad_option_values(tmp_path, option, value):
    r = invoke("machine", "from-linuxcnc", ini_file(tmp_path, XYZAC_TRT.format(dy=0, dz=0)), option, value)
    assert r.exit_code == 1 and f"{option}: must be a positive finite number" in r.stderr


def test_servo_from_must_be_a_valid_machine_file(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("axes: {X: {pid: {Kp: 1}}}\n", encoding="utf-8")
    r = invoke("machine", "from-linuxcnc", ini_file(tmp_path, XYZAC_TRT.format(dy=0, dz=0)), "--servo-from", bad)
    assert r.exit_code == 1 and str(bad) in r.stderr and "Traceback" not in r.output


def test_stdout_without_output_option(tmp_path):
    r = invoke("machine", "from-linuxcnc", ini_file(tmp_path, XYZAC_TRT.format(dy=0, dz=0)), "-q")
    assert r.exit_code == 0 and r.stderr == ""
    assert yaml.safe_load(r.stdout)["kinematics"]["type"] == "chain"


# -- the loader's placeholder refusal ----------------------------------------------------------

def test_placeholder_constant_is_shared():
    assert linuxcnc.PLACEHOLDER == machine_mod.PLACEHOLDER == "FILL_ME"


@pytest.mark.parametrize("old,new,where,line", [
    ("jmax: 50000}\n  Z:", "jmax: FILL_ME}\n  Z:", "axes.Y.limits.jmax: placeholder, fill in the jerk limit", 25),
    ("position_mm: 0.020", "position_mm: null", "contour.position_mm: placeholder, fill in the contour-error", 43),
    ("    pid: {Kp: 245.55, Ki: 1227.7, Kd: 7.0147}", "    pid: FILL_ME",
     "axes.A.pid: placeholder, fill in the PID gains", 32),
    ("servo_period_s: 1.0e-4", "servo_period_s: ~", "servo_period_s: placeholder, fill in the servo period", 16),
])
def test_loader_refuses_placeholders_by_key(old, new, where, line):
    text = (ROOT / "configs" / "thesis-5axis-ac.yaml").read_text(encoding="utf-8")
    assert old in text
    with pytest.raises(InputError) as exc:
        parse_machine(text.replace(old, new, 1), "m.yaml")
    assert exc.value.line == line and exc.value.message.startswith(where)


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def test_option_checks_in_the_library():
    with pytest.raises(FeedoptError, match="--contour-um: must be a positive finite number"):
        machine_from_linuxcnc("unused.ini", contour_um=-3)


# Shaped like .../5axis/bridgemill/5axis.ini: 5axiskins with Y on two joints (1 and 6); the
# pivot length is set in a HAL file, which feedopt does not read.
BRIDGEMILL = """\
[KINS]
     JOINTS = 7
 KINEMATICS = 5axiskins coordinates=xyzbcwy
[HAL]
HALFILE = LIB:basic_sim.tcl
HALFILE = 5axisgui.hal
[TRAJ]
         COORDINATES = XYZBCWY
        LINEAR_UNITS = mm
       ANGULAR_UNITS = degree
MAX_LINEAR_VELOCITY = 346.0
MAX_LINEAR_ACCELERATION = 800.0
[EMCMOT]
SERVO_PERIOD = 1000000
[AXIS_X]
MIN_LIMIT = -500
MAX_LIMIT = 500
MAX_VELOCITY = 200
MAX_ACCELERATION = 800
[AXIS_Y]
MIN_LIMIT = -500
MAX_LIMIT = 500
MAX_VELOCITY = 200
MAX_ACCELERATION = 800
[AXIS_Z]
MIN_LIMIT = -500
MAX_LIMIT = 100
MAX_VELOCITY = 200
MAX_ACCELERATION = 800
[AXIS_B]
MIN_LIMIT = -120
MAX_LIMIT = 120
MAX_VELOCITY = 60
MAX_ACCELERATION = 200
[AXIS_C]
MIN_LIMIT = -36000
MAX_LIMIT = 36000
MAX_VELOCITY = 60
MAX_ACCELERATION = 200
[JOINT_1]
MAX_VELOCITY = 200
MAX_ACCELERATION = 800
MIN_LIMIT = -500
MAX_LIMIT = 500
[JOINT_6]
MAX_VELOCITY = 180
MAX_ACCELERATION = 800
MIN_LIMIT = -490
MAX_LIMIT = 500
"""


def test_bridgemill_5axiskins_head_head(tmp_path):
    draft = machine_from_linuxcnc(ini_file(tmp_path, BRIDGEMILL))
    doc = yaml.safe_load(draft.text)
    assert draft.kind == "chain" and list(doc["axes"]) == ["X", "Y", "Z", "B", "C"]
    # 5axiskins turns the tool by 180 deg - B: bc-head's chain with B reversed
    assert [r["name"] for r in doc["kinematics"]["rotaries"]] == ["C", "B"]
    assert doc["kinematics"]["rotaries"][1]["sign"] == -1
    # LinuxCNC's 5axiskins pivot length when nothing in the INI sets it
    assert doc["kinematics"]["tool_length_mm"] == 250
    assert "pivot-length not set in the INI: LinuxCNC's default 250" in draft.text
    assert any("5axisgui.hal" in w for w in draft.warnings)
    # Y runs on joints 1 and 6: the tightest of [AXIS_Y], [JOINT_1], [JOINT_6]
    y = doc["axes"]["Y"]
    assert y["limits"]["vmax"] == 180 and y["travel_mm"] == [-490, 500]
    assert doc["axes"]["B"]["travel_deg"] == [-120, 120]
    assert doc["axes"]["C"]["limits"]["amax"] == pytest.approx(math.radians(200), rel=1e-15)


def test_pivot_length_from_halcmd(tmp_path):
    text = BRIDGEMILL.replace("HALFILE = 5axisgui.hal\n", "HALCMD = setp 5axiskins.pivot-length 10\n")
    text = text.replace("LINEAR_UNITS = mm", "LINEAR_UNITS = in")
    doc = yaml.safe_load(machine_from_linuxcnc(ini_file(tmp_path, text)).text)
    assert doc["kinematics"]["tool_length_mm"] == pytest.approx(254.0, rel=1e-15)


@pytest.mark.parametrize("cmd", [["machine"], ["machine", "from-linuxcnc"]])
def test_help_has_example(cmd):
    r = invoke(*cmd, "--help")
    assert r.exit_code == 0 and "Example" in r.output and "from-linuxcnc" in r.output


def test_xyzbc_trt_with_all_options_validates(tmp_path):
    text = (XYZAC_TRT.format(dy=0, dz=0).replace("xyzac-trt", "xyzbc-trt").replace("XYZAC", "XYZBC")
            .replace("[AXIS_A]", "[AXIS_B]"))
    out = tmp_path / "bc.yaml"
    r = invoke("machine", "from-linuxcnc", ini_file(tmp_path, text), "-o", out, "--jerk-from-accel", "0.1",
               "--contour-um", "20", "--contour-mrad", "1", "--servo-from", ROOT / "configs" / "linuxcnc-xyzbc-trt.yaml")
    assert r.exit_code == 0, r.output
    m = load_machine(out)
    assert m.kinematics.kind == "bc-table" and m.axis_names == ("X", "Y", "Z", "B", "C")
    assert m.axis("B").limits.vmax == pytest.approx(math.radians(30), rel=1e-15)
    assert m.axis("B").travel == pytest.approx((math.radians(-100), math.radians(50)), rel=1e-15)
    ref = load_machine(ROOT / "configs" / "linuxcnc-xyzbc-trt.yaml")
    assert m.axis("C").num == ref.axis("C").num and m.axis("C").den == ref.axis("C").den


def test_trivkins_xyz_and_latin1_comments(tmp_path):
    text = ("# Fr\xe4se mit drei Achsen\n[KINS]\nKINEMATICS = trivkins\n[TRAJ]\nCOORDINATES = X Y Z\n"
            "LINEAR_UNITS = mm\nMAX_LINEAR_VELOCITY = 50\nMAX_LINEAR_ACCELERATION = 500\n"
            "[EMCMOT]\nSERVO_PERIOD = 1000000\n"
            + "".join(f"[AXIS_{a}]\nMAX_VELOCITY = 40\nMAX_ACCELERATION = 400\n" for a in "XYZ"))
    p = tmp_path / "mill.ini"
    p.write_bytes(text.encode("latin-1"))
    draft = machine_from_linuxcnc(p, 0.05, 10, None, str(ROOT / "configs" / "thesis-5axis-ac.yaml"))
    assert draft.kind == "xyz" and "not UTF-8 text; read as Latin-1" in draft.warnings[0]
    m = parse_machine(draft.text, "mill.yaml")
    assert m.axis_names == ("X", "Y", "Z") and m.axis("Z").limits.jmax == pytest.approx(8000.0)
    assert m.contour_position_mm == pytest.approx(0.01) and m.tangential.vmax == 50
    with pytest.raises(InputError, match="NUL byte"):
        p.write_bytes(b"[KINS]\0")
        linuxcnc.read_ini(p)
