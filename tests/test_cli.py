"""The command line: help with examples, outputs, JSON on stdout, exit codes, no partial output."""
import json
import re
from pathlib import Path

import pytest
from click.testing import CliRunner

from feedopt.cli import main

ROOT = Path(__file__).resolve().parents[1]
AC = str(ROOT / "configs" / "thesis-5axis-ac.yaml")
XY = str(ROOT / "configs" / "thesis-2axis.yaml")
SAMPLES = ROOT / "samples"


def invoke(*args):
    return CliRunner().invoke(main, [str(a) for a in args], catch_exceptions=False)


@pytest.mark.parametrize("cmd", [[], ["run"], ["inspect"], ["verify"], ["compare"], ["batch"], ["validate"]])
def test_help_has_example(cmd):
    r = invoke(*cmd, "--help")
    assert r.exit_code == 0
    assert "Example" in r.output and "feedopt" in r.output


def test_version():
    r = invoke("--version")
    assert r.exit_code == 0 and "feedopt" in r.output


@pytest.mark.parametrize("sample,machine", [
    ("ac5_blade.csv", AC), ("ac5_blade.ngc", AC), ("ac5_blade.apt", AC),
    ("planar_corners.csv", XY), ("planar_corners.ngc", XY)])
def test_run_writes_outputs(tmp_path, sample, machine):
    r = invoke("run", SAMPLES / sample, "-m", machine, "-o", tmp_path, "--json", "-q")
    assert r.exit_code == 0, r.output
    summary = json.loads(r.stdout)
    stem = Path(sample).stem
    for suffix in (".nc", ".blocks.csv", ".summary.json"):
        assert (tmp_path / f"{stem}{suffix}").is_file()
    assert json.loads((tmp_path / f"{stem}.summary.json").read_text())["cycle_time_s"] == summary["cycle_time_s"]
    nc = (tmp_path / f"{stem}.nc").read_text()
    assert ("G93" in nc) == (machine == AC)
    assert summary["blocks"] == len((tmp_path / f"{stem}.blocks.csv").read_text().splitlines()) - 1
    assert not list(tmp_path.glob(".*.tmp"))


def test_inspect_json(tmp_path):
    r = invoke("inspect", SAMPLES / "planar_corners.ngc", "-m", XY, "--json")
    assert r.exit_code == 0
    rep = json.loads(r.stdout)
    # the sample's tightest corner has radius 2 mm; where the spline blends line into arc
    # the curvature overshoots a little
    assert 1.6 < rep["min_radius_of_curvature_mm"] < 2.0 + 1e-6
    assert rep["axes"]["X"]["bandwidth_rad_s"] == pytest.approx(288.495, rel=0.01)
    r = invoke("inspect", SAMPLES / "ac5_blade.csv", "-m", AC)
    assert r.exit_code == 0 and "bandwidth" in r.output


def test_bad_input_exit_1_no_output(tmp_path):
    bad = tmp_path / "bad.csv"
    bad.write_text("x,y,z\n0,0,0\n1,nan,0\n2,0,0\n")
    out = tmp_path / "out"
    r = invoke("run", bad, "-m", AC, "-o", out)
    assert r.exit_code == 1
    assert f"{bad}:3:" in r.output and "Traceback" not in r.output
    assert len(r.output.strip().splitlines()) == 1
    assert not out.exists()


def test_bad_machine_exit_1(tmp_path):
    m = tmp_path / "m.yaml"
    m.write_text("kinematics: xyz\naxes: {X: }\n")
    r = invoke("run", SAMPLES / "ac5_blade.csv", "-m", m, "-o", tmp_path / "o")
    assert r.exit_code == 1 and str(m) in r.output


def test_planar_machine_refuses_3d_path(tmp_path):
    r = invoke("run", SAMPLES / "ac5_blade.csv", "-m", XY, "-o", tmp_path / "o")
    assert r.exit_code == 1 and "planar" in r.output


def test_usage_error_exit_2():
    r = invoke("run", SAMPLES / "ac5_blade.csv")
    assert r.exit_code == 2


def test_missing_input_exit_1(tmp_path):
    r = invoke("run", tmp_path / "none.csv", "-m", AC, "-o", tmp_path)
    assert r.exit_code == 1 and "no such file" in r.output


def test_readme_commands_match_ci():
    readme = (ROOT / "README.md").read_text()
    ci = (ROOT / ".ci" / "run").read_text()
    blocks = [b.split("```")[0].strip() for b in readme.split("```sh\n")[1:]]
    assert len(blocks) >= 2
    assert blocks[1] in ci  # CI runs exactly the README's test command
    assert blocks[0].startswith("pip install . && feedopt run samples/")


