"""The certificate over the moves the outer loop sends: their exact responses plus worst-case peaks."""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np
from scipy.linalg import solve_discrete_lyapunov

from ..config import CONSTRAINED_OUTPUTS, Config
from .certificate import Check, CheckList
from .peak import (TAIL_BLOCK, DEFAULT_HORIZON, _l1, loop_peaks, power_row_norms, reference_augmented, sampled_loop,
                   truth_vertices)

__all__ = ["move_limits", "MoveFamily", "move_family", "exact_move_family", "move_vertices", "MoveResponse", "move_response", "move_signals", "MoveCertificate",
           "move_certificate", "move_certificate_text", "MoveCounterexample", "move_counterexample",
           "DEFAULT_SPACING", "DEFAULT_SETTLE", "SHORT_MOVES", "MOVE_SIGNALS"]

#: Spacing of the move lengths checked (m).
DEFAULT_SPACING = 0.005
#: Lengths checked besides the multiples of the spacing (m): a few, and 48 log-spaced from
#: 1 um to 2 cm, where a law that answers the plan's short pulses can peak between the grid
#: points (N41: a Youla filter certified on the grid alone failed at 0.2 mm).
SHORT_MOVES = tuple(sorted({1e-4, 3e-4, 1e-3, 2e-3, 3.5e-3}
                           | {float(x) for x in np.geomspace(1e-6, 0.02, 48)}))
#: Time simulated after each plan ends, before the tail bound takes over (s).
DEFAULT_SETTLE = 1.0
#: Longest exact window after a plan (s); it grows from ``settle`` until the tail bound of
#: every constrained output and of the input is below the family's peak.
MAX_SETTLE = 32.0
_ACTIVE_TOL = 1e-7          # a scaled row within this of its bound counts as active


@dataclass(frozen=True)
class MoveFamily:
    r"""The references of rest-to-rest moves, as the outer loop sends them.

    The replanner of (30)-(31) never reads the plant: from rest at :math:`p_0` with a new
    target :math:`p_0 + s` it sends one period of :math:`u_r = 0`, then the least-effort
    minimum-time plan from rest (it keeps the plan's tail while the target stays, Bellman),
    then :math:`u_r = 0`. So a move's reference depends on :math:`s` alone (translation
    invariance while the base-position rows of X' stay inactive; mirror symmetry
    :math:`s \to -s`, :math:`u_r \to -u_r` for a symmetric X').

    Attributes
    ----------
    distances : ndarray (m,)
        Move lengths :math:`s` (m), increasing, all > 0.
    plans : tuple of ndarray
        :math:`u_r` per planning step :math:`T_s` of each plan (V).
    sample_period : float
        :math:`T_s` (s).
    horizons : ndarray of int (m,)
        Minimum horizon :math:`N(s)` of each plan.
    active : tuple of frozenset
        The active rows of each plan's horizon-:math:`N` QP (inputs at the budget first, as
        ``("u", j)``, then output rows ``("y", i)``).
    affine : ndarray of bool (m - 1,)
        ``affine[i]``: :math:`s_i` and :math:`s_{i+1}` have the same horizon and active set,
        so the plan, and every response of the linear loop to it, is affine in :math:`s` on
        :math:`[s_i, s_{i+1}]` (one critical region of a strictly convex parametric QP is
        convex); the peak of :math:`|y_k(s)|` over the interval is then at an end.
    overshoot : float
        Largest excursion of the planned base position beyond :math:`[0, s]` (m): moves whose
        start and target lie at least this far inside X''s base-position bounds have these
        plans (translated).
    """

    distances: np.ndarray
    plans: tuple
    sample_period: float
    horizons: np.ndarray
    active: tuple
    affine: np.ndarray
    overshoot: float

    gap: float = float("nan")

    @property
    def proven_share(self) -> float:
        """Share of the intervals between neighbouring lengths on which the plan is affine."""
        return float(np.mean(self.affine)) if self.affine.size else 1.0

    @property
    def exact(self) -> bool:
        """Built from the critical regions (:func:`exact_move_family`): every length between
        the first and the last is inside a piece, but for ``gap`` metres."""
        return bool(np.isfinite(self.gap))


def _active_set(planner, x0, xd, u) -> frozenset:
    N = len(u)
    R, lo, hi, _, _, _, scale = planner.horizon_problem(x0, xd, N)
    y = (R @ u) * scale
    lo_s, hi_s = lo * scale, hi * scale
    ub = planner.grid.budget
    act = [("u", int(j), int(np.sign(u[j]))) for j in np.flatnonzero(np.abs(u) >= ub * (1 - 1e-9))]
    act += [("y", int(i), 1) for i in np.flatnonzero(hi_s - y <= _ACTIVE_TOL)]
    act += [("y", int(i), -1) for i in np.flatnonzero(y - lo_s <= _ACTIVE_TOL)]
    return frozenset(act)


