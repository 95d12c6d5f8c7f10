"""Clamped-mass Euler-Bernoulli beam: frequency equation (4), mode shapes (3), normalisation (5)."""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np

from ..config import Beam, Stage

__all__ = [
    "frequency_function",
    "frequency_roots",
    "mode_shape_unscaled",
    "mode_shape_curvature_unscaled",
    "BeamModes",
    "beam_modes",
]


def frequency_function(beta, tip_mass_ratio: float):
    r"""Left side of the frequency equation (4) divided by :math:`\cosh\beta`.

    .. math::

        f(\beta) = \operatorname{sech}\beta + \cos\beta
                   + \mu\beta\,(\cos\beta\tanh\beta - \sin\beta),
        \qquad \mu = \frac{m}{\rho L}

    The roots are those of (4); the scaling removes the :math:`e^\beta` growth so that no
    overflow occurs for large :math:`\beta`.
    """
    b = np.asarray(beta, dtype=float)
    sech = np.exp(-b) * 2.0 / (1.0 + np.exp(-2.0 * b))
    return sech + np.cos(b) + tip_mass_ratio * b * (np.cos(b) * np.tanh(b) - np.sin(b))


def frequency_roots(tip_mass_ratio: float, count: int) -> np.ndarray:
    r"""The first ``count`` positive roots :math:`\beta_i` of the frequency equation (4).

    Sign changes of the scaled :func:`frequency_function` are bracketed on a grid of step
    :math:`\pi/64` (roots are about :math:`\pi` apart) and refined by Brent's method to
    machine precision.

    Parameters
    ----------
    tip_mass_ratio : float
        :math:`\mu = m/(\rho L) \ge 0`.
    count : int
        Number of roots, >= 1.
    """
    if not (np.isfinite(tip_mass_ratio) and tip_mass_ratio >= 0):
        raise ValueError(f"tip_mass_ratio = {tip_mass_ratio!r}: must be finite and >= 0")
    if count < 1:
        raise ValueError(f"count = {count!r}: must be >= 1")
    if "scipy.optimize" in sys.modules:
        return _frequency_roots(float(tip_mass_ratio), int(count))
    # a process that has not imported scipy.optimize (0.2 s) yet, e.g. `flexbeam simulate`:
    # the roots from the persistent cache (flexbeam.cache), keyed on the inputs, this file
    # and scipy's version; a campaign's many truths (once scipy.optimize is in) are not kept
    from ..cache import cached_arrays, distribution_version

    return cached_arrays("frequency-roots", (float(tip_mass_ratio), int(count),
                                             distribution_version("scipy")), (Path(__file__),),
                         lambda: {"beta": _frequency_roots(float(tip_mass_ratio),
                                                           int(count))})["beta"]


def _frequency_roots(tip_mass_ratio: float, count: int) -> np.ndarray:
    """:func:`frequency_roots` computed (valid inputs).

    The grid's sign changes are found on the whole grid at once and taken in order (the
    same brackets as a walk along it); Brent's method refines each on
    :func:`_frequency_scalar`, the same values as :func:`frequency_function` one point at a
    time where this process's probe found them equal, else on :func:`frequency_function`."""
    from scipy.optimize import brentq   # 0.2 s of import: only when used

    f = _scalar_frequency_function()
    roots: list[float] = []
    step = np.pi / 64
    lo = 1e-6
    f_lo = float(frequency_function(lo, tip_mass_ratio))
    while len(roots) < count:
        grid = lo + step * np.arange(1, 257)
        vals = frequency_function(grid, tip_mass_ratio)
        prev_x = np.r_[lo, grid[:-1]]
        prev_f = np.r_[f_lo, vals[:-1]]
        for i in np.flatnonzero((vals == 0.0) | (prev_f * vals < 0)):
            if vals[i] == 0.0:
                roots.append(float(grid[i]))
            else:
                roots.append(brentq(f, float(prev_x[i]), float(grid[i]),
                                    args=(tip_mass_ratio,), xtol=1e-15,
                                    rtol=4 * np.finfo(float).eps, maxiter=200))
            if len(roots) == count:
                break
        lo, f_lo = float(grid[-1]), float(vals[-1])
    return np.array(roots[:count])


def _frequency_scalar(b: float, tip_mass_ratio: float) -> float:
    """:func:`frequency_function` at one point from Python floats: ``math``'s exp, cos and sin
    (libm, as numpy's float64 loops call it on this machine) and numpy's tanh (numpy's own
    SIMD code, which differs from libm's)."""
    e1 = math.exp(-b)
    sech = e1 * 2.0 / (1.0 + math.exp(-2.0 * b))
    c = math.cos(b)
    return sech + c + tip_mass_ratio * b * (c * float(np.tanh(b)) - math.sin(b))


