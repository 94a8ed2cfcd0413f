"""Golden NC programs compared for structure exactly and for numbers within the optimizer's tolerance.

The optimizer's last digits depend on the CPU and the BLAS/LAPACK build (HiGHS, the spline
solves), so a program written on another machine differs in its F words (seen: predicted cycle
time 1.952 s against 1.948 s, 2.1e-3 apart). What must not differ is checked exactly:

* the line count, and line by line its kind: comments, ``%`` tape marks, blocks;
* every block's words: letters in order, the decimals of every number, and the values of
  every word that is not an axis or feed word (G/M codes and the modal state they set, N, S, T);
* comments and non-motion lines character for character, except the numbers inside comments
  (integers exact, decimals within the cycle-time tolerance: the header's predicted times).

The numbers are compared within a tolerance derived from the optimizer's convergence test
(``feedopt.slp.solve``): a solve stops once a sweep over its windows gains less than
``5 * tol`` of the cycle time (``tol`` = 2e-4, the SLP's relative cycle-time tolerance), so two
runs whose arithmetic differs in the last bits may stop up to that far apart. A schedule goes
through 1 + ``REFINE_ROUNDS`` (optimize.refine) + ``verify_rounds`` (the guarantee loop) such
solves, and their differences may add:

    CYCLE_REL_TOL = 5 * tol * (1 + REFINE_ROUNDS + verify_rounds)      (= 1e-2 today)

From it, with T the program's total feed time:

* total feed time: |T_actual - T_expected| <= CYCLE_REL_TOL * T;
* F words: a block's duration (G93: 60 / F; G94: 60 * block length / F) may differ by the
  whole cycle-time difference, |dt_actual - dt_expected| <= CYCLE_REL_TOL * T, plus one unit in
  the last written digit of F;
* axis words: CL points are geometry, but a block end between them sits where the feed profile
  put it, and may move by up to CYCLE_REL_TOL * T in time; along the path an axis moves at most
  at its rate over the adjacent blocks (from the expected program), so the tolerance is that
  rate * CYCLE_REL_TOL * T, plus one unit in the last written digit.

``FEEDOPT_UPDATE_GOLDEN=1`` rewrites the golden file with the actual program instead.
"""
from __future__ import annotations

import inspect
import os
import re
from pathlib import Path

from feedopt.slp import solve
from feedopt.refine import REFINE_ROUNDS
from feedopt.pipeline import RunOptions

#: the SLP's relative cycle-time tolerance (slp.solve's ``tol``)
SLP_TOL = inspect.signature(solve).parameters["tol"].default
#: a solve stops when a sweep gains less than this fraction of the cycle time
SWEEP_TOL = 5 * SLP_TOL
#: relative tolerance of cycle and block times between two machines (see the module docstring)
CYCLE_REL_TOL = SWEEP_TOL * (1 + REFINE_ROUNDS + RunOptions().verify_rounds)

_WORD = re.compile(r"([A-Z])\s*([-+]?(?:\d+\.?\d*|\.\d+))", re.I)
_NUMBER = re.compile(r"[-+]?\d+(?:\.\d+)?")
_AXES = "XYZABCUVW"
_LINEAR = "XYZUVW"


def _words(line: str) -> list[tuple[str, str]] | None:
    """(letter, number text) of a block made only of words, or None for any other line."""
    code = line.strip()
    if not code or code.startswith(("(", "%", ";")):
        return None
    words = _WORD.findall(code)
    if "".join(a + b for a, b in words).replace(" ", "") != code.replace(" ", "").upper():
        return None
    return [(a.upper(), b) for a, b in words]


def _decimals(num: str) -> int:
    return len(num.split(".", 1)[1]) if "." in num else -1


def _unit(num: str) -> float:
    d = _decimals(num)
    return 10.0 ** -d if d > 0 else 1.0


def _timeline(lines: list[str]) -> list[dict]:
    """Per line: its words, the feed mode, and for feed blocks the duration and axis rates."""
    out = []
    mode, feed_mode = None, "G94"
    pos: dict[str, float] = {}
    for ln in lines:
        w = _words(ln)
        rec = {"words": w, "dt": None, "rate": {}}
        if w:
            for a, b in w:
                if a == "G" and float(b) in (0, 1, 2, 3):
                    mode = int(float(b))
                elif a == "G" and float(b) in (93, 94):
                    feed_mode = f"G{int(float(b))}"
            new = {a: float(b) for a, b in w if a in _AXES}
            f = next((float(b) for a, b in w if a == "F"), None)
            if mode in (1, 2, 3) and f and new:
                if feed_mode == "G93":
                    dt = 60.0 / f
                else:
                    length = sum((new.get(a, pos.get(a, 0.0)) - pos.get(a, 0.0)) ** 2 for a in _LINEAR) ** 0.5
                    dt = 60.0 * length / f
                rec["dt"], rec["feed_mode"] = dt, feed_mode
                if dt > 0:
                    rec["rate"] = {a: abs(v - pos.get(a, v)) / dt for a, v in new.items()}
            pos.update(new)
        out.append(rec)
    return out