def move_family(cfg: Config, design, planner=None, distances=None,
                spacing: float = DEFAULT_SPACING, progress: bool = False) -> MoveFamily:
    r"""Plan every move of length ``distances`` (default: ``spacing`` apart up to the length
    of X''s base-position range, and the :data:`SHORT_MOVES` below) from rest at 0 (see
    :class:`MoveFamily`).

    Raises
    ------
    ValueError
        For a non-positive spacing or length, a length beyond X', or a move the planner
        cannot plan (it would fall back: the family is not a family of plans then).
    """
    from ..outer.setup import planner_for

    if planner is None:
        planner, _ = planner_for(cfg, design=design)
    g = planner.grid
    span = float(g.upper[2] - g.lower[2])
    if distances is None:
        if not spacing > 0:
            raise ValueError(f"spacing = {spacing!r}: must be > 0")
        n = int(np.ceil(span / spacing - 1e-9))
        grid = np.linspace(span / n, span, n)
        short = [x for x in SHORT_MOVES
                 if x < span and np.min(np.abs(grid - x)) > 1e-9 * span]
        distances = np.unique(np.r_[short, grid])
    s = np.asarray(distances, dtype=float)
    if s.ndim != 1 or s.size == 0 or not np.all(s > 0) or np.any(np.diff(s) <= 0):
        raise ValueError(f"distances = {distances!r}: must be increasing lengths > 0")
    if s[-1] > span * (1 + 1e-12):
        raise ValueError(f"distance {s[-1]!r} m is longer than X''s base-position range "
                         f"({span:.6g} m)")
    start = float(g.lower[2]) if g.lower[2] > 0 or g.upper[2] < 0 else 0.0
    start = max(float(g.lower[2]), min(start, float(g.upper[2]) - s[-1]))
    x0 = g.rest_state(start)
    plans, horizons, active, over = [], [], [], 0.0
    it = s
    if progress:
        from tqdm import tqdm
        it = tqdm(s, desc="moves", unit="move")
    planner.reset()
    for d in it:
        # warm hints (last horizon, active rows) change the work, not the unique optimum
        u = planner.minimum_time(x0, start + d)
        if u is None:
            raise ValueError(f"the move of {d:.6g} m from rest at {start:.6g} m has no plan "
                             f"within {planner.max_horizon} steps")
        xd = g.rest_state(start + d)
        plans.append(np.asarray(u, dtype=float))
        horizons.append(len(u))
        active.append(_active_set(planner, x0, xd, u))
        pb = planner.states(x0, u)[:, -2] - start
        over = max(over, float(np.max(pb - d)), float(-np.min(pb)))
    horizons = np.asarray(horizons, dtype=int)
    affine = np.array([horizons[i] == horizons[i + 1] and active[i] == active[i + 1]
                       for i in range(len(s) - 1)], dtype=bool)
    return MoveFamily(distances=s, plans=tuple(plans), sample_period=float(g.Ts),
                      horizons=horizons, active=tuple(active), affine=affine,
                      overshoot=max(over, 0.0))


def exact_move_family(cfg: Config, design, planner=None, s_min: float = 1e-6,
                      s_max: float | None = None, progress: bool = False) -> MoveFamily:
    r"""Every move from rest at 0 of length ``s_min`` to X''s upper base-position bound (the
    longest move from 0; translated, every move whose plan keeps off X''s base rows), exactly: the
    plan is piecewise affine in the length (:func:`~flexbeam.outer.rest_moves.plan_pieces`),
    so a family holding both ends of every piece has, for each response, the peak over every
    length (the peak of :math:`|y_k(s)|` over a piece is at one of its ends, and so is the tail
    bound, a norm of an affine function). Lengths below ``s_min`` (1 um by default) are left
    out; ``gap`` says how much of the range lies between pieces (steps of 1e-9 m where the
    horizon changes)."""
    from ..outer.rest_moves import plan_pieces
    from ..outer.setup import planner_for

    if planner is None:
        planner, _ = planner_for(cfg, design=design)
    g = planner.grid
    if not g.lower[2] <= 0.0 < g.upper[2]:
        raise ValueError("the exact family plans from rest at 0, which X''s base-position "
                         f"range [{g.lower[2]:.6g}, {g.upper[2]:.6g}] must hold")
    # from rest at 0 the longest move ends at X''s upper base-position bound
    span = float(g.upper[2]) * (1 - 1e-9)
    if s_max is not None:
        if not s_min < s_max <= span:
            raise ValueError(f"s_max = {s_max!r}: must lie in ({s_min!r}, {span:.9g}] m")
        span = float(s_max)
    pieces, gap = plan_pieces(planner, span, s_min=s_min, progress=progress)
    dist, plans, horizons, affine = [], [], [], []
    for i, p in enumerate(pieces):
        dist += [p.s0, p.s1]
        plans += [p.u0, p.u1]
        horizons += [p.horizon, p.horizon]
        affine.append(True)
        if i + 1 < len(pieces):
            nxt = pieces[i + 1]
            affine.append(nxt.horizon == p.horizon and nxt.s0 == p.s1)
    x0 = g.rest_state(0.0)
    over = 0.0
    for d, u in zip(dist, plans):
        pb = planner.states(x0, u)[:, -2]
        over = max(over, float(np.max(pb - d)), float(-np.min(pb)))
    return MoveFamily(distances=np.asarray(dist), plans=tuple(plans), sample_period=float(g.Ts),
                      horizons=np.asarray(horizons, dtype=int), active=(), affine=np.asarray(affine),
                      overshoot=max(over, 0.0), gap=float(gap))


