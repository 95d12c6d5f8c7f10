"""The two-rate loop of C1: the run's reference first (the replanner, every T), then the C fast loop (5 kHz) in one call."""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from .. import runtime
from ..config import Config
from ..inner.design import InnerDesign, design_inner
from ..inner.law import law_parameters
from ..model.plant import zoh
from ..outer.plan_cache import PlanCache
from ..outer.replanner import Replanner
from ..outer.timeoptimal import PlanStatus
from ..outer.setup import planner_for
from .disturbance import Disturbance
from .truth import position_noise, truth_model

__all__ = ["SimulationResult", "simulate_c1", "fast_loop_setup"]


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
    replan_latency_s : ndarray
        Wall time of each replan of the run (periods 1, 2, ...; s).
    prepare_time_s : float
        Wall time of the plans solved before the run (its first plan, the moves between
        known target positions; :meth:`~flexbeam.outer.replanner.Replanner.prepare`).
    """

    t: np.ndarray
    log: dict
    x_ref: np.ndarray
    replan_status: list = field(default_factory=list)
    wall_time_s: float = 0.0
    design: InnerDesign | None = None
    explicit: dict | None = None
    replan_latency_s: np.ndarray = field(default_factory=lambda: np.zeros(0))
    prepare_time_s: float = 0.0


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
                law_fallback: str = "controller", plan_cache: bool = False) -> SimulationResult:
    r"""Simulate C1 (inner law + replanner) on the truth plant of ``cfg``.

    Every outer period :math:`T`: the replanner gives the segment of :math:`u_r` and advances
    with :math:`p_{ed}((k+1)T)`; the fast loop runs :math:`T f_s` inner samples with each
    segment (sensors, law, saturation, friction, exact ZOH plant and reference steps). The
    replanner never reads the plant, so all segments are computed first and the fast loop
    runs the whole run in one C call.

    Parameters
    ----------
    target : callable
        :math:`p_{ed}(t)`.
    engine : {"c", "python"}
        The whole run in one C call (``flexbeam_sim_run_periods``) once the reference is
        computed, or the same C pieces (plant, sensors, law) composed sample by sample from
        Python: a cross-check of the loop's wiring and the benchmark's comparison.
    exact_velocity : bool
        Velocities from the true state instead of differencing the (quantised) positions.
    noise_seed : int
        Seed of the position noise (``[simulation] position_noise``).
    design, planner : optional
        The controller built beforehand (:func:`~flexbeam.inner.design.design_inner`,
        :func:`~flexbeam.outer.setup.planner_for` with that design): campaigns and benchmarks
        build it once for many runs.
    law : ExplicitLaw, optional
        Run the outer loop from the explicit law (31) on the grid :math:`T_s = T`; the
        result's ``explicit`` says how many periods the law served and what served the
        others. The law must have been built for this config.
    law_fallback : {"controller", "planner"}
        With ``law``: ``"controller"`` runs the C controller's outer step itself
        (:class:`~flexbeam.outer.law_loop.ControllerOuterLoop`: law region, rest, the last
        region's plan tail, brake, hold), so that ``flexbeam export``'s controller and the
        controller FMU reproduce the run bit for bit; ``"planner"`` evaluates the law from
        Python (:class:`~flexbeam.outer.replanner.Replanner`) and asks the online planner
        where it has no region (numpy's propagation of :math:`x_r`).
    plan_cache : bool
        Without ``law``: the first plan is always solved before the run (the target at
        :math:`T` is known) and served from an exact cache, which leaves the run unchanged.
        When the target has ``samples`` (all its values known) and changes during the run,
        the whole outer loop is run before the run into that exact cache
        (:meth:`~flexbeam.outer.replanner.Replanner.prepare` with ``ahead``): every replan
        of the run is then a lookup, and the run is still unchanged. With ``plan_cache``,
        every rest-to-rest move between the target's known positions (``target.positions``,
        a square wave's) is solved before the run and its mirror images serve the return
        moves (:class:`~flexbeam.outer.plan_cache.PlanCache` with
        ``symmetric=True``): no solve during the run, at the price of differences at the
        solver's tolerance that the quantised loop can grow to a few sensor quanta.
    """
    if law_fallback not in ("controller", "planner"):
        raise ValueError(f"law_fallback = {law_fallback!r}: must be 'controller' or 'planner'")
    if engine not in ("c", "python"):
        raise ValueError(f"engine = {engine!r}: must be 'c' or 'python'")
    if not duration > 0:
        raise ValueError(f"duration = {duration!r}: must be > 0")
    t0 = time.perf_counter()
    design = design or design_inner(cfg)
    T = cfg.outer.period
    if planner is None or (law is not None and abs(planner.grid.Ts - T) > 1e-12):
        planner, _ = planner_for(cfg, design=design,
                                 sample_period=T if law is not None else None,
                                 horizon_guesses=law is None)
    planner.reset()
    truth, kw = _truth_and_loop(cfg, design, disturbance, x0, exact_velocity)
    if law is not None and law_fallback == "controller":
        from ..controller_data import controller_data
        from ..outer.explicit import check_law_matches
        from ..outer.law_loop import ControllerOuterLoop

        check_law_matches(law, planner)
        replanner = ControllerOuterLoop(controller_data(
            design, planner, Ad_ref=kw["Ad_ref"], Bd_ref=kw["Bd_ref"], dt=kw["dt"],
            law=law).binding())
    else:
        replanner = Replanner(planner, T, law=law,
                              cache=PlanCache(planner, symmetric=plan_cache) if law is None
                              else None)
    dt = kw["dt"]
    per_period = int(round(T / dt))
    hold = int(round(planner.grid.Ts / dt))
    periods = int(np.ceil(duration / T - 1e-9))
    total = periods * per_period
    t = dt * np.arange(total)
    delta = disturbance.samples(t)
    sigma_n = cfg.simulation.position_noise
    noise = position_noise(noise_seed, sigma_n, total) if sigma_n > 0 else None
    log = np.empty((total, len(runtime.SIM_LOG_FIELDS)))
    u_rs = np.empty(total)
    targets = np.empty(total)
    xrefs = np.empty((periods, len(kw["x_ref0"])))
    statuses = []
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=periods, desc="simulate", unit="period", leave=False)
    # the reference first: the replanner never reads the plant, so the whole run's u_r and
    # the x_r at each period start are known before the fast loop runs them
    seg = replanner.start(kw["x_ref0"], target(0.0))
    # the targets of the replans (at T, 2T, ...) on one array where the target allows it
    # (the same values as one call each): a run of one target whose plan the replanner
    # reuses is then continued in one call (Replanner.advance_tail, the same numbers)
    many = getattr(target, "samples", None) if law is None else None
    ahead = np.asarray(many(T * np.arange(1, periods)), dtype=float) if many else None
    if ahead is None and periods > 1 and isinstance(replanner, Replanner):
        # targets not known before the run: a replan during it may search, and one that
        # DAQP cannot decide falls back to HiGHS, whose import (0.3 s) is paid here instead
        planner.load_fallback()
    if periods > 1:                  # the plans the run will need, where the targets are known
        # when the target changes during the run, its whole outer loop runs before it
        # (Replanner.prepare with ahead): every replan of the run is then a cache lookup
        changes = ahead is not None and not plan_cache and bool(np.any(ahead != ahead[0]))
        known = getattr(target, "positions", ()) if plan_cache else ()
        if changes:
            replanner.prepare(target(T), known, ahead=ahead)
        else:
            replanner.prepare(target(T), known)

    def record(j, seg):
        sl = slice(j * per_period, (j + 1) * per_period)
        u_rs[sl] = np.repeat(seg.u, hold)[:per_period]
        targets[sl] = seg.target
        xrefs[j] = seg.x_start
        statuses.append(seg.status)

    record(0, seg)
    k = 0                            # the last period whose segment is recorded
    while True:
        # the segment after the last period is never run: without a law it would cost a
        # solve; with one, its outer step is counted as the exported controller counts its
        # steps (one per period, each fetching the next period's u_r)
        if k + 1 >= periods:
            if law is not None:
                replanner.advance(target((k + 1) * T))
            break
        if ahead is not None:        # periods k+1 .. k+c with the target ahead[k]
            same = ahead[k:] == ahead[k]
            c = len(same) if same.all() else int(np.argmin(same))
            U, X = replanner.advance_tail(ahead[k], c)
            if len(U):
                block = slice((k + 1) * per_period, (k + 1 + c) * per_period)
                u_rs[block] = np.repeat(U, hold, axis=1)[:, :per_period].reshape(-1)
                targets[block] = float(ahead[k])
                xrefs[k + 1:k + 1 + c] = X
                statuses.extend([PlanStatus.TAIL] * c)
                k += c
                if bar is not None:
                    bar.update(c)
                continue
        seg = replanner.advance(ahead[k] if ahead is not None else target((k + 1) * T))
        k += 1
        record(k, seg)
        if bar is not None:
            bar.update(1)
    if bar is not None:
        bar.close()
    if engine == "c":
        runtime.FastLoop(**kw).run_periods(xrefs, u_rs, delta, log, noise)
    else:
        loop = _SampleLoop(**kw)
        for k in range(periods):
            sl = slice(k * per_period, (k + 1) * per_period)
            loop.x_ref = xrefs[k].copy()
            loop.run(u_rs[sl], delta[sl], log[sl], None if noise is None else noise[sl])
    out = {name: log[:, i] for i, name in enumerate(runtime.SIM_LOG_FIELDS)}
    out["status"] = out["status"].astype(int)
    out["u_r"] = u_rs
    out["target"] = targets
    n = int(round(duration / dt))
    return SimulationResult(t=t[:n], log={k: v[:n] for k, v in out.items()}, x_ref=xrefs,
                            replan_status=statuses, wall_time_s=time.perf_counter() - t0,
                            design=design, explicit=replanner.explicit_summary,
                            replan_latency_s=np.array(replanner.latencies),
                            prepare_time_s=replanner.prepare_time_s)


class _SampleLoop:
    """C1's fast loop composed one sample at a time from Python out of the C pieces: the C
    plant and sensors (:class:`flexbeam.runtime.Plant`), the C inner law (or the law on the
    estimated state) and the C reference step. No arithmetic of its own: it cross-checks the
    wiring of ``flexbeam_sim_run`` (order of sensing, law, saturation, delay, adversarial
    push, plant and reference steps), and in the benchmark shows what one C call buys."""

    def __init__(self, *, Ad, Bd, tip_row, Ad_ref, Bd_ref, inner, x0, x_ref0, phi1_tip,
                 quantum, coulomb, stick_velocity, input_limit, dt, adversarial=0.0,
                 exact_velocity=False, estimator=None, delay=0):
        self.plant = runtime.Plant(Ad=Ad, Bd=Bd, tip_row=tip_row, x0=x0, quantum=quantum,
                                   coulomb=coulomb, stick_velocity=stick_velocity,
                                   input_limit=input_limit, dt=dt,
                                   exact_velocity=exact_velocity, phi1_tip=phi1_tip)
        self.estimated = estimator is not None
        self.law = (runtime.EstimatedInnerLaw(inner, estimator, estimator.initial_state(x_ref0))
                    if self.estimated else runtime.InnerLaw(inner))
        self.x_ref = np.array(x_ref0, dtype=float)
        self.Ad_ref, self.Bd_ref = Ad_ref, Bd_ref
        self.u_max, self.adv = input_limit, adversarial
        self.delay, self.held = int(delay), 0.0

    def run(self, u_r, delta, log, noise=None):
        pl = self.plant
        for k in range(len(u_r)):
            meas, y = pl.sense(None if noise is None else noise[k])
            u, status = self.law.step(y if self.estimated else meas, self.x_ref, u_r[k])
            zpb = self.law.output.zPB
            s_u = runtime.saturate(u, self.u_max)
            if self.delay:               # computed now, applied from the next sample on
                s_u, self.held = self.held, s_u
            drive = s_u + delta[k]
            if self.adv > 0 and zpb != 0:
                drive += self.adv if zpb > 0 else -self.adv
            log[k] = (u, s_u) + pl.true_outputs() + (self.law.output.V, status)
            pl.advance(drive)
            self.x_ref = runtime.propagate(self.Ad_ref, self.Bd_ref, u_r[k], self.x_ref)