@lru_cache(maxsize=1)
def _scalar_frequency_function():
    """:func:`_frequency_scalar` when it gives :func:`frequency_function`'s bits on a probe
    (1056 points of [0, 64] and two tip-mass ratios against the array, 48 against scalar
    calls; 3 ms), else :func:`frequency_function` itself: where numpy's exp, cos or sin are
    not libm's (e.g. SIMD builds on AVX-512) the scalar form would move the roots' last
    bits, and such implementations differ on far more than one point in a thousand."""
    rng = np.random.default_rng(20261222)
    x = np.r_[rng.uniform(0.0, 64.0, 1024), rng.uniform(0.0, 1e-3, 32)]
    for mu in (0.0, 0.37):
        ref = frequency_function(x, mu)
        if any(_frequency_scalar(float(v), mu) != float(r) for v, r in zip(x, ref)):
            return frequency_function
        if any(_frequency_scalar(float(v), mu) != float(frequency_function(float(v), mu))
               for v in x[:48]):
            return frequency_function
    return _frequency_scalar


def _sigma(beta: float) -> float:
    """sigma = (cosh b + cos b) / (sinh b + sin b), written with e^{-b} only (no overflow)."""
    e1 = np.exp(-beta)
    return (1.0 + e1 * e1 + 2.0 * e1 * np.cos(beta)) / (1.0 - e1 * e1 + 2.0 * e1 * np.sin(beta))


def _tail(beta: float, xi):
    r"""(1 - sigma) sinh(xi) for 0 <= xi <= beta, from bounded factors.

    .. math::

        (1-\sigma)\sinh\xi = \frac{(\sin\beta - \cos\beta - e^{-\beta})
        (e^{\xi-\beta} - e^{-\xi-\beta})}{1 - e^{-2\beta} + 2e^{-\beta}\sin\beta}
    """
    e1 = np.exp(-beta)
    num = np.sin(beta) - np.cos(beta) - e1
    den = 1.0 - e1 * e1 + 2.0 * e1 * np.sin(beta)
    return num * (np.exp(xi - beta) - np.exp(-xi - beta)) / den


def mode_shape_unscaled(beta: float, s):
    r"""Mode shape (3) without the factor :math:`a_i`, at :math:`s = x/L \in [0, 1]`.

    .. math::

        \psi(\xi) = \cosh\xi - \cos\xi - \sigma(\sinh\xi - \sin\xi), \quad \xi = \beta s,
        \quad \sigma = \frac{\cosh\beta + \cos\beta}{\sinh\beta + \sin\beta}

    evaluated as :math:`e^{-\xi} + (1-\sigma)\sinh\xi - \cos\xi + \sigma\sin\xi` with
    :math:`(1-\sigma)\sinh\xi` built from bounded factors, so that no large terms cancel for
    high modes. The ratio :math:`\sigma` comes from the zero-moment condition at the tip, which
    a point tip mass does not change; the mass enters through :math:`\beta` only.
    """
    xi = beta * np.asarray(s, dtype=float)
    return np.exp(-xi) + _tail(beta, xi) - np.cos(xi) + _sigma(beta) * np.sin(xi)


def mode_shape_curvature_unscaled(beta: float, s):
    r"""Second derivative :math:`d^2\psi/d\xi^2` of the unscaled shape (multiply by
    :math:`a_i \beta^2/L^2` for :math:`\varphi_i''(x)`).

    .. math:: \psi''(\xi) = \cosh\xi + \cos\xi - \sigma(\sinh\xi + \sin\xi)
    """
    xi = beta * np.asarray(s, dtype=float)
    return np.exp(-xi) + _tail(beta, xi) + np.cos(xi) - _sigma(beta) * np.sin(xi)


def _gauss_nodes(beta_max: float):
    """Composite Gauss-Legendre nodes/weights on [0, 1], fine enough for shapes up to beta_max."""
    return _gauss_panels(max(8, int(np.ceil(beta_max / np.pi)) * 4))


@lru_cache(maxsize=16)
def _gauss_panels(panels: int):
    """:func:`_gauss_nodes` on ``panels`` equal panels, remembered (read-only arrays)."""
    xg, wg = _legendre_16()
    edges = np.linspace(0.0, 1.0, panels + 1)
    h = np.diff(edges)
    s = (edges[:-1, None] + 0.5 * h[:, None] * (xg[None, :] + 1.0)).ravel()
    w = (0.5 * h[:, None] * wg[None, :]).ravel()
    s.flags.writeable = False
    w.flags.writeable = False
    return s, w


