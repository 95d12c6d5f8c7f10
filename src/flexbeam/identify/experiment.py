"""Run an excitation on the truth simulator (sensors, friction, noise) and return its log."""

from __future__ import annotations

import numpy as np

from .. import runtime
from ..config import Config
from ..simulation.truth import TruthSimulator
from .excitation import STABILISER, Excitation
from .log import RigLog

__all__ = ["run_excitation", "sensor_ranges"]


def sensor_ranges(cfg: Config) -> dict:
    """The simulated sensors' ranges: the encoder over X's base range plus 5 mm either side,
    the interferometer's deflection reading over four times X's tip bound."""
    lo, hi = cfg.constraints.state.bounds("base_position")
    w = max(abs(b) for b in cfg.constraints.state.bounds("tip_deflection"))
    return {"base_position": (lo - 0.005, hi + 0.005), "tip_deflection": (-4 * w, 4 * w)}


def run_excitation(cfg: Config, exc: Excitation, seed: int = 0) -> RigLog:
    r"""Play ``exc`` on the truth plant of ``cfg`` (``[simulation]``: truth modes, Coulomb
    friction, sensor quantum, position noise) under the stabiliser, on the C fast loop
    (``flexbeam_pid_run``, the same sensors as every controller), and log what the rig
    would record.

    The logged positions are the sensors' readings: the true tip and base positions plus the
    seeded noise (the same draw the loop saw), quantised, then clipped to
    :func:`sensor_ranges`; the deflection is their difference.
    """
    if exc.sample_rate != cfg.inner.sample_rate:
        raise ValueError(f"excitation sample rate {exc.sample_rate:g} Hz: must be the config's "
                         f"inner.sample_rate = {cfg.inner.sample_rate:g} Hz")
    dt = 1.0 / exc.sample_rate
    tr = TruthSimulator(cfg, dt)
    n = exc.n
    sigma = cfg.simulation.position_noise
    noise = (np.random.default_rng(seed).normal(0.0, sigma, (n, 2)) if sigma > 0
             else np.zeros((n, 2)))
    ff = cfg.stage.mass / cfg.stage.force_constant
    ref = np.array(exc.reference, dtype=float)
    ref[:, 2] += exc.voltage / ff
    loop = runtime.PidLoop(Ad=tr.Ad, Bd=tr.Bd, tip_row=tr.tip_row, x0=tr.x, kp=exc.kp, ki=0.0,
                           kd=exc.kd, feedforward=ff, phi1_tip=1.0, quantum=tr.q,
                           coulomb=tr.coulomb, stick_velocity=tr.stick_velocity,
                           input_limit=tr.u_max, dt=dt)
    log, _ = loop.run(ref, np.zeros(n), noise)
    f = {name: log[:, i] for i, name in enumerate(runtime.SIM_LOG_FIELDS)}
    q = tr.q

    def quant(v):
        return q * np.floor(v / q + 0.5) if q > 0 else v

    tip = quant(f["tip_position"] + noise[:, 0])
    base = quant(f["base_position"] + noise[:, 1])
    ranges = sensor_ranges(cfg)
    base_read = np.clip(base, *ranges["base_position"])
    w_read = np.clip(tip - base, *ranges["tip_deflection"])
    return RigLog(t=dt * np.arange(n), u=f["u"].copy(), r=exc.voltage.copy(),
                  p_ref=exc.reference[:, 0].copy(), base_position=base_read,
                  tip_deflection=w_read, sample_rate=exc.sample_rate,
                  input_limit=cfg.stage.input_limit,
                  quantum={"base_position": q, "tip_position": q}, ranges=ranges,
                  period_samples=exc.period_samples, beam_start=exc.beam_start,
                  analysis_start=exc.analysis_start, signal=exc.signal, band=exc.band,
                  stabiliser=STABILISER, source=f"truth simulator of {cfg.source}, seed {seed}")
