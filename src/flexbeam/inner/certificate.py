"""The certificate of the inner loop: the conditions of Lemma 1 / (19) and Lemma 2 as data."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = ["Check", "CheckList", "Certificate", "min_ratio_on_ellipsoid", "sigma_bound", "ellipsoid_extent"]


@dataclass(frozen=True)
class Check:
    """One condition of the certificate: ``ok`` is ``value <relation> limit``.

    Attributes
    ----------
    name : str
        Short identifier, e.g. ``"c2_input"``.
    value, limit : float
        The two sides of the inequality.
    relation : str
        ``"<"``, ``"<="`` or ``">"``.
    description : str
        The condition in words, with its equation number.
    """

    name: str
    value: float
    limit: float
    relation: str
    description: str

    @property
    def ok(self) -> bool:
        v, l = self.value, self.limit
        if not (np.isfinite(v) and np.isfinite(l)):
            return False
        return {"<": v < l, "<=": v <= l, ">": v > l}[self.relation]

    def as_dict(self) -> dict:
        return {"name": self.name, "value": float(self.value), "limit": float(self.limit),
                "ok": bool(self.ok), "relation": self.relation, "description": self.description}


class CheckList:
    """What every certificate with a ``checks`` tuple answers: whether all hold, which fail,
    and the worst (the largest value over limit)."""

    @property
    def certified(self) -> bool:
        return all(c.ok for c in self.checks)

    @property
    def failed(self) -> tuple[Check, ...]:
        return tuple(c for c in self.checks if not c.ok)

    @property
    def worst(self) -> Check:
        return max(self.checks, key=lambda c: c.value / c.limit if c.limit > 0 else np.inf)


@dataclass(frozen=True)
class Certificate(CheckList):
    """All checks of a design; ``certified`` iff every check holds."""

    checks: tuple[Check, ...]
    notes: tuple[str, ...] = field(default=())

    def check(self, name: str) -> Check:
        for c in self.checks:
            if c.name == name:
                return c
        raise KeyError(name)


def ellipsoid_extent(P_inv: np.ndarray, h: np.ndarray, level: float) -> float:
    r"""Largest :math:`|h^T z|` on :math:`\{z: z^T P z \le c\}`: :math:`\sqrt{c\, h^T P^{-1} h}`."""
    h = np.asarray(h, dtype=float).ravel()
    return float(np.sqrt(level * (h @ P_inv @ h)))


def min_ratio_on_ellipsoid(P: np.ndarray, Q: np.ndarray, PB: np.ndarray) -> float:
    r"""The exact constant :math:`\mu^*` with :math:`z^TQz \ge 2\mu^*\sqrt{V}\,|z^TPB|`.

    .. math::

        \mu^* = \min_{z^TPz = 1} \frac{z^T Q z}{2 |z^T P B|}

    so that on the level set :math:`V = z^TPz = v` the ratio in (18) is at least
    :math:`\mu^*\sqrt{v}`. With :math:`P = LL^T`, :math:`y = L^Tz`, :math:`\tilde Q =
    L^{-1}QL^{-T}`, :math:`g = L^TB`, :math:`\mu^*` is the largest :math:`\mu` with
    :math:`\varphi(\mu) = \min_{|y|=1} y^T\tilde Qy - 2\mu g^Ty \ge 0`. Each
    :math:`\varphi(\mu)` is a trust-region subproblem on the sphere, solved exactly through the
    eigen-decomposition of :math:`\tilde Q` and its secular equation (hard case included);
    :math:`\mu^*` follows by bisection on the monotone :math:`\varphi`.

    Remembered across processes (:func:`flexbeam.cache.cached_arrays`, keyed on the three
    matrices and this file): the bisections take 60 ms of a ``flexbeam simulate``.
    """
    from pathlib import Path

    from ..cache import cached_arrays

    P, Q, PB = (np.asarray(a, dtype=float) for a in (P, Q, PB))
    return float(cached_arrays("min-ratio", (P, Q, PB), (Path(__file__),), lambda: {
        "mu": _min_ratio_on_ellipsoid(P, Q, PB)})["mu"])


def _min_ratio_on_ellipsoid(P: np.ndarray, Q: np.ndarray, PB: np.ndarray) -> float:
    """:func:`min_ratio_on_ellipsoid` computed."""
    L = np.linalg.cholesky(P)
    Linv = np.linalg.inv(L)
    Qt = Linv @ Q @ Linv.T
    Qt = 0.5 * (Qt + Qt.T)
    g = np.linalg.solve(L, PB.ravel())          # L^{-1} P B = L^T B
    q, E = np.linalg.eigh(Qt)
    gam2 = (E.T @ g) ** 2
    qmin = q[0]
    if not qmin > 0:
        return 0.0
    gnorm2 = float(np.sum(gam2))
    if gnorm2 == 0.0:
        return np.inf

    def phi(mu: float) -> float:
        w = mu * mu * gam2
        shift = q - qmin
        tiny = gam2[0] <= 1e-30 * gnorm2
        if tiny:
            mask = shift > 0
            if np.sum(w[mask] / shift[mask] ** 2) <= 1.0:   # hard case: lambda = q_min
                return float(qmin - np.sum(w[mask] / shift[mask]))
        # secular equation sum w_i / (q_i - lam)^2 = 1 for lam < q_min; the sum decreases as
        # lam decreases, and sum <= gnorm2 mu^2 / (q_min - lam)^2 bounds the root below
        lo, hi = qmin - np.sqrt(w.sum()) - 1.0, qmin
        for _ in range(200):
            lam = 0.5 * (lo + hi)
            if lam == lo or lam == hi:
                break
            if np.sum(w / (q - lam) ** 2) > 1.0:
                hi = lam
            else:
                lo = lam
        lam = lo                                      # the side where the sum is <= 1
        return float(lam - np.sum(w / (q - lam)))

    lo, hi = 0.0, 1.0
    while phi(hi) >= 0:
        lo, hi = hi, 2 * hi
        if hi > 1e300:
            return np.inf
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if mid == lo or mid == hi:
            break
        if phi(mid) >= 0:
            lo = mid
        else:
            hi = mid
    return lo * (1 - 1e-12)                           # a lower bound: phi(lo) >= 0


def sigma_bound(kappa: float, mu_star: float, eps: float, D: float, c1: float, c2: float
                ) -> float:
    r"""An upper bound on :math:`|\sigma(Kz)|` over :math:`\Omega = \{V \le c_2\}`.

    In the linear region :math:`|Kz| \le \sqrt{V\kappa}`, :math:`\kappa = KP^{-1}K^T`. Where
    :math:`\sigma_1` enters (:math:`V > c_1`), :math:`|\sigma_1| \le (D + \varepsilon -
    \mu^*\sqrt{V})^+ \le (D + \varepsilon - \mu^*\sqrt{c_1})^+` by (18) and
    :func:`min_ratio_on_ellipsoid`. A convex combination (17) is bounded by the larger one:

    .. math::

        |\sigma| \le \max\left(\sqrt{c_2\kappa},\ (D + \varepsilon - \mu^*\sqrt{c_1})^+\right)
    """
    return float(max(np.sqrt(c2 * kappa), max(0.0, D + eps - mu_star * np.sqrt(c1))))
