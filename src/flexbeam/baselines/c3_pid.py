"""C3: PID on the motor only with a trapezoidal reference (14 m/s^2, 2 m/s), section VIII.C."""

from .base import TrackingController

__all__ = ["PidMotorOnly"]


class PidMotorOnly(TrackingController):
    """The paper's C3: the beam's flexibility is ignored; see :class:`TrackingController`."""

    name = "c3"
    label = "C3 PID (motor only)"
