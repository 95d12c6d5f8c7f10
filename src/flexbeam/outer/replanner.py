"""The online replanning algorithm (30)-(31): every period T, propagate x_r and fetch the next u_r."""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from .timeoptimal import Plan, PlanStatus, TimeOptimalPlanner

__all__ = ["Segment", "Replanner"]


def _plans_as_arrays(cache) -> dict:
    """The exact cache's plans as named arrays (for :func:`flexbeam.cache.cached_arrays`)."""
    plans = cache.exact_plans()
    out = {"count": len(plans)}
    for i, (x0, t, plan) in enumerate(plans):
        out.update({f"x0_{i}": x0, f"target_{i}": t,
                    f"u_{i}": plan.u, f"x_{i}": plan.x, f"Ts_{i}": plan.sample_period,
                    f"plan_target_{i}": plan.target, f"status_{i}": str(plan.status),
                    f"time_{i}": plan.solve_time_s, f"solves_{i}": plan.solves,
                    f"message_{i}": str(plan.message)})
    return out


@dataclass(frozen=True)
class Segment:
    r"""The reference over one outer period :math:`[kT, (k+1)T]`.

    Attributes
    ----------
    k : int
        Period index.
    x_start : ndarray (n,)
        :math:`x_r(kT)`.
    u : ndarray (T/T_s,)
        :math:`u_r` on each planning interval of the period (V).
    target : float
        :math:`p_{ed}` the segment heads for.
    status : str
        Status of the plan it was taken from (:class:`~flexbeam.outer.timeoptimal.PlanStatus`).
    latency_s : float
        Time spent producing it (0 for a plain continuation).
    """

    k: int
    x_start: np.ndarray
    u: np.ndarray
    target: float
    status: str
    latency_s: float = 0.0
    message: str = ""


