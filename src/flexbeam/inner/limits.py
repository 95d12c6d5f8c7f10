"""Performance limits of the sampled loop: the smallest worst-case peak any linear law can reach."""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
from scipy import sparse
from scipy.linalg import solve_discrete_are, toeplitz

from ..config import CONSTRAINED_OUTPUTS, Config
from ..model.plant import zoh

__all__ = ["PeakLimit", "peak_limit", "PerformanceLimit", "performance_limit",
           "performance_limit_text", "DEFAULT_LIMIT_HORIZON"]

#: Samples of the closed-loop impulse responses kept in the linear programme. The bound grows
#: with the horizon (a lower bound for every horizon); on the rig 200 samples (40 ms) give 99 %
#: of the 400-sample value (docs/paper-notes.md N40).
DEFAULT_LIMIT_HORIZON = 200


@dataclass(frozen=True)
class PeakLimit:
    r"""The smallest worst-case peak of a signal that a causal linear time-invariant law can
    guarantee, to the first ``horizon`` samples (a lower bound).

    Attributes
    ----------
    value : float
        :math:`\underline{J}_H = \min_Q \sum_j \bar w_j \sum_{k<H} |h^{zj}_k(Q)|` subject to
        :math:`\sum_j \bar w_j \sum_{k<H} |h^{uj}_k(Q)| \le u_M`, with :math:`h^{zj}` the
        closed-loop impulse response from exogenous input :math:`j` (bounded by
        :math:`\bar w_j` sample by sample) to the signal. Every LTI law has a worst-case peak
        of at least this much.
    by_input : ndarray (m,)
        :math:`\bar w_j \sum_{k<H} |h^{zj}_k|` at the optimum, per exogenous input.
    input_peak : ndarray (m,)
        The same for the input :math:`u` (its sum is at most ``input_limit``).
    input_limit : float
    horizon : int
    taps : ndarray (p, H)
        The optimal Youla parameter's first ``horizon`` taps (input per unit of innovation).
    solve_time : float
        Seconds in the linear programme (HiGHS).
    state_feedback, observer_gain : ndarray
        The stabilising pair :math:`F` (n,) and :math:`L` (n, p) that the Youla parameter is
        built on: the optimal law is :math:`\hat x^+ = A\hat x + Bu + Le`,
        :math:`u = -F\hat x + \sum_m Q_m e_{k-m}`, :math:`e = y - C_y\hat x`.
    """

    value: float
    by_input: np.ndarray
    input_peak: np.ndarray
    input_limit: float
    horizon: int
    taps: np.ndarray
    solve_time: float
    state_feedback: np.ndarray
    observer_gain: np.ndarray


def _impulse(A, B, C, D, horizon):
    out = np.zeros((horizon, C.shape[0], B.shape[1]))
    out[0] = D
    M = B.copy()
    for k in range(1, horizon):
        out[k] = C @ M
        M = A @ M
    return out


def _lower_toeplitz(g):
    return sparse.csr_matrix(np.tril(toeplitz(g)))


