"""Small dense LPs by the HiGHS that scipy ships, without linprog's per-call overhead."""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

__all__ = ["LPResult", "solve_lp"]


@dataclass(frozen=True)
class LPResult:
    """The result of :func:`solve_lp`.

    Attributes
    ----------
    status : int
        As :func:`scipy.optimize.linprog`: 0 optimal, 2 infeasible, 3 unbounded, 4 other.
    x : ndarray or None
        The optimiser (status 0).
    fun : float or None
        The optimal value (status 0).
    """

    status: int
    x: np.ndarray | None
    fun: float | None


@lru_cache(maxsize=1)
def _core():
    """scipy's HiGHS bindings and one options object of ``linprog(method="highs")``'s
    defaults, or None (another scipy: :func:`solve_lp` then calls ``linprog``)."""
    try:
        import scipy.optimize._highspy._core as h
        from scipy.optimize._highspy._core import simplex_constants as s_c

        opts = h.HighsOptions()
        # the options linprog(method="highs") sets, with its default values
        opts.presolve = "on"
        opts.solver = "choose"
        opts.highs_debug_level = h.HighsDebugLevel.kHighsDebugLevelNone
        opts.log_to_console = False
        opts.output_flag = False
        opts.simplex_strategy = s_c.SimplexStrategy.kSimplexStrategyDual
        return h, opts
    except (ImportError, AttributeError, TypeError):
        return None


_FEAS_TOL = np.sqrt(1e-9) * 10      # linprog's test of a returned solution


def solve_lp(c, A_ub, b_ub, A_eq=None, b_eq=None, lb=None, ub=None) -> LPResult:
    r"""``min c'x`` s.t. ``A_ub x <= b_ub``, ``A_eq x = b_eq``, ``lb <= x <= ub`` (None:
    unbounded), dense, with the HiGHS of :func:`scipy.optimize.linprog` and the options of
    ``method="highs"``: the same model, options and solver as ``linprog``, so the same
    answer, without its per-call parsing and option checks (which cost about twice the
    solve on the explicit law's LPs of 5 variables and some 50 rows). The solution is
    checked as ``linprog`` does (residuals within ``sqrt(1e-9) * 10``; else status 4).

    Parameters
    ----------
    c : array_like, (n,)
    A_ub : array_like, (m, n)
    b_ub : array_like, (m,)
    A_eq : array_like, (k, n), optional
    b_eq : array_like, (k,), optional
    lb, ub : array_like, (n,), optional
        Bounds of ``x`` (``-inf``/``inf`` allowed).

    Returns
    -------
    LPResult
    """
    core = _core()
    c = np.asarray(c, float)
    n = c.size
    lb = np.full(n, -np.inf) if lb is None else np.asarray(lb, float)
    ub = np.full(n, np.inf) if ub is None else np.asarray(ub, float)
    A_ub, b_ub = np.asarray(A_ub, float), np.asarray(b_ub, float)
    if A_eq is None:
        A_eq, b_eq = np.zeros((0, n)), np.zeros(0)
    A_eq, b_eq = np.asarray(A_eq, float), np.asarray(b_eq, float)
    if core is None:
        from scipy.optimize import linprog

        res = linprog(c, A_ub=A_ub, b_ub=b_ub, A_eq=A_eq if len(b_eq) else None,
                      b_eq=b_eq if len(b_eq) else None, bounds=np.c_[lb, ub],
                      method="highs")
        return LPResult(int(res.status), res.x if res.status == 0 else None,
                        float(res.fun) if res.status == 0 else None)
    h, opts = core
    inf = h.kHighsInf
    A = np.vstack([A_ub, A_eq])
    # column-wise (CSC) without the zero entries, as linprog's csc_array
    nz = A.T != 0.0
    lp = h.HighsLp()
    lp.num_col_ = n
    lp.num_row_ = A.shape[0]
    lp.a_matrix_.num_col_ = n
    lp.a_matrix_.num_row_ = A.shape[0]
    lp.a_matrix_.format_ = h.MatrixFormat.kColwise
    lp.col_cost_ = c
    lp.col_lower_ = np.clip(lb, -inf, inf)
    lp.col_upper_ = np.clip(ub, -inf, inf)
    lp.row_lower_ = np.r_[np.full(len(b_ub), -inf), b_eq]
    lp.row_upper_ = np.r_[b_ub, b_eq]
    lp.a_matrix_.start_ = np.r_[0, np.cumsum(nz.sum(axis=1))].astype(np.int32)
    lp.a_matrix_.index_ = np.nonzero(nz)[1].astype(np.int32)
    lp.a_matrix_.value_ = A.T[nz]
    highs = h._Highs()
    if highs.passOptions(opts) == h.HighsStatus.kError or \
            highs.passModel(lp) == h.HighsStatus.kError or \
            highs.run() == h.HighsStatus.kError:
        return LPResult(4, None, None)
    status = highs.getModelStatus()
    if status == h.HighsModelStatus.kInfeasible:
        return LPResult(2, None, None)
    if status in (h.HighsModelStatus.kUnbounded, h.HighsModelStatus.kUnboundedOrInfeasible):
        return LPResult(3, None, None)
    if status != h.HighsModelStatus.kOptimal:
        return LPResult(4, None, None)
    x = np.array(highs.getSolution().col_value)
    fun = float(highs.getInfo().objective_function_value)
    if (np.isnan(x).any() or np.any(x < lb - _FEAS_TOL) or np.any(x > ub + _FEAS_TOL)
            or np.any(A_ub @ x - b_ub > _FEAS_TOL)
            or np.any(np.abs(A_eq @ x - b_eq) > _FEAS_TOL)):
        return LPResult(4, None, None)
    return LPResult(0, x, fun)
