"""The window LP (HiGHS with warm starts) against independent solutions."""
import itertools

import numpy as np
import pytest
from scipy import optimize, sparse

from feedopt.lp import WindowLP


def _vertex_optimum(c, A, b, bounds):
    """Brute force for a 2-variable LP: the best feasible intersection of two constraint lines."""
    lines = [(row, rhs) for row, rhs in zip(A, b)]
    for j in range(2):
        e = np.eye(2)[j]
        lines += [(e, bounds[j, 1]), (-e, -bounds[j, 0])]
    best = np.inf
    for (r1, b1), (r2, b2) in itertools.combinations(lines, 2):
        M = np.array([r1, r2])
        if abs(np.linalg.det(M)) < 1e-12:
            continue
        x = np.linalg.solve(M, [b1, b2])
        if np.all(A @ x <= b + 1e-9) and np.all(x >= bounds[:, 0] - 1e-9) and np.all(x <= bounds[:, 1] + 1e-9):
            best = min(best, float(c @ x))
    return best


def _random_lp(rng, n, m):
    A = rng.normal(size=(m, n))
    A[rng.random((m, n)) < 0.5] = 0.0
    b = rng.random(m)  # d = 0 is feasible, as in the SLP
    width = 0.2 + rng.random(n)
    bounds = np.column_stack([-width, width])
    return rng.normal(size=n), A, b, bounds


def test_two_variables_match_the_best_vertex():
    rng = np.random.default_rng(1)
    for _ in range(30):
        c, A, b, bounds = _random_lp(rng, 2, 6)
        d = WindowLP().solve(c, sparse.csr_matrix(A), b, bounds, np.arange(6))
        assert d is not None
        assert c @ d == pytest.approx(_vertex_optimum(c, A, b, bounds), abs=1e-9)
        assert np.all(A @ d <= b + 1e-7)


def test_warm_started_sequence_matches_cold_solves_in_fewer_iterations():
    """A window's LPs: relinearised rows, rows leaving and joining, a moving trust region.
    Each warm-started LP has the optimum scipy's linprog (the same HiGHS, from the slack
    basis every time) finds."""
    rng = np.random.default_rng(7)
    n, m = 40, 300
    c, A, b, bounds = _random_lp(rng, n, m)
    keys = np.arange(m) * 10
    chained = WindowLP()
    cold_iterations = 0
    for k in range(12):
        keep = rng.random(keys.size) > 0.1                    # some rows leave
        new = rng.normal(size=(15, n))                        # some join
        A = np.vstack([A[keep] * (1 + 0.02 * rng.normal(size=(keep.sum(), n))), new])
        b = np.concatenate([b[keep], rng.random(15)])
        keys = np.concatenate([keys[keep], 10 * (m + 15 * k + np.arange(15)) + 1])
        bounds = bounds * (0.8 + 0.4 * rng.random((n, 1)))
        c = c + 0.05 * rng.normal(size=n)
        order = rng.permutation(keys.size)                    # rows come in any order
        A, b, keys = A[order], b[order], keys[order]
        d = chained.solve(c, sparse.csr_matrix(A), b, bounds, keys)
        ref = optimize.linprog(c, A_ub=A, b_ub=b, bounds=bounds, method="highs-ds")
        cold = WindowLP()
        assert cold.solve(c, sparse.csr_matrix(A), b, bounds, keys) is not None
        cold_iterations += cold.iterations
        assert ref.status == 0 and d is not None
        assert c @ d == pytest.approx(ref.fun, rel=1e-9, abs=1e-12)
        assert np.all(A @ d <= b + 1e-7)
        assert np.all(d >= bounds[:, 0] - 1e-9) and np.all(d <= bounds[:, 1] + 1e-9)
    assert chained.warm == 11
    assert chained.iterations < 0.7 * cold_iterations


def test_infeasible_lp_gives_none_and_the_next_starts_cold():
    lp = WindowLP()
    A = sparse.csr_matrix(np.array([[1.0, 0.0], [-1.0, 0.0]]))
    bounds = np.array([[-1.0, 1.0], [-1.0, 1.0]])
    assert lp.solve(np.array([1.0, 1.0]), A, np.array([-0.5, -0.5]), bounds, np.arange(2)) is None
    d = lp.solve(np.array([1.0, 1.0]), A, np.array([0.5, 0.5]), bounds, np.arange(2))
    assert d == pytest.approx([-0.5, -1.0])


def test_no_rows_puts_every_variable_on_the_bound_its_cost_favours():
    d = WindowLP().solve(np.array([1.0, -2.0, 0.5]), None, None,
                         np.array([[-1.0, 2.0], [-3.0, 4.0], [0.0, 0.0]]), None)
    assert d == pytest.approx([-1.0, 4.0, 0.0])
