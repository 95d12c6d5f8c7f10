"""Campaign results: the table (CSV), the summary (JSON), histograms and scatter plots, an HTML page."""

from __future__ import annotations

import csv
import gc
import heapq
import html
import json
from itertools import islice
from pathlib import Path

import numpy as np

__all__ = ["summarise", "degradation", "write_table", "read_table", "write_report", "WORST_CASES",
           "LEVEL_BINS", "memory_line", "place_legend", "legend_loc", "points_grid",
           "LEGEND_GRID", "LEGEND_LOCATIONS", "SCATTER_CHUNK", "READ_KEYS", "SELECT_HOLD",
           "SELECT_BINS"]

#: Worst cases listed in the summary, per controller.
WORST_CASES = 5


def _fmt(v) -> str:
    if v is None:
        return ""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return repr(v)                 # round-trips exactly
    return str(v)


def write_table(rows: list[dict], path: Path) -> Path:
    """One row per case and controller, floats written to round-trip exactly."""
    from ..files import atomic_write

    if not rows:
        raise ValueError(f"{path}: no rows to write")
    keys = list(rows[0])
    with atomic_write(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(keys)
        for r in rows:
            w.writerow([_fmt(r[k]) for k in keys])
    return path


def read_table(path: Path) -> list[dict]:
    """The rows of :func:`write_table` back, with numbers and booleans parsed."""
    def parse(v: str):
        if v == "":
            return None
        if v in ("true", "false"):
            return v == "true"
        try:
            return int(v)
        except ValueError:
            pass
        try:
            return float(v)
        except ValueError:
            return v

    with open(path, newline="") as f:
        return [{k: parse(v) for k, v in r.items()} for r in csv.DictReader(f)]


#: Disturbance-level bins (multiples of d) of :func:`degradation`.
LEVEL_BINS = ((0.0, 0.5), (0.5, 1.0), (1.0, 1.25), (1.25, np.inf))


#: The keys :func:`_reason` reads.
_REASON_KEYS = ("assumptions_held", "disturbance_within_bound", "model_matches",
                "spillover_stable")


def _reason(r: dict) -> str:
    if r["assumptions_held"]:
        return "held"
    broken = [name for key, name in (("disturbance_within_bound", "disturbance above d"),
                                     ("model_matches", "model differs"),
                                     ("spillover_stable", "spillover unstable"))
              if not r[key]]
    return " + ".join(broken)


#: The keys of a row that :func:`summarise` and :func:`write_report` read: from a campaign's
#: table (:class:`~flexbeam.campaign.execute.TableRows`) each pass makes rows of only these.
READ_KEYS = ("controller", "case_id", "seed", "level", "mismatch_1", "disturbance_within_bound",
             "model_matches", "spillover_stable", "sensors_within", "assumptions_held",
             "settling_time", "peak_tip_deflection", "peak_tip_deflection_rate", "violations",
             "explicit_served", "explicit_fell_back")


class _Rows:
    """The rows of one controller, found again on each pass over ``rows`` (no list of them:
    a list of 10^5 rows is 0.8 MB, and the summary made a few). From a campaign's table
    (any ``rows`` with a ``select`` method, :meth:`~flexbeam.campaign.execute.TableRows.select`)
    a pass takes that controller's slots and makes each row with the keys the pass reads
    (:func:`_only`; :data:`READ_KEYS` by default). At 10^5 cases (CPU, N39 session 17):
    summarise + write_report 2.8 s from a list of dicts; from the table 11.5 s with rows of
    all 36 keys, 7.0 s with the READ_KEYS, 4.2 s with each pass's keys."""

    def __init__(self, rows, controller: str, keys: tuple = READ_KEYS):
        self.rows, self.controller, self.keys = rows, controller, tuple(keys)
        select = getattr(rows, "select", None)
        self._selected = select(self.keys, controller) if select is not None else None

    def only(self, keys) -> _Rows:
        """The same rows, from a campaign's table made with only ``keys`` (:func:`_only`)."""
        return _Rows(self.rows, self.controller, keys)

    def __iter__(self):
        if self._selected is not None:
            return iter(self._selected)
        return (r for r in self.rows if r["controller"] == self.controller)


def _only(rows, keys):
    """``rows`` for a pass that reads only ``keys`` of each row: from a campaign's table
    (:class:`_Rows`, :class:`_Where`) the rows are then made with those keys only (a pass of
    one key costs a third of a pass of :data:`READ_KEYS`); any other ``rows`` as they are."""
    only = getattr(rows, "only", None)
    return only(tuple(keys)) if only is not None else rows


#: Values of one column an order statistic's last pass holds (:class:`_Selection`), and
#: the bins of each pass before it: what the summary holds beyond the rows does not grow
#: with the cases (N39, session 18).
SELECT_HOLD = 8192
SELECT_BINS = 4096

_SIGN = np.uint64(1 << 63)


def _keys(v: np.ndarray) -> np.ndarray:
    """Unsigned 64-bit keys in the order of the float64 values ``v`` (not NaN): the bits,
    with the sign bit set for a value >= +0.0 and all bits flipped for a negative one."""
    b = np.ascontiguousarray(v, np.float64).view(np.uint64)
    return np.where(b >> np.uint64(63), ~b, b | _SIGN)


def _value(key: int) -> float:
    """The float64 of a key of :func:`_keys`."""
    k = np.uint64(key)
    return float(np.array(k ^ _SIGN if k & _SIGN else ~k, np.uint64).view(np.float64))


class _Selection:
    """The values of given ranks (0 = the smallest) of one column of ``count`` values, none
    NaN, from passes over them, exactly, holding at most :data:`SELECT_BINS` counts or
    :data:`SELECT_HOLD` values (not a column of every case). The column's smallest and
    largest value (``lo``, ``hi``) are known beforehand. Each rank's candidates are the
    values whose key (:func:`_keys`) lies in a range: while they are more than
    :data:`SELECT_HOLD`, a pass counts them in :data:`SELECT_BINS` equal ranges of keys and
    keeps the one holding the rank (a range of one key is a value: done); then a pass takes
    them and sorts them. Ranks with the same range share its pass. On a rig campaign's
    columns two passes do it (the counts, then the values); each counting pass divides the
    keys by 4096, so any column takes at most six."""

    def __init__(self, count: int, ranks, lo: float, hi: float):
        self.count, self.found = count, {}
        # a zero at either end may be -0.0 or 0.0 (equal, so either is the min or max)
        lo, hi = (-0.0 if lo == 0 else lo), (0.0 if hi == 0 else hi)
        start = (int(_keys(np.array([lo]))[0]), int(_keys(np.array([hi]))[0]), 0, count)
        self.ranges = {}                  # (lo key, hi key) -> [below, candidates, ranks]
        for r in sorted(set(ranks)):
            if not 0 <= r < count:
                raise ValueError(f"rank {r} outside the {count} values")
            self.ranges.setdefault(start[:2], [start[2], start[3], []])[2].append(r)
        self._settle()

    def _settle(self):
        for (a, b), (below, m, ranks) in list(self.ranges.items()):
            if a == b:                            # every candidate is the one value
                del self.ranges[(a, b)]
                self.found.update((r, _value(a)) for r in ranks)

    @property
    def done(self) -> bool:
        return not self.ranges

    def begin(self):
        """Start a pass: counts per bin, or room for the candidates."""
        self.work = {}
        for (a, b), (below, m, ranks) in self.ranges.items():
            if m <= SELECT_HOLD:
                self.work[(a, b)] = ("take", np.empty(m), [0])
            else:
                width = -(-(b - a + 1) // SELECT_BINS)
                self.work[(a, b)] = ("count", np.zeros(SELECT_BINS, np.int64), width)

    def feed(self, values: np.ndarray):
        """The next values of the column, in any chunks."""
        k = _keys(values)
        for (a, b), (how, acc, extra) in self.work.items():
            inside = (k >= np.uint64(a)) & (k <= np.uint64(b))
            if how == "take":
                got = values[inside]
                acc[extra[0]:extra[0] + len(got)] = got
                extra[0] += len(got)
            else:
                bins = (k[inside] - np.uint64(a)) // np.uint64(extra)
                acc += np.bincount(bins.astype(np.intp), minlength=SELECT_BINS)

    def end(self):
        """End a pass: the ranks found, the others' new ranges."""
        ranges, self.ranges = self.ranges, {}
        for (a, b), (below, m, ranks) in ranges.items():
            how, acc, extra = self.work[(a, b)]
            if how == "take":
                if extra[0] != m:
                    raise RuntimeError(f"{extra[0]} values in a range of {m}: the rows "
                                       "changed between passes")
                acc.sort()
                self.found.update((r, float(acc[r - below])) for r in ranks)
                continue
            if int(acc.sum()) != m:
                raise RuntimeError(f"{int(acc.sum())} values in a range of {m}: the rows "
                                   "changed between passes")
            cum = np.cumsum(acc)
            for r in ranks:
                i = int(np.searchsorted(cum, r - below, side="right"))
                lo = a + i * extra
                key = (lo, min(lo + extra - 1, b))
                entry = self.ranges.setdefault(
                    key, [below + (int(cum[i - 1]) if i else 0), int(acc[i]), []])
                entry[2].append(r)
        del self.work
        self._settle()


def _select(chunks, selections: dict) -> None:
    """Run passes of ``chunks()`` (a fresh iterator of dicts of arrays, one a chunk) until
    every :class:`_Selection` of ``selections`` (column key -> selection) is done."""
    while True:
        todo = {key: s for key, s in selections.items() if not s.done}
        if not todo:
            return
        for s in todo.values():
            s.begin()
        for chunk in chunks():
            for key, s in todo.items():
                s.feed(chunk[key])
        for s in todo.values():
            s.end()


def _ranks(count: int, q) -> tuple[int, ...]:
    """The ranks of the sorted values that ``np.percentile(values, q)`` (linear) or, for
    ``q = "median"``, ``np.median(values)`` reads, for ``count`` values."""
    if q == "median":
        return (count // 2,) if count % 2 else (count // 2 - 1, count // 2)
    virtual = (count - 1) * np.true_divide(q, 100)
    if virtual >= count - 1:
        return (count - 1,)
    below = int(np.floor(virtual))
    return (below, below + 1)


def _from_ranks(count: int, q, at: dict) -> float:
    """``np.percentile``/``np.median`` of ``count`` values from the values ``at`` its ranks
    (:func:`_ranks`): numpy's own arithmetic on those one or two values. The median of an
    even count is their mean (``np.median`` of the two). A percentile is numpy's linear
    interpolation between them at the fraction of its virtual index ``(count - 1) q /
    100``, which is ``np.quantile`` of the two at that fraction (the virtual index of two
    values at ``g`` is ``g`` itself); above the last index it is the last value."""
    ranks = _ranks(count, q)
    pair = np.array([at[r] for r in ranks])
    if q == "median":
        return float(np.median(pair))
    if len(ranks) == 1:
        return float(np.quantile(np.array([pair[0], pair[0]]), 0.0))
    virtual = (count - 1) * np.true_divide(q, 100)
    return float(np.quantile(pair, virtual - np.floor(virtual)))


def _quantiles(chunks, count: int, columns: dict, bounds: dict) -> dict:
    """For each column ``key -> qs`` of ``columns``, ``np.percentile(column, q)`` (or
    ``np.median`` for ``q = "median"``) for each ``q``, as a list, without the column:
    :class:`_Selection` by passes of ``chunks()`` (see :func:`_select`). ``bounds``:
    ``key -> (lo, hi)``, the column's smallest and largest value (NaN if it has a NaN:
    every figure is then NaN, as numpy gives)."""
    out, selections = {}, {}
    for key, qs in columns.items():
        lo, hi = bounds[key]
        if np.isnan(lo) or np.isnan(hi):
            out[key] = [float("nan")] * len(qs)
            continue
        selections[key] = _Selection(count, [r for q in qs for r in _ranks(count, q)],
                                     lo, hi)
    _select(chunks, selections)
    for key, s in selections.items():
        out[key] = [_from_ranks(count, q, s.found) for q in columns[key]]
    return out


def _column_chunks(rows, keys, size: int | None = None):
    """``keys`` of ``rows`` (re-iterable) as dicts of float arrays of at most ``size``
    (default :data:`SCATTER_CHUNK`) rows, the last one shorter, filled a row at a time (a
    None is NaN); the arrays are reused from chunk to chunk."""
    size = SCATTER_CHUNK if size is None else size
    it = iter(_only(rows, keys))
    bufs = {key: np.empty(size) for key in keys}
    cols = list(bufs.items())
    while True:
        n = 0
        for i, r in enumerate(islice(it, size)):
            for key, col in cols:
                v = r[key]
                col[i] = np.nan if v is None else v
            n = i + 1
        if n:
            yield {key: col[:n] for key, col in cols}
        if n < size:
            return


def _bounds(lo: float, hi: float, v: np.ndarray) -> tuple[float, float]:
    """The smallest and largest value of a column so far (NaN once one is NaN)."""
    if not len(v):
        return lo, hi
    a, b = float(v.min()), float(v.max())
    if np.isnan(a) or np.isnan(lo):
        return float("nan"), float("nan")
    return min(lo, a), max(hi, b)


class _Where:
    """The rows of ``rows`` for which ``keep(row)`` is true, again on each pass."""

    def __init__(self, rows, keep, keys: tuple = ()):
        self.rows, self.keep, self.keys = rows, keep, tuple(keys)

    def only(self, keys) -> _Where:
        """The same rows with only ``keys`` and the keys ``keep`` reads (:func:`_only`)."""
        return _Where(_only(self.rows, tuple(keys) + self.keys), self.keep, self.keys)

    def __iter__(self):
        return (r for r in self.rows if self.keep(r))


def _group(rows) -> dict | None:
    """The figures of one group of rows (re-iterable), None if it has none. A pass counts
    and finds each column's range; then the percentiles of the rates and the deflections
    come from the same passes (:func:`_quantiles`): no column of the group is made."""
    n = viol = 0
    keys = ("violations", "peak_tip_deflection_rate", "peak_tip_deflection")
    bounds = {k: (np.inf, -np.inf) for k in keys[1:]}
    for chunk in _column_chunks(rows, keys):
        n += len(chunk["violations"])
        viol += int((chunk["violations"] > 0).sum())
        for k in keys[1:]:
            bounds[k] = _bounds(*bounds[k], chunk[k])
    if not n:
        return None
    got = _quantiles(lambda: _column_chunks(rows, keys[1:]), n,
                     {"peak_tip_deflection_rate": ("median", 90), "peak_tip_deflection": (90,)},
                     bounds)
    (rate_p50, rate_p90), (defl_p90,) = got["peak_tip_deflection_rate"], got["peak_tip_deflection"]
    return {"cases": n, "with_violations": viol, "violation_rate": viol / n,
            "peak_tip_deflection_rate_p50": rate_p50, "peak_tip_deflection_rate_p90": rate_p90,
            "peak_tip_deflection_p90": defl_p90}


def _in_level_bin(lo: float, hi: float):
    return lambda r: lo < r["level"] <= hi or (lo == 0.0 and r["level"] == 0.0)


def degradation(rows) -> dict:
    r"""How far the cases degrade, grouped two ways: by which assumptions they break
    (``"held"``, ``"disturbance above d"``, ``"model differs"``, combinations) and by the
    disturbance level in multiples of :math:`d` (:data:`LEVEL_BINS`, each ``(lo, hi]``, the first
    with 0). Each group: cases, cases
    with a sample outside X, their rate, and percentiles of the peak :math:`|w'|` and
    :math:`|w|`.

    ``rows`` is any iterable of rows that can be iterated more than once (a list): each group
    is found by passes over it, and its percentiles come from further passes
    (:func:`_quantiles`), without a column of the group's values."""
    reasons = sorted({_reason(r) for r in _only(rows, _REASON_KEYS)})
    by_level = {}
    for lo, hi in LEVEL_BINS:
        g = _group(_Where(rows, _in_level_bin(lo, hi), ("level",)))
        if g:
            by_level[f"{lo:g}-{hi:g} d" if np.isfinite(hi) else f"> {lo:g} d"] = g
    return {"by_assumption": {k: _group(_Where(rows, lambda r, k=k: _reason(r) == k,
                                                          _REASON_KEYS))
                              for k in reasons},
            "by_level": by_level}


def _stats(rows) -> dict:
    """One controller's figures from its rows (re-iterable), by passes over them: the counts
    and the settling times' range in one pass, their percentiles by passes of
    :func:`_quantiles` (no column of them), the worst cases in a heap of
    :data:`WORST_CASES`, the groups of :func:`degradation`."""
    n = held = viol_held = viol_not_held = held_sensors = viol_held_sensors = never = 0
    lo, hi, nan = np.inf, -np.inf, False        # the settling times' range
    for r in _only(rows, ("violations", "assumptions_held", "sensors_within", "settling_time")):
        n += 1
        viol = r["violations"] > 0
        if r["assumptions_held"]:
            held += 1
            viol_held += viol
            if r.get("sensors_within"):
                held_sensors += 1
                viol_held_sensors += viol
        else:
            viol_not_held += viol
        st = r["settling_time"]
        if st is None:
            never += 1
        elif st != st:
            nan = True
        else:
            lo, hi = min(lo, st), max(hi, st)
    settled = n - never
    if settled:
        bounds = (float("nan"),) * 2 if nan else (float(lo), float(hi))
        got = _quantiles(lambda: _column_chunks(_Where(rows, lambda r: r["settling_time"]
                                                         is not None, ("settling_time",)),
                                                  ("settling_time",)),
                         settled, {"settling_time": (50, 90, 99)}, {"settling_time": bounds})
        pct = dict(zip(("p50", "p90", "p99"), got["settling_time"]))
    else:
        pct = {}
    # the max of np.max: NaN if one is
    top = (float("nan") if nan else float(hi)) if settled else None
    # sorted(..., reverse=True)[:WORST_CASES], ties in the same order, without a sorted
    # copy of the table and its keys (6 MB at 10^5 rows)
    worst = heapq.nlargest(WORST_CASES, _only(rows, ("violations", "peak_tip_deflection_rate",
                                                     "case_id", "seed", "assumptions_held")),
                           key=lambda r: (r["violations"], r["peak_tip_deflection_rate"]))
    return {
        "cases": n,
        "assumptions_held": held,
        "cases_with_violations_when_held": viol_held,
        "cases_with_violations_when_not_held": viol_not_held,
        # held with the sensors within the config's too: inside the move certificate whole
        "held_with_declared_sensors": held_sensors,
        "cases_with_violations_when_held_with_declared_sensors": viol_held_sensors,
        "violation_rate_when_held": viol_held / held if held else None,
        "violation_rate_when_not_held": (viol_not_held / (n - held) if n - held else None),
        "never_settled": never,
        "settling_time": {"max": top, **pct},
        "worst_cases": [{"case_id": r["case_id"], "seed": r["seed"],
                         "violations": r["violations"],
                         "peak_tip_deflection_rate": r["peak_tip_deflection_rate"],
                         "assumptions_held": r["assumptions_held"]} for r in worst],
        "degradation": degradation(rows) if n else {},
        **_explicit(rows),
    }


def _explicit(rows) -> dict:
    """With an explicit law: the periods it served and those that fell back, summed."""
    served = fell_back = 0
    found = False
    for r in _only(rows, ("explicit_served", "explicit_fell_back")):
        s, f = r.get("explicit_served"), r.get("explicit_fell_back")
        if s is not None:
            found, served = True, served + s
        if f is not None:
            fell_back += f
    if not found:
        return {}
    return {"explicit_served": int(served), "explicit_fell_back": int(fell_back)}


def summarise(rows: list[dict], controllers: list[str], *, cases_per_second: float,
              results: Path, extra: dict | None = None) -> dict:
    """The summary object: the first controller's figures at the top level (the keys of
    ``flexbeam campaign --json``), every controller's under ``controllers``.

    Made by passes over ``rows``, not from copies of them (N39, session 16), and without a
    column of any group's values: each percentile is numpy's, from the one or two values it
    reads, found by passes (:func:`_quantiles`; N39, session 18). So beyond the rows it holds
    a few chunks of :data:`SCATTER_CHUNK` values and counts, whatever the number of cases."""
    per = {c: _stats(_Rows(rows, c)) for c in controllers}
    top = dict(per[controllers[0]])
    top.update(cases_per_second=float(cases_per_second), results=str(results),
               controller=controllers[0], controllers=per, **(extra or {}))
    return top


def _html_table(head, body) -> str:
    th = "".join(f"<th>{html.escape(h)}</th>" for h in head)
    trs = "".join("<tr>" + "".join(f"<td>{html.escape(str(v))}</td>" for v in row) + "</tr>"
                  for row in body)
    return f"<table><tr>{th}</tr>{trs}</table>"


#: The columns :func:`write_report` plots and their types.
_PLOTTED = {"settling_time": float, "level": float, "peak_tip_deflection_rate": float,
            "assumptions_held": bool, "mismatch_1": float, "peak_tip_deflection": float,
            "violations": int}


def _columns(rows, keys=None, count: int | None = None) -> dict:
    """The plotted columns ``keys`` (default: all of :data:`_PLOTTED`) of ``rows`` as arrays,
    each filled in place from a pass over ``rows`` (``count`` rows; default ``len(rows)``):
    a settling time of None (a case that never settled) is NaN, a row without
    ``mismatch_1`` has 0."""
    def value(r, key):
        v = r.get(key, 0.0) if key == "mismatch_1" else r[key]
        return np.nan if v is None else v

    count = len(rows) if count is None else count
    return {key: np.fromiter((value(r, key) for r in rows), _PLOTTED[key], count=count)
            for key in (_PLOTTED if keys is None else keys)}


def _chunk_columns(it, keys, count: int) -> dict:
    """:func:`_columns` of the next ``count`` rows of the iterator ``it``, filled a row at a
    time: no list of the chunk's rows (made one by one from a campaign's table, a list of
    8192 small dicts a chunk left its blocks among the figure's arrays: 4.6 MiB more
    resident at 10^5 cases than at 10^3)."""
    out = {key: np.empty(count, _PLOTTED[key]) for key in keys}
    cols = [(out[key], key == "mismatch_1", key) for key in keys]
    n = 0
    for i, r in enumerate(islice(it, count)):
        for col, optional, key in cols:
            v = r.get(key, 0.0) if optional else r[key]
            col[i] = np.nan if v is None else v
        n = i + 1
    if n != count:
        raise ValueError(f"{count} rows expected, {n} given")
    return out


#: Points of one scatter plot per chunk (:func:`_scatter`): the arrays made to plot them and
#: matplotlib's copies while it draws them are per chunk, and one chunk is alive at a time.
SCATTER_CHUNK = 8192


class _Chunks:
    """The chunks of one scatter plot (:func:`_scatter`), made again from the rows on each
    pass: ``(x, y, c, same)`` a chunk, ``c`` the colour argument of ``ax.scatter`` and
    ``same`` the colour of a chunk whose points all have one (drawn as two equal RGBA rows),
    else None."""

    def __init__(self, rows, count: int, x, y, color, flag):
        self.rows, self.count, self.x, self.y, self.color, self.flag = (rows, count, x, y,
                                                                        color, flag)

    def __iter__(self):
        x, y, color, flag, count = self.x, self.y, self.color, self.flag, self.count
        keys = (x[0], y[0]) + ((flag,) if flag else ())
        it = iter(_only(self.rows, keys))
        parts = max(1, -(-count // SCATTER_CHUNK))
        edges = [i * count // parts for i in range(parts + 1)]
        for a, b in zip(edges, edges[1:]):
            k = _chunk_columns(it, keys, b - a)
            xs, ys = (k[key] if f is None else f(k[key]) for key, f in (x, y))
            c, same = color, None
            if flag:
                bad = k[flag] > 0
                if b - a > 1 and (bad.all() or not bad.any()):
                    same = color[0] if bad[0] else color[1]
                    c = same[None, :]
                else:
                    c = np.where(bad[:, None], color[0], color[1])
            yield xs, ys, c, same

    def offsets(self):
        """Each chunk's points, ``(x, y)`` rows in data coordinates: the values under the
        mask of the offsets ``ax.scatter`` gives them (:func:`_offsets`)."""
        for xs, ys, _, _ in self:
            yield np.column_stack([xs, ys])


def _offsets(xs: np.ndarray, ys: np.ndarray):
    """The offsets ``ax.scatter(xs, ys)`` gives its collection: ``np.ma.column_stack`` of the
    columns, masked where either is not finite (matplotlib's ``cbook._combine_masks``)."""
    bad = ~(np.isfinite(xs) & np.isfinite(ys))
    if bad.any():
        xs, ys = np.ma.array(xs, mask=bad), np.ma.array(ys, mask=bad)
    return np.ma.column_stack([xs, ys])


def _drawing_disabled(renderer) -> bool:
    """True in the draw matplotlib makes only to lay the figure out (``savefig`` with
    ``bbox_inches="tight"``: ``RendererBase._draw_disabled`` replaces each ``draw_*`` method
    by a no-op that wraps the base class's). Nothing drawn then is seen, so the chunks need
    not be made; if a later matplotlib does this otherwise, they are made for nothing."""
    from matplotlib.backend_bases import RendererBase

    return (getattr(renderer.draw_path_collection, "__wrapped__", None)
            is RendererBase.draw_path_collection)


class _ChunkedDraw:
    """The ``draw`` of the first chunk's collection (``pc``, made by ``ax.scatter``, so every
    property is scatter's own): each chunk in turn gets ``pc``'s offsets and colours, set as
    ``ax.scatter`` sets them, and is drawn by matplotlib's ``PathCollection.draw``, then
    replaced by the next. So the renderer gets the calls of one collection a chunk, in the
    rows' order, at the collection's place in the axes' drawing order, with one chunk's
    points alive at a time. Between draws ``pc`` has no offsets; its colours are the first
    chunk's (the legend's marker copies them)."""

    def __init__(self, pc, chunks: _Chunks):
        self.pc, self.chunks = pc, chunks
        self.colors = pc._facecolors, pc._original_facecolor

    def __call__(self, renderer):
        pc = self.pc
        draw = type(pc).draw
        try:
            if not _drawing_disabled(renderer):
                for xs, ys, c, same in self.chunks:
                    pc.set_offsets(_offsets(xs, ys))
                    pc.set_facecolor(np.array([same, same]) if same is not None else c)
                    draw(pc, renderer)
        finally:
            pc.set_offsets(np.zeros((0, 2)))
            pc._facecolors, pc._original_facecolor = self.colors
        pc.stale = False


def _scatter(ax, rows, count: int, x, y, *, color, flag: str | None = None, label=None,
             **kw):
    """``ax.scatter`` of the ``count`` rows of ``rows``, drawn a chunk of at most
    :data:`SCATTER_CHUNK` points at a time, in the rows' order: the same pixels as one
    collection. ``x`` and ``y`` are ``(key, f)``: the points are ``f(column)`` of each
    chunk's column (:func:`_columns`), ``f`` None for the column itself. The colour is
    ``color``, or with ``flag`` per point ``color[0]`` where the row's ``flag`` is > 0 and
    ``color[1]`` elsewhere (RGBA rows). Returns the one collection left in the axes.

    Each chunk is scattered once, as before, so the axes' data limits and margins are
    those of every point, and then removed, but for the first: its collection (labelled,
    for the legend) draws every chunk in turn, made again from the rows (:class:`_Chunks`,
    :class:`_ChunkedDraw`), so no array of every point is made or kept (matplotlib kept
    the offsets of every collection until the figure was written: 18 bytes a point, 64
    more where a chunk's points differ in colour). A chunk of one colour gets two equal
    rows, drawn as matplotlib draws one array row a point (one row would take its
    single-colour path: other pixels); no chunk has a single point unless there is one.
    :func:`points_grid` counts the points chunk by chunk too."""
    chunks = _Chunks(rows, count, x, y, color, flag)
    first, chunked = None, True
    for i, (xs, ys, c, same) in enumerate(chunks):
        pc = ax.scatter(xs, ys, c=c, label=label if i == 0 else None, **kw)
        if same is not None:
            pc.set_facecolor(np.array([same, same]))
        if first is None:
            first = pc
            # the chunked draw keeps and restores two private attributes of matplotlib's
            # collections (:class:`_ChunkedDraw`); a matplotlib without them gets the plain
            # collections, every chunk's kept (the same pixels, matplotlib's memory)
            chunked = all(hasattr(pc, a) for a in _CHUNKED_ATTRS)
        elif chunked:
            pc.remove()
    if chunked:
        first.draw = _ChunkedDraw(first, chunks)
        first._flexbeam_chunks = chunks
        first.set_offsets(np.zeros((0, 2)))
    return first


#: The attributes of a matplotlib collection that :class:`_ChunkedDraw` keeps and restores
#: (private to matplotlib: without them :func:`_scatter` keeps every chunk's collection).
_CHUNKED_ATTRS = ("_facecolors", "_original_facecolor")


def _hist(ax, rows, key: str, bins: int, **kw):
    """``ax.hist(column, bins=bins, **kw)`` of ``key`` of ``rows`` (re-iterable), nothing if
    there are none, without the column: a first pass over the rows a chunk at a time gives
    the range ``ax.hist`` takes (``np.nanmin``, ``np.nanmax``), a second the counts
    (``np.histogram`` of each chunk in that range, summed: each value's bin depends only on
    it and the bins, whose edges are the same on every chunk); the bars are then drawn as
    ``ax.hist(edges[:-1], bins=edges, weights=counts)``, the same rectangles. A range that
    gives edges of no width (or none: no finite value) takes the column as before."""
    lo, hi, n = np.inf, -np.inf, 0
    for chunk in _column_chunks(rows, (key,)):
        v = chunk[key]
        n += len(v)
        if not np.isnan(v).all():
            lo, hi = min(lo, np.nanmin(v)), max(hi, np.nanmax(v))
    if not n:
        return None
    counts = edges = None
    if lo <= hi and np.isfinite(lo) and np.isfinite(hi):
        for chunk in _column_chunks(rows, (key,)):
            h, edges = np.histogram(chunk[key], bins, range=(lo, hi))
            counts = h if counts is None else counts + h
    if edges is None or not (np.diff(edges) > 0).all():
        column = np.fromiter((r[key] for r in _only(rows, (key,))), float, count=n)
        return ax.hist(column, bins=bins, **kw)
    return ax.hist(edges[:-1], bins=edges, weights=counts, **kw)


#: Cells a side of the grid of the plotted points on which :func:`place_legend` chooses.
LEGEND_GRID = 64

#: matplotlib's standard legend locations, in the order ``loc="best"`` tries them ("right"
#: is the same place as "center right"), and their anchor on the axes.
LEGEND_LOCATIONS = {"upper right": (1, 1), "upper left": (0, 1), "lower left": (0, 0),
                    "lower right": (1, 0), "center left": (0, 0.5),
                    "center right": (1, 0.5), "lower center": (0.5, 0),
                    "upper center": (0.5, 1), "center": (0.5, 0.5)}


def points_grid(ax, points=None, grid: int = LEGEND_GRID) -> np.ndarray:
    """How many points fall in each cell of a ``grid`` x ``grid`` grid on the axes ``ax``
    (axes coordinates, row 0 at the bottom; points outside the axes or not finite are not
    counted), with the axes' limits as they are now: a fixed-size picture of where the data
    is, made :data:`SCATTER_CHUNK` points at a time. ``points``: arrays of ``(x, y)`` rows in
    data coordinates (any iterable of them); default the points of the axes' collections:
    matplotlib's own offsets, and those of :func:`_scatter` made again a chunk at a time,
    so the counts are a running sum over chunks."""
    ax.get_xlim(), ax.get_ylim()                 # the limits autoscaled now
    if points is None:
        points = (xy for c in ax.collections for xy in _collection_points(c))
    to_axes = ax.transScale + ax.transLimits
    counts = np.zeros(grid * grid, np.int64)
    for xy in points:
        for a in range(0, len(xy), SCATTER_CHUNK):
            u = to_axes.transform(np.asarray(xy[a:a + SCATTER_CHUNK], float))
            u = u[np.all((u >= 0) & (u <= 1), axis=1)]
            i = np.minimum((u * grid).astype(np.int64), grid - 1)
            counts += np.bincount(i[:, 1] * grid + i[:, 0], minlength=grid * grid)
    return counts.reshape(grid, grid)


def _collection_points(c):
    """The points of a collection: its offsets, or each chunk's of :func:`_scatter`."""
    chunks = getattr(c, "_flexbeam_chunks", None)
    return chunks.offsets() if chunks is not None else [np.ma.getdata(c.get_offsets())]


def legend_loc(counts: np.ndarray, size: tuple[float, float], pad: tuple[float, float],
               hlines=()) -> str:
    """The standard location (:data:`LEGEND_LOCATIONS`) where a legend of ``size`` (width,
    height, as fractions of the axes), ``pad`` from the axes' edges (fractions too), covers
    the fewest points: all those of every cell of ``counts`` (:func:`points_grid`) it
    overlaps, so a place that counts none covers no point, plus one for each horizontal
    line at the axes' heights ``hlines`` it crosses (as ``loc="best"`` counts a line that
    crosses it). Ties go to the first, as with ``loc="best"``."""
    grid = counts.shape[0]
    w, h = size
    best = None
    for name, (fx, fy) in LEGEND_LOCATIONS.items():
        x0 = pad[0] + fx * (1 - 2 * pad[0] - w)
        y0 = pad[1] + fy * (1 - 2 * pad[1] - h)
        i0, i1 = max(int(np.floor(x0 * grid)), 0), min(int(np.ceil((x0 + w) * grid)), grid)
        j0, j1 = max(int(np.floor(y0 * grid)), 0), min(int(np.ceil((y0 + h) * grid)), grid)
        bad = int(counts[j0:j1, i0:i1].sum()) + sum(y0 < v < y0 + h for v in hlines)
        if best is None or bad < best[0]:
            best = (bad, name)
            if bad == 0:
                break
    return best[1]


def place_legend(ax, points=None, *, hlines=(), **kw):
    """``ax.legend(loc=..., **kw)`` at the place :func:`legend_loc` chooses for the points
    (``points`` as in :func:`points_grid`; default the axes' collections) and the
    horizontal lines at the data heights ``hlines``. It avoids the data as ``loc="best"``
    does, but from a :data:`LEGEND_GRID`-square grid of counts: ``best`` makes a list with
    one array row a point (8 MiB at 10^5 points, N39 session 15)."""
    leg = ax.legend(loc="upper right", **kw)
    renderer = ax.figure.canvas.get_renderer()
    box, frame = leg.get_window_extent(renderer), ax.bbox
    pad = leg.borderaxespad * renderer.points_to_pixels(leg.prop.get_size_in_points())
    counts = points_grid(ax, points)
    to_axes = ax.transScale + ax.transLimits
    lines = [to_axes.transform((ax.get_xlim()[0], v))[1] for v in hlines]
    loc = legend_loc(counts, (box.width / frame.width, box.height / frame.height),
                     (pad / frame.width, pad / frame.height), lines)
    return ax.legend(loc=loc, **kw)


def memory_line(mem: dict) -> str:
    """The peak resident memory of a run in one sentence (MiB = 2^20 bytes)."""
    mib = 1 << 20
    line = f"Peak resident memory: parent {mem['parent_peak_rss_bytes'] / mib:.0f} MiB"
    if mem.get("workers_measured"):
        line += (f", largest of {mem['workers_measured']} workers "
                 f"{mem['workers_peak_rss_bytes_max'] / mib:.0f} MiB, sum of the workers "
                 f"{mem['workers_peak_rss_bytes_sum'] / mib:.0f} MiB")
    else:
        line += " (the cases ran in it)"
    how = mem.get("measured_with", "").split(" of each process")[0]
    return line + f" ({how} of each process; shared pages count in each)."


def write_report(rows: list[dict], summary: dict, controllers: list[str], out: Path, *,
                 rate_bound: float = 0.08) -> Path:
    """Histograms, scatter plots (PNG files) and one self-contained ``campaign.html``;
    ``rate_bound`` is the deflection-rate bound of X drawn on the scatter plot (m/s).

    With a ``summary["memory"]`` (:attr:`~flexbeam.campaign.execute.CampaignRun.memory`), its
    ``parent_peak_rss_bytes`` is brought up to the parent's peak after the figures are drawn
    (in ``summary`` itself, before ``summary.json`` is written) and the page says it."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ..analysis.report import embedded_png, html_page
    from ..files import atomic_write

    captions = {"settling_histogram": "Settling time",
                "rate_vs_level": "Deflection rate against disturbance level",
                "deflection_vs_mismatch": "Deflection against frequency mismatch"}
    imgs = {}

    def save(name, f):
        # each figure written and closed before the next is drawn: a scatter of 10^5 cases
        # holds about 8 MB of matplotlib's arrays (N39, session 15)
        with atomic_write(out / f"{name}.png", "wb") as fh:
            f.savefig(fh, format="png", dpi=110, bbox_inches="tight")
        plt.close(f)
        imgs[name] = embedded_png(out / f"{name}.png", captions[name])

    # the points of one controller and one figure at a time, made from the rows a chunk at a
    # time (:func:`_scatter`); matplotlib's copies of them go with their figure
    per = {c: _Rows(rows, c) for c in controllers}
    counts = {c: sum(1 for _ in _only(per[c], ())) for c in controllers}

    def settling_histogram():
        fig, ax = plt.subplots(figsize=(6, 3.4))
        for c in controllers:
            settled = _Where(per[c], lambda r: r["settling_time"] is not None,
                             ("settling_time",))
            _hist(ax, settled, "settling_time", bins=40, alpha=0.6, label=c)
        ax.set_xlabel("settling time of the tip (s)")
        ax.set_ylabel("cases")
        if ax.get_legend_handles_labels()[0]:
            ax.legend()
        else:
            ax.text(0.5, 0.5, "no case settled", transform=ax.transAxes, ha="center")
        save("settling_histogram", fig)

    def rate_vs_level():
        fig, axes = plt.subplots(1, len(controllers), figsize=(4.2 * len(controllers), 3.4),
                                 squeeze=False, sharey=True)
        for ax, c in zip(axes[0], controllers):
            for held, col, lab in ((True, "tab:blue", "assumptions held"),
                                   (False, "tab:orange", "not held")):
                which = _Where(per[c], lambda r, held=held: bool(r["assumptions_held"]) == held,
                               ("assumptions_held",))
                n = sum(1 for _ in _only(which, ()))
                if n:
                    _scatter(ax, which, n, ("level", None), ("peak_tip_deflection_rate", None),
                             s=6, color=col, label=lab, alpha=0.6)
            ax.axhline(rate_bound, color="k", lw=0.8, ls="--")
            ax.set_title(c)
            ax.set_xlabel("disturbance level / d")
        axes[0][0].set_ylabel("peak |w'| (m/s); bound dashed")
        place_legend(axes[0][0], hlines=(rate_bound,), fontsize=7)
        save("rate_vs_level", fig)

    def deflection_vs_mismatch():
        fig, axes = plt.subplots(1, len(controllers), figsize=(4.2 * len(controllers), 3.4),
                                 squeeze=False, sharey=True)
        from matplotlib.colors import to_rgba

        red, green = np.array(to_rgba("tab:red")), np.array(to_rgba("tab:green"))
        for ax, c in zip(axes[0], controllers):
            _scatter(ax, per[c], counts[c], ("mismatch_1", np.abs),
                     ("peak_tip_deflection", lambda v: v * 1e3), s=6, color=(red, green),
                     flag="violations", alpha=0.6)
            ax.set_title(f"{c}: red = samples outside X")
            ax.set_xlabel("|mode-1 frequency mismatch|")
        axes[0][0].set_ylabel("peak |w| (mm)")
        save("deflection_vs_mismatch", fig)

    for figure in (settling_histogram, rate_vs_level, deflection_vs_mismatch):
        figure()
        # a closed figure is a cycle of artists, freed by the collector, not when the
        # function returns: without this the figures' points were held together (the
        # parent kept 6 MiB at 10^5 cases beyond the last figure, N39 session 16)
        gc.collect()

    def table():
        head = ("controller", "cases", "assumptions held", "with violations (held)",
                "with violations (not held)", "never settled", "settling p50 (s)",
                "settling p99 (s)")
        body = []
        for c in controllers:
            s = summary["controllers"][c]
            st = s["settling_time"]
            body.append((c, s["cases"], s["assumptions_held"],
                         s["cases_with_violations_when_held"],
                         s["cases_with_violations_when_not_held"], s["never_settled"],
                         f"{st.get('p50', float('nan')):.3f}", f"{st.get('p99', float('nan')):.3f}"))
        return _html_table(head, body)

    def degradation_table():
        head = ("controller", "group", "cases", "with violations", "rate",
                "peak |w'| p50 (m/s)", "peak |w'| p90 (m/s)", "peak |w| p90 (mm)")
        body = []
        for c in controllers:
            deg = summary["controllers"][c].get("degradation", {})
            for part in ("by_assumption", "by_level"):
                for name, g in deg.get(part, {}).items():
                    body.append((c, name, g["cases"], g["with_violations"],
                                 f"{g['violation_rate']:.3f}",
                                 f"{g['peak_tip_deflection_rate_p50']:.4f}",
                                 f"{g['peak_tip_deflection_rate_p90']:.4f}",
                                 f"{1e3 * g['peak_tip_deflection_p90']:.2f}"))
        return _html_table(head, body)

    worst = "".join(
        f"<li>{html.escape(c)}: case {w['case_id']} (seed {w['seed']}), {w['violations']} "
        f"samples outside X, peak |w'| {w['peak_tip_deflection_rate']:.4f} m/s, assumptions "
        f"{'held' if w['assumptions_held'] else 'not held'} &mdash; replay: <code>flexbeam "
        f"simulate CONFIG --case-of {html.escape(str(out))} {w['case_id']} --controller "
        f"{html.escape(c)}</code></li>"
        for c in controllers for w in summary["controllers"][c]["worst_cases"])
    body = f"""<p>{summary['cases']} cases, seed {summary.get('seed')}, {summary['cases_per_second']:.1f}
cases/s ({html.escape(str(summary.get('where')))}, {summary.get('workers')} workers). Assumptions: the
lumped disturbance within d, the truth within the config's declared truth (its truth modes, each
frequency within [beam] frequency_uncertainty, the tip mass within tip_mass_uncertainty), and a
stable linear loop on the case's truth (docs/paper-notes.md N25, N28).</p>
{table()}
<h2>How far it degrades</h2>
<p>By the assumptions a case breaks, then by the disturbance level.</p>
{degradation_table()}
<h2>Worst cases</h2><ul>{worst}</ul>
{''.join(imgs.values())}"""
    mem = summary.get("memory")
    if mem:
        # the parent's peak with the report drawn: the whole run's, but for writing the page
        from .execute import peak_rss_bytes

        mem["parent_peak_rss_bytes"] = max(mem["parent_peak_rss_bytes"], peak_rss_bytes())
        body += f"<p>{memory_line(mem)}</p>"
    page = html_page("flexbeam robustness campaign", body)
    path = out / "campaign.html"
    with atomic_write(path) as fh:
        fh.write(page)
    with atomic_write(out / "summary.json") as fh:
        fh.write(json.dumps(summary, indent=1, allow_nan=False))
    return path
