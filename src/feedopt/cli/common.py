"""Shared pieces of the ``feedopt`` commands: option decorators, the console, error and warning lines.

Errors a user can fix print one line and exit 1; usage errors exit 2 (click's convention).
"""
from __future__ import annotations

import os
import sys

import click

from ..errors import FeedoptError

#: machine.TRACKING_MODELS, spelled out so that --help imports nothing heavy
TRACKING_MODELS = ("response", "series", "maclaurin", "fitted")

_INPUT_FORMATS = click.Choice(["csv", "apt", "gcode"])


def _machine_option(f):
    return click.option("-m", "--machine", "machine_path", required=True, type=click.Path(dir_okay=False),
                        envvar="FEEDOPT_MACHINE", show_envvar=True, help="Machine file (YAML).")(f)


class JobsType(click.ParamType):
    """``--jobs``: a number of processes (at least 1) or ``auto``."""

    name = "N|auto"

    def get_metavar(self, param, ctx=None):
        return self.name  # (click would write it in capitals, which ``auto`` is not)

    def convert(self, value, param, ctx):
        text = str(value).strip().lower()
        if text == "auto":
            return "auto"
        try:
            n = int(text)
        except ValueError:
            self.fail(f"{value!r} is neither a number of processes nor 'auto'", param, ctx)
        if n < 1:
            self.fail(f"{value!r}: give at least 1 process (or 'auto')", param, ctx)
        return n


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
    from ..io.gcode import check_ignore_words

    try:
        return tuple(sorted(check_ignore_words(value)))
    except FeedoptError as exc:
        raise click.BadParameter(str(exc).replace("--ignore-word ", "", 1)) from None


def _parse_initial_motion(ctx, param, value):
    from ..io.gcode import check_initial_motion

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


def _width(stream) -> int | None:
    """Table width: $COLUMNS when set, the terminal's own on a terminal, else 160 (logs and pipes
    get tables whole)."""
    cols = os.environ.get("COLUMNS", "").strip()
    if cols.isdigit() and int(cols) > 0:
        return int(cols)
    try:
        tty = stream.isatty()
    except (AttributeError, ValueError):
        tty = False
    return None if tty else 160


def _console():
    """stderr: progress, warnings and errors (colour only on a terminal, rich's own detection)."""
    from rich.console import Console

    return Console(stderr=True, highlight=False, width=_width(sys.stderr))


def _out():
    """stdout: the command's result (tables, the run summary); with --json the JSON instead."""
    from rich.console import Console

    return Console(file=sys.stdout, highlight=False, width=_width(sys.stdout))


def _fail(exc: FeedoptError) -> None:
    click.echo(f"feedopt: error: {exc}", err=True)
    sys.exit(1)


def _warn(warnings, quiet: bool) -> None:
    if quiet:
        return
    for w in warnings:
        click.echo(f"feedopt: warning: {w}", err=True)


def _write(path, text: str) -> None:
    """Write one output atomically (io.atomic); an OS error becomes the one-line error that
    names the file."""
    from ..io.atomic import atomic_write_text

    try:
        atomic_write_text(path, text)
    except OSError as exc:
        raise FeedoptError(f"{path}: cannot write: {exc.strerror or exc}") from None


def _emit(result: dict, warnings, quiet: bool, as_json: bool) -> bool:
    """Warnings to stderr, and with --json the result to stdout; True when the command should
    go on to print its tables (neither --quiet nor --json)."""
    from ..io.reports import dumps

    _warn(warnings, quiet)
    if as_json:
        click.echo(dumps(result))
    return not (quiet or as_json)



_RUN_OPTIONS = [
    click.option("--schedule", type=click.Choice(["optimized", "constant"]), default="optimized",
                 show_default=True, help="Optimise the feed, or run each segment at constant feed."),
    click.option("--ignore-programmed-feed", is_flag=True, help="Do not cap the feed at the program's F/FEDRAT."),
    click.option("--knot-spacing", "knot_spacing_mm", type=click.FloatRange(min=0, min_open=True), default=None,
                 help="Control-point spacing of the feed spline [mm] (default: from path curvature and the tangential limits)."),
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
    from ..io.nc import NcOptions
    from ..pipeline import RunOptions

    return RunOptions(fmt=fmt, tcp=tcp, nc=NcOptions(axis_precision, feed_precision, line_numbers,
                                                     not no_header, not no_comments, program_end), **kw)



def _stderr_is_terminal() -> bool:
    """Progress displays only on a terminal (a log or a CI capture gets none)."""
    try:
        return sys.stderr.isatty()
    except (AttributeError, ValueError):
        return False


class _StageProgress:
    """The current stage of a long command on stderr (rich, transient), only on a terminal and
    not with -q; otherwise every method does nothing."""

    def __init__(self, quiet: bool, label: str):
        self.progress = None
        if quiet or not _stderr_is_terminal():
            return
        from rich.progress import BarColumn, Progress, SpinnerColumn, TextColumn, TimeElapsedColumn

        self.progress = Progress(SpinnerColumn(), TextColumn(label), TextColumn("{task.description}"),
                                 BarColumn(bar_width=20), TimeElapsedColumn(), console=_console(),
                                 transient=True)
        self.task = self.progress.add_task("starting", total=None)

    def stage(self, stage: str, done: int | None = None, total: int | None = None) -> None:
        if self.progress is None:
            return
        self.progress.update(self.task, description=stage, completed=done or 0, total=total)
        self.progress.refresh()

    def __enter__(self):
        if self.progress is None:
            return self
        from ..progress import listening

        self._listen = listening(self.stage)
        self._listen.__enter__()
        self.progress.start()
        return self

    def __exit__(self, *exc):
        if self.progress is not None:
            self.progress.stop()
            self._listen.__exit__(*exc)
        return False


def _table(title: str | None = None, gap: int = 2, **kw):
    """A compact rich table (no vertical rules, ``gap`` spaces between columns) so that result
    tables fit 80 columns."""
    from rich import box
    from rich.table import Table

    pad = dict(padding=(0, 1), collapse_padding=True) if gap == 2 else dict(padding=0)
    return Table(title=title, box=box.SIMPLE_HEAD, pad_edge=False, show_edge=False, **pad, **kw)


def _column(table, header: str, numeric: bool = True, **kw) -> None:
    """A column whose header is shown as written (units in brackets are not rich markup);
    numbers never wrap, text folds."""
    from rich.markup import escape

    if numeric:
        table.add_column(escape(header), justify="right", no_wrap=True, **kw)
    else:
        table.add_column(escape(header), justify="left", overflow="fold", **kw)


def ellipsize_middle(names: list[str], width: int) -> list[str]:
    """Names longer than ``width`` cut in the middle ("ac5_bl…de.csv"), keeping both ends;
    the split point moves until no two different names look alike after cutting (names that
    cannot be told apart within ``width`` stay whole)."""
    if width < 3 or all(len(n) <= width for n in names):
        return list(names)
    keep = width - 1
    # prefer a balanced cut, then ones that keep more of the end (the extension and a counter)
    for head in sorted(range(keep + 1), key=lambda h: (abs(h - keep // 2), -h)):
        tail = keep - head
        cut = [n if len(n) <= width else n[:head] + "…" + (n[len(n) - tail:] if tail else "") for n in names]
        seen: dict[str, str] = {}
        if all(seen.setdefault(c, n) == n for c, n in zip(cut, names)):
            return cut
    return list(names)
