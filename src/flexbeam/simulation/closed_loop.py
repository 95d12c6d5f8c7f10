"""The two-rate closed loop of C1: the fast loop in C (5 kHz), the replanner in Python (every T)."""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from .. import runtime
from ..config import Config
from ..inner.design import InnerDesign, design_inner
from ..inner.law import law_parameters
from ..model.plant import state_space, zoh
from ..outer.replanner import Replanner
from ..outer.setup import planner_for
from .disturbance import Disturbance

__all__ = ["SimulationResult", "simulate_c1", "python_fast_loop"]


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
    """

    t: np.ndarray
    log: dict
    x_ref: np.ndarray
    replan_status: list = field(default_factory=list)
    wall_time_s: float = 0.0
    design: InnerDesign | None = None


def _truth_and_loop(cfg: Config, design: InnerDesign, disturbance: Disturbance, x0,
                    exact_velocity: bool = False):
    sim = cfg.simulation
    truth = state_space(cfg, max(sim.truth_modes, cfg.modes))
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
              adversarial=disturbance.adversarial, exact_velocity=exact_velocity)
    return truth, kw


def simulate_c1(cfg: Config, *, duration: float, target, disturbance: Disturbance,
                x0=None, engine: str = "c", design: InnerDesign | None = None,
                exact_velocity: bool = False, progress: bool = False) -> SimulationResult:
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
    """
    if engine not in ("c", "python"):
        raise ValueError(f"engine = {engine!r}: must be 'c' or 'python'")
    if not duration > 0:
        raise ValueError(f"duration = {duration!r}: must be > 0")
    t0 = time.perf_counter()
    design = design or design_inner(cfg)
    planner, _ = planner_for(cfg, design=design)
    T = cfg.outer.period
    replanner = Replanner(planner, T)
    truth, kw = _truth_and_loop(cfg, design, disturbance, x0, exact_velocity)
    loop = runtime.FastLoop(**kw) if engine == "c" else python_fast_loop(**kw)
    dt = kw["dt"]
    per_period = int(round(T / dt))
    hold = int(round(planner.grid.Ts / dt))
    periods = int(np.ceil(duration / T - 1e-9))
    seg = replanner.start(kw["x_ref0"], target(0.0))
    logs, u_rs, targets, xrefs, statuses = [], [], [], [], []
    from tqdm import tqdm

    for k in tqdm(range(periods), disable=not progress, desc="simulate", unit="period",
                  leave=False):
        t_start = k * T
        u_r = np.repeat(seg.u, hold)[:per_period]
        t = t_start + dt * np.arange(per_period)
        loop.set_reference(seg.x_start)
        log, _ = loop.run(u_r, disturbance.samples(t))
        logs.append(log)
        u_rs.append(u_r)
        targets.append(np.full(per_period, seg.target))
        xrefs.append(seg.x_start)
        statuses.append(seg.status)
        seg = replanner.advance(target((k + 1) * T))
    log = np.vstack(logs)
    out = {name: log[:, i] for i, name in enumerate(runtime.SIM_LOG_FIELDS)}
    out["status"] = out["status"].astype(int)
    out["u_r"] = np.concatenate(u_rs)
    out["target"] = np.concatenate(targets)
    n = int(round(duration / dt))
    t = dt * np.arange(len(log))
    return SimulationResult(t=t[:n], log={k: v[:n] for k, v in out.items()}, x_ref=np.array(xrefs),
                            replan_status=statuses, wall_time_s=time.perf_counter() - t0,
                            design=design)


class python_fast_loop:  # noqa: N801 - mirrors runtime.FastLoop
    """The fast loop of ``runtime/src/sim.c`` written out in Python, step by step.

    Same arithmetic and order; the inner law is the C one (through ctypes), the plant a numpy
    mat-vec. Used to cross-check the C loop and, in the benchmark, to show what C buys.
    """

    def __init__(self, *, Ad, Bd, tip_row, Ad_ref, Bd_ref, inner, x0, x_ref0, phi1_tip,
                 quantum, coulomb, stick_velocity, input_limit, dt, adversarial=0.0,
                 exact_velocity=False):
        self.exact = exact_velocity
        self.Ad, self.Bd, self.tip_row = Ad, Bd, tip_row
        self.Ad_ref, self.Bd_ref = Ad_ref, Bd_ref
        self.law = runtime.InnerLaw(inner)
        self.x, self.x_ref = np.array(x0, float), np.array(x_ref0, float)
        self.phi1, self.q, self.coulomb = phi1_tip, quantum, coulomb
        self.stick_velocity, self.u_max, self.dt, self.adv = stick_velocity, input_limit, dt, adversarial
        self.last_tip = self.last_base = 0.0
        self.primed = False
        self.stuck = False

    def set_reference(self, x_ref) -> None:
        self.x_ref = np.array(x_ref, dtype=float)

    def _quant(self, v):
        return self.q * np.floor(v / self.q + 0.5) if self.q > 0 else v

    def run(self, u_r, delta):
        n = len(self.x)
        ib, iv = n - 2, n - 1
        log = np.empty((len(u_r), len(runtime.SIM_LOG_FIELDS)))
        status_all = 0
        for k in range(len(u_r)):
            x = self.x
            tip = self._quant(self.tip_row @ x)
            base = self._quant(x[ib])
            w = tip - base
            w_rate = v_base = 0.0
            if self.exact:
                w_rate, v_base = self.tip_row[0:ib:2] @ x[1:ib:2], x[iv]
            elif self.primed:
                w_rate = (w - (self.last_tip - self.last_base)) / self.dt
                v_base = (base - self.last_base) / self.dt
            self.last_tip, self.last_base, self.primed = tip, base, True
            meas = np.zeros(len(self.x_ref))
            meas[0], meas[1], meas[-2], meas[-1] = w / self.phi1, w_rate / self.phi1, base, v_base
            u, status = self.law.step(meas, self.x_ref, u_r[k])
            status_all |= status
            zpb = self.law.output.zPB
            s_u = min(max(u, -self.u_max), self.u_max)
            drive = s_u + delta[k]
            if self.adv > 0 and zpb != 0:
                drive += self.adv if zpb > 0 else -self.adv
            pe = self.tip_row @ x
            log[k] = [u, s_u, pe, pe - x[ib], self.tip_row[0:ib:2] @ x[1:ib:2], x[ib], x[iv],
                      self.law.output.V, status]
            v_before, p_before = x[iv], x[ib]
            fric = 0.0
            if self.coulomb > 0:
                if self.stuck or abs(v_before) < self.stick_velocity:
                    if abs(drive) <= self.coulomb:
                        fric, self.stuck = -drive, True
                    else:
                        fric, self.stuck = (-self.coulomb if drive > 0 else self.coulomb), False
                else:
                    fric = -self.coulomb if v_before > 0 else self.coulomb
            self.x = self.Ad @ x + self.Bd * (drive + fric)
            if self.coulomb > 0:
                if self.stuck:
                    self.x[iv], self.x[ib] = 0.0, p_before
                elif v_before != 0 and self.x[iv] * v_before < 0:
                    self.x[iv], self.stuck = 0.0, True
            self.x_ref = self.Ad_ref @ self.x_ref + self.Bd_ref * u_r[k]
        return log, status_all
