"""Every rest-to-rest plan at once: the least-effort minimum-time plan as an exact function of the move length."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .timeoptimal import TimeOptimalPlanner

__all__ = ["PlanPiece", "plan_pieces"]

_ACTIVE = 1e-7      # scaled slack under which a row counts as active
_STEP = 1e-9        # m: how far past a piece's end the next one is looked for


@dataclass(frozen=True)
class PlanPiece:
    r"""One critical region of the horizon-:math:`N` plan along the move length :math:`s`:
    on :math:`[s_0, s_1]` the plan is :math:`u(s) = u_0 + (s - s_0)\,\dot u`, exactly.

    Attributes
    ----------
    horizon : int
    s0, s1 : float
        The piece (m), :math:`s_0 \le s_1`.
    u0, u1 : ndarray (horizon,)
        The plan at both ends (V per planning step).
    """

    horizon: int
    s0: float
    s1: float
    u0: np.ndarray
    u1: np.ndarray


def _region(planner: TimeOptimalPlanner, N: int, u: np.ndarray, s: float):
    r"""The affine law of the active set of ``u`` (the plan of length ``s``) and the interval
    of lengths on which it is optimal: primal feasibility of every row and
    :math:`\mu \ge 0` on the active inequalities. Returns ``(lo, hi, law)`` with
    ``law(t)`` the plan at ``t``, or None when the KKT system is degenerate."""
    g = planner.grid
    x0 = g.rest_state(0.0)
    R, lo, hi, T, t_lo, _, scale = planner.horizon_problem(x0, g.rest_state(s), N)
    # the terminal rows are T u = s e (from rest at 0): e is their derivative in s
    e = (t_lo - planner.horizon_problem(x0, g.rest_state(0.0), N)[4]) / s if s else None
    if e is None:
        return None
    Rs, los, his = R * scale[:, None], lo * scale, hi * scale
    ub = g.budget
    y = Rs @ u
    up = np.flatnonzero(his - y <= _ACTIVE)
    dn = np.flatnonzero(y - los <= _ACTIVE)
    bu = np.flatnonzero(u >= ub * (1 - 1e-9))
    bd = np.flatnonzero(u <= -ub * (1 - 1e-9))
    I = np.eye(N)
    for _ in range(4):
        # oriented rows sigma r u <= sigma b (active) and the equalities T u = s e
        G = np.vstack([Rs[up], -Rs[dn], I[bu], -I[bd]])
        bG = np.r_[his[up], -los[dn], np.full(bu.size, ub), np.full(bd.size, ub)]
        M = np.vstack([T, G])
        if np.linalg.matrix_rank(M) < M.shape[0]:
            return None
        MMt = M @ M.T
        b0 = np.r_[np.zeros(T.shape[0]), bG]
        b1 = np.r_[e, np.zeros(G.shape[0])]
        mu0 = -np.linalg.solve(MMt, b0)
        mu1 = -np.linalg.solve(MMt, b1)
        mu_s = mu0 + s * mu1
        neg = np.flatnonzero(mu_s[T.shape[0]:] < -1e-9 * max(1.0, np.abs(mu_s).max()))
        if neg.size == 0:
            break
        # a weakly active row with the wrong sign: drop it and solve again
        keep = np.ones(G.shape[0], bool)
        keep[neg] = False
        sets = [up, dn, bu, bd]
        cuts = np.cumsum([0] + [x.size for x in sets])
        up, dn, bu, bd = (x[keep[cuts[i]:cuts[i + 1]]] for i, x in enumerate(sets))
    else:
        return None
    u0 = -M.T @ mu0
    u1 = -M.T @ mu1
    lo_s, hi_s = -np.inf, np.inf

    def clip(a, b):        # a + t b >= 0 for t in [lo_s, hi_s]
        nonlocal lo_s, hi_s
        pos, neg_ = b > 1e-15, b < -1e-15
        if np.any(pos):
            lo_s = max(lo_s, float(np.max(-a[pos] / b[pos])))
        if np.any(neg_):
            hi_s = min(hi_s, float(np.min(-a[neg_] / b[neg_])))

    ineq = slice(T.shape[0], None)
    clip(mu0[ineq], mu1[ineq])
    # every row and bound, active or not, stays feasible (the active ones hold with equality)
    ry0, ry1 = Rs @ u0, Rs @ u1
    clip(his - ry0, -ry1)
    clip(ry0 - los, ry1)
    clip(ub - u0, -u1)
    clip(ub + u0, u1)
    tol = 1e-9 * max(1.0, abs(s))
    if not (lo_s <= s + tol and s - tol <= hi_s):
        return None
    return lo_s, hi_s, (lambda t, u0=u0, u1=u1: u0 + t * u1)


def plan_pieces(planner: TimeOptimalPlanner, s_max: float, s_min: float = 1e-6,
                progress: bool = False) -> tuple[list[PlanPiece], float]:
    r"""Walk the move length from ``s_min`` to ``s_max`` across the critical regions of the
    minimum-time plan from rest at 0 (a 1-D parametric QP, horizon by horizon): at each
    length, the planner's plan gives the active set; its affine law and interval follow from
    the KKT system; the walk goes on just past the interval's end.

    Returns ``(pieces, gap)``: the pieces in order, and the total length (m) not covered by
    them (the steps of :data:`_STEP` past an end where the next piece starts later, and
    degenerate points, each stepped over).
    """
    s, pieces, gap = float(s_min), [], 0.0
    prev = None                     # (horizon, end) of the last piece
    bar = None
    if progress:
        from tqdm import tqdm
        bar = tqdm(total=s_max, unit="m", desc="plan pieces", bar_format="{l_bar}{bar}| {n:.3f}/{total:.3f} m")
    planner.reset()
    g = planner.grid
    while s < s_max:
        u = planner.minimum_time(g.rest_state(0.0), s)
        if u is None:
            raise ValueError(f"the move of {s:.9g} m has no plan within {planner.max_horizon} steps")
        N = len(u)
        reg = _region(planner, N, np.asarray(u, float), s)
        if reg is None:                  # a degenerate point: step over it
            nxt = s + _STEP
        else:
            lo, hi, law = reg
            # the same horizon's law reaching back to the last end covers the step between
            a = prev[1] if (prev is not None and prev[0] == N and lo <= prev[1]) else s
            if prev is not None:
                gap += max(0.0, a - prev[1])
            b = min(hi, s_max)
            pieces.append(PlanPiece(N, a, b, law(a), law(b)))
            prev = (N, b)
            nxt = b + _STEP
        if bar is not None:
            bar.update(min(nxt, s_max) - s)
        s = nxt
    if bar is not None:
        bar.close()
    return pieces, gap
