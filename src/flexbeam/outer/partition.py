"""A complete explicit law (29): the critical regions of every horizon, by facet exploration."""

from __future__ import annotations

import heapq
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .highs_lp import solve_lp
from .law import BASE_INDEX, ExplicitLaw, Region, law_dependencies
from .mpqp import (_parametric_rows, base_extremes, parameter_box, relaxed_planner,
                   unit_terminal_rows)
from .search_tree import build_tree
from .timeoptimal import TimeOptimalPlanner

__all__ = ["build_complete_law", "relaxed_planner", "parameter_box", "survey_box",
           "BoxSurvey", "CHECKPOINT_VERSION"]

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


_BATCH = 16               # kept cells whose facets one round covers (not the worker count)

#: Version of the checkpoint file of :func:`build_complete_law`.
CHECKPOINT_VERSION = 1


# ----------------------------------------------------------------------------- solvers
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
    :func:`~flexbeam.outer.mpqp._critical_region`). Its rows are reduced in :math:`z`:
    rows implied by the box are dropped, the Chebyshev centre :math:`c` (an LP, with the box)
    must have radius at least :data:`_THIN`, and the irredundant rows are the vertices of the
    convex hull of :math:`a_i/(b_i - a_i^Tc)` (Qhull), whose facets give the region's
    vertices; every vertex is checked against every row. Returns ``(U, Az, bz, vz, r)``:
    :math:`u = U[1; \theta]`, unit rows ``Az z <= bz`` without the box rows, the
    vertices and the Chebyshev radius."""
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
    cheb = solve_lp(np.r_[np.zeros(p), -1.0], np.hstack([allA, np.ones((len(allb), 1))]),
                    allb, lb=np.r_[np.full(p, -np.inf), 0.0])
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
    return (U, Az[irred[:len(bz)]], bz[irred[:len(bz)]], vz, float(-cheb.fun)), ""


def _facet_centre(A, b, a, beta):
    r"""Chebyshev centre and radius of :math:`\{z : Az \le b,\ a^Tz = \beta\}` measured in the
    hyperplane (each row's norm is that of its component orthogonal to :math:`a`), or
    ``(None, 0)`` when the set is empty."""
    p = len(a)
    proj = A - np.outer(A @ a, a)
    nrm = np.linalg.norm(proj, axis=1)
    res = solve_lp(np.r_[np.zeros(p), -1.0], np.hstack([A, nrm[:, None]]), b,
                   np.r_[a, 0.0][None, :], [beta], lb=np.r_[np.full(p, -np.inf), 0.0],
                   ub=np.r_[np.full(p, np.inf), 1.0])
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
    """The cells of one horizon with their bounding boxes and their rows stacked, for
    containment queries of one point against all candidate cells at once."""

    def __init__(self, p: int):
        self.cells: list[_Cell] = []
        self._lo = np.empty((64, p))
        self._hi = np.empty((64, p))
        self._start = np.zeros(65, dtype=np.intp)      # rows of cell k: _start[k]:_start[k+1]
        self._kept = np.zeros(64, dtype=bool)
        self._A = np.empty((1024, p))
        self._b = np.empty(1024)

    def add(self, cell: _Cell) -> None:
        k = len(self.cells)
        if k == len(self._lo):
            self._lo = np.vstack([self._lo, np.empty_like(self._lo)])
            self._hi = np.vstack([self._hi, np.empty_like(self._hi)])
            self._kept = np.r_[self._kept, np.zeros_like(self._kept)]
            self._start = np.r_[self._start, np.zeros(k, dtype=np.intp)]
        r0, m = self._start[k], len(cell.bz)
        while r0 + m > len(self._b):
            self._A = np.vstack([self._A, np.empty_like(self._A)])
            self._b = np.r_[self._b, np.empty_like(self._b)]
        self._A[r0:r0 + m] = cell.Az
        self._b[r0:r0 + m] = cell.bz
        self._start[k + 1] = r0 + m
        self._lo[k] = cell.vz.min(axis=0) - 1e-9
        self._hi[k] = cell.vz.max(axis=0) + 1e-9
        self._kept[k] = cell.kept
        self.cells.append(cell)

    def truncate(self, k: int) -> None:
        """Forget the cells from index ``k`` on."""
        del self.cells[k:]

    def find(self, z, kept_only: bool = False, tol: float = _LOOKUP) -> _Cell | None:
        """The first cell (kept cell) that contains ``z`` within ``tol``, or None: the
        cells whose bounding box holds ``z`` are tested together, row by row."""
        k = len(self.cells)
        hit = np.flatnonzero(np.all((self._lo[:k] <= z + tol) & (z - tol <= self._hi[:k]),
                                    axis=1))
        if kept_only:
            hit = hit[self._kept[hit]]
        if len(hit) == 0:
            return None
        start, count = self._start[hit], self._start[hit + 1] - self._start[hit]
        rows = np.repeat(start - np.r_[0, np.cumsum(count)[:-1]], count) + np.arange(count.sum())
        out = np.r_[self._A[rows] @ z > self._b[rows] + tol, False]    # (a cell may have
        bad = np.logical_or.reduceat(out, np.r_[0, np.cumsum(count)[:-1]])  # no rows)
        bad[count == 0] = False
        good = np.flatnonzero(~bad)
        return self.cells[hit[good[0]]] if len(good) else None


def _reflection(G, w, S):
    r"""The row permutation :math:`\pi` with :math:`G_\pi = -G`, :math:`S_\pi = -S`,
    :math:`w_\pi = w` exactly, or None. With it, :math:`\theta \mapsto -\theta` maps the
    problem onto itself (:math:`u \mapsto -u`; the terminal rows :math:`Eu = F\theta`
    always are): the critical region of the active set :math:`\mathcal A` at
    :math:`\theta` is the reflection of that of :math:`\pi(\mathcal A)`, with the plan
    :math:`u(\theta) = -u'(-\theta)`."""
    X = np.hstack([G, S, w[:, None]]) + 0.0          # + 0.0: -0.0 and 0.0 alike
    Y = np.hstack([-G, -S, w[:, None]]) + 0.0
    where = {row.tobytes(): j for j, row in enumerate(X)}
    perm = np.array([where.get(row.tobytes(), -1) for row in Y], dtype=np.intp)
    if len(where) != len(X) or np.any(perm < 0):
        return None
    return perm


class _Layer:
    r"""The horizon-``N`` problem of the relaxed planner, ``G u <= w + S theta``,
    ``E u = F theta`` (:func:`~flexbeam.outer.mpqp._parametric_rows`, the terminal rows
    scaled to unit norm), and its cells."""

    def __init__(self, relaxed: TimeOptimalPlanner, N: int, p: int):
        self.N = N
        self.G, self.w, self.S, E, F, self.Rb, self.Ob = _parametric_rows(relaxed, N)
        self.E, self.F = unit_terminal_rows(E, F)
        self.keys: dict[tuple, int] = {}          # active set -> cell index or _FAILED
        self.store = _Store(p)
        self.reflect = _reflection(self.G, self.w, self.S)

    def solve(self, theta):
        status, active = _qp(self.G, self.w + self.S @ theta, self.E, self.F @ theta)
        if status == "failed":
            ok = _feasible_lp(self.G, self.w + self.S @ theta, self.E, self.F @ theta)
            status = "failed" if ok else "infeasible"
        return status, active


# ----------------------------------------------------------------------------- explorer
def _zero_stats() -> dict:
    """The counters of the exploration (work done: solves, facets, pieces, seeds)."""
    return {"critical_regions": 0, "qp_solves": 0, "lp_solves": 0, "degenerate_sets": 0,
            "degenerate": {}, "dropped_inside_previous": 0, "facets": 0,
            "facets_one_neighbour": 0, "pieces": 0, "pieces_boundary": 0, "pieces_box": 0,
            "climbs": 0, "unresolved_pieces": 0, "unresolved_radius_max": 0.0,
            "facets_over_budget": 0, "pieces_through_thin": 0, "seeds_used": 0,
            "seeds_covered": 0, "seeds_infeasible": 0, "seeds_missed": 0, "reflected": 0}


#: Counters of :func:`_zero_stats` that count distinct cells (set when results are merged,
#: not summed over tasks, which may find the same cell).
_CELL_COUNTS = ("critical_regions", "degenerate_sets", "degenerate", "dropped_inside_previous",
                "reflected")


def _add_stats(total: dict, part: dict) -> None:
    for k, v in part.items():
        if k in _CELL_COUNTS:
            continue
        total[k] = max(total[k], v) if k == "unresolved_radius_max" else total[k] + v


class _Explorer:
    r"""The cells of every horizon found so far (:class:`_Layer`), and the exploration of one
    seed or one facet against them (:meth:`task`).

    A task adds the cells it finds to the layers while it runs and takes them out again at
    its end, returning them; the layers change only by :meth:`apply`, in the order in which
    the build merges the tasks' results. A task's result is thus a function of the merged
    state and the task alone, whichever process runs it and whatever else its round holds,
    and a build gives the same partition with any number of workers."""

    def __init__(self, relaxed: TimeOptimalPlanner, lower, upper, reflect: bool = False):
        self.relaxed = relaxed
        self.lower, self.upper = np.asarray(lower, float), np.asarray(upper, float)
        self.mid, self.half = 0.5 * (self.lower + self.upper), 0.5 * (self.upper - self.lower)
        self.p = len(self.lower)
        # theta -> -theta is z -> -z only in a box symmetric about theta = 0
        self.reflect = bool(reflect) and np.array_equal(-self.lower, self.upper)
        self.layers: dict[int, _Layer] = {}
        self.stats = _zero_stats()
        self._found: list = []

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

    # ------------------------------------------------------------------ the state
    def _add(self, layer: _Layer, active: tuple, Az, bz, vz, kept: bool) -> _Cell:
        cell = _Cell(index=len(layer.store.cells), horizon=layer.N, active=active, Az=Az,
                     bz=bz, vz=vz, kept=kept)
        layer.store.add(cell)
        layer.keys[active] = cell.index
        return cell

    def apply(self, entries) -> list:
        """Merge found cells ``(N, active, data)`` in order (``data``: ``(Az, bz, vz, kept,
        ...)``, or the reason a degenerate active set failed); returns the new ones."""
        new = []
        for N, active, data in entries:
            layer = self.layer(N)
            if active in layer.keys:
                continue
            if isinstance(data, str):
                layer.keys[active] = _FAILED
            else:
                self._add(layer, active, *data[:4])
            new.append((N, active, data))
        return new

    def task(self, payload) -> tuple[list, dict]:
        """Run ``("seed", theta)`` (:meth:`seed`) or ``("facet", (N, index, i))`` (cover
        facet ``i`` of cell ``index`` of horizon ``N``, :meth:`cover`) and return the cells
        it found, in order, with the task's counters; the layers are left as they were."""
        kind, arg = payload
        self.stats, self._found = _zero_stats(), []
        marks = {N: len(layer.store.cells) for N, layer in self.layers.items()}
        try:
            if kind == "seed":
                self.seed(np.asarray(arg, float))
            else:
                N, index, i = arg
                self.cover(self.layers[N].store.cells[index], i)
        finally:
            for N, active, _ in self._found:
                del self.layers[N].keys[active]
            for N, layer in self.layers.items():
                layer.store.truncate(marks.get(N, 0))
        return self._found, self.stats

    # ------------------------------------------------------------------------ cells
    def cell(self, layer: _Layer, active: tuple) -> _Cell | None:
        """The cell of ``active`` (computed and classified when new), None if degenerate."""
        k = layer.keys.get(active)
        if k is not None:
            return None if k == _FAILED else layer.store.cells[k]
        self.stats["lp_solves"] += 1                 # the Chebyshev LP of _region
        res, why = _region(layer.G, layer.w, layer.S, layer.E, layer.F, list(active),
                           self.mid, self.half)
        twin = self.twin(layer, active)
        if res is None:
            layer.keys[active] = _FAILED
            self._found.append((layer.N, active, why))
            if twin is not None:
                layer.keys[twin] = _FAILED
                self._found.append((layer.N, twin, why))
            return None
        U, Az, bz, vz, radius = res
        kept = not self.inside_previous(layer.N, vz)
        cell = self._add(layer, active, Az, bz, vz, kept)
        region = self.region(layer, active, U, Az, bz, vz) if kept else None
        size = radius if kept else 0.0       # the order of exploration: largest first
        self._found.append((layer.N, active, (Az, bz, vz, kept, region, size, False)))
        if twin is not None:
            # the reflected cell: rows -Az z <= bz, vertices -vz, plan u(theta) = -u(-theta)
            tA, tv, tU = 0.0 - Az, 0.0 - vz, U.copy()
            tU[:, 0] = 0.0 - U[:, 0]
            self._add(layer, twin, tA, bz.copy(), tv, kept)
            tregion = self.region(layer, twin, tU, tA, bz, tv) if kept else None
            self._found.append((layer.N, twin, (tA, bz.copy(), tv, kept, tregion, size, True)))
        return cell

    def twin(self, layer: _Layer, active: tuple) -> tuple | None:
        """The active set of the reflected cell when the build uses the reflection and it
        is another, not yet known set; else None."""
        if not self.reflect or layer.reflect is None:
            return None
        twin = tuple(sorted(int(j) for j in layer.reflect[list(active)]))
        return None if twin == tuple(active) or twin in layer.keys else twin

    def region(self, layer: _Layer, active, U, Az, bz, vz) -> Region:
        r"""A kept cell as a :class:`~flexbeam.outer.law.Region`: rows in :math:`\theta`
        with unit norm in :math:`z`, the first input :math:`u_0 = f^T\theta + g` from ``U``,
        and the base position along its plans (:func:`~flexbeam.outer.mpqp.base_extremes`:
        the ranges and the exact rows) from its vertices."""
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
        return Region(A=A, b=b, f=U[0, 1:].copy(), g=float(U[0, 0]), horizon=layer.N,
                      active=active, box_lo=blo, box_hi=bhi,
                      **base_extremes(verts, U, layer.Rb, layer.Ob))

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
        :math:`F_h`, so the whole facet borders :math:`h' > h`. Returns True (a facet over
        :data:`_MAX_PIECES` pieces is counted in ``facets_over_budget``)."""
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
    from .search_tree import locate_python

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
class _Build:
    """The merged state of one build: the explorer's layers, the kept regions in the order
    found, the kept cells whose facets are still to cover (largest first), the counters,
    and the history of merged cells (what a worker or a checkpoint replays)."""

    def __init__(self, explorer: _Explorer):
        self.explorer = explorer
        self.regions: list[Region] = []
        self.heap: list = []                  # (-Chebyshev radius, tie, horizon, cell index)
        self.tie = 0
        self.rounds = 0
        self.seeded = False
        self.elapsed_s = 0.0
        self.stats = _zero_stats()
        self.history: list = []               # merged cells, without regions (for workers)

    def merge(self, results) -> int:
        """Merge the tasks' results in order; returns the number of new kept regions."""
        st = self.stats
        added = 0
        for found, part in results:
            _add_stats(st, part)
            for N, active, data in self.explorer.apply(found):
                self.history.append((N, active, data if isinstance(data, str) else data[:4]))
                if isinstance(data, str):
                    st["degenerate_sets"] += 1
                    st["degenerate"][data] = st["degenerate"].get(data, 0) + 1
                    continue
                st["critical_regions"] += 1
                Az, bz, vz, kept, region, size, twin = data
                st["reflected"] += bool(twin)
                if not kept:
                    st["dropped_inside_previous"] += 1
                    continue
                self.regions.append(region)
                added += 1
                if twin:            # its facets are the reflections of its original's
                    continue
                index = self.explorer.layers[N].keys[active]
                heapq.heappush(self.heap, (-size, self.tie, N, index))
                self.tie += 1
        return added

    def pending(self) -> int:
        """Kept regions whose facets are not covered yet: the cells in the heap and the
        reflections stored with them (whose facets are covered by reflection only once
        their original's are)."""
        ex = self.explorer
        twins = 0
        for _, _, N, index in self.heap:
            layer = ex.layers[N]
            if ex.reflect and layer.reflect is not None:
                active = layer.store.cells[index].active
                twin = tuple(sorted(int(j) for j in layer.reflect[list(active)]))
                twins += twin != tuple(active) and layer.keys.get(twin, _FAILED) != _FAILED
        return len(self.heap) + twins

    def next_round(self) -> tuple[list, list]:
        """The next batch of kept cells (up to :data:`_BATCH`, largest first) and the tasks
        that cover all their facets."""
        batch = [heapq.heappop(self.heap) for _ in range(min(_BATCH, len(self.heap)))]
        tasks = [("facet", (N, index, i)) for _, _, N, index in batch
                 for i in range(len(self.explorer.layers[N].store.cells[index].bz))]
        return batch, tasks

    # ------------------------------------------------------------------ checkpoints
    def save(self, path, fingerprint: dict) -> None:
        """Write the state after a round (atomically; a pickle: read only your own)."""
        import pickle

        from ..files import atomic_write

        state = {"version": CHECKPOINT_VERSION, "fingerprint": fingerprint,
                 "history": self.history, "regions": self.regions, "heap": self.heap,
                 "tie": self.tie, "rounds": self.rounds, "seeded": self.seeded,
                 "elapsed_s": self.elapsed_s, "stats": self.stats}
        with atomic_write(path, "wb") as fh:
            pickle.dump(state, fh, protocol=pickle.HIGHEST_PROTOCOL)

    def restore(self, path, fingerprint: dict) -> None:
        """Continue from a checkpoint written by :meth:`save` for the same build.

        Raises
        ------
        ValueError
            Naming the file and the item that differs (another design, box, seeds or
            version), or when it is not a checkpoint.
        """
        import pickle

        try:
            with open(path, "rb") as fh:
                state = pickle.load(fh)
        except Exception as exc:
            raise ValueError(f"checkpoint {path}: not readable as a checkpoint ({exc})") from None
        if not isinstance(state, dict) or state.get("version") != CHECKPOINT_VERSION:
            version = state.get("version") if isinstance(state, dict) else None
            raise ValueError(f"checkpoint {path}: version {version!r} must be "
                             f"{CHECKPOINT_VERSION}")
        have = state.get("fingerprint", {})
        for k, v in fingerprint.items():
            if have.get(k) != v:
                raise ValueError(f"checkpoint {path}: written for another build: {k} = "
                                 f"{have.get(k)!r} there, {v!r} here")
        self.explorer.apply(state["history"])
        self.history = list(state["history"])
        for k in ("regions", "heap", "tie", "rounds", "seeded", "elapsed_s", "stats"):
            setattr(self, k, state[k])


def _explorer(relaxed, lower, upper, reflect) -> _Explorer:
    """A worker's explorer (module level: the factory of :class:`~.build_pool.MirrorPool`)."""
    return _Explorer(relaxed, lower, upper, reflect)


def _fingerprint(planner, lower, upper, thetas, reflect) -> dict:
    """What a checkpoint must match: the design, the box, the seeds, the batch and whether
    the reflection is used."""
    import hashlib

    seeds = hashlib.sha256(np.ascontiguousarray(np.asarray(thetas, float)).tobytes()).hexdigest()
    return {"depends_on": law_dependencies(planner), "lower": [float(v) for v in lower],
            "upper": [float(v) for v in upper], "seeds": seeds, "batch": _BATCH,
            "reflect": bool(reflect)}


def build_complete_law(planner: TimeOptimalPlanner, *, progress: bool = False,
                       max_regions: int = 200_000, time_limit_s: float | None = None,
                       seed: int = 0, samples: int = 0, moves_between: tuple[float, ...] = (),
                       box_scale: float = 1.0, workers: int = 1, scheduler: str | None = None,
                       checkpoint: str | None = None, checkpoint_interval_s: float = 60.0,
                       reflect: bool = True, meta: dict | None = None) -> ExplicitLaw:
    r"""The explicit minimum-time law on the planner's grid (use T as ``Ts``), complete over
    the parameter box: every parameter whose relaxed problem (no base-position rows) has a
    plan within ``max_horizon`` steps lies in a stored region of its minimum horizon.

    Let :math:`F_N` be the parameters :math:`\theta` for which the horizon-:math:`N` QP

    .. math:: \min_u \tfrac12\|u\|^2 \ \text{s.t.}\ G_N u \le w_N + S_N\theta,\
              E_N u = F_N\theta

    is feasible (:func:`~flexbeam.outer.mpqp._parametric_rows`). A rest state stays at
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
    *covered* (:meth:`_Explorer.cover`): a point of the facet is moved a small distance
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

    The exploration runs in rounds. A round takes the :data:`_BATCH` largest (Chebyshev
    radius) kept cells whose
    facets are not covered yet and covers each of their facets as an independent task
    (:meth:`_Explorer.task`: a DAQP solve and an LP per piece, against the cells merged so
    far); the tasks' new cells are merged in the order of the tasks. The batch does not
    depend on ``workers``, so neither does the partition: ``workers`` processes
    (:class:`~flexbeam.outer.build_pool.MirrorPool`) only run a round's tasks side by side.
    With ``checkpoint`` the state is written there after a round (every
    ``checkpoint_interval_s``, and when the build stops), and a build given an existing
    checkpoint continues from it: an interrupted build resumed gives the partition of an
    uninterrupted one. The budgets are checked between rounds.

    Parameters
    ----------
    planner : TimeOptimalPlanner
    progress : bool
        A progress bar (tqdm) of the stored regions on standard error.
    max_regions : int
        Stop after the round in which this many regions are stored, and keep the first
        ``max_regions`` of them (``meta["complete"]`` is then False).
    time_limit_s : float, optional
        Stop after the round that exceeds this much wall time (of this call;
        ``meta["complete"]`` is then False).
    seed : int
        Seed of the optional samples.
    samples : int
        Uniform seed parameters.
    moves_between : tuple of float
        Positions whose pairwise rest-to-rest moves give seed parameters.
    box_scale : float
        The declared parameter box: :func:`parameter_box` scaled by this factor around the
        rest state :math:`\theta = 0` (the law's box; 1 is the whole box of X').
    workers : int
        Local processes that run a round's tasks (1: in this process).
    scheduler : str, optional
        ``tcp://HOST:PORT`` of a Dask scheduler whose workers run the rounds' tasks instead
        (:class:`~flexbeam.outer.build_pool.DaskMirror`; ``workers`` is then ignored).
    checkpoint : str or Path, optional
        File of the resumable state (a pickle: load only your own files).
    checkpoint_interval_s : float
        Least time between two checkpoints (0: after every round).
    reflect : bool
        Use the problem's point symmetry when it has one (a box symmetric about
        :math:`\theta = 0`, and rows with :math:`G_\pi = -G`, :math:`S_\pi = -S`,
        :math:`w_\pi = w` exactly, :func:`_reflection`): every new critical region is
        stored with its reflection :math:`\{-\theta\}` (active set :math:`\pi(\mathcal A)`,
        plan :math:`-u(-\theta)`), and only the facets of the regions found by exploration
        are covered; those of a reflection are the reflections of its original's, covered
        by the reflections of the cells found there. The same regions as without (in
        another order; arrays within rounding), with about half the facets covered.
        ``meta["reflect"]`` says whether it was used.
    meta : dict, optional
        Provenance merged into the law's metadata.

    Returns
    -------
    ExplicitLaw
        With ``meta``: ``builder``, ``complete`` (exploration finished within the budget
        with no unresolved facet piece), ``stopped`` (why not), ``regions_per_horizon``,
        ``pending_regions`` (kept regions whose facets were not covered), ``exploration``
        (counts: critical regions, degenerate active sets by reason, QP and LP solves,
        facets, pieces by outcome), ``rounds``, ``workers``, timings, and ``depends_on``.

    Raises
    ------
    ValueError
        For a bad argument, or a checkpoint of another build (naming the item).
    """
    from tqdm import tqdm

    if isinstance(max_regions, bool) or not isinstance(max_regions, (int, np.integer)) \
            or max_regions < 1:
        raise ValueError(f"max_regions = {max_regions!r}: must be an integer >= 1")
    if time_limit_s is not None and not time_limit_s > 0:
        raise ValueError(f"time_limit_s = {time_limit_s!r}: must be > 0")
    if samples < 0:
        raise ValueError(f"samples = {samples!r}: must be >= 0")
    if isinstance(workers, bool) or not isinstance(workers, (int, np.integer)) or workers < 1:
        raise ValueError(f"workers = {workers!r}: must be an integer >= 1")
    if not checkpoint_interval_s >= 0:
        raise ValueError(f"checkpoint_interval_s = {checkpoint_interval_s!r}: must be >= 0")
    if not 0.0 < box_scale <= 1.0:
        raise ValueError(f"box_scale = {box_scale!r}: must lie in (0, 1]")
    t0 = time.perf_counter()
    g = planner.grid
    n = g.n
    lower, upper = parameter_box(planner)
    lower, upper = box_scale * lower, box_scale * upper     # around the rest state theta = 0
    relaxed = relaxed_planner(planner)
    rng = np.random.default_rng(np.random.SeedSequence([seed, 0x9A57]))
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
    b = _Build(_Explorer(relaxed, lower, upper, reflect))
    fingerprint = _fingerprint(planner, lower, upper, thetas, b.explorer.reflect)
    resumed = checkpoint is not None and Path(checkpoint).exists()
    if resumed:
        b.restore(checkpoint, fingerprint)
    start_elapsed = b.elapsed_s
    deadline = None if time_limit_s is None else t0 + float(time_limit_s)
    bar = tqdm(desc="complete law", unit="region", disable=not progress, leave=False,
               initial=len(b.regions))
    pool = None
    if scheduler is not None or workers > 1:
        from functools import partial

        from .build_pool import DaskMirror, MirrorPool

        factory = partial(_explorer, relaxed, lower, upper, b.explorer.reflect)
        pool = (DaskMirror(scheduler, factory) if scheduler is not None
                else MirrorPool(int(workers), factory))
    sent = 0

    def run(tasks):
        nonlocal sent
        if pool is None:
            return [b.explorer.task(t) for t in tasks]
        pool.apply(b.history[sent:])
        sent = len(b.history)
        return pool.run(tasks)

    last_save = time.perf_counter()
    stopped = None
    try:
        if not b.seeded:
            b.merge(run([("seed", th) for th in thetas]))
            b.seeded = True
        t_seeds = time.perf_counter() - t0
        while b.heap:
            if len(b.regions) >= max_regions:
                stopped = "max_regions"
            elif deadline is not None and time.perf_counter() > deadline:
                stopped = "time_limit"
            if stopped:
                break
            batch, tasks = b.next_round()
            bar.update(b.merge(run(tasks)))
            b.rounds += 1
            bar.set_postfix(round=b.rounds, horizon=max(b.explorer.layers),
                            pending=len(b.heap), refresh=False)   # originals only
            now = time.perf_counter()
            if checkpoint is not None and now - last_save >= checkpoint_interval_s:
                b.elapsed_s = start_elapsed + now - t0
                b.save(checkpoint, fingerprint)
                last_save = now
    finally:
        if pool is not None:
            pool.close()
        bar.close()
    b.elapsed_s = start_elapsed + time.perf_counter() - t0
    if checkpoint is not None:
        b.save(checkpoint, fingerprint)
    t_build = time.perf_counter() - t0
    # a build stopped by max_regions keeps the first max_regions regions (the state, and the
    # checkpoint, keep the whole round: a resumed build continues it unchanged)
    regions = b.regions[:max_regions] if stopped == "max_regions" else list(b.regions)
    law = ExplicitLaw(regions=regions, lower=lower, upper=upper, sample_period=g.Ts,
                      budget=g.budget, base_lower=float(g.lower[BASE_INDEX]),
                      base_upper=float(g.upper[BASE_INDEX]))
    law.tree = build_tree(law)
    st = dict(b.stats)
    hs = np.array([r.horizon for r in regions], dtype=int)
    per = {int(N): int(np.sum(hs == N)) for N in np.unique(hs)}
    stats = {
        "builder": "complete (facet exploration)",
        "complete": stopped is None and not b.heap and st["unresolved_pieces"] == 0,
        "stopped": stopped,
        "regions_per_horizon": per,
        "pending_regions": b.pending() + len(b.regions) - len(regions),
        "exploration": st,
        "rounds": b.rounds, "workers": int(workers) if scheduler is None else scheduler,
        "resumed": bool(resumed),
        "seeds": len(thetas), "box_scale": float(box_scale),
        "reflect": bool(b.explorer.reflect),
        "tolerances": {"step": list(_STEPS), "piece": _PIECE, "thin": _THIN,
                       "on_facet": _ON_FACET, "reach": _REACH, "through": _THROUGH},
        "time_seeds_s": t_seeds, "time_regions_s": t_build,
        "time_regions_total_s": b.elapsed_s,
        "time_tree_s": time.perf_counter() - t0 - t_build,
    }
    law.build_time_s = time.perf_counter() - t0
    law.meta = dict(meta or {}, **stats, depends_on=law_dependencies(planner))
    return law
