"""Batch runs: every toolpath below a directory, in parallel worker processes or on a Dask
cluster, each file on its own (one failure or crash never stops or spoils the others).
"""
from __future__ import annotations

import concurrent.futures as cf
import fnmatch
import json
import multiprocessing
import os
import time
import traceback
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Callable, Iterable

from . import __version__
from .errors import FeedoptError, InputError

#: extensions batch picks up without --glob (those whose format is unambiguous)
BATCH_EXTENSIONS = (".csv", ".apt", ".cl", ".cls", ".cldata", ".aptsource", ".ngc", ".nc", ".gcode",
                    ".tap", ".cnc", ".mpf", ".iso", ".gc")
SUMMARY_NAME = "batch-summary.json"
#: fault injection for the test suite: a worker given a file of this name dies abruptly
_CRASH_ENV = "FEEDOPT_TEST_CRASH_FILE"

OK, LIMIT, ERROR, CRASHED, SKIPPED, NOT_RUN = "ok", "limit", "error", "crashed", "skipped", "not run"


@dataclass(frozen=True)
class Task:
    """One file of a batch: where it is, where its outputs go, and how to run it."""

    input: str
    rel: str
    outdir: str
    stem: str
    machine: str
    opts: object
    force: bool = False
    keep_stale: bool = False


def discover(root: str | Path, pattern: str | None = None, exclude: Iterable[Path] = ()) -> list[Path]:
    """Supported toolpath files below ``root``, sorted; ``pattern`` (a glob on the path
    relative to root, e.g. ``*.ngc`` or ``blades/**/*.apt``) replaces the extension filter."""
    root = Path(root)
    if not root.is_dir():
        raise InputError(str(root), None, "not a directory")
    skip = [Path(e).resolve() for e in exclude]
    found = []
    for dirpath, dirnames, filenames in os.walk(root):
        d = Path(dirpath)
        # never descend into the output directory (its .nc files would be read as inputs)
        dirnames[:] = sorted(n for n in dirnames if not n.startswith(".")
                             and not any((d / n).resolve() == s for s in skip))
        for name in filenames:
            p = d / name
            rel = p.relative_to(root).as_posix()
            if name.startswith("."):
                continue
            if pattern is not None:
                if fnmatch.fnmatch(rel, pattern) or fnmatch.fnmatch(name, pattern):
                    found.append(p)
            elif p.suffix.lower() in BATCH_EXTENSIONS:
                found.append(p)
    return sorted(found, key=lambda p: p.relative_to(root).as_posix())


def machine_for(rel: str, default: str | Path, rules: Iterable[tuple[str, str]] = ()) -> str:
    """The machine file of a file (path relative to the batch root): the first rule whose
    glob matches the path or the file name, else the default."""
    name = rel.rsplit("/", 1)[-1]
    for pattern, machine in rules:
        if fnmatch.fnmatch(rel, pattern) or fnmatch.fnmatch(name, pattern):
            return str(machine)
    return str(default)


def plan(files: list[Path], root: str | Path, outdir: str | Path, machine: str | Path, opts,
         force: bool = False, rules: Iterable[tuple[str, str]] = (), keep_stale: bool = False) -> list[Task]:
    """Tasks for the files: outputs mirror the directory tree under ``outdir``; inputs that
    share a stem in one directory (part.csv, part.ngc) get the extension in theirs; ``rules``
    (glob, machine file) pick another machine for the files they match; ``keep_stale`` keeps
    the outputs of an earlier run beside a file that now fails."""
    root, outdir = Path(root), Path(outdir)
    rules = list(rules)
    by_dir: dict[tuple[Path, str], int] = {}
    for p in files:
        key = (p.parent, p.stem)
        by_dir[key] = by_dir.get(key, 0) + 1
    tasks = []
    for p in files:
        rel = p.relative_to(root)
        stem = p.stem if by_dir[(p.parent, p.stem)] == 1 else f"{p.stem}_{p.suffix.lstrip('.').lower()}"
        tasks.append(Task(str(p), rel.as_posix(), str(outdir / rel.parent), stem,
                          machine_for(rel.as_posix(), machine, rules), opts, force, keep_stale))
    return tasks


#: what a run (and a verify) writes for a stem: a failed file must not keep older ones
OUTPUT_SUFFIXES = (".nc", ".blocks.csv", ".summary.json", ".traj.csv", ".verify.json")


def settle_stale(task: Task, row: dict) -> dict:
    """A file that failed (error or crash) loses the outputs an earlier run left for it, so that
    nobody picks up a program that no longer matches its input; with ``keep_stale`` they stay
    and the row says so. Runs in the parent process (a crashed worker cannot clean up)."""
    if row["status"] not in (ERROR, CRASHED):
        return row
    old = [p for p in (Path(task.outdir) / f"{task.stem}{suf}" for suf in OUTPUT_SUFFIXES) if p.is_file()]
    if not old:
        return row
    notes = []
    if task.keep_stale:
        notes.append("the outputs of an earlier run are still there (--keep-stale): "
                     + ", ".join(p.name for p in old))
        action = "kept"
    else:
        gone, stuck = [], []
        for p in old:
            try:
                p.unlink()
                gone.append(p.name)
            except FileNotFoundError:
                pass
            except OSError as exc:
                stuck.append(f"{p}: {exc.strerror or exc}")
        if gone:
            notes.append("removed the outputs of an earlier run: " + ", ".join(gone))
        if stuck:
            notes.append("cannot remove the outputs of an earlier run: " + "; ".join(stuck))
        action = "removed" if not stuck else "left"
    message = "; ".join(([row["message"]] if row["message"] else []) + notes)
    return dict(row, message=message, stale_outputs={"action": action, "files": [p.name for p in old]})


