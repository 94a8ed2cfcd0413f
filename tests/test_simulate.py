"""Servo simulation against analytic responses, the guarantee loop, and `feedopt verify`."""
import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from feedopt import servo
from feedopt.cli import main
from feedopt.feed import constant_feed_law
from feedopt.machine import load_machine
from feedopt.path import fit_path
from feedopt.pipeline import RunOptions, compute
from feedopt.verify import guarantee
from feedopt.closest import closest_points
from feedopt.loops import axis_response
from feedopt.simulate import simulate_segment

ROOT = Path(__file__).resolve().parents[1]
XY = ROOT / "configs" / "thesis-2axis.yaml"
AC = ROOT / "configs" / "thesis-5axis-ac.yaml"


def matched_xy():
    """The two-axis machine with Y given X's loop (matched axes)."""
    m = load_machine(XY)
    x = m.axis("X")
    return dataclasses.replace(m, axes=(x, dataclasses.replace(x, name="Y")))


@pytest.mark.parametrize("R,feed", [(5.0, 30.0), (10.0, 50.0), (2.0, 20.0)])
def test_circle_radial_error_matches_frequency_response(R, feed):
    # steady state on matched axes: the actual circle has radius R |G(j f/R)|
    m = matched_xy()
    th = np.linspace(0, 2 * np.pi * 3, 3 * 720 + 1)
    path = fit_path(np.c_[R * np.cos(th), R * np.sin(th), np.zeros_like(th)], tol_mm=None)
    law = constant_feed_law(path.length_mm, feed, 1e5, 1e7, m.servo_period_s)
    sim = simulate_segment(m, path, law, tail_s=0.0, keep_samples=True)
    assert sim.bin_samples == 1  # a 1 kHz servo: every sample is its own bin
    ax = m.axis("X")
    g = abs(servo.frequency_response(ax.num, ax.den, [feed / R])[0])
    expected = R * (1 - g)
    # the middle turn, after the slow pole (-6 rad/s) has settled
    t_mid = law.duration_s / 2
    sel = np.abs(sim.t_s - t_mid) < (np.pi * R / feed)
    radial = R - np.linalg.norm(m.kinematics.forward(sim.q_act[sel])[0][:, :2], axis=1)
    assert np.abs(radial).max() == pytest.approx(abs(expected), rel=0.02)
    assert sim.contour_mm[sel].max() == pytest.approx(abs(expected), rel=0.02)


def test_axis_response_step_settles_and_matches_lsim():
    from scipy import signal

    m = load_machine(XY)
    dt = m.servo_period_s
    t = np.arange(0, 2.0, dt)
    r = np.minimum(t * 10.0, 5.0)[:, None].repeat(2, axis=1)
    y = axis_response(m, r, dt)
    ax = m.axis("X")
    _, y_ref, _ = signal.lsim((ax.num, ax.den), r[:, 0], t, interp=False)
    assert np.abs(y[:, 0] - y_ref).max() < 1e-6
    assert y[-1, 0] == pytest.approx(5.0, abs=1e-3)


def test_closest_points_on_a_circle():
    path = fit_path(np.c_[10 * np.cos(np.linspace(0, 3, 200)), 10 * np.sin(np.linspace(0, 3, 200)), np.zeros(200)],
                    tol_mm=None)
    rng = np.random.default_rng(0)
    ang = rng.uniform(0.2, 2.8, 500)
    rad = 10 + rng.uniform(-0.05, 0.05, 500)
    X = np.c_[rad * np.cos(ang), rad * np.sin(ang), np.zeros(500)]
    s = closest_points(path, X)
    assert np.abs(s - 10 * ang).max() < 1e-6


