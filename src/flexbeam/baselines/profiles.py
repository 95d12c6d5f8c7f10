"""Base reference profiles: trapezoidal (time-optimal for a double integrator), chopped ramp,
input-shaped (ZV/ZVD) and jerk-limited (Ruckig)."""

from __future__ import annotations

from functools import lru_cache
from itertools import repeat
from typing import Callable

import numpy as np

__all__ = ["Profile", "trapezoid", "chopped_ramp", "shaped", "zv_impulses", "zvd_impulses",
           "jerk_limited"]

#: t -> (position, velocity, acceleration)
Profile = Callable[[float], tuple[float, float, float]]


def _squares(a: np.ndarray) -> np.ndarray:
    """``a**2`` element by element as Python floats compute it (libm ``pow``; numpy squares
    by multiplying, which differs in the last bit for about 1 value in 1000).

    ``numpy.power`` with an exponent array (not a scalar, which numpy turns into a
    multiplication) calls libm's ``pow`` per element where numpy has no SIMD ``pow`` of its
    own (it has one with SVML on AVX-512): used where :func:`_power_is_libm`'s probe finds
    the two equal, 5x faster than a Python call per element."""
    if _power_is_libm():
        return np.power(a, np.full(len(a), 2.0))
    return np.fromiter(map(pow, a.tolist(), repeat(2.0)), dtype=float, count=len(a))


@lru_cache(maxsize=1)
def _power_is_libm() -> bool:
    """Whether ``numpy.power(x, 2.0 array)`` equals Python's ``x ** 2.0`` on 16 384 values
    spread over 40 binary orders (3 ms once a process; a different ``pow`` differs from
    libm's on far more than one value in 10 000)."""
    rng = np.random.default_rng(20261222)
    x = rng.uniform(-1.0, 1.0, 16384) * 2.0 ** rng.integers(-30, 10, 16384)
    want = np.fromiter(map(pow, x.tolist(), repeat(2.0)), dtype=float, count=len(x))
    return np.power(x, np.full(len(x), 2.0)).tobytes() == want.tobytes()


def _sorted_cut(tau: np.ndarray, lo: float, hi: float):
    """For a non-decreasing ``tau``: ``(i, j)`` with ``tau <= lo`` exactly on ``[:i]`` and
    ``tau >= hi`` exactly on ``[max(i, j):]``; None when ``tau`` is not sorted (or has NaN)."""
    if len(tau) < 2 or not bool(np.all(tau[1:] >= tau[:-1])):
        return None
    return (int(np.searchsorted(tau, lo, side="right")),
            int(np.searchsorted(tau, hi, side="left")))


def _rest_to_rest(p0: float, p1: float, t0: float, T: float, moving,
                  moving_many=None) -> Profile:
    """A profile at rest at ``p0`` before ``t0`` and at ``p1`` after ``t0 + T``; in between
    ``moving(tau)`` with ``tau = t - t0``.

    ``f.samples(t)`` evaluates it on an array of times, ``(len(t), 3)``: with ``moving_many``
    (the same arithmetic on arrays, so the same values as ``f`` sample by sample), else by
    calling ``f``. For times in order the three parts are slices (no masks) and the array
    is stored by columns (a transposed ``(3, len(t))`` array)."""
    def f(t: float):
        tau = t - t0
        if tau <= 0:
            return p0, 0.0, 0.0
        if tau >= T:
            return p1, 0.0, 0.0
        return moving(tau)

    def parts(t: np.ndarray):
        """For times in order: ``(i, k, mid)``, the profile at ``p0`` on ``[:i]``, moving on
        ``[i:k]`` (``mid``, ``(k - i, 3)``) and at ``p1`` on ``[k:]``; else None."""
        tau = np.asarray(t, dtype=float) - t0
        cut = _sorted_cut(tau, 0.0, T) if moving_many is not None else None
        if cut is None:
            return None
        i, j = cut
        return i, max(i, j), (moving_many(tau[i:j]) if j > i else np.zeros((0, 3)))

    def samples(t: np.ndarray) -> np.ndarray:
        t = np.asarray(t, dtype=float)
        cut = parts(t)
        if cut is not None:          # times in order: the three parts are slices
            i, k, mid = cut          # (built by columns: each one contiguous)
            cols = np.zeros((3, len(t)))
            cols[0, :i] = p0
            cols[0, k:] = p1
            cols[:, i:k] = mid.T
            return cols.T
        out = np.zeros((len(t), 3))
        tau = t - t0
        before, after = tau <= 0, tau >= T
        out[before, 0] = p0
        out[after & ~before, 0] = p1
        mid = ~before & ~after
        if mid.any():
            out[mid] = (moving_many(tau[mid]) if moving_many is not None
                        else np.array([moving(x) for x in tau[mid]], dtype=float))
        return out
    f.duration = T
    f.samples = samples
    f.parts = parts
    f.rest_positions = (p0, p1)
    return f


