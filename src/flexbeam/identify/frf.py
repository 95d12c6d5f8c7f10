"""Frequency responses of the periodic excitation: H1 averaged over periods, with variances."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .log import RigLog

__all__ = ["FrequencyResponse", "periodic_frf", "excited_lines", "log_responses"]


@dataclass(frozen=True)
class FrequencyResponse:
    r"""A frequency response :math:`G(f_k)` from ``x`` to ``y`` at the excited lines.

    Attributes
    ----------
    frequency : ndarray
        Hz.
    value : ndarray, complex
    variance : ndarray
        :math:`\operatorname{var}\hat G(f_k)` (complex variance, :math:`E|\hat G-G|^2`).
    coherence : ndarray
        :math:`|S_{rx}|^2/(S_{rr}S_{xx})` of the instrument and the input.
    spectra : tuple or None
        ``(x, y, var_x, var_y, cov_yx)``: means over the periods of :math:`X_p/R_p` and
        :math:`Y_p/R_p` and the sample (co)variances of those means.
    periods : int
        Averaged periods.
    name : str
    """

    frequency: np.ndarray
    value: np.ndarray
    variance: np.ndarray
    coherence: np.ndarray
    periods: int
    name: str = ""
    spectra: tuple | None = None

    @property
    def has_spectra(self) -> bool:
        """Whether :attr:`spectra` holds the per-line means and (co)variances
        ``(x, y, var_x, var_y, cov_yx)`` of the period-wise responses to ``r``."""
        return self.spectra is not None

    @property
    def omega(self) -> np.ndarray:
        return 2 * np.pi * self.frequency

    @property
    def std(self) -> np.ndarray:
        return np.sqrt(self.variance)


def _periods(log: RigLog, v: np.ndarray) -> np.ndarray:
    P = log.period_samples
    m = log.periods
    return v[log.analysis_start:log.analysis_start + m * P].reshape(m, P)


def excited_lines(log: RigLog, band: tuple[float, float] | None = None,
                  floor: float = 1e-3) -> np.ndarray:
    """Indices of the DFT lines (of one period) in ``band`` (default the log's) where the
    excitation's amplitude is at least ``floor`` times its largest."""
    P = log.period_samples
    R = np.abs(np.fft.rfft(log.r[log.analysis_start:log.analysis_start + P]))
    f = np.fft.rfftfreq(P, 1.0 / log.sample_rate)
    lo, hi = band or log.band
    if hi <= 0:
        lo, hi = f[1], f[-1]
    return np.flatnonzero((f >= lo) & (f <= hi) & (R >= floor * R.max()) & (f > 0))


def periodic_frf(log: RigLog, x: np.ndarray, y: np.ndarray, lines: np.ndarray | None = None,
                 name: str = "") -> FrequencyResponse:
    r"""H1 estimate from ``x`` to ``y`` with the excitation ``r`` as instrument, averaged
    over the log's periods (Welch with a rectangular window of one period and no overlap,
    which has no leakage for a periodic excitation in steady state):

    .. math::

        \hat G(f_k) = \frac{\hat S_{ry}(f_k)}{\hat S_{rx}(f_k)}
        = \frac{\sum_p R_p^* Y_p}{\sum_p R_p^* X_p},
        \qquad
        \widehat{\operatorname{var}}\,\hat G = \frac{m}{m-1}
        \frac{\sum_p |R_p^*(Y_p - \hat G X_p)|^2}{|\sum_p R_p^* X_p|^2}

    The instrument makes the estimate consistent in closed loop (the noise that the
    stabiliser feeds back into ``x`` is uncorrelated with ``r``); the variance is the
    sandwich (linearised) estimate from the scatter over the ``m`` periods.
    """
    R = np.fft.rfft(_periods(log, log.r), axis=1)
    X = np.fft.rfft(_periods(log, x), axis=1)
    Y = np.fft.rfft(_periods(log, y), axis=1)
    if lines is None:
        lines = excited_lines(log)
    R, X, Y = R[:, lines], X[:, lines], Y[:, lines]
    m = R.shape[0]
    Srx = np.sum(np.conj(R) * X, axis=0)
    Sry = np.sum(np.conj(R) * Y, axis=0)
    G = Sry / Srx
    e = np.conj(R) * (Y - G * X)
    var = m / (m - 1) * np.sum(np.abs(e) ** 2, axis=0) / np.abs(Srx) ** 2
    coh = np.abs(Srx) ** 2 / (np.sum(np.abs(R) ** 2, axis=0) * np.sum(np.abs(X) ** 2, axis=0))
    f = np.fft.rfftfreq(log.period_samples, 1.0 / log.sample_rate)[lines]
    # per-period responses to r (r is periodic: R_p is the same in every period), their means
    # and the (co)variances of the means, for the sample maximum-likelihood fit
    xp, yp = X / R, Y / R
    xm, ym = xp.mean(axis=0), yp.mean(axis=0)
    dx, dy = xp - xm, yp - ym
    spectra = (xm, ym, np.sum(np.abs(dx) ** 2, axis=0) / (m - 1) / m,
               np.sum(np.abs(dy) ** 2, axis=0) / (m - 1) / m,
               np.sum(dy * np.conj(dx), axis=0) / (m - 1) / m)
    return FrequencyResponse(frequency=f, value=G, variance=var, coherence=coh, periods=m,
                             spectra=spectra,
                             name=name)


def log_responses(log: RigLog) -> dict[str, FrequencyResponse]:
    """The three responses of a log: ``base_to_tip`` (:math:`p_b \\to w`, the paper's
    Fig. 4, whose poles are the clamped modes), ``input_to_base`` (:math:`u\\to p_b`) and
    ``input_to_tip`` (:math:`u \\to w`). The base signal is :math:`p_b - p_r`: the
    carrier's constant-speed ramp is not periodic, and having no acceleration it moves no
    mode, so :math:`W = G\\,(P_b - P_r)` holds as :math:`W = G P_b` does."""
    lines = excited_lines(log)
    base = log.base_position - log.p_ref    # the carrier's ramp (no acceleration) removed
    return {"base_to_tip": periodic_frf(log, base, log.tip_deflection, lines, "base_to_tip"),
            "input_to_base": periodic_frf(log, log.u, base, lines, "input_to_base"),
            "input_to_tip": periodic_frf(log, log.u, log.tip_deflection, lines,
                                         "input_to_tip")}
