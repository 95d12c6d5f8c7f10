"""The explicit law (29) and its file: regions, flat arrays, save and load, design fingerprint."""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .timeoptimal import TimeOptimalPlanner

__all__ = ["Region", "ExplicitLaw", "FORMAT_VERSION", "LawFileError", "law_dependencies",
           "check_law_matches", "base_limits_hold", "BASE_INDEX"]

#: Version of the stored law file that :meth:`ExplicitLaw.save` writes; version 4 adds the
#: exact base rows (``base_start``, ``base_rows``) to version 3.
FORMAT_VERSION = 4

#: Versions :meth:`ExplicitLaw.load` reads (a version-3 law checks its region-wide ranges).
READ_VERSIONS = (3, 4)

#: Arrays of a law file, with their dtype kind ("i" integer, "f" float).
_FILE_ARRAYS = {"row_start": "i", "horizon": "i", "node_dim": "i", "node_left": "i",
                "node_right": "i", "leaf_items": "i", "A_rows": "f", "b": "f", "gain": "f",
                "offset": "f", "lower": "f", "upper": "f", "node_split": "f", "base_lo": "f",
                "base_hi": "f", "travel_lo": "f", "travel_hi": "f", "base_limits": "f",
                "budget": "f", "node_normal": "f"}

#: Arrays that version 4 adds: the exact base rows of each region (:class:`Region`).
_BASE_ARRAYS = {"base_start": "i", "base_rows": "f"}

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
    base_rows : ndarray or None
        The exact base positions of the region's plan, rows :math:`[c_{0j}, c_j^T]` with
        :math:`p_b(t_j) - p_{ed} = c_{0j} + c_j^T\theta` at every sub-step (the rows of the
        online problem)
        (:func:`~flexbeam.outer.mpqp.base_extremes`; rows that another row dominates over the
        whole region are left out). With them the limits are checked exactly at the point,
        :func:`base_limits_hold`; None (a version-3 file) checks the ranges above.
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
    base_rows: np.ndarray | None = None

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
        ``leaf_items`` (region indices sorted by horizon). The exact base rows:
        ``base_start[i]..base_start[i+1]`` index the rows ``base_rows`` (``p + 1`` each) of
        region ``i``; none for a region without them (:attr:`Region.base_rows` None).
        """
        from .search_tree import build_tree

        if self.tree is None:
            self.tree = build_tree(self)
        p = self.parameters
        starts = np.zeros(len(self.regions) + 1, dtype=np.int64)
        for i, r in enumerate(self.regions):
            starts[i + 1] = starts[i] + len(r.b)
        A = np.concatenate([r.A for r in self.regions]) if self.regions else np.zeros((0, p))
        b = np.concatenate([r.b for r in self.regions]) if self.regions else np.zeros(0)
        base = [np.zeros((0, p + 1)) if r.base_rows is None else np.asarray(r.base_rows, float)
                for r in self.regions]
        base_start = np.r_[0, np.cumsum([len(x) for x in base], dtype=np.int64)]
        return {
            "base_start": base_start.astype(np.int64),
            "base_rows": np.concatenate(base) if base else np.zeros((0, p + 1)),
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
                                          "node_normal", "base_rows"))
        ints = sum(f[k].size for k in ("row_start", "horizon", "node_dim", "node_left",
                                       "node_right", "leaf_items", "base_start"))
        return int(8 * doubles + 4 * ints)

    # --------------------------------------------------------------------------- storage
    def save(self, path: str | Path) -> Path:
        """Write a versioned ``.npz`` (arrays + JSON metadata)."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        f = self.flat()
        kinds = {**_FILE_ARRAYS, **_BASE_ARRAYS}
        f = {k: np.asarray(v, dtype=np.int64 if kinds[k] == "i" else np.float64)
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
                if version not in READ_VERSIONS:
                    bad(f"format_version = {version!r}: this flexbeam reads versions "
                        f"{', '.join(map(str, READ_VERSIONS))}; rebuild the law")
                kinds = dict(_FILE_ARRAYS, **(_BASE_ARRAYS if version >= 4 else {}))
                missing = sorted(set(kinds) - names)
                if missing:
                    bad(f"arrays missing: {', '.join(missing)}")
                arrays = {}
                for k, kind in kinds.items():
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
        kinds = {**_FILE_ARRAYS, **_BASE_ARRAYS}
        for k, v in a.items():
            if kinds[k] == "f" and k not in ("base_lo", "base_hi", "travel_lo",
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
        base = [None] * nreg
        if "base_start" in a:
            bs, br = a["base_start"], a["base_rows"]
            if br.ndim != 2 or br.shape[1] != p + 1:
                bad(f"base_rows: shape {br.shape} must be (rows, {p + 1})")
            if bs.shape != (nreg + 1,) or bs[0] != 0 or bs[-1] != len(br) \
                    or np.any(np.diff(bs) < 0):
                bad(f"base_start: must be {nreg + 1} offsets rising from 0 to the {len(br)} "
                    "rows of base_rows")
            base = [br[bs[i]:bs[i + 1]] if bs[i + 1] > bs[i] else None for i in range(nreg)]
        regions = [Region(A=a["A_rows"][rs[i]:rs[i + 1]], b=a["b"][rs[i]:rs[i + 1]],
                          f=a["gain"][i], g=float(a["offset"][i]), horizon=int(a["horizon"][i]),
                          active=tuple(actives[i]), base_lo=float(a["base_lo"][i]),
                          base_hi=float(a["base_hi"][i]), travel_lo=float(a["travel_lo"][i]),
                          travel_hi=float(a["travel_hi"][i]), base_rows=base[i])
                   for i in range(nreg)]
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
        from .search_tree import locate_python

        theta = np.array(x_r, dtype=float)
        theta[BASE_INDEX] -= target
        u, i = locate_python(self, theta)
        if i >= 0 and not base_limits_hold(self.regions[i], float(x_r[BASE_INDEX]), target,
                                           self.base_lower, self.base_upper, theta=theta):
            return 0.0, -1
        return u, i


def base_limits_hold(r: Region, p_b: float, target: float, lower: float, upper: float,
                     theta=None) -> bool:
    r"""Whether the region's plan from ``p_b`` to ``target`` keeps the base in [lower, upper].

    With the region's exact base rows and the parameter ``theta``
    (:math:`\theta = x_r - p_{ed}e_{p_b}`): every base position of the plan,
    :math:`p_{ed} + c_{0j} + c_j^T\theta`, lies in [lower, upper] (exact at the point).
    Otherwise the region-wide bounds: the highest (lowest) base position is at most (least)
    both ``target + base_hi`` and ``p_b + travel_hi`` (``target + base_lo``,
    ``p_b + travel_lo``), sufficient but not necessary."""
    if r.base_rows is not None and len(r.base_rows) and theta is not None:
        y = target + r.base_rows[:, 0] + r.base_rows[:, 1:] @ np.asarray(theta, float)
        return bool(np.all((lower <= y) & (y <= upper)))
    hi = min(target + r.base_hi, p_b + r.travel_hi)
    lo = max(target + r.base_lo, p_b + r.travel_lo)
    return lower <= lo and hi <= upper


