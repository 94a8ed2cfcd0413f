"""``feedopt batch``: every toolpath below a directory, with a line per file and a table.
"""
from __future__ import annotations

import os
import sys
from pathlib import Path

import click

from ..errors import FeedoptError
from .common import (_INPUT_FORMATS, _console, _fail, _machine_option, _make_run_options, _reader_options,
                     _run_options)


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

