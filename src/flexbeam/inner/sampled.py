"""The inner loop sampled at its real rate: the level it actually reaches (a seeded worst-case search)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..model.plant import zoh
from .law import InnerLawParameters, sigma

__all__ = ["SampledInvariance", "sampled_invariant_level", "resonant_disturbance",
           "SAMPLED_STARTS", "SAMPLED_HORIZON", "SAMPLED_SUBSTEPS", "SAMPLED_REFINE_ROUNDS",
           "SAMPLED_RESONANT_TIME"]

#: Defaults of the search (one place).
SAMPLED_STARTS = 3000
SAMPLED_HORIZON = 60          # inner samples followed from each start (12 ms at 5 kHz)
SAMPLED_SUBSTEPS = 4          # V is also evaluated at these points inside each sample
SAMPLED_REFINE_ROUNDS = 3     # local refinements around the worst starts
SAMPLED_RESONANT_TIME = 1.0   # s of persistent resonant disturbance followed from rest
SAMPLED_RESONANT_MAX_SAMPLES = 25_000
SAMPLED_RESONANT_FACTORS = (0.85, 0.9, 0.95, 1.0, 1.05, 1.1, 1.15)
SAMPLED_RESONANT_PHASES = 4


@dataclass(frozen=True)
class SampledInvariance:
    r"""How far the sampled loop leaves :math:`\Omega` in the worst case found.

    .. math::

        \rho = \max_{z_0,\hat\Delta_0,\ k,\ \tau\in[0,T]}
            \frac{V(z(kT+\tau))}{c_2},\qquad c_1 \le V(z_0) \le c_2,\ |\hat\Delta_0|\le\bar d

    along the exact ZOH solution of :math:`\dot z = Az + B(-\sigma(z_k) - \hat\Delta_k +
    \Delta'_k)` with the law held over each sample, for two families of disturbances:

    - the greedy adversary :math:`\Delta'_k = d\,\operatorname{sign}(z_k^TPB)`, from starts in
      the band :math:`[c_1, c_2]` (every excursion crosses it at a sample), followed a few
      milliseconds;
    - persistent resonant disturbances, :math:`d\sin` and :math:`d\,\operatorname{sign}\sin`
      at frequencies around the lightly damped closed-loop pair, from rest, followed about a
      second. They pump the sampled loop over many cycles, which the greedy one does not
      (docs/paper-notes.md N20).

    :math:`\rho` is a lower estimate of the true supremum (a search, not a proof).

    Attributes
    ----------
    ratio : float
        :math:`\rho` (``<= 1``: no sample found outside :math:`\Omega`).
    worst_z0 : ndarray
        Start of the worst trajectory.
    worst_delta_hat0 : float
    worst_time : float
        When the maximum is reached after the start (s).
    worst_disturbance : str
        ``"adversarial"`` or e.g. ``"square 11.52 Hz, phase 1.571"``.
    worst_frequency, worst_phase : float
        Of the worst resonant disturbance (``nan`` for the adversarial family).
    sample_period : float
    starts : int
        Trajectories followed in total.
    """

    ratio: float
    worst_z0: np.ndarray
    worst_delta_hat0: float
    worst_time: float
    sample_period: float
    starts: int
    worst_disturbance: str = "adversarial"
    worst_kind: str = "adversarial"
    worst_frequency: float = float("nan")
    worst_phase: float = float("nan")


def resonant_disturbance(kind: str, amplitude: float, frequency: float, phase: float, t):
    """:math:`A\sin(2\pi f t + \varphi)` (``"sine"``) or its sign times A (``"square"``)."""
    s = np.sin(2 * np.pi * frequency * np.asarray(t, float) + phase)
    return amplitude * (s if kind == "sine" else np.sign(s))


def _run(p: InnerLawParameters, Phi, Gam, d, z, dh, horizon, substeps, forcing=None):
    """Follow the rows of ``z``; return the peak V of each and its time index. The
    disturbance is ``d sign(z'PB)``, or ``forcing[k]`` (one value per row) when given."""
    peak = np.einsum("ki,ij,kj->k", z, p.P, z)
    when = np.zeros(len(z))
    for k in range(horizon):
        sig, _, zPB, _, _ = sigma(p, z)
        dist = d * np.sign(zPB) if forcing is None else forcing[k]
        u = -sig - (dh if p.integrator else 0.0) + dist
        for j, (Ph, Ga) in enumerate(zip(Phi, Gam)):
            zj = z @ Ph.T + np.outer(u, Ga)
            Vj = np.einsum("ki,ij,kj->k", zj, p.P, zj)
            better = Vj > peak
            peak = np.where(better, Vj, peak)
            when = np.where(better, k + (j + 1) / len(Phi), when)
        z = zj
        if p.integrator:
            dh = np.clip(dh + p.dt * 2.0 * p.integrator_gain * zPB, -p.integrator_bound,
                         p.integrator_bound)
    return peak, when


def sampled_invariant_level(p: InnerLawParameters, A, B, disturbance_bound: float, *,
                            sample_period: float | None = None, starts: int = SAMPLED_STARTS,
                            horizon: int = SAMPLED_HORIZON, substeps: int = SAMPLED_SUBSTEPS,
                            refine_rounds: int = SAMPLED_REFINE_ROUNDS, seed: int = 0
                            ) -> SampledInvariance:
    r"""Search the worst excursion of :math:`V` for the law sampled every ``sample_period``.

    Parameters
    ----------
    p : InnerLawParameters
        The law (its ``dt`` is the sample period unless ``sample_period`` is given).
    A, B : ndarray
        Controller model.
    disturbance_bound : float
        :math:`d` (V).
    starts, horizon, substeps, refine_rounds, seed
        Size of the seeded search: random starts in the band :math:`c_1 \le V \le c_2`
        (uniform directions in :math:`P`-coordinates, uniform level and
        :math:`\hat\Delta_0`), followed ``horizon`` samples, :math:`V` checked at ``substeps``
        points per sample; then ``refine_rounds`` rounds of perturbations around the worst.

    Returns
    -------
    SampledInvariance
    """
    T = float(p.dt if sample_period is None else sample_period)
    if not T > 0:
        raise ValueError(f"sample_period = {T!r}: must be > 0")
    if starts < 1 or horizon < 1 or substeps < 1:
        raise ValueError(f"starts = {starts}, horizon = {horizon}, substeps = {substeps}: "
                         f"must all be >= 1")
    A = np.asarray(A, float)
    B = np.asarray(B, float).reshape(len(A), 1)
    n = len(A)
    pairs = [zoh(A, B, T * (j + 1) / substeps) for j in range(substeps)]
    Phi = [a for a, _ in pairs]
    Gam = [b[:, 0] for _, b in pairs]
    L = np.linalg.cholesky(p.P)
    rng = np.random.default_rng(seed)
    dbar = p.integrator_bound if p.integrator else 0.0

    def band(m):
        y = rng.normal(size=(m, n))
        y /= np.linalg.norm(y, axis=1, keepdims=True)
        v = rng.uniform(p.c1, p.c2, m)
        return np.linalg.solve(L.T, (y * np.sqrt(v)[:, None]).T).T, rng.uniform(-dbar, dbar, m)

    z0, dh0 = band(starts)
    peak, when = _run(p, Phi, Gam, disturbance_bound, z0, dh0, horizon, substeps)
    total = starts
    keep = max(1, starts // 20)
    scale = 0.05
    for _ in range(refine_rounds):
        best = np.argsort(peak)[-keep:]
        zc = np.repeat(z0[best], 10, axis=0)
        zc = zc * (1.0 + scale * rng.normal(size=zc.shape))
        Vc = np.einsum("ki,ij,kj->k", zc, p.P, zc)
        zc *= np.sqrt(np.clip(Vc, p.c1, p.c2) / Vc)[:, None]     # back into the band
        dc = np.clip(np.repeat(dh0[best], 10) + scale * max(dbar, 1e-12) * rng.normal(
            size=len(zc)), -dbar, dbar)
        pc, wc = _run(p, Phi, Gam, disturbance_bound, zc, dc, horizon, substeps)
        z0, dh0 = np.vstack([z0, zc]), np.concatenate([dh0, dc])
        peak, when = np.concatenate([peak, pc]), np.concatenate([when, wc])
        total += len(zc)
        scale *= 0.5
    if not np.all(np.isfinite(peak)):
        raise FloatingPointError("sampled_invariant_level: a trajectory is not finite")
    i = int(np.argmax(peak))
    best = dict(ratio=float(peak[i] / p.c2), worst_z0=z0[i].copy(),
                worst_delta_hat0=float(dh0[i]), worst_time=float(when[i] * T))

    # persistent resonant disturbances from rest
    ev = np.linalg.eigvals(A - B @ p.K[None, :])
    pairs = ev[ev.imag > 0]
    if len(pairs):
        w = float(np.abs(pairs[np.argmin(np.abs(pairs.real / np.abs(pairs)))]))
        freqs = w / (2 * np.pi) * np.asarray(SAMPLED_RESONANT_FACTORS)
        phases = np.linspace(0, 2 * np.pi, SAMPLED_RESONANT_PHASES, endpoint=False)
        grid = [(kind, f, ph) for kind in ("sine", "square") for f in freqs for ph in phases]
        steps = int(min(SAMPLED_RESONANT_MAX_SAMPLES, np.ceil(SAMPLED_RESONANT_TIME / T)))
        t = T * np.arange(steps)
        forcing = np.stack([resonant_disturbance(kind, disturbance_bound, f, ph, t)
                            for kind, f, ph in grid], axis=1)
        zr = np.zeros((len(grid), n))
        pr, wr = _run(p, Phi[-1:], Gam[-1:], disturbance_bound, zr, np.zeros(len(grid)), steps,
                      1, forcing)
        if not np.all(np.isfinite(pr)):
            raise FloatingPointError("sampled_invariant_level: a trajectory is not finite")
        total += len(grid)
        j = int(np.argmax(pr))
        if pr[j] / p.c2 > best["ratio"]:
            kind, f, ph = grid[j]
            best = dict(ratio=float(pr[j] / p.c2), worst_z0=zr[j].copy(), worst_delta_hat0=0.0,
                        worst_time=float(wr[j] * T), worst_kind=kind,
                        worst_disturbance=f"{kind} {f:.4g} Hz, phase {ph:.4g}",
                        worst_frequency=float(f), worst_phase=float(ph))
    return SampledInvariance(sample_period=T, starts=total, **best)
