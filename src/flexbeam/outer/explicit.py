"""The explicit law (29): minimum-time u_r as a piecewise-affine function, by multi-parametric QP."""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .timeoptimal import TimeOptimalPlanner

__all__ = ["Region", "ExplicitLaw", "build_explicit_law", "FORMAT_VERSION", "locate_python",
           "LawFileError", "law_dependencies", "check_law_matches", "plan_tails"]

#: Version of the stored law file; :meth:`ExplicitLaw.load` refuses other versions.
FORMAT_VERSION = 3

#: Arrays of a law file, with their dtype kind ("i" integer, "f" float).
_FILE_ARRAYS = {"row_start": "i", "horizon": "i", "node_dim": "i", "node_left": "i",
                "node_right": "i", "leaf_items": "i", "A_rows": "f", "b": "f", "gain": "f",
                "offset": "f", "lower": "f", "upper": "f", "node_split": "f", "base_lo": "f",
                "base_hi": "f", "travel_lo": "f", "travel_hi": "f", "base_limits": "f",
                "budget": "f", "node_normal": "f"}

#: Largest law a file may declare (regions, rows, nodes): beyond, the file is refused unread.
_MAX_ENTRIES = 10_000_000


class LawFileError(ValueError):
    """A law file that cannot be used: unreadable, corrupt, inconsistent, or built for
    another design. The message names the file, the item and the violated condition."""


def _digest(arrays: dict) -> str:
    import hashlib

    h = hashlib.sha256()
    for k in sorted(arrays):
        a = np.ascontiguousarray(arrays[k])
        h.update(k.encode() + b"\0" + a.dtype.str.encode() + b"\0"
                 + repr(a.shape).encode() + b"\0" + a.tobytes())
    return h.hexdigest()


def law_dependencies(planner: TimeOptimalPlanner) -> dict:
    """What a law built with ``planner`` depends on: the grid :math:`T_s`, the budget, the
    bounds of X' (raw and tightened), and digests of the reference model's matrices and the
    planner's settings. :func:`check_law_matches` compares a law's copy with a planner's."""
    g = planner.grid
    return {"sample_period": float(g.Ts), "budget": float(g.budget),
            "lower": [float(v) for v in g.lower], "upper": [float(v) for v in g.upper],
            "raw_lower": [float(v) for v in g.raw_lower],
            "raw_upper": [float(v) for v in g.raw_upper],
            "reference_model": _digest({"Ad": g.Ad, "Bd": g.Bd, "E": g.E, "F": g.F, "H": g.H}),
            "max_horizon": int(planner.max_horizon),
            "force_constant": (None if planner.force_constant is None
                               else float(planner.force_constant)),
            "viscous_friction": float(planner.viscous_friction)}


def check_law_matches(law: "ExplicitLaw", planner: TimeOptimalPlanner, source: str = "law"
                      ) -> None:
    """Refuse a law built for another design: every item of :func:`law_dependencies` must be
    equal (floats to 1e-12 relative).

    Raises
    ------
    LawFileError
        Naming the first item that differs, with both values.
    """
    want = law_dependencies(planner)
    have = law.meta.get("depends_on")
    if not isinstance(have, dict):
        raise LawFileError(f"{source}: the law records no design fingerprint (depends_on); "
                           "rebuild it with `flexbeam explicit build`")
    for k, v in want.items():
        h = have.get(k)
        same = h == v
        if not same and isinstance(v, (float, list)) and h is not None:
            try:
                same = bool(np.allclose(np.asarray(h, float), np.asarray(v, float),
                                        rtol=1e-12, atol=0.0))
            except (TypeError, ValueError):
                same = False
        if not same:
            raise LawFileError(f"{source}: built for another design: {k} = {h!r} in the law, "
                               f"{v!r} for this config; rebuild the law for this config")

_TOL = 1e-9

#: Index of the base position in the state (and in the parameter): the translated coordinate.
BASE_INDEX = 2

#: Base-position bounds of the relaxed problem (the limits are checked per region instead).
_FREE = 1e6


