"""`run --jobs N`: the segments of one program in worker processes, the same files for any N."""
from pathlib import Path

import numpy as np
from click.testing import CliRunner

from feedopt.cli import main
from feedopt.machine import load_machine

ROOT = Path(__file__).resolve().parents[1]
AC = ROOT / "configs" / "thesis-5axis-ac.yaml"


def three_passes(path: Path) -> Path:
    """Three short 5-axis passes on a hub, each reached by rapids from a clearance height."""
    kin = load_machine(AC).kinematics
    g = ["%", "G21 G90 G94 G17"]
    for k in range(3):
        t = np.linspace(0.0, 12.0, 25)
        phi = t / 30.0 + k * 0.5
        P = np.c_[30 * np.cos(phi), 30 * np.sin(phi), 2.0 * np.sin(t / 5.0) + k]
        tilt = np.radians(15.0 + 5.0 * np.sin(t / 4.0))
        O = np.c_[np.sin(tilt) * np.cos(phi), np.sin(tilt) * np.sin(phi), np.cos(tilt)]
        q = kin.inverse(P, O).q

        def word(r):
            return (f"X{r[0]:.5f} Y{r[1]:.5f} Z{r[2]:.5f} A{np.degrees(r[3]):.5f} "
                    f"C{np.degrees(r[4]):.5f}")

        up = q[0].copy()
        up[2] += 5.0
        g += [f"G0 {word(up)}", f"G0 {word(q[0])}", "G1 F2400"] + [word(r) for r in q[1:]]
        up = q[-1].copy()
        up[2] += 5.0
        g.append(f"G0 {word(up)}")
    g += ["M30", "%"]
    path.write_text("\n".join(g) + "\n")
    return path


def test_jobs_write_the_same_files_as_one_process(tmp_path):
    src = three_passes(tmp_path / "passes.ngc")
    runner = CliRunner()
    outs = {}
    out = tmp_path / "out"  # (the summary names the files it wrote: the same directory)
    # (two and three processes: this one runs segments beside its workers, the shortest first;
    # auto, the default, takes the usable cores for a program of several segments)
    for jobs in (1, 2, 3, "auto"):
        r = runner.invoke(main, ["run", str(src), "-m", str(AC), "-o", str(out), "--jobs", str(jobs), "-q"])
        assert r.exit_code == 0, r.output
        outs[jobs] = {f.name: f.read_bytes() for f in sorted(out.iterdir())}
        for f in out.iterdir():
            f.unlink()
    assert set(outs[1]) == {"passes.nc", "passes.blocks.csv", "passes.summary.json"}
    assert outs[1] == outs[2] == outs[3] == outs["auto"]
    summary = outs[2]["passes.summary.json"].decode()
    assert '"spans": 3' in summary and '"jobs"' not in summary


def test_jobs_is_checked_and_documented():
    runner = CliRunner()
    for bad in ("0", "-2", "two", "1.5"):
        r = runner.invoke(main, ["run", "x.csv", "-m", str(AC), "-o", "o", "--jobs", bad])
        assert r.exit_code == 2 and "--jobs" in r.output and repr(bad) in r.output, (bad, r.output)
    r = runner.invoke(main, ["run", "--help"])
    assert "--jobs" in r.output and "auto" in r.output and "[default: auto]" in r.output


def test_auto_jobs_use_the_cores_where_something_runs_in_parallel(monkeypatch):
    # several segments, or one long enough for its sweep to run in parts: the usable cores,
    # at most AUTO_MAX_JOBS; one short segment: this process alone (no worker to start)
    from feedopt import workers as W

    monkeypatch.setattr(W, "usable_cores", lambda: 8)
    assert W.resolve_jobs("auto", 60, 1) == 1
    assert W.resolve_jobs("auto", W.AUTO_MIN_POINTS - 1, 1) == 1
    assert W.resolve_jobs("auto", W.AUTO_MIN_POINTS, 1) == W.AUTO_MAX_JOBS
    assert W.resolve_jobs("auto", 60, 3) == W.AUTO_MAX_JOBS
    monkeypatch.setattr(W, "usable_cores", lambda: 2)
    assert W.resolve_jobs("auto", 60, 3) == 2
    monkeypatch.setattr(W, "usable_cores", lambda: 1)
    assert W.resolve_jobs("auto", 10 ** 6, 50) == 1
    assert W.resolve_jobs(3, 60, 1) == 3 and W.resolve_jobs("2", 60, 1) == 2


