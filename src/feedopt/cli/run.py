"""``feedopt run`` and ``feedopt verify``: one toolpath scheduled, written and checked on the servo simulation.
"""
from __future__ import annotations

import sys

import click

from ..errors import FeedoptError
from .common import (JobsType, _column, _fail, _write, _input_options, _make_run_options, _out, _run_options, _StageProgress, _table,
                     _warn)


@click.command()
@_input_options
@click.option("-o", "--outdir", required=True, type=click.Path(file_okay=False),
              help="Directory for <stem>.nc, <stem>.blocks.csv and <stem>.summary.json.")
@_run_options
@click.option("-j", "--jobs", type=JobsType(), default="auto", show_default=True,
              help="Processes (this one and N - 1 workers) for the program's segments (between "
                   "rapids and corners) and the parts of a long one; the files written are the "
                   "same for any number. auto: the usable cores, at most 4, for a program of "
                   "several segments or of 2,000 points or more; else one.")
@click.option("--json", "as_json", is_flag=True, help="Print the summary as JSON on stdout.")
@click.option("-q", "--quiet", is_flag=True, help="Print nothing but errors (and --json output).")
def run(input_path, machine_path, outdir, jobs, as_json, quiet, **kw):
    """Optimise the feed along INPUT for MACHINE and write the NC program and reports.

    INPUT is a CSV of tool poses (x,y,z[,i,j,k]), APT CL data or G-code. MACHINE may
    come from the environment variable FEEDOPT_MACHINE.

    \b
    Example:
      feedopt run samples/ac5_blade.csv -m configs/thesis-5axis-ac.yaml -o out/
    """
    from ..workers import start_workers, stop_workers

    # (before the imports below: the workers import feedopt while this process does; with
    # "auto" the run starts them once it knows the toolpath's length)
    pool = start_workers(jobs) if jobs != "auto" else None
    done = False
    try:
        from ..io.reports import dumps
        from ..pipeline import run as run_pipeline

        from dataclasses import replace

        opts = replace(_make_run_options(**kw), jobs=jobs)
        try:
            with _StageProgress(quiet, "run"):
                summary = run_pipeline(input_path, machine_path, outdir, opts, workers=pool)
        except FeedoptError as exc:
            _fail(exc)
        done = True
    finally:
        stop_workers(pool, now=not done)
    ver = summary.get("verified")
    failed = ver is not None and not ver["ok"]
    # a failed verification gets its own error line below instead of the summary's warning
    _warn([w for w in summary["warnings"] if not (failed and w.startswith("the servo simulation still exceeds"))],
          quiet)
    if as_json:
        click.echo(dumps(summary))
    elif not quiet:
        _print_run_summary(summary)
    if failed:
        # the files are written (the summary says verified.ok: false); the exit code says so
        from ..io.reports import exceeded_limits

        what = "; ".join(exceeded_limits(ver)) or "a limit"
        click.echo(f"feedopt: error: {input_path}: the servo simulation exceeds {what} after "
                   f"{ver['rounds']} guarantee round(s); written anyway: {summary['outputs']['nc']} "
                   "(summary verified.ok: false)", err=True)
        sys.exit(1)


def _model_label(summary: dict) -> str:
    """Which model the optimizer planned with, in words."""
    if summary.get("contour_model") == "two-axis":
        return "two-axis model (steady circle)"
    tracking = (summary.get("tracking") or {}).get("model", "response")
    return {"response": "servo-response model", "fitted": "fitted K1..K3 series"}.get(tracking, "K1..K3 series")


def _overshoot_limit(ver: dict) -> str:
    """The end overshoot's limit in words: it is bounded only when asked, so "within limits"
    beside it must not read as if it were."""
    lim = ver.get("end_overshoot_limit_mm")
    if lim is None:
        return "(not limited: --end-overshoot-limit)"
    return f"(limit {lim * 1000:g} um)"


def _print_run_summary(summary: dict) -> None:
    from rich.markup import escape

    from ..io.reports import cycle_time_line

    c = _out()
    c.print(f"[bold]{escape(summary['input'])}[/]: {summary['length_mm']:.3f} mm, {summary['spans']} span(s), "
            f"blocks {summary['blocks_cl']} -> {summary['blocks']}")
    c.print(cycle_time_line(summary), markup=False)
    pred = summary["predicted"]
    ratios = sorted(pred["max_ratio"].items(), key=lambda kv: -kv[1])
    binding = ", ".join(f"{k} {v:.2f}" for k, v in ratios[:4])
    c.print(f"{_model_label(summary)} predicts contour error {pred['max_contour_position_mm'] * 1000:.2f} um"
            + (f", {pred['max_contour_orientation_rad'] * 1000:.3f} mrad" if pred["max_contour_orientation_rad"] else "")
            + f"; binding: {binding}")
    ver = summary.get("verified")
    if ver:
        c.print(f"simulated: contour {ver['max_contour_position_mm'] * 1000:.2f} um"
                + (f", {ver['max_contour_orientation_rad'] * 1000:.3f} mrad" if ver["max_contour_orientation_rad"] else "")
                + f", drive ratio {ver['max_drive_ratio']:.3f}, end overshoot {ver['end_overshoot_mm'] * 1000:.1f} um "
                + _overshoot_limit(ver) + ", "
                f"free time {ver.get('free_time_fraction', 0.0) * 100:.1f}%, "
                f"{ver['rounds']} guarantee round(s): {'[green]within limits[/]' if ver['ok'] else '[red]LIMIT EXCEEDED[/]'}")
    c.print(f"wrote {summary['outputs']['nc']}", markup=False)