@dataclass(frozen=True)
class Region:
    r"""One critical region of the horizon-``N`` multi-parametric QP.

    The parameter is the reference state relative to the target,
    :math:`\theta = x_r - p_{ed}e_{p_b}` (A has no :math:`p_b` column, so (29) depends on
    :math:`p_b` and :math:`p_{ed}` only through :math:`p_b - p_{ed}`, except for the base-position
    limits). On the polytope :math:`\{\theta : A\theta \le b\}` the optimal active set of
    the problem without base-position rows is ``active`` and the first input of the
    least-effort ``N``-step plan is affine:

    .. math:: u_r^*(\theta) = f^T\theta + g

    Over the region, the plan's base position relative to the target stays within
    ``[base_lo, base_hi]`` (from the region's vertices: it is affine in :math:`\theta`), so the
    region's plan respects the base-position limits of X' for every target with
    :math:`p_{min} \le p_{ed} + \text{base\_lo}` and :math:`p_{ed} + \text{base\_hi} \le p_{max}`.

    Attributes
    ----------
    A, b : ndarray
        H-representation, rows normalised to unit norm, redundant rows removed.
    f : ndarray
        Gain of the first input.
    g : float
        Offset of the first input.
    horizon : int
        ``N``: the number of steps of the plan (its minimum time is ``N T``).
    active : tuple of int
        Indices of the active inequality rows (for identification).
    base_lo, base_hi : float
        Range of :math:`p_b - p_{ed}` along the region's plans.
    travel_lo, travel_hi : float
        Range of :math:`p_b(t) - p_b(0)` along the region's plans (a second bound, tighter for
        states far from the target: the limits hold if either bound says so).
    """

    A: np.ndarray
    b: np.ndarray
    f: np.ndarray
    g: float
    horizon: int
    active: tuple[int, ...]
    box_lo: np.ndarray | None = None
    box_hi: np.ndarray | None = None
    base_lo: float = -np.inf
    base_hi: float = np.inf
    travel_lo: float = -np.inf
    travel_hi: float = np.inf

    def contains(self, theta, tol: float = _TOL) -> bool:
        return bool(np.all(self.A @ theta <= self.b + tol))


