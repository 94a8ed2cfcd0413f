"""feedopt batch: every file processed on its own, failures and crashes pinned on their file,
up-to-date files skipped, byte-identical reruns, and the same tasks on a Dask cluster."""
import json
import shutil
from pathlib import Path

import pytest
from click.testing import CliRunner

from feedopt.batch import discover, plan
from feedopt.cli import main
from feedopt.pipeline import RunOptions

ROOT = Path(__file__).resolve().parents[1]
XY = str(ROOT / "configs" / "thesis-2axis.yaml")
FAST = ["--no-verify", "--knot-spacing", "2"]


def invoke(*args, env=None):
    return CliRunner().invoke(main, [str(a) for a in args], catch_exceptions=False, env=env)


@pytest.fixture
def tree(tmp_path):
    """Two good planar programs (one in a subdirectory), one broken CSV, a README."""
    src = tmp_path / "in"
    (src / "sub").mkdir(parents=True)
    shutil.copy(ROOT / "samples" / "planar_corners.csv", src / "a.csv")
    shutil.copy(ROOT / "samples" / "planar_corners.ngc", src / "sub" / "b.ngc")
    (src / "broken.csv").write_text("x,y,z\n0,0,0\n1,oops,0\n")
    (src / "README.md").write_text("not a toolpath\n")
    return src


def rows_by_file(outdir):
    summary = json.loads((outdir / "batch-summary.json").read_text())
    return summary, {r["file"]: r for r in summary["files"]}


def test_batch_processes_each_file_on_its_own(tree, tmp_path):
    out = tmp_path / "out"
    r = invoke("batch", tree, "-m", XY, "-o", out, "--jobs", "2", *FAST)
    assert r.exit_code == 1  # the broken file fails the batch, and only it
    summary, rows = rows_by_file(out)
    assert set(rows) == {"a.csv", "broken.csv", "sub/b.ngc"}
    assert rows["a.csv"]["status"] == "ok" and rows["sub/b.ngc"]["status"] == "ok"
    assert rows["broken.csv"]["status"] == "error"
    assert "broken.csv:3" in rows["broken.csv"]["message"]
    for stem in ("a", "sub/b"):
        for suffix in (".nc", ".blocks.csv", ".summary.json"):
            assert (out / f"{stem}{suffix}").is_file()
    assert not list(out.glob("broken*"))  # no partial output
    assert summary["totals"]["ok"] == 2 and summary["totals"]["error"] == 1 and not summary["ok"]
    # the table names every file and its status; no colour codes outside a terminal
    assert "a.csv" in r.stderr and "broken.csv" in r.stderr and "sub/b.ngc" in r.stderr
    assert "\x1b[" not in r.stderr
    # each row carries the figures of its own summary
    own = json.loads((out / "a.summary.json").read_text())
    assert rows["a.csv"]["cycle_time_s"] == own["cycle_time_s"]
    assert rows["a.csv"]["content_hash"] == own["content_hash"]


def test_up_to_date_files_are_skipped_and_reruns_are_byte_identical(tree, tmp_path):
    (tree / "broken.csv").unlink()
    out = tmp_path / "out"
    assert invoke("batch", tree, "-m", XY, "-o", out, "-j", "2", *FAST).exit_code == 0
    first = {p.relative_to(out): p.read_bytes() for p in out.rglob("*") if p.is_file()}
    r = invoke("batch", tree, "-m", XY, "-o", out, "-j", "2", "--json", *FAST)
    assert r.exit_code == 0
    assert {f["status"] for f in json.loads(r.stdout)["files"]} == {"skipped"}
    # --force recomputes; with one job instead of two the files are still the same bytes
    assert invoke("batch", tree, "-m", XY, "-o", out, "-j", "1", "--force", *FAST).exit_code == 0
    again = {p.relative_to(out): p.read_bytes() for p in out.rglob("*") if p.is_file()}
    assert again.keys() == first.keys()
    for k in first:
        if k.name != "batch-summary.json":
            assert again[k] == first[k], k
    # other options: a different content hash, so the file is processed again
    r = invoke("batch", tree, "-m", XY, "-o", out, "--json", "--feed-tolerance", "0.05", *FAST)
    assert {f["status"] for f in json.loads(r.stdout)["files"]} == {"ok"}


def test_a_crashing_worker_is_reported_against_its_file(tree, tmp_path, monkeypatch):
    (tree / "broken.csv").unlink()
    shutil.copy(ROOT / "samples" / "planar_corners.csv", tree / "crash.csv")
    monkeypatch.setenv("FEEDOPT_TEST_CRASH_FILE", "crash.csv")
    out = tmp_path / "out"
    r = invoke("batch", tree, "-m", XY, "-o", out, "--jobs", "2", *FAST)
    assert r.exit_code == 1
    _, rows = rows_by_file(out)
    assert rows["crash.csv"]["status"] == "crashed" and "worker" in rows["crash.csv"]["message"]
    assert rows["a.csv"]["status"] == "ok" and rows["sub/b.ngc"]["status"] == "ok"


