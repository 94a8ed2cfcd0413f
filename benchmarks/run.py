"""feedopt benchmarks: cycle time against the thesis cases and the time-optimal bound, runtime
scaling, and the trajectory re-evaluated by finite differences. Prints tables of numbers.

    python benchmarks/run.py            # samples, bound, scaling, finite differences
    python benchmarks/run.py --shared   # also the public toolpaths in ../shared/data
    python benchmarks/run.py --feedforward  # only the blade with and without feed-forward
"""
from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(HERE))

from paths import sinuous_5axis, wound_5axis, write_csv  # noqa: E402
from reference import time_optimal_bound, uniform_slow  # noqa: E402

from feedopt.machine import load_machine  # noqa: E402
from feedopt.pipeline import RunOptions, compute, run  # noqa: E402

#: the bundled 5-axis samples of the other machine layouts, with their demo machines
FIVE_AXIS_DEMOS = [("ac5_hemisphere_head.csv", "demo-5axis-ac-head.yaml"),
                   ("ac5_hemisphere_head.ngc", "demo-5axis-ac-head.yaml"),
                   ("bc5_cone_head_table.csv", "demo-5axis-bc-head-table.yaml"),
                   ("ab5_blade.csv", "demo-5axis-ab-table.yaml")]
SAMPLES = [("planar_corners.csv", "thesis-2axis.yaml", 0.37), ("ac5_blade.csv", "thesis-5axis-ac.yaml", 0.25)]


#: (sample, machine, the thesis's target saving against uniform slow, contour model or None for
#: the machine file's: the thesis 2-axis file names Dong's two-axis model, as chapter 3 uses it)
SAMPLE_RUNS = [("planar_corners.csv", "thesis-2axis.yaml", 0.37, None),
               ("planar_corners.csv", "thesis-2axis.yaml", 0.37, "series"),
               ("ac5_blade.csv", "thesis-5axis-ac.yaml", 0.25, None)]


def sample_table() -> None:
    print("## Cycle time against the thesis's uniform-slow case and the time-optimal bound "
          "(analytic model, --no-verify)")
    print(f"{'sample':22} {'model':8} {'T_opt s':>8} {'F_slow mm/s':>11} {'T_slow s':>9} {'shorter':>8} "
          f"{'target':>7} {'T_bound s':>9} {'above':>7} {'max ratio':>12} {'runtime s':>9}")
    for sample, machine, target, model in SAMPLE_RUNS:
        t0 = time.perf_counter()
        res = compute(ROOT / "samples" / sample, ROOT / "configs" / machine,
                      RunOptions(verify=False, contour_model=model))
        rt = time.perf_counter() - t0
        T = res.summary["cycle_time_s"]
        F_slow = T_slow = bound = 0.0
        for sc in res.schedules:
            F, Ts = uniform_slow(sc.problem)
            F_slow, T_slow = F, T_slow + Ts
            bound += time_optimal_bound(sc.problem)
        mr = max(res.summary["predicted"]["max_ratio"].values())
        print(f"{sample:22} {res.summary['contour_model']:8} {T:8.3f} {F_slow:11.2f} {T_slow:9.3f} "
              f"{1 - T / T_slow:8.1%} {target:7.0%} {bound:9.3f} {T / bound - 1:7.1%} {mr:12.9f} {rt:9.2f}")
    print("model: the analytic contour model, series = K1..K3 through the Jacobians (MODEL.md section 4), "
          "two-axis = Dong's steady circle R |1 - |G(j f/R)|| (thesis chapter 3).")
    print("T_slow: the largest constant feed whose predicted contour error (that model, at constant feed) "
          "stays within the limit, with an S-curve start and stop.")
    print("T_bound: forward/backward pass over g = f^2 on the optimizer's grid under the tangential and "
          "axis velocity and acceleration limits and the contour-implied velocity cap (the same model at "
          "constant feed); jerk and the feed-derivative terms of the series model can only add to it.\n")