def peak_limit(A, B, Cy, cz, disturbance_bound: float, noise_bounds, *, input_limit: float,
               horizon: int = DEFAULT_LIMIT_HORIZON, delay: int = 0) -> PeakLimit:
    r"""Lower bound on the worst-case peak of :math:`z = c_z x` over every causal LTI law.

    The plant :math:`x^+ = Ax + B(u + \Delta)`, :math:`y = C_y x + v`, with
    :math:`|\Delta_k| \le d` and :math:`|v_{i,k}| \le \bar v_i`, any shape. Every stabilising
    LTI law :math:`u = K(y)` is an observer-based law with a stable Youla parameter
    :math:`Q` acting on the innovation :math:`e = y - C_y\hat x` (Youla, Kucera):

    .. math::

        \hat x^+ = A\hat x + Bu + Le,\qquad u = -F\hat x + Q e,

    and every closed-loop map is affine in :math:`Q`: :math:`T = T_1 + T_2 Q T_3`. Its first
    :math:`H` samples depend on the first :math:`H` taps of :math:`Q` only (causality), and
    those taps are free, so the linear programme over them, with :math:`|h_k| \le s_k`, gives
    a bound below the true worst case of every law; the input's peak
    :math:`\sum_j \bar w_j \|h^{uj}\|_1` is held below ``input_limit`` the same way (also a
    relaxation). ``delay = 1``: :math:`u_k` uses :math:`y_{k-1}` (:math:`Q_0 = 0`).

    Parameters
    ----------
    A, B : array_like
        Sampled plant (``B`` one column: the input, where the disturbance also acts).
    Cy : array_like (p, n)
        Measured outputs.
    cz : array_like (n,)
        The signal whose peak is bounded.
    disturbance_bound : float
        :math:`d`.
    noise_bounds : array_like (p,)
        :math:`\bar v_i` (half a quantum per sensor).
    input_limit : float
        :math:`u_M`.
    horizon : int
        :math:`H`.
    delay : int
        0 or 1.

    Raises
    ------
    ValueError
        For bad sizes or bounds, a plant that no linear law stabilises from ``Cy``, or if the
        linear programme fails.
    """
    from scipy.optimize import linprog

    A = np.asarray(A, float)
    n = A.shape[0]
    B = np.asarray(B, float).reshape(n)
    Cy = np.atleast_2d(np.asarray(Cy, float))
    cz = np.asarray(cz, float).reshape(n)
    p = Cy.shape[0]
    nb = np.asarray(noise_bounds, float).reshape(p)
    if not disturbance_bound >= 0 or np.any(~(nb >= 0)):
        raise ValueError(f"disturbance_bound = {disturbance_bound}, noise_bounds = {nb}: "
                         "must be >= 0")
    if not input_limit > 0:
        raise ValueError(f"input_limit = {input_limit}: must be > 0")
    if int(horizon) != horizon or horizon < 2:
        raise ValueError(f"horizon = {horizon}: must be an integer >= 2")
    if delay not in (0, 1):
        raise ValueError(f"delay = {delay}: must be 0 or 1")
    H = int(horizon)
    # PBH tests on the modes on or outside the unit circle: a DARE solver need not refuse an
    # undetectable pair (scipy 1.17 returns a non-stabilising solution for one)
    if not _pbh_covered(A, B[:, None]):
        raise ValueError("the plant is not stabilisable from its input: no linear law "
                         "exists, so there is no limit to compute")
    if not _pbh_covered(A.T, Cy.T):
        raise ValueError("the plant is not detectable from the measurements Cy: no "
                         "stabilising linear law exists, so there is no limit to compute")
    # a stabilising pair (F, L); the bound does not depend on it, only the conditioning does
    Qf = 1e3 * np.eye(n) + 1e8 * Cy.T @ Cy / max(np.max(np.abs(Cy)), 1e-300) ** 2
    W = np.outer(B, B) * max(disturbance_bound, 1e-9) ** 2 + 1e-12 * np.eye(n)
    R = np.diag(np.maximum(nb, 1e-12) ** 2)
    try:
        X = solve_discrete_are(A, B[:, None], Qf, np.eye(1))
    except np.linalg.LinAlgError:
        raise ValueError("the plant is not stabilisable from its input: no linear law "
                         "exists, so there is no limit to compute") from None
    try:
        Y = solve_discrete_are(A.T, Cy.T, W, R)
    except np.linalg.LinAlgError:
        raise ValueError("the plant is not detectable from the measurements Cy: no "
                         "stabilising linear law exists, so there is no limit to compute"
                         ) from None
    F = (B @ X @ A) / (1.0 + B @ X @ B)
    L = A @ Y @ Cy.T @ np.linalg.inv(Cy @ Y @ Cy.T + R)
    for what, M in (("state feedback A - B F", A - np.outer(B, F)),
                    ("observer A - L Cy", A - L @ Cy)):
        rho = float(np.max(np.abs(np.linalg.eigvals(M))))
        if not rho < 1.0:
            raise ValueError(f"the Riccati solution gives an unstable {what} (spectral radius "
                             f"{rho:.6g}): no limit computed")
    # closed loop with Q = 0 on (x, x - x_hat); exogenous inputs (Delta, v)
    BF = np.outer(B, F)
    Acl = np.block([[A - BF, BF], [np.zeros((n, n)), A - L @ Cy]])
    Bex = np.hstack([np.r_[B, B][:, None], np.vstack([np.zeros((n, p)), -L])])
    Cout = np.vstack([np.r_[cz, np.zeros(n)], np.r_[-F, F]])       # z, u
    T1 = _impulse(Acl, Bex, Cout, np.zeros((2, 1 + p)), H)
    T2 = _impulse(Acl, np.r_[B, np.zeros(n)][:, None], Cout, np.array([[0.0], [1.0]]), H)
    T3 = _impulse(A - L @ Cy, np.hstack([B[:, None], -L]), Cy,
                  np.hstack([np.zeros((p, 1)), np.eye(p)]), H)
    w = np.r_[disturbance_bound, nb]
    m = 1 + p
    G = np.zeros((H, p, 2, m))
    for i in range(p):
        for o in range(2):
            for j in range(m):
                G[:, i, o, j] = np.convolve(T2[:, o, 0], T3[:, i, j])[:H]
    # scaling: the signal by its peak with Q = 0, the input by its limit, Q so that G is O(1)
    zs = max(float(np.abs(T1[:, 0, :]).sum(axis=0) @ w), 1e-300)
    osc = np.array([zs, input_limit])
    T1s = T1 * w[None, None, :] / osc[None, :, None]
    Gs = G * w[None, None, None, :] / osc[None, None, :, None]
    qs = float(np.max(np.abs(Gs))) or 1.0
    Gs = Gs / qs
    chans = [(o, j) for o in range(2) for j in range(m) if w[j] > 0]
    nq, ns = p * H, len(chans) * H
    rows, rhs = [], []
    for c, (o, j) in enumerate(chans):
        M = sparse.hstack([_lower_toeplitz(Gs[:, i, o, j]) for i in range(p)])
        S = sparse.csr_matrix((np.ones(H), (np.arange(H), c * H + np.arange(H))), shape=(H, ns))
        rows += [sparse.hstack([M, -S]), sparse.hstack([-M, -S])]
        rhs += [-T1s[:, o, j], T1s[:, o, j]]
    cost = np.zeros(nq + ns)
    urow = np.zeros(nq + ns)
    for c, (o, j) in enumerate(chans):
        (cost if o == 0 else urow)[nq + c * H: nq + (c + 1) * H] = 1.0
    rows.append(sparse.csr_matrix(urow[None, :]))
    rhs.append(np.array([1.0]))
    bounds = [(None, None)] * nq + [(0, None)] * ns
    if delay:
        for i in range(p):
            bounds[i * H] = (0.0, 0.0)
    t0 = time.perf_counter()
    res = linprog(cost, A_ub=sparse.vstack(rows).tocsc(), b_ub=np.concatenate(rhs),
                  bounds=bounds, method="highs-ipm")
    took = time.perf_counter() - t0
    if res.status != 0:
        raise ValueError(f"the performance limit's linear programme failed: {res.message}")
    x = res.x
    by_in, u_in = np.zeros(m), np.zeros(m)
    for c, (o, j) in enumerate(chans):
        s = float(x[nq + c * H: nq + (c + 1) * H].sum()) * osc[o]
        (by_in if o == 0 else u_in)[j] = s
    return PeakLimit(value=float(res.fun) * zs, by_input=by_in, input_peak=u_in,
                     input_limit=float(input_limit), horizon=H,
                     taps=(x[:nq] / qs).reshape(p, H), solve_time=took,
                     state_feedback=F, observer_gain=L)