def _row(task: Task, status: str, summary: dict | None = None, message: str = "",
         runtime_s: float | None = None) -> dict:
    row = {"file": task.rel, "machine": task.machine, "status": status, "message": message, "outputs": None,
           "blocks": None, "cycle_time_programmed_s": None, "cycle_time_s": None, "saving": None,
           "cycle_time_reference": None,
           "max_contour_position_mm": None, "max_contour_orientation_rad": None,
           "max_drive_ratio": None, "free_time_fraction": None, "verified": None, "content_hash": None,
           "stale_outputs": None, "runtime_s": runtime_s}
    if summary:
        ver = summary.get("verified") or {}
        row.update(outputs=summary.get("outputs"), blocks=summary.get("blocks"),
                   cycle_time_programmed_s=summary.get("cycle_time_programmed_s"),
                   cycle_time_s=summary.get("cycle_time_s"), saving=summary.get("saving"),
                   cycle_time_reference=summary.get("cycle_time_reference"),
                   content_hash=summary.get("content_hash"), verified=ver.get("ok") if ver else None)
        if ver:
            row.update(max_contour_position_mm=ver.get("max_contour_position_mm"),
                       max_contour_orientation_rad=ver.get("max_contour_orientation_rad"),
                       max_drive_ratio=ver.get("max_drive_ratio"),
                       free_time_fraction=ver.get("free_time_fraction"))
        else:
            pred = summary.get("predicted", {})
            row.update(max_contour_position_mm=pred.get("max_contour_position_mm"),
                       max_contour_orientation_rad=pred.get("max_contour_orientation_rad"))
    return row


def _up_to_date(task: Task, digest: str) -> dict | None:
    """The stored summary when the file was already processed with identical input,
    machine and options and all its outputs are still there."""
    p = Path(task.outdir) / f"{task.stem}.summary.json"
    try:
        summary = json.loads(p.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError):
        return None
    if not isinstance(summary, dict) or summary.get("content_hash") != digest:
        return None
    outputs = summary.get("outputs") or {}
    # the outputs stand beside their summary (their recorded paths may be relative to wherever
    # the batch was started)
    if not outputs or not all((p.parent / Path(v).name).is_file() for v in outputs.values()):
        return None
    return summary


def process(task: Task) -> dict:
    """Run one file; never raises: every outcome is a row (the worker entry point)."""
    from .pipeline import content_hash, run

    t0 = time.perf_counter()
    if os.environ.get(_CRASH_ENV) and Path(task.input).name == os.environ[_CRASH_ENV]:
        os._exit(70)
    try:
        digest = content_hash(task.input, task.machine, task.opts)
        if not task.force:
            done = _up_to_date(task, digest)
            if done is not None:
                status = SKIPPED if (done.get("verified") or {}).get("ok", True) else LIMIT
                msg = "up to date (same input, machine and options)" + (
                    "" if status == SKIPPED else "; its stored verification exceeds a limit")
                return _row(task, status, done, msg, time.perf_counter() - t0)
        summary = run(task.input, task.machine, task.outdir, task.opts, stem=task.stem)
    except FeedoptError as exc:
        return _row(task, ERROR, None, str(exc), time.perf_counter() - t0)
    except MemoryError:
        return _row(task, CRASHED, None, "out of memory", time.perf_counter() - t0)
    except Exception as exc:  # a bug: report it with its origin, keep the batch going
        where = traceback.extract_tb(exc.__traceback__)[-1]
        return _row(task, CRASHED, None, f"internal error {type(exc).__name__}: {exc} "
                    f"({Path(where.filename).name}:{where.lineno}); please report it",
                    time.perf_counter() - t0)
    ver = summary.get("verified")
    if ver is not None and not ver.get("ok", True):
        from .io.reports import exceeded_limits

        what = "; ".join(exceeded_limits(ver)) or "a limit"
        return _row(task, LIMIT, summary, f"the servo simulation exceeds {what} (see its summary.verified)",
                    time.perf_counter() - t0)
    return _row(task, OK, summary, "", time.perf_counter() - t0)


def failed(row: dict) -> bool:
    return row["status"] in (LIMIT, ERROR, CRASHED, NOT_RUN)


def _isolated(task: Task) -> dict:
    """Run a task alone in a fresh worker, so that a crash is pinned on its own file."""
    ctx = multiprocessing.get_context("spawn")
    with cf.ProcessPoolExecutor(max_workers=1, mp_context=ctx) as ex:
        try:
            return ex.submit(process, task).result()
        except cf.process.BrokenProcessPool:
            return _row(task, CRASHED, None, "the worker process died while processing this file")


