"""C4: PD with strain feedback at the base of the beam, the boundary control of [6]."""

import numpy as np

from .base import TrackingController

__all__ = ["StrainFeedback"]


class StrainFeedback(TrackingController):
    r"""The paper's C4, with the C3 reference and PD gains:

    .. math::

        u = -k_p(p_b - p_{br}) - k_d(\dot p_b - \dot p_{br})
            - k_g\,g(t)\operatorname{sgn}(\dot p_b)\int_0^t |\dot p_b(\tau)|\,g(\tau)\,d\tau

    with :math:`g` the bending strain at the base of the beam in mm/m (per mille), :math:`k_g = 10^4`
    (the paper gives no unit; docs/paper-notes.md N23).
    """

    name = "c4"
    label = "C4 strain feedback"
    kg = 1.0e4
    strain_unit = 1e-3          # g in mm/m

    def start(self, ctx, x0):
        super().start(ctx, x0)
        self.strain_integral = 0.0

    def command(self, t, meas, target):
        p, v, _ = self.reference(t, target)
        g = meas.base_strain / self.strain_unit
        self.strain_integral += abs(meas.base_velocity) * g * self.ctx.dt
        gk = self.gains
        return (-gk["kp"] * (meas.base_position - p) - gk["kd"] * (meas.base_velocity - v)
                - self.kg * g * np.sign(meas.base_velocity) * self.strain_integral)
