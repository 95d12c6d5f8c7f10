"""One campaign case: the perturbed truth, the certificate's assumptions for it, the run, its row."""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from ..analysis.metrics import run_metrics
from ..config import CONSTRAINED_OUTPUTS, Config
from ..inner.design import InnerDesign, design_inner
from ..inner.spillover import spillover
from ..model.plant import state_space
from ..outer.setup import planner_for
from ..simulation.disturbance import Disturbance
from ..simulation.run import CONTROLLER_NAMES, simulate
from ..simulation.targets import constant_target
from .spec import Case

__all__ = ["Controllers", "truth_config", "assumptions", "disturbance_of", "run_case",
           "case_rows", "simulate_case",
           "METRIC_KEYS"]

METRIC_KEYS = ("settling_time", "peak_tip_deflection", "peak_tip_deflection_rate",
               "peak_base_velocity", "max_abs_input", "saturated_samples", "steady_state_error",
               "iae")


@dataclass
class Controllers:
    """The nominal controller built once per process: design, planner, config."""

    cfg: Config
    design: InnerDesign
    planner: object
    law: object = None

    @classmethod
    def build(cls, cfg: Config, law=None) -> Controllers:
        """With an explicit ``law``, C1's outer loop runs from it, its planner (the fallback)
        on the law's grid :math:`T_s = T`."""
        design = design_inner(cfg)
        planner, _ = planner_for(cfg, design=design,
                                 sample_period=cfg.outer.period if law is not None else None)
        if law is not None:
            from ..outer.explicit import check_law_matches

            check_law_matches(law, planner)
        return cls(cfg=cfg, design=design, planner=planner, law=law)


def truth_config(cfg: Config, case: Case) -> Config:
    """The truth of ``case``: mode frequencies times :math:`1+\\delta_i`, the tip mass scaled,
    its friction and sensors. The controller keeps ``cfg``."""
    modes = max(len(case.mismatch), cfg.modes)
    nominal = state_space(cfg, modes).modes.omega
    mism = np.zeros(modes)
    mism[:min(modes, len(case.mismatch))] = case.mismatch[:modes]
    beam = replace(cfg.beam, tip_mass=cfg.beam.tip_mass * case.tip_mass_scale,
                   measured_frequencies=tuple(float(w) for w in nominal * (1.0 + mism)))
    sim = replace(cfg.simulation, truth_modes=modes, coulomb_friction=case.coulomb_friction,
                  sensor_resolution=case.sensor_resolution, position_noise=case.position_noise)
    return replace(cfg, beam=beam, simulation=sim)


def disturbance_of(case: Case, bound: float, controller: str) -> tuple[Disturbance, str]:
    """The case's :math:`\\Delta'(t)`; for the baselines (no :math:`z^TPB`) the adversarial
    shape becomes a square wave at the case's frequency. Returns it and the shape used."""
    A = case.level * bound
    shape = case.shape
    if shape == "adversarial" and controller != "c1":
        shape = "square"
    if shape == "none" or A == 0.0:
        return Disturbance("none"), shape
    if shape == "adversarial":
        return Disturbance("adversarial", A), shape
    if shape in ("constant", "random"):
        return Disturbance(shape, A, seed=case.seed), shape
    return Disturbance(shape, A, case.frequency, seed=case.seed), shape


