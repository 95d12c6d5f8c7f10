"""A cache of plans (exact, or rest-to-rest with the mirror symmetry of the planning problem): replans at known targets without a solve."""

from __future__ import annotations

import numpy as np

from .timeoptimal import Plan, PlanStatus, TimeOptimalPlanner

__all__ = ["PlanCache", "REST_TOLERANCE", "TARGET_TOLERANCE", "mirror_centre"]

#: A start counts as "at rest at a" when its base velocity and modal states are within this
#: (SI units) of 0 and its base position within it of ``a``: the order of the planner's own
#: terminal tolerance (DAQP primal tolerance 1e-9 on scaled rows), so a plan that ended at a
#: rest state starts the next move from it.
REST_TOLERANCE = 1e-9
#: Targets closer than this (m) are the same target (the rounding of a mirror image 2c - b).
TARGET_TOLERANCE = 1e-12


def mirror_centre(planner: TimeOptimalPlanner) -> float | None:
    r"""The centre :math:`c` of the mirror symmetry :math:`x \mapsto -x + 2c\,e_p`,
    :math:`u \mapsto -u` of the planning problem, or None when the problem does not have it.

    The map sends the grid's dynamics to themselves when the base position is a pure
    integrator (:math:`A_d e_p = e_p`, :math:`E_j e_p = e_p`) and every constrained output
    either ignores the base position or is the base position itself; it sends the constraint
    set to itself when every output range is symmetric about 0 except the base position's,
    which is symmetric about :math:`c`, and the input bound is symmetric (it is: :math:`|u|
    \le \bar u`). Then the least-effort minimum-time plan from rest at :math:`a` to :math:`b`
    is minus the plan from rest at :math:`2c - a` to :math:`2c - b` (the QP is strictly convex:
    its optimum is unique, and the map is a bijection of the feasible sets of equal cost).
    Checked exactly on the grid's arrays (relative 1e-12 on the bounds).
    """
    g = planner.grid
    n = g.n
    e_p = np.zeros(n)
    e_p[-2] = 1.0
    if not np.array_equal(g.Ad[:, -2], e_p) or any(not np.array_equal(E[:, -2], e_p)
                                                     for E in g.E):
        return None
    col = g.H[:, -2]
    rows_p = np.flatnonzero(col != 0)
    if len(rows_p) != 1 or col[rows_p[0]] != 1.0 or np.any(g.H[rows_p[0], :-2] != 0) \
            or g.H[rows_p[0], -1] != 0:
        return None
    i = rows_p[0]
    c = 0.5 * (g.lower[i] + g.upper[i])
    scale = np.maximum(np.abs(g.upper - g.lower), 1e-300)
    other = np.arange(len(g.lower)) != i
    if np.any(np.abs(g.lower[other] + g.upper[other]) > 1e-12 * scale[other]):
        return None
    return float(c)


class PlanCache:
    r"""Optimal plans of one planner, served again instead of solved.

    Exact (``symmetric=False``): the plan found from the start state ``x0`` to ``target``, of
    any status (a fallback too), serves the same ``x0`` (bit for bit) and target; it is the
    solve's own result, so a run that takes its plans from the cache is identical to one that
    solves them (what :meth:`~flexbeam.outer.replanner.Replanner.prepare` relies on).

    Symmetric (``symmetric=True``): rest-to-rest plans keyed by (start position, target). The
    plan for :math:`a 	o b` from rest serves every later :math:`a 	o b` from rest (within
    :data:`REST_TOLERANCE`) and, when the problem is mirror symmetric about :math:`c`
    (:func:`mirror_centre`), the move :math:`2c - a 	o 2c - b` with the inputs negated: a
    square wave between two positions, or a return move, is planned once. The served plan is
    the same optimum as a new solve up to the solver's tolerance (1e-13 V measured), not its
    bits: a closed loop with quantised sensors and a switching law can amplify such a
    difference to a few sensor quanta (tests/test_plan_cache.py), so it is an option.

    Symmetric: only plans with status ``optimal`` are stored, and the grid states of a served
    plan are recomputed from the actual start.

    Parameters
    ----------
    planner : TimeOptimalPlanner
    symmetric : bool
    """

    def __init__(self, planner: TimeOptimalPlanner, symmetric: bool = False):
        self.planner = planner
        self.symmetric = bool(symmetric)
        self.centre = mirror_centre(planner) if self.symmetric else None
        self._plans: dict = {}
        #: Plans served from the cache: exact and mirrored.
        self.hits = {"exact": 0, "mirror": 0}

    def __len__(self) -> int:
        return len(self._plans)

    def exact_plans(self) -> list[tuple[np.ndarray, float, Plan]]:
        """Exact cache: its entries as ``(x0, target, plan)``, in the order stored."""
        if self.symmetric:
            raise ValueError("exact_plans: a symmetric cache keeps inputs, not plans")
        return [(np.frombuffer(x0, dtype=float).copy(), t, plan)
                for (x0, t), plan in self._plans.items()]

    @staticmethod
    def rest_position(x0) -> float | None:
        """The base position of ``x0`` if it is a rest state (within the tolerance)."""
        x0 = np.asarray(x0, dtype=float)
        if np.all(np.abs(x0[:-2]) <= REST_TOLERANCE) and abs(x0[-1]) <= REST_TOLERANCE:
            return float(x0[-2])
        return None

    def _find(self, a: float, b: float):
        for (a0, b0), u in self._plans.items():
            if abs(b0 - b) <= TARGET_TOLERANCE and abs(a0 - a) <= REST_TOLERANCE:
                return u
        return None

    def _served(self, x0, u, target: float, how: str) -> Plan:
        self.hits[how] += 1
        return Plan(u=u.copy(), x=self.planner.states(np.asarray(x0, dtype=float), u),
                    sample_period=self.planner.grid.Ts, target=float(target),
                    status=PlanStatus.OPTIMAL, message=f"plan cache ({how})")

    def lookup(self, x0, target: float) -> Plan | None:
        """The cached plan from ``x0`` to rest at ``target``, or None."""
        if not self._plans:
            return None
        if not self.symmetric:             # the solve's own result, whatever its status
            hit = self._plans.get((np.asarray(x0, dtype=float).tobytes(), float(target)))
            if hit is not None:
                self.hits["exact"] += 1
            return hit
        a = self.rest_position(x0)
        if a is None:
            return None
        u = self._find(a, float(target))
        if u is not None:
            return self._served(x0, u, target, "exact")
        if self.centre is not None:
            m = self._find(2 * self.centre - a, 2 * self.centre - float(target))
            if m is not None:
                return self._served(x0, -m, target, "mirror")
        return None

    def store(self, x0, plan: Plan, target: float | None = None) -> None:
        """Keep ``plan`` (asked for ``target``, default its own): exact, any plan; symmetric,
        an optimal plan from a rest state."""
        if not self.symmetric:
            key = (np.asarray(x0, dtype=float).tobytes(),
                   float(plan.target if target is None else target))
            self._plans[key] = plan
            return
        if plan.status != PlanStatus.OPTIMAL or plan.steps == 0:
            return
        a = self.rest_position(x0)
        if a is not None:
            self._plans[(a, float(plan.target))] = np.array(plan.u, dtype=float)

    def solve(self, x0, target: float) -> Plan:
        """:meth:`lookup`, else the planner's solve (stored when it qualifies)."""
        plan = self.lookup(x0, target)
        if plan is None:
            plan = self.planner.solve(x0, target)
            self.store(x0, plan, target)
        return plan
