"""Modal fit of the base-to-tip response: omega_i, zeta_i and participation per mode."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .frf import FrequencyResponse
from .stage import CONFIDENCE, simultaneous_level

__all__ = ["ModalFit", "fit_modes", "modal_response"]


def modal_response(omega_axis, omega, zeta, participation, residual=0.0) -> np.ndarray:
    r"""The base-to-tip response of (6) with the base as input,

    .. math::

        \frac{W}{P_b}(s) = -\sum_i \frac{r_i\,s^2}{s^2 + 2\zeta_i\omega_i s + \omega_i^2}
        - c\,s^2, \qquad r_i = \varphi_i(L)\,M_{qi}

    at :math:`s = j\omega`; :math:`c` stands for the modes above the fitted ones.
    """
    s = 1j * np.asarray(omega_axis, dtype=float)[:, None]
    om, ze, r = (np.asarray(v, dtype=float)[None, :] for v in (omega, zeta, participation))
    return -np.sum(r * s**2 / (s**2 + 2 * ze * om * s + om**2), axis=1) - residual * s[:, 0]**2


@dataclass(frozen=True)
class ModalFit:
    r"""Weighted least-squares fit of :func:`modal_response`.

    Attributes
    ----------
    omega, zeta, participation : ndarray, (N,)
        rad/s, -, -.
    residual : float
        :math:`c` (s^2).
    covariance : ndarray
        Of ``[omega, zeta, participation, c]``, from the Jacobian at the optimum, scaled by
        the reduced chi-square.
    omega_interval, zeta_interval, participation_interval : ndarray, (N, 2)
        Each family (the N frequencies, the N damping ratios, the N participations) holds
        together at ``CONFIDENCE``: each interval at
        :func:`~flexbeam.identify.stage.simultaneous_level` ``(N)``.
    chi2_reduced : float
        :math:`\chi^2/\nu` of the weighted residuals (about 1 when the model and the FRF
        variances are right).
    lines : int
        Frequency lines fitted.
    """

    omega: np.ndarray
    zeta: np.ndarray
    participation: np.ndarray
    residual: float
    covariance: np.ndarray
    omega_interval: np.ndarray
    zeta_interval: np.ndarray
    participation_interval: np.ndarray
    chi2_reduced: float
    lines: int

    @property
    def modes(self) -> int:
        return len(self.omega)

    def response(self, omega_axis) -> np.ndarray:
        return modal_response(omega_axis, self.omega, self.zeta, self.participation,
                              self.residual)


def _linear(w, G, sd, omega, zeta):
    """Participations and c by weighted linear least squares for given omega, zeta."""
    s = 1j * w[:, None]
    A = np.column_stack([-(s**2 / (s**2 + 2 * zeta * omega * s + omega**2)), -(s[:, 0] ** 2)])
    Aw = A / sd[:, None]
    Ar = np.vstack([Aw.real, Aw.imag])
    br = np.r_[(G / sd).real, (G / sd).imag]
    x, *_ = np.linalg.lstsq(Ar, br, rcond=None)
    cost = float(np.sum((Ar @ x - br) ** 2))
    return x[:-1], float(x[-1]), cost


def _initial(frf: FrequencyResponse, modes: int, prior=None):
    """Peaks of the lower confidence bound :math:`|\\hat G| - 2\\sigma` (so that noise
    spikes between modes do not count): the highest near each ``prior`` frequency (within
    +-30 %) when given, else the ``modes`` most prominent ones (linear scale); refined one
    mode at a time on a grid of frequency and damping with the participations solved
    linearly."""
    from scipy.signal import find_peaks

    w, G, sd = frf.omega, frf.value, frf.std
    low = np.maximum(np.abs(G) - 2 * sd, 1e-3 * np.abs(G))
    mag = np.log(low)
    pk, prop = find_peaks(low, prominence=0.0)
    if prior is not None and len(prior) >= modes:
        best = []
        for wp in prior[:modes]:
            near = pk[np.abs(w[pk] - wp) <= 0.3 * wp]
            if len(near) == 0:
                raise ValueError(f"--modes = {modes}: no resonance peak of the base-to-tip "
                                 f"response within 30 % of the prior {wp:g} rad/s")
            best.append(near[np.argmax(mag[near])])
        best = np.array(best)
    else:
        if len(pk) < modes:
            raise ValueError(f"--modes = {modes}: the base-to-tip response shows only "
                             f"{len(pk)} resonance peak(s) in {frf.frequency[0]:g}-"
                             f"{frf.frequency[-1]:g} Hz")
        best = pk[np.argsort(prop["prominences"])[::-1][:modes]]
    omega = np.sort(w[best])
    zeta = np.full(modes, 0.01)
    dw = w[1] - w[0] if len(w) > 1 else 1.0
    for _ in range(2):
        for i in range(modes):
            grid_w = omega[i] + dw * np.linspace(-1.0, 1.0, 21)
            grid_z = np.geomspace(3e-4, 0.1, 25)
            best_c, best_wz = np.inf, (omega[i], zeta[i])
            for wi in grid_w:
                for zi in grid_z:
                    o, z = omega.copy(), zeta.copy()
                    o[i], z[i] = wi, zi
                    _, _, c = _linear(w, G, sd, o, z)
                    if c < best_c:
                        best_c, best_wz = c, (wi, zi)
            omega[i], zeta[i] = best_wz
    r, c, _ = _linear(w, G, sd, omega, zeta)
    return omega, zeta, r, c


def fit_modes(frf: FrequencyResponse, modes: int, prior=None) -> ModalFit:
    r"""Fit ``modes`` modes to the base-to-tip response ``frf``.

    Starting values: the peaks of :math:`|\hat G| - 2\sigma` near the ``prior``
    frequencies (rad/s, e.g. the config's) or the most prominent ones, refined mode by mode on a
    grid (frequency within one line, damping 3e-4 to 0.1) with the participations and
    :math:`c` solved by linear least squares; then all :math:`3N+1` parameters by
    Levenberg-Marquardt on the sample maximum-likelihood residuals (real and imaginary
    parts)

    .. math::

        e_k = \frac{\bar y_k - G(\omega_k)\bar x_k}{\sqrt{\sigma^2_{y,k}
              + |G(\omega_k)|^2\sigma^2_{x,k} - 2\,\Re(\bar G(\omega_k)\sigma_{yx,k})}}

    with the period means and (co)variances of :attr:`FrequencyResponse.spectra`, which
    stay consistent where the base's SNR is low (the ratio :math:`\bar y/\bar x` does not);
    without them, on :math:`(\hat G - G)/\sigma`.
    The covariance is :math:`s^2 \frac{m-2}{m-3} (J^TJ)^{-1}` with :math:`s^2 = \chi^2/\nu`
    and :math:`m` the averaged periods: the weights are sample variances from :math:`m`
    periods, which inflates the covariance by :math:`(m-2)/(m-3)` over the one with known
    variances (the sample maximum-likelihood estimator: Schoukens, Pintelon, Vandersteen,
    Guillaume, Automatica 33(6), 1997). At the truth the SML cost per line has the mean
    :math:`(m-1)/(m-2)` of an :math:`F(2, 2(m-1))` variable, so :math:`s^2` measures the
    bias of the sample-variance weights in :math:`J^TJ` and the product is the
    :math:`(m-1)/(m-3)` of the theory (model errors raise :math:`s^2` further).
    Intervals are :math:`\pm z\,\sigma` (normal) with :math:`z` at the level
    :func:`~flexbeam.identify.stage.simultaneous_level` ``(N)``: each of the families
    :math:`\omega_{1..N}`, :math:`\zeta_{1..N}`, :math:`r_{1..N}` holds together at
    :data:`CONFIDENCE` (the certificate uses all frequencies at once).
    """
    from scipy.optimize import least_squares
    from scipy.stats import norm

    w, G, sd = frf.omega, frf.value, frf.std
    omega0, zeta0, r0, c0 = _initial(frf, modes, prior)
    N = modes
    scale = np.r_[omega0, np.maximum(zeta0, 1e-3), np.abs(r0) + 1e-3, abs(c0) + 1e-9]

    if frf.has_spectra:
        xm, ym, vx, vy, cyx = frf.spectra

        def res(p):
            x = p * scale
            Gm = modal_response(w, x[:N], x[N:2 * N], x[2 * N:3 * N], x[3 * N])
            den = vy + np.abs(Gm) ** 2 * vx - 2 * np.real(np.conj(Gm) * cyx)
            e = (ym - Gm * xm) / np.sqrt(np.maximum(den, 1e-300))
            return np.r_[e.real, e.imag] * np.sqrt(2.0)
    else:
        def res(p):
            x = p * scale
            e = (G - modal_response(w, x[:N], x[N:2 * N], x[2 * N:3 * N], x[3 * N])) / sd
            return np.r_[e.real, e.imag] * np.sqrt(2.0)

    p0 = np.r_[omega0, zeta0, r0, c0] / scale
    sol = least_squares(res, p0, method="lm", xtol=1e-12, ftol=1e-12)
    x = sol.x * scale
    band = (w[0], w[-1])
    for i in range(N):
        if not (band[0] <= x[i] <= band[1] and 0 < x[N + i] < 1):
            raise ValueError(f"--modes = {modes}: mode {i + 1} fits at omega = {x[i]:.5g} "
                             f"rad/s, zeta = {x[N + i]:.3g}, not a resonance in the band "
                             f"{band[0]:.5g}-{band[1]:.5g} rad/s (fewer modes in the data?)")
    Js = sol.jac                                   # in the scaled parameters
    nu = len(sol.fun) - len(x)
    chi2 = float(np.sum(sol.fun**2)) / nu
    m = frf.periods
    sml = (m - 2) / (m - 3) if m > 3 else np.inf   # weights from sample variances
    cov = np.linalg.inv(Js.T @ Js) * chi2 * sml * np.outer(scale, scale)
    var = np.diag(cov)
    close = np.diff(np.sort(x[:N])) < 2 * (w[1] - w[0]) if N > 1 else np.zeros(0, bool)
    if not np.all(np.isfinite(var) & (var > 0)) or np.any(close):
        raise ValueError(f"--modes = {modes}: the fit is not identifiable (modes at "
                         f"{', '.join(f'{v:.5g}' for v in x[:N])} rad/s, two within two lines "
                         "or a singular covariance): the data show fewer modes")
    sdp = np.sqrt(var)
    z = norm.ppf(0.5 + simultaneous_level(N, CONFIDENCE) / 2)
    order = np.argsort(x[:N])
    lo_w, hi_w = x[:N][order] - z * sdp[:N][order], x[:N][order] + z * sdp[:N][order]
    r, sr = x[2 * N:3 * N], sdp[2 * N:3 * N]
    if np.any(hi_w[:-1] >= lo_w[1:]) or np.any(np.abs(r) <= z * sr):
        raise ValueError(f"--modes = {modes}: the fit is not identifiable (modes at "
                         f"{', '.join(f'{v:.5g}' for v in x[:N])} rad/s: two frequency "
                         "intervals overlap or a participation is not distinct from 0): the "
                         "data show fewer modes")

    def iv(a, b):
        return np.column_stack([x[a:b] - z * sdp[a:b], x[a:b] + z * sdp[a:b]])

    return ModalFit(omega=x[:N], zeta=x[N:2 * N], participation=x[2 * N:3 * N],
                    residual=float(x[3 * N]), covariance=cov, omega_interval=iv(0, N),
                    zeta_interval=iv(N, 2 * N), participation_interval=iv(2 * N, 3 * N),
                    chi2_reduced=chi2, lines=len(w))
