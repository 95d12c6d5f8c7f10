"""Closed-loop metrics per move: settling, peaks, constraint violations, saturation, errors."""

from __future__ import annotations

import numpy as np

from ..config import CONSTRAINED_OUTPUTS, Config

__all__ = ["SETTLING_BAND", "FLOOR_WINDOW", "FLOOR_FACTOR", "HIGH_FREQUENCY_CUTOFF",
           "FLOOR_NOTE", "input_smoothness", "floor_settling", "move_metrics", "run_metrics"]

#: Settling band of the tip position (m): |p_e - p_ed| < 1e-4 and stays.
SETTLING_BAND = 1e-4
#: Share of each move (its last part) over which the steady-state error floor is measured.
FLOOR_WINDOW = 0.2
#: The floor band is this many times the floor (and never narrower than SETTLING_BAND).
FLOOR_FACTOR = 2.0
#: How the report defines the floor-relative settling (one sentence, see floor_settling).
FLOOR_NOTE = (f"settle/floor: the time after which |p_e - p_ed| stays within max({SETTLING_BAND:g} "
              f"m, {FLOOR_FACTOR:g} x floor), the floor being max |p_e - p_ed| over the last "
              f"{FLOOR_WINDOW:.0%} of the move; 'never' when the error still leaves that band in the "
              f"{FLOOR_WINDOW:.0%} of the move just before (the floor is not steady)")
#: Frequency (Hz) above which the input's energy counts as chatter (issue 11's measure).
HIGH_FREQUENCY_CUTOFF = 150.0


def input_smoothness(t, u, window: float = 1.0, cutoff: float = HIGH_FREQUENCY_CUTOFF
                     ) -> dict:
    r"""How smooth the applied input is over the first ``window`` seconds.

    Returns ``total_variation_rate`` :math:`\sum|u_{k+1}-u_k| / \text{window}` (V/s) and
    ``high_frequency_share``: the energy of the spectrum of :math:`u - \bar u` above
    ``cutoff`` over the whole (0 for a constant input).
    """
    t = np.asarray(t, float)
    u = np.asarray(u, float)
    k = int(np.searchsorted(t, t[0] + window - 1e-12))
    k = max(2, min(k, len(u)))
    seg = u[:k]
    dt = float(t[1] - t[0])
    tv = float(np.sum(np.abs(np.diff(seg))) / (k * dt))
    spec = np.abs(np.fft.rfft(seg - seg.mean())) ** 2
    f = np.fft.rfftfreq(k, dt)
    total = float(spec.sum())
    share = float(spec[f > cutoff].sum() / total) if total > 0 else 0.0
    return {"total_variation_rate": tv, "high_frequency_share": share}


def floor_settling(t, e, tolerance: float = SETTLING_BAND, window: float = FLOOR_WINDOW,
                   factor: float = FLOOR_FACTOR) -> dict:
    r"""Settling relative to the error floor that a persistent disturbance leaves.

    For the tracking error :math:`e_k` of one move (samples :math:`k = 0..n-1` at times
    :math:`t_k`), with the tail the last :math:`m = \lceil \text{window}\cdot n\rceil`
    samples:

    .. math::

        F = \max_{k \ge n-m} |e_k|, \qquad B = \max(\text{tolerance},\ \text{factor}\cdot F),
        \qquad j = \max\{k : |e_k| > B\}

    and the settling time is :math:`t_{j+1} - t_0` (0 when no sample leaves :math:`B`).
    :math:`F` is the steady-state floor (the error the disturbance, the friction and the
    sensors keep up once the move's transient has gone); :math:`B` the band. Since the tail
    lies in the band by construction, a transient that has not died out by the tail would
    inflate :math:`F`: the floor counts as steady only when the error also stays in :math:`B`
    over the :math:`m` samples before the tail (:math:`j < n - 2m`); otherwise the settling
    time is None ("never"). With factor 2, a stationary floor passes (two windows of the same
    process have similar peaks) and a decaying ringing fails unless it loses less than half
    its amplitude over ``window`` of the move (mode 1 of the hiwin beam, 0.5 % damping at
    72.5 rad/s, halves in 1.9 s, less than the 3 s window of a 15 s move: a run still ringing
    on it at the end of the move is "never").
    When :math:`F \le \text{tolerance}/\text{factor}`, :math:`B` is the tolerance and the
    settling time is the plain one (:data:`SETTLING_BAND`).

    Returns
    -------
    dict
        ``settling_time_floor`` (s or None), ``error_floor`` :math:`F` (m) and ``floor_band``
        :math:`B` (m).
    """
    t = np.asarray(t, float)
    a = np.abs(np.asarray(e, float))
    n = len(a)
    if n == 0 or len(t) != n:
        raise ValueError(f"t and e: need the same non-zero length (got {len(t)} and {n})")
    if not (0 < window <= 0.5 and factor >= 1 and tolerance > 0):
        raise ValueError(f"window = {window!r}, factor = {factor!r}, tolerance = {tolerance!r}: "
                         "need 0 < window <= 0.5, factor >= 1, tolerance > 0")
    return _floor_settling(t, a, tolerance, window, factor)


