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
                     "G0 X0.000 Y0.000 Z5.000", "G1 X1.000 F100.000", "M5", "X2.000 F100.000", "M30"]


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

    series = optimized("--contour-model", "series", "--tracking-model", "series")
    fitted = optimized("--contour-model", "series", "--tracking-model", "fitted")
    response = optimized("--contour-model", "series")
    assert series["ok"] and fitted["ok"] and fitted["cycle_time_s"] < series["cycle_time_s"]
    assert opt["cycle_time_s"] < series["cycle_time_s"]
    assert fitted["cycle_time_s"] < 1.2 * fast["cycle_time_s"]
    # the loops' own response (the default tracking model) plans at least as well as the
    # steady-circle model on this planar path, and within the simulated limits
    assert response["ok"] and response["cycle_time_s"] < 1.02 * opt["cycle_time_s"]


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


# -- program end (issue 12 A) ------------------------------------------------------------------

def _nc_lines(tmp_path, src, machine, *extra, stem=None):
    out = tmp_path / "o"
    r = invoke("run", src, "-m", machine, "-o", out, "-q", "--no-verify", *extra)
    assert r.exit_code == 0, r.output
    return (out / f"{stem or Path(src).stem}.nc").read_text().splitlines()


def test_csv_and_apt_programs_end_with_m30(tmp_path):
    # a CSV has no program end of its own: the output gets M30 as its last line, once
    lines = _nc_lines(tmp_path, SAMPLES / "planar_corners.csv", XY)
    assert lines[-1] == "M30" and lines.count("M30") == 1 and "%" not in lines
    # the APT sample ends "... END / FINI": FINI is the program end, M30, after every move
    apt = (SAMPLES / "ac5_blade.apt").read_text().split()
    assert apt[-1] == "FINI"
    lines = _nc_lines(tmp_path, SAMPLES / "ac5_blade.apt", AC, "--feed-tolerance", "0.5")
    assert lines[-2:] == ["(FINI)", "M30"] and lines.count("M30") == 1
    # inverse-time mode is cancelled (G94) before the program ends, and not entered again
    last_g94 = max(i for i, ln in enumerate(lines) if ln == "G94")
    assert not any("G93" in ln for ln in lines[last_g94:])


_FRAMED = "%\nO1000 (frame)\nG21 G90 G94\nG0 X0 Y0 Z0\nG1 X10 F600\nX10 Y10\nX0 Y10\nM5\nM2 (end)\n%\n"


def test_gcode_keeps_its_tape_marks_and_m2(tmp_path):
    src = tmp_path / "framed.ngc"
    src.write_text(_FRAMED)
    lines = _nc_lines(tmp_path, src, XY, "--corner-angle", "100")
    # "%" first and last, as in the input; M2 where it was (after M5, after the last move)
    assert lines[0] == "%" and lines[-1] == "%" and lines.count("%") == 2
    assert lines[-3:] == ["M5", "M2 (end)", "%"]
    assert not any("M30" in ln for ln in lines)
    # line numbers never go on the tape marks
    numbered = _nc_lines(tmp_path, src, XY, "--corner-angle", "100", "--line-numbers")
    assert numbered[0] == "%" and numbered[-1] == "%" and numbered[-2].endswith(" M2 (end)")
    # a program without an end gets M30, inside its tape marks
    src.write_text(_FRAMED.replace("M2 (end)\n", ""))
    lines = _nc_lines(tmp_path, src, XY, "--corner-angle", "100")
    assert lines[-3:] == ["M5", "M30", "%"] and lines[0] == "%"


def test_program_end_on_a_move_block_comes_after_the_move(tmp_path):
    # "G1 X0 Y10 M30": the control runs the move, then ends the program; so must the output
    src = tmp_path / "endmove.ngc"
    src.write_text("G21 G90 G94\nG0 X0 Y0 Z0\nG1 X10 F600\nX10 Y10\nG1 X0 Y10 M30\n")
    lines = _nc_lines(tmp_path, src, XY, "--corner-angle", "100")
    end = lines.index("M30")
    assert lines.count("M30") == 1 and end == len(lines) - 1
    moves = [i for i, ln in enumerate(lines) if re.search(r"\bX-?[\d.]", ln)]
    assert max(moves) < end
    # feedopt reads its own output back: the end stands after every point
    from feedopt.io.gcode import read_gcode

    back = read_gcode(tmp_path / "o" / "endmove.nc")
    ends = [st for st in back.statements if st.text == "M30"]
    assert len(ends) == 1 and ends[0].index == len(back)
    assert back.P_mm[-1].tolist() == pytest.approx([0.0, 10.0, 0.0], abs=1e-3)


