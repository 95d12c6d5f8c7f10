"""Modal state estimator of the inner loop: a steady-state Kalman filter with the beam's higher modes."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..config import Config
from ..linalg import solve_discrete_are
from ..model.plant import StateSpaceModel, state_space, zoh
from .youla import YoulaFilter, youla_filter
from .law import (STATUS_NONFINITE_INPUT, STATUS_OUTSIDE_OMEGA, STATUS_SATURATED,
                  InnerLawParameters, sigma)

__all__ = ["ModalEstimator", "EstimatedStep", "design_estimator", "estimated_inner_step",
           "lqg_gains"]


@dataclass(frozen=True)
class ModalEstimator:
    r"""A discrete-time steady-state Kalman filter (current form) for the inner law.

    State :math:`\hat x = [q_1, \dot q_1, \dots, q_{l_e}, \dot q_{l_e}, p_b, \dot p_b, \Delta']`:
    the estimator model's modes and stage and the matched disturbance (V, a random walk).
    With the measured :math:`y = (w(L), p_b)`:

    .. math::

        \hat x_{k|k} = \hat x_{k|k-1} + L\,(y_k - C\hat x_{k|k-1}),\qquad
        \hat x_{k+1|k} = A\,\hat x_{k|k} + B\,S(u_k)

    with :math:`(A, B)` the exact ZOH of the model and the disturbance (which enters like the
    input). The inner law uses :math:`z = \hat x_{k|k}[\text{ref\_index}] - x_r` and
    :math:`\hat\Delta = \operatorname{clip}(\hat x_{k|k}[\text{disturbance\_index}],
    \pm\bar d)`.

    Attributes
    ----------
    model : StateSpaceModel
        The estimator's model (``[inner] estimator_modes`` modes).
    A, B, C, L : ndarray
        :math:`(n, n)`, :math:`(n,)`, :math:`(2, n)`, :math:`(n, 2)` with :math:`n = 2l_e+3`.
    K_modes : ndarray (n,)
        Active damping of the modes beyond the controller's: :math:`u \mathrel{-}=
        K_\text{modes}\hat x_{k|k}`, velocity feedback :math:`g_i \hat{\dot q}_i` with
        :math:`g_i = 2\zeta_a\omega_i / b_i` (:math:`b_i` the input coefficient of mode
        :math:`i`, :math:`\zeta_a` = ``[inner] estimator_mode_damping``), which adds about
        :math:`\zeta_a` to the damping ratio of mode :math:`i`; clipped to
        :math:`\pm` ``modes_limit`` (V, ``[inner] estimator_mode_damping_limit``), which the
        certified reference budget reserves.
    modes_limit : float
    ref_index : ndarray of int
        Estimator index of each state of the controller model (``2l+2`` values).
    disturbance_index : int
    input_limit : float
        :math:`u_M`: the prediction uses the applied :math:`S(u)`.
    delay : {0, 1}
        ``[inner] computation_delay``: with 1 the input :math:`u_k` reaches the plant at
        sample :math:`k+1`, so the prediction uses :math:`S(u_{k-1})`.
    poles : ndarray
        Eigenvalues of the error dynamics :math:`(I - LC)A` (inside the unit circle).
    youla : YoulaFilter or None
        ``[inner] youla_*``: the filter :math:`Q` on the innovation
        :math:`\nu = y - C\hat x_{k|k-1}` whose output is added to the input
        (:mod:`flexbeam.inner.youla`).
    """

    model: StateSpaceModel
    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    L: np.ndarray
    K_modes: np.ndarray
    modes_limit: float
    ref_index: np.ndarray
    disturbance_index: int
    input_limit: float
    poles: np.ndarray
    delay: int = 0
    youla: YoulaFilter | None = None

    @property
    def youla_states(self) -> int:
        """States of the Youla filter (0: none)."""
        return 0 if self.youla is None else self.youla.n

    @property
    def n(self) -> int:
        return self.A.shape[0]

    def initial_state(self, x0_controller) -> np.ndarray:
        """The prediction at the first sample for a known controller-model state (the
        higher modes and the disturbance at 0)."""
        x = np.zeros(self.n)
        x[self.ref_index] = np.asarray(x0_controller, float)
        return x


def design_estimator(cfg: Config, controller_model: StateSpaceModel) -> ModalEstimator:
    r"""The Kalman filter of ``[inner] estimator_*`` for ``cfg`` at ``[inner] sample_rate``.

    Process noise (per sample, on the velocity rows): :math:`(a_m T)^2` on every modal
    velocity, :math:`(a_s T)^2` on the stage velocity, :math:`r^2 T` on the disturbance;
    measurement noise :math:`\sigma^2 I` on :math:`(w, p_b)`. The gain is the steady-state
    solution of the discrete Riccati equation.

    Raises
    ------
    ValueError
        If the Riccati equation has no stabilising solution.
    """
    s = cfg.inner
    le, l = s.estimator_modes, controller_model.n_modes
    model = state_space(cfg, le)
    T = 1.0 / s.sample_rate
    Ad, Bd = zoh(model.A, model.B, T)
    n = model.n_states
    A = np.zeros((n + 1, n + 1))
    A[:n, :n], A[:n, n] = Ad, Bd[:, 0]
    A[n, n] = 1.0
    B = np.r_[Bd[:, 0], 0.0]
    C = np.zeros((2, n + 1))
    C[0, :n] = model.output("tip_deflection")
    C[1, :n] = model.output("base_position")
    W = np.zeros((n + 1, n + 1))
    for i in range(le):
        W[2 * i + 1, 2 * i + 1] = (s.estimator_mode_noise * T) ** 2
    W[n - 1, n - 1] = (s.estimator_stage_noise * T) ** 2
    W[n, n] = s.estimator_disturbance_noise**2 * T
    R = s.estimator_measurement_noise**2 * np.eye(2)
    try:
        S = solve_discrete_are(A.T, C.T, W, R)
    except (ValueError, np.linalg.LinAlgError) as exc:
        raise ValueError(f"inner.estimator: the Kalman filter's Riccati equation has no "
                         f"stabilising solution ({exc})") from None
    L = S @ C.T @ np.linalg.inv(C @ S @ C.T + R)
    poles = np.linalg.eigvals((np.eye(n + 1) - L @ C) @ A)
    if not np.all(np.abs(poles) < 1.0):
        raise ValueError("inner.estimator: the Kalman filter's error dynamics are not stable")
    ref_index = np.r_[np.arange(2 * l), n - 2, n - 1].astype(int)
    K_modes = np.zeros(n + 1)
    for i in range(l, le):
        b = model.B[2 * i + 1, 0]
        if s.estimator_mode_damping > 0 and b != 0:
            K_modes[2 * i + 1] = 2.0 * s.estimator_mode_damping * model.modes.omega[i] / b
    limit = s.estimator_mode_damping_limit if np.any(K_modes) else 0.0
    return ModalEstimator(model=model, A=A, B=B, C=C, L=L, K_modes=K_modes, modes_limit=limit,
                          ref_index=ref_index,
                          disturbance_index=n, input_limit=cfg.stage.input_limit, poles=poles,
                          delay=s.computation_delay, youla=youla_filter(s))


def lqg_gains(cfg: Config, est: ModalEstimator, n_controller_modes: int
              ) -> tuple[np.ndarray, np.ndarray]:
    r"""K and :math:`K_\text{modes}` of ``[inner] lqg_output_weights`` (N31): the discrete LQR
    on the filter's model without its disturbance state,

    .. math::

        \min \sum_k x_k^T Q x_k + r u_k^2,\qquad
        Q = \sum_h q_h^2 c_h^T c_h + \sum_{i > l} m_i^2 e_{\dot q_i} e_{\dot q_i}^T,
        \qquad u_k = -G x_k

    (:math:`c_h` the rows of ``w, w', p_b, p_b'``, :math:`q_h` = ``lqg_output_weights``,
    :math:`m_i` = ``lqg_mode_weights``, :math:`r` = ``lqr_input_weight``). ``K`` is
    :math:`G` on the controller's states (it acts on :math:`z = \hat x - x_r`),
    :math:`K_\text{modes}` the rest (on :math:`\hat x`, the reference has no such modes); the
    disturbance estimate is cancelled as before.

    Raises
    ------
    ValueError
        If the Riccati equation has no stabilising solution.
    """
    s = cfg.inner
    m = est.model
    n = m.n_states
    A, B = est.A[:n, :n], est.B[:n]
    rows = [m.output(k) * q for k, q in zip(("tip_deflection", "tip_deflection_rate",
                                              "base_position", "base_velocity"),
                                             s.lqg_output_weights)]
    C = np.array(rows)
    Q = C.T @ C
    extra = m.n_modes - n_controller_modes
    weights = s.lqg_mode_weights if s.lqg_mode_weights is not None else (0.0,) * extra
    for i, w in zip(range(n_controller_modes, m.n_modes), weights):
        Q[2 * i + 1, 2 * i + 1] += w**2
    Q = 0.5 * (Q + Q.T) + 1e-9 * np.eye(n)
    r = s.lqr_input_weight
    try:
        S = solve_discrete_are(A, B[:, None], Q, np.array([[r]]))
    except (ValueError, np.linalg.LinAlgError) as exc:
        raise ValueError(f"inner.lqg_output_weights: the LQR's Riccati equation has no "
                         f"stabilising solution ({exc})") from None
    G = (B @ S @ A) / (r + B @ S @ B)
    if not np.all(np.abs(np.linalg.eigvals(A - np.outer(B, G))) < 1.0):
        raise ValueError("inner.lqg_output_weights: the LQR's closed loop is not stable")
    full = np.zeros(est.n)
    full[:n] = G
    K = full[est.ref_index].copy()
    K_modes = full.copy()
    K_modes[est.ref_index] = 0.0
    return K, K_modes


@dataclass(frozen=True)
class EstimatedStep:
    """Result of :func:`estimated_inner_step`."""

    u: float
    status: int
    V: float
    sigma: float
    zPB: float
    delta_hat: float
    x_pred: np.ndarray
    u_held: float = 0.0
    youla_state: np.ndarray | None = None


def estimated_inner_step(p: InnerLawParameters, est: ModalEstimator, x_pred, y, x_r, u_r,
                         u_held: float = 0.0, youla_state=None) -> EstimatedStep:
    r"""One sample of the inner law on the estimated state (the Python reference of
    ``flexbeam_estimated_inner_step``): correct, apply (17)-(18), (24), add the Youla term,
    predict. With ``est.delay`` the prediction uses ``u_held`` (:math:`S(u)` of the last
    sample) and the result's ``u_held`` is this sample's :math:`S(u)`. ``youla_state``: the
    Youla filter's state :math:`\xi_k` (default 0); the result's is :math:`\xi_{k+1}`."""
    x_pred = np.asarray(x_pred, float)
    y = np.asarray(y, float)
    x_r = np.asarray(x_r, float)
    q = est.youla
    xi = (np.zeros(0 if q is None else q.n) if youla_state is None
          else np.asarray(youla_state, float))
    if not (np.all(np.isfinite(y)) and np.all(np.isfinite(x_r)) and np.isfinite(u_r)):
        return EstimatedStep(0.0, STATUS_NONFINITE_INPUT, 0.0, 0.0, 0.0, 0.0, x_pred.copy(),
                             float(u_held), xi.copy())
    innov = y - est.C @ x_pred
    xh = x_pred + est.L @ innov
    z = xh[est.ref_index] - x_r
    sig, V, zPB, _, _ = sigma(p, z)
    dh = float(np.clip(xh[est.disturbance_index], -p.integrator_bound, p.integrator_bound))
    damp = float(np.clip(est.K_modes @ xh, -est.modes_limit, est.modes_limit))
    u = float(u_r - sig[0] - dh - damp)
    if q is not None:
        inp = np.r_[innov, u_r]
        u += float(q.C @ xi + q.D @ inp)
        xi = q.A @ xi + q.B @ inp
    status = STATUS_OUTSIDE_OMEGA if V[0] > p.c2 else 0
    if abs(u) > p.input_limit:
        status |= STATUS_SATURATED
    s_u = min(max(u, -est.input_limit), est.input_limit)
    applied = float(u_held) if est.delay else s_u
    return EstimatedStep(u, status, float(V[0]), float(sig[0]), float(zPB[0]), dh,
                         est.A @ xh + est.B * applied, s_u, xi)