@dataclass
class ExplicitLaw:
    r"""A piecewise-affine explicit law :math:`u_r = f_i^T\theta + g_i` on regions :math:`i`,
    :math:`\theta = x_r - p_{ed}e_{p_b}` (:class:`Region`).

    Point location picks, among the regions containing :math:`\theta`, one of the smallest
    horizon (the minimum-time one); a search tree over the regions' hyperplanes narrows the
    candidates (:attr:`tree`).

    Attributes
    ----------
    regions : list of Region
    lower, upper : ndarray
        The parameter box the law was built on (X' in relative coordinates).
    base_lower, base_upper : float
        The base-position limits of X' (tightened by the inter-sample margin).
    sample_period : float
        Grid of the law (= the outer period T).
    budget : float
        :math:`|u_r|` limit it was built with.
    build_time_s : float
    meta : dict
        Provenance (config source, sample counts, coverage).
    """

    regions: list[Region]
    lower: np.ndarray
    upper: np.ndarray
    sample_period: float
    budget: float
    base_lower: float = -np.inf
    base_upper: float = np.inf
    build_time_s: float = 0.0
    meta: dict = field(default_factory=dict)
    tree: dict | None = None

    @property
    def parameters(self) -> int:
        return len(self.lower)

    # ------------------------------------------------------------------------ flat arrays
    def flat(self) -> dict[str, np.ndarray]:
        """The law as flat arrays, the layout the C point location reads.

        ``row_start[i]..row_start[i+1]`` index the rows ``A_rows``/``b`` of region ``i``;
        ``gain`` is ``(regions, p)``, ``offset``/``horizon`` per region. The tree arrays:
        ``node_dim`` (-1 for a leaf), ``node_split``, ``node_left``, ``node_right`` (child node
        indices, or for a leaf ``node_left`` = start and ``node_right`` = end in ``leaf_items``),
        ``leaf_items`` (region indices sorted by horizon).
        """
        if self.tree is None:
            self.tree = _build_tree(self)
        p = self.parameters
        starts = np.zeros(len(self.regions) + 1, dtype=np.int64)
        for i, r in enumerate(self.regions):
            starts[i + 1] = starts[i] + len(r.b)
        A = np.concatenate([r.A for r in self.regions]) if self.regions else np.zeros((0, p))
        b = np.concatenate([r.b for r in self.regions]) if self.regions else np.zeros(0)
        return {
            "row_start": starts, "A_rows": A, "b": b,
            "gain": np.array([r.f for r in self.regions]).reshape(-1, p),
            "offset": np.array([r.g for r in self.regions]),
            "base_lo": np.array([r.base_lo for r in self.regions]),
            "base_hi": np.array([r.base_hi for r in self.regions]),
            "travel_lo": np.array([r.travel_lo for r in self.regions]),
            "travel_hi": np.array([r.travel_hi for r in self.regions]),
            "base_limits": np.array([self.base_lower, self.base_upper]),
            "horizon": np.array([r.horizon for r in self.regions], dtype=np.int64),
            "lower": self.lower, "upper": self.upper, "budget": np.array([self.budget]),
            **self.tree,
        }

    def storage_bytes(self) -> int:
        """Bytes of the arrays that an embedded target stores (doubles and 32-bit indices)."""
        f = self.flat()
        doubles = sum(f[k].size for k in ("A_rows", "b", "gain", "offset", "lower", "upper",
                                          "node_split", "base_lo", "base_hi", "travel_lo",
                                          "travel_hi", "base_limits", "budget",
                                          "node_normal"))
        ints = sum(f[k].size for k in ("row_start", "horizon", "node_dim", "node_left",
                                       "node_right", "leaf_items"))
        return int(8 * doubles + 4 * ints)

    # --------------------------------------------------------------------------- storage
    def save(self, path: str | Path) -> Path:
        """Write a versioned ``.npz`` (arrays + JSON metadata)."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        f = self.flat()
        f = {k: np.asarray(v, dtype=np.int64 if _FILE_ARRAYS[k] == "i" else np.float64)
             for k, v in f.items()}
        meta = dict(self.meta, format_version=FORMAT_VERSION, sample_period=self.sample_period,
                    budget=self.budget, build_time_s=self.build_time_s,
                    actives=[list(r.active) for r in self.regions], content_sha256=_digest(f))
        from ..files import atomic_write

        with atomic_write(path, "wb") as fh:
            np.savez_compressed(fh, meta=np.frombuffer(json.dumps(meta).encode(), dtype=np.uint8),
                                **f)
        return path

    @classmethod
    def from_bytes(cls, data: bytes, source: str = "<law bytes>") -> "ExplicitLaw":
        """:meth:`load` from the bytes of a law file (a campaign ships them to its workers)."""
        import io

        return cls.load(io.BytesIO(data), source=source)

    @classmethod
    def load(cls, path, source: str | None = None) -> "ExplicitLaw":
        """Read a law written by :meth:`save` and check it completely: the format version
        (an integer), the content digest (any corrupted byte is refused), every array's
        dtype, size and finiteness, the row offsets, the tree (children after their parent,
        split dimensions in range, leaf ranges, region indices), the metadata; and the C
        runtime's own check (``flexbeam_pwa_check``) of the same arrays.

        Raises
        ------
        LawFileError
            Naming the file, the item and the violated condition.
        """
        name = source or str(path)

        def bad(what):
            raise LawFileError(f"{name}: {what}")

        try:
            with np.load(path, allow_pickle=False) as d:
                names = set(d.files)
                if "meta" not in names:
                    bad("not an explicit-law file (no meta)")
                meta = json.loads(bytes(d["meta"]).decode())
                if not isinstance(meta, dict):
                    bad("meta is not a JSON object")
                version = meta.get("format_version")
                if isinstance(version, bool) or not isinstance(version, int):
                    bad(f"format_version = {version!r}: must be an integer")
                if version != FORMAT_VERSION:
                    bad(f"format_version = {version!r}: this flexbeam reads version "
                        f"{FORMAT_VERSION}; rebuild the law")
                missing = sorted(set(_FILE_ARRAYS) - names)
                if missing:
                    bad(f"arrays missing: {', '.join(missing)}")
                arrays = {}
                for k, kind in _FILE_ARRAYS.items():
                    a = d[k]
                    if a.size > _MAX_ENTRIES:
                        bad(f"{k} has {a.size} entries: more than {_MAX_ENTRIES}")
                    if a.dtype.kind != kind and not (kind == "i" and a.dtype.kind == "u"):
                        bad(f"{k}: dtype {a.dtype} must be {'integer' if kind == 'i' else 'float'}")
                    arrays[k] = np.asarray(a, dtype=np.int64 if kind == "i" else np.float64)
        except LawFileError:
            raise
        except Exception as exc:
            # only reading and parsing happen in this block, and a corrupted file reaches
            # many parsers (zip, zlib, the .npy header through ast: SyntaxError, TokenError,
            # NotImplementedError; a corrupted shape: MemoryError): each is "not readable"
            raise LawFileError(f"{name}: not an explicit-law file ({exc})") from None
        if meta.get("content_sha256") != _digest(arrays):
            bad("content digest mismatch: the file is corrupt or was edited")
        law = cls._from_arrays(arrays, meta, bad)
        from ..runtime import PwaLaw

        try:
            PwaLaw(law.flat())
        except ValueError as exc:
            bad(str(exc))
        return law

    @classmethod
    def _from_arrays(cls, a: dict, meta: dict, bad) -> "ExplicitLaw":
        """The law of checked arrays; ``bad(message)`` raises."""
        lower, upper = a["lower"], a["upper"]
        p = lower.size
        if lower.ndim != 1 or not 1 <= p <= 42 or upper.shape != lower.shape:
            bad(f"lower/upper: shapes {lower.shape}, {upper.shape}: must be equal, 1..42 entries")
        for k, v in a.items():
            if _FILE_ARRAYS[k] == "f" and k not in ("base_lo", "base_hi", "travel_lo",
                                                     "travel_hi") and not np.all(np.isfinite(v)):
                bad(f"{k}: holds a non-finite value")
            if k in ("base_lo", "base_hi", "travel_lo", "travel_hi") and np.any(np.isnan(v)):
                bad(f"{k}: holds NaN")
        if not np.all(lower < upper):
            bad("lower < upper fails for some parameter")
        rs = a["row_start"]
        if rs.ndim != 1 or rs.size < 1:
            bad("row_start: must be a non-empty vector")
        nreg = rs.size - 1
        nrow = a["b"].size
        if rs[0] != 0 or rs[-1] != nrow or np.any(np.diff(rs) < 0):
            bad(f"row_start: must rise from 0 to the {nrow} rows of b")
        shapes = {"A_rows": (nrow, p), "b": (nrow,), "gain": (nreg, p), "offset": (nreg,),
                  "horizon": (nreg,), "base_lo": (nreg,), "base_hi": (nreg,),
                  "travel_lo": (nreg,), "travel_hi": (nreg,), "base_limits": (2,),
                  "budget": (1,)}
        for k, shp in shapes.items():
            if a[k].shape != shp:
                bad(f"{k}: shape {a[k].shape} must be {shp}")
        nd = a["node_dim"]
        nodes = nd.size
        for k in ("node_split", "node_left", "node_right"):
            if a[k].shape != (nodes,):
                bad(f"{k}: shape {a[k].shape} must be ({nodes},) like node_dim")
        if a["node_normal"].shape != (nodes, p):
            bad(f"node_normal: shape {a['node_normal'].shape} must be ({nodes}, {p})")
        if nodes < 1:
            bad("node_dim: the tree has no node")
        idx = np.arange(nodes)
        leaf = nd < 0
        L, R, items = a["node_left"], a["node_right"], a["leaf_items"]
        if np.any(nd[leaf] != -1) or np.any(nd[~leaf] != 0):
            bad("node_dim: entries must be -1 (leaf) or 0 (a node with a hyperplane)")
        if np.any((L[~leaf] <= idx[~leaf]) | (R[~leaf] <= idx[~leaf])
                  | (L[~leaf] >= nodes) | (R[~leaf] >= nodes)):
            bad("node_left/node_right: a child index is out of range or not after its parent "
                "(a cycle)")
        if np.any((L[leaf] < 0) | (L[leaf] > R[leaf]) | (R[leaf] > items.size)):
            bad("node_left/node_right: a leaf's range lies outside leaf_items")
        if items.size and (items.min() < 0 or items.max() >= nreg):
            bad(f"leaf_items: region indices must lie in 0..{nreg - 1}")
        if np.any(a["horizon"] < 0):
            bad("horizon: must be >= 0")
        budget = float(a["budget"][0])
        for k in ("sample_period", "budget", "build_time_s"):
            v = meta.get(k)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not np.isfinite(v) \
                    or v < 0 or (k != "build_time_s" and v == 0):
                bad(f"meta {k} = {v!r}: must be a finite number > 0")
        if float(meta["budget"]) != budget:
            bad(f"meta budget {meta['budget']!r} differs from the budget array {budget!r}")
        actives = meta.get("actives")
        if not isinstance(actives, list) or len(actives) != nreg or not all(
                isinstance(x, list) and all(isinstance(i, int) and not isinstance(i, bool)
                                            for i in x) for x in actives):
            bad(f"meta actives: must be {nreg} lists of integers")
        lo_b, hi_b = (float(v) for v in a["base_limits"])
        if not lo_b < hi_b:
            bad(f"base_limits = [{lo_b}, {hi_b}]: must be [min, max] with min < max")
        regions = [Region(A=a["A_rows"][rs[i]:rs[i + 1]], b=a["b"][rs[i]:rs[i + 1]],
                          f=a["gain"][i], g=float(a["offset"][i]), horizon=int(a["horizon"][i]),
                          active=tuple(actives[i]), base_lo=float(a["base_lo"][i]),
                          base_hi=float(a["base_hi"][i]), travel_lo=float(a["travel_lo"][i]),
                          travel_hi=float(a["travel_hi"][i])) for i in range(nreg)]
        tree = {k: a[k] for k in ("node_dim", "node_split", "node_left", "node_right",
                                  "leaf_items", "node_normal")}
        return cls(regions=regions, lower=lower, upper=upper,
                   sample_period=float(meta["sample_period"]), budget=budget,
                   base_lower=lo_b, base_upper=hi_b, build_time_s=float(meta["build_time_s"]),
                   meta=meta, tree=tree)

    def evaluate(self, x_r, target: float) -> tuple[float, int]:
        """(31): ``(u_r, region)`` for the reference state ``x_r`` and target ``p_ed``;
        region -1 outside the partition or where the region's plan would leave the
        base-position limits for this target."""
        theta = np.array(x_r, dtype=float)
        theta[BASE_INDEX] -= target
        u, i = locate_python(self, theta)
        if i >= 0 and not base_limits_hold(self.regions[i], float(x_r[BASE_INDEX]), target,
                                           self.base_lower, self.base_upper):
            return 0.0, -1
        return u, i


def base_limits_hold(r: Region, p_b: float, target: float, lower: float, upper: float) -> bool:
    """Whether the region's plan from ``p_b`` to ``target`` keeps the base in [lower, upper]:
    the highest (lowest) base position is at most (least) both ``target + base_hi`` and
    ``p_b + travel_hi`` (``target + base_lo``, ``p_b + travel_lo``)."""
    hi = min(target + r.base_hi, p_b + r.travel_hi)
    lo = max(target + r.base_lo, p_b + r.travel_lo)
    return lower <= lo and hi <= upper


# -------------------------------------------------------------------------------- tree
def _build_tree(law: ExplicitLaw) -> dict:
    """The point-location structure of ``law``: the search tree over the regions' hyperplanes
    of :func:`flexbeam.outer.search_tree.build_search_tree`."""
    from .search_tree import build_search_tree

    return build_search_tree(law.regions, np.asarray(law.lower, float),
                             np.asarray(law.upper, float))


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


def locate_python(law: ExplicitLaw, theta: np.ndarray) -> tuple[float, int]:
    """Reference point location (the C runtime does the same walk)."""
    if not np.all(np.isfinite(theta)):
        return 0.0, -1
    if np.any(theta < law.lower - _TOL) or np.any(theta > law.upper + _TOL):
        return 0.0, -1
    if law.tree is None:
        law.tree = _build_tree(law)
    t = law.tree
    if not law.regions:
        return 0.0, -1
    k = 0
    while t["node_dim"][k] >= 0:
        side = float(np.dot(t["node_normal"][k], theta))
        k = t["node_left"][k] if side <= t["node_split"][k] else t["node_right"][k]
    for i in t["leaf_items"][t["node_left"][k]:t["node_right"][k]]:
        r = law.regions[i]
        if np.all(r.A @ theta <= r.b + _TOL):
            return float(r.f @ theta + r.g), int(i)
    return 0.0, -1


# ------------------------------------------------------------------------------ builder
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


def _relaxed_planner(planner: TimeOptimalPlanner) -> TimeOptimalPlanner:
    """The same problem without base-position limits (the law checks them per region)."""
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
    (:math:`u_j = f_j^T\theta + g_j`), recomputed from the region's horizon and active set.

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
    relaxed = _relaxed_planner(planner)
    rows: dict = {}
    out = []
    for i, r in enumerate(law.regions):
        N = r.horizon
        if N < 1:
            out.append(np.zeros((0, law.parameters + 1)))
            continue
        if N not in rows:
            rows[N] = _parametric_rows(relaxed, N)
        G, w, S, E, F, _, _ = rows[N]
        pm = _plan_map(G, w, S, E, F, list(r.active))
        U = None if pm is None else pm[0]
        scale = 1.0 + float(np.max(np.abs(r.f))) + abs(r.g)
        if U is None or not (np.max(np.abs(U[0, 1:] - r.f)) <= 1e-9 * scale
                             and abs(U[0, 0] - r.g) <= 1e-9 * scale):
            raise LawFileError(f"region {i} (horizon {N}): its active set does not reproduce "
                               "its gain for this planner; rebuild the law")
        out.append(U[1:])
    return out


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
    H = g.H
    if H.shape[0] != H.shape[1]:
        raise ValueError(f"the explicit law needs a one-mode reference model (the four "
                         f"constrained outputs fix the state); this one has {n} states")
    relaxed = _relaxed_planner(planner)
    # parameter box: the state box implied by X' (H is invertible for one mode), relative p_b
    Hinv = np.linalg.inv(H)
    span = g.upper[BASE_INDEX] - g.lower[BASE_INDEX]
    box_lo, box_hi = g.lower.copy(), g.upper.copy()
    box_lo[BASE_INDEX], box_hi[BASE_INDEX] = -span, span
    xs = _box_vertices(box_lo, box_hi) @ Hinv.T
    lower, upper = xs.min(axis=0), xs.max(axis=0)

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
        ub = verts @ U[:, 1:].T + U[:, 0]                       # (vertices, N)
        yb = ub @ Rb.T + verts @ Ob.T                           # (vertices, base rows)
        e0 = verts[:, BASE_INDEX]
        travel = yb - e0[:, None]                                # p_b(t) - p_b(0)
        regions.append(Region(A=A, b=b, f=f, g=g0, horizon=N, active=active, box_lo=blo,
                              box_hi=bhi, base_lo=float(min(yb.min(), e0.min())),
                              base_hi=float(max(yb.max(), e0.max())),
                              travel_lo=float(min(travel.min(), 0.0)),
                              travel_hi=float(max(travel.max(), 0.0))))
        by_key[key] = len(regions) - 1
        bar.set_postfix(regions=len(regions))
    bar.close()
    law = ExplicitLaw(regions=regions, lower=lower, upper=upper, sample_period=g.Ts,
                      budget=g.budget, base_lower=float(g.lower[BASE_INDEX]),
                      base_upper=float(g.upper[BASE_INDEX]),
                      build_time_s=time.perf_counter() - t0,
                      meta=dict(meta or {}, **stats, depends_on=law_dependencies(planner)))
    law.tree = _build_tree(law)
    return law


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
