"""feedopt at real program sizes: wall time, peak memory and per-stage times of the default,
verified run, and `run --jobs` on a program of several segments. Prints tables of numbers.

    python benchmarks/scale.py                 # wound 5-axis paths of 1k and 8k CL points
    python benchmarks/scale.py --big           # also 60k points (tens of minutes)
    python benchmarks/scale.py --shared        # also the public toolpaths in ../shared/data
                                               # (and the --jobs table on those of many segments)
    python benchmarks/scale.py --jobs-only     # only the --jobs table (with --shared: and on the public programs)
    python benchmarks/scale.py --jobs auto,1,2 # the scale table with the default (--jobs auto), one and two jobs

Every case runs in a fresh Python process, so its peak RSS (resource.getrusage) is its own.
"""
from __future__ import annotations

import argparse
import hashlib
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(HERE))

from paths import wound_5axis, write_csv, write_ngc_passes  # noqa: E402

AC = ROOT / "configs" / "thesis-5axis-ac.yaml"
BC = ROOT / "configs" / "linuxcnc-xyzbc-trt.yaml"
SHARED = ROOT.parent / "shared" / "data"

_CHILD = r"""
import json, resource, sys, time
t0 = time.perf_counter()
src, machine, out, jobs = sys.argv[1], sys.argv[2], sys.argv[3], sys.argv[4]
jobs = jobs if jobs == "auto" else int(jobs)
# as `feedopt run --jobs N` does: the workers start first and import feedopt while this does
# (with auto, the default, the run starts them once it has read and fitted the toolpath)
from feedopt.workers import start_workers, stop_workers
pool = start_workers(jobs) if jobs != "auto" else None
from pathlib import Path
from feedopt.pipeline import RunOptions, compute, content_hash
from feedopt.io.reports import write_outputs
t_import = time.perf_counter() - t0
opts = RunOptions(jobs=jobs)
res = compute(src, machine, opts, workers=pool)
# (the workers waited for, so that their peak RSS is counted below)
if pool is not None:
    pool.shutdown(wait=True)
else:
    import multiprocessing
    for p in multiprocessing.active_children():
        p.join()
res.summary["content_hash"] = content_hash(src, machine, opts)
t1 = time.perf_counter()
s = write_outputs(res, Path(out), Path(src).stem, opts)
t_write = time.perf_counter() - t1
v = s.get("verified") or {}
print(json.dumps({
    "wall_s": time.perf_counter() - t0, "import_s": t_import, "write_s": t_write, "jobs": res.jobs,
    "rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0,
    "worker_rss_mb": resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024.0,
    "timings": res.timings, "cycle_s": s["cycle_time_s"], "blocks": s["blocks"], "cl": s["blocks_cl"],
    "spans": s["spans"], "pred_um": s["predicted"]["max_contour_position_mm"] * 1e3,
    "pred_mrad": s["predicted"]["max_contour_orientation_rad"] * 1e3,
    "sim_um": v.get("max_contour_position_mm", float("nan")) * 1e3,
    "sim_mrad": v.get("max_contour_orientation_rad", float("nan")) * 1e3,
    "drive": v.get("max_drive_ratio", float("nan")), "rounds": v.get("rounds"), "ok": v.get("ok"),
    "first_ok": v.get("first_simulation_ok"), "free": v.get("free_time_fraction", float("nan")),
}))
"""


def run_case(src: Path, machine: Path, outdir: Path, jobs="auto") -> dict:
    env = dict(os.environ, PYTHONHASHSEED="0")
    p = subprocess.run([sys.executable, "-c", _CHILD, str(src), str(machine), str(outdir), str(jobs)],
                       capture_output=True, text=True, env=env)
    if p.returncode != 0:
        raise SystemExit(f"{src}: failed\n{p.stderr[-2000:]}")
    return json.loads(p.stdout.strip().splitlines()[-1])


def _digest(outdir: Path) -> str:
    h = hashlib.sha256()
    for f in sorted(outdir.iterdir()):
        h.update(f.name.encode())
        h.update(f.read_bytes())
    return h.hexdigest()[:12]


def _shared_cases() -> list:
    """(label, file, machine) of the public toolpaths in ../shared/data that are there (all of
    them programs of many spans: the fan's one pass splits at its corners)."""
    out = []
    for name, machine in (("ijms2021_fan_shaped_5axis_toolposes.csv", AC),
                          ("aamorim_telemecanique_tilt_support1_3plus2.apt", AC),
                          ("linuxcnc_boat_xyzbc_trt.ngc", BC)):
        if (SHARED / name).exists():
            out.append((name[:34], SHARED / name, machine))
    return out


