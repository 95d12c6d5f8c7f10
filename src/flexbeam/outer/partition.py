"""A complete explicit law (29): the critical regions of every horizon, by facet exploration."""

from __future__ import annotations

import heapq
import time
from dataclasses import dataclass, replace

import numpy as np

from .explicit import (BASE_INDEX, _FREE, ExplicitLaw, Region, _box_vertices, _build_tree,
                       _parametric_rows, law_dependencies)
from .timeoptimal import TimeOptimalPlanner

__all__ = ["build_complete_law", "relaxed_planner", "parameter_box", "survey_box",
           "BoxSurvey"]

#: Distances in the normalised parameter :math:`z \in [-1, 1]^p` (see :func:`parameter_box`).
_ON_FACET = 1e-7          # a vertex lies on a facet
_LOOKUP = 1e-10           # slack of the containment test of a known region
_REACH = 1e-8             # a neighbour must contain the facet point it was found from
_STEPS = (1e-6, 1e-7, 1e-5, 1e-8)   # step lengths across a facet, in the order tried
_PIECE = 1e-7             # in-plane Chebyshev radius below which a facet piece is negligible
_SHRINK = 1e-7            # vertices pulled towards the centre before the F_{N-1} test
_THIN = 1e-7              # smallest Chebyshev radius of a stored region
_COND = 1e12              # largest condition number of the KKT matrix M M^T
_FAILED = -1              # key of an active set whose critical region is degenerate
_MAX_PIECES = 400         # facet pieces examined per facet before it counts as unresolved
_THROUGH = 2e-5           # reach of a cell found across a thin region (relaxes its rows)


# ----------------------------------------------------------------------------- set-up
def relaxed_planner(planner: TimeOptimalPlanner) -> TimeOptimalPlanner:
    r"""The planner's problem without base-position limits (the law checks them per region,
    :func:`~flexbeam.outer.explicit.base_limits_hold`): the relaxed problem depends on the
    parameter :math:`\theta = x_r - p_{ed}e_{p_b}` only. Built as in
    :func:`~flexbeam.outer.explicit.build_explicit_law`."""
    g = planner.grid
    lo_free, hi_free = g.lower.copy(), g.upper.copy()
    lo_free[BASE_INDEX], hi_free[BASE_INDEX] = -_FREE, _FREE
    return TimeOptimalPlanner(replace(g, lower=lo_free, upper=hi_free), planner.max_horizon,
                              force_constant=planner.force_constant,
                              viscous_friction=planner.viscous_friction, solver=planner.solver)


