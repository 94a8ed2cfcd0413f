"""``feedopt batch``: every toolpath below a directory, with a line per file and a table.
"""
from __future__ import annotations

import os
import sys
from pathlib import Path

import click

from ..errors import FeedoptError
from .common import (_INPUT_FORMATS, _column, _console, _fail, _machine_option, _make_run_options, _out,
                     _reader_options, _run_options, _stderr_is_terminal, _table, ellipsize_middle)


@click.command()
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
@click.option("--keep-stale", is_flag=True,
              help="Keep the outputs of an earlier run beside a file that now fails (default: remove "
                   "them, so that no program is left that no longer matches its input).")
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
def batch(directory, machine_path, outdir, jobs, pattern, machine_rules, fail_fast, force, keep_stale, dask_address,
          as_json, quiet, **kw):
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

    from .. import batch as B
    from ..io.atomic import atomic_write_text
    from ..io.reports import dumps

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
        tasks = B.plan(files, directory, outdir, machine_path, opts, force, rules, keep_stale)
    except FeedoptError as exc:
        _fail(exc)
    n_jobs = jobs or os.cpu_count() or 1
    console = _console()
    show_bar = not quiet and _stderr_is_terminal()

    def status_line(row):
        figures = ""
        if row["cycle_time_s"] is not None:
            figures = f" {row['cycle_time_programmed_s']:.3f} s -> {row['cycle_time_s']:.3f} s"
        msg = f" {row['message']}" if row["message"] and row["status"] != B.SKIPPED else ""
        return f"{row['status']:>7} {row['file']}{figures}{msg}"

    progress = None
    in_flight: list[str] = []
    if show_bar:
        from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

        progress = Progress(TextColumn("batch"), BarColumn(bar_width=20), MofNCompleteColumn(),
                            TimeElapsedColumn(), TextColumn("{task.description}"), console=console,
                            transient=True)
        bar = progress.add_task("", total=len(tasks))
        progress.start()

    def flight_text() -> str:
        # the files the workers are on now, cut to the terminal's width
        room = max(10, console.width - 45)
        text = "running " + ", ".join(in_flight) if in_flight else ""
        return text if len(text) <= room else text[: room - 1] + "…"

    def on_start(task):
        if progress is not None:
            in_flight.append(task.rel)
            progress.update(bar, description=flight_text())
            progress.refresh()

    def on_result(row):
        if progress is not None:
            if row["file"] in in_flight:
                in_flight.remove(row["file"])
            progress.update(bar, advance=1, description=flight_text())
            progress.console.print(status_line(row), markup=False, highlight=False)
            progress.refresh()
        elif not quiet:
            click.echo(status_line(row), err=True)

    try:
        if dask_address:
            rows = B.run_dask(tasks, dask_address, on_result, fail_fast)
        else:
            rows = B.run_local(tasks, n_jobs, on_result, fail_fast, on_start=on_start)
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
    elif not quiet:
        _print_batch_table(summary, runtime, n_jobs)
    if not summary["ok"]:
        sys.exit(1)


def _print_batch_table(summary: dict, runtime_s: float, jobs: int) -> None:
    def num(v, fmt):
        return "-" if v is None else format(v, fmt)

    cells = []
    for r in summary["files"]:
        times = ("-" if r["cycle_time_s"] is None
                 else f"{r['cycle_time_programmed_s']:.3f} -> {r['cycle_time_s']:.3f}")
        # no saving against the tangential feed limit where nothing was programmed
        saving = ("-" if r["saving"] is None or r.get("cycle_time_reference") == "tangential_limit"
                  else f"{r['saving'] * 100:.1f}")
        cpos = None if r["max_contour_position_mm"] is None else r["max_contour_position_mm"] * 1000
        cori = None if r["max_contour_orientation_rad"] is None else r["max_contour_orientation_rad"] * 1000
        status = r["status"]
        cells.append([r["file"], num(r["blocks"], "d"), times, saving, num(cpos, ".2f"), num(cori, ".3f"),
                      num(r["max_drive_ratio"], ".3f"),
                      "-" if r.get("free_time_fraction") is None else f"{r['free_time_fraction'] * 100:.1f}",
                      status])
    headers = ("file", "blocks", "cycle time\n[s]", "saving\n[%]", "contour\n[um]", "orient.\n[mrad]",
               "drive\n[-]", "free\n[%]", "status")
    out = _out()
    # Numbers keep their width (headers are two lines: name, unit); the status wraps; the file
    # names get what is left, cut in the middle where they must be; where two spaces between
    # columns leave a name too little room, one space does.
    numeric = [max([len(c[k]) for c in cells] + [max(map(len, headers[k].split("\n")))]) for k in range(1, 8)]
    status_min = max([len(c[8]) for c in cells] + [6])
    longest = max(len(c[0]) for c in cells)
    room2 = out.width - sum(numeric) - status_min - 2 * 8
    gap = 2 if room2 >= min(longest, 16) else 1
    room = out.width - sum(numeric) - status_min - gap * 8
    names = ellipsize_middle([c[0] for c in cells], max(room, 8))
    table = _table(f"feedopt batch: {summary['totals']['files']} file(s), {jobs} job(s), {runtime_s:.1f} s",
                   gap=gap)
    file_width = max(map(len, names))
    _column(table, "file", numeric=False, no_wrap=True, min_width=file_width)
    for k in range(1, 8):
        _column(table, headers[k], min_width=numeric[k - 1])
    _column(table, "status", numeric=False,
            min_width=max(status_min, out.width - sum(numeric) - gap * 8 - file_width))
    for name, c in zip(names, cells):
        table.add_row(name, *c[1:])
    out.print(table)
    # what went wrong, one paragraph per file under the table (it would not fit in a cell)
    for r in summary["files"]:
        if r["status"] not in ("ok", "skipped") and r["message"]:
            out.print(f"{r['file']}: {r['status']}: {r['message']}", markup=False)
    t = summary["totals"]
    out.print(f"{t['ok']} ok, {t['skipped']} skipped, {t['limit']} over a limit, {t['error']} failed, "
              f"{t['crashed']} crashed, {t['not run']} not run; wrote {summary['outdir']}/batch-summary.json",
              markup=False)