def trapezoid(p0: float, p1: float, t0: float, vmax: float, amax: float) -> Profile:
    r"""Rest-to-rest move with :math:`|\dot p| \le v_{max}`, :math:`|\ddot p| \le a_{max}`:
    accelerate, coast, decelerate (triangular when the distance is short); the time-optimal
    profile for a double integrator with these limits ([30] of the paper)."""
    D = p1 - p0
    s = 1.0 if D >= 0 else -1.0
    D = abs(D)
    ta = min(vmax / amax, np.sqrt(D / amax))
    va = amax * ta
    tc = (D - amax * ta**2) / va if va > 0 else 0.0
    T = 2 * ta + tc

    def moving(tau: float):
        if tau < ta:
            return p0 + s * 0.5 * amax * tau**2, s * amax * tau, s * amax
        if tau < ta + tc:
            return p0 + s * (0.5 * amax * ta**2 + va * (tau - ta)), s * va, 0.0
        r = T - tau
        return p1 - s * 0.5 * amax * r**2, s * amax * r, -s * amax

    def moving_many(tau: np.ndarray) -> np.ndarray:
        out = np.empty((len(tau), 3))
        cut = _sorted_cut(tau, -np.inf, ta)       # acceleration on [:j], in order
        if cut is not None:
            j = cut[1]
            k = max(j, int(np.searchsorted(tau, ta + tc, side="left")))
            acc, coast, dec = slice(0, j), slice(j, k), slice(k, len(tau))
        else:
            acc, coast = tau < ta, (tau >= ta) & (tau < ta + tc)
            dec = ~acc & ~coast
        a = tau[acc]
        out[acc, 0] = p0 + s * 0.5 * amax * _squares(a)
        out[acc, 1] = s * amax * a
        out[acc, 2] = s * amax
        c = tau[coast]
        out[coast, 0] = p0 + s * (0.5 * amax * ta**2 + va * (c - ta))
        out[coast, 1] = s * va
        out[coast, 2] = 0.0
        r = T - tau[dec]
        out[dec, 0] = p1 - s * 0.5 * amax * _squares(r)
        out[dec, 1] = s * amax * r
        out[dec, 2] = -s * amax
        return out
    return _rest_to_rest(p0, p1, t0, T, moving, moving_many)


def chopped_ramp(p0: float, p1: float, t0: float, slope: float) -> Profile:
    """The C2 command: a ramp of ``slope`` m/s from p0 to p1, then held."""
    T = abs(p1 - p0) / slope
    s = np.sign(p1 - p0)

    def moving_many(tau):
        return np.column_stack([p0 + s * slope * tau, np.full(len(tau), s * slope),
                                np.zeros(len(tau))])
    return _rest_to_rest(p0, p1, t0, T, lambda tau: (p0 + s * slope * tau, s * slope, 0.0),
                         moving_many)