def _sup_gains(A, C, block=TAIL_BLOCK):
    r"""``(S, g)`` with :math:`\sup_{k\ge0}|c_iA^kx| \le g_i\|x\|_S` for every :math:`x`:
    :math:`S` from :math:`(A^M)^TSA^M - S = -I` makes :math:`\|A^{jM}x\|_S` non-increasing,
    and :math:`g_i = \max_{k<M}\|c_iA^k\|_{S^{-1}}`."""
    AM = np.linalg.matrix_power(A, block)
    S = solve_discrete_lyapunov(AM.T, np.eye(A.shape[0]))
    S = 0.5 * (S + S.T)
    if not np.linalg.eigvalsh(S)[0] > 0:
        raise ValueError("the loop driven by the reference is not stable (no Lyapunov matrix)")
    g = power_row_norms(C, A, np.linalg.inv(S), block).max(axis=0)
    return S, g


#: Signals of a move's response: the truth's own constrained outputs (reference plus error;
#: the base position as its error, the reference staying in X'), the input, and the law's
#: clipped signals.
MOVE_SIGNALS = ("tip_deflection", "tip_deflection_rate", "base_position", "base_velocity",
                "input", "law_input", "disturbance_estimate", "mode_damping")


@dataclass(frozen=True)
class MoveResponse:
    r"""The exact response of the linear loop (no disturbance, exact sensors) to a family of
    moves, at one frequency vertex.

    Attributes
    ----------
    peaks : dict
        Signal -> :math:`\max_s \sup_k |y_k(s)|` (:data:`MOVE_SIGNALS`; ``base_position``
        is its error :math:`p_b - p_r`), tails included.
    at : dict
        Signal -> the move length (m) of that peak.
    lyapunov_components : ndarray
        :math:`\max_s \sup_k |(L_Pz)_i|` per component (for :math:`V`).
    scale : tuple
    per_move : dict
        Signal -> the peak of each move of the family (tails included).
    """

    peaks: dict
    at: dict
    lyapunov_components: np.ndarray
    scale: tuple
    per_move: dict = None

    def worst_moves(self, signal: str, count: int = 3, share: float = 0.97) -> list[int]:
        """Indices (into the family) of up to ``count`` moves whose peak of ``signal`` is
        within ``share`` of the largest, largest first."""
        v = self.per_move[signal]
        order = np.argsort(-v)[:count]
        return [int(j) for j in order if v[j] >= share * v[order[0]]]


class _MoveLoop:
    """The loop driven by a reference, in blocks of one planning step (see
    :func:`move_response`)."""

    def __init__(self, cfg: Config, design, sample_period: float, loop):
        T = 1.0 / design.sample_rate
        sub = int(round(sample_period / T))
        if sub < 1 or abs(sub * T - sample_period) > 1e-9 * sample_period:
            raise ValueError(f"the planning period {sample_period!r} s is not a whole "
                             f"number of inner samples ({T!r} s)")
        Aa, Ba = reference_augmented(loop, design)
        n, nr = loop.A.shape[0], design.model.A.shape[0]
        na = Aa.shape[0]
        pad = np.zeros(na - n - nr)
        rows, names = [], []
        for k in CONSTRAINED_OUTPUTS:
            ref = np.zeros(nr) if k == "base_position" else loop.reference_rows[k]
            rows.append(np.r_[loop.C[loop.outputs[k]], ref, pad])
            names.append(k)
        for k in ("law_input", "disturbance_estimate", "mode_damping"):
            rows.append(np.r_[loop.C[loop.outputs[k]], np.zeros(nr), pad])
            names.append(k)
        self.zi = [i for k, i in loop.outputs.items() if k.startswith("_z")]
        for i in self.zi:
            rows.append(np.r_[loop.C[i], np.zeros(nr), pad])
        Cy = np.array(rows)
        ny = Cy.shape[0]
        # one planning step of sub samples: outputs at each sample from the state at its start
        self.P = np.empty((sub, ny, na))
        self.Q = np.empty((sub, ny))
        Ak, Bk = np.eye(na), np.zeros(na)
        for i in range(sub):
            self.P[i], self.Q[i] = Cy @ Ak, Cy @ Bk
            Bk = Aa @ Bk + Ba
            Ak = Aa @ Ak
        self.A_sub, self.B_sub = Ak, Bk
        self.P_flat = self.P.reshape(sub * ny, na)        # one matrix product a step
        # the tail: the loop without the reference's base position (it never enters)
        self.keep = np.array([j for j in range(na) if j != n + nr - 2])
        self.S, self.gains = _sup_gains(Aa[np.ix_(self.keep, self.keep)], Cy[:, self.keep])
        self.names, self.na, self.sub, self.T = names, na, sub, T

    def run(self, u, settle_steps: int):
        """``(Y, uu, tail)``: outputs ``(steps, sub, ny)`` per planning step and sample, the
        input with the settling zeros, and the bound of every output after the end."""
        uu = np.r_[np.asarray(u, dtype=float), np.zeros(settle_steps)]
        X = np.empty((len(uu) + 1, self.na))
        X[0] = 0.0                                 # at rest on the reference: e = 0
        for j, uj in enumerate(uu):
            X[j + 1] = self.A_sub @ X[j] + self.B_sub * uj
        Y = ((X[:-1] @ self.P_flat.T).reshape(len(uu), self.sub, -1)
             + uu[:, None, None] * self.Q[None])
        self.last_state = X[-1]
        xe = X[-1, self.keep]
        tail = self.gains * np.sqrt(max(float(xe @ self.S @ xe), 0.0))
        return Y, uu, tail


