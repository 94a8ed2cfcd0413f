"""Issue 14: the command line's outputs as users and CI expect them (verify's own report,
kinematics check, absolute paths, file modes, stale batch outputs, streams, exit codes)."""
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from click.testing import CliRunner

from feedopt.cli import main

ROOT = Path(__file__).resolve().parents[1]
XY = ROOT / "configs" / "thesis-2axis.yaml"
AC = ROOT / "configs" / "thesis-5axis-ac.yaml"
BC = ROOT / "configs" / "linuxcnc-xyzbc-trt.yaml"
SAMPLES = ROOT / "samples"
FAST = ["--no-verify", "--knot-spacing", "2"]


def invoke(*args, env=None):
    # click >= 8.2: stdout and stderr are kept apart (r.stdout, r.stderr)
    return CliRunner().invoke(main, [str(a) for a in args], catch_exceptions=False, env=env)


@pytest.fixture(scope="module")
def planar_run(tmp_path_factory):
    """One planar run (no verification: fast) in a directory of its own; tests copy it."""
    d = tmp_path_factory.mktemp("planar")
    shutil.copy(SAMPLES / "planar_corners.csv", d / "p.csv")
    r = invoke("run", d / "p.csv", "-m", XY, "-o", d / "out", "-q", *FAST)
    assert r.exit_code == 0, r.output
    return d


def strict_machine(tmp_path):
    m = tmp_path / "strict.yaml"
    m.write_text(XY.read_text().replace("position_mm: 0.020", "position_mm: 0.002"))
    assert m.read_text() != XY.read_text()
    return m


# -- 1: a what-if verify leaves the run's summary alone ------------------------------------------

def test_what_if_verify_writes_its_own_report_and_leaves_the_summary(tmp_path):
    src = tmp_path / "in"
    src.mkdir()
    shutil.copy(SAMPLES / "planar_corners.csv", src / "p.csv")
    out = tmp_path / "out"
    r = invoke("batch", src, "-m", XY, "-o", out, "-j", "1", *FAST)
    assert r.exit_code == 0, r.output
    summ = out / "p.summary.json"
    before = summ.read_bytes()
    strict = strict_machine(tmp_path)
    r = invoke("verify", summ, "-m", strict, "-q")
    assert r.exit_code == 1  # 2 um is far below what the loops make on this program
    assert summ.read_bytes() == before
    rep = json.loads((out / "p.verify.json").read_text())
    assert rep["machine"] == str(strict) and rep["run_machine"] == str(XY)
    assert rep["ok"] is False and rep["verified"]["limits"]["contour_position_mm"] == 0.002
    assert rep["summary_abs"] == str(summ.resolve())
    # the next batch finds the file up to date and its stored figures its own: exit 0
    r = invoke("batch", src, "-m", XY, "-o", out, "-j", "1", "--json", *FAST)
    assert r.exit_code == 0, r.output
    assert [f["status"] for f in json.loads(r.stdout)["files"]] == ["skipped"]
    # --out puts the report elsewhere; --update-summary writes into the summary, on request only
    r = invoke("verify", summ, "-m", strict, "-q", "--out", tmp_path / "what-if.json")
    assert r.exit_code == 1 and json.loads((tmp_path / "what-if.json").read_text())["machine"] == str(strict)
    assert summ.read_bytes() == before
    r = invoke("verify", summ, "-q", "--update-summary", "--json")
    ver = json.loads(r.stdout)
    assert json.loads(summ.read_text())["verified"] == ver
    assert ver["machine"] == str(XY)
    # a what-if cannot be recorded as the run's own verification
    r = invoke("verify", summ, "-m", strict, "--update-summary")
    assert r.exit_code == 2 and "--update-summary" in r.stderr


# -- 2: verify refuses a machine with other kinematics -------------------------------------------

