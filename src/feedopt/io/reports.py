"""Writers of a run's files: the NC program, the per-block CSV, the summary JSON, the trajectory.

All text is rendered first; each file is then written atomically (temp file, rename).
"""
from __future__ import annotations

import io
import json
import math
from pathlib import Path

import numpy as np

from .. import __version__
from ..errors import FeedoptError
from .atomic import atomic_write_files
from .nc import format_program

BLOCK_COLUMNS = ("block,source_line,s_start_mm,s_end_mm,length_mm,time_s,feed_start_mm_min,"
                 "feed_min_mm_min,feed_max_mm_min,feed_end_mm_min,contour_position_um,"
                 "contour_orientation_mrad,axis_velocity_ratio,axis_acceleration_ratio,"
                 "axis_jerk_ratio,binding,segment,sim_contour_position_um,sim_contour_orientation_mrad")


def _opt(v: float) -> str:
    """A figure that may be missing (NaN: empty cell)."""
    return "" if v != v else f"{v:.4g}"


def blocks_csv(res) -> str:
    """One row per NC feed block, in program order."""
    return "".join(blocks_csv_parts(res))


#: a row of BLOCK_COLUMNS ("%.9g" % x is the conversion f"{x:.9g}" makes)
_BLOCK_ROW = "%d,%d,%.9g,%.9g,%.9g,%.9g,%.6g,%.6g,%.6g,%.6g,%.4g,%.4g,%.4g,%.4g,%.4g,%s,%d,%s,%s"


def blocks_csv_parts(res, rows: int = 4096):
    """:func:`blocks_csv` as pieces of ``rows`` rows (a long program's table is tens of
    megabytes of text; written piece by piece it never is in memory whole)."""
    out = [BLOCK_COLUMNS]
    n = 0
    s_off = 0.0
    for k, (bl, rep) in enumerate(zip(res.blocks, res.reports)):
        s0, s1 = bl.s_edges[:-1] + s_off, bl.s_edges[1:] + s_off
        nb = s0.size
        # Python floats format alike and far faster than numpy scalars
        cols = [range(n + 1, n + nb + 1), np.asarray(bl.lines).astype(int).tolist(), s0.tolist(), s1.tolist(),
                (s1 - s0).tolist(), np.diff(bl.t_edges).tolist()]
        cols += [np.asarray(rep[c]).tolist() for c in (
            "feed_start", "feed_min", "feed_max", "feed_end", "contour_position_um", "contour_orientation_mrad",
            "axis_velocity_ratio", "axis_acceleration_ratio", "axis_jerk_ratio", "binding")]
        cols += [[k + 1] * nb] + [[_opt(v) for v in np.asarray(rep[c]).tolist()]
                                  for c in ("sim_contour_position_um", "sim_contour_orientation_mrad")]
        n += nb
        out += [_BLOCK_ROW % row for row in zip(*cols)]
        while len(out) >= rows:
            yield "\n".join(out[:rows]) + "\n"
            del out[:rows]
        s_off += float(bl.s_edges[-1])
    if out:
        yield "\n".join(out) + "\n"


def trajectory_csv(res) -> str:
    """Servo-period samples of every segment back to back: t_s, s_mm, feed_mm_s, axes."""
    kin = res.machine.kinematics
    cols = ["t_s", "s_mm", "feed_mm_s"] + [f"{a.name}_{a.unit}" for a in res.machine.axes]
    parts = []
    t_off = s_off = 0.0
    for sc in res.schedules:
        law = sc.law
        path = sc.segment.path
        if getattr(sc, "rotary", False):
            # an orientation-only move: its law is in the tool-axis angle; the tip stands still
            q = sc.axes(law.s_mm)
            block = np.column_stack([law.t_s + t_off, np.full(law.t_s.size, s_off), np.zeros(law.t_s.size), q])
        else:
            q = kin.inverse(path.position(law.s_mm)[0], path.orientation(law.s_mm)[0],
                            c_start=sc.segment.c_start).q
            block = np.column_stack([law.t_s + t_off, law.s_mm + s_off, law.feed_mm_s, q])
        if parts:
            block = block[1:]  # the first sample repeats the previous segment's last
        parts.append(block)
        t_off += law.duration_s
        s_off += path.length_mm
    data = np.vstack(parts)
    buf = io.StringIO()
    buf.write(",".join(cols) + "\n")
    np.savetxt(buf, data, delimiter=",", fmt="%.17g")
    return buf.getvalue()


