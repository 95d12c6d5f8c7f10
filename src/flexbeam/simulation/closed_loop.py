"""The two-rate closed loop of C1: the fast loop in C (5 kHz), the replanner in Python (every T)."""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from .. import runtime
from ..config import Config
from ..inner.design import InnerDesign, design_inner
from ..inner.law import law_parameters
from ..model.plant import zoh
from ..outer.replanner import Replanner
from ..outer.setup import planner_for
from .disturbance import Disturbance
from .truth import TruthSimulator, truth_model

__all__ = ["SimulationResult", "simulate_c1", "python_fast_loop", "fast_loop_setup"]


@dataclass
class SimulationResult:
    """Time series of a closed-loop run (one row per inner sample, at its start).

    Attributes
    ----------
    t : ndarray
        Sample times (s).
    log : dict of ndarray
        :data:`flexbeam.runtime.SIM_LOG_FIELDS` plus ``target`` and ``u_r``.
    x_ref : ndarray
        Reference state at each outer period start.
    replan_status : list of str
    wall_time_s : float
    explicit : dict or None
        C1 with an explicit law: the periods it served and those that fell back, by reason
        (:attr:`~flexbeam.outer.replanner.Replanner.explicit_summary`).
    """

    t: np.ndarray
    log: dict
    x_ref: np.ndarray
    replan_status: list = field(default_factory=list)
    wall_time_s: float = 0.0
    design: InnerDesign | None = None
    explicit: dict | None = None


def _truth_and_loop(cfg: Config, design: InnerDesign, disturbance: Disturbance, x0,
                    exact_velocity: bool = False):
    sim = cfg.simulation
    truth = truth_model(cfg)
    dt = 1.0 / design.sample_rate
    Ad, Bd = zoh(truth.A, truth.B, dt)
    Adr, Bdr = zoh(design.model.A, design.model.B, dt)
    x0 = np.zeros(truth.n_states) if x0 is None else np.asarray(x0, dtype=float)
    x_ref0 = np.zeros(design.model.n_states)
    x_ref0[-2], x_ref0[-1] = x0[-2], x0[-1]
    kw = dict(Ad=Ad, Bd=Bd[:, 0], tip_row=truth.output("tip_position"), Ad_ref=Adr,
              Bd_ref=Bdr[:, 0], inner=law_parameters(design), x0=x0, x_ref0=x_ref0,
              phi1_tip=float(design.model.modes.phi_tip[0]),
              quantum=sim.sensor_resolution,
              coulomb=sim.coulomb_friction / cfg.stage.force_constant,
              stick_velocity=sim.stick_velocity, input_limit=cfg.stage.input_limit, dt=dt,
              adversarial=disturbance.adversarial, exact_velocity=exact_velocity,
              delay=cfg.inner.computation_delay)
    if design.estimator is not None:
        kw["estimator"] = design.estimator
    return truth, kw


def fast_loop_setup(cfg: Config, design: InnerDesign, disturbance: Disturbance, x0=None,
                    exact_velocity: bool = False) -> tuple:
    """The truth model and the keyword arguments of :class:`flexbeam.runtime.FastLoop` for
    ``cfg`` and ``design``: the truth's and the reference model's ZOH pairs at the inner rate,
    the sensors, the friction and the start states (``x_ref0`` at the truth's base state). The
    one definition of the fast loop's data, for :func:`simulate_c1` and ``flexbeam export``."""
    return _truth_and_loop(cfg, design, disturbance, x0, exact_velocity)


