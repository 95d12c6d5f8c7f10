"""Stage identification: k/M_b, b/M_b and Coulomb friction by least squares on filtered data."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .log import RigLog

__all__ = ["StageFit", "fit_stage", "stage_regression", "STAGE_CUTOFF_FRACTION", "CONFIDENCE",
           "simultaneous_level"]

#: Low-pass cut-off of the stage fit as a fraction of the first mode's frequency: below it
#: the beam moves as a rigid body and the base sees the whole mass M_b.
STAGE_CUTOFF_FRACTION = 0.35
#: Two-sided confidence level of every family of intervals: the N frequencies, the N damping
#: ratios, the N participations, the stage's ratios (each family holds jointly,
#: :func:`simultaneous_level`).
CONFIDENCE = 0.95


def simultaneous_level(count: int, confidence: float = CONFIDENCE) -> float:
    r"""Level of each of ``count`` two-sided intervals that hold together with probability
    at least ``confidence`` (Šidák, "Rectangular confidence regions for the means of
    multivariate normal distributions", JASA 62, 1967):

    .. math::

        \gamma = c^{1/n}, \qquad
        P\Big(\bigcap_{i=1}^n |\hat\theta_i-\theta_i| \le z_\gamma\sigma_i\Big)
        \ge \prod_i P(|\hat\theta_i-\theta_i| \le z_\gamma\sigma_i) = c

    for normal estimates with any correlation (Šidák's inequality; equality when they are
    independent). The certificate and the campaign use a family together (every
    frequency inside its ``frequency_uncertainty`` at once), so it is the family that is
    declared at ``confidence``; each interval alone then holds with :math:`\gamma`
    (0.983 for three modes at 0.95).
    """
    if isinstance(count, bool) or not isinstance(count, (int, np.integer)) or count < 1:
        raise ValueError(f"count = {count!r}: must be an integer >= 1")
    return float(confidence) ** (1.0 / int(count))


@dataclass(frozen=True)
class StageFit:
    r"""Least-squares fit of the stage equation (32) with the beam rigid,

    .. math::

        \ddot p_b = \theta_1 u - \theta_2 \dot p_b - \theta_3 \operatorname{sgn}\dot p_b,
        \qquad \theta = (k/M_b,\; b/M_b,\; F_c/M_b)

    Attributes
    ----------
    theta : ndarray, (3,)
        Estimates (1/(V s^2) m, 1/s, m/s^2).
    covariance : ndarray, (3, 3)
        Newey-West (HAC) covariance of ``theta``.
    interval : ndarray, (3, 2)
        Intervals ``[low, high]`` that hold together at ``CONFIDENCE``.
    cutoff : float
        Low-pass cut-off (Hz).
    samples : int
        Samples in the regression (after decimation and the velocity threshold).
    residual_rms : float
        m/s^2.
    """

    theta: np.ndarray
    covariance: np.ndarray
    interval: np.ndarray
    cutoff: float
    samples: int
    residual_rms: float

    @property
    def k_over_mass(self) -> float:
        return float(self.theta[0])

    @property
    def b_over_mass(self) -> float:
        return float(self.theta[1])

    @property
    def coulomb_over_mass(self) -> float:
        return float(self.theta[2])


def fit_stage(log: RigLog, first_mode_hz: float, coulomb: bool = True) -> StageFit:
    r"""Fit :class:`StageFit` (:func:`stage_regression` at the cut-off
    :data:`STAGE_CUTOFF_FRACTION` times ``first_mode_hz``).

    The interval of each parameter combines the noise (Newey-West, Student-t at the level
    :func:`simultaneous_level` of the family of ``2`` or ``3`` ratios) and the
    sensitivity to the analysis: half-width :math:`\sqrt{(t\,\sigma)^2 + \Delta^2}` with
    :math:`\Delta` the change of the estimate when the cut-off is halved (what the filter
    lets through of the beam's reaction and of the friction's switching is model error
    that the residuals do not show as noise).
    """
    from scipy.stats import t as student

    fc = STAGE_CUTOFF_FRACTION * first_mode_hz
    theta, cov, n, rms = stage_regression(log, fc, coulomb)
    theta2, *_ = stage_regression(log, fc / 2, coulomb)
    m = 3 if coulomb else 2
    z = student.ppf(0.5 + simultaneous_level(m) / 2, n - m)
    half = np.sqrt(z**2 * np.diag(cov) + (theta - theta2) ** 2)
    return StageFit(theta=theta, covariance=cov,
                    interval=np.column_stack([theta - half, theta + half]), cutoff=fc,
                    samples=n, residual_rms=rms)


def stage_regression(log: RigLog, fc: float, coulomb: bool = True):
    r"""Fit :class:`StageFit` on the whole log.

    The base position and the input are filtered by the same zero-phase fourth-order
    Butterworth low-pass at :data:`STAGE_CUTOFF_FRACTION` times ``first_mode_hz`` (the
    first mode's frequency from the modal fit or the prior config), which keeps the
    relation linear in :math:`\theta` while removing the beam's reaction
    :math:`M_q^T\ddot q` (attenuated by the filter, and by :math:`(\omega/\omega_i)^2` in
    the quasi-static part) and the quantisation noise. Velocity and acceleration are
    central differences of the filtered position; they are paired with the mean
    :math:`(u_{k-1}+u_k)/2`, which makes the second difference of a zero-order-hold double
    integrator exact. The sign term is the filtered sign of the filtered velocity, and
    samples with :math:`|\dot p_b|` below 5 % of its peak (reversals, where the stage may
    stick, and the slow carrier of the beam part) and a quarter cut-off period either side
    are left out. The regression runs on samples decimated to 8 per cut-off period; its
    covariance is the Newey-West estimator with as many lags (8) as one cut-off period holds
    (residuals are correlated by the filter and by model error). Raises ``ValueError`` when
    fewer than 10 samples per parameter remain or, with ``coulomb``, fewer than 10 % of
    them move the rarer way (the Coulomb term needs strokes both ways).
    """
    from scipy.signal import butter, sosfiltfilt

    fs = log.sample_rate
    dt = 1.0 / fs
    sos = butter(4, fc, fs=fs, output="sos")
    u_mid = np.r_[log.u[0], 0.5 * (log.u[1:] + log.u[:-1])]
    p = sosfiltfilt(sos, log.base_position)
    uf = sosfiltfilt(sos, u_mid)
    v = np.gradient(p, dt)
    a = np.zeros_like(p)
    a[1:-1] = (p[2:] - 2 * p[1:-1] + p[:-2]) / dt**2
    s = sosfiltfilt(sos, np.sign(v))
    edge = int(round(3 * fs / fc))                      # filter transients at the ends
    keep = np.zeros(len(p), dtype=bool)
    keep[edge:len(p) - edge] = True
    slow = np.abs(v) <= 0.05 * np.max(np.abs(v[keep]))
    # and a quarter cut-off period either side: the filter spreads a stuck stage's force
    near = np.convolve(slow.astype(float), np.ones(2 * int(0.25 * fs / fc) + 1), "same") > 0
    keep &= ~near
    step = max(1, int(fs / (8 * fc)))
    idx = np.flatnonzero(keep)[::step]
    cols = [uf[idx], -v[idx]] + ([-s[idx]] if coulomb else [])
    X = np.column_stack(cols)
    y = a[idx]
    both = min(np.mean(v[idx] > 0), np.mean(v[idx] < 0)) if len(idx) else 0.0
    if len(y) < 10 * X.shape[1] or np.linalg.matrix_rank(X) < X.shape[1] or (
            coulomb and both < 0.1):
        raise ValueError(f"{log.source}: column 'base_position': {len(y)} usable samples of "
                         f"stage motion below {fc:.3g} Hz (>= {10 * X.shape[1]} needed): the "
                         f"log has no stage part with strokes both ways ({both:.0%} of them the "
                         "rarer way, >= 10 % needed) to fit k/M_b, b/M_b and F_c/M_b")
    theta, *_ = np.linalg.lstsq(X, y, rcond=None)
    e = y - X @ theta
    n, m = X.shape
    lags = 8
    Xe = X * e[:, None]
    S = Xe.T @ Xe
    for L in range(1, lags + 1):
        G = Xe[L:].T @ Xe[:-L]
        S += (1 - L / (lags + 1)) * (G + G.T)
    XtX_inv = np.linalg.inv(X.T @ X)
    cov = XtX_inv @ S @ XtX_inv * n / (n - m)
    if not coulomb:
        theta, cov = np.r_[theta, 0.0], np.pad(cov, ((0, 1), (0, 1)))
    return theta, cov, n, float(np.sqrt(np.mean(e**2)))
