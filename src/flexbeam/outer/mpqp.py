"""The horizon-N multi-parametric QP of the explicit law: its rows, critical regions and plans."""

from __future__ import annotations

import numpy as np

from .law import BASE_INDEX, ExplicitLaw, LawFileError, Region
from .timeoptimal import TimeOptimalPlanner

__all__ = ["relaxed_planner", "parameter_box", "plan_tails", "base_extremes",
           "unit_terminal_rows"]

#: Base-position bounds of the relaxed problem (the limits are checked per region instead).
_FREE = 1e6

#: Margin (m) by which a base row must lie beyond another at every vertex of a region to be
#: left out as dominated (:func:`base_extremes`): rows that nearly tie are both kept, so a
#: point accepted within the containment tolerance outside the region is still checked.
_DOMINATED = 1e-9


def _parametric_rows(planner: TimeOptimalPlanner, N: int):
    r"""The horizon-``N`` QP in the parameter :math:`\theta = x_0 - p e_{p_b}` without the
    base-position rows: ``G u <= w + S theta`` (outputs at sub-steps, then the input bounds),
    ``E u = F theta`` (terminal state 0), and the base-position rows ``Rb u + Ob theta``."""
    g = planner.grid
    c = planner.condensed(N)
    r = N * c.rows_per_step
    p_out = g.H.shape[0]
    keep = (np.arange(r) % p_out) != BASE_INDEX
    R, O = c.R[:r, :N], c.O[:r]
    lo, hi, sc = c.lower[:r][keep], c.upper[:r][keep], c.row_scale[:r][keep]
    Rk, Ok = R[keep], O[keep]
    G = np.vstack([Rk, -Rk, np.eye(N), -np.eye(N)])
    w = np.r_[hi, -lo, np.full(2 * N, g.budget)]
    S = np.vstack([-Ok, Ok, np.zeros((2 * N, g.n))])
    E = c.Gam[N][:, :N]
    F = -c.Phi[N]
    # scale: output rows by their half-widths, input rows by the budget (slack is relative)
    scale = np.r_[sc, sc, np.full(2 * N, 1.0 / g.budget)]
    return G * scale[:, None], w * scale, S * scale[:, None], E, F, R[~keep], O[~keep]


def unit_terminal_rows(E, F):
    r"""The terminal equalities :math:`Eu = F\theta` with unit rows of :math:`E`: the same
    equalities, but :math:`MM^T` of the KKT system (and DAQP's tolerances) no longer see the
    scale of the state (row norms 3e-4 .. 0.2). The complete builder's active sets are
    computed on these rows, so :func:`plan_tails` recomputes its plans on them too."""
    d = 1.0 / np.maximum(np.linalg.norm(E, axis=1), 1e-300)
    return E * d[:, None], F * d[:, None]


def _plan_map(G, w, S, E, F, active):
    r"""The least-effort plan on an active set: all :math:`N` inputs :math:`u = U[1;\theta]`
    and the multipliers :math:`\lambda = \Lambda[1;\theta]` of the active rows; None if the
    active rows with the terminal rows are dependent or badly conditioned."""
    N = G.shape[1]
    GA = G[active]
    M = np.vstack([GA, E])                       # rows with lambda/nu multipliers
    k = M.shape[0]
    if k > N:
        return None
    MMt = M @ M.T
    try:
        inv = np.linalg.inv(MMt)
    except np.linalg.LinAlgError:
        return None
    if np.linalg.cond(MMt) > 1e12:
        return None
    # min 1/2|u|^2 s.t. M u = c(theta):  u = M^T (M M^T)^-1 c,  multipliers mu = -(M M^T)^-1 c
    cA = np.hstack([w[active][:, None], S[active]])            # [const | theta]
    cE = np.hstack([np.zeros((E.shape[0], 1)), F])
    C = np.vstack([cA, cE])                                    # c(theta) = C [1; theta]
    U = M.T @ inv @ C                                          # u = U [1; theta]
    lam = -(inv @ C)[:len(active)]                             # >= 0 for the inequalities
    return U, lam