def test_errors_cross_from_workers_intact():
    # a worker's error reaches the parent as the same one-line message (pickled across)
    import pickle

    from feedopt.errors import FeedoptError, InputError

    for e in (FeedoptError("no feasible feed near line 5"), InputError("a.ngc", 3, "bad word")):
        back = pickle.loads(pickle.dumps(e))
        assert type(back) is type(e) and str(back) == str(e)
    assert pickle.loads(pickle.dumps(InputError("a.ngc", None, "x"))).line is None


def test_blocks_planned_with_a_schedule_follow_the_guarantee_loop():
    # blocks are planned where each segment is scheduled and kept only where the guarantee
    # loop leaves the segment as it was: after its rounds (the planar sample takes several),
    # every segment's blocks last exactly its final duration and report its final feed
    from feedopt.pipeline import RunOptions, compute

    res = compute(ROOT / "samples" / "planar_corners.csv", ROOT / "configs" / "thesis-2axis.yaml", RunOptions())
    assert res.summary["verified"]["rounds"] > 0
    for sc, bl, rep in zip(res.schedules, res.blocks, res.reports):
        assert abs(bl.t_edges[-1] - bl.t_edges[0] - sc.duration_s) <= 1e-9 * sc.duration_s
        np.testing.assert_allclose(rep["feed_start"], sc.feed_at(bl.s_edges[:-1]) * 60, rtol=1e-12)


def test_a_failed_run_ends_its_workers_at_once():
    # `run --jobs` starts its workers before it imports feedopt; an input error then ends them
    # while they still import, instead of the exit waiting for the import to finish
    import signal
    import time

    from feedopt.workers import start_workers, stop_workers

    pool = start_workers(3)
    procs = list(pool._processes.values())
    assert len(procs) == 2
    stop_workers(pool, now=True)
    # (the pool's own thread may reap a worker first: its exit code then lands a moment later)
    deadline = time.monotonic() + 30
    while any(p.exitcode is None for p in procs) and time.monotonic() < deadline:
        for p in procs:
            p.join(timeout=0.1)
    # ended by a signal (a worker let finish its import and its task exits with 0)
    codes = [p.exitcode for p in procs]
    assert codes == [-signal.SIGTERM] * 2, codes
    assert start_workers(1) is None


def test_this_process_takes_the_longest_segment_left_after_its_first(monkeypatch):
    # the workers take the longest segments first; this process begins with the shortest (it
    # starts while they import) and then takes the longest left too, so that the last to
    # finish are short ones (taking the shortest every time left it idle at the end)
    import concurrent.futures as cf
    import threading
    import time
    from types import SimpleNamespace

    from feedopt import scheduling as S

    lengths = [5.0, 80.0, 1.0, 40.0, 20.0, 60.0, 10.0, 30.0]
    mine = []

    def fake(sg, machine, prog, lines, opts, simulate, bopts):
        if threading.current_thread() is threading.main_thread():
            mine.append(sg.path.length_mm)
        time.sleep(0.002 * sg.path.length_mm)
        return ("done", sg.path.length_mm)

    monkeypatch.setattr(S, "_schedule_one", fake)
    work = [(SimpleNamespace(path=SimpleNamespace(length_mm=L)), None, None) for L in lengths]
    with cf.ThreadPoolExecutor(1) as pool:
        out = S._schedule_parallel(work, None, None, False, 2, None, pool)
    assert out == [("done", L) for L in lengths]
    assert mine[0] == min(lengths)
    # after its first, each of this process's segments is the longest then left
    assert len(mine) >= 2 and mine[1:] == sorted(mine[1:], reverse=True) and mine[1] > mine[0]