@pytest.fixture(scope="module")
def ac_run(tmp_path_factory):
    d = tmp_path_factory.mktemp("ac")
    r = invoke("run", SAMPLES / "ac5_blade.csv", "-m", AC, "-o", d, "-q", *FAST)
    assert r.exit_code == 0, r.output
    return d / "ac5_blade.summary.json"


def test_verify_refuses_other_kinematics(ac_run, planar_run, tmp_path):
    before = ac_run.read_bytes()
    r = invoke("verify", ac_run, "-m", BC)
    assert r.exit_code == 1
    err = r.stderr.strip().splitlines()
    assert len(err) == 1 and "Traceback" not in r.stderr and r.stdout == ""
    assert err[0].startswith(f"feedopt: error: {BC}: kinematics bc-table with axes X Y Z B C")
    assert "ac-table with axes X Y Z A C" in err[0]
    assert ac_run.read_bytes() == before and not (ac_run.parent / "ac5_blade.verify.json").exists()
    # a planar program on a five-axis machine is refused the same way
    r = invoke("verify", planar_run / "out" / "p.summary.json", "-m", AC)
    assert r.exit_code == 1 and "kinematics ac-table" in r.stderr and "made for xy with axes X Y" in r.stderr


# -- 4: summaries hold absolute paths; verify works from any directory ---------------------------

def test_verify_finds_relative_inputs_from_another_directory(tmp_path, monkeypatch):
    work = tmp_path / "work"
    work.mkdir()
    shutil.copy(SAMPLES / "planar_corners.csv", work / "p.csv")
    shutil.copy(XY, work / "m.yaml")
    monkeypatch.chdir(work)
    r = invoke("run", "p.csv", "-m", "m.yaml", "-o", "vchk", "-q", *FAST)
    assert r.exit_code == 0, r.output
    summ = json.loads((work / "vchk" / "p.summary.json").read_text())
    assert summ["input"] == "p.csv" and summ["machine"] == "m.yaml"  # as given
    assert summ["input_abs"] == str(work / "p.csv") and summ["machine_abs"] == str(work / "m.yaml")
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)
    r = invoke("verify", work / "vchk" / "p.summary.json", "-q", "--json")
    assert r.exit_code in (0, 1), r.output  # a verdict, not "no such input file"
    assert "no such" not in r.stderr and json.loads(r.stdout)["machine_abs"] == str(work / "m.yaml")
    assert (work / "vchk" / "p.verify.json").is_file()
    # files moved away from both paths: one line naming the summary and the missing file
    (work / "p.csv").rename(work / "q.csv")
    r = invoke("verify", work / "vchk" / "p.summary.json")
    assert r.exit_code == 1 and r.stderr.count("\n") == 1
    assert f"{work / 'vchk' / 'p.summary.json'}: its input file {work / 'p.csv'} is gone" in r.stderr


# -- 3: written files get 0666 & ~umask, as open() would give them --------------------------------

UMASK_SCRIPT = r"""
import os, sys
os.umask(int(sys.argv[1], 8))
from feedopt.cli import main
out, src, xy = sys.argv[2:5]
for args in (["run", src + "/p.csv", "-m", xy, "-o", out, "-q", "--no-verify", "--knot-spacing", "2"],
             ["batch", src, "-m", xy, "-o", out + "/b", "-q", "-j", "1", "--no-verify", "--knot-spacing", "2"],
             ["excite", "-m", xy, "-o", out + "/excite.nc", "--csv", out + "/excite.csv", "-q",
              "--duration-s", "0.2"]):
    try:
        main(args)
    except SystemExit as exc:
        assert not exc.code, (args, exc.code)
"""


