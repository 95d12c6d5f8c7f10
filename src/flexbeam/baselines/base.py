"""The common controller interface: adding a controller is one file with one class."""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass

import numpy as np

from ..config import Config
from ..inner.design import InnerDesign
from ..simulation.truth import Measurement
from .profiles import Profile, trapezoid

__all__ = ["Context", "Controller", "TrackingController", "PAPER_PID"]

#: The paper's PID gains (section VIII.C): kp, kd (V/m, V s/m) and ki (V/(m s)).
PAPER_PID = {"kp": 12000.0, "kd": 150.0, "ki": 10000.0}


@dataclass(frozen=True)
class Context:
    """What a controller may know: the configuration, the inner design (for its K, P, gamma),
    the inner sample period and the stage parameters."""

    cfg: Config
    design: InnerDesign
    dt: float

    @property
    def phi1_tip(self) -> float:
        return float(self.design.model.modes.phi_tip[0])


class Controller(ABC):
    """Base class: ``start`` once, then ``command`` every inner sample (returns u in volts)."""

    name = "controller"
    label = "controller"

    def start(self, ctx: Context, x0: np.ndarray) -> None:
        self.ctx = ctx

    @abstractmethod
    def command(self, t: float, meas: Measurement, target: float) -> float:
        """The input u (V) at time ``t`` from the measurement and the target."""


class TrackingController(Controller):
    r"""PID on the motor only, tracking a base reference :math:`p_{br}(t)` that is replanned
    from the current reference position at every target change (section VIII.C, C3):

    .. math::

        u = \frac{M}{k}\ddot p_{br} - k_p(p_b - p_{br}) - k_i\int(p_b - p_{br})
            - k_d(\dot p_b - \dot p_{br})

    (the feedforward in volts is :math:`M\ddot p_{br}/k`; docs/paper-notes.md N22).
    Subclasses choose the profile (:meth:`profile`).
    """

    vmax = 2.0
    amax = 14.0

    def start(self, ctx: Context, x0: np.ndarray) -> None:
        super().start(ctx, x0)
        self.gains = dict(PAPER_PID)
        self.ff = ctx.cfg.stage.mass / ctx.cfg.stage.force_constant
        self.integral = 0.0
        self.target = None
        self.ref: Profile | None = None
        self.p_hold = float(x0[-2])

    def profile(self, p0: float, p1: float, t0: float) -> Profile:
        return trapezoid(p0, p1, t0, self.vmax, self.amax)

    def reference(self, t: float, target: float):
        if target != self.target:
            p0 = self.ref(t)[0] if self.ref is not None else self.p_hold
            self.ref = self.profile(p0, target, t)
            self.target = target
        return self.ref(t)

    def reference_samples(self, t: np.ndarray, targets: np.ndarray) -> np.ndarray:
        """:meth:`reference` at every sample of a run at once, ``(len(t), 3)``: the profile
        replanned where the target changes (from where the last one is then), each piece
        evaluated on its samples with the profile's ``samples`` (the same values)."""
        t, targets = np.asarray(t, dtype=float), np.asarray(targets, dtype=float)
        out = np.empty((len(t), 3))
        cuts = np.flatnonzero(targets[1:] != targets[:-1]) + 1
        for a, b in zip(np.r_[0, cuts], np.r_[cuts, len(t)]):
            self.reference(t[a], targets[a])       # replans at the change, as sample a would
            out[a:b] = self.ref.samples(t[a:b])
        return out

    def command(self, t: float, meas: Measurement, target: float) -> float:
        p, v, a = self.reference(t, target)
        e = meas.base_position - p
        self.integral += e * self.ctx.dt
        g = self.gains
        return (self.ff * a - g["kp"] * e - g["ki"] * self.integral
                - g["kd"] * (meas.base_velocity - v))
