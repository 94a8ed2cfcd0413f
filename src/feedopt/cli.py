"""The ``feedopt`` command: a thin click layer over :mod:`feedopt.pipeline`.

Errors a user can fix print one line and exit 1; usage errors exit 2 (click's convention).
"""
from __future__ import annotations

import os
import sys
from pathlib import Path

import click

from . import __version__
from .errors import FeedoptError

#: machine.TRACKING_MODELS, spelled out so that --help imports nothing heavy
TRACKING_MODELS = ("response", "series", "maclaurin", "fitted")

_INPUT_FORMATS = click.Choice(["csv", "apt", "gcode"])


def _machine_option(f):
    return click.option("-m", "--machine", "machine_path", required=True, type=click.Path(dir_okay=False),
                        envvar="FEEDOPT_MACHINE", show_envvar=True, help="Machine file (YAML).")(f)


def _parse_start(ctx, param, value):
    if value is None:
        return None
    name, sep, num = value.partition("=")
    if not sep or name.strip().upper() != "Z":
        raise click.BadParameter(f"{value!r}: give Z=<mm>, e.g. --start Z=0 (only Z can be set)")
    try:
        z = float(num)
    except ValueError:
        raise click.BadParameter(f"{value!r}: {num.strip()!r} is not a number of mm") from None
    if not abs(z) < float("inf"):
        raise click.BadParameter(f"{value!r}: Z must be a finite number of mm")
    return z


def _parse_ignore_words(ctx, param, value):
    from .io.gcode import check_ignore_words

    try:
        return tuple(sorted(check_ignore_words(value)))
    except FeedoptError as exc:
        raise click.BadParameter(str(exc).replace("--ignore-word ", "", 1)) from None


def _parse_initial_motion(ctx, param, value):
    from .io.gcode import check_initial_motion

    try:
        code = check_initial_motion(value)
    except FeedoptError as exc:
        raise click.BadParameter(str(exc).replace("--initial-motion ", "", 1)) from None
    return None if code is None else ("G0" if code == 0 else "G1")


def _reader_options(f):
    """--start, --ignore-word and --initial-motion: how the readers treat what a program leaves
    out or adds."""
    f = click.option("--initial-motion", "initial_motion", default=None, metavar="G0|G1",
                     callback=_parse_initial_motion,
                     help="G-code: the control's power-on motion mode, for programs whose first "
                          "blocks carry axis words before any G0/G1 (Fanuc powers on in G00).")(f)
    f = click.option("--ignore-word", "ignore_words", multiple=True, metavar="LETTER",
                     callback=_parse_ignore_words,
                     help="G-code: drop words of this address letter, with a warning, where they "
                          "would be refused (unknown letters; P Q L H D no code uses). Repeatable.")(f)
    return click.option("--start", "start_z_mm", default=None, metavar="Z=MM", callback=_parse_start,
                        help="G-code that never programs Z (XY-only), on an xy/xyz machine: run it "
                             "at this Z [mm] (default Z=0).")(f)


def _input_options(f):
    """INPUT, -m/--machine, --format, --tcp, --start and --ignore-word: the same on every command
    that reads a toolpath."""
    f = _reader_options(f)
    f = click.option("--tcp/--no-tcp", default=None,
                     help="G-code input: X Y Z are the tooltip (TCP) or machine axes (default: detect "
                          "G43.4/G43.5/G234/TRAORI/M428).")(f)
    f = click.option("--format", "fmt", type=_INPUT_FORMATS, default=None,
                     help="Input format (default: from the file name or contents).")(f)
    f = _machine_option(f)
    return click.argument("input_path", metavar="INPUT", type=click.Path(dir_okay=False))(f)


def _console():
    from rich.console import Console

    # Logs and pipes get no colour (rich's own detection) and a width that keeps tables whole.
    return Console(stderr=True, highlight=False, width=None if sys.stderr.isatty() else 160)


def _fail(exc: FeedoptError) -> None:
    click.echo(f"feedopt: error: {exc}", err=True)
    sys.exit(1)


def _warn(warnings, quiet: bool) -> None:
    if quiet:
        return
    for w in warnings:
        click.echo(f"feedopt: warning: {w}", err=True)


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="feedopt")
def main() -> None:
    """Feed-rate optimising post-processor for 5-axis toolpaths.

    \b
    Example:
      feedopt run samples/ac5_blade.csv -m configs/thesis-5axis-ac.yaml -o out/
    """