def _critical_region(G, w, S, E, F, active, lower, upper):
    """Affine first input and H-rep of the region of ``active`` (None if degenerate)."""
    pm = _plan_map(G, w, S, E, F, active)
    if pm is None:
        return None
    U, lam = pm
    inactive = np.setdiff1d(np.arange(G.shape[0]), active)
    # primal: G_I u <= w_I + S_I theta ; dual: lam >= 0
    P = G[inactive] @ U - np.hstack([w[inactive][:, None], S[inactive]])
    rows = np.vstack([P, -lam])                                # rows @ [1; theta] <= 0
    A = rows[:, 1:]
    b = -rows[:, 0]
    pruned = _prune(A, b, lower, upper)
    if pruned is None:
        return None
    return (U[0, 1:].copy(), float(U[0, 0])) + pruned + (U,)


def _prune(A, b, lower, upper):
    """Normalise rows, drop those implied by the parameter box, then LP-redundant ones."""
    from scipy.optimize import linprog

    nrm = np.linalg.norm(A, axis=1)
    keep = nrm > 1e-12
    if np.any(~keep & (b < -1e-9)):
        return None                            # 0 <= b violated: empty region
    A, b = A[keep] / nrm[keep, None], b[keep] / nrm[keep]
    mid, half = 0.5 * (lower + upper), 0.5 * (upper - lower)
    box_max = A @ mid + np.abs(A) @ half
    keep = box_max > b + 1e-12
    A, b = A[keep], b[keep]
    if len(b) == 0:
        return (np.zeros((0, len(lower))), np.zeros(0), lower.copy(), upper.copy(),
                _box_vertices(lower, upper))
    # interior point (Chebyshev centre of region and box); empty or flat regions are dropped
    p = len(lower)
    scale = upper - lower
    Ab = np.vstack([A, np.eye(p), -np.eye(p)])
    bb = np.r_[b, upper, -lower]
    nb = np.linalg.norm(Ab, axis=1)
    cheb = linprog(np.r_[np.zeros(p), -1.0], A_ub=np.hstack([Ab, nb[:, None]]), b_ub=bb,
                   bounds=[(None, None)] * p + [(0, None)], method="highs")
    if cheb.status != 0 or -cheb.fun < 1e-9 * np.min(scale):
        return None
    return _nonredundant(A, b, cheb.x[:-1], lower, upper)


def _box_vertices(lower, upper):
    return np.array(np.meshgrid(*zip(lower, upper))).reshape(len(lower), -1).T


def _nonredundant(A, b, centre, lower, upper):
    r"""Drop redundant rows by polarity: with :math:`s_i = b_i - a_i^Tc > 0` for an interior
    point :math:`c`, row :math:`i` is irredundant iff :math:`a_i/s_i` is a vertex of the convex
    hull of all :math:`a_j/s_j` and of the box rows' points (Qhull). Rows Qhull cannot decide
    (a flat point set) are all kept, which is safe."""
    from scipy.spatial import ConvexHull, QhullError

    p = len(lower)
    box_A = np.vstack([np.eye(p), -np.eye(p)])
    box_b = np.r_[upper, -lower]
    allA, allb = np.vstack([A, box_A]), np.r_[b, box_b]
    s = allb - allA @ centre
    q = allA / s[:, None]
    try:
        hull = ConvexHull(q)
    except (QhullError, ValueError):
        return A, b, lower.copy(), upper.copy(), None
    keep = np.zeros(len(allb), dtype=bool)
    keep[hull.vertices] = True
    keep = keep[:len(b)]
    # facets n.q + off = 0 of the polar hull are the vertices c - n/off of the region
    eq = hull.equations
    verts = centre - eq[:, :-1] / eq[:, -1:]
    lo = np.maximum(verts.min(axis=0) - 1e-9 * (upper - lower), lower)
    hi = np.minimum(verts.max(axis=0) + 1e-9 * (upper - lower), upper)
    return A[keep], b[keep], lo, hi, verts


