"""A table of minimum horizons from moving starts: where a replan's horizon search begins."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from ..config import HORIZON_TABLE_MIN

__all__ = ["HorizonTable", "build_horizon_table", "horizon_table", "HORIZON_TABLE_SAMPLES",
           "NEIGHBOURS", "SEED_ENTRIES"]

#: Samples of the table made by :func:`horizon_table` unless told otherwise (N47, session 17:
#: the share of exact guesses against the table's size, and its build time).
HORIZON_TABLE_SAMPLES = 6000
#: Neighbours of a local linear fit in :meth:`HorizonTable.predict` (the fewest entries a
#: table may have: ``[outer] horizon_table``'s lower bound is this number).
NEIGHBOURS = HORIZON_TABLE_MIN
#: Nearest entries whose plans' near-active rows seed a search (:meth:`HorizonTable.guess`;
#: N47, session 17: 1 and 3 measured).
SEED_ENTRIES = 3


@dataclass(frozen=True)
class HorizonTable:
    r"""Minimum horizons :math:`N^*` of replans from moving starts, and a guess of a new one.

    A replan starts from the reference state :math:`x_0`, which lies on an earlier
    minimum-time plan, towards the rest state :math:`x_d` at a new target. The problem is
    translation invariant (but for the walls of X'), so its minimum horizon is nearly a
    function of :math:`\theta = x_0 - x_d`, and of :math:`-\theta` by the mirror symmetry
    of X'. The table holds :math:`\theta` (mirrored to a non-negative position error, each
    state divided by ``scale``) and :math:`N^*` for seeded replans along minimum-time plans
    (:func:`build_horizon_table`). :meth:`predict` fits :math:`N^*` linearly on the
    :data:`NEIGHBOURS` nearest entries (weighted by the inverse of their distance) and
    rounds its value at :math:`\theta` down, within the neighbours' range of :math:`N^*`:
    the search (:meth:`~flexbeam.outer.timeoptimal.TimeOptimalPlanner._gallop`) needs two
    solves for a guess of :math:`N^*` or :math:`N^* - 1` (its infeasible solve is the
    proof), three for :math:`N^* + 1`, so a guess low by a fraction of a step costs less
    than one as high (82 % of the guesses of N47's test set cost two solves rounded down,
    76 % rounded to the nearest).

    A guess only decides where the search begins
    (:meth:`~flexbeam.outer.timeoptimal.TimeOptimalPlanner.solve`): the horizons it tries
    decide the answer, so a wrong guess costs solves, never a different horizon.

    Each entry also keeps the rows of the condensed problem (:class:`_Condensed`'s row
    numbers) near-active in its plan: :meth:`guess` hands out those of the
    :data:`SEED_ENTRIES` nearest entries, to seed the search's solves (a row is the same
    constraint at every horizon that has it), so that the first solve needs fewer rounds
    of row generation.

    Each entry may also keep a Farkas certificate that its horizon :math:`N^* - 1` has no
    plan (:class:`~flexbeam.outer.certificate.InfeasibilityCertificate`): an affine
    function of the start and the target state, positive on a half-space of them where
    that horizon is proven infeasible. :meth:`proven_infeasible` evaluates every entry's
    certificate (and, by the mirror symmetry of X', its mirror image) at a new start: the
    largest horizon proven infeasible there is a lower bound of the search that needs no
    solve, and the search begins just above it (N47, session 18).

    Attributes
    ----------
    theta : ndarray (S, n)
        Scaled, mirrored :math:`\theta` of each entry.
    horizons : ndarray (S,)
        Its :math:`N^*`.
    scale : ndarray (n,)
        The spread (standard deviation) of each state of :math:`\theta` in the table.
    rows, row_start : ndarray (R,), (S + 1,)
        The near-active rows of entry ``i``'s plan are ``rows[row_start[i]:row_start[i+1]]``.
    certificates : ndarray (S, 1 + 2n), optional
        Entry ``i``'s certificate as ``[c0, cx, cd]``
        (:attr:`~flexbeam.outer.certificate.InfeasibilityCertificate.coefficients`); None:
        no certificates.
    certified : ndarray (S,), optional
        The horizon each certificate proves infeasible (0: the entry has none).
    mirror : float
        :math:`c` of the mirror map :math:`x \mapsto -x + c\,e_p` of X'
        (:func:`~flexbeam.outer.certificate.mirror_map`) under which the certificates also
        hold mirrored; NaN: they are evaluated as they are only.
    grid : str
        The fingerprint of the grid the certificates were made on
        (:func:`~flexbeam.outer.certificate.grid_fingerprint`): a planner refuses a table
        whose certificates were made on another grid.
    """

    theta: np.ndarray
    horizons: np.ndarray
    scale: np.ndarray
    rows: np.ndarray
    row_start: np.ndarray
    certificates: np.ndarray | None = None
    certified: np.ndarray | None = None
    mirror: float = float("nan")
    grid: str = ""

    def __post_init__(self):
        if self.theta.ndim != 2 or len(self.theta) != len(self.horizons):
            raise ValueError(f"theta {self.theta.shape} and horizons {self.horizons.shape}: "
                             "one horizon per row of theta is needed")
        if len(self.horizons) < NEIGHBOURS:
            raise ValueError(f"a horizon table needs at least {NEIGHBOURS} entries, "
                             f"has {len(self.horizons)}")
        if (len(self.row_start) != len(self.horizons) + 1 or self.row_start[0] != 0
                or self.row_start[-1] != len(self.rows) or np.any(np.diff(self.row_start) < 0)):
            raise ValueError("row_start must rise from 0 to len(rows), one entry per horizon")
        if (self.certificates is None) != (self.certified is None) or (
                self.certificates is not None
                and (self.certificates.shape != (len(self.horizons), 1 + 2 * self.theta.shape[1])
                     or self.certified.shape != self.horizons.shape)):
            raise ValueError("certificates (S, 1 + 2n) and certified (S,) go together, one "
                             "row per entry")
        object.__setattr__(self, "_norms", (self.theta ** 2).sum(axis=1))
        # the products of a query with every entry, as a row vector times these transposed
        # copies: 12-18 us against 40-46 us for 6000 entries by the rows (N47, session 19)
        object.__setattr__(self, "_theta_t", np.ascontiguousarray(self.theta.T))
        object.__setattr__(self, "_certificates_t", None if self.certificates is None
                           else np.ascontiguousarray(self.certificates.T))

    def __len__(self) -> int:
        return len(self.horizons)

    def features(self, x0, target: float) -> np.ndarray:
        r"""The scaled, mirrored :math:`\theta` of a start ``x0`` and a ``target``."""
        th = np.array(x0, dtype=float)
        th[-2] -= target
        if th[-2] < 0:
            th = -th
        return th / self.scale

    def predict(self, x0, target: float) -> int:
        r"""A guess of :math:`N^*` from ``x0`` to the rest state at ``target`` (>= 1)."""
        return self.guess(x0, target)[0]

    def guess(self, x0, target: float) -> tuple[int, np.ndarray]:
        r"""A guess of :math:`N^*` from ``x0`` to the rest state at ``target`` (>= 1), and
        the rows near-active in the plans of the :data:`SEED_ENTRIES` nearest entries
        (sorted, unique)."""
        f = self.features(x0, target)
        idx, dist = self._nearest(f)
        near = self.horizons[idx]
        w = 1.0 / (dist + 1e-3)
        A = np.column_stack((np.ones(NEIGHBOURS), self.theta[idx] - f)) * w[:, None]
        coef, *_ = np.linalg.lstsq(A, near * w, rcond=None)
        value = coef[0] if np.isfinite(coef[0]) else float(np.median(near))
        return (max(1, int(np.floor(min(max(value, near.min()), near.max())))),
                self._rows_of(idx, dist))

    def seed_rows(self, x0, target: float) -> np.ndarray:
        """The rows of :meth:`guess` alone (the same array), without the fit: for a search
        whose start a certificate decides (:meth:`proven_infeasible`)."""
        return self._rows_of(*self._nearest(self.features(x0, target)))

    def _nearest(self, f):
        """The :data:`NEIGHBOURS` entries nearest the features ``f`` and their distances."""
        d2 = self._norms - 2.0 * (f @ self._theta_t)        # |theta_i - f|^2 - |f|^2
        idx = np.argpartition(d2, NEIGHBOURS - 1)[:NEIGHBOURS]
        return idx, np.sqrt(np.maximum(d2[idx] + f @ f, 0.0))

    def _rows_of(self, idx, dist) -> np.ndarray:
        nearest = idx[np.argsort(dist, kind="stable")[:SEED_ENTRIES]]
        return np.unique(np.concatenate([self.rows[self.row_start[i]:self.row_start[i + 1]]
                                         for i in nearest])).astype(np.intp)

    def proven_infeasible(self, x0, xd) -> int:
        r"""The largest horizon that an entry's certificate proves infeasible from ``x0`` to
        the rest state ``xd`` (its value :math:`\phi(x_0, x_d) > 0`, or that of the mirrored
        pair), or 0 when none does. A proof, not a guess: a search may start above it
        without solving it (:class:`~flexbeam.outer.certificate.InfeasibilityCertificate`)."""
        if self.certificates is None:
            return 0
        x0, xd = np.asarray(x0, float), np.asarray(xd, float)
        v = np.concatenate(([1.0], x0, xd)) @ self._certificates_t
        if np.isfinite(self.mirror):            # and at its mirror image
            m0, md = -x0, -xd
            m0[-2] += self.mirror
            md[-2] += self.mirror
            v = np.maximum(v, np.concatenate(([1.0], m0, md)) @ self._certificates_t)
        ok = v > 0
        return int(self.certified[ok].max()) if ok.any() else 0

    def as_arrays(self) -> dict:
        """The table as plain arrays (:func:`flexbeam.cache.cached_arrays`)."""
        out = {"theta": self.theta, "horizons": self.horizons, "scale": self.scale,
               "rows": self.rows, "row_start": self.row_start,
               "mirror": np.array(self.mirror), "grid": np.array(self.grid)}
        if self.certificates is not None:
            out.update(certificates=self.certificates, certified=self.certified)
        return out

    @classmethod
    def from_arrays(cls, value: dict) -> "HorizonTable":
        certs = value.get("certificates")
        return cls(theta=np.asarray(value["theta"], dtype=float),
                   horizons=np.asarray(value["horizons"], dtype=float),
                   scale=np.asarray(value["scale"], dtype=float),
                   rows=np.asarray(value["rows"], dtype=np.int32),
                   row_start=np.asarray(value["row_start"], dtype=np.int64),
                   certificates=None if certs is None else np.asarray(certs, dtype=float),
                   certified=(None if certs is None
                              else np.asarray(value["certified"], dtype=np.int64)),
                   mirror=float(value.get("mirror", np.nan)),
                   grid=str(value.get("grid", "")))


def _table(raw_theta: np.ndarray, horizons: np.ndarray, rows: list,
           certs: list | None = None, mirror: float = float("nan"),
           grid: str = "") -> HorizonTable:
    th = raw_theta.copy()
    flip = th[:, -2] < 0
    th[flip] = -th[flip]
    scale = th.std(axis=0)
    scale = np.where(scale > 0, scale, 1.0)
    start = np.zeros(len(rows) + 1, dtype=np.int64)
    start[1:] = np.cumsum([len(r) for r in rows])
    flat = np.concatenate(rows).astype(np.int32) if rows else np.zeros(0, dtype=np.int32)
    coef = certified = None
    if certs is not None:
        n = th.shape[1]
        coef = np.zeros((len(certs), 1 + 2 * n))
        coef[:, 0] = -1.0                         # no certificate: never positive
        certified = np.zeros(len(certs), dtype=np.int64)
        for i, c in enumerate(certs):
            if c is not None:
                coef[i], certified[i] = c.coefficients, c.horizon
    return HorizonTable(theta=th / scale, horizons=np.asarray(horizons, dtype=float),
                        scale=scale, rows=flat, row_start=start, certificates=coef,
                        certified=certified, mirror=mirror, grid=grid)


def build_horizon_table(planner, samples: int = HORIZON_TABLE_SAMPLES, seed: int = 0,
                        progress: Callable[[int], None] | None = None, *,
                        certificates: bool = True) -> HorizonTable:
    r"""Seeded replans along minimum-time plans, and their minimum horizons.

    A chain of moves on ``planner``'s grid: from a random rest position, a minimum-time
    plan to a uniform random target in X'; at a uniform random step of it, a new uniform
    random target, and the plan from that state (a replan mid-move, as a run makes one when
    its target changes), and so on from the new plan. Each replan from a moving start whose
    plan is optimal is an entry: :math:`\theta = x_0 - x_d` and :math:`N^*`. A plan that
    ends at rest starts the next move from rest (not an entry: the reach table decides
    those). The searches begin at the table's own guesses once it has entries (they decide
    nothing: the horizons are each search's answers), so later entries cost fewer solves.
    With ``certificates``, each entry gets a Farkas certificate that its horizon
    :math:`N^* - 1` is infeasible (:func:`~flexbeam.outer.certificate.infeasibility_certificate`,
    seeded with the rows near-active in its plan), which the later searches use too.

    Parameters
    ----------
    planner : TimeOptimalPlanner
        Its hints are reset before and after.
    samples : int
        Entries (>= :data:`NEIGHBOURS`).
    seed : int
        Of :func:`numpy.random.default_rng`.
    progress : callable, optional
        Called with the number of entries made so far, after each.
    certificates : bool
        Whether to make the entries' certificates (one phase-1 LP each).
    """
    from .certificate import grid_fingerprint, infeasibility_certificate, mirror_map

    if int(samples) < NEIGHBOURS:
        raise ValueError(f"samples = {samples!r}: a horizon table needs >= {NEIGHBOURS}")
    samples = int(samples)
    g = planner.grid
    lo, hi = float(g.lower[-2]), float(g.upper[-2])
    rng = np.random.default_rng(seed)
    saved = planner.horizon_table
    planner.horizon_table = None
    planner.reset()
    theta = np.empty((samples, g.n))
    horizons = np.empty(samples)
    rows: list[np.ndarray] = []
    certs: list | None = [] if certificates else None
    sym = mirror_map(g)
    mirror = sym[0] if sym is not None else float("nan")
    fingerprint = grid_fingerprint(g) if certificates else ""
    made, refit = 0, 2 * NEIGHBOURS
    try:
        plan = planner.solve(g.rest_state(rng.uniform(lo, hi)), rng.uniform(lo, hi))
        while made < samples:
            if plan.steps < 2:
                plan = planner.solve(plan.x[-1], rng.uniform(lo, hi))
                continue
            x0 = plan.x[int(rng.integers(1, plan.steps))]
            target = float(rng.uniform(lo, hi))
            new = planner.solve(x0, target)
            if new.status != "optimal":        # unreachable from there: go on to the old target
                plan = planner.solve(x0, float(plan.target))
                continue
            theta[made] = x0 - g.rest_state(target)
            horizons[made] = new.steps
            hint = planner._active_hint         # the near-active rows of the plan's solve
            rows.append(np.zeros(0, dtype=np.int32) if hint is None else hint.astype(np.int32))
            if certs is not None:
                certs.append(infeasibility_certificate(planner, x0, g.rest_state(target),
                                                       new.steps - 1, rows[-1])
                             if new.steps > 1 else None)
            made += 1
            plan = new
            if made >= refit:                   # guesses from the entries so far
                planner.horizon_table = _table(theta[:made], horizons[:made], rows, certs,
                                               mirror, fingerprint)
                refit = 2 * made
            if progress is not None:
                progress(made)
    finally:
        planner.horizon_table = saved
        planner.reset()
    return _table(theta, horizons, rows, certs, mirror, fingerprint)


def horizon_table(planner, samples: int = HORIZON_TABLE_SAMPLES, seed: int = 0,
                  progress: bool | Callable[[int], None] | None = None) -> HorizonTable:
    """:func:`build_horizon_table`, remembered across processes
    (:func:`flexbeam.cache.cached_arrays`, keyed on the grid, the horizon limit, the size,
    the seed, DAQP's build (:func:`~flexbeam.cache.module_build`), scipy's version and the planner's code).

    ``progress``: a callable (as :func:`build_horizon_table`'s), False (none), or None: a
    progress bar on standard error while the table is made, when that is a terminal."""
    from pathlib import Path

    from ..cache import cached_arrays, distribution_version, module_build
    from . import certificate, timeoptimal

    g = planner.grid
    key = (g.Ad, g.Bd, g.E, g.F, g.H, g.lower, g.upper, float(g.budget), float(g.Ts),
           planner.max_horizon, int(samples), int(seed),
           module_build("daqp"), distribution_version("scipy"))

    def make() -> dict:
        if callable(progress) or progress is False:
            return build_horizon_table(planner, samples, seed,
                                       progress if callable(progress) else None).as_arrays()
        from tqdm import tqdm

        with tqdm(total=int(samples), desc="horizon table", unit="entry", leave=False,
                  disable=None) as bar:
            return build_horizon_table(planner, samples, seed,
                                       lambda made: bar.update(made - bar.n)).as_arrays()

    value = cached_arrays("horizon-table", key, (Path(__file__), Path(timeoptimal.__file__),
                                                 Path(certificate.__file__)),
                          make, memo=True)
    return HorizonTable.from_arrays(value)
