"""The time-optimal replanning problem (28) on a ZOH grid: feasibility, horizon search, warm start."""

from __future__ import annotations

import itertools
import time
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from .reference import ReferenceGrid

if TYPE_CHECKING:
    from .horizon_table import HorizonTable

__all__ = ["Plan", "PlanStatus", "TimeOptimalPlanner", "SOLVERS"]

#: Back ends of the horizon problem: ``"daqp"`` (dual active-set QP, the fast default) and
#: ``"highs"`` (HiGHS LP feasibility + the same QP objective by HiGHS's QP solver).
SOLVERS = ("daqp", "highs")
#: Relative and absolute (m) margins by which a rest-to-rest move must exceed the reach
#: :math:`D_N` of :meth:`TimeOptimalPlanner.rest_reach` to count as out of reach in N steps
#: without a solve (the reach LP's tolerance, with room: N47).
REACH_MARGIN = 1e-6
REACH_MARGIN_M = 1e-8
#: A start whose modal states and base velocity are within this of 0 counts as at rest for
#: the reach table (:meth:`TimeOptimalPlanner.rest_reach`): a move's end, rounded.
NEAR_REST = 1e-9


class PlanStatus:
    """Status strings of a :class:`Plan` (what the caller sees; never an exception)."""

    OPTIMAL = "optimal"                #: minimum-time plan found by the horizon search
    TAIL = "tail"                      #: tail of the previous optimal plan (optimal by Bellman)
    AT_TARGET = "at_target"            #: already at the target: u_r = 0
    FALLBACK_BRAKE = "fallback_brake"  #: target unreachable: fastest stop at a rest state in X'
    FALLBACK_HOLD = "fallback_hold"    #: nothing feasible (or solver failure): u_r = 0 for a step


@dataclass(frozen=True)
class Plan:
    r"""A reference input sequence on the grid and its states.

    .. math:: x_{k+1} = A_d x_k + B_d u_k,\quad |u_k| \le \bar u,\quad x(t) \in X',\quad x_N = x_d

    Attributes
    ----------
    u : ndarray (N,)
        :math:`u_r` on each grid interval (V).
    x : ndarray (N+1, n)
        Grid states :math:`x_0 .. x_N`.
    sample_period : float
        :math:`T_s`.
    target : float
        :math:`p_{ed}` (m); for a brake plan, the rest position reached.
    status : str
        One of :class:`PlanStatus`.
    solve_time_s : float
        Wall time of this plan's computation.
    solves : int
        Horizon problems solved for it.
    message : str
        Why a fallback was taken.
    """

    u: np.ndarray
    x: np.ndarray
    sample_period: float
    target: float
    status: str
    solve_time_s: float = 0.0
    solves: int = 0
    message: str = ""

    @property
    def steps(self) -> int:
        return len(self.u)

    @property
    def t_f(self) -> float:
        return self.steps * self.sample_period

    @property
    def feasible(self) -> bool:
        return self.status in (PlanStatus.OPTIMAL, PlanStatus.TAIL, PlanStatus.AT_TARGET)

    def tail(self, k: int) -> "Plan":
        """The plan after ``k`` steps (status :attr:`PlanStatus.TAIL` when it was optimal)."""
        st = PlanStatus.TAIL if self.status in (PlanStatus.OPTIMAL, PlanStatus.TAIL) else self.status
        return Plan(u=self.u[k:], x=self.x[k:], sample_period=self.sample_period,
                    target=self.target, status=st, message=self.message)


def _lazy_rows(A, lo, hi, rows, solve, rounds: int = 50, tol: float = 1e-7):
    """Cutting planes over the rows of ``lo <= A u <= hi``: ``solve(rows, start)`` (the
    problem with those rows and whatever it adds itself) gives ``(status, u, lam)``; every
    row is checked, the violated ones (by more than ``tol``) are added, and so on. Returns
    ``(status, u, viol, rows)``: ``solve``'s status when it is not ``"feasible"``, or
    ``"failed: row generation did not converge"``. An infeasible relaxation proves the full
    problem infeasible; a relaxed optimum that satisfies every row is the full optimum.

    ``start`` is None in the first round; after it, when ``solve`` returned its multipliers
    ``lam`` (laid out as ``A.shape[1]`` variable bounds, then ``rows``, then whatever
    ``solve`` adds), the last round's multipliers with zeros at the added rows: the next
    relaxation may start from the last one's optimal active set (N47, session 15)."""
    start = None
    for _ in range(rounds):
        status, u, lam = solve(rows, start)
        if status != "feasible":
            return status, None, None, rows
        y = A @ u
        viol = np.maximum(y - hi, lo - y)
        bad = viol > tol
        if not bad.any():
            return status, u, viol, rows
        bad[rows] = True                 # the union, sorted (np.union1d, 10x faster here)
        new = np.flatnonzero(bad)
        start = None if lam is None else _grow_multipliers(lam, A.shape[1], rows, new)
        rows = new
    return "failed: row generation did not converge", None, None, rows