def scale_table(sizes, shared: bool, jobs_list=("auto",)) -> None:
    print("## Default `feedopt run` (verification on) at program sizes, 2 cores, one process per case")
    print("stages: read+fit, optimise (SLP), simulate (first verification), rest of the guarantee loop, "
          "blocks+events, write; RSS: peak resident memory of the process (wRSS: of a --jobs worker)")
    print(f"{'case':34} {'jobs':>6} {'CL pts':>7} {'blocks':>7} {'wall s':>7} {'s/1k':>6} {'RSS MB':>7} {'wRSS':>5} {'import':>6} "
          f"{'fit':>6} {'optim':>7} {'sim':>6} {'guar':>5} {'blocks':>6} {'write':>6} {'cycle s':>8} "
          f"{'sim um':>7} {'sim mrad':>8} {'rounds':>6} {'free':>6}")
    with tempfile.TemporaryDirectory() as d:
        d = Path(d)
        cases = []
        for n in sizes:
            P, O = wound_5axis(n)
            cases.append((f"wound {n}", write_csv(d / f"wound{n}.csv", P, O), AC))
        if shared:
            cases += _shared_cases()
        for (label, src, machine), jobs in ((c, j) for c in cases for j in jobs_list):
            r = run_case(src, machine, d / "out", jobs)
            t = r["timings"]
            # (blocks are planned with each segment's schedule: inside schedule_verify)
            planned = t.get("plan_blocks", 0.0)
            guar = t["schedule_verify"] - t["optimize"] - t["simulate"] - planned
            used = f"auto:{r['jobs']}" if jobs == "auto" else str(jobs)
            print(f"{label:34} {used:>6} {r['cl']:7d} {r['blocks']:7d} {r['wall_s']:7.1f} {r['wall_s'] / r['cl'] * 1e3:6.2f} "
                  f"{r['rss_mb']:7.0f} {r['worker_rss_mb']:5.0f} {r['import_s']:6.2f} {t['read_fit']:6.2f} {t['optimize']:7.1f} "
                  f"{t['simulate']:6.1f} {guar:5.1f} {t['blocks'] + planned:6.1f} {r['write_s']:6.2f} {r['cycle_s']:8.2f} "
                  f"{r['sim_um']:7.2f} {r['sim_mrad']:8.3f} {r['rounds']!s:>6} {r['free']:6.1%}", flush=True)
    print()


def _jobs_rows(label: str, src: Path, machine: Path, out: Path, repeats: int) -> None:
    walls, digests, rounds, spans = {1: [], 2: []}, {1: set(), 2: set()}, {}, None
    for _ in range(repeats):
        for jobs in (1, 2):
            t0 = time.perf_counter()
            r = run_case(src, machine, out, jobs)
            walls[jobs].append(time.perf_counter() - t0)
            digests[jobs].add(_digest(out))
            rounds[jobs], spans = r["rounds"], r["spans"]
            for f in out.iterdir():
                f.unlink()
    med = {j: sorted(w)[len(w) // 2] for j, w in walls.items()}
    for jobs in (1, 2):
        runs = " ".join(f"{w:.1f}" for w in walls[jobs])
        print(f"{label:34} {spans:5d} {jobs:4d} {med[jobs]:8.1f} {runs:>22} {med[1] / med[jobs]:8.2f} "
              f"{' '.join(sorted(digests[jobs])):>14}  (guarantee rounds: {rounds[jobs]})", flush=True)


def jobs_table(shared: bool = False, n_points: int = 2000, passes: int = 4, repeats: int = 3) -> None:
    print("## `run --jobs N` on programs of several segments: one and two jobs")
    print(f"(alternated {repeats} times: this machine's wall times vary by 20% from run to run; the "
          "speed-up is of the medians; outputs: sha256 of every file written, one per distinct result)")
    print(f"{'program':34} {'spans':>5} {'jobs':>4} {'median s':>8} {'runs s':>22} {'speed-up':>8} {'outputs':>14}")
    with tempfile.TemporaryDirectory() as d:
        d = Path(d)
        P, O = wound_5axis(n_points)
        k = n_points // passes
        src = write_ngc_passes(d / "passes.ngc", [(P[i * k:(i + 1) * k], O[i * k:(i + 1) * k])
                                                  for i in range(passes)], AC)
        out = d / "out"  # (the summary names the files it wrote: one directory for both)
        # one long segment: its SLP sweep in parts and its simulation's chunks shared
        one = write_csv(d / "wound8000.csv", *wound_5axis(8000))
        cases = [(f"{passes} wound passes, {n_points} CL pts", src, AC), ("wound 8000, one segment", one, AC)]
        if shared:
            cases += _shared_cases()
        for label, path, machine in cases:
            _jobs_rows(label, path, machine, out, repeats)
    print()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--big", action="store_true", help="also the 60,000-point path")
    ap.add_argument("--shared", action="store_true", help="also the public toolpaths in ../shared/data")
    ap.add_argument("--jobs-only", action="store_true")
    ap.add_argument("--jobs", default="auto", help="the scale table's job counts, comma-separated "
                    "(auto, the command's default, or numbers: auto,1,2)")
    a = ap.parse_args()
    if not a.jobs_only:
        scale_table((1000, 8000) + ((60000,) if a.big else ()), a.shared, tuple(j if j == "auto" else int(j) for j in a.jobs.split(",")))
    jobs_table(a.shared)


if __name__ == "__main__":
    main()
