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