def _grow_multipliers(lam, n: int, rows, new) -> np.ndarray:
    """Multipliers ``lam`` of a relaxation with ``n`` variable bounds, the rows ``rows`` and
    a tail, laid out for the rows ``new`` (a sorted superset of ``rows``): zeros at the
    added rows, the others where their rows went."""
    lam = np.asarray(lam, dtype=float)
    tail = len(lam) - n - len(rows)
    out = np.zeros(n + len(new) + tail)
    out[:n] = lam[:n]
    out[n + np.searchsorted(new, rows)] = lam[n:n + len(rows)]
    out[n + len(new):] = lam[n + len(rows):]
    return out


def _union(n: int, *parts) -> np.ndarray:
    """The sorted union of index arrays into ``range(n)`` (entries >= n dropped), as
    ``np.union1d`` gives it, by a mask (7 us here against 70 us for a few hundred rows)."""
    mask = np.zeros(n, dtype=bool)
    for p in parts:
        mask[p[p < n]] = True
    return np.flatnonzero(mask)


class _Condensed:
    r"""Prediction matrices for horizons up to ``capacity``.

    Row block :math:`(k, j)`: :math:`y = H(E_j x_k + F_j u_k) = R_{kj} u + O_{kj} x_0`, and the
    terminal state :math:`x_N = \Phi_N x_0 + \Gamma_N u`. A horizon :math:`N` uses the leading
    ``N m p`` rows and ``N`` columns.
    """

    def __init__(self, grid: ReferenceGrid, capacity: int):
        g = grid
        n, m, p = g.n, g.substeps, g.H.shape[0]
        self.capacity = capacity
        Phi = np.empty((capacity + 1, n, n))
        Gam = np.zeros((capacity + 1, n, capacity))
        Phi[0] = np.eye(n)
        for k in range(capacity):
            Phi[k + 1] = g.Ad @ Phi[k]
            Gam[k + 1] = g.Ad @ Gam[k]
            Gam[k + 1][:, k] += g.Bd
        HE = np.einsum("pi,jin->jpn", g.H, g.E)               # (m, p, n)
        HF = g.H @ g.F.T                                       # (p, m)
        R = np.einsum("jpn,knc->kjpc", HE, Gam[:capacity])     # (cap, m, p, cap)
        for j in range(m):
            R[np.arange(capacity), j, :, np.arange(capacity)] += HF[:, j]
        self.R = R.reshape(capacity * m * p, capacity)
        self.O = np.einsum("jpn,kni->kjpi", HE, Phi[:capacity]).reshape(capacity * m * p, n)
        self.Phi, self.Gam = Phi, Gam
        self.rows_per_step = m * p
        self.lower = np.tile(g.lower, capacity * m)
        self.upper = np.tile(g.upper, capacity * m)
        half = 0.5 * (g.upper - g.lower)
        self.row_scale = np.tile(1.0 / half, capacity * m)
        #: ``R`` with each row scaled by ``row_scale`` (what every horizon problem solves).
        self.R_scaled = self.R * self.row_scale[:, None]


@dataclass
class _SearchRows:
    """The state of one horizon search (:meth:`TimeOptimalPlanner._search`), passed to each
    of its solves: ``pool``, the rows its solves needed so far (None: no pool), and
    ``warm``, whether the rounds of row generation after the first start DAQP from the last
    round's active set."""

    pool: np.ndarray | None
    warm: bool