def compare_programs(actual: str, expected: str, rel_tol: float = CYCLE_REL_TOL) -> list[str]:
    """Differences between two NC programs (empty when they match), one message each."""
    a_lines, e_lines = actual.splitlines(), expected.splitlines()
    if len(a_lines) != len(e_lines):
        return [f"{len(a_lines)} lines, expected {len(e_lines)}"]
    diffs: list[str] = []
    ta, te = _timeline(a_lines), _timeline(e_lines)
    T = sum(r["dt"] for r in te if r["dt"])
    T_act = sum(r["dt"] for r in ta if r["dt"])
    if abs(T_act - T) > rel_tol * T:
        diffs.append(f"total feed time {T_act:.6g} s, expected {T:.6g} s (tolerance {rel_tol:.3g} relative)")
    dt_tol = rel_tol * T
    for k, (la, le) in enumerate(zip(a_lines, e_lines)):
        where = f"line {k + 1}"
        wa, we = ta[k]["words"], te[k]["words"]
        if we is None or wa is None:
            if (we is None) != (wa is None):
                diffs.append(f"{where}: {la!r}, expected {le!r}")
                continue
            # comments, tape marks and other lines: text exact, numbers in comments within tolerance
            na, ne = _NUMBER.findall(la), _NUMBER.findall(le)
            if _NUMBER.sub("#", la) != _NUMBER.sub("#", le) or len(na) != len(ne):
                diffs.append(f"{where}: {la!r}, expected {le!r}")
                continue
            for x, y in zip(na, ne):
                if "." not in y or _decimals(x) != _decimals(y):
                    if x != y:
                        diffs.append(f"{where}: {x} in {la!r}, expected {y}")
                elif abs(float(x) - float(y)) > rel_tol * abs(float(y)) + _unit(y):
                    diffs.append(f"{where}: {x} in {la!r}, expected {y} (tolerance {rel_tol:.3g} relative)")
            continue
        if [w[0] for w in wa] != [w[0] for w in we]:
            diffs.append(f"{where}: words {la!r}, expected {le!r}")
            continue
        rec_e = te[k]
        for (letter, x), (_, y) in zip(wa, we):
            if _decimals(x) != _decimals(y):
                diffs.append(f"{where}: {letter}{x} written with other decimals than {letter}{y}")
            elif letter == "F" and rec_e["dt"] is not None:
                dt_e = rec_e["dt"]
                dt_a = dt_e * float(y) / float(x) if float(x) > 0 else float("inf")
                slack = dt_tol + dt_e * _unit(y) / float(y)
                if abs(dt_a - dt_e) > slack:
                    diffs.append(f"{where}: F{x} ({dt_a * 1000:.3f} ms), expected F{y} ({dt_e * 1000:.3f} ms; "
                                 f"tolerance {slack * 1000:.3f} ms)")
            elif letter in _AXES:
                # the block ending here and the one starting here
                rates = [r["rate"].get(letter, 0.0) for r in te[k:k + 2]]
                tol = _unit(y) + max(rates) * dt_tol if rec_e["dt"] is not None else _unit(y)
                if abs(float(x) - float(y)) > tol:
                    diffs.append(f"{where}: {letter}{x}, expected {letter}{y} (tolerance {tol:.4g})")
            elif x != y and float(x) != float(y):
                diffs.append(f"{where}: {letter}{x}, expected {letter}{y}")
    return diffs


def assert_golden(actual: str, golden: Path, rel_tol: float = CYCLE_REL_TOL) -> None:
    """Compare a program with its golden file, or rewrite the file with FEEDOPT_UPDATE_GOLDEN=1."""
    if os.environ.get("FEEDOPT_UPDATE_GOLDEN"):
        golden.write_text(actual if actual.endswith("\n") else actual + "\n")
        return
    diffs = compare_programs(actual, golden.read_text(), rel_tol)
    assert not diffs, (f"{golden.name} differs ({len(diffs)}; regenerate with FEEDOPT_UPDATE_GOLDEN=1 "
                       "if the change is intended):\n" + "\n".join(diffs[:20]))