@dataclass(frozen=True)
class PerformanceLimit:
    r"""The limit of :func:`performance_limit` for one signal of the rig, beside the law's own.

    Attributes
    ----------
    signal : str
    limit : float
        Half the width of the signal's range in X.
    margin : float
        X - X' on the signal: what the certificate leaves for the disturbance, the quantum and
        the reference's mismatch.
    bound : PeakLimit
        The lower bound over every LTI law on the measured :math:`(w, p_b)`.
    law_peak : dict or None
        The shipped law's worst-case peak from the same inputs (``"disturbance"``,
        ``"quantisation"``, and ``"input"``: its feedback's peak), exact l1 norms of its
        loop (:func:`~.peak.loop_peaks`); ``None`` unless the law is linear on the Kalman
        filter (``switching = "none"``).
    scale : tuple of float
        Truth frequency scale per mode.
    """

    signal: str
    limit: float
    margin: float
    bound: PeakLimit
    law_peak: dict | None
    scale: tuple

    @property
    def share(self) -> float:
        """``bound.value`` as a share of X."""
        return self.bound.value / self.limit

    def as_dict(self) -> dict:
        return {"signal": self.signal, "limit": self.limit, "margin": self.margin,
                "lower_bound": self.bound.value,
                "lower_bound_by_input": {"disturbance": float(self.bound.by_input[0]),
                                         "quantisation": float(self.bound.by_input[1:].sum())},
                "input_peak_at_bound": float(self.bound.input_peak.sum()),
                "input_limit": self.bound.input_limit, "horizon": self.bound.horizon,
                "law_peak": self.law_peak, "scale": list(self.scale),
                "solve_time": self.bound.solve_time}


