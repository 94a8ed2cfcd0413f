"""The SLP's linear programs: one HiGHS instance per window, each LP started from the basis
the window's last LP ended with.

Consecutive LPs of a window differ little (the rows relinearised at a nearby iterate, a few
rows added or dropped, the trust region moved), so the last optimal basis is nearly optimal:
on the wound test paths a warm start takes a third of the simplex iterations of a start from
the slack basis, which is where ``scipy.optimize.linprog`` (the same HiGHS) starts every time.
"""
from __future__ import annotations

import highspy
import numpy as np
from scipy import linalg, sparse

_S = highspy.HighsBasisStatus
#: HighsBasisStatus by its integer value
_STATUS = (_S.kLower, _S.kBasic, _S.kUpper, _S.kZero, _S.kNonbasic)
_LOWER, _BASIC, _UPPER = 0, 1, 2
_ROWWISE = 2  # HiGHS's MatrixFormat.kRowwise
_MINIMIZE = 1


class WindowLP:
    r"""Solves :math:`\min_d c^T d` subject to :math:`A d \le b`, :math:`l \le d \le u`, again
    and again for one window of the SLP.

    Every row carries a key (the constraint, its component and sign, and the grid point it
    linearises): a row that was in the last LP keeps its basis status, a new row starts basic
    (its slack in the basis). Where rows that were active have left, the basic columns that
    best span the active rows that stayed (a pivoted QR) stay basic and the others go to the
    bound their cost pushes them to, so the basis stays square and well conditioned. A warm
    start HiGHS cannot use is repeated from the slack basis.
    """

    def __init__(self):
        self.highs = highspy.Highs()
        self.highs.setOptionValue("output_flag", False)
        # (the serial dual simplex: no thread pool of HiGHS's beside the --jobs processes)
        self.highs.setOptionValue("threads", 1)
        # presolve of a 60-column LP costs more than it saves, and would discard the basis
        self.highs.setOptionValue("presolve", "off")
        self._basis = None
        #: simplex iterations and warm starts, for the optimizer's statistics
        self.iterations = self.warm = 0

    def solve(self, cost: np.ndarray, A: sparse.csr_matrix | None, b: np.ndarray | None,
              bounds: np.ndarray, keys: np.ndarray | None) -> np.ndarray | None:
        """The optimal d, or None where HiGHS finds none."""
        h = self.highs
        n = cost.size
        if A is None:
            A, b, keys = sparse.csr_matrix((0, n)), np.zeros(0), np.zeros(0, dtype=np.int64)
        A = sparse.csr_matrix(A)
        m = A.shape[0]
        h.passModel(n, m, A.nnz, _ROWWISE, _MINIMIZE, 0.0, np.ascontiguousarray(cost, dtype=float),
                    np.ascontiguousarray(bounds[:, 0], dtype=float), np.ascontiguousarray(bounds[:, 1], dtype=float),
                    np.full(m, -highspy.kHighsInf), np.ascontiguousarray(b, dtype=float),
                    A.indptr[:-1].astype(np.int32), A.indices.astype(np.int32), A.data,
                    np.zeros(n, dtype=np.int32))
        warm = self._basis is not None and self._warm_start(cost, A, keys)
        ok = self._run()
        if warm and not ok:
            h.clearSolver()
            ok = self._run()
        self.warm += bool(warm)
        if not ok:
            self._basis = None
            return None
        basis = h.getBasis()
        order = np.argsort(keys, kind="stable")
        self._basis = (np.fromiter(map(int, basis.col_status), dtype=np.int8, count=n), keys[order],
                       np.fromiter(map(int, basis.row_status), dtype=np.int8, count=m)[order])
        return np.array(h.getSolution().col_value)

    def _run(self) -> bool:
        h = self.highs
        status = h.run()
        self.iterations += h.getInfo().simplex_iteration_count
        return status == highspy.HighsStatus.kOk and h.getModelStatus() == highspy.HighsModelStatus.kOptimal

    def _warm_start(self, cost, A, keys) -> bool:
        cols, last_keys, last_rows = self._basis
        m = keys.size
        if cols.size != cost.size:
            return False
        rows = np.full(m, _BASIC, dtype=np.int8)
        if last_keys.size:
            pos = np.minimum(np.searchsorted(last_keys, keys), last_keys.size - 1)
            found = last_keys[pos] == keys
            rows[found] = last_rows[pos[found]]
        basic = np.flatnonzero(cols == _BASIC)
        active = np.flatnonzero(rows != _BASIC)
        if basic.size > active.size:
            cols = cols.copy()
            if active.size:
                _, _, piv = linalg.qr(A[active][:, basic].toarray(), mode="economic", pivoting=True)
                drop = basic[piv[active.size:]]
            else:
                drop = basic
            cols[drop] = np.where(cost[drop] < 0.0, _UPPER, _LOWER)
        elif basic.size < active.size:
            return False
        basis = highspy.HighsBasis()
        basis.col_status = [_STATUS[i] for i in cols]
        basis.row_status = [_STATUS[i] for i in rows]
        return self.highs.setBasis(basis) == highspy.HighsStatus.kOk
