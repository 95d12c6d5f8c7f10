"""The fastest tuning of an industrial baseline (ZV, ZVD, jerk-limited) that keeps X on the nominal plant."""

from __future__ import annotations

import hashlib
import json
import time
from dataclasses import asdict, dataclass, replace
from functools import lru_cache
from pathlib import Path
from typing import Callable

import numpy as np

from ..cache import cache_folder as package_cache_folder
from ..config import CONSTRAINED_OUTPUTS, Config

__all__ = ["TUNABLE", "SCALE_RTOL", "SCALE_RATIO", "SETTLE_WINDOW", "FastestTuning",
           "largest_feasible_scale", "scaled_controller", "moves_of", "fastest_tuning",
           "fastest_tunings", "cache_folder", "chain_target"]

#: The baselines whose move limits are tuned (each a :class:`~.base.TrackingController`).
TUNABLE = ("zv", "zvd", "ruckig")
#: Relative width of the final bracket of the bisection: ``hi / lo <= 1 + SCALE_RTOL``.
SCALE_RTOL = 0.01
#: Ratio of the descending geometric grid that brackets the boundary before the bisection.
SCALE_RATIO = 2.0 ** -0.5
#: Smallest scale tried, relative to the largest (a move 32 times slower than the X bound).
SCALE_FLOOR = 1.0 / 32.0
#: Time (s) simulated after the reference has ended, for the ringing and the settling.
SETTLE_WINDOW = 1.0
#: Bump when the search or what it stores changes (old cache entries are then ignored).
CACHE_FORMAT = 2


@dataclass(frozen=True)
class FastestTuning:
    r"""The fastest time scaling of one baseline's move that keeps X on the nominal plant.

    Attributes
    ----------
    name : str
        The baseline (``"zv"``, ``"zvd"``, ``"ruckig"``).
    scale : float
        :math:`\lambda^*`, the largest feasible time scale found (1 = the limits as configured).
        0 when no scale down to ``SCALE_FLOOR`` of the upper one keeps X (``feasible`` False).
    feasible : bool
    upper_scale : float
        :math:`\lambda_{max}`, where the reference's own peak speed reaches X's base-velocity
        bound; the search never goes beyond it.
    infeasible_scale : float or None
        The bracket's upper end: the smallest scale seen to leave X (None when
        :math:`\lambda_{max}` keeps X).
    limits : dict
        ``vmax`` (m/s), ``amax`` (m/s^2) and, for the jerk-limited move, ``jmax`` (m/s^3) at
        :math:`\lambda^*`.
    move_time : float
        Duration (s) of the reference of the longest move at :math:`\lambda^*` (shaper included).
    settling_time : float or None
        Worst settling time (s, the 0.1 mm band of :data:`~flexbeam.analysis.metrics.SETTLING_BAND`)
        over the moves on the nominal run at :math:`\lambda^*`; None if a move does not settle
        within ``SETTLE_WINDOW`` after its reference.
    peaks : dict
        Largest ``|y| / bound`` over the moves at :math:`\lambda^*` of the tip deflection, its
        rate and the base velocity (1 = on the bound of X).
    limited_by : str
        The output that left X at ``infeasible_scale`` (``"reference speed"`` when the
        search stopped at :math:`\lambda_{max}`).
    moves : list of (float, float)
        The rest-to-rest moves (m) that each scale must keep inside X.
    evaluations : int
        Closed-loop runs of the chain by the search (0 when read from the cache).
    wall_time_s : float
        Time the search took (s) when it ran (the cached value when read from the cache).
    cached : bool
        Read from the cache instead of searched.
    """

    name: str
    scale: float
    feasible: bool
    upper_scale: float
    infeasible_scale: float | None
    limits: dict
    move_time: float
    settling_time: float | None
    peaks: dict
    limited_by: str
    moves: list
    evaluations: int
    wall_time_s: float
    cached: bool = False