def relaxed_planner(planner: TimeOptimalPlanner) -> TimeOptimalPlanner:
    r"""The planner's problem without base-position limits (the law checks them per region,
    :func:`~flexbeam.outer.law.base_limits_hold`): the relaxed problem depends on the
    parameter :math:`\theta = x_r - p_{ed}e_{p_b}` only."""
    from dataclasses import replace as _replace

    g = planner.grid
    lo_free, hi_free = g.lower.copy(), g.upper.copy()
    lo_free[BASE_INDEX], hi_free[BASE_INDEX] = -_FREE, _FREE
    return TimeOptimalPlanner(_replace(g, lower=lo_free, upper=hi_free), planner.max_horizon,
                              force_constant=planner.force_constant,
                              viscous_friction=planner.viscous_friction, solver=planner.solver)


def plan_tails(law: ExplicitLaw, planner: TimeOptimalPlanner) -> list[np.ndarray]:
    r"""The rest of each region's plan: for region :math:`i` of horizon :math:`N_i`, the
    inputs :math:`u_1..u_{N_i-1}` of its least-effort minimum-time plan, affine in the
    :math:`\theta` where the region served, as rows :math:`[g_j, f_j^T]`
    (:math:`u_j = f_j^T\theta + g_j`), recomputed from the region's horizon and active set
    on the terminal rows its builder used (:func:`unit_terminal_rows` for a complete law).

    By the principle of optimality the tail of the plan from :math:`\theta` is the least-effort
    minimum-time plan from where it arrives, so an outer loop can follow it for the periods
    where the state is in no region (the horizons below the parameter dimension give flat
    regions that the builder drops, e.g. the last steps of every move).

    Raises
    ------
    LawFileError
        If a region's active set does not reproduce its stored gain and offset (to 1e-9
        relative), i.e. the law was built for another planner.
    """
    relaxed = relaxed_planner(planner)
    # the terminal rows the builder found the active sets on: unit rows for the complete
    # builder (partition), the raw ones for the sampled builder
    unit = str(law.meta.get("builder", "")).startswith("complete")
    rows: dict = {}
    out = []
    for i, r in enumerate(law.regions):
        N = r.horizon
        if N < 1:
            out.append(np.zeros((0, law.parameters + 1)))
            continue
        if N not in rows:
            G, w, S, E, F, _, _ = _parametric_rows(relaxed, N)
            rows[N] = (G, w, S) + (unit_terminal_rows(E, F) if unit else (E, F))
        G, w, S, E, F = rows[N]
        pm = _plan_map(G, w, S, E, F, list(r.active))
        U = None if pm is None else pm[0]
        scale = 1.0 + float(np.max(np.abs(r.f))) + abs(r.g)
        if U is None or not (np.max(np.abs(U[0, 1:] - r.f)) <= 1e-9 * scale
                             and abs(U[0, 0] - r.g) <= 1e-9 * scale):
            raise LawFileError(f"region {i} (horizon {N}): its active set does not reproduce "
                               "its gain for this planner; rebuild the law")
        out.append(U[1:])
    return out


def _active_set(G, h, E, e):
    """Active set of min 1/2|u|^2 s.t. G u <= h, E u = e, from DAQP's working set (linearly
    independent by construction): the inequality rows with a positive multiplier."""
    import daqp
    from ctypes import c_int

    N = G.shape[1]
    A = np.ascontiguousarray(np.vstack([G, E]))
    sense = np.zeros(A.shape[0], dtype=c_int)
    sense[G.shape[0]:] = 5
    u, _, flag, info = daqp.solve(np.eye(N), np.zeros(N), A, np.r_[h, e],
                                  np.r_[np.full(len(h), -1e30), e], sense, primal_tol=1e-10)
    if flag not in (1, 2):
        return None
    lam = np.asarray(info["lam"])[:G.shape[0]]
    return tuple(int(i) for i in np.flatnonzero(lam > 1e-12))