def assumptions(ctl: Controllers, truth_cfg: Config, case: Case, tolerance: float = 0.0
                ) -> dict:
    r"""Whether the certificate's assumptions hold for this case (docs/paper-notes.md N25, N28).

    - ``disturbance_within_bound``: Assumption 1 (12) for the lumped matched disturbance,
      :math:`\max|\Delta'| + F_c/k \le d`.
    - ``model_matches``: the truth is within the declared truth of the controller's config: at
      most ``[simulation] truth_modes`` modes (and at least the controller's model), each
      frequency within :math:`1 \pm \delta_i` of nominal (``[beam] frequency_uncertainty``)
      and the tip mass within :math:`1 \pm` ``[beam] tip_mass_uncertainty``, each widened by
      ``tolerance`` (relative). With no declared uncertainty this is the paper's certificate:
      the truth is the model.
    - ``spillover_stable``: the linear-region loop on the case's truth plant, sampled at the
      inner rate, is stable (Remark 3).

    - ``sensors_within`` (reported, not part of ``assumptions_held``): the case's quantum is
      at most the config's ``[simulation] sensor_resolution`` and its position noise at most
      the config's ``position_noise``. The certificate of the moves (:mod:`flexbeam.inner.moves`,
      N36) bounds the quantisation error by :math:`q/2` and knows no Gaussian noise, so only
      these cases are inside it whole; "held" follows the issue's definition (the truth and
      the disturbance within what was declared) and the sensors' effect is what the campaign
      measures.
    """
    d = ctl.design
    cfg = ctl.cfg
    k = cfg.stage.force_constant
    level = case.level * cfg.disturbance_bound if case.shape != "none" else 0.0
    within = level + case.coulomb_friction / k <= cfg.disturbance_bound
    truth_modes = max(truth_cfg.simulation.truth_modes, truth_cfg.modes)
    declared_modes = max(cfg.simulation.truth_modes, d.model.modes.count)
    mism = list(case.mismatch[:truth_modes])
    matches = (d.model.modes.count <= truth_modes <= declared_modes
               and all(abs(m) <= cfg.beam.frequency_uncertainty_of(i) + tolerance
                       for i, m in enumerate(mism))
               and abs(case.tip_mass_scale - 1.0) <= cfg.beam.tip_mass_uncertainty + tolerance)
    truth = state_space(truth_cfg, truth_modes)
    sp = spillover(d, truth)
    sensors = (case.sensor_resolution <= cfg.simulation.sensor_resolution * (1 + 1e-12)
               and case.position_noise <= cfg.simulation.position_noise)
    return {"disturbance_within_bound": bool(within), "model_matches": bool(matches),
            "spillover_stable": bool(sp.stable), "sensors_within": bool(sensors),
            "assumptions_held": bool(within and matches and sp.stable)}


def simulate_case(ctl: Controllers, case: Case, controller: str = "c1",
                  duration: float = 1.5, truth: Config | None = None):
    """The closed-loop run of ``case``: ``(result, truth_config, shape_used)``; ``truth`` is
    :func:`truth_config` of the case when the caller has it already."""
    if controller not in CONTROLLER_NAMES:
        raise ValueError(f"controller = {controller!r}: must be one of "
                         f"{', '.join(CONTROLLER_NAMES)}")
    tcfg = truth or truth_config(ctl.cfg, case)
    dist, shape_used = disturbance_of(case, ctl.cfg.disturbance_bound, controller)
    x0 = np.zeros(2 * max(tcfg.simulation.truth_modes, tcfg.modes) + 2)
    x0[-2] = case.start

    target = constant_target(case.target)
    r = simulate(tcfg, controller, duration=duration, target=target, disturbance=dist,
                 design=ctl.design, seed=case.seed, controller_cfg=ctl.cfg,
                 planner=ctl.planner, x0=x0, law=ctl.law if controller == "c1" else None)
    return r, tcfg, shape_used


def case_rows(ctl: Controllers, case: Case, controllers, duration: float = 1.5,
              tolerance: float = 0.0) -> list[dict]:
    """Run ``case`` with each controller for ``duration`` s; one row each: parameters,
    assumptions (they depend on the case only, so they are worked out once), metrics.

    Never returns NaN: a run that fails numerically raises, naming the case.
    """
    tcfg = truth_config(ctl.cfg, case)
    held = assumptions(ctl, tcfg, case, tolerance)
    rows = []
    for controller in controllers:
        try:
            r, _, shape_used = simulate_case(ctl, case, controller, duration, truth=tcfg)
            m = run_metrics(r, ctl.cfg, smoothness=False)   # the table has no smoothness
        except FloatingPointError as exc:
            raise FloatingPointError(f"case {case.case_id} (seed {case.seed}), {controller}: "
                                     f"{exc}") from None
        row = {"controller": controller, **case.row(), "shape_used": shape_used,
               "level_volts": case.level * ctl.cfg.disturbance_bound, **held}
        for key in METRIC_KEYS:
            row[key] = m[key]
        for key in CONSTRAINED_OUTPUTS:
            row[f"violations_{key}"] = m["violations"][key]
        row["violations"] = sum(m["violations"][key] for key in CONSTRAINED_OUTPUTS)
        row["peak_V_ratio"] = (m["peak_V_over_c2"] if controller == "c1" else None)
        if ctl.law is not None:
            ex = r.explicit if controller == "c1" else None
            row["explicit_served"] = None if ex is None else ex["served"]
            row["explicit_fell_back"] = None if ex is None else ex["fell_back"]
        rows.append(row)
    return rows


def run_case(ctl: Controllers, case: Case, controller: str = "c1", duration: float = 1.5,
             tolerance: float = 0.0) -> dict:
    """The row of ``case`` with one controller (:func:`case_rows`)."""
    return case_rows(ctl, case, [controller], duration, tolerance)[0]