def test_a_lent_worker_plans_the_blocks_of_a_segment_being_simulated(counted_workers):
    # one segment and two processes: while this one simulates it, the worker plans its blocks
    # from the feed alone; the blocks and their reports are those planned in one process
    import dataclasses

    from feedopt.pipeline import RunOptions, compute
    from feedopt.scheduling import _plan_ahead

    blade = ROOT / "samples" / "ac5_blade.csv"
    one = compute(blade, AC, RunOptions(jobs=1))
    pool, handed = counted_workers(2)
    two = compute(blade, AC, RunOptions(jobs=2), workers=pool)
    assert _plan_ahead in handed
    assert len(one.blocks) == len(two.blocks) == 1
    for f in dataclasses.fields(one.blocks[0]):
        assert np.array_equal(getattr(one.blocks[0], f.name), getattr(two.blocks[0], f.name)), f.name
    a, b = one.reports[0], two.reports[0]
    assert a.keys() == b.keys()
    for k in a:
        assert (a[k] == b[k]) if isinstance(a[k], dict) else np.array_equal(a[k], b[k], equal_nan=a[k].dtype.kind == "f"), k


def test_shared_slots_hand_arrays_and_an_object_over_and_leave_nothing(tmp_path, monkeypatch):
    # the files a simulation hands its chunks to workers through: what is put is read back
    # (read-only), a slot is taken until released, an object is read once per process and
    # kept, and closing removes every file; without room (or the file system) there are none
    import pickle

    from feedopt import workers

    monkeypatch.setattr(workers, "SHARED_DIR", str(tmp_path))
    slots = workers.SharedSlots(2, 1000)
    assert slots.ready and len(list(tmp_path.iterdir())) == 2
    a, b = np.arange(12.0).reshape(4, 3), np.arange(5, dtype=np.float32)
    k, desc = slots.put((a, b))
    ra, rb = workers.shared_arrays(desc)
    assert np.array_equal(ra, a) and np.array_equal(rb, b) and rb.dtype == np.float32
    assert not ra.flags.writeable
    assert slots.put((a,)) is not None and slots.put((a,)) is None          # two slots, both taken
    slots.release(k)
    assert slots.put((np.zeros(200),)) is None                              # 1600 bytes: too big
    k2, desc2 = slots.put((a + 1.0,))
    assert k2 == k and np.array_equal(workers.shared_arrays(desc2)[0], a + 1.0)
    ref = slots.put_object({"x": a})
    assert np.array_equal(workers.shared_object(ref)["x"], a)
    assert workers.shared_object(ref) is workers.shared_object(ref)          # read once, kept
    # (a descriptor is pickled into a task: it crosses as it is)
    assert pickle.loads(pickle.dumps(ref)) == ref
    slots.close()
    assert list(tmp_path.iterdir()) == [] and not slots.ready
    monkeypatch.setattr(workers, "SHARED_DIR", str(tmp_path / "missing"))
    none = workers.SharedSlots(2, 1000)
    assert not none.ready and none.put((a,)) is None and none.put_object(a) is None


def test_a_shared_object_crosses_to_a_task_as_its_file_or_whole(tmp_path, monkeypatch):
    import pickle

    from feedopt import workers

    monkeypatch.setattr(workers, "SHARED_DIR", str(tmp_path))
    big = {"path": np.arange(100_000.0)}
    slots = workers.SharedSlots(0, 0)                 # no slots: put_object still works
    ref = workers.Shared(big, slots.put_object(big))
    assert ref.obj is big                             # here: the object itself
    sent = pickle.dumps(ref)
    assert len(sent) < 1000                           # to a task: the file's descriptor alone
    there = pickle.loads(sent)
    assert np.array_equal(there.obj["path"], big["path"]) and there.obj is not big
    whole = pickle.loads(pickle.dumps(workers.Shared(big)))   # no file: the object itself
    assert np.array_equal(whole.obj["path"], big["path"])
    slots.close()
    assert list(tmp_path.iterdir()) == []
