"""Jerk-limited (Ruckig) reference with the paper's velocity/acceleration limits, tracked by PID."""

from .base import TrackingController
from .profiles import jerk_limited

__all__ = ["JerkLimited"]

#: Jerk limit (m/s^3): the acceleration ramps in 28 ms = 2 periods of mode 2 (490 rad/s), a
#: third of mode 1's period; a common rule for not exciting the higher modes.
JERK_LIMIT = 500.0


class JerkLimited(TrackingController):
    """Ruckig's time-optimal jerk-limited move (2 m/s, 14 m/s^2, 500 m/s^3) + the C3 PID."""

    name = "ruckig"
    label = "Ruckig jerk-limited + PID"
    jmax = JERK_LIMIT

    def profile(self, p0, p1, t0):
        return jerk_limited(p0, p1, t0, self.vmax, self.amax, self.jmax)
