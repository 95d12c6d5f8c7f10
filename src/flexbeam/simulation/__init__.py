"""The closed-loop simulator: truth plant, sensors, disturbances, the two-rate loop."""

from .disturbance import Disturbance, parse_disturbance
from .targets import parse_target
from .closed_loop import SimulationResult, simulate_c1

__all__ = ["Disturbance", "parse_disturbance", "parse_target", "SimulationResult", "simulate_c1"]