def _bounding_box(r: Region, lower, upper):
    from scipy.optimize import linprog

    p = len(lower)
    lo, hi = np.empty(p), np.empty(p)
    bounds = list(zip(lower, upper))
    for d in range(p):
        c = np.zeros(p)
        c[d] = 1.0
        a = linprog(c, A_ub=r.A, b_ub=r.b, bounds=bounds, method="highs")
        z = linprog(-c, A_ub=r.A, b_ub=r.b, bounds=bounds, method="highs")
        lo[d] = a.fun if a.status == 0 else lower[d]
        hi[d] = -z.fun if z.status == 0 else upper[d]
    return lo - 1e-9, hi + 1e-9




def parameter_box(planner: TimeOptimalPlanner) -> tuple[np.ndarray, np.ndarray]:
    r"""The parameter box ``(lower, upper)`` of the law: the state box implied by X'
    (:math:`H` is invertible for one mode) with the relative base position
    :math:`p_b - p_{ed} \in [-(p_{max} - p_{min}), p_{max} - p_{min}]`.

    Raises
    ------
    ValueError
        For a reference model with more than one mode (``H`` not square).
    """
    g = planner.grid
    if g.H.shape[0] != g.H.shape[1]:
        raise ValueError(f"the explicit law needs a one-mode reference model (the four "
                         f"constrained outputs fix the state); this one has {g.n} states")
    Hinv = np.linalg.inv(g.H)
    span = g.upper[BASE_INDEX] - g.lower[BASE_INDEX]
    box_lo, box_hi = g.lower.copy(), g.upper.copy()
    box_lo[BASE_INDEX], box_hi[BASE_INDEX] = -span, span
    xs = _box_vertices(box_lo, box_hi) @ Hinv.T
    return xs.min(axis=0), xs.max(axis=0)


def base_extremes(verts, U, Rb, Ob) -> dict:
    r"""The base position along a region's plans, from the plan map :math:`u = U[1;\theta]`
    and the base rows ``Rb u + Ob theta`` of :func:`_parametric_rows`.

    Relative to the target the base position at the start and at every sub-step is affine,
    :math:`y_j(\theta) = c_{0j} + c_j^T\theta` (the start is :math:`\theta_{p_b}`). Over the
    region (the convex hull of its vertices ``verts``) its extremes are at the vertices: the
    ranges ``base_lo``/``base_hi`` of :math:`y` (with the start), and
    ``travel_lo``/``travel_hi`` of :math:`y_j - \theta_{p_b}` (the travel from the start).
    The exact rows ``base_rows`` (:math:`[c_{0j}, c_j^T]`) are the rows of the online problem,
    the sub-steps (the start is the given state, which it does not constrain); they keep
    every row that no other row dominates over the region:
    row :math:`k` dominates row :math:`j` for the maximum (minimum) when
    :math:`y_k \ge y_j + \epsilon` (:math:`y_k \le y_j - \epsilon`) at every vertex,
    :math:`\epsilon` = :data:`_DOMINATED` (affine: then in the whole region), so the
    largest and smallest base positions at any point of the region are among the kept rows.

    Returns
    -------
    dict
        ``base_lo``, ``base_hi``, ``travel_lo``, ``travel_hi`` (floats) and ``base_rows``
        (rows x (p + 1)).
    """
    verts = np.asarray(verts, float)
    p = verts.shape[1]
    Y = Rb @ U                                     # (rows, 1 + p): [const | theta]
    Y[:, 1:] += Ob
    vals = verts @ Y[:, 1:].T + Y[:, 0]            # (vertices, rows): the sub-steps
    e0 = verts[:, BASE_INDEX]                      # the start
    travel = vals - e0[:, None]
    # dom_hi[k, j]: row k is above row j by the margin at every vertex (j is never the max)
    dom_hi = np.all(vals[:, :, None] >= vals[:, None, :] + _DOMINATED, axis=0)
    dom_lo = np.all(vals[:, :, None] <= vals[:, None, :] - _DOMINATED, axis=0)
    keep = ~dom_hi.any(axis=0) | ~dom_lo.any(axis=0)
    kept = np.unique(Y[keep], axis=0)
    return {"base_lo": float(min(vals.min(), e0.min())),
            "base_hi": float(max(vals.max(), e0.max())),
            "travel_lo": float(min(travel.min(), 0.0)),
            "travel_hi": float(max(travel.max(), 0.0)), "base_rows": kept}