def move_signals(cfg: Config, design, u, sample_period: float, scale=None,
                 tip_mass_scale: float = 1.0, settle: float = DEFAULT_SETTLE, loop=None
                 ) -> dict:
    r"""The signals of the linear loop (no disturbance, exact sensors) on one move: the plan
    ``u`` (V per planning step ``sample_period``, from rest at time 0), then ``settle``
    seconds of :math:`u_r = 0`; one value per inner sample. Keys: :data:`MOVE_SIGNALS`
    (``base_position`` is the error :math:`p_b - p_r`), ``u_r`` and ``time`` (s)."""
    if loop is None:
        loop = sampled_loop(cfg, design, scale, tip_mass_scale=tip_mass_scale)
    ml = _MoveLoop(cfg, design, sample_period, loop)
    Y, uu, _ = ml.run(u, int(np.ceil(settle / sample_period)))
    Y = Y.reshape(-1, Y.shape[-1])
    out = {k: Y[:, i] for i, k in enumerate(ml.names)}
    out["u_r"] = np.repeat(uu, ml.sub)
    out["input"] = out["law_input"] + out["u_r"]
    out["time"] = np.arange(Y.shape[0]) * ml.T
    return out


def move_response(cfg: Config, design, family: MoveFamily, scale=None,
                  tip_mass_scale: float = 1.0, settle: float = DEFAULT_SETTLE,
                  loop=None, settle_after: float | None = None) -> MoveResponse:
    r"""Run every move of ``family`` through the loop of
    :func:`~flexbeam.inner.peak.sampled_loop` driven by its reference
    (:func:`~flexbeam.inner.peak.reference_augmented`): exactly over the plan and
    ``settle`` seconds after it (lengthened by whole seconds, at most to :data:`MAX_SETTLE`,
    until the tail of each constrained output and of the input is below the family's peak),
    then bounded
    by :func:`_sup_gains` (once the plan has ended the reference is at rest and the loop,
    without the reference's base position, is autonomous and stable).

    With ``settle_after`` (s) the result also holds ``"settling"``: the largest tip-position
    error :math:`|p_b + w(L) - p_{ed}|` from ``settle_after`` seconds after the plan's end to
    the end of the first window (a performance measure of the design, not a check of the
    certificate; the reference is at rest at :math:`p_{ed}` then).

    Raises
    ------
    ValueError
        If the plan's grid is not a whole number of inner samples, or the loop is unstable.
    """
    if loop is None:
        loop = sampled_loop(cfg, design, scale, tip_mass_scale=tip_mass_scale)
    value = _cached_response(design, family, loop, settle, settle_after, lambda: _response(
        cfg, design, family, loop, settle, settle_after))
    signals = MOVE_SIGNALS + (() if settle_after is None else ("settling",))
    return MoveResponse(peaks={k: float(value[f"peak:{k}"]) for k in signals},
                        at={k: float(value[f"at:{k}"]) for k in signals},
                        lyapunov_components=value["lyapunov_components"], scale=loop.scale,
                        per_move={k: value[f"per_move:{k}"] for k in signals})


def _key_parts(value) -> list:
    """``value`` as a flat list of cache-key parts (:func:`flexbeam.cache.cached_arrays`):
    an array by its memory order and then itself (dtype, shape and bytes), a dict by its
    sorted items, a tuple or list item by item, each with a tag and its length; any other
    value as itself (its exact ``repr``)."""
    if isinstance(value, np.ndarray):
        return [("array", bool(value.flags.c_contiguous), bool(value.flags.f_contiguous)),
                value]
    if isinstance(value, dict):
        parts = [("dict", len(value))]
        for k in sorted(value):
            parts += [k, *_key_parts(value[k])]
        return parts
    if isinstance(value, (tuple, list)):
        parts = [(type(value).__name__, len(value))]
        for v in value:
            parts += _key_parts(v)
        return parts
    return [value]


