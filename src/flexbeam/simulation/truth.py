"""Truth plant and sensors in Python (the same model as runtime/src/sim.c), for the baselines."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..config import Config
from ..model.plant import StateSpaceModel, state_space, zoh

__all__ = ["Measurement", "TruthSimulator", "truth_model"]


def truth_model(cfg: Config) -> StateSpaceModel:
    """The simulator's plant: ``[simulation] truth_modes`` modes (at least the model's)."""
    return state_space(cfg, max(cfg.simulation.truth_modes, cfg.modes))


@dataclass
class Measurement:
    """What the sensors give at one sample (all in SI units)."""

    tip_deflection: float
    tip_deflection_rate: float
    base_position: float
    base_velocity: float
    base_strain: float

    def controller_state(self, phi1_tip: float) -> np.ndarray:
        """``[w/phi1(L), w'/phi1(L), p_b, p_b']``: the one-mode state as in section VIII.B."""
        return np.array([self.tip_deflection / phi1_tip, self.tip_deflection_rate / phi1_tip,
                         self.base_position, self.base_velocity])


class TruthSimulator:
    r"""Truth plant at the inner rate with the sensors of section VIII.A.

    Tip and base positions quantised to the sensor resolution, velocities by backward
    differences (or exact), :math:`S(u)` (2), Coulomb friction that opposes the motion and holds
    a slow stage whose drive is below it (never more than the Coulomb level,
    also when the stage reverses within a step), and the exact ZOH step with the input held.
    The base strain :math:`\varepsilon = \tfrac{t}{2} w''(0, t)` (for C4) is exact.
    """

    def __init__(self, cfg: Config, dt: float, x0=None, exact_velocity: bool = False):
        sim = cfg.simulation
        self.model = truth_model(cfg)
        self.Ad, Bd = zoh(self.model.A, self.model.B, dt)
        self.Bd = Bd[:, 0]
        self.dt = dt
        self.tip_row = self.model.output("tip_position")
        bm = self.model.modes
        self.strain_row = np.zeros(self.model.n_states)
        self.strain_row[0:2 * bm.count:2] = [0.5 * cfg.beam.thickness * bm.curvature(i, 0.0)
                                              for i in range(bm.count)]
        self.q = sim.sensor_resolution
        self.coulomb = sim.coulomb_friction / cfg.stage.force_constant
        self.stick_velocity = sim.stick_velocity
        self.u_max = cfg.stage.input_limit
        self.exact = exact_velocity
        self.x = np.zeros(self.model.n_states) if x0 is None else np.array(x0, dtype=float)
        self.last_tip = self.last_base = 0.0
        self.primed = False
        self.stuck = False

    def _quant(self, v: float) -> float:
        return self.q * np.floor(v / self.q + 0.5) if self.q > 0 else v

    def measure(self, noise=(0.0, 0.0)) -> Measurement:
        """Sensor readings now; ``noise`` (m) is added to the tip and base positions before
        quantisation."""
        x = self.x
        ib, iv = len(x) - 2, len(x) - 1
        tip = self._quant(self.tip_row @ x + noise[0])
        base = self._quant(x[ib] + noise[1])
        w = tip - base
        w_rate = v_base = 0.0
        if self.exact:
            w_rate, v_base = self.tip_row[0:ib:2] @ x[1:ib:2], x[iv]
        elif self.primed:
            w_rate = (w - (self.last_tip - self.last_base)) / self.dt
            v_base = (base - self.last_base) / self.dt
        self.last_tip, self.last_base, self.primed = tip, base, True
        return Measurement(w, w_rate, base, v_base, float(self.strain_row @ x))

    def true_outputs(self) -> tuple[float, float, float, float, float]:
        """(tip position, tip deflection, its rate, base position, base velocity) now."""
        x = self.x
        ib = len(x) - 2
        pe = self.tip_row @ x
        return pe, pe - x[ib], self.tip_row[0:ib:2] @ x[1:ib:2], x[ib], x[ib + 1]

    def step(self, drive: float) -> None:
        """Advance one sample with ``drive = S(u) + Delta'`` (V) plus the friction."""
        x = self.x
        ib, iv = len(x) - 2, len(x) - 1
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
                if abs(drive) <= self.coulomb:
                    self.x[iv], self.stuck = 0.0, True
                else:   # reverses within the step: the mean friction over it
                    theta = v_before / (v_before - self.x[iv])
                    fric = (self.coulomb if v_before > 0 else -self.coulomb) * (1 - 2 * theta)
                    self.x = self.Ad @ x + self.Bd * (drive + fric)

    def saturate(self, u: float) -> float:
        return min(max(u, -self.u_max), self.u_max)
