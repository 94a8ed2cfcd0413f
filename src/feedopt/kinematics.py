r"""Machine kinematics: tool pose (tooltip P, tool axis O) in the part frame <-> machine axes q.

Rotary-table machines share one form. With M(θ) the rotation from part to machine frame and
d(θ) the pivot offset, the tool pointing along machine +Z:

.. math::

    [X, Y, Z]^T = M(θ) P + d(θ), \qquad O = M(θ)^T e_z,
    \qquad P = M^T ([X, Y, Z]^T - d)

``ac-table`` (MODEL.md section 2): :math:`M = R_x(A) R_z(π - C)`,
:math:`d = R_x(A) [0, 0, L_{ac,z}] + [0, 0, L_{tya,z}]`.
``bc-table``: :math:`M = R_y(B) R_z(C)`, :math:`d = R_y(B) [0, 0, L_{bc,z}] + [0, 0, L_{tyb,z}]`.
All functions are vectorised over leading dimension n; angles in rad.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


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


@dataclass(frozen=True)
class InverseResult:
    """Machine axes for a sequence of poses, and the indices where C was held at the singularity."""

    q: np.ndarray
    singular: np.ndarray


@dataclass(frozen=True)
class Kinematics:
    """Kinematic transform of one machine.

    Attributes
    ----------
    kind : ``"xyz"``, ``"xy"``, ``"ac-table"`` or ``"bc-table"``.
    offsets_mm : pivot offsets (``L_ac_z``, ``L_tya_z`` for ac-table; ``L_bc_z``, ``L_tyb_z``
        for bc-table).
    tilt_sign : +1 or -1, which of the two tilt solutions the inverse picks (A >= 0 or A <= 0).
    singular_tilt_rad : below this tilt the rotary C is undefined and held.
    """

    kind: str
    offsets_mm: tuple[float, float] = (0.0, 0.0)
    tilt_sign: int = 1
    singular_tilt_rad: float = 1e-5

    @property
    def axis_names(self) -> tuple[str, ...]:
        return {"xyz": ("X", "Y", "Z"), "xy": ("X", "Y"), "ac-table": ("X", "Y", "Z", "A", "C"),
                "bc-table": ("X", "Y", "Z", "B", "C")}[self.kind]

    @property
    def rotary_names(self) -> tuple[str, ...]:
        return self.axis_names[3:]

    @property
    def five_axis(self) -> bool:
        return len(self.axis_names) == 5

    # -- rotation and offset as functions of the rotary angles ---------------------------
    def _tilt_rot(self, t):
        return _rx(t) if self.kind == "ac-table" else _ry(t)

    def _dtilt_rot(self, t):
        return _drx(t) if self.kind == "ac-table" else _dry(t)

    def _spin(self, c):
        # MODEL.md's M(A, C) is Rx(A) Rz(pi - C): C turns the table the other way round.
        return np.pi - c if self.kind == "ac-table" else c

    @property
    def _dspin(self) -> float:
        return -1.0 if self.kind == "ac-table" else 1.0

    def rotation(self, rot: np.ndarray) -> np.ndarray:
        """M(θ), (n, 3, 3): part frame -> machine frame, for rotary angles ``rot`` (n, 2)."""
        rot = np.atleast_2d(rot)
        return self._tilt_rot(rot[:, 0]) @ _rz(self._spin(rot[:, 1]))

    def _offset(self, rot):
        l1, l2 = self.offsets_mm
        col = self._tilt_rot(rot[:, 0])[..., :, 2]
        return col * l1 + np.array([0.0, 0.0, l2])

    def orientation(self, rot: np.ndarray) -> np.ndarray:
        """Tool axis O in the part frame from the rotary angles alone (TCP mode), (n, 3)."""
        return self.rotation(rot)[:, 2, :]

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
        rot = q[:, 3:5]
        M = self.rotation(rot)
        P = np.einsum("nji,nj->ni", M, q[:, :3] - self._offset(rot))
        return P, M[:, 2, :].copy()

    def inverse(self, P: np.ndarray, O: np.ndarray | None = None, c_start: float | None = None
                ) -> InverseResult:
        """Pose -> machine axes, with C unwrapped continuously along the sequence.

        Where the tilt is below ``singular_tilt_rad`` C is undefined; it is held at its last
        defined value (or the first defined one at the start). ``c_start`` picks the turn of
        C for the first pose (multi-turn tables); by default the first C lies in (-pi, pi].
        """
        P = np.atleast_2d(np.asarray(P, dtype=float))
        n = P.shape[0]
        if not self.five_axis:
            k = len(self.axis_names)
            return InverseResult(P[:, :k].copy(), np.zeros(0, dtype=int))
        O = np.atleast_2d(np.asarray(O, dtype=float))
        O = O / np.linalg.norm(O, axis=1, keepdims=True)
        i, j, kz = O[:, 0], O[:, 1], O[:, 2]
        tilt = self.tilt_sign * np.arccos(np.clip(kz, -1.0, 1.0))
        sg = self.tilt_sign
        if self.kind == "ac-table":
            # O = (sinA sinC, -sinA cosC, cosA)
            c = np.arctan2(sg * i, -sg * j)
        else:
            # O = (-sinB cosC, sinB sinC, cosB)
            c = np.arctan2(sg * j, -sg * i)
        singular = np.flatnonzero(np.abs(np.sin(tilt)) < np.sin(self.singular_tilt_rad))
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
        rot = np.stack([tilt, c], axis=1)
        xyz = np.einsum("nij,nj->ni", self.rotation(rot), P) + self._offset(rot)
        return InverseResult(np.column_stack([xyz, rot]), singular)

    def jacobian(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Forward-kinematics Jacobians at q: dP/dq (n, 3, k) [mm per axis unit], dO/dq (n, 3, k)."""
        q = np.atleast_2d(np.asarray(q, dtype=float))
        n, k = q.shape
        if not self.five_axis:
            JP = np.zeros((n, 3, k))
            JP[:, np.arange(k), np.arange(k)] = 1.0
            return JP, np.zeros((n, 3, k))
        rot = q[:, 3:5]
        t, c = rot[:, 0], self._spin(rot[:, 1])
        R1, R3 = self._tilt_rot(t), _rz(c)
        dR1, dR3 = self._dtilt_rot(t), _drz(c)
        M = R1 @ R3
        dM = (dR1 @ R3, self._dspin * (R1 @ dR3))
        l1, _ = self.offsets_mm
        d_off = (dR1[..., :, 2] * l1, np.zeros((n, 3)))
        rel = q[:, :3] - self._offset(rot)
        JP = np.zeros((n, 3, 5))
        JO = np.zeros((n, 3, 5))
        JP[:, :, :3] = np.transpose(M, (0, 2, 1))
        for m in range(2):
            JP[:, :, 3 + m] = (np.einsum("nji,nj->ni", dM[m], rel)
                               - np.einsum("nji,nj->ni", M, d_off[m]))
            JO[:, :, 3 + m] = dM[m][:, 2, :]
        return JP, JO