def _response_key(design, family: MoveFamily, loop, settle, settle_after) -> tuple:
    """Everything :func:`_response` reads: every field of the loop (found from the
    dataclass, so that a field added later is in the key too), the reference model and the
    inner rate, the family's period, lengths and plans, the two windows, and the signals'
    names."""
    from dataclasses import fields

    from ..cache import distribution_version

    key = ["move-response", distribution_version("scipy"), CONSTRAINED_OUTPUTS, MOVE_SIGNALS,
           type(loop).__qualname__]
    for f in fields(loop):
        key += [f.name, *_key_parts(getattr(loop, f.name))]
    key += [*_key_parts(np.asarray(design.model.A)), *_key_parts(np.asarray(design.model.B)),
            float(design.sample_rate), float(family.sample_period),
            *_key_parts(np.asarray(family.distances)),
            *_key_parts([np.asarray(u, dtype=float) for u in family.plans]),
            float(settle), None if settle_after is None else float(settle_after)]
    return tuple(key)


def _cached_response(design, family, loop, settle, settle_after, compute) -> dict:
    """``compute()`` (the arrays of :func:`_response`), remembered across processes
    (:func:`flexbeam.cache.cached_arrays`, namespace ``move-response``) on
    :func:`_response_key` and the bytes of the files that compute it (this one,
    :mod:`~flexbeam.inner.peak` for the augmented loop and the tail rows,
    :mod:`~flexbeam.model.plant` and :mod:`~flexbeam.linalg` for the reference model's
    sampling): the stored arrays are the computed ones, bit for bit (docs/paper-notes.md
    N45, session 14)."""
    from pathlib import Path

    from .. import linalg
    from ..cache import cached_arrays
    from ..model import plant
    from . import peak

    sources = (Path(__file__), Path(peak.__file__), Path(plant.__file__), Path(linalg.__file__))
    return cached_arrays("move-response", _response_key(design, family, loop, settle,
                                                        settle_after), sources, compute)


def _response(cfg: Config, design, family: MoveFamily, loop, settle: float,
              settle_after: float | None) -> dict:
    """The arrays of :func:`move_response` (computed): ``peak:``, ``at:`` and ``per_move:``
    of each signal, and ``lyapunov_components``."""
    ml = _MoveLoop(cfg, design, family.sample_period, loop)
    i_in = ml.names.index("law_input")
    watch = [ml.names.index(k) for k in CONSTRAINED_OUTPUTS] + [i_in]
    steps = int(np.ceil(settle / family.sample_period))
    m = len(family.plans)
    exact = np.zeros((ml.P.shape[1], m))        # (ny, moves)
    u_abs = np.zeros(m)
    settling = np.zeros(m)
    i_pb, i_w = ml.names.index("base_position"), ml.names.index("tip_deflection")
    X = np.zeros((ml.na, m))                    # (na, moves): autonomous after the window
    # the plan and the first settling window of every move at once: a move's columns stop
    # (state and peaks frozen) after its own plan and window, as if run alone
    lengths = np.array([len(u) for u in family.plans], dtype=int)
    ends = lengths + steps
    U = np.zeros((int(ends.max()) if m else 0, m))
    for j, u in enumerate(family.plans):
        U[:lengths[j], j] = u
    first = (None if settle_after is None
             else lengths * ml.sub + int(np.ceil(settle_after * design.sample_rate)))
    sample = np.arange(ml.sub)[:, None]
    for step, uj in enumerate(U):
        on = step < ends                            # (moves,)
        Y = ((ml.P_flat @ X).reshape(ml.sub, -1, m) + ml.Q[:, :, None] * uj[None, None, :])
        exact = np.where(on, np.maximum(exact, np.abs(Y).max(axis=0)), exact)
        u_abs = np.where(on, np.maximum(u_abs, np.abs(Y[:, i_in, :] + uj[None, :]).max(axis=0)),
                         u_abs)
        if first is not None:
            late = on & ((step + 1) * ml.sub > first)
            if late.any():
                inside = step * ml.sub + sample >= first[None, :]       # (sub, moves)
                tip = np.where(inside, np.abs(Y[:, i_pb, :] + Y[:, i_w, :]), 0.0)
                settling = np.where(late, np.maximum(settling, tip.max(axis=0)), settling)
        X = np.where(on[None, :], ml.A_sub @ X + np.outer(ml.B_sub, uj), X)
    K, S, g = ml.keep, ml.S, ml.gains
    window = settle
    while True:
        xs = X[K]
        tail = g[:, None] * np.sqrt(np.maximum(np.einsum("im,ij,jm->m", xs, S, xs), 0.0))
        family_peak = exact[watch].max(axis=1)
        if np.all(tail[watch] <= family_peak[:, None]) or window >= MAX_SETTLE:
            break
        for _ in range(int(np.ceil(1.0 / family.sample_period))):     # one more second
            exact = np.maximum(exact, np.abs((ml.P_flat @ X).reshape(ml.sub, -1, m)).max(axis=0))
            X = ml.A_sub @ X
        window += 1.0
    peak = np.maximum(exact, tail)
    u_abs = np.maximum(np.array(u_abs), exact[i_in])
    best, per_move = {}, {}
    for k in MOVE_SIGNALS:
        row = np.maximum(u_abs, tail[i_in]) if k == "input" else peak[ml.names.index(k)]
        j = int(np.argmax(row))
        best[k] = (float(row[j]), float(family.distances[j]))
        per_move[k] = row
    if settle_after is not None:
        j = int(np.argmax(settling))
        best["settling"] = (float(settling[j]), float(family.distances[j]))
        per_move["settling"] = settling
    zmax = peak[len(ml.names):].max(axis=1)
    value = {"lyapunov_components": zmax}
    for k, (v, at) in best.items():
        value[f"peak:{k}"], value[f"at:{k}"] = np.float64(v), np.float64(at)
        value[f"per_move:{k}"] = per_move[k]
    return value


