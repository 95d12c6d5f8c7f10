"""The reference model (14) on a planning grid: exact ZOH, constrained outputs, inter-sample margins."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..config import CONSTRAINED_OUTPUTS, Config
from ..model.plant import StateSpaceModel, zoh

__all__ = ["ReferenceGrid", "reference_grid", "MAX_SUBSTEP"]

#: Largest spacing (s) of the points where the planner checks the constraints between grid
#: points; the remaining gap is covered by the second-derivative margin.
MAX_SUBSTEP = 2.5e-3


@dataclass(frozen=True)
class ReferenceGrid:
    r"""The reference model :math:`\dot x_r = Ax_r + Bu_r` (14) sampled with a ZOH at ``Ts``.

    Constraints are checked at ``substeps`` equally spaced points per interval,
    :math:`x(kT_s + \tau_j) = E_j x_k + F_j u_k`, :math:`\tau_j = jT_s/m`, :math:`j = 1..m`
    (:math:`j = m` is the next grid point). Between two such points, a constrained output
    :math:`y = hx` deviates from its chord by at most :math:`\eta_h = \delta^2 \max|\ddot y| / 8`,
    :math:`\delta = T_s/m`, :math:`\ddot y = h(A^2x + ABu)`; the planner therefore keeps the points
    inside X' shrunk by :math:`\eta_h`, which keeps the *continuous* reference inside X'.

    Attributes
    ----------
    model : StateSpaceModel
    Ts : float
    Ad, Bd : ndarray
        One-step ZOH matrices.
    E, F : ndarray, (m, n, n), (m, n)
        Sub-step maps.
    H : ndarray, (4, n)
        Rows of the constrained outputs (:data:`~flexbeam.config.CONSTRAINED_OUTPUTS`).
    lower, upper : ndarray, (4,)
        X' tightened by ``margin``.
    margin : ndarray, (4,)
        :math:`\eta_h` (0 where the bound on :math:`\ddot y` is unbounded).
    budget : float
        :math:`|u_r|` limit.
    """

    model: StateSpaceModel
    Ts: float
    Ad: np.ndarray
    Bd: np.ndarray
    E: np.ndarray
    F: np.ndarray
    H: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    margin: np.ndarray
    raw_lower: np.ndarray
    raw_upper: np.ndarray
    budget: float

    @property
    def substeps(self) -> int:
        return self.E.shape[0]

    @property
    def n(self) -> int:
        return self.Ad.shape[0]

    def rest_state(self, position: float) -> np.ndarray:
        """:math:`x_d = [0, \\dots, 0, p, 0]`: the equilibrium with the tip (and base) at ``position``."""
        x = np.zeros(self.n)
        x[-2] = position
        return x

    def simulate(self, x0, u) -> np.ndarray:
        """Grid states ``x_0..x_N`` under the piecewise-constant ``u``."""
        x = np.empty((len(u) + 1, self.n))
        x[0] = x0
        for k, uk in enumerate(u):
            x[k + 1] = self.Ad @ x[k] + self.Bd * uk
        return x

    def dense_outputs(self, x0, u, per_step: int = 40):
        """Times and constrained outputs on a fine grid (``per_step`` points per interval)."""
        taus = np.arange(per_step) / per_step * self.Ts
        maps = [zoh(self.model.A, self.model.B, t) if t > 0 else (np.eye(self.n), np.zeros((self.n, 1)))
                for t in taus]
        xs = self.simulate(x0, u)
        t, y = [], []
        for k, uk in enumerate(u):
            for j, (Ej, Fj) in enumerate(maps):
                t.append(k * self.Ts + taus[j])
                y.append(self.H @ (Ej @ xs[k] + Fj[:, 0] * uk))
        t.append(len(u) * self.Ts)
        y.append(self.H @ xs[-1])
        return np.array(t), np.array(y)


def _second_derivative_bound(model, H, lo, hi, budget) -> np.ndarray:
    """max |h (A^2 x + A B u)| over {x : lo <= H x <= hi}, |u| <= budget (inf if unbounded).

    Remembered across processes (:func:`flexbeam.cache.cached_arrays`, keyed on the numbers,
    this file and scipy's version): the LPs need scipy.optimize, 0.2 s of import for a
    ``flexbeam simulate`` that would use nothing else of it."""
    from pathlib import Path

    from ..cache import cached_arrays, distribution_version

    key = (model.A, model.B, np.asarray(H, dtype=float), np.asarray(lo, dtype=float),
           np.asarray(hi, dtype=float), float(budget), distribution_version("scipy"))
    return cached_arrays("second-derivative-bound", key, (Path(__file__),), lambda: {
        "bound": _second_derivative_bound_lp(model, H, lo, hi, budget)})["bound"]


def _second_derivative_bound_lp(model, H, lo, hi, budget) -> np.ndarray:
    """:func:`_second_derivative_bound` by HiGHS: two LPs per row."""
    from scipy.optimize import linprog

    A2, AB = model.A @ model.A, (model.A @ model.B)[:, 0]
    n = model.n_states
    out = np.zeros(len(H))
    for i, h in enumerate(H):
        c = h @ A2
        best = 0.0
        for sign in (1.0, -1.0):
            res = linprog(-sign * c, A_ub=np.vstack([H, -H]), b_ub=np.r_[hi, -lo],
                          bounds=[(None, None)] * n, method="highs")
            if res.status == 2:
                # x = 0 lies in X', so "infeasible" is HiGHS's presolve misreading an unbounded
                # problem (seen with 3 modes); solve it again without presolve
                res = linprog(-sign * c, A_ub=np.vstack([H, -H]), b_ub=np.r_[hi, -lo],
                              bounds=[(None, None)] * n, method="highs",
                              options={"presolve": False})
            if res.status == 3:          # unbounded: X' does not bound this direction
                best = np.inf
                break
            if res.status != 0:
                raise ValueError(f"the inter-sample margin of X' cannot be computed for output "
                                 f"{i} (LP over X': {res.message}); with "
                                 f"{model.modes.count} modes the rows of X' may be too badly "
                                 "scaled for the LP: plan with fewer modes or rescale X'")
            best = max(best, -res.fun)
        out[i] = best + abs(h @ AB) * budget
    return out


def reference_grid(cfg: Config, model: StateSpaceModel, budget: float, Ts: float) -> ReferenceGrid:
    """Build the :class:`ReferenceGrid` for sample period ``Ts`` and input budget ``budget``.

    Raises
    ------
    ValueError
        If ``budget <= 0`` or ``Ts <= 0``, or a margin swallows the set X'.
    """
    if not budget > 0:
        raise ValueError(f"reference input budget = {budget!r}: must be > 0 (the inner-loop "
                         "design leaves no room for u_r)")
    if not Ts > 0:
        raise ValueError(f"sample_period = {Ts!r}: must be > 0")
    Ad, Bd = zoh(model.A, model.B, Ts)
    m = max(1, int(np.ceil(Ts / MAX_SUBSTEP - 1e-9)))
    E = np.empty((m, model.n_states, model.n_states))
    F = np.empty((m, model.n_states))
    for j in range(1, m + 1):
        Ej, Fj = zoh(model.A, model.B, j * Ts / m)
        E[j - 1], F[j - 1] = Ej, Fj[:, 0]
    H = np.array([model.output(k) for k in CONSTRAINED_OUTPUTS])
    lo, hi = (np.array(v, dtype=float) for v in cfg.constraints.reference.as_arrays())
    bound = _second_derivative_bound(model, H, lo, hi, budget)
    delta = Ts / m
    margin = np.where(np.isfinite(bound), bound * delta**2 / 8.0, 0.0)
    if np.any(lo + margin >= hi - margin):
        k = int(np.argmax(lo + margin >= hi - margin))
        raise ValueError(f"sample_period = {Ts!r}: the inter-sample margin {margin[k]:.3g} on "
                         f"{CONSTRAINED_OUTPUTS[k]} leaves no room in X'")
    return ReferenceGrid(model=model, Ts=Ts, Ad=Ad, Bd=Bd[:, 0], E=E, F=F, H=H,
                         lower=lo + margin, upper=hi - margin, margin=margin, raw_lower=lo,
                         raw_upper=hi, budget=float(budget))