def _clean(x):
    if isinstance(x, float) and not math.isfinite(x):
        return None
    if isinstance(x, dict):
        return {k: _clean(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_clean(v) for v in x]
    if isinstance(x, np.generic):
        return _clean(x.item())
    return x


def dumps(obj) -> str:
    """JSON with NaN/inf as null (strict JSON for other tools)."""
    return json.dumps(_clean(obj), indent=2)


#: the servo simulation's drive-ratio limit (simulate.verify_schedules: max ratio <= 1.01)
DRIVE_RATIO_LIMIT = 1.01


def exceeded_limits(verified: dict) -> list[str]:
    """What the simulated schedule exceeds, each as "figure value > limit (+x%)"."""
    out = []

    def over(name, value, limit, unit, scale, digits):
        if limit is not None and value > limit * (1 + 1e-9):
            pct = f"+{(value / limit - 1) * 100:.1f}%" if limit > 0 else "limit 0"
            out.append(f"{name} {value * scale:.{digits}f} {unit} > {limit * scale:g} {unit} ({pct})")

    lim = verified.get("limits") or {}
    over("contour error", verified["max_contour_position_mm"], lim.get("contour_position_mm"), "um", 1e3, 2)
    over("orientation error", verified["max_contour_orientation_rad"], lim.get("contour_orientation_rad"),
         "mrad", 1e3, 4)
    over("drive ratio", verified["max_drive_ratio"], DRIVE_RATIO_LIMIT, "", 1.0, 3)
    over("end overshoot", verified["end_overshoot_mm"], verified.get("end_overshoot_limit_mm"), "um", 1e3, 2)
    return [" ".join(t.split()) for t in out]


def cycle_time_line(summary: dict) -> str:
    """The run's cycle time against its reference, saying where the reference comes from.

    ``cycle_time_programmed_s`` is the time at the programmed feed; moves without one count at
    the tangential feed limit. When nothing was programmed that reference ignores every axis
    and contour limit, so no saving or loss is stated against it.
    """
    t, ref = summary["cycle_time_s"], summary["cycle_time_programmed_s"]
    kind = summary.get("cycle_time_reference", "programmed_feed")
    after = f"{t:.3f} s {summary['schedule']}"
    if kind == "tangential_limit" or not ref > 0:
        return (f"cycle time {after} (no feed programmed; at the tangential feed limit, which ignores "
                f"the axis and contour limits, the path would take {ref:.3f} s)")
    where = ("at the programmed feed" if kind == "programmed_feed" else
             "at the programmed feed (the tangential feed limit where none is programmed)")
    change = (ref - t) / ref * 100
    verdict = f"saving {change:.1f}%" if change >= 0 else f"{-change:.1f}% longer than at the programmed feed"
    return f"cycle time {ref:.3f} s {where} -> {after} ({verdict})"


def _header_reference(summary: dict) -> str:
    kind = summary.get("cycle_time_reference", "programmed_feed")
    ref = summary["cycle_time_programmed_s"]
    if kind == "tangential_limit":
        return f"no feed programmed; at the tangential feed limit {ref:.3f} s"
    if kind == "programmed_feed":
        return f"programmed {ref:.3f} s"
    return f"programmed, else tangential feed limit: {ref:.3f} s"


def with_absolute_paths(summary: dict) -> dict:
    """The summary with ``input_abs`` and ``machine_abs`` after ``input`` and ``machine`` (the
    paths as given): ``feedopt verify`` then finds the files from any directory."""
    out = {}
    for key, value in summary.items():
        out[key] = value
        if key in ("input", "machine") and value is not None:
            out[f"{key}_abs"] = str(Path(value).resolve())
    return out


def verify_report_path(summary_path: str | Path) -> Path:
    """Where ``feedopt verify`` writes its report by default: ``part.summary.json`` ->
    ``part.verify.json`` beside it."""
    p = Path(summary_path)
    name = p.name
    stem = name[: -len(".summary.json")] if name.endswith(".summary.json") else p.stem
    return p.with_name(f"{stem}.verify.json")


def verify_report(summary: dict, summary_path: str | Path) -> dict:
    """The report of one ``feedopt verify``: which run it checked, on which machine, the figures."""
    p = Path(summary_path)
    ver = summary["verified"]
    return {"feedopt_version": __version__, "summary": str(p), "summary_abs": str(p.resolve()),
            "input": summary.get("input"), "input_abs": summary.get("input_abs"),
            "run_machine": summary.get("machine"), "run_machine_abs": summary.get("machine_abs"),
            "machine": ver.get("machine"), "machine_abs": ver.get("machine_abs"),
            "content_hash": summary.get("content_hash"), "ok": ver.get("ok"), "verified": ver}


def write_outputs(res, outdir: Path, stem: str, opts) -> dict:
    """Render and write the run's files; returns the summary with the output paths."""
    summary = with_absolute_paths(res.summary)
    tp, machine = res.toolpath, res.machine
    header = [f"feedopt {__version__}", f"machine: {machine.source} ({machine.name})",
              f"input: {tp.source}", f"predicted cycle time: {summary['cycle_time_s']:.3f} s (feed moves; "
              f"{_header_reference(summary)})",
              f"feed schedule: {summary['schedule']}; blocks {summary['blocks_cl']} CL -> {summary['blocks']}",
              f"feed mode: {'G93 inverse time' if res.inverse_time else 'G94 mm/min'}"
              + ("; coordinates: tooltip (TCP)" if res.tcp_out else "; coordinates: machine axes")]
    program = format_program(res.events, header, opts.nc, machine.kinematics.rotary_names, res.inverse_time,
                             inch=tp.units == "inch", tape_marks=getattr(tp, "tape_marks", (None, None)))
    files = {f"{stem}.nc": program, f"{stem}.blocks.csv": blocks_csv_parts(res)}
    if opts.trajectory:
        files[f"{stem}.traj.csv"] = trajectory_csv(res)
    summary["outputs"] = {k[len(stem) + 1:].replace(".csv", "").replace(".json", ""): str(outdir / k)
                          for k in list(files) + [f"{stem}.summary.json"]}
    written = dict(summary)
    if getattr(opts, "stamp", False):
        import datetime

        written["stamp_utc"] = datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds")
    else:
        # timings differ from run to run: without --stamp the files are reproducible
        written.pop("runtime_s", None)
    files[f"{stem}.summary.json"] = dumps(written) + "\n"
    try:
        outdir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise FeedoptError(f"cannot create output directory {outdir}: {exc.strerror}") from None
    atomic_write_files({outdir / name: text for name, text in files.items()})
    return summary