def scaling_table() -> None:
    print("## Runtime of `feedopt run --no-verify` (read, fit, optimise, block, write) on synthetic 5-axis paths")
    print("sinuous: a straight-ahead sweep, so the part reaches n x 0.5 mm from the C axis (long paths get "
          "ever more blocks); wound: the same length wound round a 60 mm hub, as long programs on one part are")
    print(f"{'path':8} {'points':>7} {'length mm':>10} {'coef':>6} {'blocks':>7} {'total s':>8} {'optimise s':>10} "
          f"{'per 1k pts':>10} {'T s':>9} {'T_bound s':>9} {'above':>7}")
    m = ROOT / "configs" / "thesis-5axis-ac.yaml"
    with tempfile.TemporaryDirectory() as d:
        for name, make in (("sinuous", sinuous_5axis), ("wound", wound_5axis)):
            for n in (1000, 2000, 4000, 16000):
                P, O = make(n)
                src = write_csv(Path(d) / f"{name}{n}.csv", P, O)
                t0 = time.perf_counter()
                s = run(src, m, Path(d) / "out", RunOptions(verify=False))
                total = time.perf_counter() - t0
                res = compute(src, m, RunOptions(verify=False))
                sc = res.schedules[0]
                opt_s = sc.problem.stats.get("seconds", float("nan"))
                bound = sum(time_optimal_bound(c.problem) for c in res.schedules)
                print(f"{name:8} {n:7d} {s['length_mm']:10.1f} {sc.problem.n_coef:6d} {s['blocks']:7d} {total:8.2f} "
                      f"{opt_s:10.2f} {total / n * 1000:10.2f} {s['cycle_time_s']:9.3f} {bound:9.3f} "
                      f"{s['cycle_time_s'] / bound - 1:7.1%}")
    print()


def finite_difference_table() -> None:
    print("## Written .traj.csv re-evaluated by finite differences against the reported drive ratios")
    print(f"{'sample':22} {'family':13} {'reported':>9} {'from traj':>9} {'diff':>7}")
    with tempfile.TemporaryDirectory() as d:
        for sample, machine, _ in SAMPLES:
            mfile = ROOT / "configs" / machine
            s = run(ROOT / "samples" / sample, mfile, Path(d), RunOptions(trajectory=True, verify=False))
            data = np.loadtxt(Path(d) / (Path(sample).stem + ".traj.csv"), delimiter=",", skiprows=1)
            m = load_machine(mfile)
            dt = m.servo_period_s
            q = data[:-1, 3:]
            fd = {"velocity": np.diff(q, axis=0) / dt, "acceleration": np.diff(q, 2, axis=0) / dt ** 2,
                  "jerk": np.diff(q, 3, axis=0) / dt ** 3}
            for kind, field in (("velocity", "vmax"), ("acceleration", "amax"), ("jerk", "jmax")):
                r = float((np.abs(fd[kind]) / m.limit_array(field)).max())
                rep = s["predicted"]["max_ratio"][f"axis.{kind}"]
                print(f"{sample:22} {'axis.' + kind:13} {rep:9.4f} {r:9.4f} {r / rep - 1:7.2%}")
    print()


def shared_cases(shared: bool) -> list:
    """The public toolpaths beside the repository, each with its machine (none when absent)."""
    data = ROOT.parent / "shared" / "data"
    if not (shared and data.is_dir()):
        return []
    return [(data / "ijms2021_fan_shaped_5axis_toolposes.csv", ROOT / "configs" / "thesis-5axis-ac.yaml"),
            (data / "aamorim_telemecanique_tilt_support1_3plus2.apt", ROOT / "configs" / "thesis-5axis-ac.yaml"),
            (data / "linuxcnc_boat_xyzbc_trt.ngc", ROOT / "configs" / "linuxcnc-xyzbc-trt.yaml")]


