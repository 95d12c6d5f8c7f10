"""The sampled builder of the explicit law (N19): regions found at sampled parameters."""

from __future__ import annotations

import time

import numpy as np

from .law import BASE_INDEX, ExplicitLaw, Region, law_dependencies
from .mpqp import (_active_set, _critical_region, _parametric_rows, base_extremes,
                   parameter_box, relaxed_planner)
from .search_tree import build_tree
from .timeoptimal import TimeOptimalPlanner

__all__ = ["build_explicit_law"]


def build_explicit_law(planner: TimeOptimalPlanner, *, samples: int = 2000, seed: int = 0,
                       trajectory_moves: int = 40, moves_between: tuple[float, ...] = (),
                       progress: bool = True, meta: dict | None = None) -> ExplicitLaw:
    r"""Compute the explicit minimum-time law on the planner's grid (use T as ``Ts``).

    For each sample parameter :math:`\theta` the minimum horizon :math:`N` and the optimal
    active set come from the online solver; the active set's critical region and affine law
    follow exactly from the KKT conditions of the horizon-:math:`N` QP (the least-effort
    minimum-time plan), so every stored region is exact. Samples are the grid states of
    minimum-time moves between rest states (where the replanner queries the law) and uniform
    draws in the parameter box; a sample already inside a region of its minimum horizon adds
    nothing. Coverage of the feasible set is therefore measured, not assumed: points in no
    region get the status "outside the partition".

    Parameters
    ----------
    planner : TimeOptimalPlanner
    samples : int
        Uniform random parameter samples.
    trajectory_moves : int
        Random rest-to-rest moves whose grid states are sampled.
    moves_between : tuple of float
        Positions whose pairwise rest-to-rest moves are sampled too (the moves the user will
        command, e.g. ``(0.0, 0.4)`` for the paper's square wave).
    progress : bool
        Show a progress bar (tqdm) on standard error.
    """
    from tqdm import tqdm

    t0 = time.perf_counter()
    g = planner.grid
    n = g.n
    rng = np.random.default_rng(seed)
    lower, upper = parameter_box(planner)
    relaxed = relaxed_planner(planner)
    # the uniform samples: the box of the outputs (X', relative p_b), mapped to the state
    Hinv = np.linalg.inv(g.H)
    span = g.upper[BASE_INDEX] - g.lower[BASE_INDEX]
    box_lo, box_hi = g.lower.copy(), g.upper.copy()
    box_lo[BASE_INDEX], box_hi[BASE_INDEX] = -span, span

    thetas = []
    pairs = [(a, b_) for a in moves_between for b_ in moves_between if a != b_]
    pairs += [tuple(rng.uniform(g.lower[2], g.upper[2], 2)) for _ in range(trajectory_moves)]
    for a, b_ in pairs:
        plan = planner.solve(g.rest_state(a), b_)
        if plan.feasible:
            thetas += [x - b_ * np.eye(n)[BASE_INDEX] for x in plan.x[:-1]]
    thetas += list(rng.uniform(box_lo, box_hi, (samples, n)) @ Hinv.T)
    rng.shuffle(thetas)

    regions: list[Region] = []
    by_key: dict = {}
    rows_cache: dict = {}
    stats = {"samples": len(thetas), "infeasible": 0, "covered": 0, "degenerate": 0}
    bar = tqdm(thetas, desc="explicit law", unit="sample", disable=not progress, leave=False)
    for theta in bar:
        known = [r.horizon for r in regions if r.contains(theta)]
        plan = relaxed.solve(theta, 0.0, guess=min(known) if known else None)
        if not plan.feasible or plan.steps == 0:
            stats["infeasible"] += 1
            continue
        N = plan.steps
        if any(r.horizon == N and r.contains(theta) for r in regions):
            stats["covered"] += 1
            continue
        if N not in rows_cache:
            rows_cache[N] = _parametric_rows(relaxed, N)
        G, w, S, E, F, Rb, Ob = rows_cache[N]
        active = _active_set(G, w + S @ theta, E, F @ theta)
        if active is None:
            stats["degenerate"] += 1
            continue
        key = (N, active)
        if key in by_key:
            stats["covered"] += 1
            continue
        res = _critical_region(G, w, S, E, F, list(active), lower, upper)
        if res is None or res[6] is None or not np.all(res[2] @ theta <= res[3] + 1e-7):
            stats["degenerate"] += 1
            by_key[key] = None
            continue
        f, g0, A, b, blo, bhi, verts, U = res
        # base position along the plans, relative to the target, at the region's vertices
        regions.append(Region(A=A, b=b, f=f, g=g0, horizon=N, active=active, box_lo=blo,
                              box_hi=bhi, **base_extremes(verts, U, Rb, Ob)))
        by_key[key] = len(regions) - 1
        bar.set_postfix(regions=len(regions))
    bar.close()
    law = ExplicitLaw(regions=regions, lower=lower, upper=upper, sample_period=g.Ts,
                      budget=g.budget, base_lower=float(g.lower[BASE_INDEX]),
                      base_upper=float(g.upper[BASE_INDEX]),
                      build_time_s=time.perf_counter() - t0,
                      meta=dict(meta or {}, **stats, depends_on=law_dependencies(planner)))
    law.tree = build_tree(law)
    return law