def parameter_box(planner: TimeOptimalPlanner) -> tuple[np.ndarray, np.ndarray]:
    r"""The parameter box ``(lower, upper)`` of the law: the state box implied by X'
    (:math:`H` is invertible for one mode) with the relative base position
    :math:`p_b - p_{ed} \in [-(p_{max} - p_{min}), p_{max} - p_{min}]`, as in
    :func:`~flexbeam.outer.explicit.build_explicit_law`.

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


def _qp(G, h, E, e):
    """``min 1/2|u|^2`` s.t. ``G u <= h``, ``E u = e`` by DAQP: ``("feasible", active)`` with
    the rows of positive multiplier (a linearly independent set), ``("infeasible", None)``,
    or ``("failed", None)``."""
    import daqp
    from ctypes import c_int

    N = G.shape[1]
    A = np.ascontiguousarray(np.vstack([G, E]))
    sense = np.zeros(A.shape[0], dtype=c_int)
    sense[G.shape[0]:] = 5
    _, _, flag, info = daqp.solve(np.eye(N), np.zeros(N), A, np.r_[h, e],
                                  np.r_[np.full(len(h), -1e30), e], sense, primal_tol=1e-10,
                                  iter_limit=20000)
    if flag in (1, 2):
        lam = np.asarray(info["lam"])[:G.shape[0]]
        return "feasible", tuple(int(i) for i in np.flatnonzero(lam > 1e-12))
    if flag == -1:
        return "infeasible", None
    return "failed", None


def _feasible_lp(G, h, E, e) -> bool:
    """Feasibility of ``G u <= h``, ``E u = e`` by HiGHS (when DAQP fails)."""
    from scipy.optimize import linprog

    res = linprog(np.zeros(G.shape[1]), A_ub=G, b_ub=h, A_eq=E, b_eq=e, bounds=(None, None),
                  method="highs")
    return res.status == 0


def _region(G, w, S, E, F, active, mid, half):
    r"""The critical region of ``active`` in the normalised parameter
    :math:`z = (\theta - m)/h \in [-1, 1]^p`, or ``(None, why)``.

    With :math:`M = [G_{\mathcal A}; E]` (full row rank), the optimiser and the multipliers
    of :math:`\min \tfrac12\|u\|^2` s.t. :math:`M u = c(\theta)` are affine,
    :math:`u = M^T(MM^T)^{-1}c(\theta)`, :math:`\lambda = -[(MM^T)^{-1}c(\theta)]_{\mathcal A}`,
    and the region is :math:`\{G_{\bar{\mathcal A}}u(\theta) \le w_{\bar{\mathcal A}}
    + S_{\bar{\mathcal A}}\theta,\ \lambda(\theta) \ge 0\}` (as
    :func:`~flexbeam.outer.explicit._critical_region`). Its rows are reduced in :math:`z`:
    rows implied by the box are dropped, the Chebyshev centre :math:`c` (an LP, with the box)
    must have radius at least :data:`_THIN`, and the irredundant rows are the vertices of the
    convex hull of :math:`a_i/(b_i - a_i^Tc)` (Qhull), whose facets give the region's
    vertices; every vertex is checked against every row. Returns ``(U, Az, bz, vz)``:
    :math:`u = U[1; \theta]`, unit rows ``Az z <= bz`` without the box rows, and the
    vertices."""
    from scipy.optimize import linprog
    from scipy.spatial import ConvexHull, QhullError

    N = G.shape[1]
    M = np.vstack([G[active], E])
    if M.shape[0] > N:
        return None, "rank"
    MMt = M @ M.T
    try:
        if np.linalg.cond(MMt) > _COND:
            return None, "conditioning"
        inv = np.linalg.inv(MMt)
    except np.linalg.LinAlgError:
        return None, "conditioning"
    C = np.vstack([np.hstack([w[active][:, None], S[active]]),
                   np.hstack([np.zeros((E.shape[0], 1)), F])])       # c = C [1; theta]
    U = M.T @ inv @ C
    lam = -(inv @ C)[:len(active)]
    inactive = np.setdiff1d(np.arange(G.shape[0]), active)
    rows = np.vstack([G[inactive] @ U - np.hstack([w[inactive][:, None], S[inactive]]), -lam])
    # rows @ [1; theta] <= 0, theta = mid + half z:  (R half) z <= -(r0 + R mid)
    Az = rows[:, 1:] * half
    bz = -(rows[:, 0] + rows[:, 1:] @ mid)
    nrm = np.linalg.norm(Az, axis=1)
    flat = nrm <= 1e-12 * max(1.0, nrm.max(initial=0.0))
    if np.any(flat & (bz < -1e-9)):
        return None, "empty"
    Az, bz = Az[~flat] / nrm[~flat, None], bz[~flat] / nrm[~flat]
    keep = np.abs(Az).sum(axis=1) > bz + 1e-12              # not implied by the box
    Az, bz = Az[keep], bz[keep]
    p = len(mid)
    box_A = np.vstack([np.eye(p), -np.eye(p)])
    allA, allb = np.vstack([Az, box_A]), np.r_[bz, np.ones(2 * p)]
    cheb = linprog(np.r_[np.zeros(p), -1.0], A_ub=np.hstack([allA, np.ones((len(allb), 1))]),
                   b_ub=allb, bounds=[(None, None)] * p + [(0, None)], method="highs")
    if cheb.status != 0 or -cheb.fun < _THIN:
        return None, "thin"
    c = cheb.x[:p]
    slack = allb - allA @ c
    if slack.min() < 0.5 * _THIN:
        return None, "thin"
    try:
        hull = ConvexHull(allA / slack[:, None])
    except (QhullError, ValueError):
        return None, "hull"
    irred = np.zeros(len(allb), dtype=bool)
    irred[hull.vertices] = True
    eq = hull.equations
    vz = np.unique(np.round(c - eq[:, :-1] / eq[:, -1:], 13), axis=0)
    if len(vz) <= p or np.max(allA @ vz.T - allb[:, None]) > 1e-7:
        return None, "hull"
    return (U, Az[irred[:len(bz)]], bz[irred[:len(bz)]], vz), ""


def _facet_centre(A, b, a, beta):
    r"""Chebyshev centre and radius of :math:`\{z : Az \le b,\ a^Tz = \beta\}` measured in the
    hyperplane (each row's norm is that of its component orthogonal to :math:`a`), or
    ``(None, 0)`` when the set is empty."""
    from scipy.optimize import linprog

    p = len(a)
    proj = A - np.outer(A @ a, a)
    nrm = np.linalg.norm(proj, axis=1)
    res = linprog(np.r_[np.zeros(p), -1.0], A_ub=np.hstack([A, nrm[:, None]]), b_ub=b,
                  A_eq=np.r_[a, 0.0][None, :], b_eq=[beta],
                  bounds=[(None, None)] * p + [(0, 1.0)], method="highs")
    if res.status != 0:
        return None, 0.0
    return res.x[:p], float(-res.fun)


def _piece_vertices(A, b, a, beta, centre):
    r"""Vertices of :math:`\{z : Az \le b,\ a^Tz = eta\}` from a point ``centre`` of its
    relative interior: in coordinates :math:`y` of the hyperplane (:math:`z = eta a + Qy`),
    the vertices of the polar hull of :math:`A_jQ / (b_j - A_j z_c)` (Qhull), rows parallel to
    the hyperplane left out (they hold on it). None when Qhull cannot decide."""
    from scipy.linalg import null_space
    from scipy.spatial import ConvexHull, QhullError

    Q = null_space(a[None, :])
    Ay = A @ Q
    slack = b - A @ centre
    keep = np.linalg.norm(Ay, axis=1) > 1e-12
    if np.any(slack[keep] <= 0):
        return None
    yc = Q.T @ (centre - beta * a)
    try:
        hull = ConvexHull(Ay[keep] / slack[keep, None])
    except (QhullError, ValueError):
        return None
    eq = hull.equations
    vy = yc - eq[:, :-1] / eq[:, -1:]
    vz = beta * a + vy @ Q.T
    if np.max(A @ vz.T - b[:, None], initial=0.0) > 1e-7:
        return None
    return vz


# ----------------------------------------------------------------------------- cells
@dataclass
class _Cell:
    r"""A critical region of one horizon in the normalised parameter
    :math:`z = (\theta - m) / h` (``m``, ``h`` the centre and half-widths of the box):
    ``Az z <= bz`` with unit rows, its vertices ``vz``, and whether it is kept (it is not
    inside :math:`F_{N-1}`)."""

    index: int
    horizon: int
    active: tuple
    Az: np.ndarray
    bz: np.ndarray
    vz: np.ndarray
    kept: bool

    def contains(self, z, tol: float = _LOOKUP) -> bool:
        """Whether the point ``z`` (or every row of an array of points) is in the cell."""
        return bool(np.all(np.atleast_2d(z) @ self.Az.T <= self.bz + tol))


class _Store:
    """The cells of one horizon with their bounding boxes, for containment queries."""

    def __init__(self, p: int):
        self.cells: list[_Cell] = []
        self._lo = np.empty((64, p))
        self._hi = np.empty((64, p))

    def add(self, cell: _Cell) -> None:
        k = len(self.cells)
        if k == len(self._lo):
            self._lo = np.vstack([self._lo, np.empty_like(self._lo)])
            self._hi = np.vstack([self._hi, np.empty_like(self._hi)])
        self._lo[k] = cell.vz.min(axis=0) - 1e-9
        self._hi[k] = cell.vz.max(axis=0) + 1e-9
        self.cells.append(cell)

    def find(self, z, kept_only: bool = False, tol: float = _LOOKUP) -> _Cell | None:
        """A cell (a kept one) that contains ``z`` within ``tol``, or None."""
        k = len(self.cells)
        hit = np.flatnonzero(np.all((self._lo[:k] <= z + tol) & (z - tol <= self._hi[:k]),
                                    axis=1))
        for i in hit:
            c = self.cells[i]
            if (c.kept or not kept_only) and c.contains(z, tol):
                return c
        return None


class _Layer:
    r"""The horizon-``N`` problem of the relaxed planner, ``G u <= w + S theta``,
    ``E u = F theta`` (:func:`~flexbeam.outer.explicit._parametric_rows`, the terminal rows
    scaled to unit norm), and its cells."""

    def __init__(self, relaxed: TimeOptimalPlanner, N: int, p: int):
        self.N = N
        self.G, self.w, self.S, E, F, self.Rb, self.Ob = _parametric_rows(relaxed, N)
        # terminal rows to unit norm: the same equalities, but M M^T of the KKT system (and
        # DAQP's tolerances) no longer see the scale of the state (row norms 3e-4 .. 0.2)
        d = 1.0 / np.maximum(np.linalg.norm(E, axis=1), 1e-300)
        self.E, self.F = E * d[:, None], F * d[:, None]
        self.keys: dict[tuple, int] = {}          # active set -> cell index or _FAILED
        self.store = _Store(p)

    def solve(self, theta):
        status, active = _qp(self.G, self.w + self.S @ theta, self.E, self.F @ theta)
        if status == "failed":
            ok = _feasible_lp(self.G, self.w + self.S @ theta, self.E, self.F @ theta)
            status = "failed" if ok else "infeasible"
        return status, active


# ----------------------------------------------------------------------------- builder
def _volume(vz) -> float:
    from scipy.spatial import ConvexHull, QhullError

    try:
        return float(ConvexHull(vz).volume)
    except (QhullError, ValueError):
        return 0.0


class _Builder:
    """State of one build (see :func:`build_complete_law`): the layers, the kept regions and
    the kept cells whose facets are still to cover (largest first)."""

    def __init__(self, planner, relaxed, lower, upper, *, max_regions, deadline, rng, bar):
        self.planner, self.relaxed = planner, relaxed
        self.lower, self.upper = lower, upper
        self.mid, self.half = 0.5 * (lower + upper), 0.5 * (upper - lower)
        self.p = len(lower)
        self.max_regions, self.deadline = max_regions, deadline
        self.rng, self.bar = rng, bar
        self.layers: dict[int, _Layer] = {}
        self.regions: list[Region] = []
        self.heap: list = []                  # (-volume, tie, horizon, cell index)
        self.tie = 0
        self.stopped: str | None = None
        self.stats = {"critical_regions": 0, "qp_solves": 0, "lp_solves": 0,
                      "degenerate_sets": 0, "degenerate": {}, "dropped_inside_previous": 0,
                      "facets": 0, "facets_one_neighbour": 0, "pieces": 0,
                      "pieces_boundary": 0, "pieces_box": 0, "climbs": 0,
                      "unresolved_pieces": 0, "unresolved_radius_max": 0.0,
                      "facets_over_budget": 0, "pieces_through_thin": 0,
                      "seeds_used": 0, "seeds_covered": 0, "seeds_infeasible": 0,
                      "seeds_missed": 0}

    # ------------------------------------------------------------------ coordinates
    def to_z(self, theta):
        return (theta - self.mid) / self.half

    def to_theta(self, z):
        return self.mid + self.half * z

    def layer(self, N: int) -> _Layer:
        if N not in self.layers:
            self.layers[N] = _Layer(self.relaxed, N, self.p)
        return self.layers[N]

    def solve(self, layer: _Layer, theta):
        self.stats["qp_solves"] += 1
        return layer.solve(theta)

    def budget_left(self) -> bool:
        if self.stopped is None:
            if len(self.regions) >= self.max_regions:
                self.stopped = "max_regions"
            elif self.deadline is not None and time.perf_counter() > self.deadline:
                self.stopped = "time_limit"
        return self.stopped is None

    # ------------------------------------------------------------------------ cells
    def cell(self, layer: _Layer, active: tuple) -> _Cell | None:
        """The cell of ``active`` (computed and classified when new), None if degenerate."""
        k = layer.keys.get(active)
        if k is not None:
            return None if k == _FAILED else layer.store.cells[k]
        self.stats["critical_regions"] += 1
        self.stats["lp_solves"] += 1                 # the Chebyshev LP of _region
        res, why = _region(layer.G, layer.w, layer.S, layer.E, layer.F, list(active),
                           self.mid, self.half)
        if res is None:
            layer.keys[active] = _FAILED
            self.stats["degenerate_sets"] += 1
            self.stats["degenerate"][why] = self.stats["degenerate"].get(why, 0) + 1
            return None
        U, Az, bz, vz = res
        kept = not self.inside_previous(layer.N, vz)
        cell = _Cell(index=len(layer.store.cells), horizon=layer.N, active=active, Az=Az,
                     bz=bz, vz=vz, kept=kept)
        layer.store.add(cell)
        layer.keys[active] = cell.index
        if not kept:
            self.stats["dropped_inside_previous"] += 1
            return cell
        self.store(layer, active, U, Az, bz, vz)
        heapq.heappush(self.heap, (-_volume(vz), self.tie, layer.N, cell.index))
        self.tie += 1
        if self.bar is not None:
            self.bar.update(1)
            self.bar.set_postfix(horizon=layer.N, pending=len(self.heap), refresh=False)
        return cell

    def store(self, layer: _Layer, active, U, Az, bz, vz) -> None:
        r"""Store a kept region as :class:`~flexbeam.outer.explicit.Region`: rows in
        :math:`\theta` with unit norm in :math:`z`, the first input :math:`u_0 = f^T\theta + g` from
        ``U``, and the ranges of the base position along its plans from its vertices, as
        :func:`~flexbeam.outer.explicit.build_explicit_law` does: relative to the target,
        :math:`y_b(\theta) = R_b u(\theta) + O_b\theta` (one entry per sub-step) and the
        start :math:`\theta_{p_b}`; relative to the start, :math:`y_b - \theta_{p_b}`."""
        # Az z <= bz  <=>  A theta <= b; the rows keep unit norm in z, so the point
        # location's tolerance (1e-9) is a distance in the normalised parameter: with unit
        # rows in theta it would be 1e-6 of the deflection's range, where the law's gain
        # (several V per unit of z) makes a point accepted that far outside deviate by 6e-6 V
        A = Az / self.half
        b = bz + A @ self.mid
        verts = self.to_theta(vz)
        span = self.upper - self.lower
        blo = np.maximum(verts.min(axis=0) - 1e-9 * span, self.lower)
        bhi = np.minimum(verts.max(axis=0) + 1e-9 * span, self.upper)
        ub = verts @ U[:, 1:].T + U[:, 0]
        yb = ub @ layer.Rb.T + verts @ layer.Ob.T
        e0 = verts[:, BASE_INDEX]
        travel = yb - e0[:, None]                         # p_b(t) - p_b(0)
        self.regions.append(Region(
            A=A, b=b, f=U[0, 1:].copy(), g=float(U[0, 0]), horizon=layer.N, active=active,
            box_lo=blo, box_hi=bhi,
            base_lo=float(min(yb.min(), e0.min())), base_hi=float(max(yb.max(), e0.max())),
            travel_lo=float(min(travel.min(), 0.0)), travel_hi=float(max(travel.max(), 0.0))))

    def inside_previous(self, N: int, vz) -> bool:
        r"""Whether the cell of vertices ``vz`` lies in :math:`F_{N-1}` (convex): every vertex,
        pulled by a relative :data:`_SHRINK` towards the vertex mean, is feasible for
        horizon ``N - 1``."""
        if N - 1 < 1:
            return False
        prev = self.layer(N - 1)
        c = vz.mean(axis=0)
        for v in vz:
            if self.solve(prev, self.to_theta(v + _SHRINK * (c - v)))[0] != "feasible":
                return False
        return True

    def cell_at(self, layer: _Layer, z) -> tuple[str, _Cell | None]:
        """The cell of the optimal active set at ``z``: ``("infeasible", None)``,
        ``("failed", None)``, ``("ok", cell)`` (it contains ``z``), or ``("miss", cell or
        None)`` (a degenerate active set, or numerics)."""
        known = layer.store.find(z)
        if known is not None:
            return "ok", known
        status, active = self.solve(layer, self.to_theta(z))
        if status != "feasible":
            return status, None
        c = self.cell(layer, active)
        return ("ok" if c is not None and c.contains(z, 1e-9) else "miss"), c

    def min_horizon(self, z, h: int) -> int | None:
        r"""The smallest horizon :math:`\ge h` whose problem is feasible at ``z`` (None: none
        up to ``max_horizon``): :math:`h` when a known cell of :math:`h` holds ``z`` or its
        QP is feasible, else the relaxed planner's horizon search (feasibility is monotone
        in the horizon)."""
        layer = self.layer(h)
        if layer.store.find(z) is not None:
            return h
        status, _ = self.solve(layer, self.to_theta(z))
        if status == "feasible":
            return h
        self.stats["climbs"] += 1
        self.relaxed.reset()
        u = self.relaxed.minimum_time(self.to_theta(z), 0.0)
        if u is None:
            return None
        return max(h + 1, len(u))

    # -------------------------------------------------------------------- exploring
    def seed(self, theta) -> None:
        """A kept cell at ``theta`` of its minimum horizon (the relaxed planner's search)."""
        z = self.to_z(np.asarray(theta, float))
        if np.any(np.abs(z) > 1.0):
            return
        self.relaxed.reset()
        u = self.relaxed.minimum_time(self.to_theta(z), 0.0)
        if u is None or len(u) == 0:
            self.stats["seeds_infeasible"] += 1
            return
        layer = self.layer(len(u))
        if layer.store.find(z) is not None:
            self.stats["seeds_covered"] += 1
            return
        status, c = self.cell_at(layer, z)
        self.stats["seeds_used" if status == "ok" else "seeds_missed"] += 1

    def run(self) -> None:
        """Cover the facets of the kept cells, largest cell first, until none is left or the
        budget is spent."""
        while self.heap and self.budget_left():
            item = heapq.heappop(self.heap)
            cell = self.layers[item[2]].store.cells[item[3]]
            for i in range(len(cell.bz)):
                if not self.cover(cell, i):
                    heapq.heappush(self.heap, item)     # its facets are not all covered
                    return

    def beyond(self, centre, a, h: int):
        r"""The cell beyond the facet point ``centre`` (outward normal ``a``) of the smallest
        horizon :math:`\ge h` feasible there: ``("cell", cell)``, ``("boundary", None)``
        (no horizon up to ``max_horizon`` is feasible beyond), ``("box", None)`` (beyond is
        outside the box) or ``("unresolved", None)``. The point beyond is ``centre + eps a``
        for the step lengths :data:`_STEPS` in turn; a cell counts only if it contains
        ``centre`` too (within :data:`_REACH`), i.e. it borders the facet there. Failing
        that (a region thinner than :data:`_THIN` along the facet), ``("through", cell)``:
        a cell 1e-6 or 1e-5 beyond that contains ``centre`` within :data:`_THROUGH`; it is
        subtracted with its rows relaxed by :data:`_THROUGH`."""
        box = 0
        for eps in _STEPS:
            z = centre + eps * a
            if np.any(np.abs(z) > 1.0):
                box += 1
                continue
            N = self.min_horizon(z, h)
            if N is None:
                return "boundary", None
            status, c = self.cell_at(self.layer(N), z)
            if status == "ok" and c.contains(centre, _REACH):
                return "cell", c
        if box == len(_STEPS):
            return "box", None
        # a region thinner than _THIN (not stored) may lie along the facet: the cell just
        # beyond it, within _THROUGH of the facet point, covers the facet there
        for eps in (1e-6, 1e-5):
            z = centre + eps * a
            if np.all(np.abs(z) <= 1.0):
                N = self.min_horizon(z, h)
                if N is None:
                    return "boundary", None
                status, c = self.cell_at(self.layer(N), z)
                if status == "ok" and c.contains(centre, _THROUGH):
                    self.stats["pieces_through_thin"] += 1
                    return "through", c
        return "unresolved", None

    def cover(self, cell: _Cell, i: int) -> bool:
        r"""Cover facet ``i`` of ``cell`` with the cells beyond it.

        The facet :math:`P = \{z \in \text{cell} \cap [-1, 1]^p : a_i^Tz = b_i\}` is a list of
        pieces (polytopes in its hyperplane), each with a horizon :math:`h` (first the
        cell's). For a piece, a point of its relative interior (the mean of the facet's
        vertices for the whole facet, else the in-plane Chebyshev centre, an LP) is moved
        across the facet (:meth:`beyond`); the cell found there, of horizon :math:`h' \ge h`,
        is subtracted from the piece (the region difference
        :math:`P \setminus R = \bigcup_j P \cap \{r_k \le 0,\ k < j\} \cap \{r_j \ge 0\}`),
        and the rest keeps horizon :math:`h'`. A piece ends when it is thinner than
        :data:`_PIECE`, covered, beyond the box, or on the boundary of
        :math:`F_{N_{max}}`. Horizons only grow along a facet: if a point beyond the
        facet is infeasible for :math:`h`, the facet's hyperplane supports the convex
        :math:`F_h`, so the whole facet borders :math:`h' > h`. Returns False when the
        build's budget ran out before the facet was covered."""
        st = self.stats
        st["facets"] += 1
        p = self.p
        a, beta = cell.Az[i], cell.bz[i]
        fv = cell.vz[np.abs(cell.vz @ a - beta) <= _ON_FACET]
        others = np.ones(len(cell.bz), dtype=bool)
        others[i] = False
        base_A = np.vstack([cell.Az[others], np.eye(p), -np.eye(p)])
        base_b = np.r_[cell.bz[others], np.ones(2 * p)]
        pieces = [(np.zeros((0, p)), np.zeros(0), cell.horizon, fv if len(fv) >= p else None)]
        seen = 0
        while pieces:
            if not self.budget_left():
                return False
            exA, exb, h, verts = pieces.pop()
            if seen >= _MAX_PIECES:
                st["unresolved_pieces"] += len(pieces) + 1
                st["facets_over_budget"] += 1
                return True
            PA, Pb = np.vstack([base_A, exA]), np.r_[base_b, exb]
            if verts is not None:
                centre = verts.mean(axis=0)
            else:
                st["lp_solves"] += 1
                centre, r = _facet_centre(PA, Pb, a, beta)
                if centre is None or r < _PIECE:
                    continue
                verts = _piece_vertices(PA, Pb, a, beta, centre)
            st["pieces"] += 1
            seen += 1
            kind, nb = self.beyond(centre, a, h)
            if kind == "boundary":
                st["pieces_boundary"] += 1
                continue
            if kind == "box":
                st["pieces_box"] += 1
                continue
            if kind == "unresolved":
                st["unresolved_pieces"] += 1
                if exb.size:
                    st["unresolved_radius_max"] = max(st["unresolved_radius_max"], r)
                continue
            slack = _THROUGH if kind == "through" else 0.0
            if verts is not None and nb.contains(verts, 1e-9 + slack):
                st["facets_one_neighbour"] += 1
                continue
            # region difference: the parts of the piece outside nb. Rows of nb parallel to
            # the hyperplane are constant on it and hold there (nb contains the centre): they
            # cut nothing (one of them is nb's side of the facet itself)
            nbz = nb.bz + slack          # a cell found through a thin region: its rows
            cut = nb.Az @ verts.T - nbz[:, None] > 1e-9 if verts is not None else None
            parallel = np.abs(nb.Az @ a) > 1.0 - 1e-9
            for j in range(len(nb.bz)):
                if parallel[j] or (cut is not None and not cut[j].any()):
                    continue                   # no point of the piece beyond row j
                pieces.append((np.vstack([exA, nb.Az[:j], -nb.Az[j]]),
                               np.r_[exb, nbz[:j], -nbz[j]], nb.horizon, None))
        return True


# ------------------------------------------------------------------------------- survey
@dataclass(frozen=True)
class BoxSurvey:
    r"""Where in the law's box the relaxed problem has no plan, from seeded uniform samples.

    Attributes
    ----------
    samples : int
    feasible : int
        Parameters with a minimum-time plan within ``max_horizon`` steps.
    outside_x : int
        Infeasible because the state itself violates X' (tightened): no plan can start there.
    unreachable : int
        Inside X', but no plan reaches the target within ``max_horizon`` steps while keeping
        the (continuous) reference in X'.
    located : int
        Feasible parameters that the law's regions contain.
    """

    samples: int
    feasible: int
    outside_x: int
    unreachable: int
    located: int


def survey_box(law: ExplicitLaw, planner: TimeOptimalPlanner, samples: int, seed: int = 0
               ) -> BoxSurvey:
    """Classify ``samples`` seeded uniform parameters of the law's box (:class:`BoxSurvey`)
    with the relaxed problem (no base-position rows; the law checks those per region)."""
    from .explicit import locate_python

    g = planner.grid
    relaxed = relaxed_planner(planner)
    rng = np.random.default_rng(seed)
    feasible = outside = unreachable = located = 0
    free = np.ones(len(g.lower), dtype=bool)
    free[BASE_INDEX] = False
    for theta in rng.uniform(law.lower, law.upper, (samples, law.parameters)):
        y = g.H @ theta
        relaxed.reset()
        u = relaxed.minimum_time(theta, 0.0)
        if u is not None:
            feasible += 1
            located += locate_python(law, theta)[1] >= 0
        elif np.any((y < g.lower)[free] | (y > g.upper)[free]):
            outside += 1
        else:
            unreachable += 1
    return BoxSurvey(samples=samples, feasible=feasible, outside_x=outside,
                     unreachable=unreachable, located=located)


# ------------------------------------------------------------------------------ builder
def build_complete_law(planner: TimeOptimalPlanner, *, progress: bool = False,
                       max_regions: int = 200_000, time_limit_s: float | None = None,
                       seed: int = 0, samples: int = 0, moves_between: tuple[float, ...] = (),
                       box_scale: float = 1.0, meta: dict | None = None) -> ExplicitLaw:
    r"""The explicit minimum-time law on the planner's grid (use T as ``Ts``), complete over
    the parameter box: every parameter whose relaxed problem (no base-position rows) has a
    plan within ``max_horizon`` steps lies in a stored region of its minimum horizon.

    Let :math:`F_N` be the parameters :math:`\theta` for which the horizon-:math:`N` QP

    .. math:: \min_u \tfrac12\|u\|^2 \ \text{s.t.}\ G_N u \le w_N + S_N\theta,\
              E_N u = F_N\theta

    is feasible (:func:`~flexbeam.outer.explicit._parametric_rows`). A rest state stays at
    rest, so :math:`F_{N-1} \subseteq F_N`, all convex; on
    :math:`D_N = F_N \setminus F_{N-1}` the minimum-time law is the first input of the
    horizon-:math:`N` optimiser, affine on each critical region (:func:`_region`). Point
    location takes the smallest horizon, so the law is complete iff, for every :math:`N`,
    the stored regions of horizon :math:`N` cover :math:`D_N` within the box. A critical
    region of horizon :math:`N` is stored (kept) unless it lies in the convex
    :math:`F_{N-1}` (all its vertices feasible for :math:`N - 1`).

    Exploration (the geometric algorithm of the mp-QP literature: Tøndel, Johansen and
    Bemporad 2003; Spjøtvold et al. 2006 for facets without the facet-to-facet property), in
    the parameter normalised to :math:`z \in [-1, 1]^p`: every facet of every kept region is
    *covered* (:meth:`_Builder.cover`): a point of the facet is moved a small distance
    across it, the optimal active set there (DAQP) gives the neighbouring critical region,
    which is subtracted from the facet, and so on until nothing of the facet is left. Beyond
    a facet on :math:`\partial F_N` the same is done with the smallest horizon feasible
    there. Why this covers every :math:`D_N`: a component :math:`C` of :math:`D_N` borders
    :math:`\partial F_{N-1}` (a segment from :math:`C` into the convex :math:`F_{N-1}`
    leaves :math:`C` only there), at a facet of a kept region of some horizon
    :math:`M < N` on :math:`\partial F_M`; covering that facet with the smallest feasible
    horizon beyond it finds regions of :math:`C`; and inside :math:`C` the kept regions are
    connected across their facets, all of which are covered. The start is the region of
    horizon :math:`n` (the state dimension) next to the rest state :math:`\theta = 0`
    (:math:`F_n` has an interior there), plus optional seeds (``samples`` uniform points,
    the grid states of the moves between ``moves_between``), which change nothing but the
    order. Tolerances (in :math:`z`): facet pieces thinner than :data:`_PIECE` and regions
    thinner than :data:`_THIN` are neglected; steps across a facet are :data:`_STEPS`.

    Parameters
    ----------
    planner : TimeOptimalPlanner
    progress : bool
        A progress bar (tqdm) of the stored regions on standard error.
    max_regions : int
        Stop when this many regions are stored (``meta["complete"]`` is then False).
    time_limit_s : float, optional
        Stop after this much wall time (``meta["complete"]`` is then False).
    seed : int
        Seed of the optional samples.
    samples : int
        Uniform seed parameters.
    moves_between : tuple of float
        Positions whose pairwise rest-to-rest moves give seed parameters.
    box_scale : float
        The declared parameter box: :func:`parameter_box` scaled by this factor around the
        rest state :math:`\theta = 0` (the law's box; 1 is the whole box of X').
    meta : dict, optional
        Provenance merged into the law's metadata.

    Returns
    -------
    ExplicitLaw
        With ``meta``: ``builder``, ``complete`` (exploration finished within the budget
        with no unresolved facet piece), ``stopped`` (why not), ``regions_per_horizon``,
        ``pending_regions`` (kept regions whose facets were not covered), ``exploration``
        (counts: critical regions, degenerate active sets by reason, QP and LP solves,
        facets, pieces by outcome), timings, and ``depends_on``.
    """
    from tqdm import tqdm

    if isinstance(max_regions, bool) or not isinstance(max_regions, (int, np.integer)) \
            or max_regions < 1:
        raise ValueError(f"max_regions = {max_regions!r}: must be an integer >= 1")
    if time_limit_s is not None and not time_limit_s > 0:
        raise ValueError(f"time_limit_s = {time_limit_s!r}: must be > 0")
    if samples < 0:
        raise ValueError(f"samples = {samples!r}: must be >= 0")
    t0 = time.perf_counter()
    g = planner.grid
    n = g.n
    lower, upper = parameter_box(planner)
    if not 0.0 < box_scale <= 1.0:
        raise ValueError(f"box_scale = {box_scale!r}: must lie in (0, 1]")
    lower, upper = box_scale * lower, box_scale * upper     # around the rest state theta = 0
    relaxed = relaxed_planner(planner)
    rng = np.random.default_rng(np.random.SeedSequence([seed, 0x9A57]))
    bar = tqdm(desc="complete law", unit="region", disable=not progress, leave=False)
    deadline = None if time_limit_s is None else t0 + float(time_limit_s)
    b = _Builder(planner, relaxed, lower, upper, max_regions=max_regions, deadline=deadline,
                 rng=rng, bar=bar)
    # the rest state theta = 0: F_n holds a ball around it (n steps: controllable)
    half = 0.5 * (upper - lower)
    thetas = [1e-4 * half * rng.standard_normal(n) for _ in range(4)]
    thetas += list(rng.uniform(lower, upper, (samples, n)))
    for a in moves_between:
        for c in moves_between:
            if a != c:
                plan = planner.solve(g.rest_state(a), c)
                if plan.feasible:
                    thetas += [x - c * np.eye(n)[BASE_INDEX] for x in plan.x[:-1]]
    for theta in thetas:
        b.seed(theta)
    t_seeds = time.perf_counter() - t0
    b.run()
    bar.close()
    t_build = time.perf_counter() - t0
    law = ExplicitLaw(regions=list(b.regions), lower=lower, upper=upper, sample_period=g.Ts,
                      budget=g.budget, base_lower=float(g.lower[BASE_INDEX]),
                      base_upper=float(g.upper[BASE_INDEX]))
    law.tree = _build_tree(law)
    st = dict(b.stats)
    hs = np.array([r.horizon for r in b.regions], dtype=int)
    per = {int(N): int(np.sum(hs == N)) for N in np.unique(hs)}
    stats = {
        "builder": "complete (facet exploration)",
        "complete": b.stopped is None and not b.heap and st["unresolved_pieces"] == 0,
        "stopped": b.stopped,
        "regions_per_horizon": per,
        "pending_regions": len(b.heap),
        "exploration": st,
        "seeds": len(thetas), "box_scale": float(box_scale),
        "tolerances": {"step": list(_STEPS), "piece": _PIECE, "thin": _THIN,
                       "on_facet": _ON_FACET, "reach": _REACH, "through": _THROUGH},
        "time_seeds_s": t_seeds, "time_regions_s": t_build,
        "time_tree_s": time.perf_counter() - t0 - t_build,
    }
    law.build_time_s = time.perf_counter() - t0
    law.meta = dict(meta or {}, **stats, depends_on=law_dependencies(planner))
    return law
