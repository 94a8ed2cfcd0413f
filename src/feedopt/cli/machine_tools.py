"""``feedopt validate``, ``feedopt identify`` and ``feedopt excite``: the machine file and its servo model.
"""
from __future__ import annotations

from pathlib import Path

import click

from ..errors import FeedoptError
from .common import _column, _emit, _fail, _machine_option, _out, _table, _write


@click.command()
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

    from ..machine import load_machine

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
                     "Kvff": a.Kvff, "Kaff": a.Kaff,
                     "bandwidth_rad_s": a.bandwidth_rad_s,
                     "travel": None if a.travel is None else
                     [math.degrees(v) if a.rotary else v for v in a.travel]})
    info = {"machine": str(machine_file), "name": m.name, "kinematics": m.kinematics.kind,
            "servo_period_s": m.servo_period_s, "axes": axes,
            "tangential": {"vmax": m.tangential.vmax, "amax": m.tangential.amax, "jmax": m.tangential.jmax},
            "contour": {"position_mm": m.contour_position_mm, "orientation_rad": m.contour_orientation_rad,
                        "model": m.contour_model},
            "warnings": list(m.warnings), "valid": True}
    if m.kinematics.chain is not None:
        info["chain"] = m.kinematics.chain.describe()
    if not _emit(info, m.warnings, quiet, as_json):
        return
    c = _out()
    c.print(f"{machine_file}: valid. {m.name}, {m.kinematics.kind}, servo period "
            f"{m.servo_period_s * 1000:g} ms; contour limits {m.contour_position_mm * 1000:g} um"
            + (f", {m.contour_orientation_rad * 1000:g} mrad" if math.isfinite(m.contour_orientation_rad) else "")
            + f" ({m.contour_model} model)")
    for line in info.get("chain", ()):
        c.print(f"  {line}", markup=False)
    from rich.markup import escape

    # two tables, so that each fits 80 columns: the drive limits, and the servo model
    t = _table("drive limits (rotary axes in rad)")
    _column(t, "axis\n[unit]", numeric=False)
    for col in ("vmax\n[unit/s]", "amax\n[unit/s^2]", "jmax\n[unit/s^3]"):
        _column(t, col)
    _column(t, "travel\n[mm, deg]", numeric=False)
    for a in axes:
        travel = "-" if a["travel"] is None else f"{a['travel'][0]:g} .. {a['travel'][1]:g}"
        t.add_row(escape(f"{a['name']} [{a['unit']}]"), f"{a['vmax']:g}", f"{a['amax']:g}", f"{a['jmax']:g}", travel)
    c.print(t)
    t = _table("servo model: tracking series K1..K3 and closed-loop bandwidth")
    _column(t, "axis", numeric=False)
    _column(t, "model", numeric=False)
    ff = any(a["Kvff"] or a["Kaff"] for a in axes)  # feed-forward columns only where there is some
    for col in ("K1\n[s]", "K2\n[s^2]", "K3\n[s^3]", "bandwidth\n[rad/s]") \
            + (("Kvff\n[u s/unit]", "Kaff\n[u s^2/unit]") if ff else ()):
        _column(t, col)
    for a in axes:
        t.add_row(a["name"], a["model"], f"{a['K1']:.4g}", f"{a['K2']:.4g}", f"{a['K3']:.4g}",
                  "-" if a["bandwidth_rad_s"] is None else f"{a['bandwidth_rad_s']:.2f}",
                  *((f"{a['Kvff']:.4g}", f"{a['Kaff']:.4g}") if ff else ()))
    if ff:
        c.print("(Kvff, Kaff: velocity and acceleration feed-forward, drive command u per unit of "
                "commanded velocity and acceleration)")
    c.print(t)


def _axis_list(text: str | None) -> list[str] | None:
    """``--axes X,Y`` -> ["X", "Y"] (None when not given)."""
    if text is None:
        return None
    axes = [a.strip().upper() for a in text.replace(" ", ",").split(",") if a.strip()]
    if not axes:
        raise click.BadParameter("expected axis names such as X,Y", param_hint="--axes")
    return axes