@dataclass(frozen=True)
class MoveCertificate(CheckList):
    r"""The sampled loop on the declared truth over the moves the outer loop sends.

    At every frequency vertex and for every constrained signal :math:`y`,

    .. math::

        \max_{s}\sup_k |y_k(s)| + d\,\|h_{\Delta\to y}\|_1 + \tfrac q2\|h_{v\to y}\|_1
        \le \text{limit}_y,

    the first term the exact response of the linear loop to the reference of a move of
    length :math:`s` (:func:`move_response`), the others the worst case over every
    disturbance :math:`|\Delta'|\le d` and quantisation error (l1, exact per channel). The
    limits are X itself for :math:`w, \dot w, \dot p_b` (the reference's own share is in the
    first term), :math:`X - X'` for the base-position error, :math:`u_M` for the input, and
    the law's clips (where the law is linear).

    Attributes
    ----------
    checks : tuple of Check
    disturbance_reach : float
        The largest disturbance bound :math:`d^*` (V) for which every check holds
        (:math:`\le 0`: none), the certificate's reach: each check is affine in :math:`d`.
    family : MoveFamily
    responses : tuple of MoveResponse
    """

    checks: tuple
    disturbance_reach: float
    disturbance_bound: float
    family: MoveFamily
    responses: tuple

    def as_dict(self) -> dict:
        f = self.family
        return {"certified": self.certified, "checks": [c.as_dict() for c in self.checks],
                "disturbance_bound": self.disturbance_bound,
                "disturbance_reach": self.disturbance_reach,
                "moves": {"distances": [float(f.distances[0]), float(f.distances[-1])],
                          "count": int(f.distances.size), "proven_share": f.proven_share,
                          "exact": f.exact, "gap": f.gap if f.exact else None,
                          "overshoot": f.overshoot}}


def _symmetric_limit(cfg: Config, name: str) -> float:
    lo, hi = cfg.constraints.state.bounds(name)
    plo, phi = cfg.constraints.reference.bounds(name)
    if abs(plo + phi) > 1e-12 * max(1.0, abs(phi)):
        raise ValueError(f"[reference_constraints] {name} = [{plo!r}, {phi!r}]: the move "
                         f"certificate needs it symmetric (mirror moves)")
    return min(hi, -lo)


def move_vertices(cfg: Config, combinations: bool = False) -> list[tuple]:
    r"""The frequency scales the move certificate checks: nominal and every corner
    :math:`\{1-\delta_i, 1+\delta_i\}^n` of the declared box (a mixed corner can be the
    worst: N36), or (``combinations``) all :math:`3^n` of
    :func:`~flexbeam.inner.peak.truth_vertices`."""
    if combinations:
        return truth_vertices(cfg, combinations=True)
    n = max(cfg.simulation.truth_modes, cfg.modes)
    d = [cfg.beam.frequency_uncertainty_of(i) for i in range(n)]
    out = [tuple([1.0] * n)]
    if any(d):
        out += sorted(set(itertools.product(*[(1 - x, 1 + x) for x in d])))
    return out


def move_limits(cfg: Config, design) -> dict:
    """The limit of each check of :func:`move_certificate`: signal -> ``(limit, what)``."""
    lim = {k: (_symmetric_limit(cfg, k), "X") for k in ("tip_deflection",
                                                       "tip_deflection_rate", "base_velocity")}
    (lo, hi), (plo, phi) = (cfg.constraints.state.bounds("base_position"),
                            cfg.constraints.reference.bounds("base_position"))
    lim["base_position"] = (min(hi - phi, plo - lo), "X - X' (the error; p_r stays in X')")
    lim["input"] = (design.input_limit, "u_M: the input never saturates")
    lim["disturbance_estimate"] = (design.integrator_bound, "dbar: its clip never acts")
    est = design.estimator
    if np.any(est.K_modes):
        lim["mode_damping"] = (est.modes_limit, "the clip of the mode damping never acts")
    if design.switching != "none":
        lim["lyapunov_level"] = (design.c1, "c1: the switching term never acts")
    return lim


