r"""Machine kinematics: tool pose (tooltip P, tool axis O) in the part frame <-> machine axes q.

A five-axis machine is a :class:`Chain` of two rotaries on the table side and/or the head side
(docs/kinematics.md). With M(θ) the table's rotation (part -> machine frame), d(θ) the table's
translation less the head's tooltip lever, and M_h(θ) the head's rotation:

.. math::

    [X, Y, Z]^T = M(θ) P + d(θ), \qquad O = M(θ)^T M_h(θ) e_z,
    \qquad P = M^T ([X, Y, Z]^T - d)

``ac-table`` (docs/model.md section 2): :math:`M = R_x(A) R_z(π - C)`,
:math:`d = R_x(A) [0, 0, L_{ac,z}] + [0, 0, L_{tya,z}]`.
``bc-table``: :math:`M = R_y(B) R_z(C)`, :math:`d = R_y(B) [0, 0, L_{bc,z}] + [0, 0, L_{tyb,z}]`.
``ab-table``, ``ac-head``, ``bc-head``, ``b-head-c-table`` and ``chain`` are built the same way
from their chains. All functions are vectorised over leading dimension n; angles in rad.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace
from functools import cached_property

import numpy as np

from .branches import BranchPlan, plan_c_jet, plan_rotaries

def _rx(a):
    c, s = np.cos(a), np.sin(a)
    z, o = np.zeros_like(a), np.ones_like(a)
    return np.stack([np.stack([o, z, z], -1), np.stack([z, c, -s], -1), np.stack([z, s, c], -1)], -2)


def _drx(a):
    c, s = np.cos(a), np.sin(a)
    z = np.zeros_like(a)
    return np.stack([np.stack([z, z, z], -1), np.stack([z, -s, -c], -1), np.stack([z, c, -s], -1)], -2)


def _ry(b):
    c, s = np.cos(b), np.sin(b)
    z, o = np.zeros_like(b), np.ones_like(b)
    return np.stack([np.stack([c, z, s], -1), np.stack([z, o, z], -1), np.stack([-s, z, c], -1)], -2)


def _dry(b):
    c, s = np.cos(b), np.sin(b)
    z = np.zeros_like(b)
    return np.stack([np.stack([-s, z, c], -1), np.stack([z, z, z], -1), np.stack([-c, z, -s], -1)], -2)


def _rz(c_):
    c, s = np.cos(c_), np.sin(c_)
    z, o = np.zeros_like(c_), np.ones_like(c_)
    return np.stack([np.stack([c, -s, z], -1), np.stack([s, c, z], -1), np.stack([z, z, o], -1)], -2)


def _drz(c_):
    c, s = np.cos(c_), np.sin(c_)
    z = np.zeros_like(c_)
    return np.stack([np.stack([-s, -c, z], -1), np.stack([c, -s, z], -1), np.stack([z, z, z], -1)], -2)

def _skew(u) -> np.ndarray:
    x, y, z = u
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


_ELEMENTARY = {(1.0, 0.0, 0.0): ("x", 1.0), (-1.0, 0.0, 0.0): ("x", -1.0), (0.0, 1.0, 0.0): ("y", 1.0),
               (0.0, -1.0, 0.0): ("y", -1.0), (0.0, 0.0, 1.0): ("z", 1.0), (0.0, 0.0, -1.0): ("z", -1.0)}
_ELEM_FN = {"x": _rx, "y": _ry, "z": _rz}


def _axis_rot(u: tuple, phi: np.ndarray) -> np.ndarray:
    """Rotation (n, 3, 3) by phi about the unit vector u (Rodrigues; exact elementary form for ±x, ±y, ±z)."""
    el = _ELEMENTARY.get(tuple(float(v) for v in u))
    if el is not None:
        f = _ELEM_FN[el[0]]
        return f(-phi) if el[1] < 0 else f(phi)
    K = _skew(u)
    s, c = np.sin(phi)[:, None, None], np.cos(phi)[:, None, None]
    return np.eye(3) + s * K + (1.0 - c) * (K @ K)


#: sides of a rotary: on the table (turns the part) or in the head (turns the tool)
SIDES = ("table", "head")


@dataclass(frozen=True)
class Rotary:
    r"""One rotary axis of a chain.

    Attributes
    ----------
    name : axis letter (``A``, ``B`` or ``C``).
    direction : unit vector of the axis in the machine frame with every rotary at zero.
    point_mm : a point on the axis, machine frame, every rotary at zero, zero tool length (for
        head rotaries: relative to the spindle nose); the chain adds its tool length along Z.
    sign : +1 when a positive reading turns what the rotary carries (part or tool) right-handed
        about ``direction``, -1 the other way.
    side : ``"table"`` or ``"head"``.
    zero_rad : angle of the carried body at reading zero (the thesis's C: pi). The rotation is
        :math:`R(u, σ θ + θ_0)` about the line through ``point_mm``.
    """

    name: str
    direction: tuple[float, float, float]
    point_mm: tuple[float, float, float] = (0.0, 0.0, 0.0)
    sign: int = 1
    side: str = "table"
    zero_rad: float = 0.0

    def angle(self, reading: np.ndarray) -> np.ndarray:
        """Rotation angle of the carried body for axis readings (rad)."""
        return (reading if self.sign > 0 else -reading) + self.zero_rad


@dataclass(frozen=True)
class Chain:
    r"""The rotaries of a five-axis machine and its tool-length convention.

    ``rotaries``: the table ones in order from the machine base to the part, then the head ones
    in order from the ram to the tool. The linear axes X Y Z read the tooltip with every rotary
    at zero (tool length compensated, as G43 / TCP controls read them), the tool along machine
    +Z. Each rotary turns about the line through its point shifted by ``tool_length_mm`` e_z
    (LinuxCNC's trt kins add the tool offset to their z-offset the same way; on a head it is the
    lever from the tooltip to the pivot). ``origin_mm``: a constant shift of the part frame in
    the machine frame (the thesis's L offsets need it).

    .. math::

        X = T_t(θ) P - h(θ), \quad T_t = \mathrm{Tr}(o) G_1 \cdots G_m, \quad
        h = G_{h1} \cdots G_{hk} \, 0, \quad G_j = \mathrm{Tr}(p_j) R_j \mathrm{Tr}(-p_j)
    """

    rotaries: tuple[Rotary, ...]
    tool_length_mm: float = 0.0
    origin_mm: tuple[float, float, float] = (0.0, 0.0, 0.0)

    @property
    def table(self) -> tuple[Rotary, ...]:
        return tuple(r for r in self.rotaries if r.side == "table")

    @property
    def head(self) -> tuple[Rotary, ...]:
        return tuple(r for r in self.rotaries if r.side == "head")

    @property
    def spin(self) -> Rotary:
        """The rotary applied last to the tool axis: the part-side table rotary, else the ram-side head one."""
        t, h = self.table, self.head
        return t[-1] if t else h[0]

    @property
    def tilt(self) -> Rotary:
        """The other rotary (it sets the tool axis's angle to the spin axis)."""
        return next(r for r in self.rotaries if r is not self.spin)

    @property
    def names(self) -> tuple[str, str]:
        """Rotary axis names in machine-axis order: tilt, then spin."""
        return self.tilt.name, self.spin.name

    def point(self, r: Rotary) -> np.ndarray:
        return np.asarray(r.point_mm, dtype=float) + np.array([0.0, 0.0, self.tool_length_mm])

    def column(self, r: Rotary) -> int:
        """Which column of the rotary readings (tilt, spin) drives r."""
        return 0 if r is self.tilt else 1

    def screw(self, r: Rotary, rot: np.ndarray) -> np.ndarray:
        """Homogeneous transform G (n, 4, 4) of one rotary at the readings ``rot`` (n, 2)."""
        R = _axis_rot(r.direction, r.angle(rot[:, self.column(r)]))
        p = self.point(r)
        G = np.zeros((R.shape[0], 4, 4))
        G[:, :3, :3] = R
        G[:, :3, 3] = p - R @ p
        G[:, 3, 3] = 1.0
        return G

    def dscrew(self, r: Rotary, rot: np.ndarray) -> np.ndarray:
        """dG/dθ (n, 4, 4) = σ Ξ G, Ξ the axis's twist [[K, -K p], [0, 0]]."""
        K = _skew(r.direction)
        xi = np.zeros((4, 4))
        xi[:3, :3] = K
        xi[:3, 3] = -K @ self.point(r)
        return r.sign * (xi @ self.screw(r, rot))

    def homogeneous(self, rot: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Table transform T_t (part -> machine) and head transform T_h (tool -> ram), (n, 4, 4)
        each, as products of :meth:`screw` (the reference form of :meth:`transforms`)."""
        rot = np.atleast_2d(rot)
        n = rot.shape[0]
        Tt = np.broadcast_to(np.eye(4), (n, 4, 4)).copy()
        Tt[:, :3, 3] = self.origin_mm
        for r in self.table:
            Tt = Tt @ self.screw(r, rot)
        Th = np.broadcast_to(np.eye(4), (n, 4, 4)).copy()
        for r in self.head:
            Th = Th @ self.screw(r, rot)
        return Tt, Th

    def _product(self, side, rot, origin, deriv_col=None):
        """[[R, t], [0, h]] of a side's product of screws (or of its derivative by one reading
        column), kept as rotation and translation: [[A, a], [0, g]] [[B, b], [0, k]] =
        [[A B, A b + k a], [0, g k]]; a derivative factor is σ Ξ G = [[σ K R, σ K (t - p)], [0, 0]]."""
        n = rot.shape[0]
        R = None
        t = np.broadcast_to(np.asarray(origin, dtype=float), (n, 3)).copy()
        hit = False
        for r in side:
            Rk = _axis_rot(r.direction, r.angle(rot[:, self.column(r)]))
            p = self.point(r)
            tk = p - Rk @ p
            hk = 1.0
            if deriv_col is not None and self.column(r) == deriv_col:
                K = r.sign * _skew(r.direction)
                Rk, tk, hk, hit = K @ Rk, (tk - p) @ K.T, 0.0, True
            if R is None:
                R, t = Rk, tk + hk * t
            else:
                t = np.einsum("nij,nj->ni", R, tk) + hk * t
                R = R @ Rk
        if R is None:
            R = np.broadcast_to(np.eye(3), (n, 3, 3)).copy()
        if deriv_col is not None and not hit:
            return np.zeros((n, 3, 3)), np.zeros((n, 3))
        return R, t

    def transforms(self, rot: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Rotation and translation of T_t and of T_h: (R_t, t_t, R_h, t_h), (n, 3, 3) and (n, 3)."""
        rot = np.atleast_2d(rot)
        return (*self._product(self.table, rot, self.origin_mm),
                *self._product(self.head, rot, (0.0, 0.0, 0.0)))

    def dtransforms(self, rot: np.ndarray) -> list[tuple[np.ndarray, ...]]:
        """Per reading column (tilt, spin): the derivatives (dR_t, dt_t, dR_h, dt_h) of :meth:`transforms`."""
        rot = np.atleast_2d(rot)
        return [(*self._product(self.table, rot, self.origin_mm, col),
                 *self._product(self.head, rot, (0.0, 0.0, 0.0), col)) for col in (0, 1)]

    def describe(self) -> list[str]:
        """One line per rotary in chain order (side, role, direction, pivot, sign), then the tool length."""
        lines = []
        for r in self.rotaries:
            role = "spin" if r is self.spin else "tilt"
            d = ", ".join(f"{v:g}" for v in r.direction)
            p = ", ".join(f"{v:g}" for v in self.point(r))
            zero = f", zero {math.degrees(r.zero_rad):g} deg" if r.zero_rad else ""
            lines.append(f"{r.name}: {r.side} {role}, direction ({d}), through ({p}) mm, sign {r.sign:+d}{zero}")
        origin = ", ".join(f"{v:g}" for v in self.origin_mm)
        lines.append(f"tool length {self.tool_length_mm:g} mm"
                     + (f", part origin ({origin}) mm" if any(self.origin_mm) else ""))
        return lines


#: presets: kinematics.type -> (tilt, spin), each (name, direction, side, sign, zero_rad)
PRESETS = {
    "ac-table": (("A", (1.0, 0.0, 0.0), "table", 1, 0.0), ("C", (0.0, 0.0, 1.0), "table", -1, math.pi)),
    "bc-table": (("B", (0.0, 1.0, 0.0), "table", 1, 0.0), ("C", (0.0, 0.0, 1.0), "table", 1, 0.0)),
    "ab-table": (("A", (1.0, 0.0, 0.0), "table", 1, 0.0), ("B", (0.0, 1.0, 0.0), "table", 1, 0.0)),
    "ac-head": (("A", (1.0, 0.0, 0.0), "head", 1, 0.0), ("C", (0.0, 0.0, 1.0), "head", 1, 0.0)),
    "bc-head": (("B", (0.0, 1.0, 0.0), "head", 1, 0.0), ("C", (0.0, 0.0, 1.0), "head", 1, 0.0)),
    "b-head-c-table": (("B", (0.0, 1.0, 0.0), "head", 1, 0.0), ("C", (0.0, 0.0, 1.0), "table", 1, 0.0)),
}


def preset_chain(kind: str, legacy_offsets_mm: tuple[float, float] = (0.0, 0.0),
                 rot_point_mm=(0.0, 0.0, 0.0), axis_offset_mm=(0.0, 0.0, 0.0),
                 tool_length_mm: float = 0.0) -> Chain:
    """The chain of a preset with the shared geometry keys (docs/kinematics.md).

    The spin rotary's axis passes through ``rot_point_mm`` and the tilt's through
    ``rot_point_mm + axis_offset_mm`` (LinuxCNC's trt kins: C through the rot-point, A or B
    through rot-point + offset), except on ``b-head-c-table``, whose B pivot is ``rot_point_mm``
    (relative to the spindle nose) and whose C table axis passes through ``axis_offset_mm``.
    ``legacy_offsets_mm`` = (L_ac_z, L_tya_z) or (L_bc_z, L_tyb_z) as docs/model.md section 2 has them.
    """
    (tn, td, ts, tsg, tz), (sn, sd, ss, ssg, sz) = PRESETS[kind]
    rp = np.asarray(rot_point_mm, dtype=float)
    ao = np.asarray(axis_offset_mm, dtype=float)
    L1, L2 = (float(v) for v in legacy_offsets_mm)
    p_tilt, p_spin = (rp, ao) if kind == "b-head-c-table" else (rp + ao, rp)
    p_tilt = p_tilt - np.array([0.0, 0.0, L1])
    tilt = Rotary(tn, td, tuple(float(v) for v in p_tilt), tsg, ts, tz)
    spin = Rotary(sn, sd, tuple(float(v) for v in p_spin), ssg, ss, sz)
    # tables: the trunnion carries the spin table; heads: the spin head carries the fork;
    # head-table: the table rotary first (chain order lists the table side first)
    order = (tilt, spin) if ts == "table" and ss == "table" else (spin, tilt)
    return Chain(order, float(tool_length_mm), (0.0, 0.0, L1 + L2))


_QUARTER = (0.0, 0.5 * math.pi, math.pi, -0.5 * math.pi)


def _snap(x: float) -> float:
    """x as an exact multiple of pi/2 in (-pi, pi] when it is one to round-off (presets keep their bits)."""
    k = round(x / (0.5 * math.pi))
    if abs(x - k * 0.5 * math.pi) < 1e-12:
        return _QUARTER[k % 4]
    return float(x)


@dataclass(frozen=True)
class SpinTiltFrame:
    r"""The two-rotary orientation equation in its canonical frame.

    With o = E O (rows e1, e2, e3: e3 along the spin axis, e1 along the tilt axis at spin zero,
    e2 = e3 × e1) every orthogonal two-rotary chain reads

    .. math:: o = (\sin c' \sin τ, \; -\cos c' \sin τ, \; \cos τ)

    where the tilt reading is τ + ``tilt_zero`` and the spin reading ``lam`` c'. τ is the tool
    axis's angle from the spin axis, so the pole (spin undefined) is τ = 0 and the two branches
    are the signs of τ. On ``ac-table`` E is the identity and o = O (docs/model.md section 2).
    """

    E: np.ndarray
    lam: float
    tilt_zero: float


def _spin_tilt_frame(chain: Chain) -> SpinTiltFrame:
    sp, tl = chain.spin, chain.tilt
    ez = np.array([0.0, 0.0, 1.0])
    # O = R(a_o, s_o α_o) R(a_i, s_i α_i) e_z: table rotations enter transposed (s = -1)
    a_o = np.asarray(sp.direction, dtype=float)
    s_o = -1.0 if sp.side == "table" else 1.0
    rho = 1.0 if a_o @ ez >= -1e-12 else -1.0   # e3 on the tool's side, so the pole is τ = 0
    e3 = rho * a_o
    lam = rho * s_o * sp.sign
    mu = rho * s_o * sp.zero_rad
    a_i = np.asarray(tl.direction, dtype=float)
    s_i = -1.0 if tl.side == "table" else 1.0
    e1 = s_i * tl.sign * a_i                    # a positive tilt reading turns right-handed about e1
    if abs(e1 @ e3) > 1e-9 or abs(e1 @ ez) > 1e-9:
        raise ValueError(f"rotaries {tl.name} and {sp.name}: the inverse kinematics needs the tilt "
                         "axis perpendicular to the spin axis and to the tool axis (non-orthogonal, "
                         "nutating heads are not supported)")
    e2 = np.cross(e3, e1)
    tilt_zero = _snap(math.atan2(float(e2 @ ez), float(e3 @ ez)) - tl.sign * tl.zero_rad)
    # turn (e1, e2) about e3 by the spin's zero angle, so the spin reading is lam c' exactly
    beta = _snap(mu)
    cs = {0.0: (1.0, 0.0), 0.5 * math.pi: (0.0, 1.0), math.pi: (-1.0, 0.0), -0.5 * math.pi: (0.0, -1.0)}
    cb, sb = cs.get(beta, (math.cos(beta), math.sin(beta)))
    E = np.array([cb * e1 + sb * e2, -sb * e1 + cb * e2, e3]) + 0.0
    return SpinTiltFrame(E, float(lam), float(tilt_zero))


@dataclass(frozen=True)
class InverseResult:
    """Machine axes for a sequence of poses, and the indices where C was held at the singularity."""

    q: np.ndarray
    singular: np.ndarray


#: kinematics types a machine file may name: planar, 3-axis, the five-axis presets and ``chain``
KINDS = ("xyz", "xy", *PRESETS, "chain")


@dataclass(frozen=True)
class Kinematics:
    """Kinematic transform of one machine.

    Attributes
    ----------
    kind : ``"xyz"``, ``"xy"``, a preset of :data:`PRESETS` or ``"chain"``.
    offsets_mm : the thesis's pivot offsets (``L_ac_z``, ``L_tya_z`` for ac-table; ``L_bc_z``,
        ``L_tyb_z`` for bc-table); they build the preset chain when ``chain`` is not given.
    tilt_sign : +1 or -1, which of the two tilt solutions the inverse picks (the sign of the
        tool axis's angle τ from the spin axis: A >= 0 or A <= 0 on ac-table) without a
        :class:`BranchPlan`, and the one a plan prefers at a segment's start.
    singular_tilt_rad : below this angle between tool axis and spin axis the spin rotary is
        undefined and held; a tool axis that passes the pole closer than this is taken as
        passing through it.
    tilt_travel_rad : travel of the tilt axis, or None (both signs allowed).
    branch_fixed : the machine file fixed the branch (``tilt_branch``): plans never switch it.
    chain : the rotaries (five-axis kinds); built from the preset when not given.
    """

    kind: str
    offsets_mm: tuple[float, float] = (0.0, 0.0)
    tilt_sign: int = 1
    singular_tilt_rad: float = 1e-5
    tilt_travel_rad: tuple[float, float] | None = None
    branch_fixed: bool = False
    chain: Chain | None = None

    def __post_init__(self):
        if self.chain is None and self.kind in PRESETS:
            object.__setattr__(self, "chain", preset_chain(self.kind, tuple(self.offsets_mm)))

    @property
    def axis_names(self) -> tuple[str, ...]:
        if self.kind == "xyz":
            return ("X", "Y", "Z")
        if self.kind == "xy":
            return ("X", "Y")
        return ("X", "Y", "Z", *self.chain.names)

    @property
    def rotary_names(self) -> tuple[str, ...]:
        return self.axis_names[3:]

    @property
    def five_axis(self) -> bool:
        return len(self.axis_names) == 5

    @cached_property
    def frame(self) -> SpinTiltFrame:
        """The canonical spin/tilt frame of the chain (see :class:`SpinTiltFrame`)."""
        return _spin_tilt_frame(self.chain)

    @property
    def tilt_zero(self) -> float:
        """Tilt reading at which the tool axis lies on the spin axis (0 except on ab-table: 90 deg)."""
        return self.frame.tilt_zero

    # -- the orientation equation in the canonical frame ----------------------------------
    def canon(self, O: np.ndarray) -> np.ndarray:
        """Tool axes (..., 3) in the canonical spin/tilt frame (a copy of O on ac-table)."""
        E = self.frame.E
        if np.array_equal(E, np.eye(3)):
            return np.array(O, dtype=float, copy=True)
        # a signed permutation (every preset) is applied exactly, a general frame by products
        return O[..., 0:1] * E[:, 0] + O[..., 1:2] * E[:, 1] + O[..., 2:3] * E[:, 2]

    def pole_distance(self, O: np.ndarray) -> np.ndarray:
        """sin of the angle between tool axis and spin axis, (n,): 0 at the pole."""
        o = self.canon(np.atleast_2d(O))
        return np.hypot(o[:, 0], o[:, 1])

    def spin_of(self, O: np.ndarray, sign) -> np.ndarray:
        """Spin reading in (-pi, pi] for unit tool axes O (n, 3) on the branch ``sign``."""
        o = self.canon(O)
        c = np.arctan2(sign * o[:, 0], -sign * o[:, 1])
        return c if self.frame.lam > 0 else -c

    def tilt_of(self, O: np.ndarray, sign) -> np.ndarray:
        """Tilt reading for unit tool axes O (n, 3) on the branch ``sign`` (by atan2: exact at the pole)."""
        o = self.canon(O)
        return sign * np.arctan2(np.hypot(o[:, 0], o[:, 1]), o[:, 2]) + self.tilt_zero

    def tilt_from_spin(self, O: np.ndarray, c: np.ndarray) -> np.ndarray:
        """The tilt that, with spin reading c, points the tool closest to O (exactly O where c is O's azimuth)."""
        o = self.canon(O)
        a = c if self.frame.lam > 0 else -c
        proj = o[:, 0] * np.sin(a) - o[:, 1] * np.cos(a)
        return np.arctan2(proj, o[:, 2]) + self.tilt_zero

    # -- rotation and offset as functions of the rotary angles ---------------------------
    def transforms(self, rot: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """M (n, 3, 3), d (n, 3) and the head's rotation M_h (n, 3, 3) at rotary readings ``rot`` (n, 2)."""
        Rt, tt, Rh, th = self.chain.transforms(np.atleast_2d(rot))
        return Rt, tt - th, Rh

    def rotation(self, rot: np.ndarray) -> np.ndarray:
        """M(θ), (n, 3, 3): part frame -> machine frame (the table's rotation), for ``rot`` (n, 2)."""
        return self.transforms(rot)[0]

    def _offset(self, rot):
        return self.transforms(rot)[1]

    def orientation(self, rot: np.ndarray) -> np.ndarray:
        """Tool axis O in the part frame from the rotary angles alone (TCP mode), (n, 3)."""
        M, _, Mh = self.transforms(rot)
        return np.einsum("nji,nj->ni", M, Mh[:, :, 2])

    # -- transforms --------------------------------------------------------------------
    def forward(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Machine axes q (n, k) -> tooltip P (n, 3) [mm] and tool axis O (n, 3)."""
        q = np.atleast_2d(np.asarray(q, dtype=float))
        if not self.five_axis:
            P = np.zeros((q.shape[0], 3))
            P[:, : q.shape[1]] = q
            O = np.zeros_like(P)
            O[:, 2] = 1.0
            return P, O
        M, d, Mh = self.transforms(q[:, 3:5])
        P = np.einsum("nji,nj->ni", M, q[:, :3] - d)
        return P, np.einsum("nji,nj->ni", M, Mh[:, :, 2])

    def inverse(self, P: np.ndarray, O: np.ndarray | None = None, c_start=None,
                s: np.ndarray | None = None) -> InverseResult:
        """Pose -> machine axes, with the spin rotary (C) unwrapped continuously along the sequence.

        Where the tool axis is within ``singular_tilt_rad`` of the spin axis C is undefined; it
        is held at its last defined value (or the first defined one at the start). ``c_start``
        picks the turn of C for the first pose (multi-turn tables); by default the first C lies
        in (-pi, pi].

        ``c_start`` may instead be a segment's :class:`BranchPlan` (see :func:`plan_branches`):
        the poses are then points of that segment at arc lengths ``s`` (sorted; found from the
        poses when not given), and branch, pole crossings and turn of C follow the plan, so
        every sampling of the segment gives the same q(s).
        """
        P = np.atleast_2d(np.asarray(P, dtype=float))
        n = P.shape[0]
        if not self.five_axis:
            k = len(self.axis_names)
            return InverseResult(P[:, :k].copy(), np.zeros(0, dtype=int))
        O = np.atleast_2d(np.asarray(O, dtype=float))
        O = O / np.linalg.norm(O, axis=1, keepdims=True)
        if isinstance(c_start, BranchPlan):
            if not c_start.events:
                c_start, sg = c_start.c0, c_start.sign0
                return replace(self, tilt_sign=sg).inverse(P, O, c_start)
            s = c_start.s_of(P, O) if s is None else np.asarray(s, dtype=float)
            rot, singular = plan_rotaries(self, c_start, O, s)
            M, d, _ = self.transforms(rot)
            return InverseResult(np.column_stack([np.einsum("nij,nj->ni", M, P) + d, rot]), singular)
        sg = self.tilt_sign
        # canonical frame: o = (sin c' sin τ, -cos c' sin τ, cos τ)
        o = self.canon(O)
        tau = sg * np.arccos(np.clip(o[:, 2], -1.0, 1.0))
        c = self.spin_of(O, sg)
        singular = np.flatnonzero(np.abs(np.sin(tau)) < np.sin(self.singular_tilt_rad))
        if singular.size:
            defined = np.ones(n, dtype=bool)
            defined[singular] = False
            if defined.any():
                idx = np.where(defined, np.arange(n), -1)
                idx = np.maximum.accumulate(idx)
                first = int(np.argmax(defined))
                idx[idx < 0] = first
                c = c[idx]
            else:
                c = np.zeros(n)
        c = np.unwrap(c)
        if c_start is not None:
            c = c + 2 * np.pi * np.round((c_start - c[0]) / (2 * np.pi))
        rot = np.stack([tau + self.tilt_zero, c], axis=1)
        M, d, _ = self.transforms(rot)
        return InverseResult(np.column_stack([np.einsum("nij,nj->ni", M, P) + d, rot]), singular)

    def jacobian(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Forward-kinematics Jacobians at q: dP/dq (n, 3, k) [mm per axis unit], dO/dq (n, 3, k)."""
        q = np.atleast_2d(np.asarray(q, dtype=float))
        n, k = q.shape
        if not self.five_axis:
            JP = np.zeros((n, 3, k))
            JP[:, np.arange(k), np.arange(k)] = 1.0
            return JP, np.zeros((n, 3, k))
        rot = q[:, 3:5]
        M, d, Mh = self.transforms(rot)
        rel = q[:, :3] - d
        JP = np.zeros((n, 3, 5))
        JO = np.zeros((n, 3, 5))
        JP[:, :, :3] = np.transpose(M, (0, 2, 1))
        for m, (dM, dtt, dMh, dth) in enumerate(self.chain.dtransforms(rot)):
            dd = dtt - dth
            JP[:, :, 3 + m] = np.einsum("nji,nj->ni", dM, rel) - np.einsum("nji,nj->ni", M, dd)
            JO[:, :, 3 + m] = (np.einsum("nji,nj->ni", dM, Mh[:, :, 2])
                               + np.einsum("nji,nj->ni", M, dMh[:, :, 2]))
        return JP, JO


def _rot_jet(axis: str, t: np.ndarray) -> np.ndarray:
    """Jet (4, n, 3, 3) of an elementary rotation about ``axis`` by the angle jet t (4, n)."""
    from . import jets

    c, s = jets.cos(t), jets.sin(t)
    k = "xyz".index(axis)
    i, j = [m for m in range(3) if m != k]
    # (entries written into one array: stacking nine jets took three times as long)
    out = np.zeros(c.shape + (3, 3))
    out[0, ..., k, k] = 1.0
    out[..., i, i] = c
    out[..., j, j] = c
    # about y the sine's signs are the other way round (z x -> x: R[0, 2] = s)
    sg = -1.0 if axis == "y" else 1.0
    out[..., i, j] = -sg * s
    out[..., j, i] = sg * s
    return out


def _axis_rot_jet(u: tuple, phi: np.ndarray) -> np.ndarray:
    """Jet (4, n, 3, 3) of the rotation about the unit vector u by the angle jet phi (4, n)."""
    from . import jets

    el = _ELEMENTARY.get(tuple(float(v) for v in u))
    if el is not None:
        return _rot_jet(el[0], -phi if el[1] < 0 else phi)
    K = _skew(u)
    K2 = K @ K
    out = jets.sin(phi)[..., None, None] * K - jets.cos(phi)[..., None, None] * K2
    out[0] += np.eye(3) + K2
    return out


def _matmul_jet(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """Jet of the matrix product of two jets of (n, 3, 3) matrices (stacked matmuls: the
    products' outer array of every pair of entries took three times as long)."""
    from . import jets

    return jets.product(np.matmul, A, B)


def _matvec_jet(A: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Jet of A v for jets of (n, 3, 3) matrices and (n, 3) vectors."""
    from . import jets

    return jets.product(lambda a, b: np.einsum("...ij,...j->...i", a, b), A, v)


def _chain_jet(kin: Kinematics, tilt: np.ndarray, spin: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Jets of M (4, n, 3, 3) and d (4, n, 3) from the jets of the tilt and spin readings (4, n)."""
    chain = kin.chain
    readings = (tilt, spin)

    def rot(r):
        th = readings[chain.column(r)]
        phi = th.copy() if r.sign > 0 else -th
        phi[0] = r.angle(th[0])
        return _axis_rot_jet(r.direction, phi)

    n = tilt.shape[1]
    M = None
    for r in chain.table:
        R = rot(r)
        M = R if M is None else _matmul_jet(M, R)
    if M is None:
        M = np.zeros((4, n, 3, 3))
        M[0] = np.eye(3)
    d = np.zeros((4, n, 3))
    d[0] += np.asarray(chain.origin_mm, dtype=float)
    # T_t at P = 0 less the head's lever h, each built from its innermost screw outward:
    # y <- R (y - p) + p
    for side, sgn in ((chain.table, 1.0), (chain.head, -1.0)):
        y = np.zeros((4, n, 3))
        for r in reversed(side):
            p = chain.point(r)
            if not p.any() and not y.any():
                continue
            y[0] -= p
            y = _matvec_jet(rot(r), y)
            y[0] += p
        d = d + sgn * y
    return M, d


def _pole_end_limits(o: np.ndarray, tilt: np.ndarray, c: np.ndarray, singular: np.ndarray,
                     lam: float) -> None:
    r"""Tilt and C jets, in place, at the points where the tool axis sits on the pole but leaves
    it (a segment starting or ending there): their limits from the side the axis moves on.

    With :math:`d = s - s_p` and :math:`o_{xy} = d\,v(d)`, where v = o' + d o''/2 + d^2 o'''/6,
    C is the angle of :math:`E v` and the tilt :math:`σ\,\mathrm{atan2}(|d| |v|, o_z)`: σ the
    branch (the tilt's sign at the nearest point off the pole), E = ±1 whichever puts C closer
    to that point's C, and :math:`|d| = σ E d`. Held instead (a neighbour's value, zero
    derivatives), C would jump at the first servo sample and the tilt would start with a kink.
    """
    from . import jets

    off = np.setdiff1d(np.arange(o.shape[1]), singular)
    if off.size == 0:
        return
    for i in singular:
        v = np.stack([o[1, i], 0.5 * o[2, i], o[3, i] / 3.0, np.zeros(3)])  # the jet of v
        j = off[np.argmin(np.abs(off - i))]
        sigma = float(np.sign(tilt[0, j]))
        if not (np.hypot(v[0, 0], v[0, 1]) > 1e-12 and sigma != 0.0):
            continue  # the axis stays on the pole: C stays held
        best = None
        for E in (1.0, -1.0):
            with np.errstate(divide="ignore", invalid="ignore"):
                cj = jets.atan2(E * v[:, 0:1], -E * v[:, 1:2])[:, 0]
            if lam < 0:
                cj = -cj
            cj[0] += 2 * np.pi * np.round((c[0, j] - cj[0]) / (2 * np.pi))
            if best is None or abs(cj[0] - c[0, j]) < abs(best[1][0] - c[0, j]):
                best = (E, cj)
        E, cj = best
        r = jets.sqrt(jets.mul(v[:, 0:1], v[:, 0:1]) + jets.mul(v[:, 1:2], v[:, 1:2]))[:, 0]
        w = sigma * E * np.array([0.0, r[0], 2.0 * r[1], 3.0 * r[2]])
        c[:, i] = cj
        tilt[:, i] = sigma * jets.atan2(w[:, None], o[:, i, 2:3])[:, 0]


def axes_jet(kin: Kinematics, P_jet: np.ndarray, O_jet: np.ndarray, c_start=None,
             s: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Machine axes and their s-derivatives along a path: q, q', q'', q''' as (4, n, k).

    Values equal :meth:`Kinematics.inverse` (C unwrapped, held at the singularity); the
    derivatives follow exactly from the jets of P(s) and O(s). Where C is held its
    derivatives are zero, as are the tilt's (the tool axis is on the spin axis there); with a
    :class:`BranchPlan` (``c_start``, arc lengths ``s``) the tilt follows from C and O, and
    its derivatives are exact there too (it passes through zero).
    """
    from . import jets

    plan = c_start if isinstance(c_start, BranchPlan) and c_start.events else None
    if isinstance(c_start, BranchPlan) and plan is None:
        kin, c_start = replace(kin, tilt_sign=c_start.sign0), c_start.c0
    if plan is not None and kin.five_axis and s is None:
        s = plan.s_of(P_jet[0], jets.normalize(O_jet)[0])
    inv = kin.inverse(P_jet[0], O_jet[0], c_start=c_start, s=s)
    if not kin.five_axis:
        k = len(kin.axis_names)
        return P_jet[..., :k].copy(), inv.singular
    sg = kin.tilt_sign
    O = jets.normalize(O_jet)
    o = kin.canon(O)
    lam = kin.frame.lam
    # At the pole the derivatives of arccos and atan2 blow up; those points are the singular
    # ones, whose derivatives are set to zero below.
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        if plan is not None:
            c, _ = plan_c_jet(kin, plan, O, np.asarray(s, dtype=float))
            c[0] = inv.q[:, 4]
            a = c if lam > 0 else -c
            proj = jets.mul(o[..., 0], jets.sin(a)) - jets.mul(o[..., 1], jets.cos(a))
            tilt = jets.atan2(proj, o[..., 2])
        else:
            tilt = sg * jets.arccos(o[..., 2])
            c = jets.atan2(sg * o[..., 0], -sg * o[..., 1])
            if lam < 0:
                c = -c
    tilt[0] = inv.q[:, 3]
    c[0] = inv.q[:, 4]
    if inv.singular.size and plan is None:
        for arr in (tilt, c):
            arr[1:, inv.singular] = 0.0
    if inv.singular.size and plan is None:
        # (with a plan, the points on the pole are its crossings, whose C the plan models)
        _pole_end_limits(o, tilt, c, inv.singular, lam)
    M, d = _chain_jet(kin, tilt, c)
    xyz = _matvec_jet(M, P_jet) + d
    q = np.concatenate([xyz, tilt[..., None], c[..., None]], axis=-1)
    return q, inv.singular
