"""The data of the C two-rate controller (``flexbeam_controller``), once: for the export, the FMUs and the Python loop with a law."""

from __future__ import annotations

import weakref
from dataclasses import dataclass

import numpy as np

from . import runtime

__all__ = ["ControllerData", "controller_data", "tail_arrays"]


@dataclass(frozen=True)
class ControllerData:
    r"""Everything ``flexbeam_controller`` points to, as numpy arrays and the design's
    objects: what ``flexbeam export`` writes as ``static const`` arrays and what
    :meth:`binding` hands to the C runtime.

    Attributes
    ----------
    inner : InnerLawParameters
        The inner law (:func:`~flexbeam.inner.law.law_parameters`).
    estimator : ModalEstimator or None
        The Kalman filter the inner law reads, if the design has one.
    law : ExplicitLaw or None
        The explicit law of the outer loop (on the grid :math:`T_s = T`).
    Ad_ref, Bd_ref : ndarray
        Reference model ZOH pair at the inner period :math:`1/f_s`.
    Ad_period, Bd_period : ndarray
        Reference model ZOH pair at the outer period :math:`T` (30): the planner's grid.
    steps_per_period : int
        :math:`T f_s`.
    base_index, velocity_index : int
        Indices of :math:`p_b` and :math:`\dot p_b` in the reference state.
    H, ref_lower, ref_upper : ndarray
        X' on the grid: :math:`\text{ref\_lower} \le H x_r \le \text{ref\_upper}`.
    budget : float
        :math:`|u_r|` limit of the outer loop (V).
    tails : list of ndarray or None
        Each region's plan tail (:func:`~flexbeam.outer.explicit.plan_tails`), with a law.
    """

    inner: object
    estimator: object
    law: object
    Ad_ref: np.ndarray
    Bd_ref: np.ndarray
    Ad_period: np.ndarray
    Bd_period: np.ndarray
    steps_per_period: int
    base_index: int
    velocity_index: int
    H: np.ndarray
    ref_lower: np.ndarray
    ref_upper: np.ndarray
    budget: float
    tails: list | None = None

    def binding(self) -> runtime.Controller:
        """The C controller on these data (:class:`flexbeam.runtime.Controller`), checked by
        ``flexbeam_controller_check``.

        Raises
        ------
        ValueError
            Without a law (the Python loop needs the controller's outer step), or if the C
            check refuses the data.
        """
        if self.law is None:
            raise ValueError("law: the controller's outer step needs an explicit law")
        start, gain, offset = tail_arrays(self.tails, self.inner.n)
        return runtime.Controller(
            inner=self.inner, estimator=self.estimator, law=self.law.flat(),
            Ad_ref=self.Ad_ref, Bd_ref=self.Bd_ref, Ad_period=self.Ad_period,
            Bd_period=self.Bd_period, steps_per_period=self.steps_per_period,
            base_index=self.base_index, velocity_index=self.velocity_index, H=self.H,
            ref_lower=self.ref_lower, ref_upper=self.ref_upper, budget=self.budget,
            tail_start=start, tail_gain=gain, tail_offset=offset)


def tail_arrays(tails, n: int) -> tuple:
    r"""The plan tails as ``flexbeam_controller``'s ``tail_start`` (``len(tails) + 1``
    offsets), ``tail_gain`` (rows :math:`f_j^T`, ``n`` values each) and ``tail_offset``
    (:math:`g_j`); ``(None, None, None)`` without tails."""
    if tails is None:
        return None, None, None
    start = np.r_[0, np.cumsum([len(t) for t in tails])].astype(np.intc)
    rows = np.concatenate(tails) if tails else np.zeros((0, n + 1))
    return start, np.ascontiguousarray(rows[:, 1:]), np.ascontiguousarray(rows[:, 0])


#: The last plan tails computed, by (law, planner) identity: a campaign runs many cases with
#: one law and one planner, and each case builds its controller.
_TAILS: dict = {}


def _plan_tails(law, planner) -> list:
    from .outer.explicit import plan_tails

    key = (id(law), id(planner))
    hit = _TAILS.get(key)
    if hit is not None and hit[0]() is law and hit[1]() is planner:
        return hit[2]
    tails = plan_tails(law, planner)
    _TAILS.clear()
    _TAILS[key] = (weakref.ref(law), weakref.ref(planner), tails)
    return tails


def controller_data(design, planner, *, Ad_ref, Bd_ref, dt: float, law=None,
                    tails=None) -> ControllerData:
    r"""The controller of ``design`` with the outer loop of ``planner`` (on the grid
    :math:`T_s = T`) and the explicit law ``law``.

    Parameters
    ----------
    design : InnerDesign
    planner : TimeOptimalPlanner
        Its grid gives :math:`A_T, B_T`, X' and the budget.
    Ad_ref, Bd_ref : array_like
        The reference model's ZOH pair at ``dt``
        (:func:`~flexbeam.simulation.closed_loop.fast_loop_setup`).
    dt : float
        Inner sample period (s).
    law : ExplicitLaw, optional
    tails : list of ndarray, optional
        The law's plan tails if already computed; else computed here
        (:func:`~flexbeam.outer.explicit.plan_tails`).
    """
    from .inner.law import law_parameters

    ip = law_parameters(design)
    n = ip.n
    grid = planner.grid
    if law is not None and tails is None:
        tails = _plan_tails(law, planner)
    return ControllerData(
        inner=ip, estimator=design.estimator, law=law, Ad_ref=np.asarray(Ad_ref, dtype=float),
        Bd_ref=np.ravel(Bd_ref).astype(float), Ad_period=np.asarray(grid.Ad, dtype=float),
        Bd_period=np.ravel(grid.Bd).astype(float),
        steps_per_period=int(round(grid.Ts / dt)), base_index=n - 2, velocity_index=n - 1,
        H=np.asarray(grid.H, dtype=float), ref_lower=np.asarray(grid.lower, dtype=float),
        ref_upper=np.asarray(grid.upper, dtype=float), budget=float(grid.budget),
        tails=None if law is None else tails)