def move_certificate(cfg: Config, design, family: MoveFamily | None = None,
                     combinations: bool = False, horizon: int = DEFAULT_HORIZON,
                     spacing: float = DEFAULT_SPACING, progress: bool = False,
                     l1=None, vertices=None) -> MoveCertificate:
    """Check :class:`MoveCertificate` at every vertex of :func:`move_vertices` (and the
    tip-mass ends when the tip mass is not 0), or at the frequency scales ``vertices``
    given. ``l1``: an :class:`~flexbeam.inner.peak.L1Certificate` of the same design and
    horizon, whose per-vertex peaks are reused instead of recomputed."""
    if family is None:
        family = move_family(cfg, design, spacing=spacing, progress=progress)
    d = design.disturbance_bound
    lim = move_limits(cfg, design)
    checks, responses, reach = [], [], np.inf
    dm = cfg.beam.tip_mass_uncertainty if cfg.beam.tip_mass > 0 else 0.0
    masses = (1.0,) if dm == 0 else (1.0 - dm, 1.0, 1.0 + dm)
    scales = move_vertices(cfg, combinations) if vertices is None else [tuple(v) for v in vertices]
    for s, m in itertools.product(scales, masses):
        loop = sampled_loop(cfg, design, s, tip_mass_scale=m)
        tag = "x".join(f"{v:g}" for v in s) + ("" if m == 1.0 else f",tip mass x{m:g}")
        rho = loop.spectral_radius
        checks.append(Check(f"stable@{tag}", rho, 1.0, "<",
                            f"spectral radius of the sampled loop, frequencies x {tag}"))
        if not rho < 1.0:
            reach = -np.inf
            continue
        lp = next((v for v in (l1.vertices if l1 is not None else ())
                   if v.loop.scale == loop.scale and v.loop.tip_mass_scale == loop.tip_mass_scale),
                  None)
        if lp is None:
            lp = loop_peaks(loop, horizon, channels=("disturbance", "quantisation"))
        mr = move_response(cfg, design, family, loop=loop)
        responses.append(mr)
        for name, (limit, what) in lim.items():
            if name == "lyapunov_level":
                pb = lp["lyapunov_level"]
                # per component: move + channels, then the sum of squares (a bound of V)
                zi = [i for k, i in loop.outputs.items() if k.startswith("_z")]
                per = {}
                for ch in ("disturbance", "quantisation"):
                    B, bound = loop.inputs[ch]
                    ex, tl = _l1(loop.A, B, loop.C[zi], loop.feedthrough[ch][zi], horizon)
                    per[ch] = (ex + tl) @ bound
                comp = mr.lyapunov_components + per["disturbance"] + per["quantisation"]
                value = float(np.sum(comp ** 2))
                move, q, dist = float(np.sum(mr.lyapunov_components ** 2)), 0.0, value
                parts = f"move alone {move:.3g}"
            else:
                src = "law_input" if name == "input" else name
                pb = lp[src]
                move = mr.peaks[name]
                dist = pb.by_channel["disturbance"].value
                q = pb.by_channel["quantisation"].value
                value = move + dist + q
                parts = (f"move {move:.3g} (s = {mr.at[name]:.3g} m), disturbance {dist:.3g}, "
                         f"quantisation {q:.3g}")
                if dist > 0:
                    reach = min(reach, (limit - move - q) / dist * d)
                elif move + q > limit:
                    reach = -np.inf
            checks.append(Check(f"{name}@{tag}", value, limit, "<=", f"{parts} <= {what}"))
    return MoveCertificate(checks=tuple(checks), disturbance_reach=float(reach),
                           disturbance_bound=float(d), family=family, responses=tuple(responses))