def test_closest_points_from_a_neighbours_point_on_a_circle():
    # the samples near a chunk's largest error start Newton's method from their bin's probe
    # (its closest point moved along as the command moved): two steps reach the analytic point
    from feedopt.closest import Reference, closest_points_near

    path = fit_path(np.c_[10 * np.cos(np.linspace(0, 3, 200)), 10 * np.sin(np.linspace(0, 3, 200)), np.zeros(200)],
                    tol_mm=None)
    ref = Reference(path, 0.0, path.length_mm, five_axis=False)
    rng = np.random.default_rng(1)
    ang = rng.uniform(0.2, 2.8, 500)
    rad = 10 + rng.uniform(-0.05, 0.05, 500)
    X = np.c_[rad * np.cos(ang), rad * np.sin(ang), np.zeros(500)]
    # a neighbour 0.2 ms away at 100 mm/s lies 20 um further along
    start = 10 * ang + rng.uniform(-0.02, 0.02, 500)
    s = closest_points_near(ref, X, 10 * ang, np.full(500, 0.5), start=start)
    scanned = closest_points_near(ref, X, 10 * ang, np.full(500, 0.5))
    assert np.abs(s - 10 * ang).max() < 1e-6
    assert np.abs(s - scanned).max() < 1e-9


def test_guarantee_loop_tightens_an_optimistic_model():
    # the optimizer believes a third of the true tracking coefficients; the loops stay true
    from feedopt.refine import optimize_segment

    res = compute(ROOT / "samples" / "planar_corners.csv", XY, RunOptions(verify=False))
    true_machine = res.machine
    optimistic = dataclasses.replace(true_machine, axes=tuple(
        dataclasses.replace(a, K=tuple(k / 3.0 for k in a.K)) for a in true_machine.axes))
    for sc in res.schedules:
        feed, sc.problem = optimize_segment(sc.segment.path, optimistic, programmed_feed=False)
        sc.set_feed(feed)
    out, _ = guarantee(true_machine, res.schedules, 6)
    assert out["rounds"] >= 1
    assert out["ok"], out
    assert out["max_contour_position_mm"] <= 0.020 and out["max_drive_ratio"] <= 1.01
    assert out["tightened"] >= 1


def test_verify_command(tmp_path):
    r = CliRunner().invoke(main, ["run", str(ROOT / "samples" / "planar_corners.csv"), "-m", str(XY),
                                  "-o", str(tmp_path), "-q"])
    assert r.exit_code == 0, r.output
    summ = tmp_path / "planar_corners.summary.json"
    written = json.loads(summ.read_text())["verified"]
    r = CliRunner().invoke(main, ["verify", str(summ), "--json", "-q", "--update-summary"])
    assert r.exit_code == 0, r.output
    ver = json.loads(r.stdout)
    assert ver["ok"] and ver["max_contour_position_mm"] <= 0.020
    # verify simulates the schedule the program was written from (the guarantee loop's)
    assert ver["max_contour_position_mm"] == pytest.approx(written["max_contour_position_mm"], rel=1e-9)
    assert ver["max_drive_ratio"] == pytest.approx(written["max_drive_ratio"], rel=1e-9)
    assert json.loads(summ.read_text())["verified"]["max_drive_ratio"] == ver["max_drive_ratio"]
    # a stricter machine than the one it was made for: exit 1
    strict = tmp_path / "strict.yaml"
    strict.write_text(XY.read_text().replace("position_mm: 0.020", "position_mm: 0.002"))
    r = CliRunner().invoke(main, ["verify", str(summ), "-m", str(strict), "-q"])
    assert r.exit_code == 1
    r = CliRunner().invoke(main, ["verify", str(tmp_path / "nope.json")])
    assert r.exit_code == 1 and "no such summary" in r.output
    # an input edited since the run: its summary no longer describes it
    src = tmp_path / "part.csv"
    src.write_text((ROOT / "samples" / "planar_corners.csv").read_text())
    assert CliRunner().invoke(main, ["run", str(src), "-m", str(XY), "-o", str(tmp_path), "-q",
                                     "--no-verify"]).exit_code == 0
    src.write_text(src.read_text() + "\n")
    r = CliRunner().invoke(main, ["verify", str(tmp_path / "part.summary.json"), "-q"])
    assert r.exit_code == 1 and "changed since" in r.output