def tracking_model_table(shared: bool) -> None:
    print("## Analytic models with the guarantee loop: series K1..K3 from the Maclaurin expansion, series "
          "with --tracking-model fitted (over a simulated sweep), and (xy/xyz) --contour-model two-axis")
    print(f"{'file':48} {'model':9} {'T_unverified s':>14} {'T_bound s':>9} {'above':>7} {'T_verified s':>12} "
          f"{'contour um':>10} {'orient mrad':>11} {'drive':>6} {'ok':>3} {'runtime s':>9}")
    cases = [(ROOT / "samples" / f, ROOT / "configs" / m) for f, m, _ in SAMPLES]
    cases += shared_cases(shared)
    for src, mach in cases:
        planar = load_machine(mach).kinematics.kind in ("xy", "xyz")
        runs = [("series", "series"), ("fitted", "series")] + ([("series", "two-axis")] if planar else [])
        for model, contour in runs:
            t0 = time.perf_counter()
            res = compute(src, mach, RunOptions(tracking_model=model, contour_model=contour))
            if contour == "two-axis":
                model = "two-axis"
            rt = time.perf_counter() - t0
            v = res.summary["verified"]
            bound = sum(time_optimal_bound(sc.problem) for sc in res.schedules)
            print(f"{src.name:48} {model:9} {v['cycle_time_unverified_s']:14.3f} {bound:9.3f} "
                  f"{v['cycle_time_unverified_s'] / bound - 1:7.1%} {res.summary['cycle_time_s']:12.3f} "
                  f"{v['max_contour_position_mm'] * 1000:10.2f} {v['max_contour_orientation_rad'] * 1000:11.4f} "
                  f"{v['max_drive_ratio']:6.3f} {'yes' if v['ok'] else 'NO':>3} {rt:9.1f}")
    print("T_bound: as above, with the model's own K1..K3 in the contour cap and the machine file's limits "
          "(compare it with T_unverified, made under the same limits).\n")


def verification_table(shared: bool) -> None:
    print("## Servo simulation with the guarantee loop (feedopt run defaults) against the unverified schedule")
    print(f"{'file':48} {'T_unverified s':>14} {'T_verified s':>12} {'loop cost':>9} {'contour um':>10} "
          f"{'orient mrad':>11} {'drive':>6} {'overshoot um':>12} {'rounds':>6} {'ok':>3} {'runtime s':>9}")
    cases = [(ROOT / "samples" / f, ROOT / "configs" / m) for f, m, _ in SAMPLES]
    cases += [(ROOT / "samples" / "planar_corners.ngc", ROOT / "configs" / "thesis-2axis.yaml"),
              (ROOT / "samples" / "ac5_blade.ngc", ROOT / "configs" / "thesis-5axis-ac.yaml"),
              (ROOT / "samples" / "ac5_blade.apt", ROOT / "configs" / "thesis-5axis-ac.yaml")]
    cases += shared_cases(shared)
    for src, mach in cases:
        t0 = time.perf_counter()
        res = compute(src, mach)
        rt = time.perf_counter() - t0
        v = res.summary["verified"]
        T = res.summary["cycle_time_s"]
        print(f"{src.name:48} {v['cycle_time_unverified_s']:14.3f} {T:12.3f} {T / v['cycle_time_unverified_s'] - 1:9.1%} "
              f"{v['max_contour_position_mm'] * 1000:10.2f} {v['max_contour_orientation_rad'] * 1000:11.4f} "
              f"{v['max_drive_ratio']:6.3f} {v['end_overshoot_mm'] * 1000:12.1f} {v['rounds']:6d} "
              f"{'yes' if v['ok'] else 'NO':>3} {rt:9.1f}")
    print("contour: true (closest-point) error on the ZOH simulation of each G(s); drive: largest axis "
          "v/a/j ratio of the sampled commands; overshoot: tangential, past the path ends (reported only).\n")


