"""The bundled demonstration machines run and verify their samples (the full samples: slow tier;
a short head-head hemisphere sweep in the fast tier)."""
import json
import sys
from pathlib import Path

import numpy as np
import pytest

from feedopt.machine import load_machine
from feedopt.pipeline import run

ROOT = Path(__file__).resolve().parents[1]
SAMPLES = ROOT / "samples"
CONFIGS = ROOT / "configs"


def verified(summary: dict, machine) -> None:
    v = summary["verified"]
    assert v["ok"] is True
    assert v["max_contour_position_mm"] <= machine.contour_position_mm * (1 + 1e-9)
    assert v["max_contour_orientation_rad"] <= machine.contour_orientation_rad * (1 + 1e-9)
    assert v["max_drive_ratio"] <= 1.01


def test_demo_machines_are_marked_and_load():
    for name in ("demo-5axis-ac-head", "demo-5axis-bc-head-table", "demo-5axis-ab-table"):
        text = (CONFIGS / f"{name}.yaml").read_text()
        assert "DEMONSTRATION" in text and "thesis" in text
        m = load_machine(CONFIGS / f"{name}.yaml")
        ref = load_machine(CONFIGS / "thesis-5axis-ac.yaml")
        # the thesis's servo loops: the tilt gets A's, the spin C's
        assert m.axes[3].K == ref.axis("A").K and m.axes[4].K == ref.axis("C").K
        assert [a.K for a in m.axes[:3]] == [a.K for a in ref.axes[:3]]


def test_short_hemisphere_sweep_verifies_on_the_head_head_machine(tmp_path):
    # a quarter turn down a 10 mm hemisphere: tool axis from vertical (the pole) to horizontal
    sys.path.insert(0, str(SAMPLES))
    from make_samples import hemisphere_poses

    P, O = hemisphere_poses(n=31, radius=10.0, turns=0.25)
    assert O[0] @ [0, 0, 1] == pytest.approx(1.0) and abs(O[-1, 2]) < 1e-12
    f = tmp_path / "hemi.csv"
    f.write_text("x,y,z,i,j,k\n" + "".join(f"{p[0]:.6f},{p[1]:.6f},{p[2]:.6f},{o[0]:.9f},{o[1]:.9f},{o[2]:.9f}\n"
                                           for p, o in zip(P, O)))
    machine = CONFIGS / "demo-5axis-ac-head.yaml"
    s = run(f, machine, tmp_path / "out")
    verified(s, load_machine(machine))
    nc = (tmp_path / "out" / "hemi.nc").read_text()
    assert " A" in nc and " C" in nc and "G93" in nc


@pytest.mark.slow
@pytest.mark.parametrize("sample, machine", [
    # (the .ngc of the hemisphere reads back to this CSV: test_chain_gcode)
    ("ac5_hemisphere_head.csv", "demo-5axis-ac-head"),
    ("bc5_cone_head_table.csv", "demo-5axis-bc-head-table"),
    ("ab5_blade.csv", "demo-5axis-ab-table"),
])
def test_bundled_samples_run_and_verify(tmp_path, sample, machine):
    m = CONFIGS / f"{machine}.yaml"
    s = run(SAMPLES / sample, m, tmp_path)
    verified(s, load_machine(m))
    written = json.loads((tmp_path / (Path(sample).stem + ".summary.json")).read_text())
    assert written["verified"]["ok"] is True
    if "ab5" in sample:
        # the A-B table tilts within its default branch, A in (-90, 90) deg
        A = np.array([float(w[1:]) for line in (tmp_path / "ab5_blade.nc").read_text().splitlines()
                      for w in line.split() if w.startswith("A")])
        assert A.size and np.abs(A).max() < 90
