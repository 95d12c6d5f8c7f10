"""Status flags of the runtime and the Python reference: one definition, the values of flexbeam_status."""

from __future__ import annotations

import enum

__all__ = ["Status"]


class Status(enum.IntFlag):
    """The bit flags that the C runtime (``flexbeam_status`` in ``runtime/include/flexbeam.h``)
    and the Python reference return; they combine (``Status.OUTSIDE_OMEGA |
    Status.SATURATED``). ``tests/test_status.py`` checks every name and value against the C
    header and the message table."""

    OK = 0
    BAD_SIZE = 1              #: a size argument is out of range; outputs untouched
    NONFINITE_INPUT = 2       #: a non-finite input was replaced by the safe output
    OUTSIDE_OMEGA = 4         #: the tracking error left Omega (V > c2)
    OUTSIDE_PARTITION = 8     #: a point lies outside the explicit law's partition
    SATURATED = 16            #: the command exceeds u_M; the actuator applies S(u)
    BAD_LAW = 32              #: the explicit law's data are inconsistent; u = 0
    BAD_PARAMS = 64           #: a controller parameter is missing or out of range
    FALLBACK_BRAKE = 128      #: outer step: the law did not serve; u_r brakes
    FALLBACK_HOLD = 256       #: outer step: the law did not serve and braking would leave X'
    FALLBACK_TAIL = 512       #: outer step: u_r continues the last plan the law gave

    def describe(self) -> str:
        """The runtime's message for each flag set, joined (``flexbeam_status_message``)."""
        from .runtime import status_message

        if self == Status.OK:
            return status_message(0)
        return "; ".join(status_message(f.value) for f in Status if f.value and f in self)
