"""Farkas certificates that a horizon is too short: proofs of infeasibility that hold on a half-space of starts."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["InfeasibilityCertificate", "infeasibility_certificate", "mirror_map",
           "grid_fingerprint", "CERTIFICATE_MARGIN"]

#: Margin (in the horizon problem's scaled rows) by which a certificate's value must exceed
#: zero to count as a proof: far above DAQP's primal tolerance (1e-9 a scaled row, as
#: :meth:`~flexbeam.outer.timeoptimal.TimeOptimalPlanner._daqp` sets it) and the rounding
#: of the certificate's own arithmetic (about 1e-13), so that a start it proves infeasible
#: is one that DAQP's own test of feasibility rejects too (N47, session 18).
CERTIFICATE_MARGIN = 1e-6


@dataclass(frozen=True)
class InfeasibilityCertificate:
    r"""A proof that the horizon-``horizon`` problem of (28) has no plan, for every start
    :math:`x_0` and target state :math:`x_d` with

    .. math:: \phi(x_0, x_d) = c_0 + c_x^T x_0 + c_d^T x_d > 0.

    The horizon problem (:meth:`~flexbeam.outer.timeoptimal.TimeOptimalPlanner.horizon_problem`,
    rows scaled as its solves scale them) is :math:`|u| \le \bar u`,
    :math:`\ell(x_0) \le A u \le h(x_0)`, :math:`T u = t(x_0, x_d)`, with :math:`A, T` fixed
    and :math:`\ell, h, t` affine in :math:`(x_0, x_d)`. Multipliers :math:`y^+, y^- \ge 0`
    of the upper and lower rows (the terminal equalities as two rows each) with
    :math:`\sum y = 1` and :math:`w = A^T (y^+ - y^-) + T^T (y_T^+ - y_T^-)` give, for every
    :math:`u` in the box,

    .. math::

        \sum_i y_i\, (\text{violation of row } i \text{ at } u) \ \ge\
        -y^{+T} h + y^{-T} \ell - y_T^{+T} t + y_T^{-T} t - \bar u \|w\|_1
        = \phi_0(x_0, x_d),

    so where :math:`\phi_0 > 0` some row is violated by every input sequence (Farkas'
    lemma, with the box's multipliers :math:`|w|` chosen to cancel :math:`w` exactly: the
    proof needs no optimality of :math:`y`, only :math:`y \ge 0`). The stored :math:`c_0`
    is :math:`\phi_0`'s constant less :data:`CERTIFICATE_MARGIN` :math:`(1 + \|w\|_1)`:
    where :math:`\phi > 0`, no input sequence satisfies every row within the margin, so
    DAQP's feasibility test (1e-9) rejects the problem too. The multipliers come from the
    phase-1 LP of one start (:func:`infeasibility_certificate`); the proof holds on the
    half-space :math:`\phi > 0` of starts and targets.

    Attributes
    ----------
    horizon : int
        The horizon :math:`N` proven infeasible.
    c0 : float
    cx, cd : ndarray (n,)
    margin : float
        :math:`\phi` at the start it was made for (> 0).
    """

    horizon: int
    c0: float
    cx: np.ndarray
    cd: np.ndarray
    margin: float

    def value(self, x0, xd) -> float:
        r""":math:`\phi(x_0, x_d)`: the horizon is proven infeasible where it is > 0."""
        return float(self.c0 + self.cx @ np.asarray(x0, float) + self.cd @ np.asarray(xd, float))

    @property
    def coefficients(self) -> np.ndarray:
        r"""``[c0, cx..., cd...]``: :math:`\phi = ` this row times ``[1, x0, xd]``."""
        return np.concatenate(([self.c0], self.cx, self.cd))


def infeasibility_certificate(planner, x0, xd, N: int, rows=None, *, rounds: int = 50,
                              tol: float = 1e-9) -> InfeasibilityCertificate | None:
    r"""A certificate (:class:`InfeasibilityCertificate`) that horizon ``N`` has no plan
    from ``x0`` to ``xd`` on ``planner``'s grid, or None when none is found (the horizon
    is feasible, or the LP was not solved).

    The multipliers are those of the phase-1 LP of the horizon problem,

    .. math:: \min_{u, s}\ s \ \text{s.t.}\ |u| \le \bar u,\ A u - h \le s,\
              \ell - A u \le s,\ |T u - t| \le s,

    whose optimum :math:`s^*` is the least uniform violation of the rows (in their scaled
    units): :math:`s^* > 0` exactly when the horizon is infeasible, and its multipliers
    maximise the certificate's margin at this start. The rows are added lazily from
    ``rows`` (the rows near-active in a plan of a nearby horizon are a good seed) as in the
    horizon solves: every row is checked, those violated by more than :math:`s + ` ``tol``
    are added. DAQP's proximal LP solves it. Whatever multipliers it returns, the
    certificate is exact by construction (:class:`InfeasibilityCertificate`); it is
    returned when its value at ``(x0, xd)`` is > 0.
    """
    import daqp
    from ctypes import c_int

    x0, xd = np.asarray(x0, float), np.asarray(xd, float)
    N = int(N)
    if N < 1:
        return None
    Rs, lo_s, hi_s, Ts, tl, _, _, tscale = planner.scaled_problem(x0, xd, N)
    c = planner._condensed(N)
    ub = planner.grid.budget
    nT = len(tl)
    rows = (np.zeros(0, dtype=np.intp) if rows is None
            else np.unique(np.asarray(rows, dtype=np.intp)))
    rows = rows[(rows >= 0) & (rows < len(lo_s))]
    f = np.zeros(N + 1)
    f[-1] = 1.0
    big = 1e30
    for _ in range(rounds):
        A, k = Rs[rows], len(rows)
        one = np.ones((k, 1))
        M = np.ascontiguousarray(np.block([[A, -one], [A, one],
                                           [Ts, -np.ones((nT, 1))], [Ts, np.ones((nT, 1))]]))
        bu = np.concatenate((np.full(N, ub), [1e3], hi_s[rows], np.full(k, big), tl,
                             np.full(nT, big)))
        bl = np.concatenate((np.full(N, -ub), [-1e3], np.full(k, -big), lo_s[rows],
                             np.full(nT, -big), tl))
        z, _, flag, info = daqp.solve(np.zeros((N + 1, N + 1)), f, M, bu, bl,
                                      np.zeros(len(bu), dtype=c_int), eps_prox=1e-2,
                                      primal_tol=1e-9, iter_limit=50000)
        if flag not in (1, 2):
            return None
        u, s = np.asarray(z[:N], float), float(z[-1])
        y = Rs @ u
        bad = np.maximum(y - hi_s, lo_s - y) > max(s, 0.0) + tol
        if not bad.any():
            if s <= 0:
                return None                      # the horizon is feasible
            break
        bad[rows] = True
        rows = np.flatnonzero(bad)
    else:
        return None
    lam = np.asarray(info["lam"], float)[N + 1:]
    yu, yl = np.maximum(lam[:k], 0.0), np.maximum(-lam[k:2 * k], 0.0)
    tu, tl_ = np.maximum(lam[2 * k:2 * k + nT], 0.0), np.maximum(-lam[2 * k + nT:], 0.0)
    total = yu.sum() + yl.sum() + tu.sum() + tl_.sum()
    if not total > 0:
        return None
    yu, yl, tu, tl_ = yu / total, yl / total, tu / total, tl_ / total
    w1 = float(np.abs(A.T @ (yu - yl) + Ts.T @ (tu - tl_)).sum())
    sc, O = c.row_scale[rows], c.O[rows]
    dy, dt = (yu - yl) * sc, (tu - tl_) * tscale
    c0 = (-float(yu @ (c.upper[rows] * sc)) + float(yl @ (c.lower[rows] * sc)) - ub * w1
          - CERTIFICATE_MARGIN * (1.0 + w1))
    cert = InfeasibilityCertificate(horizon=N, c0=c0, cx=dy @ O + dt @ c.Phi[N], cd=-dt,
                                    margin=0.0)
    if not (np.isfinite(cert.c0) and np.all(np.isfinite(cert.cx))
            and np.all(np.isfinite(cert.cd))):
        return None                              # a row without a bound in the combination
    value = cert.value(x0, xd)
    if not value > 0:
        return None
    return InfeasibilityCertificate(horizon=N, c0=c0, cx=cert.cx, cd=cert.cd, margin=value)


def mirror_map(grid) -> tuple[float, float] | None:
    r"""The mirror symmetry of X' on ``grid``: ``(c, defect)`` with the map
    :math:`x \mapsto -x + c\, e_p` (:math:`e_p` the base position, :math:`c` the sum of its
    bounds), under which the horizon problem from :math:`(x_0, x_d)` is the one from the
    mirrored pair with the inputs negated; ``defect`` is the largest difference, in the
    scaled rows, between a bound and its mirror image (rounding). None when the grid is not
    symmetric under it (the map must fix the dynamics: :math:`A_d e_p = e_p`,
    :math:`E_j e_p = e_p`, and the bounds must map onto each other to 1e-12)."""
    g = grid
    n = g.n
    e = np.zeros(n)
    e[-2] = 1.0
    if not (np.array_equal(g.Ad @ e, e) and all(np.array_equal(Ej @ e, e) for Ej in g.E)):
        return None
    shift = g.H @ e
    i_p = np.flatnonzero(shift != 0)
    if len(i_p) != 1 or shift[i_p[0]] != 1.0:
        return None
    c = float(g.lower[i_p[0]] + g.upper[i_p[0]])
    if not (np.all(np.isfinite(g.lower)) and np.all(np.isfinite(g.upper))):
        return None
    half = 0.5 * (g.upper - g.lower)
    defect = float(np.max(np.abs(g.lower - (c * shift - g.upper)) / half))
    return (c, defect) if defect <= 1e-12 else None


def grid_fingerprint(grid) -> str:
    """A fingerprint (SHA-256, hex) of everything of ``grid`` that a certificate depends on:
    :math:`A_d, B_d`, the sub-step maps, the output rows and bounds, the input budget and
    :math:`T_s`. A certificate proves nothing on another grid, so a table of them carries
    the fingerprint of its own (:attr:`~flexbeam.outer.horizon_table.HorizonTable.grid`)."""
    from ..cache import key_digest

    g = grid
    return key_digest((g.Ad, g.Bd, g.E, g.F, g.H, g.lower, g.upper, float(g.budget),
                       float(g.Ts)))