_RUN_OPTIONS = [
    click.option("--schedule", type=click.Choice(["optimized", "constant"]), default="optimized",
                 show_default=True, help="Optimise the feed, or run each segment at constant feed."),
    click.option("--ignore-programmed-feed", is_flag=True, help="Do not cap the feed at the program's F/FEDRAT."),
    click.option("--knot-spacing", "knot_spacing_mm", type=click.FloatRange(min=0, min_open=True), default=None,
                 help="Control-point spacing of the feed spline [mm] (default: from path curvature)."),
    click.option("--smoothing", "smoothing_mm", type=click.FloatRange(min=0, min_open=True), default=None,
                 help="Fit a smoothing spline within about this RMS tolerance [mm] instead of interpolating."),
    click.option("--corner-angle", "corner_angle_deg", type=click.FloatRange(min=0, max=180), default=20.0,
                 show_default=True, help="Stop at polyline corners sharper than this [deg]."),
    click.option("--feed-mode", type=click.Choice(["inverse-time", "tcp"]), default=None,
                 help="5-axis: G93 inverse time (default) or G94 tooltip mm/min for TCP controls."),
    click.option("--coordinates", type=click.Choice(["machine", "tcp"]), default=None,
                 help="Machine axes (inverse kinematics) or tooltip X Y Z with rotary angles "
                      "(default: machine; G-code read in TCP mode stays in TCP mode)."),
    click.option("--feed-tolerance", type=click.FloatRange(min=0, min_open=True), default=0.02, show_default=True,
                 help="Split a block where the feed changes by more than this fraction inside it."),
    click.option("--chord-tolerance", "chord_tolerance_mm", type=click.FloatRange(min=0), default=0.001,
                 show_default=True, help="Split a block where its linear move leaves the spline by more [mm]."),
    click.option("--max-inverse-time", type=click.FloatRange(min=0, min_open=True), default=99999.9,
                 show_default=True, help="Largest G93 F word [1/min]."),
    click.option("--min-block-time", "min_block_time_s", type=click.FloatRange(min=0), default=0.001,
                 show_default=True, help="Shortest block duration [s]; shorter ones are merged."),
    click.option("--trajectory", is_flag=True, help="Also write <stem>.traj.csv at the servo period."),
    click.option("--verify/--no-verify", default=True, show_default=True,
                 help="Simulate the servo loops and tighten the schedule where a limit is exceeded."),
    click.option("--end-overshoot-limit", "end_overshoot_limit_mm", type=click.FloatRange(min=0), default=None,
                 help="Bound the overshoot past the path's end points [mm] (default: report only)."),
    click.option("--axis-precision", type=click.IntRange(0, 9), default=None,
                 help="Decimals of axis words (default 3 for mm, 4 for inch)."),
    click.option("--feed-precision", type=click.IntRange(0, 9), default=None,
                 help="Decimals of F words (default 3 for mm, 4 for inch)."),
    click.option("--line-numbers/--no-line-numbers", default=False, show_default=True),
    click.option("--no-header", is_flag=True, help="Omit the header comment."),
    click.option("--no-comments", is_flag=True, help="Omit comments passed through from the input."),
    click.option("--program-end", type=click.Choice(["input", "M30", "M2", "none"], case_sensitive=False),
                 default="input", show_default=True,
                 help="How the program ends: the input's own M2/M30 where it was (M30 when it has none; "
                      "an APT FINI is M30), or M30 (Fanuc, FreeCAD's fanuc post) or M2 (LinuxCNC, "
                      "FreeCAD's linuxcnc post) in its place, or none. The input's % tape marks are kept."),
    click.option("--tracking-model", type=click.Choice(TRACKING_MODELS), default="response",
                 show_default=True,
                 help="How the optimizer predicts each axis's tracking error: the loop's own response "
                      "to the commanded motion (response), the K1..K3 series of each G(s) at s = 0 "
                      "(series, the thesis; maclaurin is the same), or K1..K3 fitted over the band of a "
                      "sweep simulated through G(s) (fitted). Axes given only as tracking K1..K3 keep "
                      "the series; the servo simulation has the last word either way."),
    click.option("--contour-model", type=click.Choice(["series", "two-axis"]), default=None,
                 help="Analytic contour-error model (default: the machine file's contour.model, else "
                      "series): the K1..K3 series through the kinematic Jacobians, or Dong's two-axis "
                      "steady-circle model R |1 - |G(j f/R)|| for xy/xyz machines (thesis chapter 3)."),
    click.option("--stamp", is_flag=True,
                 help="Write the run time and a UTC time stamp into the summary (otherwise the same "
                      "inputs and options give byte-identical files)."),
]


def _run_options(f):
    """The scheduling and output options shared by ``run`` and ``batch``."""
    for opt in reversed(_RUN_OPTIONS):
        f = opt(f)
    return f


def _make_run_options(fmt=None, tcp=None, *, axis_precision, feed_precision, line_numbers, no_header,
                      no_comments, program_end="input", **kw):
    from .io.nc import NcOptions
    from .pipeline import RunOptions

    return RunOptions(fmt=fmt, tcp=tcp, nc=NcOptions(axis_precision, feed_precision, line_numbers,
                                                     not no_header, not no_comments, program_end), **kw)


@main.command()
@_input_options
@click.option("-o", "--outdir", required=True, type=click.Path(file_okay=False),
              help="Directory for <stem>.nc, <stem>.blocks.csv and <stem>.summary.json.")
@_run_options
@click.option("--json", "as_json", is_flag=True, help="Print the summary as JSON on stdout.")
@click.option("-q", "--quiet", is_flag=True, help="Print nothing but errors (and --json output).")
def run(input_path, machine_path, outdir, as_json, quiet, **kw):
    """Optimise the feed along INPUT for MACHINE and write the NC program and reports.

    INPUT is a CSV of tool poses (x,y,z[,i,j,k]), APT CL data or G-code. MACHINE may
    come from the environment variable FEEDOPT_MACHINE.

    \b
    Example:
      feedopt run samples/ac5_blade.csv -m configs/thesis-5axis-ac.yaml -o out/
    """
    from .io.reports import dumps
    from .pipeline import run as run_pipeline

    opts = _make_run_options(**kw)
    try:
        summary = run_pipeline(input_path, machine_path, outdir, opts)
    except FeedoptError as exc:
        _fail(exc)
    ver = summary.get("verified")
    failed = ver is not None and not ver["ok"]
    # a failed verification gets its own error line below instead of the summary's warning
    _warn([w for w in summary["warnings"] if not (failed and w.startswith("the servo simulation still exceeds"))],
          quiet)
    if as_json:
        click.echo(dumps(summary))
    if not quiet:
        _print_run_summary(summary)
    if failed:
        # the files are written (the summary says verified.ok: false); the exit code says so
        from .io.reports import exceeded_limits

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