def largest_feasible_scale(feasible: Callable[[float], bool], upper: float, *,
                           floor: float = SCALE_FLOOR, ratio: float = SCALE_RATIO,
                           rtol: float = SCALE_RTOL) -> tuple[float, float | None]:
    r"""The largest :math:`\lambda \le` ``upper`` with ``feasible(lambda)``, by a descending
    grid then a bisection.

    The grid :math:`\lambda_k = \text{upper}\cdot r^k` (``ratio`` r) is tried from the top down
    to ``floor * upper``; the first feasible :math:`\lambda_k` and the infeasible
    :math:`\lambda_{k-1}` above it bracket the boundary, which is then bisected (geometric
    midpoints) until :math:`hi/lo \le 1 + \text{rtol}`. Feasibility is assumed monotone only
    within one grid cell: a feasible island above an infeasible grid point is not seen.

    Returns
    -------
    (lo, hi) : lo the largest feasible scale found (0 if none), hi the smallest infeasible
        one (None when ``upper`` is feasible).
    """
    if not (upper > 0 and 0 < floor < 1 and 0 < ratio < 1 and rtol > 0):
        raise ValueError(f"upper = {upper!r}, floor = {floor!r}, ratio = {ratio!r}, rtol = "
                         f"{rtol!r}: need upper > 0, 0 < floor < 1, 0 < ratio < 1, rtol > 0")
    if feasible(upper):
        return upper, None
    hi = upper
    lo = upper * ratio
    while not feasible(lo):
        hi = lo
        lo *= ratio
        if lo < floor * upper * (1 - 1e-12):
            return 0.0, hi
    while hi / lo > 1 + rtol:
        mid = float(np.sqrt(lo * hi))
        if feasible(mid):
            lo = mid
        else:
            hi = mid
    return lo, hi


def scaled_controller(name: str, scale: float):
    r"""The baseline ``name`` with its move played ``scale`` times faster: the limits
    :math:`(\lambda v, \lambda^2 a, \lambda^3 j)` of the configured ones.

    A rest-to-rest trapezoid or jerk-limited profile with these limits is the configured one
    in time :math:`\lambda t` (same shape, duration divided by :math:`\lambda`); the shaper's
    impulses (fixed by mode 1) are not scaled.
    """
    from . import BASELINES

    if name not in TUNABLE:
        raise ValueError(f"baseline = {name!r}: must be one of {', '.join(TUNABLE)}")
    if not (np.isfinite(scale) and scale > 0):
        raise ValueError(f"scale = {scale!r}: must be a finite number > 0")
    c = BASELINES[name]()
    c.vmax = c.vmax * scale
    c.amax = c.amax * scale ** 2
    if hasattr(c, "jmax"):
        c.jmax = c.jmax * scale ** 3
    c.name = f"{name}_fastest"
    c.label = f"{c.label}, fastest in X (x{scale:.3g})"
    return c


def moves_of(target: Callable[[float], float], duration: float, dt: float,
             start: float = 0.0) -> list:
    """The moves ``(from, to)`` of ``target`` sampled every ``dt`` over ``duration`` s, from
    rest at ``start``, in order, up to the first move that repeats (one period of a square
    wave): a chain, each move starting where the one before ends."""
    moves, p = [], float(start)
    n = int(round(duration / dt))
    samples = getattr(target, "samples", None)
    if samples is not None:
        # the same values on one array (``samples`` has the target's arithmetic; ``k * dt``
        # is the same product for an int and for its float64): only the changes are visited
        qs = np.asarray(samples(np.arange(n) * dt), dtype=float)
        for k in np.flatnonzero(qs != np.r_[p, qs[:-1]]):
            q = float(qs[k])
            if (p, q) in moves:
                break
            moves.append((p, q))
            p = q
        return moves
    for k in range(n):
        q = float(target(k * dt))
        if q != p:
            if (p, q) in moves:
                break
            moves.append((p, q))
            p = q
    return moves


def cache_folder() -> Path | None:
    """Where searches are cached: the subfolder ``fastest`` of the package's cache
    (:func:`flexbeam.cache.cache_folder`: ``$FLEXBEAM_CACHE``, else ``~/.cache/flexbeam``);
    None when ``$FLEXBEAM_CACHE`` says ``off``."""
    root = package_cache_folder()
    return None if root is None else root / "fastest"


@lru_cache(maxsize=1)
def _code_digest() -> str:
    """SHA-256 of the package's Python files and the C runtime library it loads: a change of
    the plant, a baseline or the search invalidates the cache."""
    from ..runtime import _candidates

    here = Path(__file__).resolve().parents[1]
    h = hashlib.sha256()
    files = sorted(p for p in here.rglob("*") if p.suffix in (".py", ".so", ".dylib", ".dll"))
    lib = next((p for p in _candidates() if p.is_file()), None)
    for p in files + ([lib] if lib is not None and lib not in files else []):
        h.update(str(p.relative_to(here) if p.is_relative_to(here) else p).encode())
        h.update(p.read_bytes())
    return h.hexdigest()