def response_table(shared: bool, models=("response", "series")) -> None:
    """Issue 11's acceptance: the servo-response model against the simulation, on every bundled
    and public 5-axis input, with the series model beside it; feedopt run defaults otherwise."""
    print("## Servo-response model (default) and K1..K3 series, feedopt run defaults (guarantee loop on)")
    print(f"{'file':46} {'model':8} {'T s':>8} {'1st sim':>7} {'rounds':>6} {'pred um':>8} {'sim um':>7} "
          f"{'pred/sim':>8} {'pred mrad':>9} {'sim mrad':>8} {'pred/sim':>8} {'drive':>6} {'free':>6} "
          f"{'ok':>3} {'wall s':>7}")
    cases = [(ROOT / "samples" / f, ROOT / "configs" / "thesis-5axis-ac.yaml")
             for f in ("ac5_blade.csv", "ac5_blade.ngc", "ac5_blade.apt")]
    # the other bundled 5-axis samples, each on the demo machine it was made for
    cases += [(ROOT / "samples" / f, ROOT / "configs" / m) for f, m in FIVE_AXIS_DEMOS]
    cases += shared_cases(shared)
    for src, mach in cases:
        for model in models:
            t0 = time.perf_counter()
            res = compute(src, mach, RunOptions(tracking_model=model))
            rt = time.perf_counter() - t0
            v, p = res.summary["verified"], res.summary["predicted"]

            def ratio(a, b):
                return f"{a / b:8.3f}" if b > 0 else f"{'-':>8}"

            print(f"{src.name:46} {model:8} {res.summary['cycle_time_s']:8.3f} "
                  f"{'yes' if v['first_simulation_ok'] else 'no':>7} {v['rounds']:6d} "
                  f"{p['max_contour_position_mm'] * 1000:8.2f} {v['max_contour_position_mm'] * 1000:7.2f} "
                  f"{ratio(p['max_contour_position_mm'], v['max_contour_position_mm'])} "
                  f"{p['max_contour_orientation_rad'] * 1000:9.4f} {v['max_contour_orientation_rad'] * 1000:8.4f} "
                  f"{ratio(p['max_contour_orientation_rad'], v['max_contour_orientation_rad'])} "
                  f"{v['max_drive_ratio']:6.3f} {v['free_time_fraction']:6.1%} {'yes' if v['ok'] else 'NO':>3} "
                  f"{rt:7.1f}")
    print("pred: the optimizer's model on the final schedule; sim: the ZOH servo simulation (closest-point "
          "contour error); 1st sim: the first simulation already within every limit; rounds: guarantee "
          "rounds run; free: share of cycle time with no limit within 10% of binding (simulated).\n")
    from feedopt.compare import compare

    res = compare(ROOT / "samples" / "ac5_blade.csv", ROOT / "configs" / "thesis-5axis-ac.yaml")
    cases = {c["case"]: c for c in res["cases"]}
    slow, opt = cases["uniform slow"], cases["optimized"]
    print(f"feedopt compare samples/ac5_blade.csv: uniform slow {slow['feed_mm_s']:.2f} mm/s {slow['cycle_time_s']:.3f} s "
          f"(contour {slow['max_contour_position_mm'] * 1000:.2f} um, drive {slow['max_drive_ratio']:.2f}), "
          f"optimized {opt['cycle_time_s']:.3f} s (contour {opt['max_contour_position_mm'] * 1000:.2f} um, "
          f"drive {opt['max_drive_ratio']:.3f}, within limits: {'yes' if opt['ok'] else 'no'}): "
          f"{1 - opt['cycle_time_s'] / slow['cycle_time_s']:.1%} shorter (target 20%)\n")


def feedforward_table(contour_um=(20.0, 5.0)) -> None:
    """Issue 15: the blade's cycle time on the thesis machine without and with velocity
    feed-forward (configs/thesis-5axis-ac-ff.yaml), at the files' contour limit and a tighter
    one, feedopt run defaults (servo-response model, guarantee loop on)."""
    print("## Velocity feed-forward on the blade (samples/ac5_blade.csv, feedopt run defaults)")
    print(f"{'machine':26} {'limit um':>8} {'T s':>7} {'pred um':>8} {'sim um':>7} {'sim mrad':>8} "
          f"{'drive':>6} {'free':>6} {'ok':>3}  binding")
    src = ROOT / "samples" / "ac5_blade.csv"
    times = {}
    with tempfile.TemporaryDirectory() as d:
        for mach in ("thesis-5axis-ac.yaml", "thesis-5axis-ac-ff.yaml"):
            text = (ROOT / "configs" / mach).read_text(encoding="utf-8")
            for lim in contour_um:
                # the same machine with another contour limit: one line of its file changed
                path = Path(d) / f"{lim:g}um-{mach}"
                path.write_text(text.replace("position_mm: 0.020", f"position_mm: {lim / 1000:.6g}"),
                                encoding="utf-8")
                res = compute(src, path, RunOptions())
                v, p = res.summary["verified"], res.summary["predicted"]
                times[mach, lim] = res.summary["cycle_time_s"]
                fam = p["max_ratio"]
                binding = ", ".join(f"{k} {fam[k]:.2f}" for k in sorted(fam, key=fam.get, reverse=True)[:2])
                print(f"{mach:26} {lim:8g} {res.summary['cycle_time_s']:7.3f} "
                      f"{p['max_contour_position_mm'] * 1000:8.2f} {v['max_contour_position_mm'] * 1000:7.2f} "
                      f"{v['max_contour_orientation_rad'] * 1000:8.4f} {v['max_drive_ratio']:6.3f} "
                      f"{v['free_time_fraction']:6.1%} {'yes' if v['ok'] else 'NO':>3}  {binding}")
    for lim in contour_um:
        t0, t1 = times["thesis-5axis-ac.yaml", lim], times["thesis-5axis-ac-ff.yaml", lim]
        print(f"contour limit {lim:g} um: feed-forward {t0:.3f} -> {t1:.3f} s ({1 - t1 / t0:.1%} shorter)")
    print("binding: the two largest predicted limit ratios (1.00 = at the limit).\n")


