"""Check an explicit law against the online planner on seeded parameters in its box."""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from .explicit import BASE_INDEX, ExplicitLaw
from .timeoptimal import PlanStatus, TimeOptimalPlanner

__all__ = ["LawCheck", "check_explicit_law"]


@dataclass(frozen=True)
class LawCheck:
    r"""How an explicit law compares with the online problem (28) on sampled parameters.

    Attributes
    ----------
    samples : int
        Parameters drawn: :math:`\theta` uniform in the law's box, a target uniform in the
        base-position range of X'; the reference state is :math:`x_r = \theta + p_{ed}e_{p_b}`.
    feasible : int
        Where the online planner finds a minimum-time plan (optimal or already at the target).
    located : int
        Feasible points that the law locates (a region, and its plans keep the base in X').
    outside : int
        Feasible points that the law does not locate ("outside the partition").
    located_infeasible : int
        Points the law locates where the online problem has no plan.
    max_deviation : float
        :math:`\max|u_{r,\text{law}} - u_{r,\text{online}}|` over the located points (V).
    same_time : float
        Share of the located points where the law's region has the online minimum time
        (its horizon equals the plan's number of steps).
    coverage : float
        ``located / feasible``.
    """

    samples: int
    feasible: int
    located: int
    outside: int
    located_infeasible: int
    max_deviation: float
    same_time: float
    coverage: float
    seed: int

    def as_dict(self) -> dict:
        return asdict(self)


def check_explicit_law(law: ExplicitLaw, planner: TimeOptimalPlanner, *, samples: int,
                       seed: int = 0, progress: bool = False) -> LawCheck:
    """Draw ``samples`` seeded parameters in the law's box and compare the law's answer (the
    C point location) with the online planner's at each (see :class:`LawCheck`).

    Raises
    ------
    ValueError
        For ``samples < 1``, a negative seed, or a law built for another design.
    """
    from tqdm import tqdm

    from ..runtime import PwaLaw
    from .explicit import check_law_matches

    if isinstance(samples, bool) or not isinstance(samples, (int, np.integer)) or samples < 1:
        raise ValueError(f"samples = {samples!r}: must be an integer >= 1")
    if seed < 0:
        raise ValueError(f"seed = {seed!r}: must be >= 0")
    check_law_matches(law, planner)
    c = PwaLaw(law.flat())
    g = planner.grid
    rng = np.random.default_rng(seed)
    thetas = rng.uniform(law.lower, law.upper, (samples, law.parameters))
    targets = rng.uniform(g.lower[BASE_INDEX], g.upper[BASE_INDEX], samples)
    horizon = np.array([r.horizon for r in law.regions])
    feasible = located = outside = located_inf = same = 0
    dev = 0.0
    for theta, p in tqdm(zip(thetas, targets), total=samples, disable=not progress,
                         desc="explicit check", unit="sample", leave=False):
        x = theta.copy()
        x[BASE_INDEX] += p
        u, region, _ = c.evaluate(x, p)
        planner.reset()
        plan = planner.solve(x, p)
        ok = plan.status in (PlanStatus.OPTIMAL, PlanStatus.AT_TARGET)
        if not ok:
            located_inf += region >= 0
            continue
        feasible += 1
        if region < 0:
            outside += 1
            continue
        located += 1
        u_online = float(plan.u[0]) if plan.steps > 0 else 0.0
        dev = max(dev, abs(u - u_online))
        same += int(horizon[region] == plan.steps)
    return LawCheck(samples=samples, feasible=feasible, located=located, outside=outside,
                    located_infeasible=located_inf, max_deviation=float(dev),
                    same_time=same / located if located else 0.0,
                    coverage=located / feasible if feasible else 0.0, seed=int(seed))