def move_certificate_text(cert: MoveCertificate) -> str:
    """Lines for ``flexbeam design``: the family, every check, the reach in disturbance."""
    f = cert.family
    if f.exact:
        what = (f"every length {f.distances[0]:.3g}-{f.distances[-1]:.3g} m, exactly: "
                f"{f.distances.size // 2} affine pieces of the plan, {f.gap:.2g} m between them")
    else:
        what = (f"{f.distances.size} lengths {f.distances[0]:.3g}-{f.distances[-1]:.3g} m, "
                f"affine between neighbours on {100 * f.proven_share:.0f} % of the intervals; "
                f"--exact-moves for every length")
    lines = [f"  the sampled loop on the declared truth over the moves the outer loop sends "
             f"({what}; overshoot {1e3 * f.overshoot:.3g} mm): "
             + ("CERTIFIED" if cert.certified else "NOT CERTIFIED")]
    for c in cert.checks:
        name, _, tag = c.name.partition("@")
        lines.append(f"    [{'ok' if c.ok else 'FAIL'}] x{tag:<12s} {name:22s} {c.value:11.4g} "
                     f"{c.relation} {c.limit:<9.4g} margin {c.limit - c.value:+.3g}")
    w = cert.worst
    lines.append(f"    worst: {w.name}, {w.value / w.limit:.3g} x its limit ({w.description})")
    r = cert.disturbance_reach
    lines.append(f"    reach: every check holds for disturbances of any shape up to "
                 f"{r:.4g} V (declared d = {cert.disturbance_bound:.4g} V)" if r > 0 else
                 "    reach: no disturbance bound makes every check hold")
    return "\n".join(lines)


@dataclass(frozen=True)
class MoveCounterexample:
    r"""The worst disturbance for one signal on the worst move of a family: the disturbance
    of size :math:`a = d - F_c/k` (so that it and the truth's Coulomb friction stay within
    :math:`d`) whose l1-worst sign pattern adds to the move's own peak.

    Attributes
    ----------
    signal : str
    distance : float
        The move (m), from rest at 0 to ``distance``, commanded at ``lead`` (s); its plan
        starts one outer period later.
    lead : float
        Time the disturbance acts before the move is commanded (s): long enough for its peak
        to reach the l1 bound (which assumes any past). The plan starts at the first outer
        period boundary from ``lead`` on (one period later for ``lead`` = 0).
    values : ndarray
        :math:`\Delta'` per inner sample (V) from time 0; 0 after the end.
    period : float
    peak_time : float
        When the linear loop reaches ``linear_peak`` (s, from time 0).
    linear_peak : float
        :math:`|y|` of the linear loop there: the move's value plus the disturbance's.
    limit : float
    """

    signal: str
    distance: float
    lead: float
    values: np.ndarray
    period: float
    peak_time: float
    linear_peak: float
    limit: float

    @property
    def target(self) -> str:
        """The target spec of the replay (``flexbeam simulate --target``)."""
        return f"square:{self.distance!r},0@{self.lead!r}"     # 0 first, then the move


def move_counterexample(cfg: Config, design, signal: str = "tip_deflection_rate",
                        family: MoveFamily | None = None, scale=None, lead: float = 2.0
                        ) -> MoveCounterexample:
    """The :class:`MoveCounterexample` of ``signal`` at frequency ``scale`` (default
    nominal), for replay by ``flexbeam simulate CONFIG --target TARGET --disturbance
    file:FILE`` (``TARGET`` = :attr:`MoveCounterexample.target`)."""
    from .peak import worst_disturbance

    if signal not in ("tip_deflection", "tip_deflection_rate", "base_velocity"):
        raise ValueError(f"signal = {signal!r}: must be one of tip_deflection, "
                         f"tip_deflection_rate, base_velocity")
    if family is None:
        family = move_family(cfg, design)
    loop = sampled_loop(cfg, design, scale)
    best = (-1.0, 0, 0.0, 0.0)
    for dist, u in zip(family.distances, family.plans):
        y = move_signals(cfg, design, u, family.sample_period, loop=loop)[signal]
        k = int(np.argmax(np.abs(y)))
        if abs(y[k]) > best[0]:
            best = (float(abs(y[k])), k, float(dist), float(y[k]))
    _, k, dist, y_k = best
    rate = design.sample_rate
    if not lead >= 0 or abs(lead * rate - round(lead * rate)) > 1e-9 * max(1.0, lead * rate):
        raise ValueError(f"lead = {lead!r} s: must be >= 0 and a whole number of inner samples")
    # the replanner's first period holds u_r = 0, so a move commanded at 0 starts at T; one
    # commanded later starts at the first period boundary from lead on
    per = int(round(cfg.outer.period * rate))
    shift = per if lead == 0 else int(np.ceil(round(lead * rate) / per)) * per
    K = k + shift
    a = design.disturbance_bound - cfg.simulation.coulomb_friction / cfg.stage.force_constant
    if not a > 0:
        raise ValueError("the truth's Coulomb friction alone fills the disturbance bound d")
    v = worst_disturbance(loop, signal, (K + 1) / rate, rate)
    v = v / design.disturbance_bound * a * np.sign(y_k)
    B = loop.inputs["disturbance"][0][:, 0]
    c = loop.C[loop.outputs[signal]]
    x = np.zeros(loop.A.shape[0])
    for w in v[:-1]:
        x = loop.A @ x + B * w
    return MoveCounterexample(signal=signal, distance=dist, lead=float(lead), values=v,
                              period=1.0 / rate,
                              peak_time=K / rate, linear_peak=abs(y_k + float(c @ x)),
                              limit=_symmetric_limit(cfg, signal))
