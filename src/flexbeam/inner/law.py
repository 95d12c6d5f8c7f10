"""Python reference of the inner-loop law (16)-(18), (24)-(26): clear and vectorised."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..status import Status

__all__ = ["InnerLawParameters", "InnerStep", "law_parameters", "sigma_1", "sigma", "inner_step",
           "STATUS_OK", "STATUS_NONFINITE_INPUT", "STATUS_OUTSIDE_OMEGA", "STATUS_SATURATED"]

# status bits: flexbeam.status.Status (the values of flexbeam_status); these names remain
STATUS_OK = Status.OK
STATUS_BAD_SIZE = Status.BAD_SIZE
STATUS_NONFINITE_INPUT = Status.NONFINITE_INPUT
STATUS_OUTSIDE_OMEGA = Status.OUTSIDE_OMEGA
STATUS_SATURATED = Status.SATURATED


@dataclass(frozen=True)
class InnerLawParameters:
    r"""What the law needs at run time; mirrored field by field by ``flexbeam_inner_params``.

    .. math::

        u = u_r - \sigma(Kz) - \hat\Delta, \qquad z = x - x_r,\qquad V = z^TPz

        \hat\Delta_{k+1} = \operatorname{clip}\left(\hat\Delta_k + 2\gamma\,\Delta t\,
        z^TPB,\ -\bar d,\ \bar d\right)

    Attributes
    ----------
    K, P, Q, PB : ndarray
        Gain, Lyapunov solution and weight, :math:`PB`.
    c1, c2, epsilon : float
        Levels and margin of (17)-(18).
    c_relax : float
        Beyond Omega, :math:`\sigma` returns from :math:`\sigma_1` to :math:`Kz` at this level
        (``<= c2``: :math:`\sigma_1` everywhere outside).
    sigma_disturbance : float
        :math:`D` of (18).
    integrator : bool
    integrator_bound, integrator_gain : float
        :math:`\bar d`, :math:`\gamma`.
    dt : float
        Inner sample period (s).
    input_limit : float
        :math:`u_M`, only to flag saturation.
    switching : {"paper", "one_step", "none"}
        The switching term beyond :math:`c_1`: :math:`\sigma_1` of (18), or
        :math:`\operatorname{clip}(r z, \pm D')` with ``step_row`` :math:`r =
        B_d^TPA_d / B_d^TPB_d`, the input that minimises :math:`V` one sample ahead on the
        sampled model (docs/paper-notes.md N27).
    step_row : ndarray or None
    """

    K: np.ndarray
    P: np.ndarray
    Q: np.ndarray
    PB: np.ndarray
    c1: float
    c2: float
    c_relax: float
    epsilon: float
    sigma_disturbance: float
    integrator: bool
    integrator_bound: float
    integrator_gain: float
    dt: float
    input_limit: float
    switching: str = "paper"
    step_row: np.ndarray | None = None

    @property
    def n(self) -> int:
        return len(self.K)


#: ``switching = "none"`` runs as (17) with :math:`c_1` beyond any finite :math:`V`
#: (:math:`\sigma = Kz` everywhere; C and Python share this one code path).
NO_SWITCHING_LEVEL = 1e300


def law_parameters(design, dt: float | None = None) -> InnerLawParameters:
    """:class:`InnerLawParameters` of an :class:`~flexbeam.inner.design.InnerDesign`
    (``switching = "none"``: :math:`c_1` = :data:`NO_SWITCHING_LEVEL`, :math:`c_2` twice it,
    so the law is :math:`Kz` and never flags "outside Omega")."""
    linear = design.switching == "none"
    c1 = NO_SWITCHING_LEVEL if linear else float(design.c1)
    c2 = 2 * NO_SWITCHING_LEVEL if linear else float(design.c2)
    return InnerLawParameters(
        K=np.array(design.K, float), P=np.array(design.P, float), Q=np.array(design.Q, float),
        PB=np.array(design.PB, float), c1=c1, c2=c2,
        c_relax=float(design.c_relax),
        epsilon=float(design.epsilon), sigma_disturbance=float(design.sigma_disturbance),
        integrator=bool(design.integrator), integrator_bound=float(design.integrator_bound),
        integrator_gain=float(design.integrator_gain),
        dt=float(1.0 / design.sample_rate if dt is None else dt),
        input_limit=float(design.input_limit),
        switching="paper" if linear else design.switching,
        step_row=None if design.step_row is None else np.array(design.step_row, float))


def sigma_1(zQz, zPB, d_total):
    r"""(18): :math:`\sigma_1 = (D' - \frac{z^TQz}{2|z^TPB|})\operatorname{sign}(z^TPB)` where
    :math:`z^TQz < 2|z^TPB|D'`, else 0 (including :math:`z^TPB = 0`); :math:`D' = D+\varepsilon`.
    """
    zQz, zPB = np.asarray(zQz, float), np.asarray(zPB, float)
    active = (zPB != 0.0) & (zQz < 2.0 * np.abs(zPB) * d_total)
    safe = np.where(active, zPB, 1.0)
    return np.where(active, np.where(zPB > 0, d_total, -d_total) - zQz / (2.0 * safe), 0.0)


def sigma(p: InnerLawParameters, z):
    r"""(17) for rows of ``z``; returns ``(sigma, V, zPB, Kz, zQz)``.

    .. math::

        \sigma = \begin{cases} Kz & V \le c_1 \\
        \frac{(V-c_1)\sigma_1 + (c_2-V)Kz}{c_2-c_1} & c_1 < V \le c_2 \\
        \frac{(c_r-V)\sigma_1 + (V-c_2)Kz}{c_r-c_2} & c_2 < V < c_r\ (\text{outside }\Omega) \\
        Kz & V \ge c_r
        \end{cases}

    with :math:`c_r` = ``c_relax`` (:math:`\sigma = \sigma_1` everywhere outside when
    :math:`c_r \le c_2`; docs/paper-notes.md N13).
    """
    z = np.atleast_2d(np.asarray(z, float))
    V = np.einsum("ki,ij,kj->k", z, p.P, z)
    zQz = np.einsum("ki,ij,kj->k", z, p.Q, z)
    zPB = z @ p.PB
    Kz = z @ p.K
    d_total = p.sigma_disturbance + p.epsilon
    if p.switching == "none":
        return Kz.copy(), V, zPB, Kz, zQz
    if p.switching == "one_step":
        s1 = np.clip(z @ p.step_row, -d_total, d_total)
    else:
        s1 = sigma_1(zQz, zPB, d_total)
    blend = ((V - p.c1) * s1 + (p.c2 - V) * Kz) / (p.c2 - p.c1)
    if p.c_relax <= p.c2:
        outside = s1
    else:
        back = ((p.c_relax - V) * s1 + (V - p.c2) * Kz) / (p.c_relax - p.c2)
        outside = np.where(V < p.c_relax, back, Kz)
    sig = np.where(V <= p.c1, Kz, np.where(V <= p.c2, blend, outside))
    return sig, V, zPB, Kz, zQz


@dataclass(frozen=True)
class InnerStep:
    """Result of :func:`inner_step` (arrays over the rows of the inputs)."""

    u: np.ndarray
    delta_hat: np.ndarray
    status: np.ndarray
    V: np.ndarray
    sigma: np.ndarray
    zPB: np.ndarray
    Kz: np.ndarray


def inner_step(p: InnerLawParameters, delta_hat, x, x_r, u_r) -> InnerStep:
    """One sample of (24)-(26) for each row of ``x``, ``x_r`` (and entries of ``u_r``,
    ``delta_hat``): the command, the next estimate and the status bits.

    Non-finite inputs give ``u = 0``, the estimate unchanged and ``STATUS_NONFINITE_INPUT``,
    exactly as the C runtime.
    """
    x = np.atleast_2d(np.asarray(x, float))
    x_r = np.atleast_2d(np.asarray(x_r, float))
    m = max(len(x), len(x_r))
    u_r = np.broadcast_to(np.asarray(u_r, float), (m,))
    dh = np.broadcast_to(np.asarray(delta_hat, float), (m,)).copy()
    finite = np.all(np.isfinite(x), axis=1) & np.all(np.isfinite(x_r), axis=1) & np.isfinite(u_r)
    z = np.where(finite[:, None], x - x_r, 0.0)
    sig, V, zPB, Kz, _ = sigma(p, z)
    u = u_r - sig
    status = np.where(V > p.c2, STATUS_OUTSIDE_OMEGA, STATUS_OK)
    if p.integrator:
        u = u - dh
        dh_next = np.clip(dh + p.dt * 2.0 * p.integrator_gain * zPB, -p.integrator_bound,
                          p.integrator_bound)
    else:
        dh_next = dh
    status = status | np.where(np.abs(u) > p.input_limit, STATUS_SATURATED, 0)
    bad = ~finite
    u = np.where(bad, 0.0, u)
    dh_next = np.where(bad, dh, dh_next)
    status = np.where(bad, STATUS_NONFINITE_INPUT, status)
    zero = np.where(bad, 0.0, 1.0)
    return InnerStep(u=u, delta_hat=dh_next, status=status.astype(int), V=V * zero,
                     sigma=sig * zero, zPB=zPB * zero, Kz=Kz * zero)
