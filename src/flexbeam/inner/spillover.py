"""Spillover check (Remark 3): the inner loop's linear region closed around a plant with more modes."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..model.plant import StateSpaceModel, zoh

__all__ = ["SpilloverResult", "measurement_map", "spillover"]


def measurement_map(controller: StateSpaceModel, truth: StateSpaceModel) -> np.ndarray:
    r"""Matrix :math:`T` with :math:`\hat x = T x_{\text{truth}}`: what the controller "measures".

    For a one-mode controller model this is section VIII.B:
    :math:`\hat q_1 = w(L)/\varphi_1(L)`, :math:`\dot{\hat q}_1 = \dot w(L)/\varphi_1(L)`, with
    :math:`w(L) = \sum_i \varphi_i(L) q_i` over *all* truth modes, so the higher modes leak into
    the feedback. For :math:`l \ge 2` the first :math:`l` modal coordinates are taken as measured
    (e.g. by an observer) and the higher modes enter through the dynamics only.
    """
    l, L = controller.n_modes, truth.n_modes
    if L < l:
        raise ValueError(f"truth plant has {L} modes, fewer than the controller's {l}")
    T = np.zeros((2 * l + 2, 2 * L + 2))
    if l == 1:
        phi1 = controller.modes.phi_tip[0]
        T[0, 0:2 * L:2] = truth.modes.phi_tip / phi1
        T[1, 1:2 * L:2] = truth.modes.phi_tip / phi1
    else:
        for i in range(2 * l):
            T[i, i] = 1.0
    T[2 * l, 2 * L] = 1.0
    T[2 * l + 1, 2 * L + 1] = 1.0
    return T


@dataclass(frozen=True)
class SpilloverResult:
    r"""Closed-loop eigenvalues of the linear region :math:`u = -K T x - \hat\Delta` on the truth.

    Attributes
    ----------
    continuous : ndarray
        Eigenvalues in continuous time (with the integrator state when used).
    discrete : ndarray
        Eigenvalues of the loop sampled at the inner rate (ZOH plant, forward-Euler integrator).
    discrete_as_continuous : ndarray
        :math:`\log(z) f_s`, comparable with ``continuous``.
    least_stable_continuous, least_stable_discrete : complex
        The eigenvalue with the largest real part / the largest modulus.
    stable : bool
        Both loops strictly stable.
    """

    continuous: np.ndarray
    discrete: np.ndarray
    discrete_as_continuous: np.ndarray
    least_stable_continuous: complex
    least_stable_discrete: complex
    stable: bool


def spillover(design, truth: StateSpaceModel) -> SpilloverResult:
    r"""Eigenvalues of the inner loop's linear region (:math:`V \le c_1`) on ``truth``.

    .. math::

        \dot x = A_t x + B_t(-K T x - \hat\Delta), \qquad
        \dot{\hat\Delta} = 2\gamma\,B^TP\,T x

    and the same loop sampled at ``design.sample_rate`` with a zero-order hold.
    """
    T = measurement_map(design.model, truth)
    K, PB = design.K, design.PB
    At, Bt = truth.A, truth.B
    n = At.shape[0]
    use_int = design.integrator and design.integrator_gain > 0
    m = n + (1 if use_int else 0)
    Acl = np.zeros((m, m))
    Acl[:n, :n] = At - Bt @ (K @ T)[None, :]
    if use_int:
        Acl[:n, n] = -Bt[:, 0]
        Acl[n, :n] = 2 * design.integrator_gain * (PB @ T)
    ev_c = np.linalg.eigvals(Acl)

    h = 1.0 / design.sample_rate
    Ad, Bd = zoh(At, Bt, h)
    Ak = np.zeros((m, m))
    Ak[:n, :n] = Ad - Bd @ (K @ T)[None, :]
    if use_int:
        Ak[:n, n] = -Bd[:, 0]
        Ak[n, :n] = h * 2 * design.integrator_gain * (PB @ T)
        Ak[n, n] = 1.0
    ev_d = np.linalg.eigvals(Ak)
    with np.errstate(divide="ignore"):
        ev_dc = np.log(ev_d.astype(complex)) / h
    lc = complex(ev_c[np.argmax(ev_c.real)])
    ld = complex(ev_d[np.argmax(np.abs(ev_d))])
    order_c = np.lexsort((ev_c.imag, ev_c.real))
    order_d = np.argsort(-np.abs(ev_d))
    return SpilloverResult(continuous=ev_c[order_c], discrete=ev_d[order_d],
                           discrete_as_continuous=ev_dc[order_d], least_stable_continuous=lc,
                           least_stable_discrete=ld,
                           stable=bool(lc.real < 0 and abs(ld) < 1))