def _floor_settling(t: np.ndarray, a: np.ndarray, tolerance: float, window: float,
                    factor: float) -> dict:
    """:func:`floor_settling` on checked inputs, ``a`` the error's magnitude :math:`|e_k|`."""
    n = len(a)
    m = max(1, int(np.ceil(window * n)))
    floor = float(a[n - m:].max())
    band = max(tolerance, factor * floor)
    out = np.flatnonzero(a > band)
    if len(out) == 0:
        settling = 0.0
    elif out[-1] >= n - 2 * m:
        settling = None
    else:
        settling = float(t[out[-1] + 1] - t[0])
    return {"settling_time_floor": settling, "error_floor": floor, "floor_band": band}


#: The outputs whose peak |v| a move reports (``peak_<name>``).
_PEAKS = ("tip_deflection", "tip_deflection_rate", "base_velocity")


def move_metrics(t, log, start: int, stop: int, cfg: Config) -> dict:
    """Metrics of samples ``start:stop`` (one move: from a target change to the next).

    Each array pass is made once: :math:`|e|` serves the settling time, the floor, the
    steady-state error and the IAE, :math:`|u|` the peak input and the saturated samples,
    :math:`|v|` of an output with symmetric bounds its peak and its violations (:math:`v <
    -h` or :math:`v > h` exactly when :math:`|v| > h`, NaN in neither): the same
    element-wise values and the same numpy reductions as one expression each."""
    sl = slice(start, stop)
    tt = t[sl]
    e = log["tip_position"][sl] - log["target"][sl]
    a = np.abs(e)
    outside = np.flatnonzero(a >= SETTLING_BAND)
    if len(outside) == 0:
        settling = 0.0
    elif outside[-1] + 1 < len(e):
        settling = float(tt[outside[-1] + 1] - tt[0])
    else:
        settling = None                               # never settles within the move
    X = cfg.constraints.state
    violations = {}
    mag = {}                          # |v| of the outputs with a peak, computed once
    for k in CONSTRAINED_OUTPUTS:
        lo, hi = X.bounds(k)
        v = log[k][sl]
        if k in _PEAKS and lo == -hi:  # v < -hi or v > hi exactly when |v| > hi
            mag[k] = np.abs(v)
            violations[k] = int(np.count_nonzero(mag[k] > hi))
        else:
            violations[k] = int(np.count_nonzero((v < lo) | (v > hi)))
    peak = {k: float(np.max(mag[k] if k in mag else np.abs(log[k][sl]))) for k in _PEAKS}
    au = np.abs(log["u"][sl])
    dt = float(t[1] - t[0]) if len(t) > 1 else 0.0
    tail = max(1, len(e) // 10)
    start_time, target = float(tt[0]), float(log["target"][start])
    if len(tt) != len(a):
        floor = floor_settling(tt, e)                 # its error for these inputs
    else:
        floor = _floor_settling(np.asarray(tt, float), a, SETTLING_BAND, FLOOR_WINDOW,
                                FLOOR_FACTOR)
    return {
        "start_time": start_time, "target": target,
        "settling_time": settling,
        **floor,
        "peak_tip_deflection": peak["tip_deflection"],
        "peak_tip_deflection_rate": peak["tip_deflection_rate"],
        "peak_base_velocity": peak["base_velocity"],
        "violations": violations,
        "max_abs_input": float(np.max(au)),
        "saturated_samples": int(np.count_nonzero(au > cfg.stage.input_limit)),
        "steady_state_error": float(np.mean(a[-tail:])),
        "iae": float(np.sum(a) * dt),
    }


def run_metrics(result, cfg: Config, smoothness: bool = True) -> dict:
    """Per-move metrics and the run's summary (worst move; violations summed).

    ``smoothness=False`` leaves out :func:`input_smoothness` (its spectrum), which a
    campaign's table does not report; every other entry is the same."""
    t, log = result.t, result.log
    tgt = log["target"]
    changes = np.r_[0, np.flatnonzero(np.diff(tgt) != 0) + 1, len(t)]
    moves = [move_metrics(t, log, a, b, cfg) for a, b in zip(changes[:-1], changes[1:]) if b > a]
    for m in moves:
        for k, v in m.items():
            if isinstance(v, float) and not np.isfinite(v):
                raise FloatingPointError(f"metric {k} is {v}")
    settle = [m["settling_time"] for m in moves]
    summary = {
        "settling_time": None if any(s is None for s in settle) else max(settle),
        "settling_time_floor": (None if any(m["settling_time_floor"] is None for m in moves)
                                else max(m["settling_time_floor"] for m in moves)),
        "error_floor": max(m["error_floor"] for m in moves),
        "peak_tip_deflection": max(m["peak_tip_deflection"] for m in moves),
        "peak_tip_deflection_rate": max(m["peak_tip_deflection_rate"] for m in moves),
        "peak_base_velocity": max(m["peak_base_velocity"] for m in moves),
        "violations": {k: sum(m["violations"][k] for m in moves) for k in CONSTRAINED_OUTPUTS},
        "max_abs_input": max(m["max_abs_input"] for m in moves),
        "saturated_samples": sum(m["saturated_samples"] for m in moves),
        "steady_state_error": max(m["steady_state_error"] for m in moves),
        "iae": sum(m["iae"] for m in moves),
        "moves": moves,
    }
    if smoothness:
        summary.update(input_smoothness(t, log["u_applied"] if "u_applied" in log else log["u"]))
    design = getattr(result, "design", None)
    if design is not None and "V" in log:
        summary["peak_V_over_c2"] = float(np.max(log["V"]) / design.c2)
    explicit = getattr(result, "explicit", None)
    if explicit is not None:
        summary["explicit_law"] = explicit
    return summary