def performance_limit(cfg: Config, design=None, signal: str = "tip_deflection_rate", *,
                      horizon: int = DEFAULT_LIMIT_HORIZON, scale=None,
                      input_limit: float | None = None) -> PerformanceLimit:
    r"""The smallest worst-case peak of ``signal`` that any LTI inner law can guarantee on the
    declared truth at frequency ``scale`` (default nominal), sampled at ``[inner]
    sample_rate``, against the disturbance (any shape up to :math:`d`) and the sensors'
    quantisation (:math:`q/2` each, on :math:`w` and :math:`p_b`), with
    the feedback's peak at most ``input_limit``: by default :math:`u_M` minus the ``u_r``
    budget of ``design`` (what the certificate leaves the feedback), or :math:`u_M` without
    a design. See :func:`peak_limit`.

    With ``design`` (a linear law on the Kalman filter), the law's own peak from the same inputs is
    returned beside it.
    """
    from .peak import _truth, loop_peaks, sampled_loop

    if signal not in CONSTRAINED_OUTPUTS:
        raise ValueError(f"signal = {signal!r}: must be one of {CONSTRAINED_OUTPUTS}")
    n_modes = max(cfg.simulation.truth_modes, cfg.modes)
    scale = (1.0,) * n_modes if scale is None else tuple(float(s) for s in scale)
    if len(scale) != n_modes:
        raise ValueError(f"scale = {scale}: needs one value per truth mode ({n_modes})")
    tm = _truth(cfg, scale, 1.0)
    A, B = zoh(tm.A, tm.B, 1.0 / cfg.inner.sample_rate)
    Cy = np.vstack([tm.output("tip_deflection"), tm.output("base_position")])
    q = cfg.simulation.sensor_resolution
    if input_limit is not None:
        u_m = float(input_limit)
    elif design is not None:
        u_m = design.input_limit - design.reference_input_limit
    else:
        u_m = cfg.stage.input_limit
    bound = peak_limit(A, B[:, 0], Cy, tm.output(signal), cfg.disturbance_bound, (q / 2, q / 2),
                       input_limit=u_m, horizon=horizon, delay=cfg.inner.computation_delay)
    law = None
    if design is not None and design.estimator is not None and design.switching == "none":
        lp = loop_peaks(sampled_loop(cfg, design, scale=scale),
                        channels=("disturbance", "quantisation"))
        law = {ch: lp[signal].by_channel[ch].value for ch in ("disturbance", "quantisation")}
        law["input"] = lp["law_input"].value
    (lo, hi), (plo, phi) = cfg.constraints.state.bounds(signal), cfg.constraints.reference.bounds(signal)
    return PerformanceLimit(signal=signal, limit=0.5 * (hi - lo), margin=min(hi - phi, plo - lo),
                            bound=bound, law_peak=law, scale=scale)


def performance_limit_text(lim: PerformanceLimit) -> str:
    """Lines for ``flexbeam design --limits``."""
    b = lim.bound
    lines = [f"performance limit of {lim.signal} (any linear time-invariant law on the measured "
             f"w and p_b; truth at frequency scale {', '.join(f'{s:g}' for s in lim.scale)}; "
             f"disturbance and quantum of any shape; feedback |u - u_r| <= {b.input_limit:g} V; "
             f"first "
             f"{b.horizon} samples):",
             f"  no such law keeps its worst case below {b.value:.4g} ({100 * lim.share:.1f} % "
             f"of X's {lim.limit:g}; X - X' leaves {lim.margin:g}): disturbance {b.by_input[0]:.4g}, quantum "
             f"{b.by_input[1:].sum():.4g}; input at the bound {b.input_peak.sum():.4g} V "
             f"({b.solve_time:.1f} s)"]
    if lim.law_peak is not None:
        lp = lim.law_peak
        tot = lp["disturbance"] + lp["quantisation"]
        lines.append(f"  this law: {tot:.4g} ({100 * tot / lim.limit:.1f} % of X): disturbance "
                     f"{lp['disturbance']:.4g}, quantum {lp['quantisation']:.4g}; its input "
                     f"{lp['input']:.4g} V ({tot / b.value:.2f} x the limit)")
    return "\n".join(lines)


def _pbh_covered(A, B, tol: float = 1e-9) -> bool:
    """Every eigenvalue of ``A`` with modulus >= 1 is reachable from ``B``: rank
    ``[A - lambda I, B] = n`` (the Popov-Belevitch-Hautus test; with ``A.T, C.T`` it tests
    detectability)."""
    n = A.shape[0]
    scale = max(float(np.linalg.norm(A, 2)), float(np.linalg.norm(B, 2)), 1.0)
    for lam in np.linalg.eigvals(A):
        if abs(lam) < 1.0 - 1e-12:
            continue
        sv = np.linalg.svd(np.hstack([A - lam * np.eye(n), B]), compute_uv=False)
        if sv[-1] <= tol * scale:
            return False
    return True
