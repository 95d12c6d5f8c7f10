"""The rig log: CSV with a commented header (rates, sensor quanta and ranges, excitation),
a column row and a unit row; writer and validating reader."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..files import atomic_write

__all__ = ["LOG_COLUMNS", "LOG_UNITS", "LOG_FORMAT", "HEADER_KEYS", "LogError", "RigLog",
           "read_log", "write_log", "validate_log"]

#: Columns of a log, in order: time, commanded input u, the excitation voltage r inside u,
#: the base reference, the measured base position and tip deflection (tip - base).
LOG_COLUMNS = ("t", "u", "r", "p_ref", "base_position", "tip_deflection")
#: Their units (the second row of the file).
LOG_UNITS = ("s", "V", "V", "m", "m", "m")
#: First line of a log.
LOG_FORMAT = "# flexbeam rig log, format 1"
#: Header keys (``# key = value``): required ones map to True.
HEADER_KEYS = {"sample_rate": True, "input_limit": True, "quantum.base_position": True,
               "quantum.tip_position": True, "range.base_position": True,
               "range.tip_deflection": True, "excitation.period_samples": True,
               "excitation.beam_start": True, "excitation.analysis_start": True,
               "excitation.signal": False, "excitation.band": False, "stabiliser": False}
#: Relative tolerance on the sample interval (a rig with jitter beyond it needs resampling).
TIME_TOLERANCE = 1e-3


class LogError(ValueError):
    """A log that cannot be used; the message names the file, the column (or header key),
    the sample and the violated condition."""


@dataclass(frozen=True)
class RigLog:
    r"""A log of one excitation run (SI units, input in volts).

    Attributes
    ----------
    t, u, r, p_ref, base_position, tip_deflection : ndarray
        The columns of :data:`LOG_COLUMNS`.
    sample_rate : float
        Hz; ``t`` is ``t[0] + k / sample_rate``.
    input_limit : float
        :math:`u_M` (V): a sample with :math:`|u| \ge u_M` is saturated.
    quantum : dict
        ``{"base_position": q_b, "tip_position": q_t}`` (m); the deflection is the
        difference of two quantised readings.
    ranges : dict
        ``{"base_position": (lo, hi), "tip_deflection": (lo, hi)}``: a reading at or beyond
        an end is clipped by the sensor.
    period_samples, beam_start, analysis_start : int
        The excitation's period, first sample of the broadband part, first averaged sample.
    signal : str
    band : (float, float)
        Hz.
    stabiliser : str
    source : str
    """

    t: np.ndarray
    u: np.ndarray
    r: np.ndarray
    p_ref: np.ndarray
    base_position: np.ndarray
    tip_deflection: np.ndarray
    sample_rate: float
    input_limit: float
    quantum: dict
    ranges: dict
    period_samples: int
    beam_start: int
    analysis_start: int
    signal: str = ""
    band: tuple[float, float] = (0.0, 0.0)
    stabiliser: str = ""
    source: str = "<memory>"
    extra: dict = field(default_factory=dict)

    @property
    def n(self) -> int:
        return len(self.t)

    @property
    def periods(self) -> int:
        return (self.n - self.analysis_start) // self.period_samples

    def column(self, name: str) -> np.ndarray:
        return getattr(self, name)


def _fmt(v) -> str:
    if isinstance(v, tuple):
        return ",".join(repr(float(x)) for x in v)
    if isinstance(v, float):
        return repr(v)
    return str(v)


def write_log(log: RigLog, path: str | Path) -> Path:
    """Write ``log`` to ``path`` (atomically) in the format of :func:`read_log`: CSV, or
    MATLAB (``.mat``: one variable per column, ``units`` and ``header`` as rows of text, the
    header lines as in the CSV)."""
    path = Path(path)
    head = {"sample_rate": float(log.sample_rate), "input_limit": float(log.input_limit),
            "quantum.base_position": float(log.quantum["base_position"]),
            "quantum.tip_position": float(log.quantum["tip_position"]),
            "range.base_position": tuple(log.ranges["base_position"]),
            "range.tip_deflection": tuple(log.ranges["tip_deflection"]),
            "excitation.period_samples": int(log.period_samples),
            "excitation.beam_start": int(log.beam_start),
            "excitation.analysis_start": int(log.analysis_start),
            "excitation.signal": log.signal, "excitation.band": tuple(log.band),
            "stabiliser": log.stabiliser}
    if path.suffix.lower() == ".mat":
        from scipy.io import savemat

        mat = {c: log.column(c) for c in LOG_COLUMNS}
        mat.update(format=LOG_FORMAT, columns=np.array(LOG_COLUMNS, dtype=object),
                   units=np.array(LOG_UNITS, dtype=object),
                   header=np.array([f"# {k} = {_fmt(v)}" for k, v in head.items()],
                                   dtype=object))
        with atomic_write(path, "wb") as fh:
            savemat(fh, mat)
        return path
    data = np.column_stack([log.column(c) for c in LOG_COLUMNS])
    with atomic_write(path, "w", newline="\n") as fh:
        fh.write(LOG_FORMAT + "\n")
        for k, v in head.items():
            fh.write(f"# {k} = {_fmt(v)}\n")
        fh.write(",".join(LOG_COLUMNS) + "\n")
        fh.write(",".join(LOG_UNITS) + "\n")
        np.savetxt(fh, data, fmt="%.17g", delimiter=",")
    return path


def _parse_header(lines, src):
    head = {}
    for ln in lines:
        body = ln[1:].strip()
        if "=" not in body:
            continue
        k, _, v = body.partition("=")
        head[k.strip()] = v.strip()
    for k, req in HEADER_KEYS.items():
        if req and k not in head:
            raise LogError(f"{src}: header key '{k}' is missing (a line '# {k} = ...')")
    out = {}

    def num(k, integer=False, positive=True):
        try:
            v = float(head[k])
        except ValueError:
            raise LogError(f"{src}: header {k} = {head[k]!r}: must be a number") from None
        if not math.isfinite(v) or (positive and v <= 0) or (not positive and v < 0):
            raise LogError(f"{src}: header {k} = {head[k]!r}: must be finite and "
                           f"{'> 0' if positive else '>= 0'}")
        if integer:
            if v != int(v):
                raise LogError(f"{src}: header {k} = {head[k]!r}: must be an integer")
            return int(v)
        return v

    def pair(k):
        try:
            lo, hi = (float(x) for x in head[k].split(","))
        except ValueError:
            raise LogError(f"{src}: header {k} = {head[k]!r}: must be LO,HI") from None
        if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
            raise LogError(f"{src}: header {k} = {head[k]!r}: must be finite with LO < HI")
        return (lo, hi)

    out["sample_rate"] = num("sample_rate")
    out["input_limit"] = num("input_limit")
    out["quantum"] = {"base_position": num("quantum.base_position", positive=False),
                      "tip_position": num("quantum.tip_position", positive=False)}
    out["ranges"] = {"base_position": pair("range.base_position"),
                     "tip_deflection": pair("range.tip_deflection")}
    out["period_samples"] = num("excitation.period_samples", integer=True)
    out["beam_start"] = num("excitation.beam_start", integer=True, positive=False)
    out["analysis_start"] = num("excitation.analysis_start", integer=True, positive=False)
    out["signal"] = head.get("excitation.signal", "")
    out["band"] = pair("excitation.band") if "excitation.band" in head else (0.0, 0.0)
    out["stabiliser"] = head.get("stabiliser", "")
    return out


def read_log(path: str | Path) -> RigLog:
    """Read and validate a log (:func:`validate_log`).

    The file: a first line :data:`LOG_FORMAT`; header lines ``# key = value`` with the keys
    of :data:`HEADER_KEYS`; a row of column names (:data:`LOG_COLUMNS`, any order, extra
    columns ignored); a row of units (:data:`LOG_UNITS`); then one row per sample.

    Raises
    ------
    LogError
        Naming the file, the column or header key, the sample (0-based, as the data row
        after the unit row) and the condition.
    """
    src = str(path)
    if Path(path).suffix.lower() == ".mat":
        return _read_mat(path)
    try:
        fh = open(path, encoding="utf-8")
    except OSError as exc:
        raise LogError(f"{src}: cannot be read ({exc.strerror})") from None
    with fh:
        try:
            first = fh.readline().rstrip("\n")
            if first.strip() != LOG_FORMAT:
                raise LogError(f"{src}: line 1 = {first[:60]!r}: must be {LOG_FORMAT!r}")
            header = []
            line = fh.readline()
            while line.startswith("#"):
                header.append(line.rstrip("\n"))
                line = fh.readline()
            names = [c.strip() for c in line.strip().split(",")]
            units = [c.strip() for c in fh.readline().strip().split(",")]
            body = fh.read()
        except UnicodeDecodeError as exc:
            raise LogError(f"{src}: not UTF-8 text (byte {exc.start})") from None
    meta = _parse_header(header, src)
    for c in LOG_COLUMNS:
        if c not in names:
            raise LogError(f"{src}: column '{c}' is missing (columns: {', '.join(names)})")
    if len(units) != len(names) or any(u == "" for u in units):
        missing = [n for n, u in zip(names, units + [""] * len(names)) if u == ""]
        raise LogError(f"{src}: the unit row must give a unit for every column; missing for "
                       f"'{missing[0] if missing else names[len(units)]}'")
    for c, unit in zip(LOG_COLUMNS, LOG_UNITS):
        got = units[names.index(c)]
        if got != unit:
            raise LogError(f"{src}: column '{c}' has unit {got!r}: must be {unit!r}")
    rows = body.splitlines()
    data = np.empty((len(rows), len(names)))
    try:
        data = np.loadtxt(rows, delimiter=",", ndmin=2) if rows else np.empty((0, len(names)))
    except ValueError:
        for k, row in enumerate(rows):
            cells = row.split(",")
            if len(cells) != len(names):
                raise LogError(f"{src}: sample {k}: {len(cells)} values, must be "
                               f"{len(names)}") from None
            for name, cell in zip(names, cells):
                try:
                    float(cell)
                except ValueError:
                    raise LogError(f"{src}: column '{name}', sample {k}: {cell.strip()!r} is "
                                   "not a number") from None
        raise
    if data.shape[1] != len(names):
        raise LogError(f"{src}: {data.shape[1]} values per sample, must be {len(names)}")
    cols = {c: np.ascontiguousarray(data[:, names.index(c)]) for c in LOG_COLUMNS}
    log = RigLog(**cols, source=src, **meta)
    validate_log(log)
    return log


def _read_mat(path) -> RigLog:
    """The ``.mat`` form of :func:`write_log`, checked like the CSV."""
    from scipy.io import loadmat

    src = str(path)
    try:
        mat = loadmat(path, squeeze_me=True)
    except (OSError, ValueError) as exc:
        raise LogError(f"{src}: cannot be read as a MATLAB file ({exc})") from None

    def text(key):
        if key not in mat:
            raise LogError(f"{src}: variable '{key}' is missing")
        return [str(x).strip() for x in np.atleast_1d(mat[key])]

    if text("format") != [LOG_FORMAT]:
        raise LogError(f"{src}: variable 'format' must be {LOG_FORMAT!r}")
    meta = _parse_header(text("header"), src)
    names, units = text("columns"), text("units")
    if len(units) != len(names) or any(u == "" for u in units):
        raise LogError(f"{src}: variable 'units' must give a unit for every column")
    cols = {}
    for c, unit in zip(LOG_COLUMNS, LOG_UNITS):
        if c not in names or c not in mat:
            raise LogError(f"{src}: column '{c}' is missing")
        if units[names.index(c)] != unit:
            raise LogError(f"{src}: column '{c}' has unit {units[names.index(c)]!r}: must be "
                           f"{unit!r}")
        cols[c] = np.ascontiguousarray(np.atleast_1d(mat[c]), dtype=float)
    if len({len(v) for v in cols.values()}) != 1:
        raise LogError(f"{src}: the columns have different lengths")
    log = RigLog(**cols, source=src, **meta)
    validate_log(log)
    return log


def validate_log(log: RigLog, band: tuple[float, float] | None = None) -> None:
    """Check a log: finite values, a strictly increasing regular time at ``sample_rate``,
    no saturated input, no clipped sensor, an excitation layout that fits, and enough
    averaged periods (>= 4) with a frequency resolution finer than half the band's lower
    edge.

    Raises
    ------
    LogError
        Naming the column and the sample.
    """
    src = log.source
    n = log.n
    for c in LOG_COLUMNS:
        v = log.column(c)
        bad = np.flatnonzero(~np.isfinite(v))
        if len(bad):
            raise LogError(f"{src}: column '{c}', sample {bad[0]}: {float(v[bad[0]])!r} is not "
                           "finite")
    if n < 2:
        raise LogError(f"{src}: {n} samples: a log needs at least 2")
    dt = 1.0 / log.sample_rate
    d = np.diff(log.t)
    bad = np.flatnonzero(d <= 0)
    if len(bad):
        k = bad[0] + 1
        raise LogError(f"{src}: column 't', sample {k}: t = {log.t[k]!r} <= t[{k - 1}] = "
                       f"{log.t[k - 1]!r}: time must increase")
    bad = np.flatnonzero(np.abs(d - dt) > TIME_TOLERANCE * dt)
    if len(bad):
        k = bad[0] + 1
        raise LogError(f"{src}: column 't', sample {k}: interval {d[k - 1]!r} s differs from "
                       f"1/sample_rate = {dt!r} s by more than {TIME_TOLERANCE:g} (irregular "
                       "time)")
    bad = np.flatnonzero(np.abs(log.u) >= log.input_limit)
    if len(bad):
        k = bad[0]
        raise LogError(f"{src}: column 'u', sample {k}: |u| = {abs(log.u[k]):.6g} V reaches "
                       f"input_limit = {log.input_limit:g} V (saturated input)")
    for c in ("base_position", "tip_deflection"):
        lo, hi = log.ranges[c]
        v = log.column(c)
        bad = np.flatnonzero((v <= lo) | (v >= hi))
        if len(bad):
            k = bad[0]
            raise LogError(f"{src}: column '{c}', sample {k}: {float(v[k])!r} m at the sensor "
                           f"range [{lo:g}, {hi:g}] m (clipped sensor)")
    P, b0, a0 = log.period_samples, log.beam_start, log.analysis_start
    if not (0 <= b0 <= a0 < n) or (a0 - b0) % P:
        raise LogError(f"{src}: header excitation.beam_start = {b0}, analysis_start = {a0}, "
                       f"period_samples = {P}: must satisfy 0 <= beam_start <= analysis_start < "
                       f"{n} samples with a whole number of periods between them")
    band = band or log.band
    periods = (n - a0) // P
    if periods < 4:
        raise LogError(f"{src}: column 't', sample {n - 1}: the log ends after {periods} "
                       f"averaged period(s) of {P} samples from sample {a0}: needs >= 4 (too "
                       "short; the variances come from the scatter over periods)")
    if band[0] > 0 and log.sample_rate / P > band[0] / 2:
        raise LogError(f"{src}: header excitation.period_samples = {P}: resolution "
                       f"{log.sample_rate / P:g} Hz must be <= half the band's lower edge "
                       f"{band[0]:g} Hz (too short for the band)")
    if band[1] >= log.sample_rate / 2:
        raise LogError(f"{src}: header excitation.band = {band}: above the Nyquist frequency "
                       f"{log.sample_rate / 2:g} Hz")
