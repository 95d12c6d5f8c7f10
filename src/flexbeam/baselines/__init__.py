"""Baselines of section VIII.C (C2, C3, C4) and the industrial alternatives (ZV, ZVD, Ruckig).

Each controller is one file with one class; :data:`BASELINES` maps the names used by
``flexbeam simulate --controller`` and ``flexbeam compare`` to the classes.
"""

from .base import Context, Controller, TrackingController
from .c2_linear import LinearStateFeedback
from .c3_pid import PidMotorOnly
from .c4_strain import StrainFeedback
from .jerk_limited import JerkLimited
from .shaping import ZV, ZVD

#: name -> controller class (C1, the two-loop controller, is simulated by the C fast loop)
BASELINES = {"c2": LinearStateFeedback, "c3": PidMotorOnly, "c4": StrainFeedback, "zv": ZV,
             "zvd": ZVD, "ruckig": JerkLimited}

__all__ = ["Context", "Controller", "TrackingController", "BASELINES", "LinearStateFeedback",
           "PidMotorOnly", "StrainFeedback", "ZV", "ZVD", "JerkLimited"]