@lru_cache(maxsize=1)
def _legendre_16():
    """``numpy.polynomial.legendre.leggauss(16)``: nodes and weights on [-1, 1]. A process
    that has not imported numpy.polynomial (5-7 ms), e.g. ``flexbeam simulate``, reads them
    from the persistent cache (:func:`flexbeam.cache.cached_arrays`, keyed on numpy's
    version and this file)."""
    if "numpy.polynomial" in sys.modules:
        return np.polynomial.legendre.leggauss(16)
    from ..cache import cached_arrays

    def compute():
        xg, wg = np.polynomial.legendre.leggauss(16)
        return {"x": xg, "w": wg}

    value = cached_arrays("gauss-legendre", (16,), (Path(__file__),), compute)
    return value["x"], value["w"]


@dataclass(frozen=True)
class BeamModes:
    r"""The first ``count`` modes of the clamped beam with a point tip mass (section II).

    .. math::

        \varphi_i(x) = a_i\,\psi(\beta_i x / L), \qquad
        \int_0^L \rho\varphi_i^2\,dx + m\varphi_i(L)^2 = 1 \quad (5)

        \omega_i = \frac{\beta_i^2}{L^2}\sqrt{\frac{EI}{\rho}}, \qquad
        M_{qi} = \rho\int_0^L\varphi_i\,dx + m\varphi_i(L), \qquad M_b = M + m + \rho L

    Attributes
    ----------
    beta : ndarray
        Roots :math:`\beta_i` of (4).
    amplitude : ndarray
        Normalisation constants :math:`a_i > 0` of (5).
    omega_theory : ndarray
        :math:`\omega_i` from the beam parameters (rad/s).
    omega : ndarray
        Frequencies used by the model: measured values where given, else theory (rad/s).
    damping : ndarray
        Damping ratios :math:`\xi_i`.
    phi_tip : ndarray
        :math:`\varphi_i(L)` (1/sqrt(kg)).
    Mq : ndarray
        :math:`M_{qi}` (sqrt(kg)).
    Mb : float
        :math:`M_b` (kg).
    length : float
        :math:`L` (m).
    """

    beta: np.ndarray
    amplitude: np.ndarray
    omega_theory: np.ndarray
    omega: np.ndarray
    damping: np.ndarray
    phi_tip: np.ndarray
    Mq: np.ndarray
    Mb: float
    length: float

    @property
    def count(self) -> int:
        return len(self.beta)

    def shape(self, i: int, x):
        """:math:`\\varphi_i(x)` for mode ``i`` (0-based) at positions ``x`` (m)."""
        return self.amplitude[i] * mode_shape_unscaled(self.beta[i], np.asarray(x) / self.length)

    def curvature(self, i: int, x):
        """:math:`\\varphi_i''(x)` (1/(m^2 sqrt(kg))), e.g. for strain at the base."""
        b = self.beta[i]
        return (self.amplitude[i] * (b / self.length) ** 2
                * mode_shape_curvature_unscaled(b, np.asarray(x) / self.length))


def beam_modes(beam: Beam, stage: Stage, count: int) -> BeamModes:
    """Compute :class:`BeamModes` for ``count`` modes (measured frequencies override theory).

    Raises
    ------
    ValueError
        If ``count < 1``.
    """
    if count < 1:
        raise ValueError(f"count = {count!r}: must be >= 1")
    return _beam_modes(beam, stage, int(count))


@lru_cache(maxsize=64)
def _beam_modes(beam: Beam, stage: Stage, count: int) -> BeamModes:
    """:func:`beam_modes`, remembered for the (frozen, hashable) beam and stage: a campaign
    case asks for the same truth three times. The arrays are read-only (shared)."""
    rho, L, m = beam.linear_density, beam.length, beam.tip_mass
    beta = frequency_roots(beam.tip_mass_ratio, count)
    s, w = _gauss_nodes(float(beta[-1]))
    amp, phi_tip, Mq = [], [], []
    for b in beta:
        psi = mode_shape_unscaled(b, s)
        psi_tip = float(mode_shape_unscaled(b, 1.0))
        norm = rho * L * float(w @ (psi * psi)) + m * psi_tip**2
        a = 1.0 / np.sqrt(norm)
        amp.append(a)
        phi_tip.append(a * psi_tip)
        Mq.append(a * (rho * L * float(w @ psi) + m * psi_tip))
    omega_theory = beta**2 / L**2 * np.sqrt(beam.youngs_modulus * beam.second_moment / rho)
    omega = omega_theory.copy()
    k = min(count, len(beam.measured_frequencies))
    omega[:k] = beam.measured_frequencies[:k]
    damping = np.array([beam.damping_ratio(i) for i in range(count)])
    arrays = dict(beta=beta, amplitude=np.array(amp), omega_theory=omega_theory, omega=omega,
                  damping=damping, phi_tip=np.array(phi_tip), Mq=np.array(Mq))
    for a in arrays.values():
        a.flags.writeable = False
    return BeamModes(**arrays, Mb=stage.mass + m + rho * L, length=L)
