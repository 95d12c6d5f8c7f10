"""C2: linear state feedback with an integrator on a chopped ramp (0.5 m/s), section VIII.C."""

import numpy as np

from .base import Controller
from .profiles import chopped_ramp

__all__ = ["LinearStateFeedback"]


class LinearStateFeedback(Controller):
    r"""The linear version of C1's inner law without replanning:

    .. math:: u = -K(x - x_c) - \gamma B^TP\int_0^t (x - x_c)\,d\tau,
              \qquad x_c = [0, 0, p_c, 0]

    with the same K, P, :math:`\gamma` as C1 and :math:`p_c` a ramp of 0.5 m/s to the target.
    """

    name = "c2"
    label = "C2 linear + integrator"
    slope = 0.5

    def start(self, ctx, x0):
        super().start(ctx, x0)
        d = ctx.design
        self.K, self.PB, self.gamma = d.K, d.PB, d.integrator_gain
        self.integral = np.zeros(len(d.K))
        self.target = None
        self.ramp = None
        self.p_hold = float(x0[-2])

    def setpoint(self, t, target) -> float:
        """:math:`p_c(t)`: the chopped ramp, restarted from where it is when the target
        changes (the simulator computes it for a whole run before the C loop,
        :class:`~flexbeam.runtime.LinearLoop`)."""
        if target != self.target:
            p0 = self.ramp(t)[0] if self.ramp is not None else self.p_hold
            self.ramp = chopped_ramp(p0, target, t, self.slope)
            self.target = target
        return self.ramp(t)[0]

    def setpoint_samples(self, t, targets):
        """:meth:`setpoint` at every sample of a run at once (the same values)."""
        t, targets = np.asarray(t, dtype=float), np.asarray(targets, dtype=float)
        out = np.empty(len(t))
        cuts = np.flatnonzero(targets[1:] != targets[:-1]) + 1
        for a, b in zip(np.r_[0, cuts], np.r_[cuts, len(t)]):
            self.setpoint(t[a], targets[a])
            out[a:b] = self.ramp.samples(t[a:b])[:, 0]
        return out

    def command(self, t, meas, target):
        pc = self.setpoint(t, target)
        x = meas.controller_state(self.ctx.phi1_tip)
        x[-2] -= pc
        self.integral += x * self.ctx.dt
        return float(-self.K @ x - self.gamma * (self.PB @ self.integral))