def test_fail_fast_leaves_the_rest_unrun(tmp_path):
    src = tmp_path / "in"
    src.mkdir()
    (src / "a_broken.csv").write_text("x,y\n")
    for i in range(4):
        shutil.copy(ROOT / "samples" / "planar_corners.csv", src / f"p{i}.csv")
    out = tmp_path / "out"
    r = invoke("batch", src, "-m", XY, "-o", out, "-j", "1", "--fail-fast", *FAST)
    assert r.exit_code == 1
    summary, rows = rows_by_file(out)
    assert rows["a_broken.csv"]["status"] == "error"
    assert summary["totals"]["not run"] >= 2


def test_discover_and_plan(tree, tmp_path):
    out = tree / "out"
    out.mkdir()
    (out / "old.nc").write_text("G1 X1\n")  # outputs inside DIR are never inputs
    shutil.copy(ROOT / "samples" / "planar_corners.ngc", tree / "a.ngc")
    files = discover(tree, exclude=[out])
    rel = [p.relative_to(tree).as_posix() for p in files]
    assert rel == ["a.csv", "a.ngc", "broken.csv", "sub/b.ngc"]
    assert [p.name for p in discover(tree, "*.ngc", exclude=[out])] == ["a.ngc", "b.ngc"]
    tasks = plan(files, tree, out, XY, RunOptions())
    # a.csv and a.ngc share a stem: both outputs keep their extension in the name
    assert [t.stem for t in tasks] == ["a_csv", "a_ngc", "broken", "b"]
    assert tasks[3].outdir == str(out / "sub")
    # --machine-for rules: first match wins, on the relative path or the name
    tasks = plan(files, tree, out, "default.yaml", RunOptions(),
                 rules=[("sub/*", "sub.yaml"), ("*.ngc", "ngc.yaml")])
    assert [t.machine for t in tasks] == ["default.yaml", "ngc.yaml", "default.yaml", "sub.yaml"]


def test_machine_for_rule_picks_the_machine(tree, tmp_path):
    (tree / "broken.csv").unlink()
    AC = str(ROOT / "configs" / "thesis-5axis-ac.yaml")
    out = tmp_path / "out"
    r = invoke("batch", tree, "-m", AC, "--machine-for", "sub/*.ngc=" + XY, "-o", out, "--json", "-q", *FAST)
    assert r.exit_code == 0, r.stderr
    rows = {f["file"]: f for f in json.loads(r.stdout)["files"]}
    assert rows["sub/b.ngc"]["machine"] == XY and rows["a.csv"]["machine"] == AC
    assert json.loads((out / "sub" / "b.summary.json").read_text())["machine"] == XY
    assert invoke("batch", tree, "-m", AC, "--machine-for", "oops", "-o", out).exit_code == 2


def test_batch_usage_errors(tmp_path):
    assert invoke("batch", tmp_path, "-m", XY).exit_code == 2  # no -o
    r = invoke("batch", tmp_path, "-m", XY, "-o", tmp_path / "o")
    assert r.exit_code == 1 and "no toolpath files" in r.stderr
    r = invoke("batch", tmp_path / "nope", "-m", XY, "-o", tmp_path / "o")
    assert r.exit_code == 1 and "not a directory" in r.stderr


def test_machine_from_environment(tree, tmp_path):
    out = tmp_path / "out"
    r = invoke("run", tree / "a.csv", "-o", out, "-q", *FAST, env={"FEEDOPT_MACHINE": XY})
    assert r.exit_code == 0 and (out / "a.nc").is_file()
    r = invoke("validate", env={"FEEDOPT_MACHINE": XY})
    assert r.exit_code == 0 and "valid" in r.stdout


def test_validate(tmp_path):
    r = invoke("validate", XY, "--json")
    assert r.exit_code == 0
    info = json.loads(r.stdout)
    assert info["kinematics"] == "xy" and [a["name"] for a in info["axes"]] == ["X", "Y"]
    assert abs(info["axes"][0]["bandwidth_rad_s"] - 290.1) < 0.1
    assert info["contour"]["model"] == "two-axis"
    bad = tmp_path / "m.yaml"
    bad.write_text(Path(XY).read_text().replace("vmax: 250,", "vmax: -250,", 1))
    r = invoke("validate", bad)
    assert r.exit_code == 1 and f"{bad}:" in r.stderr and "vmax" in r.stderr
    assert "Traceback" not in r.stderr


def test_dask_local_cluster(tree, tmp_path):
    distributed = pytest.importorskip("distributed")
    (tree / "broken.csv").unlink()
    out = tmp_path / "out"
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster:
        r = invoke("batch", tree, "-m", XY, "-o", out, "--dask-scheduler", cluster.scheduler_address,
                   "--json", *FAST)
    assert r.exit_code == 0, r.stderr
    rows = {f["file"]: f for f in json.loads(r.stdout)["files"]}
    assert {f["status"] for f in rows.values()} == {"ok"}
    # the cluster wrote the same bytes a local run writes
    local = tmp_path / "local"
    assert invoke("batch", tree, "-m", XY, "-o", local, "-j", "1", *FAST).exit_code == 0
    for p in local.rglob("*.nc"):
        assert p.read_bytes() == (out / p.relative_to(local)).read_bytes()
