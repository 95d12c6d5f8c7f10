"""ZV and ZVD input shaping of the C3 trapezoid on the first mode (industrial alternatives)."""

from .base import TrackingController
from .profiles import shaped, trapezoid, zv_impulses, zvd_impulses

__all__ = ["ZV", "ZVD"]


class ZV(TrackingController):
    r"""The C3 trapezoid convolved with a zero-vibration shaper tuned to mode 1
    (:math:`\omega_1` and :math:`\xi_1` of the model), tracked by the C3 PID."""

    name = "zv"
    label = "ZV shaping + PID"
    impulses = staticmethod(zv_impulses)

    def profile(self, p0, p1, t0):
        bm = self.ctx.design.model.modes
        A, d = self.impulses(float(bm.omega[0]), float(bm.damping[0]))
        return shaped(trapezoid(p0, p1, t0, self.vmax, self.amax), A, d)


class ZVD(ZV):
    """As :class:`ZV` with the more robust zero-vibration-derivative shaper."""

    name = "zvd"
    label = "ZVD shaping + PID"
    impulses = staticmethod(zvd_impulses)
