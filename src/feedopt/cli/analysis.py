"""``feedopt inspect`` and ``feedopt compare``: facts about a toolpath, and the three-case comparison.
"""
from __future__ import annotations

from pathlib import Path

import click

from ..errors import FeedoptError
from .common import TRACKING_MODELS, _column, _fail, _input_options, _out, _table, _warn


@click.command()
@_input_options
@click.option("--json", "as_json", is_flag=True, help="Print one JSON object on stdout.")
@click.option("-q", "--quiet", is_flag=True, help="No warnings.")
def inspect(input_path, machine_path, fmt, tcp, start_z_mm, ignore_words, initial_motion, as_json, quiet):
    """Print path and machine facts: length, points, curvature, axis ranges, servo data.

    \b
    Example:
      feedopt inspect samples/ac5_blade.csv -m configs/thesis-5axis-ac.yaml --json
    """
    from ..pipeline import inspect_report, load

    try:
        tp, machine = load(input_path, machine_path, fmt=fmt, tcp=tcp, start_z_mm=start_z_mm,
                           ignore_words=ignore_words, initial_motion=initial_motion)
        rep = inspect_report(tp, machine)
    except FeedoptError as exc:
        _fail(exc)
    _warn(rep["warnings"], quiet)
    if as_json:
        from ..io.reports import dumps

        click.echo(dumps(rep))
        return
    c = _out()
    c.print(f"[bold]{rep['input']}[/] ({rep['format']}) on {rep['machine']} ({rep['kinematics']})")
    from rich.table import Table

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
    from rich.markup import escape

    at = _table("axes")
    _column(at, "axis\n[unit]", numeric=False)
    ff = any(a.get("Kvff") or a.get("Kaff") for a in rep["axes"].values())
    for col in ("min\n[unit]", "max\n[unit]", "bandwidth\n[rad/s]", "K1\n[s]", "K2\n[s^2]", "K3\n[s^3]") \
            + (("Kvff\n[u s/unit]", "Kaff\n[u s^2/unit]") if ff else ()):
        _column(at, col)
    for name, a in rep["axes"].items():
        r = rep["axis_ranges"][name]
        unit, lo, hi = ("deg", r["min_deg"], r["max_deg"]) if "min_deg" in r else ("mm", r["min_mm"], r["max_mm"])
        bw = "-" if a["bandwidth_rad_s"] is None else f"{a['bandwidth_rad_s']:.2f}"
        at.add_row(escape(f"{name} [{unit}]"), f"{lo:.3f}", f"{hi:.3f}", bw, f"{a['K1']:.4g}", f"{a['K2']:.4g}",
                   f"{a['K3']:.4g}", *((f"{a['Kvff']:.4g}", f"{a['Kaff']:.4g}") if ff else ()))
    c.print(at)


@click.command()
@_input_options
@click.option("--plot", "png", type=click.Path(dir_okay=False), default=None,
              help="Write feed and contour error against s as a PNG (needs feedopt[plot]).")
@click.option("--tracking-model", type=click.Choice(TRACKING_MODELS), default="response",
              show_default=True, help="Tracking-error model of the optimised case (as for run).")
@click.option("--contour-model", type=click.Choice(["series", "two-axis"]), default=None,
              help="Analytic contour model of the optimised case (as for run).")
@click.option("--json", "as_json", is_flag=True, help="Print the comparison as JSON on stdout.")
@click.option("-q", "--quiet", is_flag=True, help="Print nothing but errors (and --json output).")
def compare(input_path, machine_path, fmt, tcp, start_z_mm, ignore_words, initial_motion, png, tracking_model,
            contour_model, as_json, quiet):
    """Compare uniform fast, uniform slow and optimised feeds on the servo simulation.

    Uniform fast runs at the programmed feed (or the tangential limit), uniform slow at the
    largest single feed whose simulated contour error meets the limit (bisection), and
    optimised is what `feedopt run` writes.

    \b
    Example:
      feedopt compare samples/planar_corners.ngc -m configs/thesis-2axis.yaml --plot cmp.png
    """
    from ..compare import compare as run_compare
    from ..compare import plot
    from ..io.reports import dumps
    from ..pipeline import RunOptions

    try:
        res = run_compare(input_path, machine_path, RunOptions(fmt=fmt, tcp=tcp, tracking_model=tracking_model,
                                                                   contour_model=contour_model,
                                                                   start_z_mm=start_z_mm,
                                                                   ignore_words=ignore_words, initial_motion=initial_motion))
    except FeedoptError as exc:
        _fail(exc)
    plotted = plot(res, Path(png)) if png else None
    res.pop("_runs")
    if as_json:
        click.echo(dumps(res))
    elif not quiet:
        t = _table(f"{res['input']} on {res['machine']} (simulated)")
        _column(t, "case", numeric=False)
        for col in ("feed\n[mm/s]", "cycle\n[s]", "time\n[pu]", "contour\n[um]", "error\n[pu]",
                    "orient.\n[mrad]", "drive\n[-]", "free\n[%]"):
            _column(t, col)
        _column(t, "within\nlimits", numeric=False)
        for c in res["cases"]:
            if "cycle_time_s" not in c:
                t.add_row(c["case"], "-", "-", "-", "-", "-", "-", "-", "-", "no feed found")
                continue
            verdict = "yes" if c["ok"] else ("contour only" if c["contour_ok"] else "no")
            t.add_row(c["case"], "-" if c["feed_mm_s"] is None else f"{c['feed_mm_s']:.2f}",
                      f"{c['cycle_time_s']:.3f}", f"{c['time_per_unit']:.2f}",
                      f"{c['max_contour_position_mm'] * 1000:.2f}", f"{c['error_per_unit']:.2f}",
                      f"{c['max_contour_orientation_rad'] * 1000:.3f}", f"{c['max_drive_ratio']:.3f}",
                      f"{c['free_time_fraction'] * 100:.1f}", verdict)
        out = _out()
        out.print(t)
        out.print("within limits: yes = every simulated limit (contour, orientation, the drives' "
                  "velocity, acceleration and jerk within 1%); contour only = the contour limits "
                  "hold but a drive limit does not", markup=False)
        if png:
            _out().print(f"wrote {png}" if plotted else "no plot: install feedopt\\[plot] (matplotlib)")