def run_local(tasks: list[Task], jobs: int, on_result: Callable[[dict], None],
              fail_fast: bool = False, on_start: Callable[[Task], None] | None = None) -> list[dict]:
    """Run tasks in ``jobs`` worker processes (spawned: no state leaks between runs);
    ``on_start`` hears of each task as a worker takes it (what is in flight)."""
    started = on_start or (lambda task: None)
    rows: dict[str, dict] = {}
    by_rel = {t.rel: t for t in tasks}

    def take(row):
        row = settle_stale(by_rel[row["file"]], row)
        rows[row["file"]] = row
        on_result(row)

    if not tasks:
        return []
    from .workers import worker_env

    worker_env(jobs)
    ctx = multiprocessing.get_context("spawn")
    broken = False
    stop = False
    queue = list(tasks)
    width = max(1, min(jobs, len(tasks)))
    with cf.ProcessPoolExecutor(max_workers=width, mp_context=ctx) as ex:
        # at most one task per worker in flight: --fail-fast then stops everything not started
        running = {}
        while (queue or running) and not broken:
            while queue and len(running) < width and not stop:
                t = queue.pop(0)
                running[ex.submit(process, t)] = t
                started(t)
            if not running:
                break
            done, _ = cf.wait(running, return_when=cf.FIRST_COMPLETED)
            for fut in done:
                running.pop(fut)
                try:
                    row = fut.result()
                except cf.process.BrokenProcessPool:
                    broken = True
                    continue
                take(row)
                if fail_fast and failed(row):
                    stop = True
            if stop:
                queue.clear()
    left = [t for t in tasks if t.rel not in rows]
    if broken and not stop:
        # A worker died and took the pool with it: run what is left one file per worker,
        # so the crash is reported against its own file and every other file still runs.
        with cf.ThreadPoolExecutor(max_workers=max(1, jobs)) as tx:
            for row in tx.map(_isolated, left):
                take(row)
                if fail_fast and failed(row):
                    stop = True
                    break
        left = [t for t in tasks if t.rel not in rows]
    for t in left:
        take(_row(t, NOT_RUN, None, "not run (--fail-fast)"))
    return [rows[t.rel] for t in tasks]


def run_dask(tasks: list[Task], address: str, on_result: Callable[[dict], None],
             fail_fast: bool = False) -> list[dict]:
    """The same per-file tasks on a Dask distributed cluster (``feedopt[dask]``)."""
    try:
        from distributed import Client, as_completed
    except ImportError:
        raise FeedoptError("--dask-scheduler needs the dask extra: pip install 'feedopt[dask]'") from None
    rows: dict[str, dict] = {}
    try:
        client = Client(address, timeout="10s")
    except (OSError, TimeoutError) as exc:
        raise FeedoptError(f"cannot reach the Dask scheduler at {address}: {exc}") from None
    try:
        futs = client.map(process, tasks, pure=False, key=[f"feedopt-{i}-{t.rel}" for i, t in enumerate(tasks)])
        by_key = {f.key: t for f, t in zip(futs, tasks)}
        for fut in as_completed(futs):
            task = by_key[fut.key]
            try:
                row = fut.result()
            except Exception as exc:  # KilledWorker and friends: the worker died on this file
                row = _row(task, CRASHED, None, f"the Dask worker failed: {type(exc).__name__}: {exc}")
            row = settle_stale(task, row)
            rows[task.rel] = row
            on_result(row)
            if fail_fast and failed(row):
                for f in futs:
                    f.cancel()
                break
    finally:
        client.close()
    for t in tasks:
        if t.rel not in rows:
            rows[t.rel] = _row(t, NOT_RUN, None, "not run (--fail-fast)")
            on_result(rows[t.rel])
    return [rows[t.rel] for t in tasks]


def summarize(rows: list[dict], root: str, machine: str, outdir: str, opts, stamp: bool = False,
              extra: dict | None = None) -> dict:
    """The batch summary (rows in path order; no timings unless ``stamp``, so reruns of
    the same batch write the same bytes)."""
    from dataclasses import asdict

    def total(key):
        vals = [r[key] for r in rows if r[key] is not None and not failed(r)]
        return float(sum(vals)) if vals else 0.0

    files = []
    for r in rows:
        r = dict(r)
        if not stamp:
            r.pop("runtime_s", None)
        files.append(r)
    out = {
        "feedopt_version": __version__, "dir": str(root), "machine": str(machine), "outdir": str(outdir),
        "options": asdict(replace(opts)) if opts is not None else None,
        "files": files,
        "totals": {
            "files": len(rows),
            **{s: sum(r["status"] == s for r in rows) for s in (OK, SKIPPED, LIMIT, ERROR, CRASHED, NOT_RUN)},
            "cycle_time_programmed_s": total("cycle_time_programmed_s"),
            "cycle_time_s": total("cycle_time_s"),
        },
        "ok": not any(failed(r) for r in rows),
    }
    if extra:
        out.update(extra)
    return out