class TimeOptimalPlanner:
    r"""Minimum-time plans for (28) on a :class:`ReferenceGrid`.

    For a horizon :math:`N` the problem in the inputs :math:`u_0..u_{N-1}` is

    .. math::

        \min \tfrac12\|u\|^2 \ \text{s.t.}\ |u_k| \le \bar u,\
        \text{lower} \le R_N u + O_N x_0 \le \text{upper},\ \Gamma_N u = x_d - \Phi_N x_0

    (every constrained output at every sub-step, :class:`_Condensed`). Feasibility is monotone
    in :math:`N` because :math:`x_d` is an equilibrium, so the minimum horizon is found by
    bisection between a horizon known to be infeasible (the centre-of-mass bound below, or the
    last infeasible one) and a feasible one, starting from a guess: the previous minimum, which
    costs two solves when it is right. The quadratic cost makes the optimiser at the minimum
    horizon unique (the least-effort minimum-time plan); its solution is the plan, so the
    search needs no extra solve.

    A rest-to-rest move (the start within :data:`NEAR_REST` of rest) starts at the horizon
    its length needs by the reach table (:meth:`rest_reach`, one LP per horizon, made once),
    and the horizon below it is out of reach by the same LP: the search is then one solve,
    unless the base-position bounds bind (the solve says so, and the search goes on from
    there).

    Lower bound: the centre of mass of stage and beam moves under :math:`ku - b\dot p_b` only,
    so for a rest-to-rest move of length :math:`D` the time is at least :math:`2\sqrt{D/a}`,
    :math:`a = (k\bar u + b v_{\max})/M_b`.

    Parameters
    ----------
    grid : ReferenceGrid
    max_horizon : int
        Largest horizon searched; beyond it the target counts as unreachable.
    force_constant, viscous_friction : float, optional
        ``k`` and ``b`` for the lower bound (without them the search starts at 0).
    solver : {"daqp", "highs"}
    row_pool : bool, optional
        Seed every solve of a horizon search with the rows that the search's earlier solves
        needed (their relaxations' rows, at every horizon; N47, session 15): the same
        minimum horizon and plan, with fewer rounds of row generation per solve. False: each
        solve starts from the rows near-active in the last feasible solve only (as before).
    warm_rounds : bool, optional
        Start each round of row generation after the first (the relaxation with the
        violated rows added) from the last round's optimal active set, by its multipliers:
        a dual active-set method keeps them dual feasible when rows are added, so DAQP goes
        on from there instead of from nothing. The same optimum; False: every round cold.
        The row pool and warm rounds serve searches from a moving start; the solves of a
        rest-to-rest move are always cold and without the pool, so that its plan has the
        same bits as without them (a campaign case's, a square wave's).
    horizon_table : HorizonTable, optional
        Guesses of the minimum horizon from a moving start
        (:func:`~flexbeam.outer.horizon_table.horizon_table`): the search of a replan
        mid-move begins at the table's guess and gallops from it (:meth:`_gallop`), instead
        of the last minimum horizon, and (with ``row_pool``) its row pool starts with the
        rows near-active in the nearest entries' plans. The same horizons and statuses (the
        solves decide), in fewer solves and rounds when the guess is close. When the
        table's certificates (:meth:`HorizonTable.proven_infeasible`) prove a horizon
        infeasible from the start, the search takes it as its lower bound without a solve
        and begins one above it: one solve when that is the minimum horizon.
    """

    def __init__(self, grid: ReferenceGrid, max_horizon: int = 400, *,
                 force_constant: float | None = None, viscous_friction: float = 0.0,
                 solver: str = "daqp", row_pool: bool = True, warm_rounds: bool = True,
                 horizon_table: "HorizonTable | None" = None):
        if solver not in SOLVERS:
            raise ValueError(f"solver = {solver!r}: must be one of {SOLVERS}")
        if max_horizon < 1:
            raise ValueError(f"max_horizon = {max_horizon!r}: must be >= 1")
        self.grid = grid
        self.max_horizon = int(max_horizon)
        self.solver = solver
        self._k = force_constant
        self._b = viscous_friction
        self._cond: _Condensed | None = None
        self._last_steps: int | None = None
        self._active_hint: np.ndarray | None = None   # rows near-active in the last solve
        self._reach: np.ndarray | None = None
        #: Whether a horizon search seeds its solves with the rows of its earlier solves.
        self.row_pool = bool(row_pool)
        #: Whether each round of row generation after the first starts DAQP from the last
        #: round's optimal active set (its multipliers; N47, session 15).
        self.warm_rounds = bool(warm_rounds)
        self._horizon_table: "HorizonTable | None" = None
        self.horizon_table = horizon_table
        self.solves = 0

    @property
    def horizon_table(self) -> "HorizonTable | None":
        """Guesses of the minimum horizon from a moving start, and certificates of the
        horizons below it (None: the search begins at the last minimum horizon, as before;
        N47, sessions 17 and 18). Setting a table makes the condensed prediction
        (:meth:`condensed`) up to twice the table's largest horizon (within
        ``max_horizon``) there and then, so that no replan of a run pays for growing it
        (6 ms for 128 -> 256 steps, N47 session 18). A table whose certificates were made
        on another grid is refused (ValueError): they would prove nothing here."""
        return self._horizon_table

    @horizon_table.setter
    def horizon_table(self, table: "HorizonTable | None") -> None:
        if table is not None and table.certificates is not None:
            from .certificate import grid_fingerprint

            if table.grid != grid_fingerprint(self.grid):
                raise ValueError(
                    f"horizon_table: its certificates were made on another grid (fingerprint "
                    f"{table.grid[:12] or 'none'!r}, this planner's "
                    f"{grid_fingerprint(self.grid)[:12]!r}); they prove nothing here: make "
                    "the table with this planner (build_horizon_table, horizon_table)")
        self._horizon_table = table
        if table is not None and len(table):
            self._condensed(min(self.max_horizon, 2 * int(np.max(table.horizons))))

    # ------------------------------------------------------------------------- one horizon
    @property
    def force_constant(self) -> float | None:
        """:math:`k` (N/V) of the stage, as given (None: not given)."""
        return self._k

    @property
    def viscous_friction(self) -> float:
        """:math:`b` (N s/m) of the stage, as given."""
        return self._b

    def condensed(self, N: int) -> _Condensed:
        r"""The condensed prediction of horizon ``N`` (at least): :math:`\Phi_k`,
        :math:`\Gamma_k` and the output rows at every sub-step, with their bounds and scales
        (what the horizon problems and the explicit law's parametric rows are built from)."""
        return self._condensed(N)

    def _condensed(self, N: int) -> _Condensed:
        if self._cond is None or self._cond.capacity < N:
            cap = min(self.max_horizon, max(N, 2 * (self._cond.capacity if self._cond else 64)))
            self._cond = _Condensed(self.grid, max(cap, N))
        return self._cond

    def horizon_problem(self, x0, xd, N: int, free_position: bool = False):
        """The matrices of the horizon-``N`` problem: ``(R, lower, upper, T, t_lo, t_hi)``
        with ``lower <= R u <= upper`` and ``t_lo <= T u <= t_hi`` (terminal state)."""
        c = self._condensed(N)
        r = N * c.rows_per_step
        R = c.R[:r, :N]
        off = c.O[:r] @ x0
        T = c.Gam[N][:, :N]
        free = c.Phi[N] @ x0
        t_lo = xd - free
        t_hi = t_lo.copy()
        if free_position:
            t_lo[-2] = self.grid.lower[2] - free[-2]
            t_hi[-2] = self.grid.upper[2] - free[-2]
        return R, c.lower[:r] - off, c.upper[:r] - off, T, t_lo, t_hi, c.row_scale[:r]

    def scaled_problem(self, x0, xd, N: int, free_position: bool = False):
        """:meth:`horizon_problem` as every solve poses it: each output row divided by its
        half-width (``row_scale``) and each terminal row by its largest entry. Returns
        ``(A, lo, hi, T, t_lo, t_hi, scale, t_scale)`` with ``lo <= A u <= hi``,
        ``t_lo <= T u <= t_hi`` and the scales of the rows (the horizon solves' and the
        certificates' one definition of the scaled rows)."""
        R, lo, hi, T, t_lo, t_hi, scale = self.horizon_problem(x0, xd, N, free_position)
        Rs = self._cond.R_scaled[:len(lo), :N]      # = R * scale[:, None], computed once
        tscale = 1.0 / np.maximum(np.abs(T).max(axis=1), 1e-300)
        return (Rs, lo * scale, hi * scale, T * tscale[:, None], t_lo * tscale,
                t_hi * tscale, scale, tscale)

    @property
    def fresh(self) -> bool:
        """No warm-start hints (as built, or after :meth:`reset`): the state a run starts from."""
        return self._last_steps is None and self._active_hint is None

    def reset(self) -> None:
        """Forget the warm-start hints (last horizon, active rows) so that a new run starts as
        from a freshly built planner: results then do not depend on earlier runs. The reach
        table is kept: it depends on the grid only."""
        self._last_steps = None
        self._active_hint = None

    def solve_horizon(self, x0, xd, N: int, free_position: bool = False, *,
                      search: _SearchRows | None = None):
        """Solve the horizon-``N`` problem; returns ``(status, u)`` with status
        ``"feasible"``, ``"infeasible"`` or ``"failed: ..."``.

        Rows are added lazily (cutting planes): the problem is solved with the terminal rows
        and the output rows found active before, the full set of output rows is checked, the
        violated ones are added, and so on. An infeasible relaxation proves the full problem
        infeasible; a relaxed optimum that satisfies every row is the full optimum.
        ``search``: the state of the horizon search this solve belongs to (:meth:`_search`):
        its row pool seeds the solve and gains its rows, and it says whether the rounds start
        warm.
        """
        self.solves += 1
        Rs, lo_s, hi_s, Ts_, tl, th, _, _ = self.scaled_problem(x0, xd, N, free_position)
        ub = self.grid.budget

        warm = self.warm_rounds if search is None else search.warm

        def solve(rows, start):
            A = np.vstack([Rs[rows], Ts_])
            blo, bhi = np.concatenate((lo_s[rows], tl)), np.concatenate((hi_s[rows], th))
            status, lam = "failed", None
            if self.solver == "daqp":
                status, u, lam = self._daqp(A, blo, bhi, N, ub, equal=(tl == th),
                                            start=start if warm else None)
                if status.startswith("failed") and start is not None and warm:
                    status, u, lam = self._daqp(A, blo, bhi, N, ub, equal=(tl == th))
            if status.startswith("failed"):      # HiGHS decides what DAQP could not
                status, u = self._highs(A, blo, bhi, N, ub)
                lam = None
            return status, u, lam

        seed = self._seed_rows(len(lo_s))
        pool = search.pool if search is not None and not free_position else None
        if pool is not None and pool.size:
            seed = _union(len(lo_s), seed, pool)
        status, u, viol, rows = _lazy_rows(Rs, lo_s, hi_s, seed, solve)
        if pool is not None:
            search.pool = _union(max(self._cond.R.shape[0], 1), pool, rows)
        if status != "feasible":
            return status, None
        self._active_hint = np.flatnonzero(np.abs(viol) < 1e-3)
        tv = np.max(np.abs(Ts_ @ u - np.clip(Ts_ @ u, tl, th)), initial=0.0)
        if not np.all(np.isfinite(u)) or tv > 1e-6 or np.max(np.abs(u)) > ub * (1 + 1e-6):
            return f"failed: solution violates the constraints (terminal {tv:.3g})", None
        return status, np.clip(u, -ub, ub)

    def _seed_rows(self, n_rows: int) -> np.ndarray:
        """Initial rows: those near-active in the last solve (same step index), else none."""
        if self._active_hint is None:
            return np.zeros(0, dtype=int)
        return self._active_hint[self._active_hint < n_rows]

    @staticmethod
    def _daqp(A, lo, hi, N, ub, equal, start=None):
        """DAQP on ``min |u|^2/2``, ``|u| <= ub``, ``lo <= A u <= hi`` (the last
        ``len(equal)`` rows equalities where ``equal``): ``(status, u, lam)``, ``lam`` the
        multipliers (bounds, then rows) of a feasible solve, else None. ``start``:
        multipliers in the same layout to start from (DAQP's ``dual_start``: the active set
        of their nonzero entries)."""
        import daqp
        from ctypes import c_int

        m = A.shape[0]
        sense = np.zeros(N + m, dtype=c_int)
        sense[N + m - len(equal):][equal] = 5            # equality rows
        bu = np.concatenate((np.full(N, ub), hi))
        bl = np.concatenate((np.full(N, -ub), lo))
        kw = {} if start is None else {"dual_start": np.ascontiguousarray(start, dtype=float)}
        # H and f None: DAQP's least-distance problem, min |u|^2/2 with its identity Hessian
        # implied (no factorisation of H = I, no product M = A R^-1); the same iterates and
        # bits as H = I, f = 0 (N47, session 17)
        u, _, exitflag, info = daqp.solve(None, None, np.ascontiguousarray(A), bu, bl, sense,
                                          primal_tol=1e-9, iter_limit=20000, **kw)
        if exitflag in (1, 2):
            return "feasible", np.asarray(u, dtype=float), np.array(info["lam"], dtype=float)
        if exitflag == -1:
            return "infeasible", None, None
        return f"failed: daqp exit flag {exitflag}", None, None

    @staticmethod
    def load_fallback() -> None:
        """Import what the HiGHS back end needs (scipy.optimize, 0.3 s), now. A process whose
        grid came from the persistent cache (``flexbeam simulate``) has not imported it, and
        the first solve that DAQP cannot decide would pay the import inside a replan (265 ms,
        docs/paper-notes.md N39, session 10). Nothing else changes."""
        import scipy.optimize  # noqa: F401

    @staticmethod
    def _highs(A, lo, hi, N, ub):
        from scipy.optimize import linprog

        eq = lo == hi
        res = linprog(np.zeros(N), A_ub=np.vstack([A[~eq], -A[~eq]]), b_ub=np.r_[hi[~eq], -lo[~eq]],
                      A_eq=A[eq] if eq.any() else None, b_eq=lo[eq] if eq.any() else None,
                      bounds=(-ub, ub), method="highs")
        if res.status == 2:
            return "infeasible", None
        if res.status != 0:
            return f"failed: HiGHS {res.message}", None
        return "feasible", np.asarray(res.x, dtype=float)

    # ------------------------------------------------------------------------------ search
    def lower_bound_steps(self, x0: np.ndarray, xd: np.ndarray) -> int:
        """A horizon proven infeasible (0 if none is known), from the centre-of-mass bound."""
        if self._k is None:
            return 0
        D = abs(xd[-2] - x0[-2])
        if D == 0 or np.any(x0[:-2] != 0) or x0[-1] != 0:
            return 0                       # the bound is for rest-to-rest moves
        vmax = max(abs(self.grid.raw_lower[3]), abs(self.grid.raw_upper[3]))
        a = (self._k * self.grid.budget + self._b * vmax) / self.grid.model.modes.Mb
        return max(0, int(np.ceil(2 * np.sqrt(D / a) / self.grid.Ts - 1e-9)) - 1)

    def solve(self, x0, target: float, guess: int | None = None) -> Plan:
        """Minimum-time plan from ``x0`` to the rest state at ``target``.

        Never raises for an infeasible start or a failed solve: the plan's ``status`` says what
        happened (:attr:`PlanStatus.FALLBACK_BRAKE` or ``FALLBACK_HOLD``, with ``message``).
        """
        t0 = time.perf_counter()
        s0 = self.solves
        g = self.grid
        x0 = np.asarray(x0, dtype=float)
        if not (np.all(np.isfinite(x0)) and np.isfinite(target)):
            plan = self.hold(np.where(np.isfinite(x0), x0, 0.0), target, "non-finite state or target")
            return self._timed(plan, t0, s0)
        xd = g.rest_state(target)
        if not g.lower[2] <= target <= g.upper[2]:
            return self._timed(self.brake(x0, f"target {target!r} outside X' (base position "
                                              f"[{g.lower[2]:.6g}, {g.upper[2]:.6g}])"), t0, s0)
        if np.all(np.abs(x0 - xd) <= 1e-12 * (1 + np.abs(xd))):
            return self._timed(Plan(u=np.zeros(0), x=xd[None, :], sample_period=g.Ts,
                                    target=target, status=PlanStatus.AT_TARGET), t0, s0)
        best, why = self._search(x0, xd, guess)
        if best is None:
            if why.startswith("failed"):
                return self._timed(self.hold(x0, target, why), t0, s0)
            return self._timed(self.brake(x0, f"target {target!r} not reachable within "
                                              f"{self.max_horizon} steps"), t0, s0)
        plan = Plan(u=best, x=self.states(x0, best), sample_period=g.Ts, target=target,
                    status=PlanStatus.OPTIMAL)
        return self._timed(plan, t0, s0)

    def minimum_time(self, x0, target: float) -> np.ndarray | None:
        """The least-effort minimum-time input sequence from ``x0`` to rest at ``target``
        (empty if already there), or None when none exists within ``max_horizon`` steps or
        the solver fails: :meth:`solve` without its fallbacks (for checks, which need only
        whether a plan exists and what it is)."""
        g = self.grid
        x0 = np.asarray(x0, dtype=float)
        if not (np.all(np.isfinite(x0)) and np.isfinite(target)) \
                or not g.lower[2] <= target <= g.upper[2]:
            return None
        xd = g.rest_state(target)
        if np.all(np.abs(x0 - xd) <= 1e-12 * (1 + np.abs(xd))):
            return np.zeros(0)
        best, _ = self._search(x0, xd, None)
        return best

    def _search(self, x0, xd, guess):
        """Horizon search: ``(u, "")`` for the minimum horizon, or ``(None, why)``.

        A rest-to-rest move (without a ``guess``) starts from the horizon its length needs by
        the reach table (:meth:`reach_horizon`), with the horizon below proven out of reach
        by the same table (:meth:`_beyond_reach`): one solve when the base-position bounds do
        not bind. Other starts begin at ``guess`` or the last minimum horizon."""
        lo = self.lower_bound_steps(x0, xd)
        length = self._rest_move_length(x0, xd)
        if guess is None and length is not None:
            guess = self.reach_horizon(length)
            if guess is not None and guess - 1 > lo and self._beyond_reach(length, guess - 1):
                lo = guess - 1
        start = int(min(max(guess or self._last_steps or lo + 1, lo + 1), self.max_horizon))
        # the rows each solve of this search needed seed the later ones (one x0, one x_d:
        # a row is the same constraint at every horizon that has it)
        # ... for a search from a moving start: a rest-to-rest move's solves stay session
        # 14's (no pool, cold rounds), so that its plan keeps its bits (N47, session 15)
        rest = length is not None
        ctx = _SearchRows(pool=np.zeros(0, dtype=int) if self.row_pool and not rest else None,
                          warm=self.warm_rounds and not rest)
        ask = lambda N: self.solve_horizon(x0, xd, N, search=ctx)  # noqa: E731
        if guess is None and not rest and self.horizon_table is not None:
            table = self.horizon_table
            # a horizon that a certificate proves infeasible needs no solve, and the search
            # begins just above the largest one (exact in 90 % of N47's replans, session 18)
            proven = min(table.proven_infeasible(x0, xd), self.max_horizon - 1)
            if proven > lo:
                lo, guessed, rows = proven, proven + 1, table.seed_rows(x0, xd[-2])
            else:
                guessed, rows = table.guess(x0, xd[-2])
            if ctx.pool is not None:           # the nearest entries' rows seed the solves
                ctx.pool = rows
            start = int(min(max(guessed, lo + 1), self.max_horizon))
            best, why, hi = self._gallop(ask, lo, start)
        else:
            best, why, hi = self._bisect(ask, lo, start)
        if hi is not None:
            self._last_steps = hi
        return best, why

    def _bisect(self, ask, lo: int, guess: int):
        """The search over horizons with the oracle ``ask(N) -> (status, u)``: try ``guess``
        (and ``guess - 1`` when it is feasible), else grow the step until a feasible horizon,
        then bisect. Returns ``(u, why, hi)``; ``hi`` is None when no horizon was found."""
        hi, best = None, None
        status, u = ask(guess)
        if status.startswith("failed"):
            return None, status, None
        if status == "feasible":
            hi, best = guess, u
            if guess - 1 > lo:
                s2, u2 = ask(guess - 1)
                if s2 == "feasible":
                    hi, best = guess - 1, u2
                elif s2 == "infeasible":
                    lo = guess - 1
        else:
            step = max(2, guess // 8)            # guess + step, + 3 step, + 7 step, ...
            lo, hi, best, why = self._climb(ask, guess, (guess + step * (2 ** k - 1)
                                                         for k in itertools.count(1)))
            if hi is None:
                return None, why, None
        best, hi = self._narrow(ask, lo, hi, best)
        return best, "", hi

    def _gallop(self, ask, lo: int, guess: int):
        """The search over horizons from a close ``guess`` (:class:`HorizonTable`): try
        ``guess``; when it is feasible, try ``guess - 1, guess - 2, guess - 4, ...`` down to
        an infeasible horizon (or ``lo``, known infeasible), else ``guess + 1, guess + 2,
        guess + 4, ...`` up to a feasible one (or ``max_horizon``); then bisect between the
        last two. An exact guess, or one below by one, costs two solves (the infeasible one
        is the proof); a guess off by ``e`` about ``2 log2(e) + 2``. Returns
        ``(u, why, hi)`` as :meth:`_bisect`."""
        status, u = ask(guess)
        if status.startswith("failed"):
            return None, status, None
        if status == "feasible":
            hi, best, step = guess, u, 1
            while hi - lo > 1:
                N = max(guess - step, lo + 1)
                s, u = ask(N)
                if s == "feasible":
                    hi, best, step = N, u, 2 * step
                elif s == "infeasible":
                    lo = N
                    break
                else:
                    return best, "", hi    # keep the feasible plan found so far
        else:
            lo, hi, best, why = self._climb(ask, guess, (guess + 2 ** k
                                                         for k in itertools.count()))
            if hi is None:
                return None, why, None
        best, hi = self._narrow(ask, lo, hi, best)
        return best, "", hi

    def _climb(self, ask, lo: int, probes):
        """Solve the rising horizons ``probes`` (above ``lo``, known infeasible; capped at
        ``max_horizon``) up to the first feasible one: ``(lo, hi, u, "")`` with ``lo`` the
        last infeasible one, or ``(lo, None, None, why)`` when none is feasible up to
        ``max_horizon`` (``why`` "infeasible") or a solve failed."""
        probes = iter(probes)                    # endless: the cap ends the climb
        while True:
            N = min(next(probes), self.max_horizon)
            s, u = ask(N)
            if s == "feasible":
                return lo, N, u, ""
            if s.startswith("failed"):
                return lo, None, None, s
            if N >= self.max_horizon:
                return lo, None, None, "infeasible"
            lo = N

    @staticmethod
    def _narrow(ask, lo: int, hi: int, best):
        """Bisect between an infeasible horizon ``lo`` and a feasible ``hi`` (plan ``best``):
        ``(best, hi)`` at the least feasible horizon; a failed solve stops it with the
        feasible plan found so far."""
        while hi - lo > 1:
            mid = (lo + hi) // 2
            s, u = ask(mid)
            if s == "feasible":
                hi, best = mid, u
            elif s == "infeasible":
                lo = mid
            else:
                break
        return best, hi

    # -------------------------------------------------------- the reach of rest-to-rest moves
    def rest_reach(self) -> np.ndarray:
        r"""The reach :math:`D_N` of rest-to-rest moves for ``N = 0, 1, ...``: the longest
        move from rest to rest in :math:`N` grid steps under every constraint of (28) but the
        base-position bounds,

        .. math::

            D_N = \max_u\ e_p^T \Gamma_N u \ \text{s.t.}\ |u_k| \le \bar u,\
            \text{lower} \le R_N u \le \text{upper (rows of } p_b \text{ dropped)},\
            \Gamma_N u = 0 \text{ but in } p_b,

        one LP per horizon (DAQP's proximal LP, the rows added lazily as in
        :meth:`solve_horizon`; HiGHS where DAQP fails), up to the first horizon that reaches
        the whole base-position range of X' (or ``max_horizon``). The problem is translation
        invariant, so a move of length :math:`s` away from the bounds has the minimum
        horizon :math:`\min\{N : D_N \ge s\}` (:meth:`reach_horizon`); the search only
        starts there, and its answers decide. Non-decreasing in :math:`N` (a move can wait
        at rest). Computed once per planner and remembered across processes
        (:func:`flexbeam.cache.cached_arrays`, keyed on the grid, the horizon limit, DAQP's
        build, scipy's version and this file)."""
        if self._reach is None:
            from pathlib import Path

            from ..cache import cached_arrays, distribution_version, module_build

            g = self.grid
            other = np.flatnonzero(g.H[:, -2] == 0)     # the LP drops the base-position rows
            key = (g.Ad, g.Bd, g.E, g.F, g.H, g.lower[other], g.upper[other], self._span(),
                   float(g.budget), float(g.Ts), self.max_horizon,
                   module_build("daqp"), distribution_version("scipy"))
            value = cached_arrays("rest-reach", key, (Path(__file__),),
                                  lambda: {"reach": self._compute_reach()}, memo=True)
            self._reach = np.asarray(value["reach"], dtype=float)
        return self._reach

    def reach_horizon(self, length: float) -> int | None:
        r"""The least horizon :math:`N` with :math:`D_N \ge` ``length`` by
        :meth:`rest_reach` (None beyond the table): a rest-to-rest move's minimum horizon
        when the base-position bounds do not bind, and a lower bound otherwise (up to the
        LPs' tolerance, so it is a start of the search, never an answer)."""
        reach = self.rest_reach()
        i = int(np.searchsorted(reach, length, side="left"))
        return i if 0 < i < len(reach) else None

    def _beyond_reach(self, length: float, N: int) -> bool:
        """Whether a rest-to-rest move of ``length`` is proven out of reach in ``N`` steps by
        the reach LP: longer than :math:`D_N` by :data:`REACH_MARGIN` of it. The LP drops
        only constraints (the base-position bounds), so its maximum bounds every move of the
        full problem, and with the walls the move is out of reach too; the margin covers the
        LP's tolerance. Then the search needs no solve of horizon ``N`` (whose answer,
        "infeasible", would not change the plan)."""
        reach = self.rest_reach()
        return 0 <= N < len(reach) and length > reach[N] * (1.0 + REACH_MARGIN) + REACH_MARGIN_M

    def _span(self) -> float:
        """The longest move the table must cover: the base-position range of X' as declared
        (``raw_lower``, ``raw_upper``), also for a planner whose base-position bounds are
        relaxed (:func:`~flexbeam.outer.mpqp.relaxed_planner`, whose moves stay in X')."""
        g = self.grid
        i_p = np.flatnonzero(g.H[:, -2] != 0)
        span = float(np.max(g.raw_upper[i_p] - g.raw_lower[i_p]))
        return span if np.isfinite(span) else float(np.max(g.upper[i_p] - g.lower[i_p]))

    def _compute_reach(self) -> np.ndarray:
        """The table of :meth:`rest_reach`. A horizon whose LP neither DAQP nor HiGHS solves
        ends it there: the moves beyond are searched without it, as the QPs decide."""
        g = self.grid
        i_p = np.flatnonzero(g.H[:, -2] != 0)
        span = self._span()
        out = [0.0]
        rows = np.zeros(0, dtype=int)
        for N in range(1, self.max_horizon + 1):
            c = self._condensed(N)
            r = N * c.rows_per_step
            keep = np.ones(r, dtype=bool)
            for i in i_p:
                keep[i::len(g.lower)] = False
            A = c.R_scaled[:r, :N][keep]
            lo, hi = (c.lower[:r] * c.row_scale[:r])[keep], (c.upper[:r] * c.row_scale[:r])[keep]
            T = np.delete(c.Gam[N][:, :N], -2, axis=0)
            T = T / np.maximum(np.abs(T).max(axis=1), 1e-300)[:, None]
            gain = c.Gam[N][-2, :N]
            reach, rows = self._reach_lp(A, lo, hi, T, gain, g.budget, rows[rows < len(lo)])
            if reach is None:
                break
            out.append(max(reach, out[-1]))
            if out[-1] >= span:
                break
        return np.array(out)

    @staticmethod
    def _reach_lp(A, lo, hi, T, gain, ub, rows):
        """``max gain u`` s.t. ``|u| <= ub``, ``lo <= A u <= hi``, ``T u = 0``, the rows of
        ``A`` added lazily from ``rows``; returns ``(value, rows)`` (None if unsolved)."""
        import daqp
        from ctypes import c_int
        from scipy.optimize import linprog

        N = A.shape[1]
        scale = np.abs(gain).max()
        f = -gain / scale if scale > 0 else np.zeros(N)

        def solve(rows, start):
            M = np.ascontiguousarray(np.vstack([A[rows], T]))
            bu = np.concatenate((np.full(N, ub), hi[rows], np.zeros(len(T))))
            bl = np.concatenate((np.full(N, -ub), lo[rows], np.zeros(len(T))))
            sense = np.zeros(N + len(M), dtype=c_int)
            sense[N + len(rows):] = 5
            u, _, flag, _ = daqp.solve(np.zeros((N, N)), f, M, bu, bl, sense, eps_prox=1e-2,
                                       primal_tol=1e-9, iter_limit=50000)
            return (("feasible", np.asarray(u, dtype=float), None) if flag in (1, 2)
                    else ("failed", None, None))

        status, u, _, rows = _lazy_rows(A, lo, hi, rows, solve)
        if status == "feasible":
            return float(gain @ u), rows
        if status == "failed":                   # DAQP could not: HiGHS on every row
            res = linprog(f, A_ub=np.vstack([A, -A]), b_ub=np.r_[hi, -lo], A_eq=T,
                          b_eq=np.zeros(len(T)), bounds=(-ub, ub), method="highs")
            return (float(gain @ res.x), rows) if res.status == 0 else (None, rows)
        return None, rows

    @staticmethod
    def _rest_move_length(x0, xd) -> float | None:
        """:math:`|x_d - x_0|` in base position when both are rest states (else None).

        The start may be within :data:`NEAR_REST` of rest in every other state: where a
        move has ended, the propagated reference :math:`x_r` is a rest state up to rounding
        (about 1e-16), and the next move starts from the reach table too (its margins,
        :data:`REACH_MARGIN_M`, cover that rounding)."""
        if (np.any(np.abs(x0[:-2]) > NEAR_REST) or abs(x0[-1]) > NEAR_REST
                or np.any(xd[:-2] != 0) or xd[-1] != 0):
            return None
        return float(abs(xd[-2] - x0[-2]))

    def states(self, x0, u) -> np.ndarray:
        r"""Grid states :math:`x_k = \Phi_k x_0 + \Gamma_k u` for ``k = 0..N``."""
        N = len(u)
        c = self._condensed(max(N, 1))
        return np.einsum("kij,j->ki", c.Phi[:N + 1], x0) + c.Gam[:N + 1, :, :N] @ u

    def _timed(self, plan: Plan, t0: float, s0: int) -> Plan:
        return Plan(u=plan.u, x=plan.x, sample_period=plan.sample_period, target=plan.target,
                    status=plan.status, solve_time_s=time.perf_counter() - t0,
                    solves=self.solves - s0, message=plan.message)

    # ------------------------------------------------------------------------- fallbacks
    def brake(self, x0, why: str) -> Plan:
        """The target is out of reach: the fastest stop at any rest state inside X' (free
        position, found by the same search), else :meth:`hold`."""
        g = self.grid
        x0 = np.asarray(x0, dtype=float)
        for N in sorted({min(N, self.max_horizon) for N in (2, 4, 8, 16, 32, 64, 128, 256)}):
            s, u = self.solve_horizon(x0, g.rest_state(0.0), N, free_position=True)
            if s == "feasible":
                x = g.simulate(x0, u)
                return Plan(u=u, x=x, sample_period=g.Ts, target=float(x[-1, -2]),
                            status=PlanStatus.FALLBACK_BRAKE, message=why)
        return self.hold(x0, float(x0[-2]), why + "; no rest state reachable either")

    def hold(self, x0, target: float, why: str) -> Plan:
        """Last resort: one step of :math:`u_r = 0` (the inner loop keeps tracking x_r)."""
        g = self.grid
        x0 = np.asarray(x0, dtype=float)
        return Plan(u=np.zeros(1), x=np.vstack([x0, g.Ad @ x0]), sample_period=g.Ts,
                    target=target, status=PlanStatus.FALLBACK_HOLD, message=why)