class Replanner:
    r"""The outer loop of section VI at period :math:`T`.

    * Initialisation: :math:`u_r = 0` on :math:`[0, T]`, :math:`x_r(0) = x(0)`.
    * Period :math:`k`: (30) propagate :math:`x_r` exactly over :math:`[kT, (k+1)T]` with the
      current segment; (31) fetch :math:`u_r` on :math:`[(k+1)T, (k+2)T]` for
      :math:`x_r((k+1)T)` and :math:`p_{ed}`.

    The fetch reuses the tail of the last optimal plan while the target is unchanged (Bellman:
    the tail of a minimum-time plan is a minimum-time plan from where it has arrived), so the
    LP search runs only when the target changes or the last plan was a fallback. After the
    plan ends, :math:`u_r = 0` holds the reference at rest at :math:`x_d`.

    Parameters
    ----------
    planner : TimeOptimalPlanner
    period : float
        :math:`T`, a whole multiple of the planner's :math:`T_s`.
    law : ExplicitLaw, optional
        The explicit law (29) on the grid :math:`T_s = T`: then (31) is
        :math:`u_r = f(x_r((k+1)T), p_{ed})` evaluated by the C point location every period,
        with the online planner as the fallback outside the partition. (The exported C
        controller's own outer step, whose fallbacks are the plan tail, the brake and hold,
        is :class:`~flexbeam.outer.law_loop.ControllerOuterLoop`.)
    cache : PlanCache, optional
        Without a law: rest-to-rest plans served from the cache (and its mirror images)
        instead of solved (:class:`~flexbeam.outer.plan_cache.PlanCache`); :meth:`prepare`
        fills it before the run.
    """

    def __init__(self, planner: TimeOptimalPlanner, period: float, law=None, cache=None):
        Ts = planner.grid.Ts
        ratio = period / Ts
        if abs(ratio - round(ratio)) > 1e-9 * ratio or round(ratio) < 1:
            raise ValueError(f"period = {period!r}: must be a whole multiple of the planning "
                             f"sample period {Ts!r}")
        self.planner = planner
        self.period = float(period)
        self.steps_per_period = int(round(ratio))
        self.k = 0
        self.x_r: np.ndarray | None = None
        self.plan: Plan | None = None
        self.segment: Segment | None = None
        self.latencies: list[float] = []
        # (30) over one period as one map: x((k+1)T) = A_T x(kT) + G_T u
        g = planner.grid
        m = self.steps_per_period
        powers = [np.eye(g.n)]
        for _ in range(m):
            powers.append(g.Ad @ powers[-1])
        self._A_T = powers[m]
        self._G_T = np.column_stack([powers[m - 1 - j] @ g.Bd for j in range(m)])
        self.law = None
        self.cache = cache
        #: Wall time of :meth:`prepare` (s): the plans solved before the run.
        self.prepare_time_s = 0.0
        self.explicit_hits = 0
        #: Periods the law did not serve, by reason (``"outside the partition"``, ...).
        self.explicit_misses: dict[str, int] = {}
        if law is not None:
            if abs(law.sample_period - period) > 1e-12 or abs(Ts - period) > 1e-12:
                raise ValueError(f"the explicit law's grid {law.sample_period!r} and the "
                                 f"planner's {Ts!r} must both equal the period {period!r}")
            from ..runtime import PwaLaw
            from .law import check_law_matches

            check_law_matches(law, planner)
            self.law = PwaLaw(law.flat())

    @property
    def explicit_summary(self) -> dict | None:
        """With a law: periods it served, periods at rest (no law needed), and the periods
        that fell back to the online planner, by reason; None without a law."""
        if self.law is None:
            return None
        missed = sum(self.explicit_misses.values())
        out = {"periods": self.k, "served": self.explicit_hits,
               "at_rest": self.k - self.explicit_hits - missed, "fell_back": missed,
               "fallback_reasons": dict(self.explicit_misses), "fallback": "planner"}
        return out

    def start(self, x0, target: float) -> Segment:
        """Begin at :math:`x_r(0) = x_0` with :math:`u_r = 0` on the first period. Without a
        law, the planner's reach table (:meth:`~TimeOptimalPlanner.rest_reach`) is made
        now, before the run, so that no replan waits for it."""
        if self.law is None:
            self.planner.rest_reach()
        self.k = 0
        self.explicit_hits = 0
        self.explicit_misses = {}
        self.x_r = np.array(x0, dtype=float)
        self.plan = None
        self.latencies = []
        self.segment = Segment(k=0, x_start=self.x_r.copy(), u=np.zeros(self.steps_per_period),
                               target=float(target), status="initial")
        return self.segment

    def prepare(self, target: float, positions=(), ahead=None) -> None:
        r"""Solve before the run what it will need where the targets are known: the plan from
        :math:`x_r(T)` (after the initial period at :math:`u_r = 0`) to ``target``, and the
        rest-to-rest moves between ``positions`` (each to each), into the cache; the
        replans of the run then take them from it. Needs a ``cache`` and no law.

        ``ahead``, the targets of the replans at :math:`T, 2T, \dots` when all are known
        (``ahead[0]`` is ``target``): the outer loop is run over them before the run, on a
        copy of this replanner sharing the planner and the cache. It never reads the plant,
        so it meets the same states bit for bit and asks the planner the same questions in the
        same order: with an exact cache every replan of the run is then a lookup of the solve's
        own plan, and the run is identical to one that solves during it."""
        if self.cache is None or self.law is not None or self.segment is None:
            return
        t0 = time.perf_counter()
        x1 = self.propagate(self.x_r, self.segment.u)
        if ahead is not None and len(ahead):
            self._prepare_ahead(x1, float(target), np.asarray(ahead, dtype=float))
        else:
            self.cache.solve(x1, float(target))
        g = self.planner.grid
        for a in positions:
            for b in positions:
                if a != b and g.lower[2] <= a <= g.upper[2] and g.lower[2] <= b <= g.upper[2]:
                    self.cache.solve(g.rest_state(float(a)), float(b))
        self.prepare_time_s = time.perf_counter() - t0

    def _prepare_ahead(self, x1, target: float, ahead: np.ndarray) -> None:
        """The first plan and the outer loop over ``ahead`` into the exact cache; remembered
        across processes (:func:`flexbeam.cache.cached_arrays`) when they start from a fresh
        planner (after :meth:`~TimeOptimalPlanner.reset`) and an empty cache, the state a run
        starts from. The key: the grid, the planner's settings, the start, the targets, the
        versions of DAQP and scipy and the code of the planner, the replanner and the cache;
        the plans are the solves' own (any status), so the run is the same either way."""
        p, cache = self.planner, self.cache

        def compute():
            cache.solve(x1, target)
            self._run_ahead(ahead)
            return _plans_as_arrays(cache)

        if cache.symmetric or len(cache) or not p.fresh:
            compute()
            return
        from pathlib import Path

        from . import plan_cache, timeoptimal
        from ..cache import cached_arrays

        g = p.grid
        key = (g.Ad, g.Bd, g.E, g.F, g.H, g.lower, g.upper, g.raw_lower, g.raw_upper,
               float(g.budget), float(g.Ts), float(g.model.modes.Mb), p.max_horizon,
               p.solver, p._k, p._b, self.period, self.x_r, np.asarray(self.segment.u, float),
               float(target), ahead) + _solver_versions()
        value = cached_arrays("prepared-runs", key, (Path(__file__), Path(timeoptimal.__file__),
                                                     Path(plan_cache.__file__)), compute,
                              memo=True)
        if not len(cache):                     # read from the disk: fill the cache
            for i in range(int(value["count"])):
                plan = Plan(u=value[f"u_{i}"], x=value[f"x_{i}"],
                            sample_period=float(value[f"Ts_{i}"]),
                            target=float(value[f"plan_target_{i}"]),
                            status=str(value[f"status_{i}"]),
                            solve_time_s=float(value[f"time_{i}"]),
                            solves=int(value[f"solves_{i}"]), message=str(value[f"message_{i}"]))
                cache.store(value[f"x0_{i}"], plan, float(value[f"target_{i}"]))

    def _run_ahead(self, ahead: np.ndarray) -> None:
        """The outer loop over the known targets ``ahead`` on a copy of this replanner (the
        same calls as a run makes: :meth:`advance_tail` over runs of one target, else
        :meth:`advance`), for the plans it leaves in the shared cache."""
        import copy

        shadow = copy.copy(self)
        shadow.latencies, shadow.explicit_misses = [], {}
        k = 0
        while k < len(ahead):
            same = ahead[k:] == ahead[k]
            c = len(same) if same.all() else int(np.argmin(same))
            U, _ = shadow.advance_tail(ahead[k], c)
            if len(U):
                k += c
                continue
            shadow.advance(ahead[k])
            k += 1

    def _solve(self, x, target: float):
        return self.planner.solve(x, target) if self.cache is None else \
            self.cache.solve(x, target)

    def propagate(self, x, u) -> np.ndarray:
        """(30) on the planning grid: :math:`x_r` after the inputs ``u``."""
        if len(u) == self.steps_per_period:
            return self._A_T @ x + self._G_T @ np.asarray(u, dtype=float)
        g = self.planner.grid
        for uk in u:
            x = g.Ad @ x + g.Bd * uk
        return x

    def advance_tail(self, target: float, count: int) -> tuple[np.ndarray, np.ndarray]:
        r"""``count`` calls of :meth:`advance` with the same ``target`` at once, when each of
        them would reuse the stored plan's tail (no law, the plan feasible and for this
        target); otherwise nothing is done.

        Returns the :math:`u_r` of each period, ``(c, T/T_s)``, and :math:`x_r` at each period
        start, ``(c, n)``, with ``c = count``, or ``c = 0`` when the plan cannot be reused.
        The state afterwards (period, :math:`x_r`, stored plan, last segment) and every number
        are those of the ``count`` calls: the same propagation (:meth:`propagate`) in the same
        order, the plan's inputs in the same slices. What is saved is the per-period Python
        glue. Each period's latency is recorded as the call's wall time over ``count``.
        """
        t0 = time.perf_counter()
        target = float(target)
        plan = self.plan
        m = self.steps_per_period
        n = len(self.x_r) if self.x_r is not None else 0
        if (count < 1 or plan is None or self.law is not None or plan.target != target
                or plan.status not in (PlanStatus.OPTIMAL, PlanStatus.TAIL,
                                       PlanStatus.AT_TARGET)):
            return np.zeros((0, m)), np.zeros((0, n))
        U = np.zeros((count, m))
        X = np.empty((count, n))
        x, u = self.x_r, self.segment.u
        pu, pos = plan.u, 0
        i = 0
        while i < count:
            x = self.propagate(x, u)
            X[i] = x
            take = min(m, len(pu) - pos)
            U[i, :take] = pu[pos:pos + take]
            pos += take
            u = U[i]
            i += 1
            if take == 0:
                break
        if i < count:
            # the plan is used up: every later u is this row of zeros (all +0.0), so its
            # term G_T u is the same vector each period (a sum of signed zeros, whatever the
            # order), and each period is A_T x + that vector, as propagate computes it
            # (np.dot makes the same BLAS gemv call as the matmul operator, with less
            # overhead), written straight into its row of X
            g0 = self._G_T @ u
            A, dot, add = self._A_T, np.dot, np.add
            if not g0.any() and not np.signbit(g0).any():
                # adding +0.0 changes only a -0.0 into +0.0, and a dot product of vectors
                # that differ only in the signs of zeros has the same value: so the
                # recurrence runs without the additions, which are made once at the end
                first = i
                for i in range(i, count):
                    x = dot(A, x, out=X[i])
                X[first:] += g0
                x = X[-1].copy()
            else:
                for i in range(i, count):
                    x = add(dot(A, x), g0, out=X[i])
                x = x.copy()
        self.k += count
        self.x_r = x
        self.plan = plan.tail(pos)
        latency = (time.perf_counter() - t0) / count
        self.latencies.extend([latency] * count)
        self.segment = Segment(k=self.k, x_start=x.copy(), u=U[-1].copy(), target=target,
                               status=PlanStatus.TAIL, latency_s=latency, message=plan.message)
        return U, X

    def advance(self, target: float) -> Segment:
        """Move to the next period and return its segment (never raises, never NaN)."""
        t0 = time.perf_counter()
        seg = self.segment
        x_next = self.propagate(self.x_r, seg.u)
        self.k += 1
        target = float(target)
        plan = self.plan
        m = self.steps_per_period
        reuse = (plan is not None and plan.target == target and self.law is None
                 and plan.status in (PlanStatus.OPTIMAL, PlanStatus.TAIL, PlanStatus.AT_TARGET))
        if self.law is not None:
            u_e, region, status = self.law.evaluate(x_next, target)
            at_rest = np.all(np.abs(x_next - self.planner.grid.rest_state(target)) <= 1e-12)
            if region < 0 and not at_rest:
                from ..runtime import status_message

                why = status_message(status)
                self.explicit_misses[why] = self.explicit_misses.get(why, 0) + 1
            if region >= 0 or at_rest:
                self.explicit_hits += region >= 0
                plan = Plan(u=np.array([u_e if region >= 0 else 0.0]),
                            x=np.vstack([x_next, self.propagate(x_next, [u_e if region >= 0 else 0.0])]),
                            sample_period=self.planner.grid.Ts, target=target,
                            status=PlanStatus.OPTIMAL if region >= 0 else PlanStatus.AT_TARGET,
                            message="explicit law" if region >= 0 else "")
            else:
                plan = self.planner.solve(x_next, target)
        elif not reuse:     # the stored plan begins at x_next; otherwise search a new one
            plan = self._solve(x_next, target)
        u = np.zeros(m)
        take = min(m, plan.steps)
        u[:take] = plan.u[:take]
        if plan.status in (PlanStatus.FALLBACK_HOLD, PlanStatus.FALLBACK_BRAKE):
            # replan next period from scratch (the target may have come within reach)
            self.plan = Plan(u=plan.u, x=plan.x, sample_period=plan.sample_period,
                             target=np.nan, status=plan.status, message=plan.message)
        else:
            self.plan = plan
        self.x_r = x_next
        latency = time.perf_counter() - t0
        self.latencies.append(latency)
        self.segment = Segment(k=self.k, x_start=x_next.copy(), u=u, target=target,
                               status=plan.status if not reuse else PlanStatus.TAIL,
                               latency_s=latency, message=plan.message)
        # keep the invariant: the stored plan begins where this segment ends
        if self.plan is not None:
            self.plan = self.plan.tail(take)
        return self.segment


def _solver_versions() -> tuple[str, str]:
    """DAQP's build and scipy's version (part of the prepared plans' key): DAQP's version
    and a digest of its module's file (:func:`flexbeam.cache.module_build`: two builds of
    one version give other bits), read without importing importlib.metadata."""
    from ..cache import distribution_version, module_build

    return module_build("daqp"), distribution_version("scipy")