def _key(cfg: Config, name: str, moves: list, rtol: float) -> str:
    text = repr((CACHE_FORMAT, _code_digest(), repr(replace(cfg, source="")), name,
                 [(float(a), float(b)) for a, b in moves], rtol, SCALE_RATIO, SCALE_FLOOR,
                 SETTLE_WINDOW))
    return hashlib.sha256(text.encode()).hexdigest()


def chain_target(goals, ends) -> Callable[[float], float]:
    """The target that holds ``goals[i]`` until ``ends[i]`` (s; rising) and the last goal
    after the last end: ``goals[min(searchsorted(ends, t, "right"), len(goals) - 1)]``.
    ``.samples(t)`` is the same on an array of times (one ``searchsorted`` over the array:
    the same comparisons, so the same index and value for every sample) and ``.positions``
    is ``tuple(goals)``."""
    goals = np.array(goals, dtype=float)
    ends = np.array(ends, dtype=float)
    last = len(goals) - 1
    values = goals.tolist()

    def target(t: float) -> float:
        return values[min(int(np.searchsorted(ends, t, side="right")), last)]

    def samples(t) -> np.ndarray:
        i = np.searchsorted(ends, np.asarray(t, dtype=float), side="right")
        return goals[np.minimum(i, last)]

    target.samples = samples
    target.positions = tuple(values)
    return target


def _nominal_run(cfg: Config, design, controller, moves: list) -> list:
    """The chain of ``moves`` on the configured truth plant, no disturbance, noise seed 0:
    from rest at the first move's start, each target held for its reference's duration plus
    :data:`SETTLE_WINDOW`; each move's metrics (:func:`~flexbeam.analysis.metrics.move_metrics`)
    with its reference's duration ``move_time``."""
    from ..analysis.metrics import move_metrics
    from ..simulation.disturbance import parse_disturbance
    from ..simulation.run import simulate_baseline
    from ..simulation.truth import truth_model
    from .base import Context

    dt = 1.0 / design.sample_rate
    x0 = np.zeros(truth_model(cfg).n_states)
    x0[-2] = moves[0][0]
    controller.start(Context(cfg=cfg, design=design, dt=dt), x0)
    T = [float(controller.profile(a, b, 0.0).duration) for a, b in moves]
    ends = np.cumsum([tk + SETTLE_WINDOW for tk in T])
    target = chain_target([b for _, b in moves], ends)
    r = simulate_baseline(cfg, controller, duration=float(ends[-1]), target=target,
                          disturbance=parse_disturbance("none", cfg.disturbance_bound),
                          x0=x0, design=design)
    bounds = np.r_[0, np.searchsorted(r.t, ends[:-1] - 1e-12), len(r.t)]
    out = []
    for i, tk in enumerate(T):
        m = move_metrics(r.t, r.log, int(bounds[i]), int(bounds[i + 1]), cfg)
        m["move_time"] = tk
        out.append(m)
    return out