def compare_table() -> None:
    from feedopt.compare import compare

    print("## feedopt compare on the 2-axis sample (simulated)")
    res = compare(ROOT / "samples" / "planar_corners.ngc", ROOT / "configs" / "thesis-2axis.yaml")
    print(f"{'case':14} {'feed mm/s':>9} {'cycle s':>8} {'time pu':>8} {'contour um':>10} {'error pu':>8} {'ok':>4}")
    for c in res["cases"]:
        print(f"{c['case']:14} {c['feed_mm_s'] or 0:9.2f} {c['cycle_time_s']:8.3f} {c['time_per_unit']:8.2f} "
              f"{c['max_contour_position_mm'] * 1000:10.2f} {c['error_per_unit']:8.2f} {'yes' if c['ok'] else 'no':>4}")
    f = res["model_fidelity"]
    print(f"model fidelity: largest under-prediction {f['largest_underprediction_mm'] * 1000:.2f} um at s = "
          f"{f['at_s_mm']:.1f} mm, rms difference {f['rms_difference_mm'] * 1000:.2f} um\n")


def shared_table() -> None:
    data = ROOT.parent / "shared" / "data"
    if not data.is_dir():
        print("(../shared/data not present)")
        return
    print("## Public toolpaths (optimiser only, --no-verify)")
    print(f"{'file':48} {'machine':22} {'CL':>5} {'blocks':>7} {'T_prog s':>9} {'T_opt s':>9} {'max ratio':>9} {'runtime s':>9}")
    cases = [("ijms2021_fan_shaped_5axis_toolposes.csv", "thesis-5axis-ac.yaml"),
             ("aamorim_telemecanique_tilt_support1_3plus2.apt", "thesis-5axis-ac.yaml"),
             ("linuxcnc_boat_xyzbc_trt.ngc", "linuxcnc-xyzbc-trt.yaml")]
    with tempfile.TemporaryDirectory() as d:
        for f, mach in cases:
            t0 = time.perf_counter()
            s = run(data / f, ROOT / "configs" / mach, Path(d), RunOptions(verify=False))
            rt = time.perf_counter() - t0
            mr = max(s["predicted"]["max_ratio"].values())
            print(f"{f:48} {mach:22} {s['blocks_cl']:5d} {s['blocks']:7d} {s['cycle_time_programmed_s']:9.2f} "
                  f"{s['cycle_time_s']:9.2f} {mr:9.4f} {rt:9.2f}")
    print()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--shared", action="store_true", help="also run the public toolpaths (slow)")
    ap.add_argument("--skip-scaling", action="store_true")
    ap.add_argument("--response", action="store_true", help="only the servo-response table")
    ap.add_argument("--models", default="response,series",
                    help="tracking models of the servo-response table (comma-separated)")
    ap.add_argument("--feedforward", action="store_true",
                    help="only the feed-forward table (blade, thesis machine with and without)")
    a = ap.parse_args()
    if a.feedforward:
        feedforward_table()
        return
    if a.response:
        response_table(a.shared, tuple(a.models.split(",")))
        return
    sample_table()
    finite_difference_table()
    if not a.skip_scaling:
        scaling_table()
    verification_table(a.shared)
    response_table(a.shared)
    feedforward_table()
    tracking_model_table(a.shared)
    compare_table()
    if a.shared:
        shared_table()


if __name__ == "__main__":
    main()