@click.command()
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
    from ..errors import InputError
    from ..identify import identified_machine_yaml, identify_axes, read_log, report
    from ..machine import load_machine, parse_machine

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
            _write(output, text)
    except FeedoptError as exc:
        _fail(exc)
    rep = report(log, results, machine, output)
    if not _emit(rep, rep["warnings"], quiet, as_json):
        return

    c = _out()
    c.print(f"[bold]{log_path}[/]: {rep['samples']} samples at {rep['sample_period_s'] * 1000:.4g} ms, "
            f"machine {machine.name}")
    # (headers on two lines, name and unit, so that both tables fit 80 columns)
    t = _table("tracking series e = K1 r' + K2 r'' + K3 r''': identified, its 95% "
               "confidence interval, and 'file': Maclaurin of the machine file's G(s)")
    _column(t, "axis", numeric=False)
    for col in ("K1\n[s]", "K2\n[s^2]", "K3\n[s^3]", "R^2\n[-]", "RMS resid.\n[um, mrad]", "cond.\n[-]"):
        _column(t, col)
    for name, a in rep["axes"].items():
        rms = f"{a['rms_residual'] * 1000:.3g} {'um' if a['unit'] == 'mm' else 'mrad'}"
        t.add_row(name, *(f"{k:.4g}" for k in a["K"]), f"{a['r2']:.4f}", rms, f"{a['condition']:.3g}")
        t.add_row("± 95%", *(f"{ci:.2g}" for ci in a["ci95"]), "", "", "")
        if a["model_K"] is not None:
            t.add_row(f"{name} file", *(f"{k:.4g}" for k in a["model_K"]), "", "", "")
    c.print(t)
    ft = _table("closed loop G(s) fitted with G(0) = 1; |ΔG/G|: largest deviation from the machine "
                "file's G up to its bandwidth")
    _column(ft, "axis", numeric=False)
    _column(ft, "poles\n[rad/s]", numeric=False)
    for col in ("bandwidth\n[rad/s]", "RMS resid.\n[um, mrad]", "R^2 (e)\n[-]", "|ΔG/G|\n[%]"):
        _column(ft, col)
    for name, a in rep["axes"].items():
        tf = a["transfer_function"]
        if tf is None:
            ft.add_row(name, "-", "-", "-", "-", "-")
            continue
        pl = ", ".join(f"{re:.4g}" + (f"{im:+.3g}j" if abs(im) > 1e-9 else "") for re, im in tf["poles"])
        rms = f"{tf['rms_residual'] * 1000:.3g} {'um' if a['unit'] == 'mm' else 'mrad'}"
        match = "-" if tf["model_match"] is None else f"{tf['model_match'] * 100:.2f}"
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


@click.command()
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

    from ..excitation import excitation, excitation_csv, excitation_program
    from ..machine import load_machine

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
        if table is not None:
            _write(csv_path, table)
        _write(output, program)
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
    if not _emit(rep, rep["warnings"], quiet, as_json):
        return
    t = _table(f"excitation for {machine.name}: {rep['duration_s']:.2f} s, "
               f"{exc.block_period_s * 1000:g} ms blocks")
    for col in ("axis", "t\n[s]", "band\n[Hz]", "amplitude\n[mm, deg]", "velocity\n[% limit]",
                "acceleration\n[% limit]", "jerk\n[% limit]"):
        _column(t, col)
    for s in sweeps:
        pr = s["peak_ratio"]
        t.add_row(s["axis"], f"{s['t_start_s']:.2f}-{s['t_end_s']:.2f}", f"{s['f_min_hz']:.3g}-{s['f_max_hz']:.3g}",
                  f"{s['amplitude']:.4g} {s['unit']}", f"{pr['velocity'] * 100:.0f}",
                  f"{pr['acceleration'] * 100:.0f}", f"{pr['jerk'] * 100:.0f}")
    c = _out()
    c.print(t)
    c.print(f"wrote {output}" + (f" and {csv_path}" if csv_path else "")
            + "; check the start position and travel before running it")