@pytest.mark.parametrize("choice,tail", [("M30", ["M5", "M30 (end)", "%"]), ("m2", ["M5", "M2 (end)", "%"]),
                                         ("none", ["M5", "(end)", "%"])])
def test_program_end_option_changes_the_end(tmp_path, choice, tail):
    src = tmp_path / "framed.ngc"
    src.write_text(_FRAMED)
    lines = _nc_lines(tmp_path, src, XY, "--corner-angle", "100", "--program-end", choice)
    assert lines[-3:] == tail
    ends = [ln for ln in lines if re.search(r"\bM0*(2|30)\b", ln)]
    assert len(ends) == (0 if choice == "none" else 1)


def test_program_end_option_on_csv_and_batch(tmp_path):
    lines = _nc_lines(tmp_path, SAMPLES / "planar_corners.csv", XY, "--program-end", "M2")
    assert lines[-1] == "M2" and "M30" not in lines
    lines = _nc_lines(tmp_path, SAMPLES / "planar_corners.csv", XY, "--program-end", "none")
    assert not any(re.search(r"\bM0*(2|30)\b", ln) for ln in lines)
    d = tmp_path / "in"
    d.mkdir()
    (d / "part.csv").write_text((SAMPLES / "planar_corners.csv").read_text())
    r = invoke("batch", d, "-m", XY, "-o", tmp_path / "b", "-q", "--no-verify", "--jobs", "1",
               "--program-end", "M2")
    assert r.exit_code == 0, r.output
    assert (tmp_path / "b" / "part.nc").read_text().splitlines()[-1] == "M2"


def test_writer_program_end_word_forms():
    from feedopt.io.nc import Event, NcOptions, format_program

    def end(text, choice):
        ev = [Event("rapid", values={"X": 0.0}), Event("feed", values={"X": 1.0}, feed=10.0),
              Event("statement", text)]
        return format_program(ev, [], NcOptions(header=False, program_end=choice), (), False).splitlines()[3:]

    assert end("N100 M05 M30", "M2") == ["N100 M05 M2"]
    assert end("M02", "M30") == ["M30"]
    assert end("N7 M30", "none") == []              # nothing but its sequence number left
    # not program ends: M20, M300, an M30 inside a comment; the program then gets M30 appended
    assert end("M300 (M30)", "input") == ["M300 (M30)", "M30"]
    assert end("M20", "M2") == ["M20", "M2"]


# -- cycle-time wording (issue 12 B) -----------------------------------------------------------

def _cycle_line(r):
    return next(ln for ln in r.stdout.splitlines() if ln.startswith("cycle time"))


def test_cycle_time_wording_without_programmed_feed(tmp_path):
    import numpy as np

    from feedopt.machine import load_machine

    src = tmp_path / "nofeed.csv"
    src.write_text("x,y,z\n" + "".join(f"{x:.3f},{5 * np.sin(x / 5):.4f},0\n" for x in np.linspace(0, 30, 61)))
    r = invoke("run", src, "-m", XY, "-o", tmp_path / "o", "--no-verify")
    assert r.exit_code == 0, r.output
    s = json.loads((tmp_path / "o" / "nofeed.summary.json").read_text())
    line = _cycle_line(r)
    # nothing was programmed: no "programmed", no saving or loss against it; the reference
    # named is the tangential feed limit, and its time is the path length at that limit
    assert "programmed" not in line.replace("no feed programmed", "")
    assert "saving" not in line and "longer" not in line and "slower" not in line
    assert "tangential feed limit" in line
    vmax = load_machine(XY).tangential.vmax
    assert s["cycle_time_programmed_s"] == pytest.approx(s["length_mm"] / vmax, rel=1e-3)
    assert f"{s['length_mm'] / vmax:.3f} s" in line and f"{s['cycle_time_s']:.3f} s optimized" in line
    assert s["cycle_time_reference"] == "tangential_limit"
    header = (tmp_path / "o" / "nofeed.nc").read_text().splitlines()
    assert any("no feed programmed" in h for h in header if h.startswith("(predicted cycle time"))


