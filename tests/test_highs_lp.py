"""The lean HiGHS LP of the explicit builder gives linprog's answers, bit for bit."""

import numpy as np
from scipy.optimize import linprog

from flexbeam.outer.highs_lp import solve_lp


def test_solve_lp_equals_linprog():
    rng = np.random.default_rng(3)
    p = 4
    statuses = set()
    for k in range(300):
        m = int(rng.integers(5, 60))
        A = rng.standard_normal((m, p))
        A /= np.linalg.norm(A, axis=1)[:, None]
        b = rng.uniform(0.01, 1.0, m) - (0.8 if k % 3 == 0 else 0.0)
        c = np.r_[np.zeros(p), -1.0]
        Aub = np.hstack([A, np.ones((m, 1))])
        Aeq, beq = (np.r_[A[0], 0.0][None, :], [0.5 * b[0]]) if k % 2 else (None, None)
        ref = linprog(c, A_ub=Aub, b_ub=b, A_eq=Aeq, b_eq=beq,
                      bounds=[(None, None)] * p + [(0, 1.0)], method="highs")
        got = solve_lp(c, Aub, b, Aeq, beq, lb=np.r_[np.full(p, -np.inf), 0.0],
                       ub=np.r_[np.full(p, np.inf), 1.0])
        statuses.add(got.status)
        assert got.status == ref.status
        if ref.status == 0:
            assert np.array_equal(got.x, ref.x) and got.fun == ref.fun
    assert statuses == {0, 2}          # both optimal and infeasible problems were met