def zv_impulses(omega: float, zeta: float) -> tuple[np.ndarray, np.ndarray]:
    r"""Zero-vibration shaper: amplitudes :math:`[1, K]/(1+K)` at :math:`[0, T_d/2]`,
    :math:`K = e^{-\zeta\pi/\sqrt{1-\zeta^2}}`, :math:`T_d = 2\pi/(\omega\sqrt{1-\zeta^2})`."""
    K = np.exp(-zeta * np.pi / np.sqrt(1 - zeta**2))
    Td = 2 * np.pi / (omega * np.sqrt(1 - zeta**2))
    return np.array([1.0, K]) / (1 + K), np.array([0.0, Td / 2])


def zvd_impulses(omega: float, zeta: float) -> tuple[np.ndarray, np.ndarray]:
    """Zero-vibration-derivative shaper: :math:`[1, 2K, K^2]/(1+K)^2` at :math:`[0, T_d/2, T_d]`."""
    K = np.exp(-zeta * np.pi / np.sqrt(1 - zeta**2))
    Td = 2 * np.pi / (omega * np.sqrt(1 - zeta**2))
    return np.array([1.0, 2 * K, K**2]) / (1 + K) ** 2, np.array([0.0, Td / 2, Td])


def shaped(base: Profile, amplitudes: np.ndarray, delays: np.ndarray) -> Profile:
    """Convolve a profile with an impulse sequence (the sum of delayed, scaled copies)."""
    p_start = base(-np.inf)[0]

    def f(t: float):
        p = v = a = 0.0
        for A, d in zip(amplitudes, delays):
            pi, vi, ai = base(t - d)
            p += A * (pi - p_start)
            v += A * vi
            a += A * ai
        return p_start + p, v, a

    def samples(t: np.ndarray) -> np.ndarray:
        r"""The same sums on arrays (in the same order: the same values as ``f``).

        For times in order and a rest-to-rest base, each delayed copy adds only where it
        has left ``p0``: before, its terms are :math:`A \cdot 0 = \pm 0`, which leave a sum
        started at +0.0 unchanged (such a sum is never -0.0), and after its end the position
        term is the one value :math:`A(p_1 - p_0)`."""
        t = np.asarray(t, dtype=float)
        p, v, a = np.zeros(len(t)), np.zeros(len(t)), np.zeros(len(t))
        cuts = ([base.parts(t - d) for d in delays] if hasattr(base, "parts")
                and base.rest_positions[0] == p_start else [None])
        if all(c is not None for c in cuts):
            p1 = base.rest_positions[1]
            for A, (i, k, mid) in zip(amplitudes, cuts):
                p[i:k] += A * (mid[:, 0] - p_start)
                v[i:k] += A * mid[:, 1]
                a[i:k] += A * mid[:, 2]
                p[k:] += A * (p1 - p_start)
            return np.vstack((p_start + p, v, a)).T
        for A, d in zip(amplitudes, delays):
            b = base.samples(t - d)
            p += A * (b[:, 0] - p_start)
            v += A * b[:, 1]
            a += A * b[:, 2]
        return np.vstack((p_start + p, v, a)).T      # by columns, as the base's
    f.duration = getattr(base, "duration", 0.0) + float(delays[-1])
    f.samples = samples
    return f


def jerk_limited(p0: float, p1: float, t0: float, vmax: float, amax: float, jmax: float
                 ) -> Profile:
    """Time-optimal jerk-limited rest-to-rest move computed by Ruckig."""
    from ruckig import InputParameter, Result, Ruckig, Trajectory

    otg = Ruckig(1)
    inp = InputParameter(1)
    inp.current_position, inp.current_velocity, inp.current_acceleration = [p0], [0.0], [0.0]
    inp.target_position, inp.target_velocity, inp.target_acceleration = [p1], [0.0], [0.0]
    inp.max_velocity, inp.max_acceleration, inp.max_jerk = [vmax], [amax], [jmax]
    traj = Trajectory(1)
    res = otg.calculate(inp, traj)
    if res not in (Result.Working, Result.Finished):
        raise RuntimeError(f"Ruckig could not plan {p0} -> {p1}: {res}")
    def moving(tau: float):
        p, v, a = traj.at_time(tau)
        return p[0], v[0], a[0]
    return _rest_to_rest(p0, p1, t0, traj.duration, moving)