def _rot_jet(axis: str, t: np.ndarray) -> np.ndarray:
    """Jet (4, n, 3, 3) of an elementary rotation about ``axis`` by the angle jet t (4, n)."""
    from . import jets

    c, s = jets.cos(t), jets.sin(t)
    one = jets.constant(np.ones_like(t[0]))
    zero = np.zeros_like(c)
    rows = {
        "x": [[one, zero, zero], [zero, c, -s], [zero, s, c]],
        "y": [[c, zero, s], [zero, one, zero], [-s, zero, c]],
        "z": [[c, -s, zero], [s, c, zero], [zero, zero, one]],
    }[axis]
    return np.stack([np.stack(r, axis=-1) for r in rows], axis=-2)


def _matmul_jet(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    from . import jets

    return jets.mul(A[..., :, :, None], B[..., None, :, :]).sum(axis=-2)


def axes_jet(kin: Kinematics, P_jet: np.ndarray, O_jet: np.ndarray, c_start: float | None = None
             ) -> tuple[np.ndarray, np.ndarray]:
    """Machine axes and their s-derivatives along a path: q, q', q'', q''' as (4, n, k).

    Values equal :meth:`Kinematics.inverse` (C unwrapped, held at the singularity); the
    derivatives follow exactly from the jets of P(s) and O(s). Where C is held its
    derivatives are zero, as are the tilt's (the tool axis is vertical there).
    """
    from . import jets

    inv = kin.inverse(P_jet[0], O_jet[0], c_start=c_start)
    if not kin.five_axis:
        k = len(kin.axis_names)
        return P_jet[..., :k].copy(), inv.singular
    sg = kin.tilt_sign
    O = jets.normalize(O_jet)
    # At a vertical tool axis the derivatives of arccos and atan2 blow up; those points are
    # the singular ones, whose derivatives are set to zero below.
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        tilt = sg * jets.arccos(O[..., 2])
        if kin.kind == "ac-table":
            c = jets.atan2(sg * O[..., 0], -sg * O[..., 1])
            spin = -c
            spin[0] = np.pi - inv.q[:, 4]
        else:
            c = jets.atan2(sg * O[..., 1], -sg * O[..., 0])
            spin = c.copy()
            spin[0] = inv.q[:, 4]
    tilt[0] = inv.q[:, 3]
    c[0] = inv.q[:, 4]
    if inv.singular.size:
        for arr in (tilt, c, spin):
            arr[1:, inv.singular] = 0.0
    tilt_axis = "x" if kin.kind == "ac-table" else "y"
    R1 = _rot_jet(tilt_axis, tilt)
    M = _matmul_jet(R1, _rot_jet("z", spin))
    xyz = jets.mul(M, P_jet[..., None, :]).sum(axis=-1)
    l1, l2 = kin.offsets_mm
    xyz = xyz + R1[..., :, 2] * l1
    xyz[0, :, 2] += l2
    q = np.concatenate([xyz, tilt[..., None], c[..., None]], axis=-1)
    return q, inv.singular