@pytest.mark.parametrize("umask,mode", [("022", 0o644), ("077", 0o600), ("002", 0o664)])
def test_written_files_get_the_umask_mode(tmp_path, umask, mode):
    src = tmp_path / "in"
    src.mkdir()
    shutil.copy(SAMPLES / "planar_corners.csv", src / "p.csv")
    out = tmp_path / "out"
    r = subprocess.run([sys.executable, "-c", UMASK_SCRIPT, umask, str(out), str(src), str(XY)],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    names = ["p.nc", "p.blocks.csv", "p.summary.json", "b/p.nc", "b/p.summary.json", "b/batch-summary.json",
             "excite.nc", "excite.csv"]
    for name in names:
        assert (out / name).stat().st_mode & 0o777 == mode, name
    assert not list(out.rglob(".*.tmp"))


def test_the_umask_is_read_and_restored(monkeypatch):
    from feedopt.io import atomic

    monkeypatch.setattr(atomic, "_UMASK", None)
    old = os.umask(0o027)
    try:
        assert atomic.file_mode() == 0o640
        assert os.umask(0o027) == 0o027  # set straight back
    finally:
        os.umask(old)
        monkeypatch.setattr(atomic, "_UMASK", None)


def test_files_written_together_land_together_or_not_at_all(tmp_path):
    # a run's files are written as they are formatted (the block table piece by piece) and
    # renamed only when all are written: a failure in any leaves the old files and no temps
    from feedopt.io.atomic import atomic_write_files

    (tmp_path / "a.nc").write_text("old program\n")

    def parts():
        yield "row 1\n"
        raise RuntimeError("formatting failed")

    with pytest.raises(RuntimeError):
        atomic_write_files({tmp_path / "a.nc": "new program\n", tmp_path / "a.blocks.csv": parts()})
    assert (tmp_path / "a.nc").read_text() == "old program\n"
    assert not (tmp_path / "a.blocks.csv").exists() and not list(tmp_path.glob(".*.tmp"))
    atomic_write_files({tmp_path / "a.nc": "new program\n", tmp_path / "a.blocks.csv": iter(["x\n", "y\n"])})
    assert (tmp_path / "a.nc").read_text() == "new program\n"
    assert (tmp_path / "a.blocks.csv").read_text() == "x\ny\n"


# -- 5: a failed batch file loses its stale outputs --------------------------------------------

def test_a_failed_batch_file_removes_its_older_outputs(tmp_path):
    src = tmp_path / "in"
    src.mkdir()
    shutil.copy(SAMPLES / "planar_corners.csv", src / "p.csv")
    shutil.copy(SAMPLES / "planar_corners.csv", src / "q.csv")
    out = tmp_path / "out"
    assert invoke("batch", src, "-m", XY, "-o", out, "-j", "1", *FAST).exit_code == 0
    (out / "p.verify.json").write_text("{}\n")  # a report from an earlier verify
    good = {n: (out / n).read_bytes() for n in ("q.nc", "q.summary.json")}
    # p.csv is now broken: its old program must not stay beside the error
    (src / "p.csv").write_text("x,y,z\n0,0,0\n1,oops,0\n")
    r = invoke("batch", src, "-m", XY, "-o", out, "-j", "1", "--json", *FAST)
    assert r.exit_code == 1
    rows = {f["file"]: f for f in json.loads(r.stdout)["files"]}
    assert rows["p.csv"]["status"] == "error" and "p.csv:3" in rows["p.csv"]["message"]
    assert rows["p.csv"]["stale_outputs"] == {"action": "removed", "files": [
        "p.nc", "p.blocks.csv", "p.summary.json", "p.verify.json"]}
    assert "removed the outputs of an earlier run: p.nc" in rows["p.csv"]["message"]
    assert not list(out.glob("p.*"))
    assert rows["q.csv"]["status"] == "skipped" and rows["q.csv"]["stale_outputs"] is None
    assert {n: (out / n).read_bytes() for n in good} == good
    # --keep-stale keeps them and says so
    (src / "p.csv").write_text((SAMPLES / "planar_corners.csv").read_text())
    assert invoke("batch", src, "-m", XY, "-o", out, "-j", "1", *FAST).exit_code == 0
    (src / "p.csv").write_text("x,y,z\n0,0,0\n1,oops,0\n")
    r = invoke("batch", src, "-m", XY, "-o", out, "-j", "1", "--json", "--keep-stale", *FAST)
    assert r.exit_code == 1
    row = {f["file"]: f for f in json.loads(r.stdout)["files"]}["p.csv"]
    assert row["stale_outputs"]["action"] == "kept" and "--keep-stale" in row["message"]
    assert (out / "p.nc").is_file() and (out / "p.summary.json").is_file()


def test_a_crashed_batch_file_removes_its_older_outputs(tmp_path, monkeypatch):
    src = tmp_path / "in"
    src.mkdir()
    shutil.copy(SAMPLES / "planar_corners.csv", src / "crash.csv")
    out = tmp_path / "out"
    assert invoke("batch", src, "-m", XY, "-o", out, "-j", "1", *FAST).exit_code == 0
    monkeypatch.setenv("FEEDOPT_TEST_CRASH_FILE", "crash.csv")
    r = invoke("batch", src, "-m", XY, "-o", out, "-j", "1", "--json", "--force", *FAST)
    assert r.exit_code == 1
    row = json.loads(r.stdout)["files"][0]
    assert row["status"] == "crashed" and row["stale_outputs"]["action"] == "removed"
    assert not list(out.glob("crash.*"))


# -- 6: stdout carries the result, stderr progress, warnings and errors --------------------------

def only_diagnostics(stderr):
    """Every stderr line is a warning or an error line (no result, nothing progress-like)."""
    assert "\x1b[" not in stderr and "\r" not in stderr
    return all(ln.startswith(("feedopt: warning: ", "feedopt: error: ")) for ln in stderr.splitlines())


def test_each_command_prints_its_result_on_stdout(planar_run, tmp_path):
    r = invoke("validate", XY)
    assert r.exit_code == 0 and "valid" in r.stdout and r.stderr == ""
    assert json.loads(invoke("validate", XY, "--json").stdout)["valid"] is True
    r = invoke("inspect", SAMPLES / "planar_corners.ngc", "-m", XY)
    assert r.exit_code == 0 and "path length" in r.stdout and only_diagnostics(r.stderr)
    out = tmp_path / "o"
    r = invoke("run", planar_run / "p.csv", "-m", XY, "-o", out, *FAST)
    assert r.exit_code == 0 and only_diagnostics(r.stderr)
    assert "cycle time" in r.stdout and f"wrote {out / 'p.nc'}" in r.stdout
    # --json: the JSON and nothing else on stdout, so that it pipes into jq
    r = invoke("run", planar_run / "p.csv", "-m", XY, "-o", out, "--json", *FAST)
    assert json.loads(r.stdout)["outputs"]["nc"] == str(out / "p.nc") and only_diagnostics(r.stderr)
    r = invoke("verify", out / "p.summary.json", "--out", tmp_path / "v.json")
    assert "worst blocks" in r.stdout and f"wrote {tmp_path / 'v.json'}" in r.stdout and only_diagnostics(r.stderr)
    src = tmp_path / "in"
    src.mkdir()
    shutil.copy(planar_run / "p.csv", src / "p.csv")
    r = invoke("batch", src, "-m", XY, "-o", tmp_path / "b", "-j", "1", *FAST)
    assert r.exit_code == 0
    assert "feedopt batch: 1 file(s)" in r.stdout and "wrote" in r.stdout.splitlines()[-1] + r.stdout
    # the per-file line is a log line on stderr; the table is the result
    assert r.stderr.splitlines() == [ln for ln in r.stderr.splitlines() if ln.strip().startswith(("ok ", "feedopt:"))]
    assert "p.csv" in r.stderr and "\x1b[" not in r.stderr + r.stdout
    r = invoke("batch", src, "-m", XY, "-o", tmp_path / "b", "-j", "1", "--json", *FAST)
    assert json.loads(r.stdout)["totals"]["skipped"] == 1
    # -q: nothing at all on stdout without --json
    r = invoke("run", planar_run / "p.csv", "-m", XY, "-o", out, "-q", *FAST)
    assert r.exit_code == 0 and r.stdout == ""
    # an error: one line on stderr, nothing on stdout
    r = invoke("validate", tmp_path / "none.yaml")
    assert r.exit_code == 1 and r.stdout == "" and len(r.stderr.splitlines()) == 1


# -- 7: progress on a terminal only; batch names the files in flight; tables fit 80 columns ----

def fake_terminal(monkeypatch, *modules):
    """stderr as a terminal for rich (colour and live display), without a real tty."""
    from rich.console import Console

    def console():
        return Console(stderr=True, force_terminal=True, width=100)

    for mod in modules:
        monkeypatch.setattr(mod, "_stderr_is_terminal", lambda: True, raising=False)
        monkeypatch.setattr(mod, "_console", console, raising=False)


def test_run_shows_its_stages_on_a_terminal_only(planar_run, tmp_path, monkeypatch):
    from feedopt.cli import common

    r = invoke("run", planar_run / "p.csv", "-m", XY, "-o", tmp_path / "o", "--knot-spacing", "2")
    assert r.exit_code == 0
    assert "scheduling" not in r.stderr and only_diagnostics(r.stderr)
    fake_terminal(monkeypatch, common)
    r = invoke("run", planar_run / "p.csv", "-m", XY, "-o", tmp_path / "o", "--knot-spacing", "2")
    assert r.exit_code == 0
    for stage in ("reading", "fitting splines", "scheduling segment 1 of 1", "servo simulation and guarantee loop",
                  "splitting blocks", "writing"):
        assert stage in r.stderr, stage
    assert "cycle time" in r.stdout and "scheduling" not in r.stdout  # the result stays on stdout
    r = invoke("run", planar_run / "p.csv", "-m", XY, "-o", tmp_path / "o", "-q", *FAST)
    assert "scheduling" not in r.stderr and r.stdout == ""


def test_the_library_hears_the_stages_in_order(planar_run, tmp_path):
    from feedopt.pipeline import RunOptions, run
    from feedopt.progress import listening, note

    heard = []
    note("nobody listens")  # no listener: nothing happens
    with listening(lambda stage, done, total: heard.append((stage.split()[0], done, total))):
        run(planar_run / "p.csv", XY, tmp_path, RunOptions(verify=False, knot_spacing_mm=2.0))
    assert [h[0] for h in heard] == ["reading", "fitting", "scheduling", "splitting", "writing"]
    assert heard[2][1:] == (0, 1)


def test_batch_names_the_files_in_flight_on_a_terminal(tmp_path, monkeypatch):
    import importlib

    # (feedopt.cli.batch the attribute is the click command; the module is looked up by name)
    cli_batch = importlib.import_module("feedopt.cli.batch")
    src = tmp_path / "in"
    src.mkdir()
    shutil.copy(SAMPLES / "planar_corners.csv", src / "a.csv")
    r = invoke("batch", src, "-m", XY, "-o", tmp_path / "o", "-j", "1", *FAST)
    # off a terminal: the line per finished file, nothing else
    assert [ln.split()[:2] for ln in r.stderr.splitlines()] == [["ok", "a.csv"]] and "\x1b[" not in r.stderr
    fake_terminal(monkeypatch, cli_batch)
    r = invoke("batch", src, "-m", XY, "-o", tmp_path / "o", "-j", "1", "--force", *FAST)
    assert r.exit_code == 0 and "running a.csv" in r.stderr
    assert "feedopt batch: 1 file(s)" in r.stdout


def test_ellipsize_middle_keeps_both_ends_and_tells_names_apart():
    from feedopt.cli.common import ellipsize_middle

    assert ellipsize_middle(["short.csv"], 20) == ["short.csv"]
    cut = ellipsize_middle(["blades/ac5_blade_variant_01.csv", "blades/ac5_blade_variant_02.csv"], 12)
    # balanced: 5 characters of the head, 6 of the tail
    assert cut == ["blade…01.csv", "blade…02.csv"]
    # the ends agree, so the balanced cut makes them identical: the cut moves until it does not
    names = ["cell_A_roughing_final.ngc", "cell_B_roughing_final.ngc"]
    cut = ellipsize_middle(names, 10)
    assert len(set(cut)) == 2 and all(len(c) == 10 and "…" in c for c in cut)
    assert all(n.startswith(c.split("…")[0]) and n.endswith(c.split("…")[1]) for n, c in zip(names, cut))
    # names alike over more than the width stay whole rather than look the same
    names = ["x" * 20 + "1", "x" * 20 + "2" + "x" * 20]
    assert len(set(ellipsize_middle(names, 8))) == 2


def test_batch_table_fits_80_columns(tmp_path):
    src = tmp_path / "in" / "customer_acme_turbine_blades"
    src.mkdir(parents=True)
    for k in (1, 2):
        shutil.copy(SAMPLES / "planar_corners.csv", src / f"planar_corners_finishing_pass_{k:02d}.csv")
    out = tmp_path / "o"
    r = invoke("batch", tmp_path / "in", "-m", XY, "-o", out, "-j", "1", *FAST, env={"COLUMNS": "80"})
    assert r.exit_code == 0, r.output
    lines = r.stdout.splitlines()
    assert max(len(ln) for ln in lines) <= 80
    rows = [ln for ln in lines if "…" in ln]
    assert len(rows) == 2 and len({ln.split()[0] for ln in rows}) == 2  # cut, and still told apart
    for k in (1, 2):
        own = json.loads((out / "customer_acme_turbine_blades" /
                          f"planar_corners_finishing_pass_{k:02d}.summary.json").read_text())
        # the numbers whole, on the row of their own file
        row = next(ln for ln in rows if f"{k:02d}.csv" in ln.split()[0])
        assert f"{own['cycle_time_programmed_s']:.3f} -> {own['cycle_time_s']:.3f}" in row
        assert row.split()[1] == str(own["blocks"])


# -- 8, 9: every numeric column header has its unit; "within limits" means every limit ----------

def test_inspect_and_validate_headers_carry_units():
    r = invoke("inspect", SAMPLES / "ac5_blade.csv", "-m", AC, env={"COLUMNS": "80"})
    assert r.exit_code == 0
    assert "[rad/s]" in r.stdout and "[s^2]" in r.stdout and "A [deg]" in r.stdout and "X [mm]" in r.stdout
    assert max(len(ln) for ln in r.stdout.splitlines()) <= 80
    r = invoke("validate", BC, env={"COLUMNS": "80"})
    assert r.exit_code == 0
    for unit in ("[unit/s]", "[unit/s^2]", "[unit/s^3]", "[rad/s]", "[s^3]", "B [rad]", "X [mm]"):
        assert unit in r.stdout, unit
    assert max(len(ln) for ln in r.stdout.splitlines()) <= 80


def test_compare_headers_units_and_every_limit_verdict():
    # the blade's uniform-slow case meets the contour limit but its instant start breaks the
    # axis jerk limits: "contour only", not "yes"
    r = invoke("compare", SAMPLES / "ac5_blade.csv", "-m", AC, env={"COLUMNS": "80"})
    assert r.exit_code == 0, r.output
    lines = r.stdout.splitlines()
    assert max(len(ln) for ln in lines) <= 80
    for unit in ("[mm/s]", "[s]", "[pu]", "[um]", "[mrad]", "[-]", "[%]"):
        assert unit in r.stdout, unit
    # the case name and the verdict are text: at 80 columns they may wrap onto a second line
    i = next(i for i, ln in enumerate(lines) if ln.startswith("uniform")
             and ("slow" in ln.split() or lines[i + 1].split()[:1] == ["slow"]))
    slow = [t for t in lines[i].split() if t not in ("uniform", "slow")]
    feed, cycle, time_pu, contour, error_pu, orient, drive, free = map(float, slow[:8])
    assert slow[8] == "contour" and "only" in lines[i] + lines[i + 1]
    assert drive > 1.01 and contour <= 20.0  # drive ratio over its limit, contour within 20 um
    opt = next(ln for ln in lines if ln.startswith("optimized"))
    assert opt.split()[-1] == "yes" and float(opt.split()[7]) <= 1.01
    assert "every simulated limit" in r.stdout


# -- 10: Ctrl-C exits 130 and leaves nothing half-written -----------------------------------------

def test_interrupt_exits_130_with_nothing_written(planar_run, tmp_path, monkeypatch):
    import feedopt.batch
    import feedopt.pipeline

    def interrupted(*a, **k):
        raise KeyboardInterrupt

    monkeypatch.setattr(feedopt.pipeline, "compute", interrupted)
    out = tmp_path / "o"
    r = invoke("run", planar_run / "p.csv", "-m", XY, "-o", out, *FAST)
    assert r.exit_code == 130 and r.stderr.strip() == "feedopt: interrupted" and r.stdout == ""
    assert not out.exists()
    monkeypatch.setattr(feedopt.batch, "run_local", interrupted)
    r = invoke("batch", planar_run, "-m", XY, "-o", out, "--glob", "p.csv", *FAST)
    assert r.exit_code == 130 and not (out / "batch-summary.json").exists()


SIGINT_SCRIPT = r"""
import sys, time
from feedopt.cli import main
from feedopt.progress import listening

def tell(stage, done, total):
    print("stage:", stage, file=sys.stderr, flush=True)
    if stage.startswith("scheduling"):
        # hold the run inside the stage until the test's interrupt arrives: the blade's whole
        # run can end before a signal sent on this line would (it did, on a fast machine)
        time.sleep(60)

with listening(tell):
    main(sys.argv[1:])
"""


def test_sigint_exits_130(tmp_path):
    import signal

    out = tmp_path / "o"
    p = subprocess.Popen([sys.executable, "-c", SIGINT_SCRIPT, "run", str(SAMPLES / "ac5_blade.csv"), "-m", str(AC),
                          "-o", str(out)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    # interrupt once the optimisation is under way (the stage notes say when), not on a timer
    for line in p.stderr:
        if line.startswith("stage: scheduling"):
            break
    p.send_signal(signal.SIGINT)
    _, err = p.communicate(timeout=120)
    assert p.returncode == 130, err
    assert "feedopt: interrupted" in err and "Traceback" not in err
    assert not out.exists() or not list(out.iterdir())


# -- 12: small things -------------------------------------------------------------------------

def test_missing_top_level_key_names_it(tmp_path):
    m = tmp_path / "typo8.yaml"
    text = XY.read_text()
    start = text.index("contour:")
    m.write_text(text[:start])
    r = invoke("validate", m)
    assert r.exit_code == 1
    line = r.stderr.strip()
    assert "missing top-level key 'contour'" in line and ": :" not in line and line.count("\n") == 0


def test_excite_header_states_the_block_durations(tmp_path):
    prog = tmp_path / "excite.nc"
    r = invoke("excite", "-m", XY, "-o", prog, "--duration-s", "1", "-q")
    assert r.exit_code == 0, r.output
    text = prog.read_text()
    # every G93 block carries its F (1/min): its duration is 60 / F seconds
    durations_ms = [round(60.0 / float(w[1:]) * 1000, 6) for ln in text.splitlines() if not ln.startswith("(")
                    for w in ln.split() if w.startswith("F")]
    assert len(durations_ms) > 900
    header = text.splitlines()[1]
    assert f"{len(durations_ms)} G93 blocks of 2 ms" in header
    longer = [d for d in durations_ms if d > 2.0]
    if longer:
        assert f"{len(longer)} of them {max(longer):g} ms" in header or f"to {max(longer):g} ms" in header
    else:
        assert "multiple" not in header


def test_run_says_the_end_overshoot_is_not_limited(planar_run, tmp_path):
    r = invoke("run", planar_run / "p.csv", "-m", XY, "-o", tmp_path, "--knot-spacing", "2")
    assert r.exit_code == 0
    line = next(ln for ln in r.stdout.replace("\n", " ").split("simulated:")[1:])
    assert "end overshoot" in line and "(not limited: --end-overshoot-limit)" in line
    r = invoke("run", planar_run / "p.csv", "-m", XY, "-o", tmp_path, "--knot-spacing", "2",
               "--end-overshoot-limit", "1")
    assert "(limit 1000 um)" in r.stdout.replace("\n", " ")


# -- 11: the model documentation is in the repository --------------------------------------------

#: written on the kinematic-chains branch (docs/kinematics.md); linked from here before it merges
PENDING_DOCS: set = set()  # pages the README may name before they land


def test_readme_and_help_link_only_inside_the_repository():
    import re

    readme = (ROOT / "README.md").read_text()
    assert "MODEL.md" not in readme and "shared/spec" not in readme
    links = re.findall(r"\]\(([^)#\s]+)(?:#[^)]*)?\)", readme)
    assert "docs/model.md" in links
    for link in links:
        if "://" in link:
            continue
        assert not link.startswith(".."), link
        assert (ROOT / link).is_file() or link in PENDING_DOCS, link
    model = (ROOT / "docs" / "model.md").read_text()
    for link in re.findall(r"\]\(([^)#\s]+)(?:#[^)]*)?\)", model):
        assert (ROOT / "docs" / link).is_file() or f"docs/{link}" in PENDING_DOCS, link
    # the README's section anchors exist in docs/model.md (GitHub's slugs of its headings)
    slugs = {re.sub(r"[^a-z0-9 -]", "", h.lower()).replace(" ", "-")
             for h in re.findall(r"^#+ (.+)$", model, flags=re.M)}
    for anchor in re.findall(r"docs/model\.md#([^)]+)\)", readme):
        assert anchor in slugs, anchor
    for cmd in ([], ["run"], ["verify"], ["inspect"], ["compare"], ["batch"], ["validate"], ["identify"],
                ["excite"], ["machine"], ["machine", "from-linuxcnc"]):
        r = invoke(*cmd, "--help")
        assert r.exit_code == 0 and "MODEL.md" not in r.stdout and "../shared" not in r.stdout, cmd


def test_model_doc_states_the_feed_law_the_code_uses():
    # docs/model.md: f = h^(2/3), f f' = (2/3) h^(1/3) h', f (f'^2 + f f'') = (2/9) h'^2 + (2/3) h h''.
    # Check those against the feed spline by finite differences in time of s(t).
    import numpy as np

    from feedopt.feed import FeedSpline, feed_knots

    model = (ROOT / "docs" / "model.md").read_text()
    assert "h(s) = f(s)^(3/2)" in model and "(2/9) h'² + (2/3) h h''" in model
    knots = feed_knots(10.0, 2.0)
    n = knots.size - 6
    coef = np.r_[0.0, np.linspace(50.0, 120.0, n - 2), 0.0]
    fs = FeedSpline(knots, coef, 10.0)
    s = np.linspace(2.0, 8.0, 7)
    v, a, j = fs.tangential(s)
    ds = 1e-3
    f = lambda x: fs.feed(x)  # noqa: E731
    fp = (f(s + ds) - f(s - ds)) / (2 * ds)
    fpp = (f(s + ds) - 2 * f(s) + f(s - ds)) / ds ** 2
    assert np.allclose(v, f(s))
    assert np.allclose(a, f(s) * fp, rtol=1e-5)
    assert np.allclose(j, f(s) * (fp ** 2 + f(s) * fpp), rtol=1e-3)