def _print_run_summary(summary: dict) -> None:
    from .io.reports import cycle_time_line

    c = _console()
    c.print(f"[bold]{summary['input']}[/]: {summary['length_mm']:.3f} mm, {summary['spans']} span(s), "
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
                + f", drive ratio {ver['max_drive_ratio']:.3f}, end overshoot {ver['end_overshoot_mm'] * 1000:.1f} um, "
                f"free time {ver.get('free_time_fraction', 0.0) * 100:.1f}%, "
                f"{ver['rounds']} guarantee round(s): {'[green]within limits[/]' if ver['ok'] else '[red]LIMIT EXCEEDED[/]'}")
    c.print(f"wrote {summary['outputs']['nc']}")


@main.command()
@click.argument("summary_path", metavar="SUMMARY", type=click.Path(dir_okay=False))
@click.option("-m", "--machine", "machine_path", type=click.Path(dir_okay=False), default=None,
              help="Verify against this machine file instead of the one the schedule was made for.")
@click.option("--end-overshoot-limit", "end_overshoot_limit_mm", type=click.FloatRange(min=0), default=None,
              help="Also fail when the overshoot past the path's ends exceeds this [mm].")
@click.option("--json", "as_json", is_flag=True, help="Print the verified figures as JSON on stdout.")
@click.option("-q", "--quiet", is_flag=True, help="Print nothing but errors (and --json output).")
def verify(summary_path, machine_path, end_overshoot_limit_mm, as_json, quiet):
    """Simulate a written schedule through the servo loops; exit 1 if a limit is exceeded.

    SUMMARY is the <stem>.summary.json that `feedopt run` wrote; the simulated figures are
    written back into it (key "verified").

    \b
    Example:
      feedopt verify out/ac5_blade.summary.json
    """
    from .io.reports import dumps
    from .pipeline import verify_run

    try:
        summary = verify_run(summary_path, machine_path, end_overshoot_limit_mm)
    except FeedoptError as exc:
        _fail(exc)
    ver = summary["verified"]
    if as_json:
        click.echo(dumps(ver))
    if not quiet:
        from rich.table import Table

        c = _console()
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
                  "-" if ver["end_overshoot_limit_mm"] is None else f"{ver['end_overshoot_limit_mm'] * 1000:g} um")
        fid = ver["model_fidelity"]
        t.add_row("model under-prediction", f"{fid['largest_underprediction_mm'] * 1000:.2f} um"
                  + (f" at s={fid['at_s_mm']:.1f} mm" if fid["at_s_mm"] is not None else ""),
                  f"rms {fid['rms_difference_mm'] * 1000:.2f} um")
        c.print(t)
        bt = Table(title="worst blocks")
        for col in ("block", "source line", "contour [um]", "orientation [mrad]"):
            bt.add_column(col, justify="right")
        for b in ver["worst_blocks"][:5]:
            bt.add_row(str(b["block"]), str(b["source_line"]), f"{b['contour_position_mm'] * 1000:.3f}",
                       f"{b['contour_orientation_rad'] * 1000:.4f}")
        c.print(bt)
        c.print("[green]within limits[/]" if ver["ok"] else
                f"[red]LIMIT EXCEEDED[/] in {len(ver['blocks_over_limit'])} block(s)")
    if not ver["ok"]:
        sys.exit(1)


@main.command()
@_input_options
@click.option("--json", "as_json", is_flag=True, help="Print one JSON object on stdout.")
@click.option("-q", "--quiet", is_flag=True, help="No warnings.")
def inspect(input_path, machine_path, fmt, tcp, start_z_mm, ignore_words, initial_motion, as_json, quiet):
    """Print path and machine facts: length, points, curvature, axis ranges, servo data.

    \b
    Example:
      feedopt inspect samples/ac5_blade.csv -m configs/thesis-5axis-ac.yaml --json
    """
    from .pipeline import inspect_report, load

    try:
        tp, machine = load(input_path, machine_path, fmt=fmt, tcp=tcp, start_z_mm=start_z_mm,
                           ignore_words=ignore_words, initial_motion=initial_motion)
        rep = inspect_report(tp, machine)
    except FeedoptError as exc:
        _fail(exc)
    _warn(rep["warnings"], quiet)
    if as_json:
        from .io.reports import dumps

        click.echo(dumps(rep))
        return
    from rich.table import Table

    c = _console()
    c.print(f"[bold]{rep['input']}[/] ({rep['format']}) on {rep['machine']} ({rep['kinematics']})")
    t = Table(show_header=False, box=None)
    t.add_row("path length", f"{rep['length_mm']:.4f} mm")
    t.add_row("points", f"{rep['points']} ({rep['feed_points']} feed, {rep['rapids']} rapid, "
              f"{rep['segments']} segment(s))")
    t.add_row("smallest radius of curvature",
              f"{rep['min_radius_of_curvature_mm']:.4g} mm (near line {rep['min_radius_line']})")
    t.add_row("spline deviation from CL polyline", f"{rep['fit_deviation_mm'] * 1000:.3g} um")
    if rep["singular_lines"]:
        t.add_row("C held at singularity", ", ".join(map(str, rep["singular_lines"][:10])))
    c.print(t)
    at = Table(title="axes")
    for col in ("axis", "min", "max", "bandwidth [rad/s]", "K1 [s]", "K2 [s^2]", "K3 [s^3]"):
        at.add_column(col, justify="right")
    for name, a in rep["axes"].items():
        r = rep["axis_ranges"][name]
        lo, hi = (f"{r['min_deg']:.3f} deg", f"{r['max_deg']:.3f} deg") if "min_deg" in r else \
                 (f"{r['min_mm']:.3f} mm", f"{r['max_mm']:.3f} mm")
        bw = "-" if a["bandwidth_rad_s"] is None else f"{a['bandwidth_rad_s']:.2f}"
        at.add_row(name, lo, hi, bw, f"{a['K1']:.4g}", f"{a['K2']:.4g}", f"{a['K3']:.4g}")
    c.print(at)


