"""Machine files: the bundled configs load, and every user mistake gets a precise message."""
from pathlib import Path

import numpy as np
import pytest
import yaml

from feedopt.errors import InputError
from feedopt.machine import load_machine, parse_machine

CONFIGS = Path(__file__).resolve().parents[1] / "configs"
BASE = (CONFIGS / "thesis-5axis-ac.yaml").read_text()


@pytest.mark.parametrize("name", sorted(p.name for p in CONFIGS.glob("*.yaml")))
def test_bundled_configs_load(name):
    m = load_machine(CONFIGS / name)
    assert len(m.axes) == len(m.kinematics.axis_names)
    assert all(a.bandwidth_rad_s > 100 for a in m.axes)


def test_thesis_values():
    m = load_machine(CONFIGS / "thesis-5axis-ac.yaml")
    assert m.servo_period_s == 1e-4
    assert m.contour_position_mm == 0.020 and m.contour_orientation_rad == 1e-3
    assert m.axis("A").limits.jmax == 450 and m.axis("A").rotary
    assert m.tangential.vmax == 50
    m2 = load_machine(CONFIGS / "thesis-2axis.yaml")
    assert m2.kinematics.kind == "xy" and m2.servo_period_s == 1e-3
    assert m2.axis("Y").bandwidth_rad_s == pytest.approx(285.8163, rel=0.01)


def edit(old, new, text=BASE):
    assert old in text
    return text.replace(old, new, 1)


def err(text):
    with pytest.raises(InputError) as e:
        parse_machine(text, "m.yaml")
    return str(e.value)


def line_of(text, needle):
    return next(i for i, ln in enumerate(text.splitlines(), 1) if needle in ln)


def test_yaml_syntax_error_has_line():
    bad = edit("  Y:\n", "  Y: [\n")
    msg = err(bad)
    assert msg.startswith("m.yaml:") and "YAML syntax error" in msg
    assert int(msg.split(":")[1]) >= line_of(bad, "Y: [")


def test_unknown_key_suggests_closest():
    bad = edit("pid: {Kp: 10,", "pdi: {Kp: 10,")
    msg = err(bad)
    assert f"m.yaml:{line_of(bad, 'pdi')}:" in msg and "did you mean 'pid'" in msg
    msg = err(edit("    limits: {vmax: 250, amax: 2500, jmax: 50000}", "    limits: {vmax: 250, amx: 2500, jmax: 50000}"))
    assert "amx" in msg and "did you mean 'amax'" in msg
    assert "did you mean 'tangential'" in err(edit("tangential:", "tangental:"))


def test_missing_axis():
    text = BASE
    start = text.index("  C:\n")
    end = text.index("tangential:")
    msg = err(text[:start] + text[end:])
    assert "axis C is missing" in msg


def test_non_numeric_and_non_positive():
    msg = err(edit("J: 7.00e-3", "J: heavy"))
    assert "axes.X.plant.J" in msg and "expected a number" in msg and "'heavy'" in msg
    msg = err(edit("J: 7.00e-3", "J: -7.00e-3"))
    assert "axes.X.plant.J" in msg and "positive" in msg
    msg = err(edit("{vmax: 3, amax: 35, jmax: 450}", "{vmax: 0, amax: 35, jmax: 450}"))
    assert "axes.A.limits.vmax" in msg and "positive" in msg
    msg = err(edit("Kp: 12.344", "Kp: 0"))
    assert "axes.Y.pid.Kp" in msg
    msg = err(edit("position_mm: 0.020", "position_mm: -1"))
    assert "contour.position_mm" in msg
    bad = edit("Kp: 12.344", "Kp: .nan")
    assert "finite" in err(bad) and f"m.yaml:{line_of(bad, 'Kp: .nan')}:" in err(bad)


def test_unstable_loop_names_axis_and_poles():
    # A Routh-Hurwitz violation: (B + K Kd) K Kp < J K Ki
    msg = err(edit("pid: {Kp: 13.880, Ki: 69.4, Kd: 0.4147}", "pid: {Kp: 0.01, Ki: 5000, Kd: 0.001}"))
    assert "axes.Z" in msg and "unstable" in msg and "poles" in msg and "j" in msg


def test_tracking_coefficients_directly():
    text = edit("    plant: {Ka: 6.57, Kt: 0.48, rg: 1.59, J: 7.00e-3, B: 2.36e-2}   # A/V, Nm/A, mm/rad, kg m^2, kg m^2/s\n"
                "    pid: {Kp: 10, Ki: 50, Kd: 0.3}\n",
                "    tracking: {K1: 0.0, K2: 1.0e-4, K3: 1.0e-5}\n")
    m = parse_machine(text)
    assert m.axis("X").K == (0.0, 1.0e-4, 1.0e-5)
    assert m.axis("X").bandwidth_rad_s is None
    # identified K1..K3 given with plant + pid override the plant's, which still gives G(s)
    both = edit("    pid: {Kp: 10, Ki: 50, Kd: 0.3}\n", "    pid: {Kp: 10, Ki: 50, Kd: 0.3}\n    tracking: {K1: 0, K2: 0, K3: 0}\n")
    X = parse_machine(both).axis("X")
    assert X.K == (0.0, 0.0, 0.0) and X.bandwidth_rad_s == pytest.approx(244.24, rel=1e-3)


def test_kinematics_type_and_offsets():
    assert "did you mean 'ac-table'" in err(edit("type: ac-table", "type: ac_table"))
    assert "does not apply" in err(edit("L_ac_z: 0.0", "L_bc_z: 0.0"))
    m = parse_machine(edit("L_ac_z: 0.0", "L_ac_z: 55.5"))
    assert m.kinematics.offsets_mm == (55.5, 0.0)


def test_travel_and_tilt_branch():
    text = edit("    limits: {vmax: 3, amax: 35, jmax: 450}                            # rad/s, rad/s^2, rad/s^3\n",
                "    limits: {vmax: 3, amax: 35, jmax: 450}\n    travel_deg: [-120, 0]\n")
    m = parse_machine(text)
    assert m.axis("A").travel == pytest.approx((np.radians(-120), 0.0))
    assert m.kinematics.tilt_sign == -1
    assert "travel_deg" in err(edit("    limits: {vmax: 3, amax: 35, jmax: 450}  ", "    travel_mm: [0, 1]\n    limits: {vmax: 3, amax: 35, jmax: 450}  "))
    assert "min < max" in err(edit("travel_deg: [-120, 0]", "travel_deg: [0, -120]", text))


def test_servo_period_sanity_and_missing_file(tmp_path):
    assert "servo_period_s" in err(edit("servo_period_s: 1.0e-4", "servo_period_s: 10000"))
    with pytest.raises(InputError, match="not found"):
        load_machine(tmp_path / "nope.yaml")
    assert "mapping" in err("- just\n- a list\n")
    (tmp_path / "dup.yaml").write_text(BASE + "servo_period_s: 1.0e-3\n")
    with pytest.raises(InputError, match="duplicate key"):
        load_machine(tmp_path / "dup.yaml")


def test_configs_are_yaml_with_comments():
    for p in CONFIGS.glob("*.yaml"):
        text = p.read_text()
        assert text.lstrip().startswith("#")
        yaml.safe_load(text)
