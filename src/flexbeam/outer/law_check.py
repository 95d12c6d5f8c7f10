"""Check an explicit law against the online planner on seeded parameters in its box."""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from .law import BASE_INDEX, ExplicitLaw
from .timeoptimal import TimeOptimalPlanner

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
        Feasible points that the law does not locate ("outside the partition"):
        ``outside = not_in_partition + refused_base_limits``.
    not_in_partition : int
        Outside points in no region (of the problem without base-position rows).
    refused_base_limits : int
        Outside points in a region whose stored base-position ranges (over the whole region,
        :func:`~flexbeam.outer.law.base_limits_hold`) do not prove the limits for this
        target: the law's answer is refused although the point is in the partition.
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
    not_in_partition: int = 0
    refused_base_limits: int = 0

    def as_dict(self) -> dict:
        return asdict(self)


def _compare(law: ExplicitLaw, planner: TimeOptimalPlanner, thetas, targets, progress=False):
    """Counts and the largest deviation over the given parameters (one process)."""
    from tqdm import tqdm

    from ..runtime import PwaLaw

    c = PwaLaw(law.flat())
    horizon = np.array([r.horizon for r in law.regions])
    from .search_tree import locate_python

    feasible = located = outside = located_inf = same = refused = 0
    dev = 0.0
    for theta, p in tqdm(zip(thetas, targets), total=len(targets), disable=not progress,
                         desc="explicit check", unit="sample", leave=False):
        x = np.array(theta, dtype=float)
        x[BASE_INDEX] += p
        u, region, _ = c.evaluate(x, p)
        planner.reset()
        plan_u = planner.minimum_time(x, p)
        if plan_u is None:
            located_inf += region >= 0
            continue
        feasible += 1
        if region < 0:
            outside += 1
            refused += locate_python(law, np.asarray(theta, dtype=float))[1] >= 0
            continue
        located += 1
        u_online = float(plan_u[0]) if len(plan_u) else 0.0
        dev = max(dev, abs(u - u_online))
        same += int(horizon[region] == len(plan_u))
    return np.array([feasible, located, outside, located_inf, same, refused]), dev


def _compare_job(law_bytes, config_text, source, thetas, targets):
    import tomllib

    from threadpoolctl import threadpool_limits

    from ..config import parse_config
    from .setup import planner_for

    law = ExplicitLaw.from_bytes(law_bytes)
    cfg = parse_config(tomllib.loads(config_text), source)
    planner, _ = planner_for(cfg, sample_period=cfg.outer.period)
    with threadpool_limits(limits=1):
        return _compare(law, planner, thetas, targets)


def check_explicit_law(law: ExplicitLaw, planner: TimeOptimalPlanner, *, samples: int,
                       seed: int = 0, progress: bool = False, workers: int = 1,
                       config_text: str | None = None, law_bytes: bytes | None = None
                       ) -> LawCheck:
    """Draw ``samples`` seeded parameters in the law's box and compare the law's answer (the
    C point location) with the online planner's minimum-time plan at each
    (:meth:`~flexbeam.outer.timeoptimal.TimeOptimalPlanner.minimum_time`; see
    :class:`LawCheck`).

    With ``workers > 1`` the samples are split over local processes, each of which rebuilds
    the planner from ``config_text`` and the law from ``law_bytes`` (both required then); the
    figures do not depend on ``workers``.

    Raises
    ------
    ValueError
        For ``samples < 1``, a negative seed, or a law built for another design.
    """
    from .law import check_law_matches

    if isinstance(samples, bool) or not isinstance(samples, (int, np.integer)) or samples < 1:
        raise ValueError(f"samples = {samples!r}: must be an integer >= 1")
    if seed < 0:
        raise ValueError(f"seed = {seed!r}: must be >= 0")
    if workers < 1:
        raise ValueError(f"workers = {workers!r}: must be >= 1")
    check_law_matches(law, planner)
    g = planner.grid
    rng = np.random.default_rng(seed)
    thetas = rng.uniform(law.lower, law.upper, (samples, law.parameters))
    targets = rng.uniform(g.lower[BASE_INDEX], g.upper[BASE_INDEX], samples)
    if workers == 1:
        counts, dev = _compare(law, planner, thetas, targets, progress)
    else:
        if config_text is None or law_bytes is None:
            raise ValueError("workers > 1 needs config_text and law_bytes")
        from concurrent.futures import ProcessPoolExecutor

        from tqdm import tqdm

        parts = np.array_split(np.arange(samples), 8 * workers)
        counts, dev = np.zeros(6, dtype=int), 0.0
        with ProcessPoolExecutor(max_workers=workers) as pool:
            futs = [pool.submit(_compare_job, law_bytes, config_text, "config", thetas[ix],
                                targets[ix]) for ix in parts if len(ix)]
            for f in tqdm(futs, disable=not progress, desc="explicit check", unit="part",
                          leave=False):
                c, d = f.result()
                counts += c
                dev = max(dev, d)
    feasible, located, outside, located_inf, same, refused = (int(v) for v in counts)
    return LawCheck(samples=samples, feasible=feasible, located=located, outside=outside,
                    located_infeasible=located_inf, max_deviation=float(dev),
                    same_time=same / located if located else 0.0,
                    coverage=located / feasible if feasible else 0.0, seed=int(seed),
                    not_in_partition=outside - refused, refused_base_limits=refused)
