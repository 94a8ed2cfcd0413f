"""The feasible start's evaluations in two halves (halves.py) against the whole grid's, and the
same with the second half in a lent worker."""
from pathlib import Path

import numpy as np
import pytest

import feedopt.halves as H
from feedopt.io import read_toolpath
from feedopt.machine import load_machine
from feedopt.optimize import setup
from feedopt.pipeline import fit_segments
from feedopt.start import initial_feed, velocity_cap
from feedopt.workers import lend

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def wound(tmp_path_factory):
    """A wound 5-axis pass of 3,000 CL points (benchmarks/paths.py's) and its feed problem
    at the programmed 50 mm/s, with the feasible start's graded feed."""
    t = np.arange(3000) * 0.5
    phi = t / 60.0
    r = 60.0 + 3.0 * np.sin(2 * np.pi * t / 37.0)
    P = np.c_[r * np.cos(phi), r * np.sin(phi), 0.4 * phi / (2 * np.pi) + 2.0 * np.sin(2 * np.pi * t / 53.0)]
    tilt = np.radians(20.0 + 10.0 * np.sin(2 * np.pi * t / 41.0))
    az = phi + np.radians(30.0 * np.sin(2 * np.pi * t / 97.0))
    O = np.c_[np.sin(tilt) * np.cos(az), np.sin(tilt) * np.sin(az), np.cos(tilt)]
    src = tmp_path_factory.mktemp("wound") / "wound.csv"
    src.write_text("x,y,z,i,j,k\n" + "\n".join(",".join(f"{v:.9f}" for v in row) for row in np.c_[P, O]) + "\n")
    machine = load_machine(ROOT / "configs" / "thesis-5axis-ac.yaml")
    seg = fit_segments(read_toolpath(src), machine)[0]
    prob = setup(seg.path, machine, 50.0, None, seg.c_start, True)
    return prob, initial_feed(prob)


@pytest.fixture
def cut_short(monkeypatch):
    # (the test path's grid is shorter than the grids halved in a run)
    monkeypatch.setattr(H, "HALVES_MIN_GRID", 5000)


def test_halves_are_the_whole_grid_within_their_bound(wound, cut_short):
    prob, coef = wound
    g_mid, w = H._split(prob)
    n = prob.geom.s.size
    # the warm-up: six loop memories at the top feed, a stretch of the first half
    assert 0 < w < g_mid < n - 1
    reach = prob.geom.s[g_mid] - prob.geom.s[w]
    assert reach >= H.WARMUP_MEMORIES * prob.memory_s * 50.0
    whole = prob.pointwise_worst(coef)
    with H.halved(prob) as worst:
        halves = worst(coef)
    # the first half is the whole grid's own evaluation up to its end; after it, no ratio is
    # lower than the exact one and none higher by more than the bound's raise and e^-30
    assert np.array_equal(halves[:g_mid + 1], whole[:g_mid + 1])
    d = halves[g_mid + 1:] - whole[g_mid + 1:]
    assert d.min() >= 0.0 and d.max() < 2 * H.WARMUP_BOUND
    # (a warm-up of one memory leaves up to e^-5 of the state: far more than the bound)
    H.WARMUP_MEMORIES, keep = 1.0, H.WARMUP_MEMORIES
    try:
        with H.halved(prob) as worst:
            assert np.abs(worst(coef) - whole).max() > 1000 * H.WARMUP_BOUND
    finally:
        H.WARMUP_MEMORIES = keep


def test_the_ladder_in_halves_gives_the_whole_grid_caps(wound, cut_short):
    prob, _ = wound
    whole = velocity_cap(prob)
    with H.halved(prob) as worst:
        halves = velocity_cap(prob, rung=worst.rung)
    # log-linear interpolation between rungs amplifies the e^-30 a little
    np.testing.assert_allclose(halves, whole, rtol=1e-9, atol=0.0)


def test_halves_are_the_same_with_the_second_in_a_worker(wound, cut_short, counted_workers):
    prob, coef = wound
    cs = prob.nonlocal_constraints
    with H.halved(prob) as worst:
        here = worst(coef), worst(0.9 * coef), worst.rung(cs)(20.0)
    pool, handed = counted_workers(2)
    with lend(pool, 1), H.halved(prob) as worst:
        there = worst(coef), worst(0.9 * coef), worst.rung(cs)(20.0)
    assert handed.count(H._second_half) == 2 and handed.count(H._second_half_rung) == 1
    for a, b in zip(here[:2], there[:2]):
        assert np.array_equal(a, b)
    for a, b in zip(here[2], there[2]):
        assert np.array_equal(a, b)


def test_a_short_grid_is_one_piece(wound):
    prob, coef = wound
    assert prob.geom.s.size < H.HALVES_MIN_GRID and H._split(prob) is None
    with H.halved(prob) as worst:
        assert worst.rung(prob.nonlocal_constraints) is None
        assert np.array_equal(worst(coef), prob.pointwise_worst(coef))


def test_a_part_from_its_entry_state_is_the_whole_grid_there(wound):
    # (what the second half relies on: a part of the grid that neither starts nor ends the
    # segment, run from the exact state at its start, is the whole grid's evaluation there)
    prob, coef = wound
    n = prob.geom.s.size
    a, b = n // 3, 2 * n // 3
    whole = prob.pointwise_worst(coef)
    x_a = prob.response_entry(coef, a)
    part = prob.part(a, b)
    np.testing.assert_allclose(part._worst_rows(coef, 0, b - a, x_a)[0], whole[a:b + 1], rtol=1e-12, atol=0.0)
    end = prob.part(a, n - 1)   # and one that ends it (the loops' tail after the stop)
    np.testing.assert_allclose(end._worst_rows(coef, 0, n - 1 - a, x_a)[0], whole[a:], rtol=1e-12, atol=0.0)