def test_writer_restates_modes_after_passed_through_moves():
    from feedopt.io.nc import Event, NcOptions, format_program

    ev = [Event("rapid", values={"X": 0.0, "Y": 0.0, "Z": 5.0}),
          Event("statement", "G91 G28 Z0"),
          Event("rapid", values={"X": 0.0, "Y": 0.0, "Z": 5.0}),
          Event("feed", values={"X": 1.0, "Y": 0.0, "Z": 5.0}, feed=100.0),
          Event("statement", "M5"),
          Event("feed", values={"X": 2.0, "Y": 0.0, "Z": 5.0}, feed=100.0)]
    lines = format_program(ev, [], NcOptions(header=False), (), False).splitlines()
    # after G91 G28 every word is restated in absolute mm; after M5 nothing needs to be
    assert lines == ["G21 G90 G94", "G0 X0.000 Y0.000 Z5.000", "G91 G28 Z0", "G21 G90",
                     "G0 X0.000 Y0.000 Z5.000", "G1 X1.000 F100.000", "M5", "X2.000 F100.000"]


def test_compare_json():
    r = invoke("compare", SAMPLES / "planar_corners.ngc", "-m", XY, "--json", "-q")
    assert r.exit_code == 0, r.output
    cases = {c["case"]: c for c in json.loads(r.stdout)["cases"]}
    fast, slow, opt = cases["uniform fast"], cases["uniform slow"], cases["optimized"]
    assert slow["ok"] and opt["ok"] and not fast["ok"]
    assert slow["feed_mm_s"] < fast["feed_mm_s"]
    assert opt["cycle_time_s"] < slow["cycle_time_s"]
    assert opt["max_contour_position_mm"] <= 0.020
    # the thesis 2-axis file runs Dong's two-axis model: the optimised case closes most of the
    # gap to the fast one; so does the series model with K1..K3 fitted over the band
    assert opt["cycle_time_s"] < 1.2 * fast["cycle_time_s"]

    def optimized(*extra):
        r = invoke("compare", SAMPLES / "planar_corners.ngc", "-m", XY, "--json", "-q", *extra)
        assert r.exit_code == 0, r.output
        return {c["case"]: c for c in json.loads(r.stdout)["cases"]}["optimized"]

    series = optimized("--contour-model", "series")
    fitted = optimized("--contour-model", "series", "--tracking-model", "fitted")
    assert series["ok"] and fitted["ok"] and fitted["cycle_time_s"] < series["cycle_time_s"]
    assert opt["cycle_time_s"] < series["cycle_time_s"]
    assert fitted["cycle_time_s"] < 1.2 * fast["cycle_time_s"]


def test_feed_mode_and_coordinates(tmp_path):
    r = invoke("run", SAMPLES / "ac5_blade.csv", "-m", AC, "-o", tmp_path, "-q", "--no-verify",
               "--feed-mode", "tcp", "--coordinates", "tcp", "--feed-tolerance", "0.3")
    assert r.exit_code == 0, r.output
    nc = (tmp_path / "ac5_blade.nc").read_text()
    assert "G93" not in nc and "coordinates: tooltip" in nc
    # tooltip words: the program starts at the first CL pose (-25, 0, 0) and ends at the last
    # (25, 0, 0), where machine axes would read Y-20.345 and X12.5 Y-20.345
    lines = [ln for ln in nc.splitlines() if not ln.startswith("(")]
    start = next(ln for ln in lines if ln.startswith("G0"))
    assert "X-25.000" in start and "A20.000" in start
    feed_lines = [ln for ln in lines if " F" in ln]
    assert "X25.000" in feed_lines[-1] and "G94" in "\n".join(lines)


def test_inch_program_stays_inch(tmp_path):
    src = tmp_path / "part.ngc"
    src.write_text("G20 G90 G94\nG0 X0 Y0 Z0\nG1 X1.0 F20\nX1.0 Y1.0\nX0 Y1.0\nM30\n")
    r = invoke("run", src, "-m", ROOT / "configs" / "thesis-2axis.yaml", "-o", tmp_path / "o", "-q",
               "--no-verify", "--corner-angle", "100")
    assert r.exit_code == 0, r.output
    nc = (tmp_path / "o" / "part.nc").read_text()
    assert "G20 G90 G94" in nc and "X1.0000" in nc and "M30" in nc
    feeds = [float(w[1:]) for ln in nc.splitlines() if not ln.startswith("(") for w in ln.split() if w.startswith("F")]
    assert max(feeds) <= 20.0 * 1.001  # in/min, capped by the programmed F20


