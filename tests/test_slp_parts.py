"""A long segment's SLP sweep in parts: feasible, as fast as one sweep, the same feed on any
number of processes; and its check between grid points in pieces, the same on any number."""
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from feedopt import optimize as opt
from feedopt import slp
from feedopt.cli import main
from feedopt.io.csv import read_csv
from feedopt.machine import load_machine
from feedopt.pipeline import fit_segments
from feedopt.start import initial_feed, lift
from feedopt.workers import lend

ROOT = Path(__file__).resolve().parents[1]
AC = ROOT / "configs" / "thesis-5axis-ac.yaml"
HEMI = ROOT / "samples" / "ac5_hemisphere_head.csv"


@pytest.fixture(scope="module")
def hemisphere():
    """The hemisphere's problem (seven windows of the response model) and its lifted start."""
    m = load_machine(AC)
    seg = fit_segments(read_csv(HEMI), m)[0]
    prob = opt.setup(seg.path, m, np.inf, None, seg.c_start, False)
    return prob, lift(prob, initial_feed(prob))


def test_part_count_is_a_power_of_two_of_parts_of_enough_windows():
    assert [slp._part_count(n) for n in (1, 47, 48, 95, 96, 191, 192)] == [1, 1, 2, 2, 4, 4, 8]


def test_a_sweep_in_parts_is_feasible_and_as_fast_as_one_sweep(hemisphere, monkeypatch):
    prob, up = hemisphere
    one = slp.solve(prob, up, sweeps=1)
    assert "parts" not in prob.stats
    # seven windows would make four parts, but a loop memory spans 44 control points of this
    # fine grid: the buffers would leave the middle parts less than a window, so two parts
    monkeypatch.setattr(slp, "PART_WINDOWS", 1)
    prob.stats.clear()
    parts = slp.solve(prob, up, sweeps=1)
    assert prob.stats["parts"] == 2
    assert prob.max_ratio(parts) <= 1.0
    # the seams' buffers are optimised after the parts: nothing is left at the start's feed
    t_up, t_one, t_parts = (prob.time(c)[0] for c in (up, one, parts))
    assert t_parts <= t_one * (1 + 1e-4)
    assert t_up - t_parts >= 0.99 * (t_up - t_one) > 0.05 * t_up


def test_parts_on_workers_give_the_same_feed_as_in_this_process(hemisphere, monkeypatch, counted_workers):
    prob, up = hemisphere
    monkeypatch.setattr(slp, "PART_WINDOWS", 1)
    here = slp.solve(prob, up, sweeps=1)
    pool, handed = counted_workers(3)
    with lend(pool, 2):
        lent = slp.solve(prob, up, sweeps=1)
    assert handed.count(slp._solve_part) >= 1  # the last parts went to the two workers
    assert np.array_equal(here, lent)


def test_the_check_between_grid_points_on_workers_finds_what_this_process_finds(hemisphere, monkeypatch,
                                                                              counted_workers):
    from feedopt import refine

    prob, up = hemisphere
    coef = slp.solve(prob, up, sweeps=1)
    coef[coef.size // 3] *= 1.3  # a bump the grid sees only in part: peaks between its points
    monkeypatch.setattr(refine, "BETWEEN_PIECE", 200)
    here, seen_here = refine.between_grid_peaks(prob, coef)
    pool, handed = counted_workers(3)
    with lend(pool, 2):
        lent, seen_lent = refine.between_grid_peaks(prob, coef)
    assert handed.count(refine._between_task) >= 2
    assert not list(Path("/dev/shm").glob("feedopt-*"))   # (the shared path's file is gone)
    assert here.size > 0 and np.array_equal(here, lent)
    assert np.array_equal(seen_here.worst, seen_lent.worst)
    assert seen_here.entries.keys() == seen_lent.entries.keys()
    assert all(np.array_equal(seen_here.entries[k], seen_lent.entries[k]) for k in seen_here.entries
               if seen_here.entries[k] is not None)


def test_run_writes_the_same_files_for_any_jobs_when_one_segment_runs_in_parts(tmp_path, monkeypatch):
    from feedopt import refine

    monkeypatch.setattr(slp, "PART_WINDOWS", 1)
    monkeypatch.setattr(refine, "BETWEEN_PIECE", 500)  # (its check between grid points in pieces too)
    runner = CliRunner()
    outs = {}
    out = tmp_path / "out"
    for jobs in (1, 2):
        r = runner.invoke(main, ["run", str(HEMI), "-m", str(AC), "-o", str(out), "--jobs", str(jobs), "-q"])
        assert r.exit_code == 0, r.output
        outs[jobs] = {f.name: f.read_bytes() for f in sorted(out.iterdir())}
        for f in out.iterdir():
            f.unlink()
    assert outs[1] == outs[2]


def test_a_partial_sweep_runs_in_parts_and_moves_only_its_windows(hemisphere, monkeypatch, counted_workers):
    # a re-solve around a few marked control points (as the refinement's) in parts: only the
    # windows holding them move, it stays feasible, gains what a sweep of those windows in
    # order gains, and gives the same feed with the parts and seams on workers
    prob, up = hemisphere
    n = prob.n_coef
    only = np.zeros(n, dtype=bool)
    only[[n // 6, n // 2, 5 * n // 6]] = True
    in_order = slp.solve(prob, up, sweeps=1, only=only)
    monkeypatch.setattr(slp, "PARTIAL_PART_WINDOWS", 1)
    prob.stats.clear()
    parts = slp.solve(prob, up, sweeps=1, only=only)
    assert prob.stats["parts"] == 2
    window, overlap = 60, 20
    moved = np.zeros(n, dtype=bool)
    marked = [(lo, hi) for lo, hi in slp._windows(0, n, window, overlap) if only[lo:hi].any()]
    for lo, hi in marked:
        moved[lo:hi] = True
    cut, seams = slp._plan_parts(prob, up, 2, window, overlap, marked)
    # (cut between the marked windows: as many of them on either side as may be)
    assert all(any(a <= lo < b for lo, _ in marked) for a, b in cut)
    for a, b in cut + [(max(lo - overlap, 0), min(hi + overlap, n)) for lo, hi in seams]:
        for lo, hi in slp._windows(a, b, window, overlap):
            if only[lo:hi].any():
                moved[lo:hi] = True
    assert np.array_equal(parts[~moved], up[~moved]) and not np.array_equal(parts, up)
    assert prob.max_ratio(parts) <= 1.0
    t_up, t_order, t_parts = (prob.time(c)[0] for c in (up, in_order, parts))
    assert t_up - t_parts >= 0.9 * (t_up - t_order) > 0
    pool, handed = counted_workers(2)
    with lend(pool, 1):
        lent = slp.solve(prob, up, sweeps=1, only=only)
    assert handed.count(slp._solve_part) >= 1 and np.array_equal(lent, parts)