def test_cycle_time_wording_with_programmed_feed(tmp_path):
    r = invoke("run", SAMPLES / "planar_corners.csv", "-m", XY, "-o", tmp_path, "--no-verify")
    assert r.exit_code == 0, r.output
    s = json.loads((tmp_path / "planar_corners.summary.json").read_text())
    assert s["cycle_time_reference"] == "programmed_feed"
    # every move of the sample is programmed at 3000 mm/min
    assert s["cycle_time_programmed_s"] == pytest.approx(s["length_mm"] / 50.0, rel=1e-3)
    change = (s["cycle_time_programmed_s"] - s["cycle_time_s"]) / s["cycle_time_programmed_s"] * 100
    word = f"saving {change:.1f}%" if change >= 0 else f"{-change:.1f}% longer than at the programmed feed"
    assert _cycle_line(r) == (f"cycle time {s['cycle_time_programmed_s']:.3f} s at the programmed feed -> "
                              f"{s['cycle_time_s']:.3f} s optimized ({word})")


def test_cycle_time_wording_partly_programmed(tmp_path):
    # APT feed moves before the first FEDRAT have no programmed feed
    src = tmp_path / "part.apt"
    src.write_text("GOTO/0,0,0\nGOTO/10,0,0\nGOTO/20,1,0\nFEDRAT/600,MMPM\nGOTO/30,3,0\nGOTO/40,6,0\nFINI\n")
    r = invoke("run", src, "-m", ROOT / "configs" / "thesis-2axis.yaml", "-o", tmp_path / "o", "--no-verify",
               "--corner-angle", "60")
    assert r.exit_code == 0, r.output
    s = json.loads((tmp_path / "o" / "part.summary.json").read_text())
    assert s["cycle_time_reference"] == "programmed_feed_else_tangential_limit"
    assert "at the programmed feed (the tangential feed limit where none is programmed)" in _cycle_line(r)


# -- exit code when the simulation exceeds a limit (issue 12 C) --------------------------------

def test_run_exits_1_when_the_simulation_exceeds_a_limit(tmp_path):
    # The guarantee loop tightens contour and drive limits only: an end overshoot bound of
    # 1 um, far below what the servo loops overshoot by at a stop, cannot be met.
    out = tmp_path / "o"
    r = invoke("run", SAMPLES / "planar_corners.csv", "-m", XY, "-o", out, "-q", "--end-overshoot-limit", "0.001")
    assert r.exit_code == 1
    # the files are still written, and the summary says the verification failed
    for suffix in (".nc", ".blocks.csv", ".summary.json"):
        assert (out / f"planar_corners{suffix}").is_file()
    ver = json.loads((out / "planar_corners.summary.json").read_text())["verified"]
    assert ver["ok"] is False and ver["end_overshoot_mm"] > 0.001
    assert ver["max_contour_position_mm"] <= ver["limits"]["contour_position_mm"] * (1 + 1e-9)
    # one line on stderr, naming the file, the limit and by how much it is exceeded
    err = r.stderr.strip().splitlines()
    assert len(err) == 1 and "Traceback" not in r.output
    line = err[0]
    assert line.startswith(f"feedopt: error: {SAMPLES / 'planar_corners.csv'}: ")
    excess = (ver["end_overshoot_mm"] / 0.001 - 1) * 100
    assert f"end overshoot {ver['end_overshoot_mm'] * 1000:.2f} um > 1 um (+{excess:.1f}%)" in line
    assert "contour error" not in line and str(out / "planar_corners.nc") in line
    # without -q the summary is printed too, and the error line is still the last line
    r = invoke("run", SAMPLES / "planar_corners.csv", "-m", XY, "-o", out, "--end-overshoot-limit", "0.001")
    assert r.exit_code == 1 and r.stderr.strip().splitlines()[-1] == line
    assert "LIMIT EXCEEDED" in r.stdout and "still exceeds" not in r.stderr + r.stdout
    # a limit the schedule meets: exit 0
    r = invoke("run", SAMPLES / "planar_corners.csv", "-m", XY, "-o", out, "-q", "--end-overshoot-limit", "1")
    assert r.exit_code == 0, r.output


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
