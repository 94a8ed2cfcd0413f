"""Kinematic chains: presets against closed forms written out here, round trips, Jacobians and
path derivatives by finite differences, the ab-table's pole."""
import math

import numpy as np
import pytest

from feedopt.kinematics import PRESETS, Chain, Kinematics, Rotary, axes_jet, preset_chain
from feedopt.path import fit_path


def rx(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def ry(b):
    c, s = np.cos(b), np.sin(b)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def rz(c_):
    c, s = np.cos(c_), np.sin(c_)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def random_q(rng, n=200, tilt=(-1.5, 1.5)):
    return np.c_[rng.uniform(-300, 300, (n, 3)), rng.uniform(*tilt, n), rng.uniform(-7, 7, n)]


GEOMETRY = dict(rot_point_mm=(12.0, -30.0, 45.0), axis_offset_mm=(3.0, 20.0, -60.0), tool_length_mm=80.0)


def kins():
    out = []
    for kind in PRESETS:
        for geo in ({}, GEOMETRY):
            for sg in (1, -1):
                out.append(pytest.param(Kinematics(kind, chain=preset_chain(kind, **geo), tilt_sign=sg),
                                        id=f"{kind}-{'pivots' if geo else 'zero'}-{sg:+d}"))
    # a general chain: spin head about z, tilt head about a horizontal axis at 30 deg to X,
    # pivots off the tool axis (exercises the Rodrigues path, no elementary rotation)
    u = (math.cos(math.radians(30)), math.sin(math.radians(30)), 0.0)
    ch = Chain((Rotary("C", (0.0, 0.0, 1.0), (5.0, -4.0, 150.0), -1, "head", 0.3),
                Rotary("A", u, (5.0, 6.0, 120.0), 1, "head")), tool_length_mm=25.0)
    out.append(pytest.param(Kinematics("chain", chain=ch), id="chain-skew-head"))
    return out


def test_ac_and_bc_presets_are_modelmd_closed_forms():
    # MODEL.md section 2 with offsets, written out independently of the chain
    rng = np.random.default_rng(11)
    L1, L2 = 70.0, 120.0
    for kind, tilt_rot, spin in (("ac-table", rx, lambda c: np.pi - c), ("bc-table", ry, lambda c: c)):
        kin = Kinematics(kind, (L1, L2))
        q = random_q(rng)
        P, O = kin.forward(q)
        for (X, Y, Z, t, c), p, o in zip(q, P, O):
            M = tilt_rot(t) @ rz(spin(c))
            d = tilt_rot(t) @ [0, 0, L1] + [0, 0, L2]
            assert np.abs(p - M.T @ ([X, Y, Z] - d)).max() < 1e-12
            assert np.abs(o - M[2]).max() < 1e-12


@pytest.mark.parametrize("kin", kins())
def test_roundtrip_every_preset(kin):
    rng = np.random.default_rng(5)
    q = random_q(rng, tilt=(0.05 + kin.tilt_zero, 1.5 + kin.tilt_zero) if kin.tilt_sign > 0
                 else (kin.tilt_zero - 1.5, kin.tilt_zero - 0.05))
    P, O = kin.forward(q)            # reachable poses, then forward(inverse(pose)) = pose
    q2 = kin.inverse(P, O).q
    P2, O2 = kin.forward(q2)
    assert np.abs(P2 - P).max() < 1e-9
    assert np.abs(O2 - O).max() < 1e-9
    # the branch asked for: the same readings back (spin modulo 2 pi)
    assert np.abs(q2[:, :4] - q[:, :4]).max() < 1e-8
    assert np.abs(np.angle(np.exp(1j * (q2[:, 4] - q[:, 4])))).max() < 1e-9
    # the other branch reaches the same pose with the tilt mirrored about its pole reading
    other = Kinematics(kin.kind, chain=kin.chain, tilt_sign=-kin.tilt_sign)
    q3 = other.inverse(P, O).q
    P3, O3 = kin.forward(q3)
    assert np.abs(P3 - P).max() < 1e-9 and np.abs(O3 - O).max() < 1e-9
    assert np.allclose(q3[:, 3] - kin.tilt_zero, -(q[:, 3] - kin.tilt_zero), atol=1e-9)


def test_ac_head_by_hand():
    # tool axis Rz(C) Rx(A) e_z; the tip hangs L below the pivot, the linear axes move the head
    L, rp = 150.0, np.array([0.0, 0.0, 30.0])
    kin = Kinematics("ac-head", chain=preset_chain("ac-head", rot_point_mm=rp, tool_length_mm=L))
    rng = np.random.default_rng(7)
    q = random_q(rng, 50)
    P, O = kin.forward(q)
    pivot = rp + [0, 0, L]           # from the tooltip at zero angles
    for (X, Y, Z, A, C), p, o in zip(q, P, O):
        R = rz(C) @ rx(A)
        assert np.abs(o - R @ [0, 0, 1]).max() < 1e-12
        assert np.abs(p - ([X, Y, Z] + pivot - R @ pivot)).max() < 1e-12
        assert np.abs(o - [np.sin(A) * np.sin(C), -np.sin(A) * np.cos(C), np.cos(A)]).max() < 1e-12


def test_b_head_c_table_by_hand():
    # B in the head (pivot lever), C turns the part about a vertical axis through (ax, ay)
    L, c_axis = 100.0, np.array([40.0, -25.0, 0.0])
    kin = Kinematics("b-head-c-table",
                     chain=preset_chain("b-head-c-table", axis_offset_mm=c_axis, tool_length_mm=L))
    rng = np.random.default_rng(8)
    q = random_q(rng, 50)
    P, O = kin.forward(q)
    lever = np.array([0, 0, L])
    for (X, Y, Z, B, C), p, o in zip(q, P, O):
        tip_machine = np.array([X, Y, Z]) + lever - ry(B) @ lever
        # the part point under the tip, on the table turned by C about the line through c_axis
        assert np.abs(p - (rz(C).T @ (tip_machine - c_axis) + c_axis)).max() < 1e-12
        assert np.abs(o - rz(C).T @ ry(B) @ [0, 0, 1]).max() < 1e-12


def test_ab_table_by_hand_and_its_pole():
    # A trunnion about X carries B about Y; part -> machine M = Rx(A) Ry(B), tool along +Z
    kin = Kinematics("ab-table", tilt_sign=-1)
    rng = np.random.default_rng(9)
    q = random_q(rng, 50)
    P, O = kin.forward(q)
    for (X, Y, Z, A, B), p, o in zip(q, P, O):
        M = rx(A) @ ry(B)
        assert np.abs(p - M.T @ [X, Y, Z]).max() < 1e-12
        assert np.abs(o - M[2]).max() < 1e-12
    # at the home position the tool is vertical and nothing is singular ...
    r = kin.inverse(np.zeros((1, 3)), np.array([[0.0, 0.0, 1.0]]))
    assert r.singular.size == 0 and np.allclose(r.q[0, 3:], 0.0, atol=1e-15)
    # ... the pole is the tool axis along B's axis (+Y in the part), at A = 90 deg, where B is
    # held; A in [-90, 90] deg is the negative branch (tool axis angle from +Y is 90 deg - A)
    t = np.radians(np.r_[np.linspace(30, 0, 7), np.linspace(5, 30, 6)])
    az = np.r_[np.full(7, 0.2), np.full(6, 0.9)]
    O = np.c_[np.sin(t) * np.sin(az), np.cos(t), np.sin(t) * np.cos(az)]
    r = kin.inverse(np.zeros((13, 3)), O)
    assert list(r.singular) == [6]
    assert r.q[6, 3] == pytest.approx(np.pi / 2, abs=1e-12)
    assert np.allclose(r.q[:6, 3], np.pi / 2 - t[:6]) and np.allclose(r.q[:6, 4], -0.2)
    assert r.q[6, 4] == r.q[5, 4] and np.allclose(r.q[7:, 4], -0.9)


@pytest.mark.parametrize("kin", kins())
def test_jacobian_by_finite_differences(kin):
    rng = np.random.default_rng(3)
    q = random_q(rng, 20)
    JP, JO = kin.jacobian(q)
    h = 1e-6
    for a in range(5):
        dq = np.zeros(5)
        dq[a] = h
        (Pp, Op), (Pm, Om) = kin.forward(q + dq), kin.forward(q - dq)
        assert np.abs((Pp - Pm) / (2 * h) - JP[:, :, a]).max() < 1e-5 * max(1, np.abs(JP[:, :, a]).max())
        assert np.abs((Op - Om) / (2 * h) - JO[:, :, a]).max() < 1e-7


@pytest.mark.parametrize("kin", kins())
def test_axis_derivatives_along_path(kin):
    # a path whose tool axis stays 20..50 deg off the spin axis (away from the pole)
    th = np.linspace(0, 3, 40)
    q = np.c_[30 * np.cos(th), 20 * np.sin(2 * th), 5 * th,
              kin.tilt_sign * (0.35 + 0.25 * np.sin(th)) + kin.tilt_zero, 0.8 * th]
    P, O = kin.forward(q)
    path = fit_path(P, O, tol_mm=None)
    s = np.linspace(1, path.length_mm - 1, 60)
    h = 1e-3

    def jet(s_):
        return axes_jet(kin, path.position(s_), path.orientation(s_))[0]

    J, Jp, Jm = jet(s), jet(s + h), jet(s - h)
    assert np.abs(J[0] - kin.inverse(path.position(s)[0], path.orientation(s)[0]).q).max() < 1e-9
    Pj, Oj = kin.forward(J[0])
    assert np.abs(Pj - path.position(s)[0]).max() < 1e-9
    for k in range(3):
        fd = (Jp[k] - Jm[k]) / (2 * h)
        assert np.abs(fd - J[k + 1]).max() < 1e-5 * max(1.0, np.abs(J[k + 1]).max())


def test_non_orthogonal_chain_is_refused_for_the_inverse():
    u = (0.0, math.sqrt(0.5), math.sqrt(0.5))   # a 45-degree nutating B
    ch = Chain((Rotary("C", (0.0, 0.0, 1.0), side="table"), Rotary("B", u, side="head")))
    kin = Kinematics("chain", chain=ch)
    P, O = kin.forward(np.array([[1.0, 2.0, 3.0, 0.4, 0.2]]))   # forward works
    assert np.isfinite(P).all() and abs(np.linalg.norm(O) - 1) < 1e-12
    with pytest.raises(ValueError, match="perpendicular"):
        kin.inverse(P, O)


@pytest.mark.parametrize("kind", ["ab-table", "ac-head", "bc-head", "b-head-c-table"])
def test_pole_crossing_plan_on_new_presets(kind):
    # the tool axis passes straight through the spin axis (the pole); the plan switches the
    # tilt's sign there, so both rotaries stay continuous, as on the A-C table (MODEL.md)
    from feedopt.branches import plan_branches

    kin = Kinematics(kind, chain=preset_chain(kind, **GEOMETRY))
    th = np.linspace(-0.4, 0.4, 31)
    o = np.c_[np.sin(th) * np.cos(0.3), np.sin(th) * np.sin(0.3), np.cos(th)]
    O = o @ kin.frame.E                       # canonical -> part frame (E is orthogonal)
    assert np.abs(kin.pole_distance(O[15:16])).max() < 1e-12
    P = np.c_[np.linspace(0, 20, 31), np.full(31, 5.0), np.zeros(31)]
    path = fit_path(P, O, tol_mm=None)
    plan = plan_branches(kin, path, orientation_tol_rad=1e-3)
    assert len(plan.crossings) == 1 and not plan.crossings[0].flip
    s = np.linspace(0.5, path.length_mm - 0.5, 301)
    h = 1e-4

    def jet(s_):
        return axes_jet(kin, path.position(s_), path.orientation(s_), plan, s=s_)[0]

    J, Jp, Jm = jet(s), jet(s + h), jet(s - h)
    assert np.abs(np.diff(J[0][:, 3:], axis=0)).max() < 0.05            # no jump in either rotary
    t = J[0][:, 3] - kin.tilt_zero
    assert np.sign(t[0]) == -np.sign(t[-1])                              # the tilt changed sign
    P2, O2 = kin.forward(J[0])
    assert np.abs(P2 - path.position(s)[0]).max() < 1e-9
    assert np.abs(O2 - path.orientation(s)[0]).max() < 1e-9
    for k in range(2):
        fd = (Jp[k] - Jm[k]) / (2 * h)
        scale = np.abs(J[k + 1]).max(axis=0)
        assert (np.abs(fd - J[k + 1]) <= 2e-3 * scale + 1e-6).all()


def test_linuxcnc_5axiskins_is_a_bc_head_chain_with_b_reversed():
    # 5axiskins.c: tip = joints + r(pivot, C, 180 - B) + (0, 0, pivot), r spherical to rect
    Lp = 250.0
    ch = Chain((Rotary("C", (0.0, 0.0, 1.0), side="head"), Rotary("B", (0.0, 1.0, 0.0), sign=-1, side="head")),
               tool_length_mm=Lp)
    kin = Kinematics("chain", chain=ch)
    q = random_q(np.random.default_rng(12), 50)
    P, _ = kin.forward(q)
    for (X, Y, Z, B, C), p in zip(q, P):
        t, ph = C, np.pi - B
        r = Lp * np.array([np.sin(ph) * np.cos(t), np.sin(ph) * np.sin(t), np.cos(ph)])
        assert np.abs(p - ([X, Y, Z] + r + [0, 0, Lp])).max() < 1e-9


def test_docs_chain_example_loads():
    import re
    from pathlib import Path

    from feedopt.machine import parse_machine

    root = Path(__file__).resolve().parents[1]
    doc = (root / "docs" / "kinematics.md").read_text()
    block = re.search(r"```yaml\n(kinematics:\n  type: chain\n.*?)```", doc, re.S).group(1)
    base = (root / "configs" / "thesis-5axis-ac.yaml").read_text()
    kin_block = base[base.index("kinematics:"):base.index("servo_period_s")]
    text = base.replace(kin_block, block).replace("  A:\n", "  B:\n", 1)
    m = parse_machine(text, "doc.yaml")
    assert m.kinematics.axis_names == ("X", "Y", "Z", "B", "C")
    assert [r.side for r in m.kinematics.chain.rotaries] == ["table", "head"]


def test_bc_table_geometry_keys_are_linuxcnc_xyzbc_trt():
    # LinuxCNC's xyzbc-trt inverse (trtfuncs.c, conventional-directions false: con = -1),
    # written out: rot-point (xr, yr, zr), x-offset dx, z-offset dz plus the tool offset dt
    xr, yr, zr, dx, dz0, dt = 12.0, -30.0, 45.0, 3.0, -60.0, 80.0
    kin = Kinematics("bc-table", chain=preset_chain("bc-table", rot_point_mm=(xr, yr, zr),
                                                    axis_offset_mm=(dx, 0.0, dz0), tool_length_mm=dt))
    con, dz = -1.0, dz0 + dt
    q = random_q(np.random.default_rng(13), 100)
    P, _ = kin.forward(q)
    for (X, Y, Z, b, c), (x, y, z) in zip(q, P):
        dpx = -np.cos(b) * dx + con * np.sin(b) * dz + dx
        dpz = -con * np.sin(b) * dx - np.cos(b) * dz + dz
        J = [np.cos(c) * np.cos(b) * (x - xr) + con * np.sin(c) * np.cos(b) * (y - yr)
             - con * np.sin(b) * (z - zr) + dpx + xr,
             -con * np.sin(c) * (x - xr) + np.cos(c) * (y - yr) + yr,
             con * np.cos(c) * np.sin(b) * (x - xr) + np.sin(c) * np.sin(b) * (y - yr)
             + np.cos(b) * (z - zr) + dpz + zr]
        assert np.abs(np.array(J) - [X, Y, Z]).max() < 1e-9


def test_xyzac_trt_as_a_chain():
    # LinuxCNC's xyzac-trt inverse (con = -1): the chain A table about X, C table about Z, both
    # sign +1, C through the rot-point and A through rot-point + (0, dy, dz), tool offset on dz
    xr, yr, zr, dy, dz0, dt = 5.0, 7.0, -20.0, 15.0, -40.0, 60.0
    rp = np.array([xr, yr, zr])
    ch = Chain((Rotary("A", (1.0, 0.0, 0.0), tuple(rp + [0, dy, dz0])),
                Rotary("C", (0.0, 0.0, 1.0), tuple(rp))), tool_length_mm=dt)
    kin = Kinematics("chain", chain=ch)
    con, dz = -1.0, dz0 + dt
    q = random_q(np.random.default_rng(14), 100)
    P, _ = kin.forward(q)
    for (X, Y, Z, a, c), (x, y, z) in zip(q, P):
        J = [np.cos(c) * (x - xr) + con * np.sin(c) * (y - yr) + xr,
             -con * np.sin(c) * np.cos(a) * (x - xr) + np.cos(c) * np.cos(a) * (y - yr)
             + con * np.sin(a) * (z - zr) - np.cos(a) * dy - con * np.sin(a) * dz + dy + yr,
             np.sin(c) * np.sin(a) * (x - xr) - con * np.cos(c) * np.sin(a) * (y - yr)
             + np.cos(a) * (z - zr) + con * np.sin(a) * dy - np.cos(a) * dz + dz + zr]
        assert np.abs(np.array(J) - [X, Y, Z]).max() < 1e-9


@pytest.mark.parametrize("kind", ["ac-head", "ab-table"])
def test_tilt_travel_picks_the_branch_and_forces_a_flip(kind):
    # the tilt's travel only holds the negative side of the pole (readings below tilt_zero):
    # the plan starts there and, at the crossing, turns the spin half a turn instead of switching
    from feedopt.branches import plan_branches

    base = Kinematics(kind)
    tz = base.tilt_zero
    kin = Kinematics(kind, tilt_sign=1, tilt_travel_rad=(tz - 1.5, tz + 1e-3))
    th = np.linspace(-0.4, 0.4, 31)
    o = np.c_[np.sin(th) * np.cos(0.3), np.sin(th) * np.sin(0.3), np.cos(th)]
    O = o @ base.frame.E
    P = np.c_[np.linspace(0, 20, 31), np.full(31, 5.0), np.zeros(31)]
    path = fit_path(P, O, tol_mm=None)
    plan = plan_branches(kin, path, orientation_tol_rad=1e-3)
    assert plan.sign0 == -1 and plan.travel_ok
    assert len(plan.crossings) == 1 and plan.crossings[0].flip
    s = np.linspace(0.0, path.length_mm, 401)
    q = kin.inverse(path.position(s)[0], path.orientation(s)[0], plan, s=s).q
    assert (q[:, 3] <= tz + 1e-9).all()                           # inside the travel throughout
    assert abs(abs(q[-1, 4] - q[0, 4]) - np.pi) < 0.2             # the spin turned about half a turn


@pytest.mark.parametrize("kin", kins())
def test_fast_products_equal_the_homogeneous_transforms(kin):
    rot = random_q(np.random.default_rng(15), 30)[:, 3:]
    Tt, Th = kin.chain.homogeneous(rot)
    Rt, tt, Rh, th = kin.chain.transforms(rot)
    assert np.abs(Tt[:, :3, :3] - Rt).max() < 1e-13 and np.abs(Tt[:, :3, 3] - tt).max() < 1e-11
    assert np.abs(Th[:, :3, :3] - Rh).max() < 1e-13 and np.abs(Th[:, :3, 3] - th).max() < 1e-11
    assert np.allclose(Tt[:, 3], [0, 0, 0, 1]) and np.allclose(Th[:, 3], [0, 0, 0, 1])