def fastest_tuning(cfg: Config, name: str, moves: list, *, design=None,
                   rtol: float = SCALE_RTOL, cache: bool = True,
                   cache_dir: str | Path | None = None) -> FastestTuning:
    r"""The fastest time scale :math:`\lambda^*` of baseline ``name``'s limits
    (:func:`scaled_controller`) for which the chain of ``moves`` stays inside X on the
    nominal plant.

    The nominal plant is the configuration's truth plant as ``flexbeam compare`` runs it
    (``[simulation]``: its modes, friction, sensors), without disturbance, noise seed 0. The
    run starts at rest at the first move's ``from``; each target ``to`` is held for its
    reference's duration plus :data:`SETTLE_WINDOW` (:func:`moves_of` gives the chain of a
    target); a scale is feasible when no sample of the four constrained outputs leaves X
    (``[constraints]``). The search is
    :func:`largest_feasible_scale` below :math:`\lambda_{max} = \min|\text{base velocity
    bound}| / v_{max}`, the scale at which the reference's own speed reaches X.

    Results are cached in :func:`cache_folder` (or ``cache_dir``) under the SHA-256 of the
    configuration's values (not its path), the baseline, the moves, the search settings and
    the code (every Python file of the package and the C runtime library); an unreadable
    entry is searched again, an unwritable folder only skips the caching.

    Parameters
    ----------
    cfg : Config
        The plant, X and the sensors; the baselines' limits are their classes'.
    name : str
        One of :data:`TUNABLE`.
    moves : list of (float, float)
        A chain of rest-to-rest moves (m), e.g. :func:`moves_of` of a target.
    design : InnerDesign, optional
        ``design_inner(cfg)`` (the default), passed to save its computation; the baselines use
        its sample rate and mode 1. It is not part of the cache key: pass no other design.
    rtol : float
        Relative width of the final bracket.
    cache : bool
        Read and write the cache.
    cache_dir : str or Path, optional
        The cache folder instead of :func:`cache_folder`.

    Raises
    ------
    ValueError
        For a name not in :data:`TUNABLE` or an empty or non-finite move list.
    """
    from ..inner.design import design_inner

    if name not in TUNABLE:
        raise ValueError(f"baseline = {name!r}: must be one of {', '.join(TUNABLE)}")
    moves = [(float(a), float(b)) for a, b in moves]
    if (not moves or not all(np.isfinite(a) and np.isfinite(b) and a != b for a, b in moves)
            or any(moves[i][1] != moves[i + 1][0] for i in range(len(moves) - 1))):
        raise ValueError(f"moves = {moves!r}: must be a non-empty chain of (from, to) positions "
                         "(m), finite, from != to, each move starting where the one before "
                         "ends")
    folder = Path(cache_dir) if cache_dir is not None else cache_folder()
    if folder is None:
        cache = False
    path = None if folder is None else folder / f"{_key(cfg, name, moves, rtol)}.json"
    if cache:
        try:
            d = json.loads(path.read_text())
            d["moves"] = [tuple(m) for m in d["moves"]]
            return FastestTuning(**{**d, "evaluations": 0, "cached": True})
        except (OSError, ValueError, TypeError, KeyError):
            pass
    t0 = time.perf_counter()
    design = design or design_inner(cfg)
    X = cfg.constraints.state
    vlo, vhi = X.bounds("base_velocity")
    base = scaled_controller(name, 1.0)
    upper = min(abs(vlo), abs(vhi)) / base.vmax
    runs: dict = {}

    def evaluate(scale: float) -> list:
        if scale not in runs:
            runs[scale] = _nominal_run(cfg, design, scaled_controller(name, scale), moves)
        return runs[scale]

    def feasible(scale: float) -> bool:
        return not any(sum(m["violations"].values()) for m in evaluate(scale))

    lo, hi = largest_feasible_scale(feasible, upper, rtol=rtol)
    if hi is None:
        limited_by = "reference speed"
    else:
        bad = next(m for m in runs[hi] if sum(m["violations"].values()))
        limited_by = max(CONSTRAINED_OUTPUTS, key=lambda k: bad["violations"][k])
    if lo > 0:
        c = scaled_controller(name, lo)
        limits = {"vmax": c.vmax, "amax": c.amax}
        if hasattr(c, "jmax"):
            limits["jmax"] = c.jmax
        ms = runs[lo]
        settle = [m["settling_time"] for m in ms]
        peaks = {}
        for k in CONSTRAINED_OUTPUTS:
            blo, bhi = X.bounds(k)
            key = {"tip_deflection": "peak_tip_deflection",
                   "tip_deflection_rate": "peak_tip_deflection_rate",
                   "base_velocity": "peak_base_velocity"}.get(k)
            if key is not None:
                peaks[k] = max(m[key] for m in ms) / min(abs(blo), abs(bhi))
        result = dict(scale=lo, feasible=True, limits=limits,
                      move_time=max(m["move_time"] for m in ms),
                      settling_time=None if any(s is None for s in settle) else max(settle),
                      peaks=peaks)
    else:
        result = dict(scale=0.0, feasible=False, limits={}, move_time=float("nan"),
                      settling_time=None, peaks={})
    out = FastestTuning(name=name, upper_scale=upper, infeasible_scale=hi,
                        limited_by=limited_by, moves=moves,
                        evaluations=len(runs),
                        wall_time_s=time.perf_counter() - t0, **result)
    if cache:
        try:
            from ..files import atomic_write

            folder.mkdir(parents=True, exist_ok=True)
            with atomic_write(path) as fh:
                fh.write(json.dumps({k: v for k, v in asdict(out).items() if k != "cached"}))
        except OSError:
            pass                                    # no cache: the next compare searches again
    return out


def fastest_tunings(cfg: Config, moves: list, *, names=TUNABLE, design=None,
                    rtol: float = SCALE_RTOL, cache: bool = True,
                    cache_dir: str | Path | None = None) -> dict:
    """:func:`fastest_tuning` of each baseline in ``names`` (default :data:`TUNABLE`), with one
    design: name -> :class:`FastestTuning`."""
    from ..inner.design import design_inner

    design = design or design_inner(cfg)
    return {n: fastest_tuning(cfg, n, moves, design=design, rtol=rtol, cache=cache,
                              cache_dir=cache_dir) for n in names}