def test_closest_orientation_between_table_samples():
    # the tool axis turns 0.8 rad per mm: a table step of 0.02 mm is 16 mrad, so the
    # closest reference axis has to be found between the table's samples
    from feedopt.closest import closest_orientation

    s = np.linspace(0.0, 2.0, 201)
    th = 0.3 + 0.8 * s
    P = np.c_[s, np.zeros_like(s), np.zeros_like(s)]
    O = np.c_[np.sin(th), np.zeros_like(th), np.cos(th)]
    path = fit_path(P, O, tol_mm=None)
    rng = np.random.default_rng(3)
    s_at = rng.uniform(0.2, 1.8, 500)
    th_at = 0.3 + 0.8 * s_at
    off = rng.uniform(1e-4, 3e-3, s_at.size)  # tilted out of the plane of motion by `off`
    O_act = np.c_[np.sin(th_at) * np.cos(off), np.sin(off), np.cos(th_at) * np.cos(off)]
    ang = closest_orientation(path, O_act)
    np.testing.assert_allclose(ang, off, rtol=1e-4, atol=2e-7)


def test_orientation_overshoot_past_the_end_is_not_contour_error():
    # past the final tool axis, turning on by `over` is end overshoot; tilting out of the
    # plane of the turn by `off` stays contour error (as for the tooltip past the end point)
    from feedopt.closest import closest_orientation

    s = np.linspace(0.0, 2.0, 201)
    th = 0.3 + 0.8 * s
    path = fit_path(np.c_[s, 0 * s, 0 * s], np.c_[np.sin(th), 0 * th, np.cos(th)], tol_mm=None)
    over = np.array([2e-4, 1e-3, 3e-3])
    off = np.array([0.0, 5e-4, 1e-4])
    th_end = th[-1] + over
    O = np.c_[np.sin(th_end) * np.cos(off), np.sin(off), np.cos(th_end) * np.cos(off)]
    ang, ov = closest_orientation(path, O, split_ends=True)
    np.testing.assert_allclose(ang, off, atol=2e-6)
    np.testing.assert_allclose(ov, over, rtol=2e-3)
    # without the split the whole deviation counts
    full = closest_orientation(path, O)
    np.testing.assert_allclose(full, np.hypot(over, off), rtol=2e-3)


def _blade_schedule():
    res = compute(ROOT / "samples" / "ac5_blade.csv", ROOT / "configs" / "thesis-5axis-ac.yaml",
                  RunOptions(verify=False))
    return load_machine(ROOT / "configs" / "thesis-5axis-ac.yaml"), res.schedules[0]


