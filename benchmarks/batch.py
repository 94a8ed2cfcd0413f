"""`feedopt batch` over samples/ plus a copy of ../shared/data: wall time with --jobs 1 and
--jobs 2, statuses and exit codes. Prints a table of numbers.

    python benchmarks/batch.py                 # default run options (guarantee loop on)
    python benchmarks/batch.py --no-verify     # analytic model only
"""
from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared" / "data"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--no-verify", action="store_true")
    ap.add_argument("--machine", default=str(ROOT / "configs" / "thesis-5axis-ac.yaml"))
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as d:
        src = Path(d) / "in"
        shutil.copytree(ROOT / "samples", src / "samples")
        if SHARED.is_dir():
            shutil.copytree(SHARED, src / "shared")
        else:
            print("(../shared/data absent: samples only)")
        rows = []
        for jobs in (1, 2):
            out = Path(d) / f"out{jobs}"
            cmd = [sys.executable, "-m", "feedopt", "batch", str(src), "-m", args.machine, "-o", str(out),
                   "--jobs", str(jobs), "--json", "-q",
                   "--machine-for", f"planar_*={ROOT / 'configs' / 'thesis-2axis.yaml'}",
                   "--machine-for", f"linuxcnc_*={ROOT / 'configs' / 'linuxcnc-xyzbc-trt.yaml'}",
                   "--machine-for", f"ac5_hemisphere_head*={ROOT / 'configs' / 'demo-5axis-ac-head.yaml'}",
                   "--machine-for", f"bc5_cone_head_table*={ROOT / 'configs' / 'demo-5axis-bc-head-table.yaml'}",
                   "--machine-for", f"ab5_*={ROOT / 'configs' / 'demo-5axis-ab-table.yaml'}"] + (["--no-verify"] if args.no_verify else [])
            t0 = time.perf_counter()
            p = subprocess.run(cmd, capture_output=True, text=True)
            wall = time.perf_counter() - t0
            summary = json.loads(p.stdout)
            rows.append((jobs, wall, p.returncode, summary))
        print("## feedopt batch over samples/ + shared/data" + (" (--no-verify)" if args.no_verify else ""))
        print(f"{'jobs':>4} {'wall s':>8} {'exit':>4} {'files':>5} {'ok':>3} {'limit':>5} {'error':>5} "
              f"{'crashed':>7} {'speed-up':>8}")
        for jobs, wall, rc, s in rows:
            t = s["totals"]
            print(f"{jobs:4d} {wall:8.1f} {rc:4d} {t['files']:5d} {t['ok']:3d} {t['limit']:5d} {t['error']:5d} "
                  f"{t['crashed']:7d} {rows[0][1] / wall:8.2f}")
        print()
        print(f"{'file':58} {'status':7} {'T before s':>10} {'T after s':>9} {'contour um':>10} {'drive':>6}  message")
        for r in rows[-1][3]["files"]:
            def f(v, fmt):
                return "-" if v is None else format(v, fmt)
            print(f"{r['file']:58} {r['status']:7} {f(r['cycle_time_programmed_s'], '10.3f')} "
                  f"{f(r['cycle_time_s'], '9.3f')} "
                  f"{f(None if r['max_contour_position_mm'] is None else r['max_contour_position_mm'] * 1000, '10.2f')} "
                  f"{f(r['max_drive_ratio'], '6.3f')}  {r['message'][:90]}")
        same = all((Path(d) / "out1" / p.relative_to(Path(d) / "out2")).read_bytes() == p.read_bytes()
                   for p in (Path(d) / "out2").rglob("*") if p.is_file() and p.name != "batch-summary.json"
                   and p.suffix in (".nc", ".csv"))
        print(f"\n--jobs 1 and --jobs 2 outputs (.nc, .csv) byte-identical: {same}")


if __name__ == "__main__":
    main()