def test_same_inputs_give_byte_identical_files(tmp_path):
    args = (SAMPLES / "planar_corners.ngc", "-m", XY, "--no-verify", "--trajectory", "-q")
    a = tmp_path / "a"
    assert invoke("run", *args, "-o", a).exit_code == 0
    first = {p.name: p.read_bytes() for p in a.iterdir()}
    assert invoke("run", *args, "-o", a).exit_code == 0
    assert len(first) == 4
    for name, data in first.items():
        assert (a / name).read_bytes() == data, name
    summary = json.loads((a / "planar_corners.summary.json").read_text())
    assert "runtime_s" not in summary and "stamp_utc" not in summary
    assert summary["content_hash"].startswith("sha256:")
    # --stamp adds the timings, and leaves the program alone
    c = tmp_path / "c"
    r = invoke("run", *args, "-o", c, "--stamp")
    assert r.exit_code == 0
    stamped = json.loads((c / "planar_corners.summary.json").read_text())
    assert stamped["runtime_s"] > 0 and "stamp_utc" in stamped
    assert (c / "planar_corners.nc").read_bytes() == (a / "planar_corners.nc").read_bytes()


def test_python_dash_m_feedopt():
    import subprocess
    import sys

    p = subprocess.run([sys.executable, "-m", "feedopt", "--version"], capture_output=True, text=True)
    assert p.returncode == 0 and "feedopt" in p.stdout


# ---------------------------------------------------------------- reader options

XY_ONLY = ("G21 G90\nG0 X0 Y0\nM3\nG1 X20 Y0 F3000\nG3 X30 Y10 I0 J10\nG1 X30 Y30\n"
           "G1 X0 Y30 Q2.5\nG1 X0 Y0\nM5\nM30\n")


def test_reader_options_on_every_command_that_reads_a_toolpath(tmp_path):
    prog = tmp_path / "plasma.ngc"
    prog.write_text(XY_ONLY)
    # the unused Q word is refused: one line, file:line:word, exit 1, nothing written
    r = invoke("run", prog, "-m", XY, "-o", tmp_path / "o1", "-q")
    assert r.exit_code == 1 and not (tmp_path / "o1").exists()
    assert r.output.strip().splitlines() == [r.output.strip()]
    assert f"{prog}:7: word Q2.5 is used by no code" in r.output and "Traceback" not in r.output
    # --ignore-word Q drops it; the XY-only program runs at --start Z (warned)
    r = invoke("run", prog, "-m", XY, "-o", tmp_path / "o2", "--no-verify",
               "--ignore-word", "q", "--start", "Z=-1.5")
    assert r.exit_code == 0, r.output
    assert "dropped 1 Q word" in r.output and "Z is taken as -1.5 mm (from --start)" in r.output
    nc = (tmp_path / "o2" / "plasma.nc").read_text()
    assert not [ln for ln in nc.splitlines() if "Q" in re.sub(r"\([^)]*\)", "", ln)]
    summary = json.loads((tmp_path / "o2" / "plasma.summary.json").read_text())
    assert summary["options"]["ignore_words"] == ["Q"] and summary["options"]["start_z_mm"] == -1.5
    r = invoke("inspect", prog, "-m", XY, "--ignore-word", "Q", "--json")
    assert r.exit_code == 0, r.output
    assert "Z is taken as 0 mm" in r.output
    r = invoke("compare", prog, "-m", XY, "--ignore-word", "Q", "--json", "-q")
    assert r.exit_code == 0, r.output
    tree = tmp_path / "tree"
    tree.mkdir()
    (tree / "plasma.ngc").write_text(XY_ONLY)
    r = invoke("batch", tree, "-m", XY, "-o", tmp_path / "ob", "--ignore-word", "Q",
               "--start", "Z=0", "--no-verify", "-q")
    assert r.exit_code == 0, r.output
    r = invoke("batch", tree, "-m", XY, "-o", tmp_path / "ob2", "--no-verify", "-q")
    assert r.exit_code == 1


@pytest.mark.parametrize("args", [["--start", "X=1"], ["--start", "Z=abc"], ["--start", "Z"],
                                  ["--start", "Z=inf"], ["--ignore-word", "X"],
                                  ["--ignore-word", "QQ"]])
def test_reader_option_usage_errors(tmp_path, args):
    r = invoke("inspect", SAMPLES / "planar_corners.ngc", "-m", XY, *args)
    assert r.exit_code == 2 and "Traceback" not in r.output