@click.command()
@click.argument("summary_path", metavar="SUMMARY", type=click.Path(dir_okay=False))
@click.option("-m", "--machine", "machine_path", type=click.Path(dir_okay=False), default=None,
              help="Verify against this machine file instead of the one the schedule was made for "
                   "(same kinematics and axis names; a what-if: the run's summary is never changed).")
@click.option("--end-overshoot-limit", "end_overshoot_limit_mm", type=click.FloatRange(min=0), default=None,
              help="Also fail when the overshoot past the path's ends exceeds this [mm].")
@click.option("--out", "report_path", type=click.Path(dir_okay=False), default=None,
              help="Write the report here (default: <stem>.verify.json beside SUMMARY).")
@click.option("--update-summary", is_flag=True,
              help="Write the figures into SUMMARY's key \"verified\" instead of a report of their own "
                   "(not with -m).")
@click.option("--json", "as_json", is_flag=True, help="Print the verified figures as JSON on stdout.")
@click.option("-q", "--quiet", is_flag=True, help="Print nothing but errors (and --json output).")
def verify(summary_path, machine_path, end_overshoot_limit_mm, report_path, update_summary, as_json, quiet):
    """Simulate a written schedule through the servo loops; exit 1 if a limit is exceeded.

    SUMMARY is the <stem>.summary.json that `feedopt run` wrote. The figures go to a report
    of their own, <stem>.verify.json (or --out); the run's files are left as they are unless
    --update-summary. The input and machine files are found from the absolute paths the
    summary records, so verify works from any directory.

    \b
    Example:
      feedopt verify out/ac5_blade.summary.json
      feedopt verify out/ac5_blade.summary.json -m slower-servo.yaml --out what-if.json
    """
    from ..io.reports import dumps, verify_report, verify_report_path
    from ..pipeline import verify_run

    if update_summary and machine_path:
        raise click.UsageError("--update-summary records a verification on the run's own machine; "
                               "with -m the figures go to a report of their own (--out)")
    try:
        with _StageProgress(quiet, "verify"):
            summary = verify_run(summary_path, machine_path, end_overshoot_limit_mm)
        targets = []
        if update_summary:
            targets.append((summary_path, dumps(summary) + "\n"))
        if report_path or not update_summary:
            target = report_path or verify_report_path(summary_path)
            targets.append((target, dumps(verify_report(summary, summary_path)) + "\n"))
        for target, text in targets:
            _write(target, text)
    except FeedoptError as exc:
        _fail(exc)
    ver = summary["verified"]
    if as_json:
        click.echo(dumps(ver))
    elif not quiet:
        from rich.table import Table

        c = _out()
        t = Table(title=f"simulated on {ver['machine']}")
        for col in ("figure", "value", "limit"):
            t.add_column(col, justify="right")
        lim = ver["limits"]
        t.add_row("contour position", f"{ver['max_contour_position_mm'] * 1000:.3f} um",
                  f"{lim['contour_position_mm'] * 1000:g} um")
        t.add_row("contour orientation", f"{ver['max_contour_orientation_rad'] * 1000:.4f} mrad",
                  "-" if lim["contour_orientation_rad"] is None else f"{lim['contour_orientation_rad'] * 1000:g} mrad")
        t.add_row("drive ratio", f"{ver['max_drive_ratio']:.4f}", "1.01")
        t.add_row("end overshoot", f"{ver['end_overshoot_mm'] * 1000:.2f} um",
                  "not limited" if ver["end_overshoot_limit_mm"] is None
                  else f"{ver['end_overshoot_limit_mm'] * 1000:g} um")
        fid = ver["model_fidelity"]
        t.add_row("model under-prediction", f"{fid['largest_underprediction_mm'] * 1000:.2f} um"
                  + (f" at s={fid['at_s_mm']:.1f} mm" if fid["at_s_mm"] is not None else ""),
                  f"rms {fid['rms_difference_mm'] * 1000:.2f} um")
        c.print(t)
        bt = _table("worst blocks")
        for col in ("block", "source line", "contour [um]", "orientation [mrad]"):
            _column(bt, col)
        for b in ver["worst_blocks"][:5]:
            bt.add_row(str(b["block"]), str(b["source_line"]), f"{b['contour_position_mm'] * 1000:.3f}",
                       f"{b['contour_orientation_rad'] * 1000:.4f}")
        c.print(bt)
        c.print("[green]within limits[/]" if ver["ok"] else
                f"[red]LIMIT EXCEEDED[/] in {len(ver['blocks_over_limit'])} block(s)")
        c.print("wrote " + " and ".join(str(t) for t, _ in targets), markup=False)
    if not ver["ok"]:
        sys.exit(1)

