"""Machine files with kinematic chains: presets with the shared geometry keys, type: chain, errors."""
from pathlib import Path

import numpy as np
import pytest

from feedopt.errors import InputError
from feedopt.kinematics import Kinematics, preset_chain
from feedopt.machine import parse_machine

CONFIGS = Path(__file__).resolve().parents[1] / "configs"
BASE = (CONFIGS / "thesis-5axis-ac.yaml").read_text()
KIN_BLOCK = BASE[BASE.index("kinematics:"):BASE.index("servo_period_s")]


def machine(kin_yaml: str, names=("A", "C")) -> str:
    text = BASE.replace(KIN_BLOCK, kin_yaml)
    for old, new in zip(("  A:\n", "  C:\n"), names):
        text = text.replace(old, f"  {new}:\n", 1)
    return text


def err(text):
    with pytest.raises(InputError) as e:
        parse_machine(text, "m.yaml")
    return str(e.value)


def test_preset_with_geometry_keys_equals_the_chain():
    m = parse_machine(machine("kinematics:\n  type: ac-head\n  rot_point_mm: [0, 0, 30]\n"
                              "  tool_length_mm: 150\n"), "m.yaml")
    ref = Kinematics("ac-head", chain=preset_chain("ac-head", rot_point_mm=(0, 0, 30), tool_length_mm=150))
    q = np.array([[10.0, -20.0, 5.0, 0.7, -1.2]])
    for a, b in zip(m.kinematics.forward(q), ref.forward(q)):
        assert np.array_equal(a, b)
    # the pivot lever: 180 mm above the tip, so A = 90 deg swings the tip 180 mm in Y and up
    P, O = m.kinematics.forward(np.array([[0.0, 0.0, 0.0, np.pi / 2, 0.0]]))
    assert np.allclose(P, [[0, 180, 180]]) and np.allclose(O, [[0, -1, 0]])


def test_legacy_keys_and_geometry_keys_add():
    m = parse_machine(machine("kinematics:\n  type: ac-table\n  L_ac_z: 70\n  L_tya_z: 120\n"), "m.yaml")
    q = np.random.default_rng(1).uniform(-1, 1, (20, 5)) * [200, 200, 200, 1.5, 3]
    assert np.array_equal(m.kinematics.forward(q)[0], Kinematics("ac-table", (70.0, 120.0)).forward(q)[0])
    m2 = parse_machine(machine("kinematics:\n  type: ac-table\n  axis_offset_mm: [0, 0, -70]\n"
                               "  rot_point_mm: [0, 0, 0]\n"), "m.yaml")
    # the tilt axis 70 mm below the spin table: the same machine as L_ac_z 70 less its constant shift
    d = m.kinematics.forward(q)[0] - m2.kinematics.forward(q)[0]
    P_shift = np.einsum("nji,j->ni", m.kinematics.rotation(q[:, 3:]), [0.0, 0.0, 190.0])
    assert np.allclose(d, -P_shift, atol=1e-9)


def test_type_chain_list():
    text = machine("kinematics:\n  type: chain\n  tool_length_mm: 100\n  rotaries:\n"
                   "    - {name: B, side: head, direction: [0, 1, 0], point_mm: [0, 0, 50]}\n"
                   "    - {name: C, side: table, direction: [0, 0, 2], sign: -1, zero_deg: 90}\n",
                   names=("B", "C"))
    m = parse_machine(text, "m.yaml")
    kin = m.kinematics
    assert kin.axis_names == ("X", "Y", "Z", "B", "C")
    assert [r.name for r in kin.chain.rotaries] == ["C", "B"]       # the table side first
    assert kin.chain.spin.name == "C" and kin.chain.rotaries[0].direction == (0.0, 0.0, 1.0)
    rng = np.random.default_rng(2)
    q = np.c_[rng.uniform(-100, 100, (50, 3)), rng.uniform(0.1, 1.4, 50), rng.uniform(-3, 3, 50)]
    P, O = kin.forward(q)
    q2 = kin.inverse(P, O).q
    P2, O2 = kin.forward(q2)
    assert np.abs(P2 - P).max() < 1e-9 and np.abs(O2 - O).max() < 1e-12