@main.command()
@_input_options
@click.option("--plot", "png", type=click.Path(dir_okay=False), default=None,
              help="Write feed and contour error against s as a PNG (needs feedopt[plot]).")
@click.option("--tracking-model", type=click.Choice(TRACKING_MODELS), default="response",
              show_default=True, help="Tracking-error model of the optimised case (as for run).")
@click.option("--contour-model", type=click.Choice(["series", "two-axis"]), default=None,
              help="Analytic contour model of the optimised case (as for run).")
@click.option("--json", "as_json", is_flag=True, help="Print the comparison as JSON on stdout.")
@click.option("-q", "--quiet", is_flag=True, help="Print nothing but errors (and --json output).")
def compare(input_path, machine_path, fmt, tcp, start_z_mm, ignore_words, initial_motion, png,
            tracking_model, contour_model, as_json, quiet):
    """Compare uniform fast, uniform slow and optimised feeds on the servo simulation.

    Uniform fast runs at the programmed feed (or the tangential limit), uniform slow at the
    largest single feed whose simulated contour error meets the limit (bisection), and
    optimised is what `feedopt run` writes.

    \b
    Example:
      feedopt compare samples/planar_corners.ngc -m configs/thesis-2axis.yaml --plot cmp.png
    """
    from .compare import compare as run_compare
    from .compare import plot
    from .io.reports import dumps
    from .pipeline import RunOptions

    try:
        res = run_compare(input_path, machine_path, RunOptions(fmt=fmt, tcp=tcp, tracking_model=tracking_model,
                                                                   contour_model=contour_model,
                                                                   start_z_mm=start_z_mm,
                                                                   ignore_words=ignore_words,
                                                                   initial_motion=initial_motion))
    except FeedoptError as exc:
        _fail(exc)
    plotted = plot(res, Path(png)) if png else None
    res.pop("_runs")
    if as_json:
        click.echo(dumps(res))
    if not quiet:
        from rich.table import Table

        t = Table(title=f"{res['input']} on {res['machine']} (simulated)")
        for col in ("case", "feed [mm/s]", "cycle [s]", "time [pu]", "contour [um]", "error [pu]",
                    "orientation [mrad]", "drive ratio", "free time", "within limits"):
            t.add_column(col, justify="right")
        for c in res["cases"]:
            if "cycle_time_s" not in c:
                t.add_row(c["case"], "-", "-", "-", "-", "-", "-", "-", "-", "no feed found")
                continue
            verdict = "yes" if c["ok"] else ("contour only" if c["contour_ok"] else "no")
            t.add_row(c["case"], "-" if c["feed_mm_s"] is None else f"{c['feed_mm_s']:.2f}",
                      f"{c['cycle_time_s']:.3f}", f"{c['time_per_unit']:.2f}",
                      f"{c['max_contour_position_mm'] * 1000:.2f}", f"{c['error_per_unit']:.2f}",
                      f"{c['max_contour_orientation_rad'] * 1000:.3f}", f"{c['max_drive_ratio']:.3f}",
                      f"{c['free_time_fraction'] * 100:.1f}%", verdict)
        _console().print(t)
        if png:
            _console().print(f"wrote {png}" if plotted else "no plot: install feedopt\\[plot] (matplotlib)")


@main.command()
@click.argument("directory", metavar="DIR", type=click.Path(file_okay=False))
@_machine_option
@click.option("-o", "--outdir", required=True, type=click.Path(file_okay=False),
              help="Output directory; it mirrors the tree below DIR.")
@click.option("-j", "--jobs", type=click.IntRange(min=1), default=None,
              help="Worker processes (default: the number of cores).")
@click.option("--glob", "pattern", default=None,
              help="Only files matching this pattern (relative to DIR, e.g. '*.ngc' or 'blades/**/*.apt'); "
                   "default: every file with a toolpath extension.")
@click.option("--machine-for", "machine_rules", multiple=True, metavar="GLOB=MACHINE",
              help="Files matching GLOB (relative path or name) use MACHINE instead of -m; repeatable, "
                   "first match wins.")
@click.option("--fail-fast", is_flag=True, help="Stop at the first file that fails or exceeds a limit.")
@click.option("--force", is_flag=True, help="Process files even when their outputs are up to date.")
@click.option("--dask-scheduler", "dask_address", default=None, metavar="ADDRESS",
              help="Run the files on this Dask distributed scheduler (needs feedopt[dask]).")
@click.option("--format", "fmt", type=_INPUT_FORMATS, default=None,
              help="Input format of every file (default: from each file's name or contents).")
@click.option("--tcp/--no-tcp", default=None,
              help="G-code input: X Y Z are the tooltip (TCP) or machine axes (default: detect).")
