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


class _Problem:
    """The horizon-``N`` QP from rest at 0, scaled, with the terminal rows' derivative in s."""

    def __init__(self, planner: TimeOptimalPlanner, N: int):
        g = planner.grid
        x0 = g.rest_state(0.0)
        R, lo, hi, T, t0, _, scale = planner.horizon_problem(x0, g.rest_state(0.0), N)
        t1 = planner.horizon_problem(x0, g.rest_state(1.0), N)[4] - t0
        self.R, self.lo, self.hi = R * scale[:, None], lo * scale, hi * scale
        self.T, self.t0, self.t1 = T, t0, t1
        self.N, self.ub = N, g.budget

    def active(self, u) -> dict:
        """The active rows of the plan ``u``."""
        y = self.R @ u
        return {"up": np.flatnonzero(self.hi - y <= _ACTIVE),
                "dn": np.flatnonzero(y - self.lo <= _ACTIVE),
                "bu": np.flatnonzero(u >= self.ub * (1 - 1e-9)),
                "bd": np.flatnonzero(u <= -self.ub * (1 - 1e-9))}

    def law(self, sets: dict, s: float):
        r"""The affine law of ``sets`` and its interval around ``s``: ``(lo, hi, u0, u1,
        event)`` with :math:`u(t) = u_0 + t u_1` and ``event`` the change of the active set at
        ``hi`` (``("drop"|"add", kind, index)``), or None (rank-deficient, or ``s`` outside)."""
        N, I = self.N, np.eye(self.N)
        G = np.vstack([self.R[sets["up"]], -self.R[sets["dn"]], I[sets["bu"]], -I[sets["bd"]]])
        bG = np.r_[self.hi[sets["up"]], -self.lo[sets["dn"]],
                   np.full(sets["bu"].size + sets["bd"].size, self.ub)]
        M = np.vstack([self.T, G])
        if M.shape[0] > N or np.linalg.matrix_rank(M) < M.shape[0]:
            return None
        MMt = M @ M.T
        nt = self.T.shape[0]
        mu0 = -np.linalg.solve(MMt, np.r_[self.t0, bG])
        mu1 = -np.linalg.solve(MMt, np.r_[self.t1, np.zeros(G.shape[0])])
        u0, u1 = -M.T @ mu0, -M.T @ mu1
        kinds = ["up"] * sets["up"].size + ["dn"] * sets["dn"].size + \
            ["bu"] * sets["bu"].size + ["bd"] * sets["bd"].size
        idx = np.r_[sets["up"], sets["dn"], sets["bu"], sets["bd"]].astype(int)
        lo, hi, event = -np.inf, np.inf, None

        def bound(a, b, make):      # a + t b >= 0
            nonlocal lo, hi, event
            with np.errstate(divide="ignore", invalid="ignore"):
                t = -a / b
            pos, neg = b > 1e-14, b < -1e-14
            if np.any(pos):
                lo = max(lo, float(np.max(t[pos])))
            if np.any(neg):
                j = int(np.argmin(np.where(neg, t, np.inf)))
                if t[j] < hi:
                    hi, event = float(t[j]), make(j)

        m_in = mu0[nt:], mu1[nt:]
        bound(m_in[0], m_in[1], lambda j: ("drop", kinds[j], int(idx[j])))
        ry0, ry1 = self.R @ u0, self.R @ u1
        for kind, a, b, rows in (
                ("up", self.hi - ry0, -ry1, np.setdiff1d(np.arange(self.R.shape[0]), sets["up"])),
                ("dn", ry0 - self.lo, ry1, np.setdiff1d(np.arange(self.R.shape[0]), sets["dn"])),
                ("bu", self.ub - u0, -u1, np.setdiff1d(np.arange(N), sets["bu"])),
                ("bd", self.ub + u0, u1, np.setdiff1d(np.arange(N), sets["bd"]))):
            bound(a[rows], b[rows], lambda j, kind=kind, rows=rows: ("add", kind, int(rows[j])))
        tol = 1e-9 * max(1.0, abs(s))
        if not (lo <= s + tol and s - tol <= hi):
            return None
        return lo, hi, u0, u1, event

    def clean(self, sets: dict, s: float):
        """Drop weakly active rows whose multiplier has the wrong sign at ``s``, up to 4 times;
        returns the law of the result or None."""
        for _ in range(4):
            law = self.law(sets, s)
            if law is not None:
                return sets, law
            return None
        return None


def _step(sets: dict, event) -> dict:
    op, kind, j = event
    new = {k: v.copy() for k, v in sets.items()}
    new[kind] = (np.setdiff1d(new[kind], [j]) if op == "drop"
                 else np.union1d(new[kind], [j]).astype(int))
    return new


def plan_pieces(planner: TimeOptimalPlanner, s_max: float, s_min: float = 1e-6,
                progress: bool = False) -> tuple[list[PlanPiece], float]:
    r"""Walk the move length from ``s_min`` to ``s_max`` across the critical regions of the
    minimum-time plan from rest at 0 (a 1-D parametric QP, horizon by horizon). At a length
    the planner's plan gives the active set; its affine law and interval follow from the KKT
    system; at the interval's end the active set changes by the event that ends it (a
    multiplier reaching 0: drop the row; a row reaching its bound: add it), and the walk
    goes on. Where that fails (the horizon's feasible set ends, or a degenerate point) the
    planner is asked again just past the end.

    Returns ``(pieces, gap)``: the pieces in order, and the total length (m) they do not
    cover (the steps of :data:`_STEP` where the planner was asked again and its piece starts
    later).
    """
    g = planner.grid
    x0 = g.rest_state(0.0)
    pieces, gap = [], 0.0
    bar = None
    if progress:
        from tqdm import tqdm
        bar = tqdm(total=float(s_max), unit="m", desc="plan pieces",
                   bar_format="{l_bar}{bar}| {n:.4f}/{total:.4f} m")
    planner.reset()
    problems: dict[int, _Problem] = {}
    s, state = float(s_min), None          # state: (problem, sets) carried by the homotopy
    end = None
    while s < s_max:
        law = None
        if state is not None:
            prob, sets = state
            law = prob.law(sets, s)
            if law is not None and law[1] <= s + 1e-12:     # no progress: ask the planner
                law = None
        if law is None:
            t = s if end is None else end + _STEP
            u = planner.minimum_time(x0, t)
            if u is None:
                raise ValueError(f"the move of {t:.9g} m has no plan within "
                                 f"{planner.max_horizon} steps")
            N = len(u)
            prob = problems.setdefault(N, _Problem(planner, N))
            sets = prob.active(np.asarray(u, float))
            law = prob.law(sets, t)
            if law is None:
                if end is not None:
                    gap += _STEP
                end = t
                s = t
                continue
            if end is not None:
                start = end if (pieces and pieces[-1].horizon == N and law[0] <= end) else t
                gap += max(0.0, start - end)
            else:
                start = t
            s = start
        lo, hi, u0, u1, event = law
        b = min(hi, s_max)
        pieces.append(PlanPiece(prob.N, s, b, u0 + s * u1, u0 + b * u1))
        if bar is not None:
            bar.update(b - s)
        end = b
        if b >= s_max or event is None:
            break
        state = (prob, _step(sets, event))
        s = b
    if bar is not None:
        bar.close()
    return pieces, gap