@pytest.mark.parametrize("kin_yaml, names, message", [
    ("kinematics:\n  type: ac-head\n  rot_point_mm: [0, 0]\n", ("A", "C"), "rot_point_mm: expected a list of three"),
    ("kinematics:\n  type: ac-head\n  L_ac_z: 3\n", ("A", "C"), "L_ac_z does not apply to ac-head"),
    ("kinematics:\n  type: xyz\n  tool_length_mm: 3\n", None, "tool_length_mm does not apply to xyz"),
    ("kinematics:\n  type: ac-head\n  rotaries: []\n", ("A", "C"), "rotaries applies to type: chain"),
    ("kinematics:\n  type: chain\n", ("A", "C"), "needs 'rotaries'"),
    ("kinematics:\n  type: chain\n  rot_point_mm: [0, 0, 1]\n  rotaries: []\n", ("A", "C"),
     "rot_point_mm does not apply to type: chain"),
    ("kinematics:\n  type: chain\n  rotaries:\n    - {name: A, side: head, direction: [1, 0, 0]}\n",
     ("A", "C"), "a list of two rotaries"),
    ("kinematics:\n  type: chain\n  rotaries:\n    - {name: A, side: head, direction: [1, 0, 0]}\n"
     "    - {name: C, side: bed, direction: [0, 0, 1]}\n", ("A", "C"), "side: expected table or head"),
    ("kinematics:\n  type: chain\n  rotaries:\n    - {name: A, side: head, direction: [0, 0, 0]}\n"
     "    - {name: C, side: head, direction: [0, 0, 1]}\n", ("A", "C"), "must not be zero"),
    ("kinematics:\n  type: chain\n  rotaries:\n    - {name: A, side: head, direction: [1, 0, 1]}\n"
     "    - {name: C, side: head, direction: [0, 0, 1]}\n", ("A", "C"), "perpendicular"),
    ("kinematics:\n  type: chain\n  rotaries:\n    - {name: A, side: head, direction: [1, 0, 0], sign: 2}\n"
     "    - {name: C, side: head, direction: [0, 0, 1]}\n", ("A", "C"), "sign: expected 1 or -1"),
    ("kinematics:\n  type: chain\n  rotaries:\n    - {name: A, side: head, direction: [1, 0, 0], axis: 2}\n"
     "    - {name: C, side: head, direction: [0, 0, 1]}\n", ("A", "C"), "unknown key"),
    ("kinematics:\n  type: ab-table\n", ("A", "C"), "unknown key axes.C; valid keys: X, Y, Z, A, B"),
])
def test_chain_errors_name_the_field(kin_yaml, names, message):
    if names is None:
        text = (CONFIGS / "thesis-2axis.yaml").read_text().replace("kinematics: xy\n", kin_yaml)
    else:
        text = machine(kin_yaml, names)
    msg = err(text)
    assert message in msg and msg.startswith("m.yaml:")


def test_ab_table_default_branch_is_negative():
    # the home position (A = 0, tool vertical) lies on the negative branch: A in [-90, 90] deg
    m = parse_machine(machine("kinematics:\n  type: ab-table\n", ("A", "B")), "m.yaml")
    assert m.kinematics.tilt_sign == -1 and m.kinematics.tilt_zero == pytest.approx(np.pi / 2)
    q = m.kinematics.inverse(np.zeros((1, 3)), np.array([[0.3, 0.2, 0.9]])).q
    assert -np.pi / 2 < q[0, 3] < np.pi / 2


def test_validate_shows_the_chain(tmp_path):
    import json

    from click.testing import CliRunner

    from feedopt.cli import main

    f = tmp_path / "head.yaml"
    f.write_text(machine("kinematics:\n  type: ac-head\n  rot_point_mm: [0, 0, 30]\n  tool_length_mm: 150\n"))
    res = CliRunner().invoke(main, ["validate", str(f), "--json"], catch_exceptions=False)
    assert res.exit_code == 0
    info = json.loads(res.stdout[:res.stdout.index("\n}") + 2])
    assert info["chain"][0] == "C: head spin, direction (0, 0, 1), through (0, 0, 180) mm, sign +1"
    assert info["chain"][1] == "A: head tilt, direction (1, 0, 0), through (0, 0, 180) mm, sign +1"
    assert info["chain"][2] == "tool length 150 mm"
