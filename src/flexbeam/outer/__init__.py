"""The outer loop (section VI): reference grid, time-optimal replanning, explicit law, replanner."""

from .reference import ReferenceGrid, reference_grid
from .timeoptimal import Plan, PlanStatus, TimeOptimalPlanner

__all__ = ["ReferenceGrid", "reference_grid", "Plan", "PlanStatus", "TimeOptimalPlanner"]