@_reader_options
@_run_options
@click.option("--json", "as_json", is_flag=True, help="Print the batch summary as JSON on stdout.")
@click.option("-q", "--quiet", is_flag=True, help="Print nothing but errors (and --json output).")
def batch(directory, machine_path, outdir, jobs, pattern, machine_rules, fail_fast, force, dask_address, as_json,
          quiet, **kw):
    """Run every toolpath below DIR, in parallel, and write OUTDIR/batch-summary.json.

    Each file is processed as by `feedopt run`, on its own: a failure or a crash is
    reported against its file and the others go on. Files whose outputs were made from
    the same input, machine and options are skipped (a content hash in each summary)
    unless --force. Exit code 1 if any file failed or exceeds a limit.

    \b
    Example:
      feedopt batch samples/ -m configs/thesis-5axis-ac.yaml -o out/ --jobs 2 \\
          --machine-for 'planar_*=configs/thesis-2axis.yaml'
    """
    import time

    from . import batch as B
    from .io.atomic import atomic_write_text
    from .io.reports import dumps

    opts = _make_run_options(**kw)
    t0 = time.perf_counter()
    try:
        files = B.discover(directory, pattern, exclude=[outdir])
        if not files:
            raise FeedoptError(f"{directory}: no toolpath files found"
                               + (f" matching {pattern!r}" if pattern else ""))
        rules = []
        for rule in machine_rules:
            glob_, sep, mfile = rule.partition("=")
            if not sep or not glob_ or not mfile:
                raise click.BadParameter(f"{rule!r} is not GLOB=MACHINE", param_hint="--machine-for")
            rules.append((glob_, mfile))
        for mfile in [machine_path] + [m for _, m in rules]:
            if not Path(mfile).is_file():
                raise FeedoptError(f"{mfile}: machine file not found")
        tasks = B.plan(files, directory, outdir, machine_path, opts, force, rules)
    except FeedoptError as exc:
        _fail(exc)
    n_jobs = jobs or os.cpu_count() or 1
    console = _console()
    show_bar = not quiet and sys.stderr.isatty()

    def status_line(row):
        figures = ""
        if row["cycle_time_s"] is not None:
            figures = f" {row['cycle_time_programmed_s']:.3f} s -> {row['cycle_time_s']:.3f} s"
        msg = f" {row['message']}" if row["message"] and row["status"] != B.SKIPPED else ""
        return f"{row['status']:>7} {row['file']}{figures}{msg}"

    progress = None
    if show_bar:
        from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

        progress = Progress(TextColumn("batch"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
                            console=console, transient=True)
        bar = progress.add_task("files", total=len(tasks))
        progress.start()

    def on_result(row):
        if progress is not None:
            progress.advance(bar)
            progress.console.print(status_line(row), markup=False, highlight=False)
        elif not quiet:
            click.echo(status_line(row), err=True)

    try:
        if dask_address:
            rows = B.run_dask(tasks, dask_address, on_result, fail_fast)
        else:
            rows = B.run_local(tasks, n_jobs, on_result, fail_fast)
    except FeedoptError as exc:
        _fail(exc)
    finally:
        if progress is not None:
            progress.stop()
    runtime = time.perf_counter() - t0
    stamp = kw.get("stamp", False)
    summary = B.summarize(rows, directory, machine_path, outdir, opts, stamp=stamp,
                          extra={"jobs": n_jobs, "runtime_s": runtime} if stamp else None)
    try:
        Path(outdir).mkdir(parents=True, exist_ok=True)
        atomic_write_text(Path(outdir) / B.SUMMARY_NAME, dumps(summary) + "\n")
    except OSError as exc:
        _fail(FeedoptError(f"cannot write {Path(outdir) / B.SUMMARY_NAME}: {exc.strerror or exc}"))
    if as_json:
        click.echo(dumps({**summary, "jobs": n_jobs, "runtime_s": runtime}))
    if not quiet:
        _print_batch_table(summary, runtime, n_jobs)
    if not summary["ok"]:
        sys.exit(1)


def _print_batch_table(summary: dict, runtime_s: float, jobs: int) -> None:
    from rich.table import Table

    def num(v, fmt):
        return "-" if v is None else format(v, fmt)

    table = Table(title=f"feedopt batch: {summary['totals']['files']} file(s), {jobs} job(s), {runtime_s:.1f} s")
    for col, just in (("file", "left"), ("blocks", "right"), ("cycle time s", "right"), ("saving", "right"),
                      ("contour um", "right"), ("orient mrad", "right"), ("drive", "right"), ("free", "right"),
                      ("status", "left")):
        table.add_column(col, justify=just)
    for r in summary["files"]:
        times = ("-" if r["cycle_time_s"] is None
                 else f"{r['cycle_time_programmed_s']:.3f} -> {r['cycle_time_s']:.3f}")
        # no saving against the tangential feed limit where nothing was programmed
        saving = ("-" if r["saving"] is None or r.get("cycle_time_reference") == "tangential_limit"
                  else f"{r['saving'] * 100:.1f}%")
        cpos = None if r["max_contour_position_mm"] is None else r["max_contour_position_mm"] * 1000
        cori = None if r["max_contour_orientation_rad"] is None else r["max_contour_orientation_rad"] * 1000
        status = r["status"] + (f": {r['message']}" if r["status"] not in ("ok", "skipped") and r["message"] else "")
        table.add_row(r["file"], num(r["blocks"], "d"), times, saving, num(cpos, ".2f"), num(cori, ".3f"),
                      num(r["max_drive_ratio"], ".3f"),
                      "-" if r.get("free_time_fraction") is None else f"{r['free_time_fraction'] * 100:.1f}%",
                      status)
    _console().print(table)
    t = summary["totals"]
    _console().print(f"{t['ok']} ok, {t['skipped']} skipped, {t['limit']} over a limit, {t['error']} failed, "
                     f"{t['crashed']} crashed, {t['not run']} not run; wrote {summary['outdir']}/batch-summary.json")


@main.command()
@click.argument("machine_file", metavar="MACHINE", type=click.Path(dir_okay=False), required=False,
                envvar="FEEDOPT_MACHINE")
@click.option("--json", "as_json", is_flag=True, help="Print the machine as JSON on stdout.")
@click.option("-q", "--quiet", is_flag=True, help="Print nothing but errors (and --json output).")
def validate(machine_file, as_json, quiet):
    """Check a machine file and show what feedopt reads from it (exit 1 when invalid).

    MACHINE defaults to the environment variable FEEDOPT_MACHINE.

    \b
    Example:
      feedopt validate configs/thesis-5axis-ac.yaml
    """
    import math

    from .io.reports import dumps
    from .machine import load_machine

    if machine_file is None:
        raise click.UsageError("give MACHINE (or set FEEDOPT_MACHINE)")
    try:
        m = load_machine(machine_file)
    except FeedoptError as exc:
        _fail(exc)
    axes = []
    for a in m.axes:
        axes.append({"name": a.name, "unit": a.unit, "vmax": a.limits.vmax, "amax": a.limits.amax,
                     "jmax": a.limits.jmax, "K1": a.K[0], "K2": a.K[1], "K3": a.K[2],
                     "model": "closed loop" if a.num is not None else "K1..K3 only",
                     "bandwidth_rad_s": a.bandwidth_rad_s,
                     "travel": None if a.travel is None else
                     [math.degrees(v) if a.rotary else v for v in a.travel]})
    info = {"machine": str(machine_file), "name": m.name, "kinematics": m.kinematics.kind,
            "servo_period_s": m.servo_period_s, "axes": axes,
            "tangential": {"vmax": m.tangential.vmax, "amax": m.tangential.amax, "jmax": m.tangential.jmax},
            "contour": {"position_mm": m.contour_position_mm, "orientation_rad": m.contour_orientation_rad,
                        "model": m.contour_model},
            "valid": True}
    if m.kinematics.chain is not None:
        info["chain"] = m.kinematics.chain.describe()
    if as_json:
        click.echo(dumps(info))
    if quiet:
        return
    from rich.table import Table

    c = _console()
    c.print(f"{machine_file}: valid. {m.name}, {m.kinematics.kind}, servo period "
            f"{m.servo_period_s * 1000:g} ms; contour limits {m.contour_position_mm * 1000:g} um"
            + (f", {m.contour_orientation_rad * 1000:g} mrad" if math.isfinite(m.contour_orientation_rad) else "")
            + f" ({m.contour_model} model)")
    for line in info.get("chain", ()):
        c.print(f"  {line}", markup=False)
    t = Table()
    for col in ("axis", "vmax", "amax", "jmax", "K1 s", "K2 s^2", "K3 s^3", "bandwidth rad/s", "model"):
        t.add_column(col, justify="left" if col in ("axis", "model") else "right")
    for a in axes:
        t.add_row(f"{a['name']} [{a['unit']}]", f"{a['vmax']:g}", f"{a['amax']:g}", f"{a['jmax']:g}",
                  f"{a['K1']:.4e}", f"{a['K2']:.4e}", f"{a['K3']:.4e}",
                  "-" if a["bandwidth_rad_s"] is None else f"{a['bandwidth_rad_s']:.2f}", a["model"])
    c.print(t)


def _axis_list(text: str | None) -> list[str] | None:
    """``--axes X,Y`` -> ["X", "Y"] (None when not given)."""
    if text is None:
        return None
    axes = [a.strip().upper() for a in text.replace(" ", ",").split(",") if a.strip()]
    if not axes:
        raise click.BadParameter("expected axis names such as X,Y", param_hint="--axes")
    return axes


@main.command()
@click.argument("log_path", metavar="LOG", type=click.Path(dir_okay=False))
@_machine_option
@click.option("-o", "--output", type=click.Path(dir_okay=False), default=None,
              help="Write the machine file with the identified model to this YAML file.")
@click.option("--axes", default=None, help="Axes to identify, e.g. X,Y (default: every machine axis "
              "with columns in LOG).")
@click.option("--time-column", default="t", show_default=True, help="Name of the time column [s].")
@click.option("--ref-suffix", default="_ref", show_default=True,
              help="Suffix of the reference (commanded) position columns: X_ref, ...")
@click.option("--act-suffix", default="_act", show_default=True,
              help="Suffix of the actual (measured) position columns: X_act, ...")
@click.option("--rotary-unit", type=click.Choice(["deg", "rad"]), default="deg", show_default=True,
              help="Unit of rotary-axis columns (linear axes are in mm).")
@click.option("--window", type=click.IntRange(min=3), default=None,
              help="Savitzky-Golay window for the reference derivatives [samples, odd] (default: ~10 ms).")
@click.option("--model", type=click.Choice(["series", "tf", "both"]), default="both", show_default=True,
              help="What --output gains per axis: tracking K1..K3 (series), the fitted closed loop "
                   "G(s) (tf, K1..K3 then from its series), or both.")
@click.option("--tf-order", type=click.IntRange(1, 8), default=3, show_default=True,
              help="Number of poles of the fitted closed loop G(s).")
@click.option("--json", "as_json", is_flag=True, help="Print the identified figures as JSON on stdout.")
@click.option("-q", "--quiet", is_flag=True, help="Print nothing but errors (and --json output).")
def identify(log_path, machine_path, output, axes, time_column, ref_suffix, act_suffix, rotary_unit, window,
             model, tf_order, as_json, quiet):
    """Identify each axis's tracking coefficients K1..K3 and closed loop G(s) from a servo log.

    LOG is a CSV whose header names a time column [s] and, per axis, its reference and actual
    position (X_ref, X_act, ...; mm, rotary axes in degrees), sampled uniformly from rest, e.g.
    while running the program `feedopt excite` writes. K1..K3 are fitted by least squares on
    the tracking error, G(s) (unit static gain) by Steiglitz-McBride iterations; both are
    compared with the machine file's own model. With -o the machine file is written again with
    `tracking` and/or `closed_loop` added to each identified axis.

    \b
    Example:
      feedopt excite -m configs/thesis-5axis-ac.yaml -o excite.nc --csv excite.csv
      feedopt identify log.csv -m configs/thesis-5axis-ac.yaml -o identified.yaml
    """
    from .errors import InputError
    from .identify import identified_machine_yaml, identify_axes, read_log, report
    from .io.atomic import atomic_write_text
    from .io.reports import dumps
    from .machine import load_machine, parse_machine

    try:
        machine = load_machine(machine_path)
        wanted = _axis_list(axes)
        for a in wanted or ():
            if a not in machine.axis_names:
                raise FeedoptError(f"--axes: {a} is not an axis of {machine.name} "
                                   f"({', '.join(machine.axis_names)})")
        rotary = [a.name for a in machine.axes if a.rotary]
        log = read_log(log_path, wanted or machine.axis_names, time_column, ref_suffix, act_suffix,
                       rotary, rotary_unit, require_all=wanted is not None)
        results = identify_axes(log, machine, window, tf_order)
        if output:
            text = identified_machine_yaml(Path(machine_path).read_text(encoding="utf-8"), results, model,
                                           log_path, machine_path)
            try:
                parse_machine(text, output)
            except InputError as exc:
                raise FeedoptError(f"the identified model does not make a valid machine file ({exc.message}); "
                                   "nothing written: try --model series or another --tf-order") from None
            try:
                atomic_write_text(output, text)
            except OSError as exc:
                raise FeedoptError(f"{output}: cannot write: {exc.strerror or exc}") from None
    except FeedoptError as exc:
        _fail(exc)
    rep = report(log, results, machine, output)
    _warn(rep["warnings"], quiet)
    if as_json:
        click.echo(dumps(rep))
    if quiet:
        return
    from rich.table import Table

    c = _console()
    c.print(f"[bold]{log_path}[/]: {rep['samples']} samples at {rep['sample_period_s'] * 1000:.4g} ms, "
            f"machine {machine.name}")
    t = Table(title="tracking series e = K1 r' + K2 r'' + K3 r''': identified, its 95% "
              "confidence interval, and 'file': Maclaurin of the machine file's G(s)")
    for col in ("axis", "K1 \\[s]", "K2 \\[s^2]", "K3 \\[s^3]", "R^2", "RMS resid.", "cond."):
        t.add_column(col, justify="right")
    for name, a in rep["axes"].items():
        rms = f"{a['rms_residual'] * 1000:.3g} {'um' if a['unit'] == 'mm' else 'mrad'}"
        t.add_row(name, *(f"{k:.4g}" for k in a["K"]), f"{a['r2']:.4f}", rms, f"{a['condition']:.3g}")
        t.add_row("± 95%", *(f"{ci:.2g}" for ci in a["ci95"]), "", "", "")
        if a["model_K"] is not None:
            t.add_row(f"{name} file", *(f"{k:.4g}" for k in a["model_K"]), "", "", "")
    c.print(t)
    ft = Table(title="closed loop G(s) fitted with G(0) = 1; |ΔG/G|: largest deviation from the machine "
               "file's G up to its bandwidth")
    for col in ("axis", "poles \\[rad/s]", "bandwidth \\[rad/s]", "RMS resid.", "R^2 (e)", "|ΔG/G|"):
        ft.add_column(col, justify="right")
    for name, a in rep["axes"].items():
        tf = a["transfer_function"]
        if tf is None:
            ft.add_row(name, "-", "-", "-", "-", "-")
            continue
        pl = ", ".join(f"{re:.4g}" + (f"{im:+.3g}j" if abs(im) > 1e-9 else "") for re, im in tf["poles"])
        rms = f"{tf['rms_residual'] * 1000:.3g} {'um' if a['unit'] == 'mm' else 'mrad'}"
        match = "-" if tf["model_match"] is None else f"{tf['model_match']:.2%}"
        ft.add_row(name, pl, f"{tf['bandwidth_rad_s']:.1f}", rms, f"{tf['r2']:.5f}", match)
    c.print(ft)
    if output:
        c.print(f"wrote {output} (model: {model})")


def _start_positions(text: str | None) -> dict:
    """``--start X=0,Z=-50`` -> {"X": 0.0, "Z": -50.0} (NC units)."""
    out = {}
    if not text:
        return out
    for item in text.replace(" ", ",").split(","):
        if not item.strip():
            continue
        name, sep, value = item.partition("=")
        try:
            out[name.strip().upper()] = float(value)
        except ValueError:
            raise click.BadParameter(f"{item!r}: expected AXIS=VALUE, e.g. X=0,Z=-50", param_hint="--start") from None
        if not sep:
            raise click.BadParameter(f"{item!r}: expected AXIS=VALUE, e.g. X=0,Z=-50", param_hint="--start")
    return out


@main.command()
@_machine_option
@click.option("-o", "--output", required=True, type=click.Path(dir_okay=False),
              help="The excitation NC program to write.")
@click.option("--axes", default=None, help="Axes to excite, in order, e.g. X,Y (default: all).")
@click.option("--duration-s", type=click.FloatRange(min=0, min_open=True), default=10.0, show_default=True,
              help="Length of each axis's sweep [s].")
@click.option("--f-min-hz", type=click.FloatRange(min=0, min_open=True), default=0.5, show_default=True,
              help="Lowest sweep frequency [Hz].")
@click.option("--f-max-hz", type=click.FloatRange(min=0, min_open=True), default=None,
              help="Highest sweep frequency [Hz] (default: 1.5 x the axis's -3 dB bandwidth, at most a "
                   "tenth of the block rate; 50 Hz without a model).")
@click.option("--amplitude-mm", type=click.FloatRange(min=0, min_open=True), default=5.0, show_default=True,
              help="Largest excursion of linear axes from the start [mm].")
@click.option("--amplitude-deg", type=click.FloatRange(min=0, min_open=True), default=10.0, show_default=True,
              help="Largest excursion of rotary axes from the start [deg].")
@click.option("--start", default=None, help="Start (and hold) position, e.g. X=0,Y=0,Z=-50 [mm, deg] "
              "(default: 0 for every axis).")
@click.option("--block-period-s", type=click.FloatRange(min=0, min_open=True), default=0.002, show_default=True,
              help="Duration of each G93 block [s].")
@click.option("--limit-fraction", type=click.FloatRange(min=0, max=1, min_open=True), default=0.8,
              show_default=True, help="Fraction of the velocity, acceleration and jerk limits to use.")
@click.option("--axis-precision", type=click.IntRange(3, 9), default=6, show_default=True,
              help="Decimals of the axis words.")
@click.option("--csv", "csv_path", type=click.Path(dir_okay=False), default=None,
              help="Also write the reference trajectory (t, <axis>_ref; mm, deg) at the block period.")
@click.option("--json", "as_json", is_flag=True, help="Print the sweeps as JSON on stdout.")
@click.option("-q", "--quiet", is_flag=True, help="Print nothing but errors (and --json output).")
def excite(machine_path, output, axes, duration_s, f_min_hz, f_max_hz, amplitude_mm, amplitude_deg, start,
           block_period_s, limit_fraction, axis_precision, csv_path, as_json, quiet):
    """Write an excitation program to log for `feedopt identify`: one sweep per axis.

    Each axis in turn runs a logarithmic chirp from --f-min-hz to --f-max-hz with smooth start
    and stop, its amplitude following the frequency so that velocity, acceleration and jerk
    stay within --limit-fraction of the machine file's limits (and inside its travel); the
    other axes hold the start position. The program is G93 inverse-time G1 blocks of
    --block-period-s each (rotary words in degrees); its header says what to log. Check the
    start position and travel before running it.

    \b
    Example:
      feedopt excite -m configs/thesis-5axis-ac.yaml -o excite.nc --axes X,Y --start X=0,Y=0
    """
    import math

    from .identify import excitation, excitation_csv, excitation_program
    from .io.atomic import atomic_write_text
    from .io.reports import dumps
    from .machine import load_machine

    try:
        machine = load_machine(machine_path)
        wanted = _axis_list(axes)
        pos = _start_positions(start)
        for a in pos:
            if a in machine.axis_names and machine.axis(a).rotary:
                pos[a] = math.radians(pos[a])
        exc = excitation(machine, wanted, duration_s, f_min_hz, f_max_hz, amplitude_mm, amplitude_deg, pos,
                         block_period_s, limit_fraction, axis_precision)
        program = excitation_program(exc, machine, machine_path)
        table = excitation_csv(exc) if csv_path else None
        try:
            if table is not None:
                atomic_write_text(csv_path, table)
            atomic_write_text(output, program)
        except OSError as exc_:
            raise FeedoptError(f"cannot write: {exc_.strerror or exc_} ({exc_.filename})") from None
    except FeedoptError as exc_:
        _fail(exc_)
    sweeps = []
    for s in exc.sweeps:
        rot = machine.axis(s.axis).rotary
        sweeps.append({"axis": s.axis, "t_start_s": s.t_start_s, "t_end_s": s.t_end_s, "f_min_hz": s.f_min_hz,
                       "f_max_hz": s.f_max_hz, "amplitude": math.degrees(s.amplitude) if rot else s.amplitude,
                       "unit": "deg" if rot else "mm",
                       "peak_ratio": dict(zip(("velocity", "acceleration", "jerk"), s.peak_ratio))})
    blocks = sum(1 for ln in program.splitlines() if not ln.startswith("(") and " F" in ln)
    rep = {"machine": machine_path, "output": output, "csv": csv_path, "blocks": blocks,
           "duration_s": float(exc.t_s[-1]), "block_period_s": exc.block_period_s, "sweeps": sweeps,
           "warnings": list(exc.warnings)}
    _warn(rep["warnings"], quiet)
    if as_json:
        click.echo(dumps(rep))
    if quiet:
        return
    from rich.table import Table

    t = Table(title=f"excitation for {machine.name}: {rep['duration_s']:.2f} s, "
              f"{exc.block_period_s * 1000:g} ms blocks")
    for col in ("axis", "t \\[s]", "band \\[Hz]", "amplitude", "velocity", "acceleration", "jerk"):
        t.add_column(col, justify="right")
    for s in sweeps:
        pr = s["peak_ratio"]
        t.add_row(s["axis"], f"{s['t_start_s']:.2f}-{s['t_end_s']:.2f}", f"{s['f_min_hz']:.3g}-{s['f_max_hz']:.3g}",
                  f"{s['amplitude']:.4g} {s['unit']}", f"{pr['velocity']:.0%}", f"{pr['acceleration']:.0%}",
                  f"{pr['jerk']:.0%}")
    c = _console()
    c.print(t)
    c.print(f"wrote {output}" + (f" and {csv_path}" if csv_path else "")
            + "; check the start position and travel before running it")