def simulate_c1(cfg: Config, *, duration: float, target, disturbance: Disturbance,
                x0=None, engine: str = "c", design: InnerDesign | None = None,
                exact_velocity: bool = False, noise_seed: int = 0,
                progress: bool = False, planner=None, law=None,
                law_tails: bool = False) -> SimulationResult:
    r"""Simulate C1 (inner law + replanner) on the truth plant of ``cfg``.

    Every outer period :math:`T`: the replanner gives the segment of :math:`u_r`; the fast loop
    runs :math:`T f_s` inner samples with it (sensors, law, saturation, friction, exact ZOH
    plant and reference steps); then the replanner advances with :math:`p_{ed}((k+1)T)`.

    Parameters
    ----------
    target : callable
        :math:`p_{ed}(t)`.
    engine : {"c", "python"}
        The fast loop in C (``flexbeam_sim_run``), or the same loop driven step by step from
        Python (the inner law still in C): a cross-check and the benchmark's comparison.
    exact_velocity : bool
        Velocities from the true state instead of differencing the (quantised) positions.
    noise_seed : int
        Seed of the position noise (``[simulation] position_noise``).
    design, planner : optional
        The controller built beforehand (:func:`~flexbeam.inner.design.design_inner`,
        :func:`~flexbeam.outer.setup.planner_for` with that design): campaigns and benchmarks
        build it once for many runs.
    law : ExplicitLaw, optional
        Run the outer loop from the explicit law (31) on the grid :math:`T_s = T`, with the
        online planner on the same grid as its fallback; the result's ``explicit`` says how
        many periods the law served. The law must have been built for this config.
    law_tails : bool
        With ``law``: outside the partition, follow the rest of the last region's plan
        (:func:`~flexbeam.outer.explicit.plan_tails`) before asking the online planner, as
        the exported C controller does (``flexbeam export``).
    """
    if engine not in ("c", "python"):
        raise ValueError(f"engine = {engine!r}: must be 'c' or 'python'")
    if not duration > 0:
        raise ValueError(f"duration = {duration!r}: must be > 0")
    t0 = time.perf_counter()
    design = design or design_inner(cfg)
    T = cfg.outer.period
    if planner is None or (law is not None and abs(planner.grid.Ts - T) > 1e-12):
        planner, _ = planner_for(cfg, design=design,
                                 sample_period=T if law is not None else None)
    planner.reset()
    tails = None
    if law is not None and law_tails:
        from ..outer.explicit import plan_tails

        tails = plan_tails(law, planner)
    replanner = Replanner(planner, T, law=law, tails=tails)
    truth, kw = _truth_and_loop(cfg, design, disturbance, x0, exact_velocity)
    loop = runtime.FastLoop(**kw) if engine == "c" else python_fast_loop(cfg, **kw)
    dt = kw["dt"]
    per_period = int(round(T / dt))
    hold = int(round(planner.grid.Ts / dt))
    periods = int(np.ceil(duration / T - 1e-9))
    seg = replanner.start(kw["x_ref0"], target(0.0))
    total = periods * per_period
    t = dt * np.arange(total)
    delta = disturbance.samples(t)
    sigma_n = cfg.simulation.position_noise
    noise = (np.random.default_rng(noise_seed).normal(0.0, sigma_n, (total, 2))
             if sigma_n > 0 else None)
    log = np.empty((total, len(runtime.SIM_LOG_FIELDS)))
    u_rs = np.empty(total)
    targets = np.empty(total)
    xrefs, statuses = [], []
    from tqdm import tqdm

    for k in tqdm(range(periods), disable=not progress, desc="simulate", unit="period",
                  leave=False):
        sl = slice(k * per_period, (k + 1) * per_period)
        u_r = np.repeat(seg.u, hold)[:per_period]
        loop.set_reference(seg.x_start)
        loop.run(u_r, delta[sl], log[sl], None if noise is None else noise[sl])
        u_rs[sl] = u_r
        targets[sl] = seg.target
        xrefs.append(seg.x_start)
        statuses.append(seg.status)
        seg = replanner.advance(target((k + 1) * T))
    out = {name: log[:, i] for i, name in enumerate(runtime.SIM_LOG_FIELDS)}
    out["status"] = out["status"].astype(int)
    out["u_r"] = u_rs
    out["target"] = targets
    n = int(round(duration / dt))
    return SimulationResult(t=t[:n], log={k: v[:n] for k, v in out.items()}, x_ref=np.array(xrefs),
                            replan_status=statuses, wall_time_s=time.perf_counter() - t0,
                            design=design, explicit=replanner.explicit_summary)


class python_fast_loop:  # noqa: N801 - mirrors runtime.FastLoop
    """The fast loop of ``runtime/src/sim.c`` driven step by step from Python.

    The plant and sensors are :class:`~flexbeam.simulation.truth.TruthSimulator` (the same
    arithmetic, in numpy), the inner law the C one through ctypes. It cross-checks the C loop
    and, in the benchmark, shows what running the fast loop in C buys.
    """

    def __init__(self, cfg: Config, *, inner, x0, x_ref0, Ad_ref, Bd_ref, phi1_tip, dt,
                 adversarial=0.0, exact_velocity=False, estimator=None, delay=0,
                 **_ignored):
        self.truth = TruthSimulator(cfg, dt, x0=x0, exact_velocity=exact_velocity)
        self.estimated = estimator is not None
        self.law = (runtime.EstimatedInnerLaw(inner, estimator, estimator.initial_state(x_ref0))
                    if self.estimated else runtime.InnerLaw(inner))
        self.x_ref = np.array(x_ref0, dtype=float)
        self.Ad_ref, self.Bd_ref = Ad_ref, Bd_ref
        self.phi1, self.adv = phi1_tip, adversarial
        self.delay, self.held = int(delay), 0.0

    def set_reference(self, x_ref) -> None:
        self.x_ref = np.array(x_ref, dtype=float)

    def run(self, u_r, delta, log=None, noise=None):
        tr = self.truth
        if log is None:
            log = np.empty((len(u_r), len(runtime.SIM_LOG_FIELDS)))
        zero = (0.0, 0.0)
        status_all = 0
        for k in range(len(u_r)):
            m = tr.measure(zero if noise is None else noise[k])
            meas = ((m.tip_deflection, m.base_position) if self.estimated
                    else m.controller_state(self.phi1))
            u, status = self.law.step(meas, self.x_ref, u_r[k])
            status_all |= status
            zpb = self.law.output.zPB
            s_u = tr.saturate(u)
            if self.delay:               # computed now, applied from the next sample on
                s_u, self.held = self.held, s_u
            drive = s_u + delta[k]
            if self.adv > 0 and zpb != 0:
                drive += self.adv if zpb > 0 else -self.adv
            log[k] = (u, s_u) + tr.true_outputs() + (self.law.output.V, status)
            tr.step(drive)
            self.x_ref = self.Ad_ref @ self.x_ref + self.Bd_ref * u_r[k]
        return log, status_all