def test_chunks_and_bins_keep_the_full_rate_maxima():
    # the chunked, binned simulation against itself in one chunk at every sample, and the
    # bins' maxima against the full-rate signals computed from the kept axes
    from feedopt.closest import closest_orientation
    from feedopt.simulate import BIN_S, bin_samples

    m, sc = _blade_schedule()
    path, law = sc.segment.path, sc.law
    # (every sample measured: which bins the probing measures in full depends on the chunk)
    one = simulate_segment(m, path, law, sc.segment.c_start, keep_samples=True, chunk_samples=10 ** 9,
                           probe=False)
    many = simulate_segment(m, path, law, sc.segment.c_start, chunk_samples=4096, probe=False)
    B = bin_samples(m.servo_period_s)
    assert B == round(BIN_S / m.servo_period_s) > 1
    # (each chunk tables the reference on its own stretch of path: the tables' own error,
    # (0.05 mm)^4 / 384 |P''''| ~ 1e-7 mm, differs between them)
    for name, atol in (("contour_mm", 1e-6), ("orientation_rad", 1e-7), ("overshoot_mm", 1e-6)):
        np.testing.assert_allclose(getattr(many, name), getattr(one, name), rtol=0, atol=atol)
    # a bin's s_ref is that of its largest error: where two samples of a bin tie to round-off
    # it may come from the other one, at most a bin's travel away (and rarely)
    ds = np.abs(many.s_ref - one.s_ref)
    assert ds.max() <= m.tangential.vmax * BIN_S and np.mean(ds > 1e-4) < 0.01
    np.testing.assert_allclose(many.drive_samples, one.drive_samples, rtol=1e-12)
    for k in one.drive_ratio:
        np.testing.assert_allclose(many.drive_ratio[k], one.drive_ratio[k], rtol=1e-12)
    # the filter run in chunks is the filter run once
    np.testing.assert_allclose(one.q_act, axis_response(m, one.q_cmd, m.servo_period_s), atol=1e-12)
    # maxima: the whole-path searches (KD-tree seeds) over every sample find the same errors
    P_act, O_act = m.kinematics.forward(one.q_act)
    s_all = closest_points(path, P_act)
    dist = np.linalg.norm(P_act - path.point(s_all), axis=1)
    inside = (s_all > 0) & (s_all < path.length_mm)
    assert one.contour_mm.max() == pytest.approx(dist[inside].max(), rel=1e-3)
    ori_all, _ = closest_orientation(path, O_act, split_ends=True)
    assert one.orientation_rad.max() == pytest.approx(ori_all.max(), rel=1e-3)
    # drive ratios by differences of the kept commands (floats: the ratios also count what
    # rounding took from them, half an ulp of each command; a third difference weighs four
    # commands by 1, 3, 3, 1, so the kept commands' jerk is off by up to 4 ulp / dt^3)
    q_kept = one.q_cmd[: law.t_s.size - 1]
    jmax = m.limit_array("jmax")
    jerk = np.abs(np.diff(q_kept, 3, axis=0)) / m.servo_period_s ** 3
    rounding = 4 * np.spacing(np.abs(q_kept).max(axis=0)) / m.servo_period_s ** 3 / jmax
    assert np.all(np.abs(one.drive_ratio["jerk"] - (jerk / jmax).max(axis=0)) <= rounding)
    assert one.axis_ratio["jerk"].max() == pytest.approx(max(one.drive_ratio["jerk"]), rel=1e-12)
    # a bin holds B samples: the bins' maxima are the samples' maxima
    assert one.contour_mm.size == -(-one.n_samples // B)


def test_bins_near_the_largest_error_hold_their_full_rate_maxima():
    # a smooth error with peaks, dips, ramps and a tie, binned by probing against every
    # sample's maximum per bin (brute force): the largest itself and the bins near it at and
    # next to the probes' local maxima are exact, every other bin holds its probe (none more
    # than its own maximum, and less by at most half a bin's rise)
    from feedopt.simulate import PROBE_NEAR_MAX, _by_bins, _probes, pool_max

    i = np.arange(4003)
    # (within a few percent of the largest nearly everywhere, as a time-optimal feed leaves it)
    f = 1.0 + 0.01 * np.sin(2 * np.pi * i / 157) + 0.002 * np.sin(2 * np.pi * i / 41 + 1.0) + 2e-6 * i
    f[:600] *= np.linspace(0.5, 1.0, 600)  # a ramp up from far below
    f[2500:2700] = f[2500]  # a stretch of ties
    measured = []

    def errors(idx):
        measured.append(idx.size)
        return f[idx], i[idx] * 1.0

    B = 5
    val, arg = _by_bins(f.size, B, errors)
    key = f[_probes(f.size, B)]
    near = key >= (1.0 - PROBE_NEAR_MAX) * key.max()
    assert 0.1 < near.mean() < 0.9
    peak = np.r_[True, key[1:] >= key[:-1]] & np.r_[key[:-1] >= key[1:], True]
    hot = near & (peak | np.r_[False, peak[:-1]] | np.r_[peak[1:], False])
    assert 0 < hot.sum() < 0.5 * near.sum()  # (the ties' stretch counts as peaks)
    got, want = pool_max(val, B), pool_max(f, B)
    np.testing.assert_array_equal(got[hot], want[hot])
    assert np.all(got <= want)
    np.testing.assert_array_equal(got[~hot], key[~hot])
    # (a probe is at most half a bin from its bin's samples: off by that much of the slope)
    assert np.all(want - got <= (B // 2 + 1e-9) * np.abs(np.diff(f)).max())
    assert val.max() == f.max()
    np.testing.assert_array_equal(f[arg.astype(int)], val)  # each value is its own sample's
    assert sum(measured) < f.size  # (the probes and the bins near the largest alone)


def test_probed_simulation_keeps_the_full_rate_maxima_near_the_largest():
    # the default simulation against one that measures every sample (probe=False): the
    # largest exact, every bin's maximum at most its own, and the bins near the largest within
    # a few parts in 10^4 of theirs (those at the probes' local maxima exact)
    m, sc = _blade_schedule()
    path, law = sc.segment.path, sc.law
    probed = simulate_segment(m, path, law, sc.segment.c_start)
    every = simulate_segment(m, path, law, sc.segment.c_start, probe=False)
    for name in ("contour_mm", "orientation_rad"):
        x, y = getattr(probed, name), getattr(every, name)
        assert x.max() == pytest.approx(y.max(), rel=1e-12)
        near = y >= 0.99 * y.max()
        np.testing.assert_allclose(x[near], y[near], rtol=1e-3)
        assert np.mean(np.isclose(x[near], y[near], rtol=1e-9, atol=0)) > 0.0
        assert np.all(x <= y * (1 + 1e-12) + 1e-15)


@pytest.mark.parametrize("case", ["thesis", "underdamped", "feedthrough", "repeated"])
def test_loops_match_a_state_space_zoh_simulation(case):
    # the loops' modal ZOH form against scipy.signal's state-space ZOH run step by step
    # (independent: tf2ss + cont2discrete + dlsim), on a random smooth command run in chunks
    from dataclasses import replace

    from scipy import signal

    from feedopt.loops import _Loops, zoh_modes

    m = load_machine(AC)
    ax = m.axes[0]
    num, den = {"thesis": (ax.num, ax.den),
                "underdamped": ((400.0, 4e4), (1.0, 30.0, 400.0, 4e4)),      # a lightly damped pair
                "feedthrough": ((0.1, 40.0, 300.0), (1.0, 45.0, 300.0)),     # proper, D != 0
                "repeated": ((100.0, 1000.0), (1.0, 20.0, 200.0, 1000.0))}[case]
    if case == "repeated":
        num, den = (1000.0,), tuple(np.poly([-10.0, -10.0, -10.0]))          # a triple pole
    assert (zoh_modes(num, den, m.servo_period_s) is None) == (case == "repeated")
    mach = replace(m, axes=(replace(ax, num=tuple(num), den=tuple(den)),) + tuple(m.axes[1:]))
    dt = m.servo_period_s
    t = np.arange(0, 0.8, dt)
    rng = np.random.default_rng(3)
    u = sum(a * np.sin(w * t + p) for a, w, p in zip(rng.uniform(0.5, 2, 4), rng.uniform(1, 60, 4),
                                                    rng.uniform(0, 6, 4)))
    q = np.column_stack([u + 7.0] + [np.full_like(t, 1.0)] * (len(m.axes) - 1))
    loops = _Loops(mach, q[0])
    y = np.vstack([loops.step(q[a:a + 1000]) for a in range(0, t.size, 1000)])[:, 0]
    sysd = signal.cont2discrete(signal.tf2ss(num, den), dt, method="zoh")
    _, y_ref, _ = signal.dlsim(signal.dlti(*sysd[:4], dt=dt), q[:, 0] - q[0, 0])
    y_ref = y_ref[:, 0] + q[0, 0]
    scale = np.abs(q[:, 0] - y_ref).max()    # the tracking error the simulation is after
    # (a repeated pole runs scipy's transfer-function form, whose poles near z = 1 cost digits)
    assert np.abs(y - y_ref).max() < (1e-6 if case == "repeated" else 1e-9) * max(scale, 1.0)


def test_a_law_read_window_by_window_simulates_as_the_sampled_law():
    # a long program's law is evaluated a window at a time: the same simulation and the same
    # ratios per bin as with every sample in memory
    from feedopt.feed import law_nodes
    from feedopt.verify import limit_ratios

    m, sc = _blade_schedule()
    path, nodes = sc.segment.path, law_nodes(sc.feed, m.servo_period_s)
    law = nodes.sampled()
    a = simulate_segment(m, path, law, sc.segment.c_start, chunk_samples=4096)
    b = simulate_segment(m, path, nodes, sc.segment.c_start, chunk_samples=4096)
    for name in ("t_s", "s_cmd", "s_ref", "contour_mm", "orientation_rad", "drive_samples"):
        assert np.array_equal(getattr(a, name), getattr(b, name)), name
    ra = limit_ratios(a, law, m, 1e9)
    rb = limit_ratios(b, nodes, m, 1e9)
    assert ra.keys() == rb.keys() and all(np.array_equal(ra[k], rb[k]) for k in ra)


def test_errors_measured_per_bin_agree_with_every_sample():
    # the contour and orientation errors are measured at one sample per 0.5 ms bin and at
    # every sample where they peak: the verified maxima are the full-rate simulation's
    # exactly, every bin within 1% of the largest error, the free time within 0.5%
    from feedopt.pipeline import RunOptions, compute
    from feedopt.simulate import simulate_segment
    from feedopt.verify import free_time, limit_ratios

    r = compute(ROOT / "samples" / "ac5_blade.csv", ROOT / "configs" / "thesis-5axis-ac.yaml",
                RunOptions(verify=False))
    sc = r.schedules[0]
    sims = [simulate_segment(r.machine, sc.segment.path, sc.law, sc.segment.c_start, probe=p)
            for p in (False, True)]
    full, probed = sims
    assert probed.contour_mm.max() == pytest.approx(full.contour_mm.max(), rel=1e-12)
    assert probed.orientation_rad.max() == pytest.approx(full.orientation_rad.max(), rel=1e-12)
    assert np.abs(probed.contour_mm - full.contour_mm).max() <= 0.01 * full.contour_mm.max()
    assert np.abs(probed.orientation_rad - full.orientation_rad).max() <= 0.01 * full.orientation_rad.max()
    free = [free_time(limit_ratios(s, sc.law, r.machine)) for s in sims]
    assert free[0][1] == free[1][1]
    assert abs(free[0][0] - free[1][0]) <= 0.005 * free[0][1]


def test_a_c_axis_wound_through_many_turns_measures_the_same_drive_ratios():
    """A C axis 80 turns from zero (a long wound pass) holds ~500 rad: one rounding of its
    commanded value is 1e-13 rad, and the third difference at 10 kHz makes that a jerk of
    ~1 rad/s^3, 0.3% of the C limit. The commands' rounding is kept apart (hi + lo), so the
    simulated drive ratios are those of the same motion near zero (within 2e-5: the axes
    table's own values at 500 rad carry a rounding of 1e-13 rad, 20 nodes to the mm, whose
    interpolant's third derivative is ~1e-5 of the limit; before: 6e-4)."""
    from feedopt.simulate import axes_table

    m, sc = _blade_schedule()
    path, law = sc.segment.path, sc.law
    c0 = float(axes_table(m, path, sc.segment.c_start)(np.array([0.0]))[0, -1])
    near = simulate_segment(m, path, law, c0)
    far = simulate_segment(m, path, law, c0 + 2 * np.pi * 80)
    for k in near.drive_ratio:
        np.testing.assert_allclose(far.drive_ratio[k], near.drive_ratio[k], rtol=2e-5, atol=1e-9)
    np.testing.assert_allclose(far.contour_mm, near.contour_mm, rtol=0, atol=1e-7)


@pytest.mark.parametrize("shared", [True, False])
def test_chunks_measured_by_lent_workers_simulate_as_in_this_process(counted_workers, shared, monkeypatch,
                                                                     tmp_path):
    # with --jobs, a one-segment program's chunks are measured by idle workers as well: the
    # same simulation, bin for bin, whether the chunks reach them through shared files (where
    # there is a memory file system; none is left behind) or through their pipes
    import os

    from feedopt import workers
    from feedopt.feed import law_nodes
    from feedopt.simulate import PathLimits, _chunk_of, _chunk_shared
    from feedopt.workers import lend

    if shared and not os.path.isdir(workers.SHARED_DIR):
        pytest.skip(f"no {workers.SHARED_DIR} here: the pipes are what runs")
    if not shared:
        monkeypatch.setattr(workers, "SHARED_DIR", str(tmp_path / "none"))
    ours = (lambda: {f for f in os.listdir(workers.SHARED_DIR) if f.startswith("feedopt-")}) if shared else set
    before = ours()

    m, sc = _blade_schedule()
    path, law = sc.segment.path, law_nodes(sc.feed, m.servo_period_s)
    t = m.tangential
    # (rated against the path's limits too, as a verification runs: workers rate the chunks)
    limits = PathLimits((t.vmax, t.amax, t.jmax), sc.problem.setup_args[2])
    here = simulate_segment(m, path, law, sc.segment.c_start, chunk_samples=2048, limits=limits)
    pool, handed = counted_workers(2)
    with lend(pool, 1):
        lent = simulate_segment(m, path, law, sc.segment.c_start, chunk_samples=2048, limits=limits)
    assert here.motion_ratio is not None and here.motion_ratio.max() > 0.5
    assert len(handed) >= 2  # (ten chunks: this process runs the loops of every one)
    assert set(handed) == {_chunk_shared if shared else _chunk_of}
    assert ours() == before
    for f in dataclasses.fields(here):
        a, b = getattr(here, f.name), getattr(lent, f.name)
        if isinstance(a, dict):
            assert a.keys() == b.keys() and all(np.array_equal(a[k], b[k]) for k in a), f.name
        else:
            assert np.array_equal(a, b), f.name


@pytest.mark.parametrize("sampled", [False, True])
@pytest.mark.parametrize("binding", ["axes", "tangential", "programmed_feed"])
def test_motion_ratios_rated_in_the_simulation_are_those_of_the_law(sampled, binding):
    # with PathLimits the simulation rates each chunk's commands (and the law's s) itself, a
    # worker's task: per bin, the largest of the axis and tangential v/a/j and programmed-feed
    # ratios that limit_ratios takes from the law on its own, in chunks of its own, exactly;
    # each family in turn made the largest (so that each is compared at every bin)
    from feedopt.feed import law_nodes
    from feedopt.simulate import PathLimits
    from feedopt.verify import limit_ratios

    m, sc = _blade_schedule()
    path = sc.segment.path
    law = law_nodes(sc.feed, m.servo_period_s)
    law = law.sampled() if sampled else law
    # (for the axes no cap and loose tangential limits: the blade's programmed feed and its
    # tangential velocity bind along most of it)
    cap = sc.problem.setup_args[2] if binding != "axes" else None
    scale = {"axes": (100.0, 100.0, 100.0), "tangential": (1e-2, 1e-3, 1e-5)}.get(binding)
    if scale is not None:
        t = m.tangential
        m = dataclasses.replace(m, tangential=dataclasses.replace(
            t, vmax=t.vmax * scale[0], amax=t.amax * scale[1], jmax=t.jmax * scale[2]))
    if binding == "programmed_feed":
        cap = type(cap)(cap.s_edges, cap.cap_mm_s / 100)
    t = m.tangential
    plain = simulate_segment(m, path, law, sc.segment.c_start, chunk_samples=2048, keep_samples=True)
    rated = simulate_segment(m, path, law, sc.segment.c_start, chunk_samples=2048,
                             limits=PathLimits((t.vmax, t.amax, t.jmax), cap))
    # the axes' ratios per bin against the kept commands' own differences (within their
    # rounding, as in test_chunks_and_bins_keep_the_full_rate_maxima)
    from feedopt.simulate import bin_samples, pool_max

    dt, B = m.servo_period_s, bin_samples(m.servo_period_s)
    q_kept = plain.q_cmd[: law.size - 1]
    for k, (kind, field) in enumerate((("velocity", "vmax"), ("acceleration", "amax"), ("jerk", "jmax")), 1):
        lim = m.limit_array(field)
        r = np.zeros(q_kept.shape)
        r[k:] = np.abs(np.diff(q_kept, k, axis=0)) / dt ** k / lim
        rounding = 2 ** k * np.spacing(np.abs(q_kept).max(axis=0)) / dt ** k / lim
        assert np.all(np.abs(plain.axis_ratio[kind] - pool_max(r.max(axis=1), B)) <= rounding.max()), kind
    families = limit_ratios(plain, law, m, cap)
    motion = np.max(np.column_stack([v for k, v in families.items() if not k.startswith("contour")]), axis=1)
    top = {k: v for k, v in families.items() if not k.startswith("contour")}
    lead = max(top, key=lambda k: float(np.median(top[k])))
    assert lead.startswith({"axes": "axis.", "tangential": "tangential.", "programmed_feed": "programmed"}[binding])
    assert np.array_equal(rated.motion_ratio, motion)
    assert np.array_equal(limit_ratios(rated, law, m, cap, largest=True)["largest"],
                          limit_ratios(plain, law, m, cap, largest=True)["largest"])
    for k in plain.drive_ratio:
        assert np.array_equal(rated.drive_ratio[k], plain.drive_ratio[k]), k
    assert np.array_equal(rated.drive_samples, plain.drive_samples)
