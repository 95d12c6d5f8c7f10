"""Build the outer loop from a configuration: certified budget, grid, planner."""

from __future__ import annotations

from typing import Callable

import numpy as np

from ..config import Config
from ..inner.design import DesignError, InnerDesign, design_inner
from .reference import reference_grid
from .timeoptimal import TimeOptimalPlanner

__all__ = ["planner_for", "load_law"]


def planner_for(cfg: Config, *, sample_period: float | None = None, solver: str = "daqp",
                design: InnerDesign | None = None, horizon_guesses: bool = False,
                progress: bool | Callable[[int], None] | None = None
                ) -> tuple[TimeOptimalPlanner, InnerDesign]:
    """The planner of ``cfg`` on its grid ``[outer] sample_period`` (or ``sample_period``),
    with the inner design's certified budget ``reference_input_limit`` and the set X'.

    ``horizon_guesses``: for a planner that replans a run (the closed loop, the API's
    :class:`~flexbeam.TwoLoop`). With ``[outer] horizon_table`` > 0 it then begins its
    searches from moving starts at the guesses of a table of that many entries
    (:func:`~flexbeam.outer.horizon_table.horizon_table`, made on first use and
    remembered; ``progress`` as there)."""
    design = design or design_inner(cfg)
    Ts = cfg.outer.sample_period if sample_period is None else sample_period
    try:
        with np.errstate(over="raise", invalid="raise"):
            grid = reference_grid(cfg, design.model, design.reference_input_limit, Ts)
    except (ValueError, np.linalg.LinAlgError, OverflowError, FloatingPointError) as exc:
        raise DesignError(f"{cfg.source}: the outer loop cannot be set up ({exc})") from None
    planner = TimeOptimalPlanner(grid, cfg.outer.max_horizon,
                                 force_constant=cfg.stage.force_constant,
                                 viscous_friction=cfg.stage.viscous_friction, solver=solver)
    if horizon_guesses and cfg.outer.horizon_table:
        from .horizon_table import horizon_table

        planner.horizon_table = horizon_table(planner, cfg.outer.horizon_table,
                                              progress=progress)
    return planner, design


def load_law(cfg: Config, path, design: InnerDesign | None = None):
    """The explicit law in ``path``, checked completely
    (:meth:`~flexbeam.outer.law.ExplicitLaw.load`) and against the planner of ``cfg``
    on the replanning grid ``[outer] period``, for which laws are built.

    Raises
    ------
    LawFileError
        For an unreadable or corrupted file, or a law built for another design (naming the
        first item that differs).
    """
    from .law import ExplicitLaw, check_law_matches

    law = ExplicitLaw.load(path)
    planner, _ = planner_for(cfg, sample_period=cfg.outer.period, design=design)
    check_law_matches(law, planner, source=str(path))
    return law
