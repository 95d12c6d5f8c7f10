"""The outer loop with an explicit law as the C controller runs it: ``flexbeam_controller_outer_step`` called from Python."""

from __future__ import annotations

import time

import numpy as np

from .. import runtime
from .replanner import Segment
from .timeoptimal import PlanStatus

__all__ = ["ControllerOuterLoop", "FALLBACK_ORDER"]

#: What the C outer step tries, in order (``flexbeam_controller_outer_step``).
FALLBACK_ORDER = ("law", "at_rest", "tail", "brake", "hold")

_STATUS = {"law": PlanStatus.OPTIMAL, "at_rest": PlanStatus.AT_TARGET, "tail": PlanStatus.TAIL,
           "brake": PlanStatus.FALLBACK_BRAKE, "hold": PlanStatus.FALLBACK_HOLD}


class ControllerOuterLoop:
    r"""The outer loop (30)-(31) of the exported controller, period by period, with the
    interface of :class:`~flexbeam.outer.replanner.Replanner` (``start``, ``prepare``,
    ``advance``, ``explicit_summary``).

    Every period the C controller propagates :math:`x_r((k+1)T) = A_T x_r(kT) + B_T u_r`
    and takes :math:`u_r` from, in order (:data:`FALLBACK_ORDER`): the explicit law's region;
    0 at the target's rest state; the next input of the last region's plan (same target,
    within the budget); the brake :math:`u_r = \mathrm{clip}(-(A_T x_r)_v / (B_T)_v)` if the
    next grid state stays in X' (not certified between grid points); else 0. The arithmetic
    is the C code's, so a Python closed loop on these segments reproduces the exported
    controller, its SIL example and the controller FMU bit for bit.

    Parameters
    ----------
    controller : flexbeam.runtime.Controller
        The C controller (:meth:`flexbeam.controller_data.ControllerData.binding`).
    """

    def __init__(self, controller: runtime.Controller):
        self.controller = controller
        self.steps_per_period = 1
        self.k = 0
        self.x_r: np.ndarray | None = None
        self.segment: Segment | None = None
        self.latencies: list[float] = []
        #: Wall time of :meth:`prepare` (always 0: the law needs nothing solved before).
        self.prepare_time_s = 0.0
        self.actions: dict[str, int] = {}
        self.misses: dict[str, int] = {}

    @property
    def explicit_summary(self) -> dict:
        """Periods the law served, at rest, and those that fell back (by the law's reason),
        with what served them: ``served_by_tail``, ``braked``, ``held``."""
        a = self.actions
        fell = a.get("tail", 0) + a.get("brake", 0) + a.get("hold", 0)
        return {"periods": self.k, "served": a.get("law", 0), "at_rest": a.get("at_rest", 0),
                "fell_back": fell, "fallback_reasons": dict(self.misses),
                "fallback": "controller", "served_by_tail": a.get("tail", 0),
                "braked": a.get("brake", 0), "held": a.get("hold", 0)}

    def start(self, x0, target: float) -> Segment:
        """Begin at :math:`x_r(0) = x_0` with :math:`u_r = 0` on the first period
        (``flexbeam_controller_init``)."""
        self.controller.init(x0, target)
        self.k = 0
        self.actions, self.misses, self.latencies = {}, {}, []
        self.x_r = np.array(x0, dtype=float)
        self.segment = Segment(k=0, x_start=self.x_r.copy(), u=np.zeros(1),
                               target=float(target), status="initial")
        return self.segment

    def prepare(self, target: float, positions=()) -> None:
        """Nothing to prepare: the law is the plans (kept for the replanner's interface)."""

    def advance(self, target: float) -> Segment:
        """The C outer step for ``target``; the next period's segment."""
        t0 = time.perf_counter()
        step = self.controller.outer_step(float(target))
        self.k += 1
        self.actions[step.action] = self.actions.get(step.action, 0) + 1
        if step.action in ("tail", "brake", "hold"):
            why = runtime.status_message(step.law_status)
            self.misses[why] = self.misses.get(why, 0) + 1
        self.x_r = step.x_period
        latency = time.perf_counter() - t0
        self.latencies.append(latency)
        self.segment = Segment(k=self.k, x_start=step.x_period.copy(), u=np.array([step.u_r]),
                               target=float(target), status=_STATUS[step.action],
                               latency_s=latency, message=step.action)
        return self.segment
